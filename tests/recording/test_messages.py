"""The recording layout's one codec (recording/messages.py): round trip, schemas, versions, docs."""

from __future__ import annotations

import ast
import json
import re
import time
import typing
from pathlib import Path

import cv2
import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from assets import REPO
from viewer.subset import unreadable

from rams_daemon import Tier, calibration, load_config
from rams_daemon.config import ImagesConfig, RecordingConfig
from rams_daemon.controller import TierSwitch
from rams_daemon.pressure import PressureSample
from rams_daemon.recording import Recorder, messages, schemas
from rams_daemon.recording.run import new_run
from rams_daemon.replay.bags import RamsFrames
from rams_daemon.replay.frames import GTObject
from rams_daemon.replay.pressure import TracePressure
from rams_daemon.report import build_report
from rams_daemon.report.runs import read_runs
from rams_daemon.yolo import Detection
from recording.test_writer import step

CAPTURE_NS = 1_765_000_000_123_456_789  # beyond 2**53: a JavaScript number would round it


def real_header() -> dict:
    cfg = load_config("/dev/null")
    cal = calibration.Calibration(
        0.05, 0.15, 0.30, 60, 0.01, 0.04, 0.06, "pi5", time.time(), ("cpu", "mem"), "measured"
    )
    run = new_run("daemon", pressure="live", policy=cfg.policy, source="v4l2:///dev/video0", inference=cfg.inference)
    return {messages.CALIBRATION: cal.to_dict(), messages.CONFIG: {"config": cfg.to_dict(), "run": run}}


def write_every_channel(path: Path) -> Path:
    cfg = RecordingConfig(dir=str(path), images=ImagesConfig(enabled=True, rate_hz=100, annotations=True))
    rec = Recorder(cfg, host="pi5", header=real_header, clock_ns=lambda: CAPTURE_NS + 5_000_000).open()
    frame = np.full((48, 64, 3), 120, np.uint8)
    dets = [Detection("person", 0, 0.8, (1.0, 2.0, 30.0, 40.0)), Detection("car", 2, 0.5, (5.0, 6.0, 60.0, 47.0))]
    assert rec.inference(step(1), source="v4l2:///dev/video0", capture_ns=CAPTURE_NS)
    assert rec.inference(step(2, Tier.MEDIUM, stalled=True), source="v4l2:///dev/video0", capture_ns=CAPTURE_NS + 1)
    assert rec.pressure(
        PressureSample(1, 0.1, 0.2, 0.3, 0.1, 45.0, None, ("cpu", "mem", "temp"), "external", throttled=0x50005)
    )
    assert rec.pressure(PressureSample(2, 0.2, 0.2, 0.3, 0.1, float("nan"), None, ("cpu",), "system"))
    assert rec.tier_switch(TierSwitch(0.3, None, Tier.SMALL, 0.2, "start"))
    assert rec.tier_switch(TierSwitch(0.4, Tier.SMALL, Tier.MEDIUM, None, "stall"))
    assert rec.event("throttle", flags="0x50005", state="under-voltage now")
    assert rec.event("dropped-frames", count=3, total=7)
    assert rec.ground_truth(
        1,
        [
            GTObject("person", "Pedestrian", (1.0, 2.0, 30.0, 40.0)),
            GTObject("other", "DontCare", (50.0, 5.0, 60.0, 20.0), ignore=True),
        ],
        source="kitti/training",
        name="000042",
        capture_ns=CAPTURE_NS,
    )
    assert rec.image(frame, capture_ns=CAPTURE_NS, t=0.0, detections=dets)
    return rec.close()


def undeclared(value, schema, path=""):
    """Keys of ``value`` that its schema does not declare (a free-form object, ``properties: {}``, declares all)."""
    out = []
    if isinstance(value, dict) and schema.get("properties"):
        for k, v in value.items():
            if k not in schema["properties"]:
                out.append(f"{path}{k}")
            else:
                out += undeclared(v, schema["properties"][k], f"{path}{k}.")
    elif isinstance(value, list) and isinstance(schema.get("items"), dict):
        for i, v in enumerate(value):
            out += undeclared(v, schema["items"], f"{path}[{i}].")
    return out


