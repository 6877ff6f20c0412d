"""The configuration's schema: every key with its default, range, unit and meaning; the checks across keys.

A file only needs the keys it changes. etc/rams.toml and docs/configuration.md
are generated from the keys' own descriptions (config_doc.py), so the
documentation cannot drift from what is checked. Validation (typedtoml.py)
collects every problem (unknown key, wrong type, out-of-range value) with its
key path before raising :class:`~rams_daemon.errors.ConfigError`.
"""

from __future__ import annotations

import dataclasses
import ipaddress
import os
import typing
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from .errors import ConfigError
from .tiers import TierName
from .typedtoml import (
    MAX_DEPTH,
    apply_overrides,
    build,
    depth,
    parse_toml,
    read_small_file,
    setting,
    show,
    table,
)

DEFAULT_CONFIG_PATH = Path("/etc/rams.toml")
# What the offline tools (replay, cache, sweep) read without --config: an empty document, i.e. the
# built-in defaults, so an analysis does not depend on whichever device configuration the machine has.
NO_CONFIG_FILE = "/dev/null"
SOURCE_SCHEMES = ("v4l2://", "gst:", "rtsp://", "rtsps://", "file:", "dir:")
# A recording file starts with one chunk holding the schema of every topic and the calibration
# and configuration messages: about 21 KiB before compression with the defaults (a long source
# URI or fallback list adds to it). A limit below that rotates after every message; 64 KiB
# leaves room for a large configuration and for the data chunks written after it.
MIN_FILE_BYTES = 64 * 1024


@dataclass(frozen=True)
class MonitorConfig:
    """The pressure monitor: R(t) = w_c*c + w_m*m + w_T*T + w_b*(1-b), sampled at hz."""

    hz: float = setting(
        10.0,
        lo=0.1,
        hi=1000.0,
        unit="Hz",
        doc="Pressure-monitor sampling rate.",
    )
    cpu_source: Literal["system", "external"] = setting(
        "external",
        doc='CPU signal c: "system" (psutil system-wide, the paper\'s choice) or "external" (system minus this '
        "process's own share, so RAMS's own inference does not push it down a tier; docs/architecture.md).",
    )
    w_c: float = setting(
        0.50,
        lo=0.0,
        hi=1.0,
        doc="Weights of R = w_c*c + w_m*m + w_T*That + w_b*(1-b). Each in [0, 1]; they must sum to 1. An "
        "unavailable signal's weight is added to w_c.",
    )
    w_m: float = setting(0.25, lo=0.0, hi=1.0)
    w_T: float = setting(0.15, lo=0.0, hi=1.0)
    w_b: float = setting(0.10, lo=0.0, hi=1.0)
    T_min: float = setting(
        70.0,
        lo=-50.0,
        hi=200.0,
        unit="deg C",
        doc="Temperature normalisation That = clip((T - T_min)/(T_max - T_min), 0, 1). T_min < T_max.",
    )
    T_max: float = setting(90.0, lo=-50.0, hi=200.0)
    temp_sensor: str = setting(
        "auto",
        doc='Temperature sensor: "auto" (psutil cpu_thermal/coretemp/k10temp, then sysfs CPU zones), "none", '
        '"psutil:NAME" or "sysfs:ZONE_TYPE".',
    )
    thermal_root: str = setting(
        "/sys/class/thermal",
        path=True,
        doc="sysfs thermal root used by the sysfs fallback.",
    )
    battery: Literal["auto", "off"] = setting(
        "auto",
        doc='Battery signal: "auto" (psutil, when a battery exists) or "off".',
    )
    battery_on_ac: Literal["count", "ignore"] = setting(
        "ignore",
        doc='On AC power: "ignore" (battery unavailable, weight to w_c) or "count".',
    )
    stall_tolerance: float = setting(
        2.0,
        lo=0.0,
        lo_open=True,
        hi=100.0,
        unit="polling intervals",
        doc="The monitor counts as stalled when its newest sample is older than stall_tolerance / hz seconds; "
        "the controller then runs MEDIUM. A healthy sample ages to one interval just before the next one "
        'arrives, so 2.0 means "no new sample for more than one interval past the one expected".',
    )
    throttle: Literal["off", "event", "pressure"] = setting(
        "off",
        doc="Raspberry Pi firmware throttling flags (under-voltage, frequency capping, thermal throttling): "
        '"off", "event" (recorded on /rams/events when they change) or "pressure" (events, and while '
        "throttled now T counts as T_max).",
    )
    throttle_source: str = setting(
        "auto",
        doc='Where the flags come from: "auto" (sysfs get_throttled, then vcgencmd), "vcgencmd", "sysfs:PATH" '
        'or "none".',
    )


