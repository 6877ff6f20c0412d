"""``rams info``: what is in RAMS recordings, as ``mcap info`` / ``ros2 bag info`` say it for theirs.

Per file: health, duration, messages per topic, tier mix, switches, stalls,
probes, R, calibration and events by kind; for a directory one line per file
and the totals. Health is what a user must act on: a ``.mcap.active`` file no
recorder holds is a crash leftover (``rams recover``); a closed file that does
not read to its end, or whose bytes fail a CRC, is damaged, with each damaged
chunk named by its byte offset (recording/read.py).
"""

from __future__ import annotations

import json
import math
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from ..errors import DataError, NoInputError, RamsError, RecordingLocked
from ..tiers import TIER_NAMES as TIERS
from . import damage, messages
from .read import RecordingReader
from .recover import DAMAGED_SUFFIX  # rams recover keeps an incompletely recovered original so
from .writer import ACTIVE_SUFFIX

CLOSED, RECORDING, NOT_CLOSED, DAMAGED, FOREIGN = "closed", "recording", "not closed", "damaged", "not RAMS"


@dataclass
class Range:
    """Count, mean, min and max of a stream of numbers (constant memory, mergeable)."""

    n: int = 0
    total: float = 0.0
    lo: float = math.inf
    hi: float = -math.inf

    def add(self, x: float) -> None:
        self.n += 1
        self.total += x
        self.lo, self.hi = min(self.lo, x), max(self.hi, x)

    def merge(self, o: Range) -> None:
        self.n += o.n
        self.total += o.total
        self.lo, self.hi = min(self.lo, o.lo), max(self.hi, o.hi)

    def to_dict(self) -> dict[str, Any] | None:
        return {"n": self.n, "min": self.lo, "mean": self.total / self.n, "max": self.hi} if self.n else None


@dataclass
class RecordingInfo:
    path: Path
    bytes: int = 0
    health: str = CLOSED
    note: str = ""  # what the health means for the user (the damage, the command to run)
    start_ns: int | None = None
    end_ns: int | None = None
    messages: int = 0
    topics: Counter[str] = field(default_factory=Counter)
    tiers: Counter[str] = field(default_factory=Counter)
    strips: Counter[int] = field(default_factory=Counter)  # frames per input layout: 1 letterboxed, 2-3 folded
    labels: Counter[str] = field(default_factory=Counter)  # detections per class, over every frame
    switches: int = 0  # tier changes (the first tier of a file is not one)
    stalled_frames: int = 0
    stall_episodes: int = 0
    probes: int = 0
    vru_frames: int = 0
    r: Range = field(default_factory=Range)  # from /rams/pressure samples
    r_frames: Range = field(default_factory=Range)  # the R each frame's tier was chosen with
    calibrations: list[dict[str, Any]] = field(default_factory=list)  # distinct /rams/calibration messages
    events: Counter[str] = field(default_factory=Counter)
    runs: list[dict[str, Any]] = field(default_factory=list)  # distinct run descriptions (/rams/config "run")
    bad_records: int = 0
    bad_first: str | None = None
    damaged_chunks: int = 0  # chunks skipped because they do not verify (CRC, structure)
    damage: list[str] = field(default_factory=list)  # every damaged place, by byte offset
    files: int = 1
    recorded_s: float = 0.0  # seconds covered by the files themselves (totals leave out the gaps)

    @property
    def frames(self) -> int:
        return sum(self.tiers.values())

    def merge(self, o: RecordingInfo) -> None:
        """Add another file's figures (for a directory's totals)."""
        self.files += o.files
        self.bytes += o.bytes
        self.messages += o.messages
        for name in ("topics", "tiers", "strips", "labels", "events"):
            getattr(self, name).update(getattr(o, name))
        for name in (
            "switches",
            "stalled_frames",
            "stall_episodes",
            "probes",
            "vru_frames",
            "bad_records",
            "damaged_chunks",
        ):
            setattr(self, name, getattr(self, name) + getattr(o, name))
        self.damage += [f"{o.path.name}: {d}" for d in o.damage]
        self.r.merge(o.r)
        self.r_frames.merge(o.r_frames)
        self.calibrations += [c for c in o.calibrations if c not in self.calibrations]
        self.runs += [r for r in o.runs if r not in self.runs]
        self.bad_first = self.bad_first or o.bad_first
        starts = [t for t in (self.start_ns, o.start_ns) if t is not None]
        ends = [t for t in (self.end_ns, o.end_ns) if t is not None]
        self.start_ns, self.end_ns = min(starts, default=None), max(ends, default=None)
        self.recorded_s += o.recorded_s

    def to_dict(self) -> dict[str, Any]:
        return {
            "path": str(self.path),
            "files": self.files,
            "bytes": self.bytes,
            "health": self.health,
            "note": self.note,
            "start": _iso(self.start_ns),
            "end": _iso(self.end_ns),
            "duration_s": self.recorded_s,
            "messages": self.messages,
            "topics": dict(sorted(self.topics.items())),
            "frames": self.frames,
            "tiers": {t: self.tiers.get(t, 0) for t in TIERS},
            "strips": {str(k): n for k, n in sorted(self.strips.items())},
            "detections": dict(self.labels.most_common()),
            "switches": self.switches,
            "stalled_frames": self.stalled_frames,
            "stall_episodes": self.stall_episodes,
            "probes": self.probes,
            "vru_frames": self.vru_frames,
            "R": self.r.to_dict(),
            "R_frames": self.r_frames.to_dict(),
            "calibration": self.calibrations,
            "events": dict(sorted(self.events.items())),
            "runs": self.runs,
            "bad_records": self.bad_records,
            "bad_first": self.bad_first,
            "damaged_chunks": self.damaged_chunks,
            "damage": self.damage,
        }


