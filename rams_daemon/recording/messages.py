"""The RAMS recording layout: one typed definition per topic, and its codec.

Each message is a ``TypedDict``: the writer builds it (mypy checks every key),
msgspec encodes it, and decoding checks every field's type and range in C and
returns the same plain dict, so the report's accumulators and matching take
it unchanged. schemas.py generates the JSON Schemas embedded in each file from
these definitions; docs/recording.md describes them (a test keeps it true).

A channel's layout version is its ``schema_version`` metadata (files without
it are version 1). Version 2 writes wall-clock times as ``{sec, nsec}``, as
Foxglove's own schemas do: a nanosecond integer (~1.8e18) is rounded by any
JavaScript reader. Version 3 leaves an absent value (a field typed ``X | None``)
out of the message instead of writing ``null``: the JSON Schema reader of
Foxglove and Lichtblick has no nullable type, so a schema that allows ``null``
makes the whole topic unreadable there. Decoding fills the left-out fields back
in as None, and older files (with ``null``) read the same, so readers see one
layout whatever the file's version.
"""

from __future__ import annotations

import json
import math
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass
from types import GenericAlias
from typing import TYPE_CHECKING, Annotated, Any, Literal, TypedDict, get_args

import msgspec
from mcap.decoder import DecoderFactory as McapDecoderFactory
from msgspec import Meta

from ..errors import DataError
from ..jsonable import json_default
from ..tiers import SwitchReason, TierName

if sys.version_info >= (3, 11):
    from typing import NotRequired, get_type_hints
else:  # pragma: no cover - Python 3.10 (typing's get_type_hints keeps typing_extensions' NotRequired)
    from typing_extensions import NotRequired, get_type_hints

if TYPE_CHECKING:
    from mcap.records import Channel, Schema

SCHEMA_VERSION = 3
VERSIONS = (1, 2, 3)
PROFILE = "rams"
LIBRARY = "rams-daemon"  # the MCAP header's library field starts with this in every RAMS file

INFERENCE = "/rams/inference"
PRESSURE = "/rams/pressure"
TIER_SWITCH = "/rams/tier_switch"
CALIBRATION = "/rams/calibration"
CONFIG = "/rams/config"
EVENTS = "/rams/events"
GROUND_TRUTH = "/rams/ground_truth"
IMAGE = "/camera/image/compressed"
ANNOTATIONS = "/rams/annotations"

MAX_NS = 2**63 - 1  # MCAP timestamps are uint64; RAMS writes signed nanoseconds since the epoch
MAX_LATENCY_MS = 1e6  # also the top of the report's latency histogram


class BadRecord(DataError):
    """One record does not match the RAMS layout; readers skip it and count it."""


# ----------------------------------------------------------------- field types
Int = Annotated[int, Meta(ge=-MAX_NS, le=MAX_NS)]
Count = Annotated[int, Meta(ge=0, le=MAX_NS)]
Nanos = Annotated[int, Meta(ge=0, le=MAX_NS, description="wall-clock ns since the epoch")]
Pixels = Annotated[int, Meta(ge=0)]
Unit = Annotated[float, Meta(ge=0.0, le=1.0)]
Ms = Annotated[float, Meta(ge=0.0, le=MAX_LATENCY_MS, description="ms")]
Box = Annotated[list[float], Meta(min_length=4, max_length=4, description="x1, y1, x2, y2 in frame pixels")]


class Time(TypedDict):
    """A wall-clock time, as foxglove's ``time``."""

    sec: Annotated[int, Meta(ge=0, le=2**32 - 1)]
    nsec: Annotated[int, Meta(ge=0, le=999_999_999)]


def time_of(ns: int) -> Time:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def ns_of(t: Time) -> int:
    return t["sec"] * 1_000_000_000 + t["nsec"]


# ----------------------------------------------------------------- RAMS topics
class DetectionMsg(TypedDict):
    label: str
    class_id: int
    conf: Unit
    box: Box


class LatencyMsg(TypedDict):
    pre: Ms
    infer: Ms
    post: Ms


