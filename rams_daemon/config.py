"""Typed, immutable configuration loaded from TOML and validated in full.

Every key has a default here; ``etc/rams.toml`` documents them all. A file
only needs the keys it changes. Validation collects every problem (unknown
key, wrong type, out-of-range value) with its key path before raising
:class:`~rams_daemon.errors.ConfigError`.
"""

from __future__ import annotations

import copy
import dataclasses
import ipaddress
import math
import os
import stat
import sys
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from .errors import ConfigError
from .filekind import file_kind

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

DEFAULT_CONFIG_PATH = Path("/etc/rams.toml")
MAX_FILE_BYTES = 1024 * 1024  # a configuration is a few KiB; more is a mistake (or /dev/urandom)
MAX_DEPTH = 16  # tables and arrays; the deepest key is 3 tables down
INT64 = (-(2**63), 2**63 - 1)  # TOML integers are 64-bit; larger ones must be refused
SOURCE_SCHEMES = ("v4l2://", "gst:", "rtsp://", "rtsps://", "file:", "dir:")
# A recording file starts with one chunk holding the schema of every topic and the calibration
# and configuration messages: about 21 KiB before compression with the defaults (a long source
# URI or fallback list adds to it). A limit below that rotates after every message; 64 KiB
# leaves room for a large configuration and for the data chunks written after it.
MIN_FILE_BYTES = 64 * 1024


def _f(
    default: Any,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    path: bool = False,
    why: str = "",
) -> Any:
    """A field with a default, an optional range (``why``: the reason for it, told with a
    value outside it) and a 'resolve as path' flag."""
    meta = {"lo": lo, "hi": hi, "lo_open": lo_open, "path": path, "why": why}
    if isinstance(default, (list, dict)) or dataclasses.is_dataclass(default):
        # a copy per instance: one shared list would let any config change every other one
        return field(default_factory=lambda: copy.deepcopy(default), metadata=meta)
    return field(default=default, metadata=meta)


def _sub(cls: type) -> Any:
    return field(default_factory=cls, metadata={})


@dataclass(frozen=True)
class MonitorConfig:
    hz: float = _f(10.0, lo=0.1, hi=1000.0)
    cpu_source: Literal["system", "external"] = _f("external")
    w_c: float = _f(0.50, lo=0.0, hi=1.0)
    w_m: float = _f(0.25, lo=0.0, hi=1.0)
    w_T: float = _f(0.15, lo=0.0, hi=1.0)
    w_b: float = _f(0.10, lo=0.0, hi=1.0)
    T_min: float = _f(70.0, lo=-50.0, hi=200.0)
    T_max: float = _f(90.0, lo=-50.0, hi=200.0)
    temp_sensor: str = _f("auto")
    thermal_root: str = _f("/sys/class/thermal", path=True)
    battery: Literal["auto", "off"] = _f("auto")
    battery_on_ac: Literal["count", "ignore"] = _f("ignore")
    stall_tolerance: float = _f(2.0, lo=0.0, lo_open=True, hi=100.0)
    throttle: Literal["off", "event", "pressure"] = _f("off")
    throttle_source: str = _f("auto")


@dataclass(frozen=True)
class CalibrationConfig:
    mode: Literal["boot", "cached", "fixed"] = _f("cached")
    n_idle: int = _f(60, lo=2, hi=100000)
    delta_low: float = _f(0.10, lo=0.0, hi=1.0)
    delta_high: float = _f(0.25, lo=0.0, hi=1.0)
    state_file: str = _f("/var/lib/rams/calibration.json", path=True)
    max_age_s: float = _f(0.0, lo=0.0)
    max_std: float = _f(0.05, lo=0.0, hi=1.0)
    retries: int = _f(2, lo=0, hi=100)
    max_theta_high: float = _f(0.95, lo=0.0, lo_open=True, hi=2.0)
    max_r_idle: float = _f(0.75, lo=0.0, lo_open=True, hi=1.0)
    theta_low: float = _f(0.35, lo=0.0, hi=1.0)
    theta_high: float = _f(0.60, lo=0.0, hi=1.0)


@dataclass(frozen=True)
class ModelConfig:
    path: str = _f("", path=True)
    input_size: int = _f(640, lo=32, hi=4096)
    accuracy: float = _f(0.5, lo=0.0, hi=1.0)
    providers: list[str] = _f(["CPUExecutionProvider"])
    fallback_providers: list[str] = _f([])


