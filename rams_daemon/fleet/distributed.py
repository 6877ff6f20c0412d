"""Fleet scale: reports over many devices' recordings and policy sweeps, in-process or on Dask.

Dask (``pip install 'rams-daemon[fleet]'``) is imported only when a scheduler
is named, so the daemon and the default in-process paths never need it.
``local:N`` starts a LocalCluster of N single-threaded worker processes; any
other value is the address of an existing scheduler (``tcp://host:8786``);
scheduler.py checks both before any work.
One task per file (report) or per configuration (sweep); results are merged as
they complete, so the client holds one partial per run and a worker one file.
"""

from __future__ import annotations

import contextlib
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import UnavailableError, UsageError
from ..report.runs import FileReport, label_runs, read_runs
from ..tiers import TIER_NAMES
from .scheduler import Scheduler, parse_spec

if TYPE_CHECKING:  # imported where used: a Dask worker loads them only for a sweep
    from .cache import DetectionCache
    from .sweep import SweepMemo

HOURS_NS = 3600 * 10**9
FILE_NAME = re.compile(r"^rams-(?P<host>.+)-(?P<stamp>\d{8}T\d{6}\d{3}Z)-(?P<seq>\d+)\.mcap$")


@contextlib.contextmanager
def dask_client(scheduler: str | Scheduler) -> Iterator:
    """A distributed Client for ``local:N`` or an address; closed (and the cluster stopped) on exit.

    A scheduler that does not answer within its timeout is UnavailableError
    (exit 69, one line), not Dask's traceback after its own 30 s default.
    """
    if not isinstance(scheduler, Scheduler):
        try:
            scheduler = Scheduler(parse_spec(scheduler))
        except ValueError as exc:
            raise UsageError(f"--scheduler: {exc}") from None
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise UnavailableError("--scheduler needs Dask: pip install 'rams-daemon[fleet]'") from None
    n = scheduler.workers
    if n is not None:
        with (
            LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None) as cluster,
            Client(cluster) as client,
        ):
            yield client
        return
    try:
        remote = Client(scheduler.spec, timeout=scheduler.timeout_s)
    except OSError as exc:  # Dask's connect timeout is an OSError, so is an unresolvable name
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        if isinstance(exc, TimeoutError) or text.startswith("Timed out"):
            text = f"no answer within {scheduler.timeout_s:g} s (--scheduler-timeout)"
        raise UnavailableError(f"cannot reach the Dask scheduler at {scheduler.spec}: {text}") from None
    with remote as client:
        yield client


# ---------------------------------------------------------------- report


def host_of(path: Path, run: dict) -> str:
    """The device: the header's run.host, else the host part of the writer's file name."""
    if run.get("host"):
        return str(run["host"])
    m = FILE_NAME.match(path.name)
    return m.group("host") if m else "?"


@dataclass
class DeviceDay:
    """What one device recorded on one (UTC) day: sums of its files' figures (mergeable)."""

    host: str
    day: str
    files: int = 0
    hours: float = 0.0
    frames: int = 0
    tiers: dict[str, int] = field(default_factory=dict)
    stalls: int = 0
    dropped: int = 0
    truncated_files: int = 0
    skipped_records: int = 0
    damaged_chunks: int = 0  # skipped: they do not verify (CRC), their frames are not counted
    vru_frames: int = 0

    def merge(self, other: DeviceDay) -> DeviceDay:
        self.files += other.files
        self.hours += other.hours
        self.frames += other.frames
        for t, c in other.tiers.items():
            self.tiers[t] = self.tiers.get(t, 0) + c
        self.stalls += other.stalls
        self.dropped += other.dropped
        self.truncated_files += other.truncated_files
        self.skipped_records += other.skipped_records
        self.damaged_chunks += other.damaged_chunks
        self.vru_frames += other.vru_frames
        return self


@dataclass
class FilePartial:
    """One file's contribution: its runs' partial states, its file report and its device-day."""

    index: int
    runs: dict
    file: FileReport
    device: DeviceDay