class InferenceMsg(TypedDict):
    """``/rams/inference``: one processed frame."""

    schema_version: NotRequired[int]
    seq: Int
    capture_time: Time
    inference_time: Time
    source: str
    frame_w: Pixels
    frame_h: Pixels
    strips: NotRequired[Annotated[int, Meta(ge=1, le=3)]]  # the input layout: 1 letterboxed, 2-3 folded
    tier: TierName
    policy: str
    R: NotRequired[float | None]  # None (left out) on a stall
    stalled: bool
    probe: bool
    latency_ms: LatencyMsg
    detections: list[DetectionMsg]
    n_detections: NotRequired[Count]  # len(detections), for plots (viewers' message paths have no length)
    vru: bool


class PressureMsg(TypedDict):
    """``/rams/pressure``: one monitor sample (pressure.PressureSample.to_dict)."""

    schema_version: NotRequired[int]
    seq: Int
    t: float
    R: Unit
    c: Unit
    m: Unit
    T: NotRequired[Annotated[float, Meta(ge=-273.0, le=1000.0)] | None]
    b: NotRequired[Unit | None]
    available: list[str]
    cpu_source: str
    throttled: NotRequired[Int | None]


TierSwitchMsg = TypedDict(
    "TierSwitchMsg",
    {
        "schema_version": NotRequired[int],
        "t": float,
        "from": NotRequired[TierName | None],
        "to": TierName,
        "R": NotRequired[float | None],
        "reason": SwitchReason,
    },
)
TierSwitchMsg.__doc__ = "``/rams/tier_switch``: one tier change."


class CalibrationMsg(TypedDict):
    """``/rams/calibration``: calibration.Calibration.to_dict, at the start of every file."""

    schema_version: NotRequired[int]
    r_idle: NotRequired[float | None]
    theta_low: float
    theta_high: float
    n: int
    std: float
    min: NotRequired[float | None]
    max: NotRequired[float | None]
    host: str
    time_unix: float
    signals: list[str]
    mode: str
    attempts: int


class RunInfo(TypedDict):
    id: str
    kind: NotRequired[Literal["daemon", "replay"]]
    started_unix: NotRequired[float]
    pressure: str
    source: NotRequired[str]
    policy: dict[str, Any]
    layout: NotRequired[Literal["auto", "letterbox", "fold"]]  # inference.layout of the run
    fold_overlap: NotRequired[Annotated[float, Meta(ge=0.0, le=0.5)]]
    host: NotRequired[str]  # the device (fleet reports group by it; also in the file name)
    label: NotRequired[str]  # `rams replay --label`: the run's name in the report


class ConfigMsg(TypedDict):
    """``/rams/config``: the effective configuration and the run, at the start of every file."""

    schema_version: NotRequired[int]
    config: dict[str, Any]
    run: NotRequired[RunInfo]


class EventMsg(TypedDict):
    """``/rams/events``: something that happened; ``detail`` per kind in ``EVENT_KINDS``."""

    schema_version: NotRequired[int]
    kind: str
    t: float
    detail: NotRequired[dict[str, Any]]


class GroundTruthObject(TypedDict):
    label: str
    kitti_type: NotRequired[str]
    box: Box
    ignore: NotRequired[bool]


class GroundTruthMsg(TypedDict):
    """``/rams/ground_truth``: the labels of one replayed frame (same ``seq`` as its inference)."""

    schema_version: NotRequired[int]
    seq: Int
    source: str
    name: NotRequired[str]
    objects: list[GroundTruthObject]


# ----------------------------------------------------------------- foxglove topics
class Point2(TypedDict):
    x: float
    y: float


class Color(TypedDict):
    r: float
    g: float
    b: float
    a: float


class CompressedImage(TypedDict):
    """``foxglove.CompressedImage`` (the official schema is embedded, see foxglove/)."""

    timestamp: Time
    frame_id: str
    data: bytes  # base64 in JSON
    format: str


class PointsAnnotation(TypedDict):
    timestamp: Time
    type: Literal[0, 1, 2, 3, 4]
    points: list[Point2]
    outline_color: Color
    outline_colors: list[Color]
    fill_color: Color
    thickness: float


class TextAnnotation(TypedDict):
    timestamp: Time
    position: Point2
    text: str
    font_size: float
    text_color: Color
    background_color: Color


class ImageAnnotations(TypedDict):
    """``foxglove.ImageAnnotations`` (the official schema is embedded, see foxglove/)."""

    circles: list[dict[str, Any]]
    points: list[PointsAnnotation]
    texts: list[TextAnnotation]


LINE_LOOP: Literal[2] = 2  # foxglove.PointsAnnotationType: a closed polygon