def _model(name: str, size: int, acc: float) -> Any:
    return field(
        default_factory=lambda: ModelConfig(path=f"/var/lib/rams/models/{name}", input_size=size, accuracy=acc),
        metadata={},
    )


@dataclass(frozen=True)
class ModelsConfig:
    # accuracy: the dev tiers' mAP50 measured by rams models profile (etc/tier-accuracy.json)
    nano: ModelConfig = _model("yolov8n-320.onnx", 320, 0.286)
    small: ModelConfig = _model("yolov8n-416.onnx", 416, 0.319)
    medium: ModelConfig = _model("yolov8n-640.onnx", 640, 0.356)
    accuracy_file: str = _f("", path=True)


@dataclass(frozen=True)
class TensorRTConfig:
    fp16: bool = _f(True)
    engine_cache_dir: str = _f("/var/lib/rams/trt-cache", path=True)
    workspace_mb: int = _f(1024, lo=16, hi=65536)


@dataclass(frozen=True)
class InferenceConfig:
    thread_pool: Literal["global", "per-session"] = _f("per-session")
    intra_op_threads: int = _f(0, lo=0, hi=256)
    inter_op_threads: int = _f(1, lo=0, hi=256)
    allow_spinning: bool = _f(True)
    spin_between_runs: bool = _f(False)
    overlap: bool = _f(False)
    layout: Literal["auto", "letterbox", "fold"] = _f("auto")
    fold_overlap: float = _f(0.10, lo=0.0, hi=0.5)
    conf_threshold: float = _f(0.25, lo=0.0, hi=1.0)
    iou_threshold: float = _f(0.45, lo=0.0, hi=1.0)
    max_detections: int = _f(300, lo=1, hi=100000)
    tensorrt: TensorRTConfig = _sub(TensorRTConfig)


@dataclass(frozen=True)
class ThresholdParams:
    hysteresis: int = _f(3, lo=1, hi=1000)


@dataclass(frozen=True)
class PredictiveParams:
    alpha: float = _f(0.35, lo=0.0, lo_open=True, hi=1.0)


@dataclass(frozen=True)
class AdaptiveParams:
    alpha_min: float = _f(0.10, lo=0.0, lo_open=True, hi=1.0)
    alpha_max: float = _f(0.70, lo=0.0, lo_open=True, hi=1.0)
    sigma_0: float = _f(0.30, lo=0.0, lo_open=True, hi=10.0)
    k: int = _f(15, lo=2, hi=100000)


@dataclass(frozen=True)
class SafetyParams:
    hysteresis: int = _f(3, lo=1, hi=1000)
    window_s: float = _f(0.5, lo=0.0, hi=3600.0)


@dataclass(frozen=True)
class Safety2Params:
    hysteresis: int = _f(3, lo=1, hi=1000)
    window_s: float = _f(0.5, lo=0.0, hi=3600.0)
    area_threshold: float = _f(8000.0, lo=0.0)
    area_ref_width: int = _f(0, lo=0, hi=100000)


@dataclass(frozen=True)
class ProbeParams:
    enabled: bool = _f(False)
    tier: Literal["NANO", "SMALL", "MEDIUM"] = _f("MEDIUM")
    interval_s: float = _f(1.0, lo=0.0, lo_open=True, hi=3600.0)
    adaptive: bool = _f(False)
    max_interval_s: float = _f(3.0, lo=0.0, lo_open=True, hi=3600.0)


@dataclass(frozen=True)
class TrackParams:
    enabled: bool = _f(False)
    iou: float = _f(0.3, lo=0.0, lo_open=True, hi=1.0)
    max_hold_s: float = _f(5.0, lo=0.0, hi=3600.0)


@dataclass(frozen=True)
class DeadlineParams:
    deadline_ms: float = _f(0.0, lo=0.0, hi=1e6)
    alpha: float = _f(0.2, lo=0.0, lo_open=True, hi=1.0)
    retry_s: float = _f(5.0, lo=0.0, lo_open=True, hi=3600.0)


POLICY_NAMES = ("threshold", "predictive", "adaptive", "safety", "safety2", "fixed-nano", "fixed-small", "fixed-medium")
PolicyName = Literal[
    "threshold", "predictive", "adaptive", "safety", "safety2", "fixed-nano", "fixed-small", "fixed-medium"
]