@dataclass(frozen=True)
class CalibrationConfig:
    """Idle calibration of the switching thresholds theta_low / theta_high (docs/systemd.md)."""

    mode: Literal["boot", "cached", "fixed"] = setting(
        "cached",
        doc='"cached" (calibrate once, on the first start of this host, then reuse the saved result; `rams '
        'calibrate` re-measures on purpose), "boot" (calibrate at every start) or "fixed" '
        "(theta_low/theta_high below).",
    )
    n_idle: int = setting(
        60,
        lo=2,
        hi=100000,
        doc="Idle samples at monitor.hz after one discarded warm-up sample.",
    )
    delta_low: float = setting(
        0.10,
        lo=0.0,
        hi=1.0,
        doc="theta_low = R_idle + delta_low; theta_high = R_idle + delta_high. delta_low < delta_high.",
    )
    delta_high: float = setting(0.25, lo=0.0, hi=1.0)
    state_file: str = setting(
        "/var/lib/rams/calibration.json",
        path=True,
        doc="Where the calibration result is persisted (JSON).",
    )
    max_age_s: float = setting(
        0.0,
        lo=0.0,
        unit="s",
        doc='"cached" mode: maximum age of a reused result; 0 = it never expires (the paper calibrates once '
        "at deployment).",
    )
    max_std: float = setting(
        0.05,
        lo=0.0,
        hi=1.0,
        doc="An idle sample whose standard deviation exceeds this means the device was not idle: calibration "
        "is retried.",
    )
    retries: int = setting(
        2,
        lo=0,
        hi=100,
        doc="Retries when the idle sample is too noisy (the last attempt is then judged by max_theta_high / "
        "max_r_idle).",
    )
    max_theta_high: float = setting(
        0.95,
        lo=0.0,
        lo_open=True,
        hi=2.0,
        doc="A measured result with theta_high >= max_theta_high or R_idle >= max_r_idle was taken on a busy "
        "device (NANO unreachable): it is refused, the previous valid result is kept (else "
        'theta_low/theta_high below are used) and a "calibration-rejected" event is recorded.',
    )
    max_r_idle: float = setting(0.75, lo=0.0, lo_open=True, hi=1.0)
    theta_low: float = setting(
        0.35,
        lo=0.0,
        hi=1.0,
        doc='"fixed" mode thresholds, and the fallback when no valid calibration exists. theta_low < theta_high.',
    )
    theta_high: float = setting(0.60, lo=0.0, hi=1.0)


@dataclass(frozen=True)
class ModelConfig:
    """One detector tier: its ONNX file, input size, SWAS weight and execution providers."""

    path: str = setting(
        "",
        path=True,
        doc="ONNX file (YOLOv8 contract: [1,3,S,S] RGB in [0,1] -> [1,4+C,N]).",
    )
    input_size: int = setting(
        640,
        lo=32,
        hi=4096,
        doc="Square input size S in pixels; must match the model.",
    )
    accuracy: float = setting(
        0.5,
        lo=0.0,
        hi=1.0,
        doc="Accuracy a_i, the tier's weight in SWAS: its mAP50 over KITTI's Car, Pedestrian and Cyclist "
        "boxes. The defaults are the dev tiers' measured by `rams models profile` on 375 KITTI frames "
        'with layout "auto" (etc/tier-accuracy.json); measure your own tiers the same way.',
    )
    providers: list[str] = setting(
        ["CPUExecutionProvider"],
        doc="ONNX Runtime execution providers, in order. A missing one is a start-up error unless "
        "fallback_providers names ones that exist.",
    )
    fallback_providers: list[str] = setting([])