# ----------------------------------------------------------------- events
class DroppedFrames(TypedDict):
    count: Count
    total: NotRequired[Count]


class _Detail(TypedDict, total=False):
    """An event detail whose fields are documented but not checked."""


EVENT_KINDS: dict[str, tuple[str, type]] = {
    # kind: (its detail, documented in docs/recording.md; the type the decoder checks it against)
    "start": ("policy, source", _Detail),
    "stop": ("frames, tier_counts, switches, stalls, dropped, frame_errors (the run's final counts)", _Detail),
    "stall": ("seq, stalls", _Detail),
    "throttle": ("flags (hex of the Pi firmware get_throttled bits), state", _Detail),
    "source-connected": ("uri, after_s (after a stall)", _Detail),
    "source-stalled": ("uri, no_frame_s, stall_after_s", _Detail),
    "source-reconnecting": ("uri, error", _Detail),
    "source-failed": ("uri, error, attempts", _Detail),
    "source-ended": ("uri", _Detail),
    "dropped-frames": ("count, total", DroppedFrames),
    "frame-error": ("seq, error", _Detail),
    "recording-degraded": ("error, errno", _Detail),
    "recording-resumed": ("path", _Detail),
    "reload": ("applied, needs_restart", _Detail),
    "reload-rejected": ("error", _Detail),
    "calibration-rejected": (
        "reason, r_idle, theta_low, theta_high, std, n, max_theta_high, max_r_idle, "
        "kept, theta_low_in_force, theta_high_in_force",
        _Detail,
    ),
}


class _ModelAccuracy(TypedDict, total=False):
    accuracy: Unit


class _VruConf(TypedDict, total=False):
    vru_conf: Unit


class _Models(TypedDict, total=False):
    nano: _ModelAccuracy
    small: _ModelAccuracy
    medium: _ModelAccuracy


class _ReportedConfig(TypedDict, total=False):
    """The parts of ``config`` the report reads, checked; the rest is kept as recorded."""

    models: _Models
    policy: _VruConf


# ----------------------------------------------------------------- the layout
@dataclass(frozen=True)
class Topic:
    """One channel of the layout: its schema name and its typed definition per version."""

    topic: str
    schema_name: str
    versions: dict[int, type]
    upgrade: Callable[[dict[str, Any]], dict[str, Any]] | None = None  # an older version's record, made current
    foxglove: bool = False  # Foxglove's own schema, embedded as published

    @property
    def type(self) -> type:
        return self.versions[SCHEMA_VERSION]


class _LatencyV1(TypedDict, total=False):
    pre: Ms
    infer: Ms
    post: Ms


class InferenceV1(TypedDict):
    """``/rams/inference`` of version 1 files (read only): times as integer ns, most fields optional."""

    schema_version: NotRequired[int]
    seq: Int
    capture_ns: NotRequired[Nanos]
    inference_ns: NotRequired[Nanos]
    source: str
    frame_w: NotRequired[Pixels]
    frame_h: NotRequired[Pixels]
    tier: TierName
    policy: str
    R: NotRequired[float | None]
    stalled: NotRequired[bool]
    probe: NotRequired[bool]
    latency_ms: NotRequired[_LatencyV1]
    detections: NotRequired[list[DetectionMsg]]
    vru: NotRequired[bool]


def _upgrade_inference(d: dict[str, Any]) -> dict[str, Any]:
    for old, new in (("capture_ns", "capture_time"), ("inference_ns", "inference_time")):
        if old in d:
            d[new] = time_of(d.pop(old))
    return d


def _same(t: type) -> dict[int, type]:
    return {v: t for v in VERSIONS}


def nullable(tp: type) -> tuple[str, ...]:
    """The fields of a definition that may be None: left out of version 3 messages, None when decoded."""
    return tuple(k for k, hint in get_type_hints(tp).items() if type(None) in get_args(hint))


TOPICS: dict[str, Topic] = {
    t.topic: t
    for t in (
        Topic(INFERENCE, "rams.Inference", {1: InferenceV1, 2: InferenceMsg, 3: InferenceMsg}, _upgrade_inference),
        Topic(PRESSURE, "rams.Pressure", _same(PressureMsg)),
        Topic(TIER_SWITCH, "rams.TierSwitch", _same(TierSwitchMsg)),
        Topic(CALIBRATION, "rams.Calibration", _same(CalibrationMsg)),
        Topic(CONFIG, "rams.Config", _same(ConfigMsg)),
        Topic(EVENTS, "rams.Event", _same(EventMsg)),
        Topic(GROUND_TRUTH, "rams.GroundTruth", _same(GroundTruthMsg)),
        Topic(IMAGE, "foxglove.CompressedImage", _same(CompressedImage), foxglove=True),
        Topic(ANNOTATIONS, "foxglove.ImageAnnotations", _same(ImageAnnotations), foxglove=True),
    )
}