def test_every_channel_round_trips_through_the_codec_and_validates(tmp_path):
    path = write_every_channel(tmp_path)
    seen: dict[str, list] = {}
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[messages.DecoderFactory()])
        for schema, channel, msg, decoded in reader.iter_decoded_messages():
            embedded = json.loads(schema.data)
            raw = json.loads(msg.data)
            jsonschema.validators.validator_for(embedded, default=jsonschema.Draft202012Validator)(embedded).validate(
                raw
            )  # raises, naming the field, when a payload breaks its schema
            assert undeclared(raw, embedded) == [], channel.topic
            assert channel.metadata["schema_version"] == str(messages.SCHEMA_VERSION)
            seen.setdefault(channel.topic, []).append(decoded)
    assert set(seen) == set(messages.TOPICS)  # every channel was written and read back
    inf = seen[messages.INFERENCE][0]
    assert inf == {
        **messages.inference(
            step(1), source="v4l2:///dev/video0", capture_ns=CAPTURE_NS, inference_ns=CAPTURE_NS + 5_000_000
        ),
        "schema_version": 3,
    }
    assert inf["n_detections"] == len(inf["detections"]) == 1
    assert messages.ns_of(inf["capture_time"]) == CAPTURE_NS  # exact, where a float would not be
    # an absent value is left out of the message and decoded as None
    assert seen[messages.INFERENCE][1]["R"] is None and seen[messages.INFERENCE][1]["stalled"] is True
    assert [p["throttled"] for p in seen[messages.PRESSURE]] == [0x50005, None]
    assert seen[messages.PRESSURE][1]["T"] is None  # a NaN reading, left out
    assert seen[messages.TIER_SWITCH][0]["from"] is None and seen[messages.TIER_SWITCH][1]["reason"] == "stall"
    assert seen[messages.GROUND_TRUTH][0]["name"] == "000042"
    assert seen[messages.GROUND_TRUTH][0]["objects"][1] == {
        "label": "other",
        "kitti_type": "DontCare",
        "box": [50.0, 5.0, 60.0, 20.0],
        "ignore": True,
    }
    img = seen[messages.IMAGE][0]
    assert img["timestamp"] == {"sec": CAPTURE_NS // 10**9, "nsec": CAPTURE_NS % 10**9}
    assert cv2.imdecode(np.frombuffer(img["data"], np.uint8), cv2.IMREAD_COLOR).shape == (48, 64, 3)
    ann = seen[messages.ANNOTATIONS][0]
    assert [p["type"] for p in ann["points"]] == [messages.LINE_LOOP] * 2
    assert [t["text"] for t in ann["texts"]] == ["person 0.80", "car 0.50"]
    assert seen[messages.CONFIG][0]["run"]["kind"] == "daemon"
    assert seen[messages.CALIBRATION][0]["mode"] == "measured"
    (run,) = read_runs([path])[0].values()  # the report reads the same file through the same codec
    assert run.n == 2 and run.stalls == 1 and run.series[0][0] == pytest.approx(CAPTURE_NS / 1e9)


def test_no_integer_in_a_recording_loses_precision_in_javascript(tmp_path):
    def ints(v):
        if isinstance(v, bool):
            return []
        if isinstance(v, int):
            return [v]
        if isinstance(v, dict):
            return [i for x in v.values() for i in ints(x)]
        if isinstance(v, list):
            return [i for x in v for i in ints(x)]
        return []

    path = write_every_channel(tmp_path)
    with open(path, "rb") as fh:
        for _, channel, msg in make_reader(fh).iter_messages():
            assert all(abs(i) <= 2**53 for i in ints(json.loads(msg.data))), channel.topic


def test_embedded_foxglove_schemas_are_the_official_ones(tmp_path):
    path = write_every_channel(tmp_path)
    with open(path, "rb") as fh:
        embedded = {s.name: json.loads(s.data) for s in make_reader(fh).get_summary().schemas.values()}
    for name in ("CompressedImage", "ImageAnnotations"):
        official = json.loads((schemas.FOXGLOVE_DIR / f"{name}.json").read_text())
        assert embedded[f"foxglove.{name}"] == official
        assert official["$comment"] == "Generated by https://github.com/foxglove/foxglove-sdk"
    assert embedded["foxglove.CompressedImage"]["required"] == ["timestamp", "frame_id", "data", "format"]
    items = embedded["foxglove.ImageAnnotations"]["properties"]
    assert items["points"]["items"]["title"] == "foxglove.PointsAnnotation"
    assert "outline_color" in items["points"]["items"]["required"]
    assert items["texts"]["items"]["title"] == "foxglove.TextAnnotation"
    assert "MIT License" in (schemas.FOXGLOVE_DIR / "LICENSE").read_text()


def test_rams_schemas_are_generated_from_the_typed_definitions(tmp_path):
    path = write_every_channel(tmp_path)
    with open(path, "rb") as fh:
        embedded = {s.name: json.loads(s.data) for s in make_reader(fh).get_summary().schemas.values()}
    for topic, spec in messages.TOPICS.items():
        if spec.foxglove:
            continue
        schema = embedded[spec.schema_name]
        assert schema == schemas.generate(topic)
        assert set(schema["properties"]) == {"schema_version", *typing.get_type_hints(spec.type)}
        assert schema["properties"]["schema_version"] == {"type": "integer", "const": messages.SCHEMA_VERSION}
    gt = embedded["rams.GroundTruth"]["properties"]
    assert gt["name"] == {"type": "string"} and "ignore" in gt["objects"]["items"]["properties"]
    assert embedded["rams.Inference"]["properties"]["capture_time"]["required"] == ["nsec", "sec"]
    assert embedded["rams.TierSwitch"]["properties"]["to"] == {"type": "string", "enum": ["NANO", "SMALL", "MEDIUM"]}
    # a nullable field is typed and optional: the writer leaves a None out
    assert embedded["rams.TierSwitch"]["properties"]["from"]["type"] == "string"
    assert "from" not in embedded["rams.TierSwitch"]["required"] and "R" not in embedded["rams.Inference"]["required"]


def test_every_schema_a_recording_embeds_is_in_the_subset_the_viewers_read(tmp_path):
    """One field the viewers' reader rejects makes its whole topic unreadable in Foxglove and Lichtblick."""
    path = write_every_channel(tmp_path)
    with open(path, "rb") as fh:
        embedded = {s.name: json.loads(s.data) for s in make_reader(fh).get_summary().schemas.values()}
    assert len(embedded) == len(messages.TOPICS)
    for name, schema in embedded.items():
        assert unreadable(schema) == [], name


def test_encode_leaves_out_absent_values_but_keeps_them_inside_free_form_objects():
    assert messages.encode({"R": None, "T": float("nan"), "b": float("inf"), "c": 0.5}) == b'{"c":0.5}'
    assert messages.encode({"kind": "x", "detail": {"r_idle": None, "v": float("nan")}}) == (
        b'{"kind":"x","detail":{"r_idle":null,"v":null}}'
    )


# ----------------------------------------------------------------- version 1 files
V1_INFERENCE = {
    "schema_version": 1,
    "seq": 1,
    "capture_ns": CAPTURE_NS,
    "inference_ns": CAPTURE_NS + 9,
    "source": "kitti/x",
    "frame_w": 1242,
    "frame_h": 375,
    "tier": "SMALL",
    "policy": "safety2",
    "R": 0.2,
    "stalled": False,
    "probe": False,
    "latency_ms": {"pre": 1.0, "infer": 20.0, "post": 2.0},
    "detections": [{"label": "person", "class_id": 0, "conf": 0.9, "box": [0, 0, 10, 20]}],
    "vru": True,
}


def v1_file(path: Path, version_metadata: str | None = "1") -> Path:
    """A recording in the version 1 layout, as RAMS 0.1 wrote it (integer ns times)."""
    v1 = {t: (spec.schema_name, schemas.generate(t, 1)) for t, spec in messages.TOPICS.items()}
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="rams", library="rams-daemon 0.1")
        ch = {}
        for topic, (name, schema) in v1.items():
            if version_metadata is None:  # the oldest files: no metadata, schema without a const
                schema = {
                    **schema,
                    "properties": {k: v for k, v in schema["properties"].items() if k != "schema_version"},
                }
            sid = w.register_schema(name, "jsonschema", json.dumps(schema).encode())
            meta = {} if version_metadata is None else {"schema_version": version_metadata}
            ch[topic] = w.register_channel(topic, "json", sid, metadata=meta)
        msgs = [
            (messages.CONFIG, {"schema_version": 1, "config": {"policy": {"name": "safety2"}}}),
            (
                messages.CALIBRATION,
                {
                    "schema_version": 1,
                    "r_idle": 0.05,
                    "theta_low": 0.15,
                    "theta_high": 0.3,
                    "n": 60,
                    "std": 0.01,
                    "min": 0.04,
                    "max": 0.06,
                    "host": "h",
                    "time_unix": 1.0,
                    "signals": ["cpu"],
                    "mode": "measured",
                    "attempts": 1,
                },
            ),
            (
                messages.PRESSURE,
                {
                    "schema_version": 1,
                    "seq": 1,
                    "t": 5.0,
                    "R": 0.4,
                    "c": 0.5,
                    "m": 0.2,
                    "T": None,
                    "b": None,
                    "available": ["cpu", "mem"],
                    "cpu_source": "system",
                },
            ),
            (messages.INFERENCE, V1_INFERENCE),
            (messages.INFERENCE, {**V1_INFERENCE, "seq": 2, "capture_ns": CAPTURE_NS + 10**8}),
            (
                messages.IMAGE,
                {
                    "timestamp": {"sec": 1, "nsec": 0},
                    "frame_id": "camera",
                    "format": "jpeg",
                    "data": __import__("base64")
                    .b64encode(cv2.imencode(".jpg", np.zeros((8, 8, 3), np.uint8))[1].tobytes())
                    .decode(),
                    "schema_version": 1,
                },
            ),
        ]
        for i, (topic, payload) in enumerate(msgs):
            w.add_message(ch[topic], log_time=i, data=json.dumps(payload).encode(), publish_time=i)
        w.finish()
    return path