def _model(name: str, size: int, acc: float) -> Any:
    return field(
        default_factory=lambda: ModelConfig(path=f"/var/lib/rams/models/{name}", input_size=size, accuracy=acc),
        metadata={},
    )


@dataclass(frozen=True)
class ModelsConfig:
    """One table per tier, ordered by cost NANO < SMALL < MEDIUM. The dev tier set is one YOLOv8n at 320/416/640 px;
    put yolov8s/yolov8m here on a real device.
    """

    # accuracy: the dev tiers' mAP50 measured by rams models profile (etc/tier-accuracy.json)
    nano: ModelConfig = _model("yolov8n-320.onnx", 320, 0.286)
    small: ModelConfig = _model("yolov8n-416.onnx", 416, 0.319)
    medium: ModelConfig = _model("yolov8n-640.onnx", 640, 0.356)
    accuracy_file: str = setting(
        "",
        path=True,
        doc="A tier-accuracy file written by `rams models profile --labels DIR --out FILE` (JSON): each "
        "tier's accuracy comes from it unless the tier's table below sets accuracy itself. Refused when "
        'it was measured with another model file name or input size. "" = none.',
    )


@dataclass(frozen=True)
class TensorRTConfig:
    """Options of TensorrtExecutionProvider (Jetson); ignored unless a tier lists it."""

    fp16: bool = setting(
        True,
        doc="Build FP16 engines.",
    )
    engine_cache_dir: str = setting(
        "/var/lib/rams/trt-cache",
        path=True,
        doc="Engine cache root; each engine lives in a sub-directory keyed by TensorRT version, model sha256, "
        "input size and precision, so a JetPack upgrade or a new model rebuilds instead of reusing.",
    )
    workspace_mb: int = setting(
        1024,
        lo=16,
        hi=65536,
        unit="MiB",
        doc="Builder workspace.",
    )


@dataclass(frozen=True)
class InferenceConfig:
    """How every tier runs: ONNX Runtime's threads, the input layout, the detection thresholds."""

    thread_pool: Literal["global", "per-session"] = setting(
        "per-session",
        doc='ONNX Runtime thread pools: "per-session" (each tier its own pool; spinning set by the two keys '
        'below; what TensorRT/CUDA sessions need) or "global" (one process-wide pool shared by all tiers, '
        "sized by the two keys below; ORT's Python API always lets it spin: faster on an idle CPU, more "
        "CPU seconds per frame and slower under contention; docs/benchmarks.md).",
    )
    intra_op_threads: int = setting(
        0,
        lo=0,
        hi=256,
        doc="Intra-op threads (of each session's pool, or of the global pool); 0 = ORT default (one per "
        "physical core).",
    )
    inter_op_threads: int = setting(
        1,
        lo=0,
        hi=256,
        doc="Inter-op threads; 0 = ORT default.",
    )
    allow_spinning: bool = setting(
        True,
        doc='Per-session pools (ignored with thread_pool = "global"): let worker threads spin while they wait '
        "for work inside a run (fast hand-offs: 3-9 % off each run).",
    )
    spin_between_runs: bool = setting(
        False,
        doc="Keep spinning after a run returns (ORT's own default; session.force_spinning_stop = 0): burns "
        "CPU between frames and, with tiers interleaving, steals the cores of the next tier (1.9-2.2x "
        "slower).",
    )
    overlap: bool = setting(
        False,
        doc="Overlap (rams run, rams replay): letterbox frame n+1 on a worker thread and record on another "
        "while frame n runs (rams_daemon/prefetch.py). Measured no gain on 2 cores, where the worker "
        "takes the core session.run needs; for devices with a core ORT leaves idle (e.g. intra_op_threads "
        "= cores - 1; raspi/README.md says what to measure).",
    )
    layout: Literal["auto", "letterbox", "fold"] = setting(
        "auto",
        doc='Input layout: how a frame becomes the square tier input. "letterbox": the whole frame scaled to '
        'fit, the rest padded (a 1242x375 KITTI frame fills 30 % of the input). "fold": the frame cut '
        "into 2 or 3 vertical strips that share fold_overlap of the width, stacked top to bottom and "
        "letterboxed together (KITTI: 2 strips, input scale 0.85 instead of 0.52 at 640 px, the same "
        'session.run); boxes come back in frame pixels, objects cut by a strip edge are merged. "auto": '
        "the number of strips (1, 2 or 3) that gives the largest input scale for the frame's geometry, "
        "chosen once per geometry (4:3 and 16:9 cameras keep 1 strip, i.e. the letterbox). "
        "docs/architecture.md, docs/benchmarks.md.",
    )
    fold_overlap: float = setting(
        0.10,
        lo=0.0,
        hi=0.5,
        doc="Share of the frame width that neighbouring strips have in common, so an object on the cut is "
        "whole in at least one strip. Measured on 375 KITTI frames: 0.05 to 0.20 agree within the "
        "confidence interval, 0 loses objects on the cut (docs/benchmarks.md).",
    )
    conf_threshold: float = setting(
        0.25,
        lo=0.0,
        hi=1.0,
        doc="Detection confidence floor.",
    )
    iou_threshold: float = setting(
        0.45,
        lo=0.0,
        hi=1.0,
        doc="Class-aware NMS IoU threshold.",
    )
    max_detections: int = setting(
        300,
        lo=1,
        hi=100000,
        doc="At most this many detections per frame.",
    )
    tensorrt: TensorRTConfig = table(TensorRTConfig)