@dataclass(frozen=True)
class PolicyConfig:
    name: PolicyName = _f("safety2")
    vru_conf: float = _f(0.25, lo=0.0, hi=1.0)
    threshold: ThresholdParams = _sub(ThresholdParams)
    predictive: PredictiveParams = _sub(PredictiveParams)
    adaptive: AdaptiveParams = _sub(AdaptiveParams)
    safety: SafetyParams = _sub(SafetyParams)
    safety2: Safety2Params = _sub(Safety2Params)
    probe: ProbeParams = _sub(ProbeParams)
    track: TrackParams = _sub(TrackParams)
    deadline: DeadlineParams = _sub(DeadlineParams)


@dataclass(frozen=True)
class SourceConfig:
    uri: str = _f("v4l2:///dev/video0")
    fallback_uris: list[str] = _f([])
    width: int = _f(0, lo=0, hi=16384)
    height: int = _f(0, lo=0, hi=16384)
    fps: float = _f(0.0, lo=0.0, hi=1000.0)
    fourcc: str = _f("")
    loop: bool = _f(False)
    realtime: bool = _f(True)
    dir_fps: float = _f(10.0, lo=0.0, lo_open=True, hi=1000.0)
    reconnect_initial_s: float = _f(0.5, lo=0.0, lo_open=True, hi=3600.0)
    reconnect_max_s: float = _f(30.0, lo=0.0, lo_open=True, hi=3600.0)
    reconnect_attempts: int = _f(0, lo=0)
    credentials_file: str = _f("")


@dataclass(frozen=True)
class ImagesConfig:
    enabled: bool = _f(False)
    rate_hz: float = _f(1.0, lo=0.0, lo_open=True, hi=1000.0)
    quality: int = _f(80, lo=1, hi=100)
    annotations: bool = _f(False)


@dataclass(frozen=True)
class RecordingConfig:
    enabled: bool = _f(True)
    dir: str = _f("/var/lib/rams/recordings", path=True)
    max_file_bytes: int = _f(
        64 * 1024 * 1024,
        lo=MIN_FILE_BYTES,
        why="every file starts with the schemas of all topics and the calibration and configuration "
        "(about 21 KiB before compression); a smaller limit would start a new file at every message",
    )
    max_file_s: float = _f(600.0, lo=1.0)
    flush_interval_s: float = _f(1.0, lo=0.0, lo_open=True, hi=3600.0)
    fsync_interval_s: float = _f(5.0, lo=0.0, hi=3600.0)
    compression: Literal["zstd", "lz4", "none"] = _f("zstd")
    budget_bytes: int = _f(8 * 1024**3, lo=0)
    min_free_bytes: int = _f(512 * 1024**2, lo=0)
    max_age_days: float = _f(0.0, lo=0.0, hi=36500.0)
    keep_vru_days: float = _f(0.0, lo=0.0, hi=36500.0)
    retry_s: float = _f(5.0, lo=0.0, lo_open=True)
    images: ImagesConfig = _sub(ImagesConfig)


@dataclass(frozen=True)
class LoggingConfig:
    level: Literal["debug", "info", "warning", "error"] = _f("info")
    format: Literal["auto", "json", "console"] = _f("auto")


@dataclass(frozen=True)
class DaemonConfig:
    runtime_dir: str = _f("/run/rams", path=True)
    status_interval_s: float = _f(2.0, lo=0.1, hi=3600.0)


@dataclass(frozen=True)
class LiveConfig:
    enabled: bool = _f(False)
    bind: str = _f("127.0.0.1")
    port: int = _f(8765, lo=0, hi=65535)
    image_rate_hz: float = _f(2.0, lo=0.0, hi=100.0)
    image_quality: int = _f(70, lo=1, hi=100)
    max_clients: int = _f(4, lo=1, hi=64)
    client_queue_kib: int = _f(1024, lo=64, hi=65536)


@dataclass(frozen=True)
class MetricsConfig:
    textfile: str = _f("", path=True)