def _iso(ns: int | None) -> str | None:
    if ns is None:
        return None
    return datetime.fromtimestamp(ns / 1e9, timezone.utc).isoformat(timespec="milliseconds").replace("+00:00", "Z")


# ------------------------------------------------------------------ reading
def _writer_alive(directory: Path) -> bool:
    """True when a live recorder holds the directory's lock (so its ``.active`` file is being written)."""
    from .dirlock import DirectoryLock

    try:
        DirectoryLock(directory).acquire().release()
    except RecordingLocked:
        return True
    except RamsError:  # cannot open the directory: nothing tells us a writer is alive
        return False
    return False


def _add(info: RecordingInfo, topic: str, d: dict[str, Any], state: dict[str, Any]) -> None:
    """Count one message the codec decoded (and checked, field by field)."""
    if topic == messages.INFERENCE:
        tier = d["tier"]
        info.tiers[tier] += 1
        info.strips[d.get("strips", 1)] += 1  # files before the fold letterboxed every frame
        info.labels.update(det["label"] for det in d.get("detections", ()))
        if state.get("tier") not in (None, tier):
            info.switches += 1
        state["tier"] = tier
        stalled = bool(d.get("stalled"))
        info.stalled_frames += stalled
        info.stall_episodes += stalled and not state.get("stalled")
        state["stalled"] = stalled
        info.probes += bool(d.get("probe"))
        info.vru_frames += bool(d.get("vru"))
        if d.get("R") is not None:
            info.r_frames.add(float(d["R"]))
    elif topic == messages.PRESSURE:
        r = d.get("R")
        if isinstance(r, (int, float)) and not isinstance(r, bool) and math.isfinite(r):
            info.r.add(float(r))
    elif topic == messages.CALIBRATION:
        cal = {k: d.get(k) for k in ("r_idle", "theta_low", "theta_high", "mode", "host", "time_unix")}
        if cal not in info.calibrations:
            info.calibrations.append(cal)
    elif topic == messages.EVENTS:
        info.events[str(d.get("kind"))] += 1
    elif topic == messages.CONFIG:
        recorded = d.get("run")
        fields: dict[str, Any] = recorded if isinstance(recorded, dict) else {}
        run = {k: fields[k] for k in ("id", "kind", "pressure", "source", "layout") if isinstance(fields.get(k), str)}
        policy = d["config"].get("policy", {}).get("name")
        if isinstance(policy, str):
            run["policy"] = policy
        if run and run not in info.runs:
            info.runs.append(run)