@dataclass(frozen=True)
class ThresholdParams:
    """The threshold policy (the paper's Algorithm 1)."""

    hysteresis: int = setting(
        3,
        lo=1,
        hi=1000,
        doc="Hysteresis W: monitor samples that must disagree with the committed tier before it changes.",
    )


@dataclass(frozen=True)
class PredictiveParams:
    """The predictive policy: thresholds on an EWMA of R."""

    alpha: float = setting(
        0.35,
        lo=0.0,
        lo_open=True,
        hi=1.0,
        doc="EWMA factor: Rhat(t) = alpha*R(t) + (1-alpha)*Rhat(t-1).",
    )


@dataclass(frozen=True)
class AdaptiveParams:
    """The adaptive policy: an EWMA whose factor follows R's recent spread."""

    alpha_min: float = setting(
        0.10,
        lo=0.0,
        lo_open=True,
        hi=1.0,
        doc="alpha(t) = alpha_min + (alpha_max - alpha_min) * clip(sigma_K / sigma_0, 0, 1). alpha_min <= alpha_max.",
    )
    alpha_max: float = setting(0.70, lo=0.0, lo_open=True, hi=1.0)
    sigma_0: float = setting(
        0.30,
        lo=0.0,
        lo_open=True,
        hi=10.0,
        unit="R",
        doc="The standard deviation of R at which alpha(t) reaches alpha_max.",
    )
    k: int = setting(
        15,
        lo=2,
        hi=100000,
        doc="K: raw samples in the standard-deviation window.",
    )


@dataclass(frozen=True)
class SafetyParams:
    """The safety policy: threshold, and at least SMALL within window_s of a VRU."""

    hysteresis: int = setting(
        3,
        lo=1,
        hi=1000,
        doc="Hysteresis W of the threshold base policy.",
    )
    window_s: float = setting(
        0.5,
        lo=0.0,
        hi=3600.0,
        unit="s",
        doc="Within window_s of the last VRU frame the output is at least SMALL.",
    )