@dataclass(frozen=True)
class Config:
    monitor: MonitorConfig = _sub(MonitorConfig)
    calibration: CalibrationConfig = _sub(CalibrationConfig)
    models: ModelsConfig = _sub(ModelsConfig)
    inference: InferenceConfig = _sub(InferenceConfig)
    policy: PolicyConfig = _sub(PolicyConfig)
    source: SourceConfig = _sub(SourceConfig)
    recording: RecordingConfig = _sub(RecordingConfig)
    logging: LoggingConfig = _sub(LoggingConfig)
    daemon: DaemonConfig = _sub(DaemonConfig)
    live: LiveConfig = _sub(LiveConfig)
    metrics: MetricsConfig = _sub(MetricsConfig)

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (for recording the effective configuration)."""
        return dataclasses.asdict(self)


# ---------------------------------------------------------------- validation

# Keys that existed once: check-config says what replaced them instead of "unknown key".
_REMOVED_KEYS = {
    "policy.safety2.s_ref": "removed: the area is now in the frame's own pixels, as in the paper; "
    "to carry a threshold tuned on another camera set policy.safety2.area_ref_width "
    "to that camera's frame width (1242 for KITTI), see docs/policies.md",
}

_TYPE_NAMES = {int: "an integer", float: "a number", bool: "true or false", str: "a string"}
_PLURALS = {int: "integers", float: "numbers", bool: "booleans", str: "strings"}


def show(value: Any, limit: int = 60) -> str:
    """``repr`` cut to ``limit`` characters, so a 1 MiB value makes a one-line message."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 200:
        return f"<an integer of about {int(value.bit_length() * math.log10(2)) + 1} digits>"
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _check_scalar(value: Any, tp: Any, key: str, problems: list[str]) -> Any:
    origin = typing.get_origin(tp)
    if origin is Literal:
        choices = typing.get_args(tp)
        if not isinstance(value, str) or value not in choices:
            problems.append(f"{key}: expected one of {', '.join(map(repr, choices))}, got {show(value)}")
            return None
        return value
    if origin is list:
        (item,) = typing.get_args(tp)
        if not isinstance(value, list) or not all(isinstance(v, item) for v in value):
            problems.append(f"{key}: expected a list of {_PLURALS[item]}, got {show(value)}")
            return None
        if any("\0" in v for v in value):
            problems.append(f"{key}: an item contains a NUL character")
            return None
        return list(value)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            problems.append(f"{key}: expected a number, got {type(value).__name__} {show(value)}")
            return None
        if isinstance(value, int) and not INT64[0] <= value <= INT64[1]:
            problems.append(f"{key}: {show(value)} is too large (beyond the 64-bit integer range)")
            return None
        if not math.isfinite(value):
            problems.append(f"{key}: expected a finite number, got {value!r}")
            return None
        return float(value)
    if tp is int and isinstance(value, bool) or not isinstance(value, tp):
        problems.append(f"{key}: expected {_TYPE_NAMES[tp]}, got {type(value).__name__} {show(value)}")
        return None
    if tp is int and not INT64[0] <= value <= INT64[1]:
        problems.append(f"{key}: {show(value)} is too large (beyond the 64-bit integer range)")
        return None
    if tp is str and "\0" in value:
        problems.append(f"{key}: contains a NUL character: {show(value)}")
        return None
    return value


def _check_range(value: Any, meta: Mapping[str, Any], key: str, problems: list[str]) -> bool:
    lo, hi = meta.get("lo"), meta.get("hi")
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        return True
    too_low = lo is not None and (value <= lo if meta.get("lo_open") else value < lo)
    too_high = hi is not None and value > hi
    if too_low or too_high:
        left = "(" if meta.get("lo_open") else "["
        lo_s = "-inf" if lo is None else f"{lo:g}"
        hi_s = "inf" if hi is None else f"{hi:g}"
        why = f": {meta['why']}" if meta.get("why") else ""
        problems.append(f"{key}: {show(value)} is out of range, expected a value in {left}{lo_s}, {hi_s}]{why}")
        return False
    return True


def check_value(
    value: Any, tp: Any, key: str, problems: list[str], *, lo: float | None = None, hi: float | None = None
) -> Any:
    """Validate one value read back from a file (state file, recording) by the config's rules.

    Returns the checked value, or None after appending the problem to ``problems``.
    """
    checked = _check_scalar(value, tp, key, problems)
    if checked is None or not _check_range(checked, {"lo": lo, "hi": hi}, key, problems):
        return None
    return checked