# ----------------------------------------------------------------- encoding
_encoder = msgspec.json.Encoder(enc_hook=json_default)


def _absent(value: Any) -> bool:
    return value is None or (isinstance(value, float) and not math.isfinite(value))


def encode(payload: Any) -> bytes:
    """Compact JSON of a message; a field that is None, NaN or infinite (a sensor's "no reading") is left out.

    Only the message's own fields: the viewers' schema reader has no nullable type, and every
    nullable field of the layout is at the top. Inside free-form objects (``config``, an event's
    ``detail``) a None or NaN stays, as ``null``.
    """
    if isinstance(payload, dict):
        payload = {k: v for k, v in payload.items() if not _absent(v)}
    return _encoder.encode(payload)


def inference(
    step: Any, *, source: str, capture_ns: int, inference_ns: int, detections: list[DetectionMsg] | None = None
) -> InferenceMsg:
    """The ``/rams/inference`` message of a controller StepResult; ``detections``: the step's
    detections already in the message's form (a detection cache holds them so)."""
    res = step.result
    w, h = res.frame_size
    lat = res.latency_ms
    dets: list[DetectionMsg] = [d.to_dict() for d in res.detections] if detections is None else detections
    return {
        "seq": step.frame_seq,
        "capture_time": time_of(capture_ns),
        "inference_time": time_of(inference_ns),
        "source": source,
        "frame_w": w,
        "frame_h": h,
        "strips": res.strips,
        "tier": step.tier.name,
        "policy": step.policy,
        "R": None if step.stalled or step.pressure is None else step.pressure.r,
        "stalled": step.stalled,
        "probe": bool(getattr(step, "probe", False)),
        "latency_ms": {"pre": lat.pre, "infer": lat.infer, "post": lat.post},
        "detections": dets,
        "n_detections": len(dets),
        "vru": step.vru,
    }


def tier_switch(switch: Any) -> TierSwitchMsg:
    return {
        "t": switch.t,
        "from": switch.from_tier.name if switch.from_tier is not None else None,
        "to": switch.to_tier.name,
        "R": switch.r,
        "reason": switch.reason,
    }


def image_annotations(detections: Any, stamp: Time) -> ImageAnnotations:
    """One closed box outline and one label per detection."""
    points: list[PointsAnnotation] = []
    texts: list[TextAnnotation] = []
    for d in detections:
        x1, y1, x2, y2 = (float(v) for v in d.box)
        points.append(
            {
                "timestamp": stamp,
                "type": LINE_LOOP,
                "points": [{"x": x1, "y": y1}, {"x": x2, "y": y1}, {"x": x2, "y": y2}, {"x": x1, "y": y2}],
                "outline_color": {"r": 1.0, "g": 0.2, "b": 0.2, "a": 1.0},
                "outline_colors": [],
                "fill_color": {"r": 0.0, "g": 0.0, "b": 0.0, "a": 0.0},
                "thickness": 2.0,
            }
        )
        texts.append(
            {
                "timestamp": stamp,
                "position": {"x": x1, "y": max(0.0, y1 - 4)},
                "text": f"{d.label} {d.conf:.2f}",
                "font_size": 14.0,
                "text_color": {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0},
                "background_color": {"r": 0.0, "g": 0.0, "b": 0.0, "a": 0.6},
            }
        )
    return {"circles": [], "points": points, "texts": texts}


# ----------------------------------------------------------------- decoding
_PATH = re.compile(r" - at `\$\.?(.*)`$")
_MISSING = re.compile(r"^Object missing required field `(.+)`$")