@pytest.mark.parametrize("metadata", ["1", None], ids=["v1-metadata", "oldest-no-metadata"])
def test_version_1_files_are_read_in_the_current_layout(tmp_path, metadata):
    path = v1_file(tmp_path / "v1.mcap", metadata)
    with open(path, "rb") as fh:
        decoded = [
            d
            for _, ch, _, d in make_reader(fh, decoder_factories=[messages.DecoderFactory()]).iter_decoded_messages(
                topics=[messages.INFERENCE]
            )
        ]
    assert decoded[0]["capture_time"] == messages.time_of(CAPTURE_NS) and "capture_ns" not in decoded[0]
    assert messages.ns_of(decoded[0]["inference_time"]) == CAPTURE_NS + 9
    summaries, files, _ = build_report([path])
    assert files[0]["skipped"] == 0 and summaries[0]["N"] == 2 and summaries[0]["policy"] == "safety2"
    (run,) = read_runs([path])[0].values()
    assert [t for t, _, _ in run.series] == pytest.approx([CAPTURE_NS / 1e9, CAPTURE_NS / 1e9 + 0.1])
    trace = TracePressure(path, clock=lambda: 0.0)
    assert trace.skipped == 0 and [s.r for s in trace.samples] == [0.4]
    assert trace.calibration["theta_high"] == 0.3
    assert [f.image.shape for f in RamsFrames([path])] == [(8, 8, 3)]