def _build(cls: type, data: Any, prefix: str, base_dir: Path | None, problems: list[str], base: Any = None) -> Any:
    """Validate ``data`` into ``cls``; keys it lacks keep their values from ``base``.

    ``base`` is the parent's default for this table (so ``[models.nano]`` with
    only ``path`` keeps NANO's own ``input_size``), else ``cls()``.
    """
    base = cls() if base is None else base
    if not isinstance(data, dict):
        problems.append(f"{prefix.rstrip('.') or '<root>'}: expected a table, got {type(data).__name__}")
        return base
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in data:
        if prefix + key in _REMOVED_KEYS:
            problems.append(f"{prefix}{key}: {_REMOVED_KEYS[prefix + key]}")
        elif key not in fields:
            problems.append(f"{prefix}{repr(key)[1:-1][:60]}: unknown key (valid keys: {', '.join(fields)})")
    kwargs: dict[str, Any] = {}
    for name, fld in fields.items():
        if name not in data:
            continue
        key, tp, value = prefix + name, hints[name], data[name]
        if isinstance(tp, type) and dataclasses.is_dataclass(tp):
            kwargs[name] = _build(tp, value, key + ".", base_dir, problems, getattr(base, name))
            continue
        checked = _check_scalar(value, tp, key, problems)
        if checked is None or not _check_range(checked, fld.metadata, key, problems):
            continue
        if fld.metadata.get("path") and checked and base_dir is not None:
            checked = (
                str((base_dir / os.path.expanduser(checked)).resolve())
                if not os.path.isabs(os.path.expanduser(checked))
                else os.path.expanduser(checked)
            )
        kwargs[name] = checked
    return dataclasses.replace(base, **kwargs)


def _cross_checks(cfg: Config, problems: list[str]) -> None:
    mon = cfg.monitor
    total = mon.w_c + mon.w_m + mon.w_T + mon.w_b
    if abs(total - 1.0) > 1e-6:
        problems.append(f"monitor.w_c+w_m+w_T+w_b: weights must sum to 1.0, got {total:g}")
    if mon.T_min >= mon.T_max:
        problems.append(f"monitor.T_max: must be above monitor.T_min ({mon.T_min:g}), got {mon.T_max:g}")
    cal = cfg.calibration
    if cal.delta_low >= cal.delta_high:
        problems.append(
            f"calibration.delta_high: must be above calibration.delta_low ({cal.delta_low:g}), got {cal.delta_high:g}"
        )
    if cal.theta_low >= cal.theta_high:
        problems.append(
            f"calibration.theta_high: must be above calibration.theta_low ({cal.theta_low:g}), got {cal.theta_high:g}"
        )
    ad = cfg.policy.adaptive
    if ad.alpha_min > ad.alpha_max:
        problems.append(
            f"policy.adaptive.alpha_max: must be at least alpha_min ({ad.alpha_min:g}), got {ad.alpha_max:g}"
        )
    pr = cfg.policy.probe
    if pr.adaptive and pr.max_interval_s < pr.interval_s:
        problems.append(
            f"policy.probe.max_interval_s: must be at least policy.probe.interval_s "
            f"({pr.interval_s:g}), got {pr.max_interval_s:g}"
        )
    rec = cfg.recording
    if rec.keep_vru_days and not rec.max_age_days:
        problems.append(
            "recording.keep_vru_days: needs recording.max_age_days > 0 (without an age limit "
            "every file is kept until the byte budget needs its space)"
        )
    elif rec.keep_vru_days and rec.keep_vru_days < rec.max_age_days:
        problems.append(
            f"recording.keep_vru_days: must be 0 or at least recording.max_age_days "
            f"({rec.max_age_days:g}): VRU files are kept longer, got {rec.keep_vru_days:g}"
        )
    src = cfg.source
    if src.reconnect_initial_s > src.reconnect_max_s:
        problems.append("source.reconnect_max_s: must be at least source.reconnect_initial_s")
    cred = src.credentials_file
    if cred and not (os.path.isabs(cred) or cred.startswith("$")):
        problems.append(
            f"source.credentials_file: expected an absolute path (or one from $CREDENTIALS_DIRECTORY), got {show(cred)}"
        )
    for key, uri in [("source.uri", src.uri)] + [
        (f"source.fallback_uris[{i}]", u) for i, u in enumerate(src.fallback_uris)
    ]:
        problem = source_uri_problem(uri)
        if problem:
            problems.append(f"{key}: {problem}")
    spec = mon.temp_sensor
    if spec not in ("auto", "none") and not spec.startswith(("psutil:", "sysfs:")):
        problems.append(f"monitor.temp_sensor: expected auto, none, psutil:NAME or sysfs:TYPE, got {spec!r}")
    spec = mon.throttle_source
    if spec not in ("auto", "none", "vcgencmd") and not spec.startswith("sysfs:"):
        problems.append(f"monitor.throttle_source: expected auto, none, vcgencmd or sysfs:PATH, got {spec!r}")
    for tier in ("nano", "small", "medium"):
        model = getattr(cfg.models, tier)
        if not model.providers:
            problems.append(f"models.{tier}.providers: at least one execution provider is required")
    _sink_checks(cfg, problems)