@dataclass(frozen=True)
class Safety2Params:
    """The safety2 policy: safety, and MEDIUM when the VRU is near (a large box)."""

    hysteresis: int = setting(
        3,
        lo=1,
        hi=1000,
        doc="Hysteresis W of the threshold base policy.",
    )
    window_s: float = setting(
        0.5,
        lo=0.0,
        hi=3600.0,
        unit="s",
        doc="Lock window after the last VRU frame.",
    )
    area_threshold: float = setting(
        8000.0,
        lo=0.0,
        unit="px^2",
        doc="Near/far split: largest VRU box area (x2-x1)(y2-y1), in the frame's own pixels as in the paper, "
        "at or above which the lock is MEDIUM (else SMALL). 8000 px^2 on KITTI (1242 px wide, f ~ 721 px) "
        "is a pedestrian at ~10-15 m.",
    )
    area_ref_width: int = setting(
        0,
        lo=0,
        hi=100000,
        unit="px",
        doc="Camera the threshold was tuned for: when > 0 the area is scaled by (area_ref_width / frame "
        "width)^2 first, so 1242 carries the KITTI threshold to a 640 or 1920 px camera "
        "(docs/policies.md). 0 = off (frame pixels).",
    )


@dataclass(frozen=True)
class ProbeParams:
    """Beyond the paper (docs/policies.md): the probe, the track-held lock and the latency deadline combine with any
    policy.
    """

    enabled: bool = setting(
        False,
        doc="Bounded VRU blind time: while the chosen tier is below `tier`, run one inference at `tier` at "
        "least every interval_s, so a VRU the cheap tier misses is found within one interval (a probe "
        "that finds one starts the normal lock).",
    )
    tier: TierName = setting(
        "MEDIUM",
        doc='Probe tier: "NANO", "SMALL" or "MEDIUM".',
    )
    interval_s: float = setting(
        1.0,
        lo=0.0,
        lo_open=True,
        hi=3600.0,
        unit="s",
        doc="The longest blind time: at most this long between probes.",
    )
    adaptive: bool = setting(
        False,
        doc="Stretch the interval with pressure above theta_high, linearly up to max_interval_s at R = 1.",
    )
    max_interval_s: float = setting(
        3.0,
        lo=0.0,
        lo_open=True,
        hi=3600.0,
        unit="s",
        doc="With adaptive: the interval at R = 1; at least interval_s.",
    )


@dataclass(frozen=True)
class TrackParams:
    """The track-held VRU lock (safety, safety2)."""

    enabled: bool = setting(
        False,
        doc="safety/safety2: an IoU-tracked VRU that is alive (matched within window_s) also holds the lock, "
        "at most max_hold_s from its first sighting; near/far uses the track's largest recent box. The "
        "lock is max(window lock, track lock): the paper's window always holds. false = the window only.",
    )
    iou: float = setting(
        0.3,
        lo=0.0,
        lo_open=True,
        hi=1.0,
        doc="IoU for associating a VRU box with a track, across tiers.",
    )
    max_hold_s: float = setting(
        5.0,
        lo=0.0,
        hi=3600.0,
        unit="s",
        doc="Longest a track extends the window's lock, from its first sighting.",
    )


@dataclass(frozen=True)
class DeadlineParams:
    """The latency deadline."""

    deadline_ms: float = setting(
        0.0,
        lo=0.0,
        hi=1e6,
        unit="ms",
        doc="Latency deadline: a tier whose predicted latency (EWMA of measured latencies) exceeds "
        "deadline_ms is stepped down; a VRU lock or a probe wins. 0 = off.",
    )
    alpha: float = setting(
        0.2,
        lo=0.0,
        lo_open=True,
        hi=1.0,
        doc="EWMA factor of the per-tier latency prediction.",
    )
    retry_s: float = setting(
        5.0,
        lo=0.0,
        lo_open=True,
        hi=3600.0,
        unit="s",
        doc="A tier stepped down for its latency is retried (measured again) this long after it went over; "
        "each retry that still misses doubles the wait, one that meets the deadline resets it.",
    )


# The policies by name: the policies module's registry builds one per name (tests/test_vocab.py checks
# they agree); the parameter tables above stay in this light module, which every command imports.
PolicyName = Literal[
    "threshold", "predictive", "adaptive", "safety", "safety2", "fixed-nano", "fixed-small", "fixed-medium"
]
POLICY_NAMES: tuple[str, ...] = typing.get_args(PolicyName)


