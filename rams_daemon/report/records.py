"""What the report accepts: RAMS recordings only, and only records that match their layout.

A recording may be damaged or crafted. Every record the report reads is decoded
and checked here, field by field, against docs/recording.md; one that does not
match is skipped and counted (``BadRecord``) instead of crashing the report or,
worse, silently bending its figures (a tier ``"XYZ"`` scored as accuracy 0, a
latency ``"20"`` parsed as 20 ms).
"""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path
from typing import Any, Callable

from ..errors import DataError, NoInputError
from ..recording import schemas

TIERS = ("NANO", "SMALL", "MEDIUM")
MAX_LATENCY_MS = 1e6  # also the top of the report's latency histogram
MAX_NS = 2**63 - 1  # MCAP timestamps are uint64; RAMS writes signed nanoseconds since the epoch
MCAP_MAGIC = b"\x89MCAP0\r\n"
HEADER_OPCODE = 0x01
MAX_HEADER_BYTES = 1 << 20


class BadRecord(DataError):
    """One record does not match the RAMS layout; the report skips it and counts it."""


def require_rams_recording(path: Path) -> None:
    """Refuse anything but an MCAP file whose Header names the ``rams`` profile.

    Reads the magic and the Header record by hand, bounded, so random bytes
    cannot make the reader allocate a claimed multi-gigabyte record.
    """
    try:
        with open(path, "rb") as fh:
            head = fh.read(len(MCAP_MAGIC) + 9)
            if len(head) < len(MCAP_MAGIC) + 9 or not head.startswith(MCAP_MAGIC):
                raise DataError(f"{path}: not a RAMS recording (not an MCAP file)")
            opcode, length = struct.unpack_from("<BQ", head, len(MCAP_MAGIC))
            if opcode != HEADER_OPCODE or not 4 <= length <= MAX_HEADER_BYTES:
                raise DataError(f"{path}: not a RAMS recording (no MCAP header record)")
            body = fh.read(length)
    except OSError as exc:
        raise NoInputError(f"{path}: cannot read: {exc.strerror or exc}") from None
    (n,) = struct.unpack_from("<I", body) if len(body) >= 4 else (None,)
    if n is None or 4 + n > len(body):
        raise DataError(f"{path}: not a RAMS recording (truncated MCAP header)")
    profile = body[4:4 + n].decode("utf-8", "replace")
    if profile != schemas.PROFILE:
        raise DataError(f"{path}: not a RAMS recording (MCAP profile {profile!r}, expected {schemas.PROFILE!r})")


# ----------------------------------------------------------------- field checks
def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _bad(topic: str, field: str, value: Any, want: str) -> BadRecord:
    return BadRecord(f"{topic}: {field} = {_show(value)} is not {want}")


def _need(topic: str, d: dict, key: str) -> Any:
    if key not in d:
        raise BadRecord(f"{topic}: {key} is missing")
    return d[key]


def _int(topic: str, field: str, v: Any, lo: int = -MAX_NS, hi: int = MAX_NS) -> int:
    if type(v) is not int or not lo <= v <= hi:
        raise _bad(topic, field, v, f"an integer in [{lo}, {hi}]")
    return v


def _real(topic: str, field: str, v: Any, lo: float = -math.inf, hi: float = math.inf) -> float:
    # NaN fails both comparisons; bool is an int in Python but not a number in JSON
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not (lo <= v <= hi and math.isfinite(v)):
        want = "a finite number" if (lo, hi) == (-math.inf, math.inf) else f"a number in [{lo:g}, {hi:g}]"
        raise _bad(topic, field, v, want)
    return float(v)


def _str(topic: str, field: str, v: Any) -> str:
    if not isinstance(v, str):
        raise _bad(topic, field, v, "a string")
    return v


def _bool(topic: str, field: str, v: Any) -> bool:
    if not isinstance(v, bool):
        raise _bad(topic, field, v, "true or false")
    return v