# ----------------------------------------------------------------- version 2 files: null for an absent value
V2_NULLS = {
    messages.INFERENCE: {
        **{k: v for k, v in V1_INFERENCE.items() if k not in ("capture_ns", "inference_ns")},
        "schema_version": 2,
        "capture_time": messages.time_of(CAPTURE_NS),
        "inference_time": messages.time_of(CAPTURE_NS + 9),
        "R": None,
        "stalled": True,
    },
    messages.PRESSURE: {
        "schema_version": 2,
        **{"seq": 1, "t": 5.0, "R": 0.4, "c": 0.5, "m": 0.2, "T": None, "b": None, "throttled": None},
        **{"available": ["cpu", "mem"], "cpu_source": "system"},
    },
    messages.TIER_SWITCH: {"schema_version": 2, "t": 5.0, "from": None, "to": "MEDIUM", "R": None, "reason": "stall"},
    messages.CALIBRATION: {
        "schema_version": 2,
        **{"r_idle": None, "theta_low": 0.15, "theta_high": 0.3, "n": 0, "std": 0.0, "min": None, "max": None},
        **{"host": "h", "time_unix": 1.0, "signals": ["cpu"], "mode": "fixed", "attempts": 0},
    },
}


def test_version_2_files_with_null_values_read_as_the_left_out_values_of_version_3(tmp_path):
    path = tmp_path / "v2.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="rams", library="rams-daemon 0.2")
        for i, (topic, payload) in enumerate(V2_NULLS.items()):
            schema = schemas.generate(topic, 2)
            jsonschema.Draft202012Validator(schema).validate(payload)  # a restored version 2 schema fits its nulls
            sid = w.register_schema(messages.TOPICS[topic].schema_name, "jsonschema", json.dumps(schema).encode())
            ch = w.register_channel(topic, "json", sid, metadata={"schema_version": "2"})
            w.add_message(ch, log_time=i, data=json.dumps(payload).encode(), publish_time=i)
        w.finish()
    with open(path, "rb") as fh:
        old = {
            ch.topic: d
            for _, ch, _, d in make_reader(fh, decoder_factories=[messages.DecoderFactory()]).iter_decoded_messages()
        }
    for topic, payload in V2_NULLS.items():
        left_out = {k: v for k, v in payload.items() if v is not None}
        assert old[topic] == messages.Decoder(topic)(messages.encode({**left_out, "schema_version": 3})) | {
            "schema_version": 2
        }
    assert old[messages.PRESSURE]["T"] is None and old[messages.TIER_SWITCH]["from"] is None
    trace = TracePressure(path, clock=lambda: 0.0)
    assert [s.temp_c for s in trace.samples] == [None] and trace.calibration["r_idle"] is None