@dataclass(frozen=True)
class PolicyConfig:
    """The switching policy and what counts as a VRU event."""

    name: PolicyName = setting(
        "safety2",
        doc="Switching policy: threshold, predictive, adaptive, safety, safety2, or the baselines fixed-nano, "
        "fixed-small, fixed-medium.",
    )
    vru_conf: float = setting(
        0.25,
        lo=0.0,
        hi=1.0,
        doc="A VRU event is a person/pedestrian/cyclist/bicycle/motorbike/motorcycle detection with at least "
        "this confidence.",
    )
    threshold: ThresholdParams = table(ThresholdParams)
    predictive: PredictiveParams = table(PredictiveParams)
    adaptive: AdaptiveParams = table(AdaptiveParams)
    safety: SafetyParams = table(SafetyParams)
    safety2: Safety2Params = table(Safety2Params)
    probe: ProbeParams = table(ProbeParams)
    track: TrackParams = table(TrackParams)
    deadline: DeadlineParams = table(DeadlineParams)


@dataclass(frozen=True)
class SourceConfig:
    """Where frames come from, and how a lost camera is reconnected."""

    uri: str = setting(
        "v4l2:///dev/video0",
        doc="Frame source: v4l2:///dev/video0, gst:<pipeline ending in appsink or nothing>, rtsp://..., "
        "file:<video>, dir:<image folder>.",
    )
    fallback_uris: list[str] = setting(
        [],
        doc="Tried in order when the source above cannot be opened (e.g. a USB camera behind a CSI one).",
    )
    width: int = setting(
        0,
        lo=0,
        hi=16384,
        doc='V4L2 requests (0 / "" = the driver\'s default); what was granted is logged. width/height: px, '
        "0-16384. fps: Hz, 0-1000 (also paces file: sources when > 0, instead of the file's own rate; a "
        "file whose rate is outside 0.1-1000 Hz, or missing, is paced by this, else read as fast as it "
        'decodes). fourcc: e.g. "MJPG".',
    )
    height: int = setting(0, lo=0, hi=16384)
    fps: float = setting(0.0, lo=0.0, hi=1000.0)
    fourcc: str = setting("")
    loop: bool = setting(
        False,
        doc="file:/dir: restart at the end instead of stopping.",
    )
    realtime: bool = setting(
        True,
        doc="file:/dir: pace frames in real time (the newest frame wins, drops counted); false delivers every "
        "frame as fast as inference takes them.",
    )
    dir_fps: float = setting(
        10.0,
        lo=0.0,
        lo_open=True,
        hi=1000.0,
        unit="Hz",
        doc="dir: frame rate.",
    )
    reconnect_initial_s: float = setting(
        0.5,
        lo=0.0,
        lo_open=True,
        hi=3600.0,
        unit="s",
        doc="Reconnect back-off after a read error, a disconnect, the end of a live stream (gst:, rtsp://), a "
        "failed open or a dir: pass without one readable image: starts at reconnect_initial_s and doubles "
        "up to reconnect_max_s; it resets only after frames have flowed for 10 s. reconnect_initial_s <= "
        "reconnect_max_s.",
    )
    reconnect_max_s: float = setting(30.0, lo=0.0, lo_open=True, hi=3600.0)
    reconnect_attempts: int = setting(
        0,
        lo=0,
        doc="Give up (daemon exits 1, systemd restarts it) after this many failed attempts in a row (an "
        "attempt fails unless frames flow for 10 s); 0 = never give up.",
    )
    credentials_file: str = setting(
        "",
        doc="Camera credentials kept out of this file: a file holding one line user:password, put into every "
        "rtsp:// URI above (a gst: pipeline's location=rtsp://... too) that carries none. Absolute, and "
        "$VARS expand: with systemd's LoadCredential=rtsp:/etc/rams/rtsp in a drop-in, use "
        '"${CREDENTIALS_DIRECTORY}/rtsp" (docs/systemd.md). Passwords written into a URI are masked '
        '(rtsp://user:***@host) in logs, status, metrics, recordings and the live view either way. "" = '
        "none.",
    )