def _bad(topic: str, exc: msgspec.ValidationError, prefix: str = "") -> BadRecord:
    """``topic: field.path what`` from msgspec's ``what - at `$.field.path```."""
    text = str(exc)
    m = _PATH.search(text)
    path, what = (m.group(1), text[: m.start()]) if m else ("", text)
    missing = _MISSING.match(what)
    if missing:
        field = ".".join(p for p in (prefix, path, missing.group(1)) if p)
        return BadRecord(f"{topic}: {field} is missing")
    field = ".".join(p for p in (prefix, path) if p).replace(".[", "[")
    if not field:
        return BadRecord(f"{topic}: not a JSON object" if "got `" in what else f"{topic}: {what}")
    return BadRecord(f"{topic}: {field}: {what[0].lower()}{what[1:]}")


class _NonFinite(float):
    """A NaN or infinity literal (not JSON, but Python's json writes it): marks where it was."""


def _first_non_finite(value: Any, path: str = "") -> str | None:
    if isinstance(value, _NonFinite):
        return path or "$"
    if isinstance(value, dict):
        items: Any = ((f"{path}.{k}" if path else str(k), v) for k, v in value.items())
    elif isinstance(value, list):
        items = ((f"{path}[{i}]", v) for i, v in enumerate(value))
    else:
        return None
    for p, v in items:
        found = _first_non_finite(v, p)
        if found:
            return found
    return None


def _not_json(topic: str, data: bytes) -> BadRecord:
    """The error for bytes msgspec refused: name the non-finite number if that is all it is."""
    try:
        d = json.loads(data, parse_constant=lambda c: _NonFinite(c.replace("Infinity", "inf")))
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        return BadRecord(f"{topic}: not JSON ({type(exc).__name__})")
    path = _first_non_finite(d)
    if path:
        return BadRecord(f"{topic}: {path} is not a finite number")
    return BadRecord(f"{topic}: not JSON")


class Decoder:
    """Decodes and checks the records of one topic at one layout version (into the current layout)."""

    def __init__(self, topic: str, version: int = SCHEMA_VERSION):
        spec = TOPICS[topic]
        if version not in spec.versions:
            raise BadRecord(f"{topic}: unknown schema_version {version} (this RAMS reads {VERSIONS})")
        self.topic, self.version = topic, version
        self._decoder: msgspec.json.Decoder[Any] = msgspec.json.Decoder(spec.versions[version])
        self._upgrade = spec.upgrade if version != SCHEMA_VERSION else None
        self._nullable = nullable(spec.versions[version])  # left out when None (version 3), null before

    def __call__(self, data: bytes) -> Any:
        try:
            d = self._decoder.decode(data)
        except msgspec.ValidationError as exc:
            raise _bad(self.topic, exc) from None
        except msgspec.DecodeError:
            raise _not_json(self.topic, data) from None
        if self.topic == CONFIG:
            _check(self.topic, d["config"], _ReportedConfig, "config")
        elif self.topic == EVENTS and "detail" in d:
            kind = EVENT_KINDS.get(d["kind"])
            if kind is not None and kind[1] is not _Detail:
                _check(self.topic, d["detail"], kind[1], "detail")
        for k in self._nullable:
            d.setdefault(k, None)
        return self._upgrade(d) if self._upgrade else d


def _check(topic: str, value: Any, tp: type, prefix: str) -> None:
    try:
        msgspec.convert(value, tp)
    except msgspec.ValidationError as exc:
        raise _bad(topic, exc, prefix) from None


def version_of(channel: Channel, schema: Schema | None = None) -> int:
    """The layout version of a channel: its metadata, else its schema's ``schema_version`` const, else 1."""
    meta = channel.metadata.get("schema_version")
    if meta is None:
        return schema_version(schema)
    try:
        return int(meta)
    except ValueError:
        raise BadRecord(f"{channel.topic}: schema_version {meta!r} is not a number") from None


def schema_version(schema: Schema | None) -> int:
    """The ``schema_version`` const of a RAMS schema (1 when it has none: the oldest files)."""
    if schema is None or not schema.data:
        return 1
    try:
        const = json.loads(schema.data).get("properties", {}).get("schema_version", {}).get("const")
    except (ValueError, AttributeError, RecursionError):
        const = None
    return const if isinstance(const, int) else 1