def _sink_checks(cfg: Config, problems: list[str]) -> None:
    """[live] and [metrics]: an address the server can bind, the optional package, a .prom name."""
    live = cfg.live
    try:
        ipaddress.ip_address(live.bind)
    except ValueError:
        if live.bind != "localhost":
            problems.append(
                f"live.bind: expected an IP address (127.0.0.1, ::1, or 0.0.0.0 for every "
                f"interface) or localhost, got {show(live.bind)}"
            )
    if live.enabled:
        try:
            import foxglove  # noqa: F401  (the live view's WebSocket server)
            import websockets  # noqa: F401  (and the relay in front of it)
        except ImportError:
            problems.append(
                "live.enabled: the live view needs the foxglove-sdk and websockets packages, which are not "
                "installed: pip install 'rams-daemon[live]' (or set live.enabled = false)"
            )
    if cfg.metrics.textfile and not cfg.metrics.textfile.endswith(".prom"):
        problems.append(
            f"metrics.textfile: node_exporter's textfile collector reads only *.prom files, "
            f"got {show(cfg.metrics.textfile)}"
        )


def source_uri_problem(uri: str) -> str | None:
    """Why ``uri`` cannot name a frame source (None when it can): an empty or unknown scheme
    is a configuration error, found by check-config rather than at start-up."""
    scheme = next((s for s in SOURCE_SCHEMES if uri.startswith(s)), None)
    if scheme is None:
        return f"unsupported source {show(uri)} (expected {', '.join(s + '...' for s in SOURCE_SCHEMES)})"
    if not uri[len(scheme) :].strip():
        return f"{show(uri)} names no device, pipeline, file or directory after {scheme!r}"
    return None


def _depth(data: Any) -> int:
    """Nesting depth of tables and arrays, without recursion (a crafted file nests thousands)."""
    deepest, stack = 0, [(data, 0)]
    while stack:
        node, depth = stack.pop()
        if isinstance(node, (dict, list)):
            deepest = max(deepest, depth + 1)
            if deepest > MAX_DEPTH:
                break
            stack.extend((v, depth + 1) for v in (node.values() if isinstance(node, dict) else node))
    return deepest


# ---------------------------------------------------------------- overrides


def parse_override(text: str) -> tuple[list[str], Any]:
    """Parse ``key.path=value``; the value is read as TOML, else taken as a string."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key or any(not part for part in key.split(".")):
        raise ConfigError("--set", [f"{text!r}: expected key.path=value"])
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except (ValueError, RecursionError):  # not TOML (or absurd TOML): take it as a string
        value = raw.strip()
    return key.split("."), value


def apply_overrides(data: dict[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """Return a copy of ``data`` with each ``key.path=value`` override set."""
    out = copy.deepcopy(data)
    for text in overrides:
        parts, value = parse_override(text)
        node = out
        for part in parts[:-1]:
            nxt = node.setdefault(part, {})
            if not isinstance(nxt, dict):
                raise ConfigError("--set", [f"{'.'.join(parts)}: {part!r} is not a table"])
            node = nxt
        node[parts[-1]] = value
    return out


# ---------------------------------------------------------------- loading


def resolve_config_path(path: str | os.PathLike[str] | None) -> Path | None:
    """Explicit path, else ``$RAMS_CONFIG``, else ``/etc/rams.toml`` if it exists."""
    if path is not None:
        return Path(path)
    env = os.environ.get("RAMS_CONFIG")
    if env:
        return Path(env)
    return DEFAULT_CONFIG_PATH if DEFAULT_CONFIG_PATH.exists() else None


def config_from_dict(data: dict[str, Any], source: str = "<dict>", base_dir: Path | None = None) -> Config:
    """Validate plain data into a :class:`Config`; raise ConfigError listing every problem."""
    problems: list[str] = []
    if _depth(data) > MAX_DEPTH:
        raise ConfigError(source, [f"tables or arrays nested more than {MAX_DEPTH} levels deep"])
    cfg: Config = _build(Config, data, "", base_dir, problems)
    if not problems:
        _cross_checks(cfg, problems)
    if not problems and cfg.models.accuracy_file:
        cfg = _measured_accuracies(cfg, data, problems)
    if problems:
        raise ConfigError(source, problems)
    return cfg


def _measured_accuracies(cfg: Config, data: dict[str, Any], problems: list[str]) -> Config:
    """Each tier's accuracy from ``models.accuracy_file``, unless the file sets ``models.<tier>.accuracy`` itself."""
    from .tier_profile import read_accuracies

    models = cfg.models
    tiers = {f.name: getattr(models, f.name) for f in dataclasses.fields(models) if f.name != "accuracy_file"}
    measured, found = read_accuracies(models.accuracy_file, {k: (m.path, m.input_size) for k, m in tiers.items()})
    problems += found
    given = data.get("models", {})
    updated = {
        k: dataclasses.replace(m, accuracy=measured[k])
        for k, m in tiers.items()
        if k in measured and "accuracy" not in given.get(k, {})
    }
    return dataclasses.replace(cfg, models=dataclasses.replace(models, **updated))