@dataclass(frozen=True)
class ImagesConfig:
    """Camera frames in the recording, for viewers and for replay."""

    enabled: bool = setting(
        False,
        doc="Record JPEG frames on /camera/image/compressed (foxglove.CompressedImage).",
    )
    rate_hz: float = setting(
        1.0,
        lo=0.0,
        lo_open=True,
        hi=1000.0,
        unit="Hz",
        doc="At most this many frames per second.",
    )
    quality: int = setting(
        80,
        lo=1,
        hi=100,
        doc="JPEG quality 1-100.",
    )
    annotations: bool = setting(
        False,
        doc="Also record boxes on /rams/annotations (foxglove.ImageAnnotations).",
    )


@dataclass(frozen=True)
class RecordingConfig:
    """The rotating, crash-safe MCAP recordings and their retention (docs/recording.md)."""

    enabled: bool = setting(
        True,
        doc="Write MCAP recordings.",
    )
    dir: str = setting(
        "/var/lib/rams/recordings",
        path=True,
        doc="Recording directory.",
    )
    max_file_bytes: int = setting(
        64 * 1024 * 1024,
        lo=MIN_FILE_BYTES,
        why="every file starts with the schemas of all topics and the calibration and configuration "
        "(about 21 KiB before compression); a smaller limit would start a new file at every message",
        unit="bytes",
        doc="Rotate when the file reaches this size (or is max_file_s old), whichever comes first. Every "
        "file starts with the schemas of all topics, the calibration and the configuration (about 21 KiB "
        "before compression), hence the 64 KiB floor.",
    )
    max_file_s: float = setting(
        600.0,
        lo=1.0,
        unit="s",
        doc="Rotate when the file is this old (or reaches max_file_bytes). Retention's own window is protect_s.",
    )
    protect_s: float = setting(
        600.0,
        lo=0.0,
        unit="s",
        doc="Retention never deletes a file closed less than this long ago (nor the newest one, nor the one "
        "being written), whatever the byte budget or the free-space floor ask: the latest minutes "
        "survive a full disk. 0 = only the newest file is kept.",
    )

    flush_interval_s: float = setting(
        1.0,
        lo=0.0,
        lo_open=True,
        hi=3600.0,
        unit="s",
        doc="Data reaches the OS at least this often: the crash-loss bound.",
    )
    fsync_interval_s: float = setting(
        5.0,
        lo=0.0,
        hi=3600.0,
        unit="s",
        doc="Data reaches the storage device (fsync) at least this often: the power-cut bound is "
        "fsync_interval_s + 2 x flush_interval_s. 0 = after every flush.",
    )
    compression: Literal["zstd", "lz4", "none"] = setting(
        "zstd",
        doc='Chunk compression: "zstd", "lz4" or "none".',
    )
    budget_bytes: int = setting(
        8 * 1024**3,
        lo=0,
        unit="bytes",
        doc="Retention: delete the oldest closed files while the directory exceeds budget_bytes (0 = no "
        "budget) or its filesystem has less than min_free_bytes free.",
    )
    min_free_bytes: int = setting(
        512 * 1024**2,
        lo=0,
        unit="bytes",
    )
    max_age_days: float = setting(
        0.0,
        lo=0.0,
        hi=36500.0,
        unit="days",
        doc="Retention by age: delete closed files older than this. 0 = no age limit.",
    )
    keep_vru_days: float = setting(
        0.0,
        lo=0.0,
        hi=36500.0,
        unit="days",
        doc="Files holding VRU frames (a person, cyclist...; unmarked files count as such) are kept this long "
        "instead of max_age_days. 0 = like any file, else at least max_age_days (which must then be > 0).",
    )
    retry_s: float = setting(
        5.0,
        lo=0.0,
        lo_open=True,
        unit="s",
        doc="After a write error (disk full), retry opening a new file this often.",
    )
    images: ImagesConfig = table(ImagesConfig)


