"""Topics and JSON Schemas of the RAMS recording layout (see docs/recording.md)."""

from __future__ import annotations

import json

SCHEMA_VERSION = 1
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

_num = {"type": "number"}
_int = {"type": "integer"}
_str = {"type": "string"}
_nnum = {"type": ["number", "null"]}
_box = {"type": "array", "items": _num, "minItems": 4, "maxItems": 4,
        "description": "x1, y1, x2, y2 in frame pixels"}
_tier = {"type": "string", "enum": ["NANO", "SMALL", "MEDIUM"]}

_detection = {
    "type": "object",
    "properties": {"label": _str, "class_id": _int, "conf": _num, "box": _box},
    "required": ["label", "class_id", "conf", "box"],
}


def _obj(title: str, props: dict, required: list[str] | None = None) -> dict:
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title,
            "type": "object", "properties": {"schema_version": {"const": SCHEMA_VERSION}, **props},
            "required": required if required is not None else list(props)}


SCHEMAS: dict[str, tuple[str, dict]] = {
    INFERENCE: ("rams.Inference", _obj("rams.Inference", {
        "seq": _int, "capture_ns": _int, "inference_ns": _int, "source": _str,
        "frame_w": _int, "frame_h": _int, "tier": _tier, "policy": _str,
        "R": _nnum, "stalled": {"type": "boolean"}, "probe": {"type": "boolean"},
        "latency_ms": {"type": "object", "properties": {"pre": _num, "infer": _num, "post": _num}},
        "detections": {"type": "array", "items": _detection},
        "vru": {"type": "boolean"},
    })),
    PRESSURE: ("rams.Pressure", _obj("rams.Pressure", {
        "seq": _int, "t": _num, "R": _num, "c": _num, "m": _num, "T": _nnum, "b": _nnum,
        "available": {"type": "array", "items": _str}, "cpu_source": _str,
        "throttled": {"type": ["integer", "null"]},
    }, ["seq", "t", "R", "c", "m", "T", "b", "available", "cpu_source"])),
    TIER_SWITCH: ("rams.TierSwitch", _obj("rams.TierSwitch", {
        "t": _num, "from": {"type": ["string", "null"]}, "to": _tier, "R": _nnum,
        "reason": {"type": "string",
                   "enum": ["start", "pressure", "vru-lock", "stall", "stall-recovered", "probe", "deadline",
                            "deadline-retry"]},
    })),
    CALIBRATION: ("rams.Calibration", _obj("rams.Calibration", {
        "r_idle": _nnum, "theta_low": _num, "theta_high": _num, "n": _int, "std": _num,
        "min": _nnum, "max": _nnum, "host": _str, "time_unix": _num,
        "signals": {"type": "array", "items": _str}, "mode": _str, "attempts": _int,
    })),
    CONFIG: ("rams.Config", _obj("rams.Config", {
        "config": {"type": "object"},
        "run": {"type": "object", "description": "the run: id (uuid), kind (daemon | replay), started_unix, "
                "pressure (live or the replay's --pressure), source, policy (effective options)",
                "properties": {"id": _str, "kind": _str, "started_unix": _num, "pressure": _str,
                               "source": _str, "policy": {"type": "object"}},
                "required": ["id", "pressure", "policy"]},
    }, ["config"])),
    EVENTS: ("rams.Event", _obj("rams.Event", {"kind": _str, "t": _num, "detail": {"type": "object"}},
                                ["kind", "t"])),
    GROUND_TRUTH: ("rams.GroundTruth", _obj("rams.GroundTruth", {
        "seq": _int, "source": _str,
        "objects": {"type": "array", "items": {"type": "object", "properties": {
            "label": _str, "kitti_type": _str, "box": _box, "ignore": {"type": "boolean"}}}},
    })),
    IMAGE: ("foxglove.CompressedImage", {
        "title": "foxglove.CompressedImage", "type": "object",
        "properties": {
            "timestamp": {"type": "object", "properties": {"sec": _int, "nsec": _int}},
            "frame_id": _str, "data": {"type": "string", "contentEncoding": "base64"},
            "format": _str},
    }),
    ANNOTATIONS: ("foxglove.ImageAnnotations", {
        "title": "foxglove.ImageAnnotations", "type": "object",
        "properties": {"circles": {"type": "array"}, "points": {"type": "array"},
                       "texts": {"type": "array"}},
    }),
}


def schema_data(topic: str) -> tuple[str, bytes]:
    """(schema name, jsonschema bytes) of a RAMS topic, exactly as the writer records them."""
    name, schema = SCHEMAS[topic]
    return name, json.dumps(schema).encode()