def test_a_newer_layout_version_is_refused_naming_it(tmp_path):
    path = v1_file(tmp_path / "v9.mcap", "9")
    summaries, files, _ = build_report([path])
    assert files[0]["skipped"] == 4 and summaries == []  # config, calibration and two inferences
    assert files[0]["skipped_first"] == f"{messages.CONFIG}: unknown schema_version 9 (this RAMS reads (1, 2, 3))"


@pytest.mark.parametrize(
    "payload, why",
    [
        (dict(V1_INFERENCE, tier="XYZ"), "tier"),
        (dict(V1_INFERENCE, latency_ms={"pre": float("nan")}), "latency_ms.pre is not a finite number"),
        (dict(V1_INFERENCE, capture_ns=-5), "capture_ns"),
        (dict(V1_INFERENCE, latency_ms={"pre": "20"}), "latency_ms.pre"),
        (
            dict(V1_INFERENCE, detections=[{"label": "person", "conf": 0.5, "box": [0, 0, 1, 1]}]),
            "detections[0].class_id is missing",
        ),
    ],
)
def test_decoder_names_the_field_it_refuses(payload, why):
    with pytest.raises(messages.BadRecord, match=re.escape(f"{messages.INFERENCE}: {why}")):
        messages.Decoder(messages.INFERENCE, 1)(json.dumps(payload).encode())


# ----------------------------------------------------------------- docs/recording.md
DOC = (REPO / "docs" / "recording.md").read_text()


def doc_row(first_cell: str) -> str:
    rows = [line for line in DOC.splitlines() if line.startswith(f"| `{first_cell}` |")]
    assert len(rows) == 1, f"docs/recording.md has no single table row for {first_cell}"
    return rows[0]


def field_names(tp) -> set[str]:
    """Every field name of a typed definition, nested ones included."""
    names: set[str] = set()
    todo, done = [tp], set()
    while todo:
        t = todo.pop()
        origin = typing.get_origin(t)
        if typing.is_typeddict(t) and t not in done:
            done.add(t)
            hints = typing.get_type_hints(t, include_extras=True)
            names |= set(hints)
            todo += hints.values()
        elif origin is not None:
            todo += [a for a in typing.get_args(t) if not isinstance(a, (str, int, bytes))]
    return names - {"schema_version"}


def test_docs_list_every_topic_and_every_field():
    for topic, spec in messages.TOPICS.items():
        row = doc_row(topic)
        assert f"`{spec.schema_name}`" in row
        missing = sorted(f for f in field_names(spec.type) if f"`{f}`" not in row)
        assert missing == [], f"docs/recording.md: {topic} does not document {missing}"
    assert "`throttled`" in doc_row(messages.PRESSURE) and "`name`" in doc_row(messages.GROUND_TRUTH)


def emitted_event_kinds() -> set[str]:
    """Every event kind the package emits: ``.event("kind", ...)``, ``_event(...)``, ``_emit("kind", ...)``,
    ``on_event("kind", ...)``, and the sources' ``_set_state("state")`` recorded as ``source-state``."""
    kinds = set()
    for path in (REPO / "rams_daemon").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, ast.Call) or not node.args:
                continue
            name = getattr(node.func, "attr", getattr(node.func, "id", ""))
            arg = node.args[0]
            if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                if name in ("event", "_event", "_emit", "on_event"):
                    kinds.add(arg.value)
                elif name == "_set_state":
                    kinds.add(f"source-{arg.value}")
    return kinds


def test_docs_list_every_event_kind_the_code_emits():
    emitted = emitted_event_kinds()
    assert {"start", "stop", "throttle", "dropped-frames", "recording-degraded", "source-failed"} <= emitted
    assert emitted <= set(messages.EVENT_KINDS), f"undeclared event kinds {emitted - set(messages.EVENT_KINDS)}"
    for kind, (detail, _) in messages.EVENT_KINDS.items():
        row = doc_row(kind)
        fields = [f.split()[0] for f in detail.split(", ")]
        missing = [f for f in fields if f"`{f}`" not in row]
        assert missing == [], f"docs/recording.md: event {kind} does not document {missing}"