def load_config(path: str | os.PathLike[str] | None = None, overrides: Sequence[str] = ()) -> Config:
    """Load, override and validate the configuration.

    ``path`` None means ``$RAMS_CONFIG`` or ``/etc/rams.toml`` (defaults when
    neither exists). Relative paths inside the file resolve against the
    file's directory.
    """
    resolved = resolve_config_path(path)
    data: dict[str, Any] = {}
    base_dir: Path | None = None
    source = "<defaults>"
    if resolved is not None:
        source = str(resolved)
        data = parse_toml(read_small_file(resolved), source)
        base_dir = resolved.resolve().parent
    if overrides:
        data = apply_overrides(data, overrides)
        source += " (with --set overrides)"
    return config_from_dict(data, source, base_dir or Path.cwd())


def read_small_file(path: str | os.PathLike[str]) -> bytes:
    """The bytes of a configuration or state file, refusing what is not a small regular file.

    Opened non-blocking so a FIFO cannot hang the reader; a device, a directory or
    a file over MAX_FILE_BYTES is refused instead of read forever (/dev/urandom).
    /dev/null reads as empty (the usual "no configuration").
    """
    source = str(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC | getattr(os, "O_NOCTTY", 0))
    except FileNotFoundError:
        raise ConfigError(source, ["file not found"]) from None
    except (OSError, ValueError) as exc:  # ValueError: a NUL in the path
        raise ConfigError(source, [f"cannot read: {getattr(exc, 'strerror', None) or exc}"]) from None
    try:
        st = os.fstat(fd)
        if stat.S_ISCHR(st.st_mode) and os.path.exists(os.devnull) and st.st_rdev == os.stat(os.devnull).st_rdev:
            return b""
        if not stat.S_ISREG(st.st_mode):
            kind = file_kind(st.st_mode)
            raise ConfigError(source, [f"is {kind}, not a regular file"])
        with os.fdopen(os.dup(fd), "rb") as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ConfigError(source, [f"cannot read: {exc.strerror}"]) from None
    finally:
        os.close(fd)
    if len(raw) > MAX_FILE_BYTES:
        raise ConfigError(source, [f"larger than {MAX_FILE_BYTES // 1024} KiB; a configuration file is a few KiB"])
    return raw


def parse_toml(raw: bytes, source: str) -> dict[str, Any]:
    """TOML to plain data; every parser failure (bad UTF-8, syntax, a 5,000-digit
    integer, thousands of nested brackets) becomes a ConfigError naming the file."""
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(source, [f"not valid UTF-8 (byte {exc.start})"]) from None
    try:
        data: dict[str, Any] = tomllib.loads(text)
        return data
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(source, [f"not valid TOML: {exc}"]) from None
    except ValueError as exc:  # e.g. int() refusing more than 4300 digits
        raise ConfigError(source, [f"not valid TOML: {str(exc)[:120]}"]) from None
    except RecursionError:
        raise ConfigError(source, ["not valid TOML: nested too deeply"]) from None