def read_info(path: Path) -> RecordingInfo:
    """The figures of one recording; its health says whether it is closed, a leftover, or damaged.

    Every chunk's CRC is checked (recording/read.py): a changed byte makes the
    file ``damaged``, with the damaged chunks named and skipped, never ``closed``.
    """
    info = RecordingInfo(path)
    try:
        info.bytes = path.stat().st_size
    except OSError as exc:
        raise NoInputError(f"{path}: cannot read: {exc.strerror or exc}") from None
    name = path.name
    state: dict[str, Any] = {}
    reader = RecordingReader(path)  # DataError for a file that is not a RAMS recording
    for topic, log_time, d, error in reader.messages():
        info.messages += 1
        info.topics[topic] += 1
        info.start_ns = log_time if info.start_ns is None else min(info.start_ns, log_time)
        info.end_ns = log_time if info.end_ns is None else max(info.end_ns, log_time)
        if d is None:
            info.bad_records += 1
            info.bad_first = info.bad_first or error
            continue
        _add(info, topic, d, state)
    info.damaged_chunks = reader.damaged_chunks
    info.damage = [str(d) for d in reader.damage]
    found = "; ".join(x for x in (damage.summary(reader.damage), reader.cut) if x)
    if found:
        info.health, info.note = DAMAGED, f"{found}; {info.messages} messages readable"
    if info.start_ns is not None and info.end_ns is not None:  # both set by the same message
        info.recorded_s = (info.end_ns - info.start_ns) / 1e9
    if name.endswith(ACTIVE_SUFFIX + DAMAGED_SUFFIX):
        info.health = DAMAGED
        info.note = (
            "the original of a partial recovery, kept by rams recover; its readable messages are in the .mcap beside it"
        )
    elif name.endswith(ACTIVE_SUFFIX):  # it has no footer yet: only damage in its chunks is news
        chunks = damage.summary(reader.damage)
        if _writer_alive(path.parent):
            info.health, info.note = RECORDING, "being written by a running recorder"
        else:
            info.health = NOT_CLOSED
            info.note = f"not closed (the recorder stopped uncleanly): run rams recover {path.parent}"
        info.note += f"; {chunks}" if chunks else ""
    return info


def recordings_in(directory: Path) -> list[Path]:
    """The recording files of a directory: closed, active and kept-damaged ones, by name."""
    try:
        names = sorted(
            p
            for p in directory.iterdir()
            if p.is_file()
            and (p.name.endswith((".mcap", ".mcap" + ACTIVE_SUFFIX, ".mcap" + ACTIVE_SUFFIX + DAMAGED_SUFFIX)))
        )
    except OSError as exc:
        raise NoInputError(f"{directory}: cannot read: {exc.strerror or exc}") from None
    return names


def foreign(path: Path, exc: DataError) -> RecordingInfo:
    info = RecordingInfo(path, bytes=path.stat().st_size if path.exists() else 0, health=FOREIGN)
    info.note = str(exc).removeprefix(f"{path}: ")
    return info


def read_directory(directory: Path) -> tuple[list[RecordingInfo], RecordingInfo]:
    """One RecordingInfo per file and their totals (non-RAMS files are listed, not counted)."""
    files = []
    for p in recordings_in(directory):
        try:
            files.append(read_info(p))
        except DataError as exc:
            files.append(foreign(p, exc))
    total = RecordingInfo(directory, files=0)
    for f in files:
        if f.health != FOREIGN:
            total.merge(f)
    total.health = _worst(f.health for f in files) if files else CLOSED
    unhealthy = [f for f in files if f.health != CLOSED]
    total.note = "; ".join(f"{f.path.name}: {f.note}" for f in unhealthy)
    return files, total


def _worst(healths: Iterable[str]) -> str:
    order = [CLOSED, RECORDING, NOT_CLOSED, DAMAGED, FOREIGN]
    return max(healths, key=order.index)


# ------------------------------------------------------------------ text
def _mib(n: int) -> str:
    return f"{n / 2**20:.1f} MiB" if n >= 2**20 else f"{n / 1024:.1f} KiB"


def _mix(tiers: Counter[str]) -> str:
    n = sum(tiers.values())
    if not n:
        return "-"
    return ", ".join(f"{t} {tiers[t]} ({tiers[t] / n:.0%})" for t in TIERS if tiers.get(t))


def _layouts(strips: Counter[int]) -> str:
    """Frames per input layout: ``letterboxed 10, folded in 2 strips 365``."""
    return ", ".join(f"{'letterboxed' if k == 1 else f'folded in {k} strips'} {n}" for k, n in sorted(strips.items()))


def _when(unix: object) -> str:
    if isinstance(unix, (int, float)) and not isinstance(unix, bool) and 0 < unix < 2**62 / 1e9:
        return _iso(int(unix * 1e9)) or "?"  # (never None for a number)
    return "?"


def _num(x: object) -> str:
    return f"{x:.3f}" if isinstance(x, float) else str(x)


def _r(r: Range) -> str:
    return f"min {r.lo:.3f}  mean {r.total / r.n:.3f}  max {r.hi:.3f}" if r.n else "-"