def _obj(topic: str, field: str, v: Any) -> dict:
    if not isinstance(v, dict):
        raise _bad(topic, field, v, "an object")
    return v


def _list(topic: str, field: str, v: Any) -> list:
    if not isinstance(v, list):
        raise _bad(topic, field, v, "an array")
    return v


def _box(topic: str, field: str, v: Any) -> None:
    if not isinstance(v, list) or len(v) != 4:
        raise _bad(topic, field, v, "an array of 4 numbers")
    for i, x in enumerate(v):
        _real(topic, f"{field}[{i}]", x)


# ----------------------------------------------------------------- topics
def _inference(t: str, d: dict) -> None:
    _int(t, "seq", _need(t, d, "seq"))
    _str(t, "source", _need(t, d, "source"))
    _str(t, "policy", _need(t, d, "policy"))
    if _need(t, d, "tier") not in TIERS:
        raise _bad(t, "tier", d["tier"], "one of " + ", ".join(TIERS))
    if "capture_ns" in d:
        _int(t, "capture_ns", d["capture_ns"], 0)
    if d.get("R") is not None:
        _real(t, "R", d["R"])
    for key in ("stalled", "vru", "probe"):
        if key in d:
            _bool(t, key, d[key])
    lat = _obj(t, "latency_ms", d.get("latency_ms", {}))
    for part in ("pre", "infer", "post"):
        if part in lat:
            _real(t, f"latency_ms.{part}", lat[part], 0.0, MAX_LATENCY_MS)
    for i, det in enumerate(_list(t, "detections", d.get("detections", []))):
        det = _obj(t, f"detections[{i}]", det)
        _str(t, f"detections[{i}].label", _need(t, det, "label"))
        _real(t, f"detections[{i}].conf", _need(t, det, "conf"), 0.0, 1.0)
        _box(t, f"detections[{i}].box", _need(t, det, "box"))


def _ground_truth(t: str, d: dict) -> None:
    _int(t, "seq", _need(t, d, "seq"))
    for i, o in enumerate(_list(t, "objects", _need(t, d, "objects"))):
        o = _obj(t, f"objects[{i}]", o)
        _str(t, f"objects[{i}].label", _need(t, o, "label"))
        _box(t, f"objects[{i}].box", _need(t, o, "box"))
        if "ignore" in o:
            _bool(t, f"objects[{i}].ignore", o["ignore"])


def _config(t: str, d: dict) -> None:
    cfg = _obj(t, "config", _need(t, d, "config"))
    models = _obj(t, "config.models", cfg.get("models", {}))
    for tier in TIERS:
        m = _obj(t, f"config.models.{tier.lower()}", models.get(tier.lower(), {}))
        if "accuracy" in m:
            _real(t, f"config.models.{tier.lower()}.accuracy", m["accuracy"], 0.0, 1.0)
    policy = _obj(t, "config.policy", cfg.get("policy", {}))
    if "vru_conf" in policy:
        _real(t, "config.policy.vru_conf", policy["vru_conf"], 0.0, 1.0)


def _event(t: str, d: dict) -> None:
    if d.get("kind") == "dropped-frames":
        detail = _obj(t, "detail", d.get("detail", {}))
        if "count" in detail:
            _int(t, "detail.count", detail["count"], 0)


CHECKS: dict[str, Callable[[str, dict], None]] = {
    schemas.INFERENCE: _inference, schemas.GROUND_TRUTH: _ground_truth,
    schemas.CONFIG: _config, schemas.EVENTS: _event,
}


def decode(topic: str, data: bytes) -> dict:
    """The checked JSON object of one record on a topic in ``CHECKS``; raises BadRecord."""
    try:
        d = json.loads(data)
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise BadRecord(f"{topic}: not JSON ({type(exc).__name__})") from None
    if not isinstance(d, dict):
        raise BadRecord(f"{topic}: not a JSON object")
    CHECKS[topic](topic, d)
    return d
