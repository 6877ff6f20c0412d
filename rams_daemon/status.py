"""The daemon's status: one typed record for status.json, ``rams status``, the metrics and the live view.

``Status`` is what :meth:`Daemon.status` builds every ``daemon.status_interval_s``;
the file (``/run/rams/status.json``) is written atomically and read back
through the same definition, so a field ``rams status`` does arithmetic on is
checked to be a number (msgspec, while it decodes) and a bad one is named.
"""

from __future__ import annotations

import os
import re
import sys
import time
from pathlib import Path
from typing import Any, TypedDict

import msgspec

from .atomicfile import write_atomic
from .errors import StatusError
from .tiers import TIER_NAMES

if sys.version_info >= (3, 11):
    from typing import NotRequired
else:  # pragma: no cover - Python 3.10
    from typing_extensions import NotRequired

STATUS_NAME = "status.json"
Number = int | float


class RecordingStatus(TypedDict, total=False):
    file: str | None  # the file being written (at stop: the last one closed)
    bytes: Number
    degraded: str | None  # why recording is degraded (a write error), None when healthy
    messages: Number
    dropped: Number
    deleted_files: Number  # by retention
    free_bytes: Number | None  # of the recording filesystem
    fs_bytes: Number | None


class LiveStatus(TypedDict, total=False):
    clients: int
    served: int
    refused: int
    dropped: int


class Status(TypedDict):
    """The daemon's state and counters (``rams status --json`` prints it as written)."""

    state: str  # starting, running, stopping, stopped
    pid: NotRequired[int]
    tier: NotRequired[str | None]
    policy: NotRequired[str]
    fps: NotRequired[Number]
    frames: NotRequired[int]
    R: NotRequired[Number | None]
    theta_low: NotRequired[Number | None]
    theta_high: NotRequired[Number | None]
    calibration_rejected: NotRequired[dict[str, Any] | None]
    tier_counts: NotRequired[dict[str, int]]
    switches: NotRequired[int]
    stalls: NotRequired[int]
    dropped: NotRequired[int]
    probes: NotRequired[int]
    frame_errors: NotRequired[int]
    recording: NotRequired[RecordingStatus]
    source: NotRequired[str]
    source_state: NotRequired[str]
    source_waiting: NotRequired[str | None]
    source_errors: NotRequired[int]
    source_stalls: NotRequired[int]
    status_interval_s: NotRequired[Number]
    live: NotRequired[LiveStatus | None]
    updated_unix: NotRequired[Number]  # added by write_status


_decode = msgspec.json.Decoder(Status)
_WHERE = re.compile(r"- at `\$\.?([^`]*)`")


def write_status(runtime_dir: str | os.PathLike[str], status: Status) -> Path:
    path = Path(runtime_dir) / STATUS_NAME
    path.parent.mkdir(parents=True, exist_ok=True)
    data = msgspec.json.encode({**status, "updated_unix": time.time()}, enc_hook=str)
    return write_atomic(path, data, fsync=False)  # /run is tmpfs; rewritten every few s


def read_status(runtime_dir: str | os.PathLike[str]) -> Status:
    """The status the daemon wrote; FileNotFoundError when there is none, StatusError
    (naming the file and the field) when it is not what the daemon writes."""
    path = Path(runtime_dir) / STATUS_NAME
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise
    except OSError as exc:
        raise StatusError(f"{path}: cannot read the status file: {exc.strerror or exc}") from None
    try:
        status: Status = _decode.decode(raw)
    except msgspec.ValidationError as exc:
        where = _WHERE.search(str(exc))
        field = where.group(1) if where else ""
        what = str(exc)[: where.start()].strip() if where else str(exc)
        if not field:
            raise StatusError(f"{path}: expected a JSON object with the daemon's state ({what})") from None
        raise StatusError(f"{path}: {field}: {what}") from None
    except msgspec.DecodeError as exc:
        raise StatusError(f"{path}: not valid JSON ({exc})") from None
    return status


def format_status(status: Status, now: float | None = None) -> str:
    """A short human-readable block for ``rams status``."""
    now = time.time() if now is None else now
    age = now - status.get("updated_unix", 0)
    interval = status.get("status_interval_s", 2.0)
    stale = f"  (STALE: last update {age:.0f} s ago)" if age > 3 * interval + 1 else ""
    rec = status.get("recording", {})
    lines = [
        f"state:      {status.get('state')}  pid {status.get('pid')}{stale}",
        f"tier:       {status.get('tier')}  policy {status.get('policy')}",
        f"fps:        {status.get('fps', 0):.2f}   frames {status.get('frames', 0)}",
        f"pressure:   R={_fmt(status.get('R'))}  thresholds {_fmt(status.get('theta_low'))}"
        f" / {_fmt(status.get('theta_high'))}",
        f"tiers:      {_mix(status.get('tier_counts') or {})}",
        f"drops:      {status.get('dropped', 0)}   stalls {status.get('stalls', 0)}"
        f"   frame errors {status.get('frame_errors', 0)}",
        f"recording:  {rec.get('file') or '-'} ({_size(rec.get('bytes') or 0)})"
        f"{'  DEGRADED: ' + str(rec.get('degraded')) if rec.get('degraded') else ''}",
        f"source:     {status.get('source_state')}  {status.get('source')}   errors {status.get('source_errors', 0)}",
        *([f"            {status['source_waiting']}"] if status.get("source_waiting") else []),
    ]
    rejected = status.get("calibration_rejected")
    if isinstance(rejected, dict):
        lines.insert(
            4,
            f"CALIBRATION REJECTED: {rejected.get('reason')} (device busy); "
            f"using the {rejected.get('kept')} thresholds",
        )
    return "\n".join(lines)


def _fmt(x: Any) -> str:
    return "-" if x is None else f"{x:.3f}"


def _mix(counts: dict[str, Any]) -> str:
    """``NANO 12 (10%), SMALL 88 (73%), ...`` in tier order (a dict's repr is not for people)."""
    total = sum(n for n in counts.values() if isinstance(n, int))
    if not total:
        return "-"
    names = sorted(counts, key=lambda t: TIER_NAMES.index(t) if t in TIER_NAMES else len(TIER_NAMES))
    return ", ".join(f"{t} {counts[t]} ({counts[t] / total:.0%})" for t in names if counts[t])


def _size(n: float) -> str:
    return f"{n / 2**20:.1f} MiB" if n >= 2**20 else f"{n / 1024:.1f} KiB" if n >= 1024 else f"{n} bytes"