def describe(info: RecordingInfo, title: str | None = None) -> str:
    """The detail block of one file (or a directory's totals)."""
    lines = [title or str(info.path)]

    def row(key: str, value: object) -> None:
        lines.append(f"  {key + ':':<13}{value}")

    row("health", info.health + (f" ({info.note})" if info.note else ""))
    row(
        "files" if info.files > 1 else "size",
        f"{info.files}, {_mib(info.bytes)}" if info.files > 1 else _mib(info.bytes),
    )
    if info.start_ns is not None:
        row("duration", f"{info.recorded_s:.1f} s ({_iso(info.start_ns)} .. {_iso(info.end_ns)})")
    for run in info.runs:
        row("run", ", ".join(f"{k} {v}" for k, v in run.items()))
    row(
        "messages",
        str(info.messages)
        + (f" ({info.bad_records} not matching the layout, first: {info.bad_first})" if info.bad_records else ""),
    )
    width = max((len(t) for t in info.topics), default=0)
    for topic, n in sorted(info.topics.items()):
        lines.append(f"    {topic:<{width}}  {n:>8}")
    row("frames", f"{info.frames}: {_mix(info.tiers)}" + (f"; {info.vru_frames} with a VRU" if info.frames else ""))
    if info.frames:
        row("input", _layouts(info.strips))
        found = sum(info.labels.values())
        top = ", ".join(f"{label} {n}" for label, n in info.labels.most_common(8))
        more = len(info.labels) - 8
        row("detections", f"{found}: {top}" + (f", {more} more classes" if more > 0 else "") if found else "0")
    row("switches", str(info.switches))
    row("stalls", f"{info.stall_episodes} ({info.stalled_frames} frames on the fail-safe tier)")
    row("probes", str(info.probes))
    row(
        "R",
        (_r(info.r) + f" ({info.r.n} pressure samples)")
        if info.r.n
        else (_r(info.r_frames) + " (per frame)" if info.r_frames.n else "-"),
    )
    for cal in info.calibrations:
        row(
            "calibration",
            f"R_idle {_num(cal['r_idle'])}, theta {_num(cal['theta_low'])} / {_num(cal['theta_high'])} "
            f"({cal['mode']}, {cal['host']}, {_when(cal['time_unix'])})",
        )
    if not info.calibrations:
        row("calibration", "-")
    row("events", ", ".join(f"{k} {n}" for k, n in sorted(info.events.items())) or "-")
    return "\n".join(lines)


def table(files: list[RecordingInfo]) -> str:
    """One line per file: name, health, size, duration, frames, tier mix, switches, stalls."""
    w = max([len("file")] + [len(f.path.name) for f in files])
    head = (
        f"  {'file':<{w}} {'health':<10} {'size':>10} {'seconds':>8} {'frames':>7}  {'N/S/M':<14} {'sw':>4} {'st':>4}"
    )
    lines = [head]
    for f in files:
        mix = "/".join(str(f.tiers.get(t, 0)) for t in TIERS)
        lines.append(
            f"  {f.path.name:<{w}} {f.health:<10} {_mib(f.bytes):>10} {f.recorded_s:>8.1f} "
            f"{f.frames:>7}  {mix:<14} {f.switches:>4} {f.stall_episodes:>4}"
        )
    return "\n".join(lines)


def report(paths: list[Path], as_json: bool = False) -> tuple[str, int]:
    """(the text or JSON, exit code): 0, or 65 when a file is damaged or not a RAMS recording."""
    blocks, out, code = [], [], 0
    for path in paths:
        if path.is_dir():
            files, total = read_directory(path)
            out.append({"path": str(path), "files": [f.to_dict() for f in files], "total": total.to_dict()})
            blocks.append(
                f"{path}: {len(files)} file(s)\n{table(files)}\n" + describe(total, "total")
                if files
                else f"{path}: no recordings"
            )
            code = code or (65 if any(f.health in (DAMAGED, FOREIGN) for f in files) else 0)
        elif path.exists():
            info = read_info(path)  # a file that is not a RAMS recording is an error (DataError)
            out.append(info.to_dict())
            blocks.append(describe(info))
            code = code or (65 if info.health == DAMAGED else 0)
        else:
            raise NoInputError(f"{path}: no such file or directory")
    if as_json:
        return json.dumps(out if len(out) != 1 else out[0], indent=2, allow_nan=False), code
    return "\n\n".join(blocks), code