class Decoders:
    """The decoder of each RAMS channel of one file being read, made once per channel.

    ``for_channel`` returns None for a topic outside ``topics`` (or not RAMS);
    raises BadRecord for a channel of an unknown layout version. Use one per
    file: channel ids are only unique within a file.
    """

    def __init__(self, topics: set[str] | frozenset[str] | None = None):
        self.topics = frozenset(TOPICS if topics is None else topics)
        self._by_id: dict[int, tuple[str, Decoder | None]] = {}

    def for_channel(self, channel: Channel, schema: Schema | None = None) -> Decoder | None:
        known = self._by_id.get(channel.id)
        if known is not None and known[0] == channel.topic:
            return known[1]
        decoder = None
        if channel.topic in self.topics:
            foxglove = TOPICS[channel.topic].foxglove  # Foxglove's layout has no RAMS version
            decoder = Decoder(channel.topic, SCHEMA_VERSION if foxglove else version_of(channel, schema))
        self._by_id[channel.id] = (channel.topic, decoder)
        return decoder


class DecoderFactory(McapDecoderFactory):
    """For mcap's ``iter_decoded_messages``: RAMS records decode to their checked dicts."""

    def __init__(self) -> None:
        self._names = {t.schema_name: t.topic for t in TOPICS.values()}

    def decoder_for(self, message_encoding: str, schema: Schema | None) -> Callable[[bytes], Any] | None:
        if message_encoding != "json" or schema is None or schema.name not in self._names:
            return None
        topic = self._names[schema.name]
        return Decoder(topic, SCHEMA_VERSION if TOPICS[topic].foxglove else schema_version(schema))


def seconds(t: Time | None) -> float:
    """Seconds since the epoch of a decoded time (0.0 when absent)."""
    return t["sec"] + t["nsec"] * 1e-9 if t else 0.0


# ----------------------------------------------------------------- the report's decoders
def _reduced(tp: type, name: str, fields: tuple[str, ...], **lists: Any) -> Any:
    """``tp`` with only ``fields``, each typed (and so checked) as in ``tp``; ``lists`` names the
    fields that are lists of another reduced definition."""
    hints = get_type_hints(tp, include_extras=True)
    typed_dict: Any = TypedDict  # a definition built from another's fields (mypy only reads literal ones)
    return typed_dict(name, {k: GenericAlias(list, lists[k]) if k in lists else hints[k] for k in fields})


# What the report reads of a frame and of its labels. Decoding only these skips the rest of
# each record unbuilt (a quarter of the decode); every field that is read is checked as the
# layout checks it, so a record the report would misread is still skipped and named.
ReportedDetection = _reduced(DetectionMsg, "ReportedDetection", ("label", "conf", "box"))
ReportedInference = _reduced(
    InferenceMsg,
    "ReportedInference",
    ("seq", "capture_time", "source", "tier", "policy", "R", "stalled", "latency_ms", "detections", "vru"),
    detections=ReportedDetection,
)
ReportedObject = _reduced(GroundTruthObject, "ReportedObject", ("label", "box", "ignore"))
ReportedGroundTruth = _reduced(GroundTruthMsg, "ReportedGroundTruth", ("seq", "objects"), objects=ReportedObject)
_REPORTED = {INFERENCE: ReportedInference, GROUND_TRUTH: ReportedGroundTruth}


def reported_decoder(topic: str, version: int = SCHEMA_VERSION) -> Callable[[bytes], Any]:
    """The report's decoder of a topic: :data:`ReportedInference` and :data:`ReportedGroundTruth`
    (``R`` is left out when absent), the codec's :class:`Decoder` for the rest.

    A version 1 frame is decoded whole, then given every field the report reads, with
    the values an absent one stands for (not stalled, no VRU, no detections, no
    latency, time 0): the report then takes each frame's fields without asking.
    """
    codec = Decoder(topic, version)  # also refuses a version this RAMS does not know
    if topic == INFERENCE and version == 1:

        def v1(data: bytes) -> Any:
            d = codec(data)
            d.setdefault("stalled", False)
            d.setdefault("vru", False)
            d.setdefault("detections", [])
            d.setdefault("capture_time", {"sec": 0, "nsec": 0})
            lat = d.get("latency_ms", {})
            d["latency_ms"] = {"pre": lat.get("pre", 0.0), "infer": lat.get("infer", 0.0), "post": lat.get("post", 0.0)}
            return d

        return v1
    if topic not in _REPORTED:
        return codec
    decode = msgspec.json.Decoder(_REPORTED[topic]).decode

    def reported(data: bytes) -> Any:
        try:
            return decode(data)
        except msgspec.ValidationError as exc:
            raise _bad(topic, exc) from None
        except msgspec.DecodeError:
            raise _not_json(topic, data) from None

    return reported