def file_partial(path: str, index: int, beta: float = 2.0, accuracy: dict[str, float] | None = None) -> FilePartial:
    """Read one file (a Dask task): its partials, placed at ``index`` in the input order."""
    p = Path(path)
    runs, files = read_runs([p], beta, accuracy)
    runs_list = list(runs.values())
    for run in runs_list:
        run.segments.rekey((index,))
    first = min((r.first_ns for r in runs_list if r.first_ns is not None), default=None)
    host = host_of(p, runs_list[0].run if runs_list else {})
    day = datetime.fromtimestamp(first / 1e9, timezone.utc).strftime("%Y-%m-%d") if first is not None else "?"
    dev = DeviceDay(
        host,
        day,
        files=1,
        truncated_files=int(bool(files[0].truncated)),
        skipped_records=files[0].skipped,
        damaged_chunks=files[0].damaged_chunks,
    )
    for r in runs_list:
        dev.hours += ((r.last_ns - r.first_ns) / HOURS_NS) if r.first_ns is not None else 0.0
        dev.frames += r.n
        for t, c in r.tiers.items():
            dev.tiers[t] = dev.tiers.get(t, 0) + c
        dev.stalls += r.stalls
        dev.dropped += r.dropped
        dev.vru_frames += sum(c for (_t, v), c in r.by_vru.items() if v)
    return FilePartial(index, runs, files[0], dev)


@dataclass
class FleetReport:
    runs: dict
    files: list[FileReport]
    devices: dict[tuple[str, str], DeviceDay]  # (host, day) -> figures

    def add(self, part: FilePartial) -> None:
        for key, run in part.runs.items():
            mine = self.runs.get(key)
            if mine is None:
                self.runs[key] = run
            else:
                mine.merge(run)
        self.files.append(part.file)
        key = (part.device.host, part.device.day)
        if key in self.devices:
            self.devices[key].merge(part.device)
        else:
            self.devices[key] = part.device


def build_report_on(
    scheduler: str | Scheduler, paths: Sequence[Path], beta: float = 2.0, accuracy: dict[str, float] | None = None
) -> tuple[list[dict], list[dict], list]:
    """report.build_report's (summaries, file reports, run objects), the files read as Dask tasks."""
    from ..report import summarise

    fleet = fleet_report(list(paths), beta, accuracy, scheduler)
    return summarise(fleet.runs, fleet.files)


def fleet_report(
    paths: Sequence[Path],
    beta: float = 2.0,
    accuracy: dict[str, float] | None = None,
    scheduler: str | Scheduler | None = None,
) -> FleetReport:
    """Every file read once (in-process, or one Dask task per file), partials merged as they arrive.

    The result does not depend on where or in which order files were read:
    files come back in input order, runs equal one :func:`read_runs` pass.
    """
    out = FleetReport({}, [], {})
    order: dict[int, FileReport] = {}
    if scheduler is None:
        for i, p in enumerate(paths):
            part = file_partial(str(p), i, beta, accuracy)
            order[i] = part.file
            out.add(part)
    else:
        from dask.distributed import as_completed

        with dask_client(scheduler) as client:
            futures = client.map(
                file_partial, [str(p) for p in paths], range(len(paths)), beta=beta, accuracy=accuracy, pure=False
            )
            for fut in as_completed(futures):
                part = fut.result()
                fut.release()
                order[part.index] = part.file
                out.add(part)
    out.files = [order[i] for i in sorted(order)]
    label_runs(list(out.runs.values()))
    return out


def fleet_rows(devices: dict[tuple[str, str], DeviceDay], by_day: bool = False) -> list[DeviceDay]:
    """Per device (all days summed) or per device and day, sorted by host then day."""
    if by_day:
        return [devices[k] for k in sorted(devices)]
    per: dict[str, DeviceDay] = {}
    for (host, _day), d in sorted(devices.items()):
        agg = per.setdefault(host, DeviceDay(host, "all"))
        agg.merge(d)
    return list(per.values())


