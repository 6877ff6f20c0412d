"""The daemon's status file (``/run/rams/status.json``), written atomically."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

from .atomicfile import write_atomic
from .errors import StatusError
from .tiers import TIER_NAMES

STATUS_NAME = "status.json"
# Fields format_status does arithmetic on: each must be a number (or absent / null).
_NUMBERS = (
    "pid",
    "fps",
    "frames",
    "R",
    "theta_low",
    "theta_high",
    "dropped",
    "stalls",
    "frame_errors",
    "source_errors",
    "updated_unix",
    "status_interval_s",
)


def write_status(runtime_dir: str | os.PathLike[str], status: dict[str, Any]) -> Path:
    path = Path(runtime_dir) / STATUS_NAME
    path.parent.mkdir(parents=True, exist_ok=True)
    data = json.dumps({**status, "updated_unix": time.time()}, indent=1, default=str)
    return write_atomic(path, data.encode(), fsync=False)  # /run is tmpfs; rewritten every few s


def read_status(runtime_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """The status the daemon wrote; FileNotFoundError when there is none, StatusError
    (naming the file and the field) when it is not what the daemon writes."""
    path = Path(runtime_dir) / STATUS_NAME
    try:
        status = json.loads(path.read_bytes())
    except FileNotFoundError:
        raise
    except OSError as exc:
        raise StatusError(f"{path}: cannot read the status file: {exc.strerror or exc}") from None
    except ValueError as exc:  # JSONDecodeError, UnicodeDecodeError
        raise StatusError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(status, dict):
        raise StatusError(f"{path}: expected a JSON object, found {type(status).__name__}")
    rec = status.get("recording", {})
    if not isinstance(rec, dict):
        raise StatusError(f"{path}: recording is {rec!r:.60}, expected an object")
    for key, value in [*((k, status.get(k)) for k in _NUMBERS), ("recording.bytes", rec.get("bytes"))]:
        if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))):
            raise StatusError(f"{path}: {key} is {value!r:.60}, expected a number")
    for key, value in (("recording.degraded", rec.get("degraded")), ("recording.file", rec.get("file"))):
        if value is not None and not isinstance(value, str):
            raise StatusError(f"{path}: {key} is {value!r:.60}, expected a string")
    return status


def format_status(status: dict[str, Any], now: float | None = None) -> str:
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
        f"{'  DEGRADED: ' + rec['degraded'] if rec.get('degraded') else ''}",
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


def _size(n: int) -> str:
    return f"{n / 2**20:.1f} MiB" if n >= 2**20 else f"{n / 1024:.1f} KiB" if n >= 1024 else f"{n} bytes"