@dataclass(frozen=True)
class LoggingConfig:
    """Log lines (the journal, or a terminal)."""

    level: Literal["debug", "info", "warning", "error"] = setting(
        "info",
        doc='"debug", "info", "warning" or "error".',
    )
    format: Literal["auto", "json", "console"] = setting(
        "auto",
        doc='"auto" (JSON lines off a TTY, for journald; readable on a TTY), "json" or "console".',
    )


@dataclass(frozen=True)
class DaemonConfig:
    """The daemon's runtime state."""

    runtime_dir: str = setting(
        "/run/rams",
        path=True,
        doc="Runtime directory for status.json (rams status).",
    )
    status_interval_s: float = setting(
        2.0,
        lo=0.1,
        hi=3600.0,
        unit="s",
        doc="Status file and systemd STATUS= refresh period.",
    )


@dataclass(frozen=True)
class LiveConfig:
    """The live view for Foxglove and Lichtblick (docs/live.md)."""

    enabled: bool = setting(
        False,
        doc="Live view: a Foxglove WebSocket server streaming the recording's channels (docs/live.md). Needs "
        "the `live` extra (pip install 'rams-daemon[live]').",
    )
    bind: str = setting(
        "127.0.0.1",
        doc="Address to listen on. The default, loopback, is reached through an SSH tunnel; any other address "
        '(e.g. "0.0.0.0": every interface) shows the camera to whoever can reach it and logs a warning.',
    )
    port: int = setting(
        8765,
        lo=0,
        hi=65535,
        doc="TCP port; 0 = a free port chosen at start (logged).",
    )
    image_rate_hz: float = setting(
        2.0,
        lo=0.0,
        hi=100.0,
        unit="Hz",
        doc="JPEG frames on /camera/image/compressed at most this often, independent of [recording.images]; 0 "
        "= no images. Each frame costs ~2 ms of CPU (768x576 on x86) while a client watches.",
    )
    image_quality: int = setting(
        70,
        lo=1,
        hi=100,
        doc="JPEG quality of those frames.",
    )
    max_clients: int = setting(
        4,
        lo=1,
        hi=64,
        doc="Viewers served at once; one more is answered HTTP 503. Each costs its queue (below) at most, and "
        "the CPU of sending.",
    )
    client_queue_kib: int = setting(
        1024,
        lo=64,
        hi=65536,
        unit="KiB",
        doc="Messages waiting for one viewer that reads slower than the daemon sends, at most this much: past "
        "it images and their annotations are dropped first (a newer frame always replaces a queued one), "
        "then the oldest other messages; drops are counted in `rams status --json` (live.dropped).",
    )


@dataclass(frozen=True)
class MetricsConfig:
    """Prometheus metrics through node_exporter's textfile collector (docs/metrics.md)."""

    textfile: str = setting(
        "",
        path=True,
        doc="Prometheus text file for node_exporter's textfile collector, rewritten atomically every "
        "daemon.status_interval_s (docs/metrics.md); must end in .prom, e.g. "
        '"/var/lib/node_exporter/textfile/rams.prom". "" = off.',
    )


@dataclass(frozen=True)
class Config:
    """The whole configuration: one table per section of /etc/rams.toml."""

    monitor: MonitorConfig = table(MonitorConfig)
    calibration: CalibrationConfig = table(CalibrationConfig)
    models: ModelsConfig = table(ModelsConfig)
    inference: InferenceConfig = table(InferenceConfig)
    policy: PolicyConfig = table(PolicyConfig)
    source: SourceConfig = table(SourceConfig)
    recording: RecordingConfig = table(RecordingConfig)
    logging: LoggingConfig = table(LoggingConfig)
    daemon: DaemonConfig = table(DaemonConfig)
    live: LiveConfig = table(LiveConfig)
    metrics: MetricsConfig = table(MetricsConfig)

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
    if depth(data) > MAX_DEPTH:
        raise ConfigError(source, [f"tables or arrays nested more than {MAX_DEPTH} levels deep"])
    cfg: Config = build(Config, data, "", base_dir, problems, removed=_REMOVED_KEYS)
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