FLEET_COLUMNS = [
    "device",
    "day",
    "files",
    "hours",
    "frames",
    "N/S/M %",
    "stalls",
    "dropped frames",
    "truncated files",
    "skipped records",
    "damaged chunks",
    "VRU frames",
]


def _row(d: DeviceDay) -> list[str]:
    mix = " / ".join(f"{100 * d.tiers.get(t, 0) / d.frames:.0f}" if d.frames else "-" for t in TIER_NAMES)
    return [
        d.host,
        d.day,
        str(d.files),
        f"{d.hours:.2f}",
        str(d.frames),
        mix,
        str(d.stalls),
        str(d.dropped),
        str(d.truncated_files),
        str(d.skipped_records),
        str(d.damaged_chunks),
        str(d.vru_frames),
    ]


def fleet_markdown(report: FleetReport) -> str:
    """The fleet table per device, per device and day, and the cross-device summary."""

    def table(rows: list[DeviceDay]) -> list[str]:
        return ["| " + " | ".join(FLEET_COLUMNS) + " |", "|" + "---|" * len(FLEET_COLUMNS)] + [
            "| " + " | ".join(_row(r)) + " |" for r in rows
        ]

    total = DeviceDay(f"{len({h for h, _ in report.devices})} devices", "all")
    for d in report.devices.values():
        total.merge(d)
    parts = [
        "## Fleet: per device",
        "",
        *table(fleet_rows(report.devices)),
        "",
        "## Fleet: per device and day (UTC day of each file's first frame)",
        "",
        *table(fleet_rows(report.devices, by_day=True)),
        "",
        "## Fleet: all devices",
        "",
        *table([total]),
    ]
    return "\n".join(parts) + "\n"


def fleet_json(report: FleetReport) -> dict:
    from dataclasses import asdict

    return {
        "devices": [asdict(d) for d in fleet_rows(report.devices)],
        "device_days": [asdict(d) for d in fleet_rows(report.devices, by_day=True)],
    }


def fleet_command(paths: Sequence[Path], beta: float, scheduler: str | Scheduler | None, as_json: bool) -> int:
    """``--fleet``: print the fleet tables (Markdown, or JSON with the runs' summaries)."""
    import json

    from ..report.render import add_weighted_recall, to_json

    report = fleet_report(paths, beta, scheduler=scheduler)
    if as_json:
        summaries = [r.summary() for r in report.runs.values()]
        add_weighted_recall(summaries)
        print(json.dumps({**json.loads(to_json(summaries, [])), "fleet": fleet_json(report)}, indent=2))
    else:
        print(fleet_markdown(report), end="")
    return 0


# ---------------------------------------------------------------- sweep

_worker_caches: dict[str, tuple[DetectionCache, SweepMemo]] = {}  # per worker process: each cache is read once


def _sweep_task(cache_path: str, index: int, point, kw: dict) -> tuple[int, dict, str]:
    from .cache import load_cache
    from .sweep import SweepMemo, row, run_point

    key = f"{cache_path}|{kw.get('r_idle', 0.05)}"
    entry = _worker_caches.get(key)
    if entry is None:
        entry = _worker_caches[key] = (load_cache(Path(cache_path)), SweepMemo(kw.get("r_idle", 0.05)))
    cache, memo = entry
    res = run_point(cache, point, memo=memo, **kw)
    return index, row(res), res.tiers


def sweep_on_dask(scheduler: str | Scheduler, cache_path: Path, pts: Sequence, **kw) -> list[dict]:
    """One task per configuration; rows in the order of ``pts`` (the cache must be readable
    at the same path on every worker: a shared file system on a real cluster)."""
    from dask.distributed import as_completed

    rows: dict[int, dict] = {}
    with dask_client(scheduler) as client:
        futures = [client.submit(_sweep_task, str(cache_path), i, p, kw, pure=False) for i, p in enumerate(pts)]
        for fut in as_completed(futures):
            i, r, _tiers = fut.result()
            fut.release()
            rows[i] = r
    return [rows[i] for i in range(len(pts))]
