"""Crafted and damaged inputs to the offline tools: a clear message and an exit code, never a traceback.

Recordings are written with the project's Recorder (or, for bytes the Recorder
cannot produce, the mcap Writer with the RAMS profile); the real tools run as
subprocesses.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from unittest import mock

import pytest
from mcap.writer import Writer

from rams_daemon.config import RecordingConfig
from rams_daemon.exitcodes import EX_DATAERR, EX_NOINPUT
from rams_daemon.logsetup import json_default
from rams_daemon.recording import Recorder, messages, schemas, writer

REPO = Path(__file__).resolve().parent.parent


def report(*args) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(REPO / "tools" / "swas_report.py"), *map(str, args)],
        capture_output=True,
        text=True,
        timeout=120,
    )


def inference(seq: int = 1, **changes) -> dict:
    msg = {
        "seq": seq,
        "capture_time": {"sec": 0, "nsec": 1_000_000 * seq},
        "inference_time": {"sec": 0, "nsec": 2_000_000 * seq},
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
    msg.update(changes)
    return msg


def legacy_encode(obj: dict) -> bytes:
    """How RAMS 0.1 encoded messages: NaN and Infinity written as bare (invalid JSON) tokens."""
    return json.dumps(obj, separators=(",", ":"), default=json_default).encode()


def record(path: Path, records: list[tuple[str, dict]]) -> Path:
    """A closed RAMS recording holding ``records``, written by the Recorder; returns its path.

    Encoded as RAMS 0.1 did, so a NaN stays a NaN token (today's Recorder writes null).
    """
    cfg = RecordingConfig(dir=str(path), budget_bytes=0, min_free_bytes=0)
    with mock.patch.object(writer, "encode", legacy_encode):
        rec = Recorder(cfg, host="crafted", header=lambda: {messages.CONFIG: {"config": {}}}).open()
        for topic, payload in records:
            assert rec.write(topic, payload)
        return rec.close()


def raw_record(path: Path, records: list[tuple[str, bytes]], profile: str = messages.PROFILE) -> Path:
    """An MCAP file with the RAMS channels and raw message bytes the Recorder would never write."""
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile=profile, library="crafted")
        channels = {}
        for topic, (name, schema) in schemas.SCHEMAS.items():
            sid = w.register_schema(name, "jsonschema", json.dumps(schema).encode())
            channels[topic] = w.register_channel(topic, "json", sid)
        for i, (topic, data) in enumerate(records):
            w.add_message(channels[topic], log_time=i, data=data, publish_time=i)
        w.finish()
    return path


def no_traceback(res: subprocess.CompletedProcess) -> None:
    assert "Traceback" not in res.stderr, res.stderr
    assert "Traceback" not in res.stdout


NAN, BIG = float("nan"), 1e308
BAD_RECORDS = {
    # nine crafted recordings that once crashed the report
    "source-int": (messages.INFERENCE, inference(2, source=5), "source"),
    "tier-unknown": (messages.INFERENCE, inference(2, tier="XYZ"), "tier"),
    "policy-int": (messages.INFERENCE, inference(2, policy=7), "policy"),
    "latency-string": (
        messages.INFERENCE,
        inference(2, latency_ms={"pre": 1.0, "infer": "20", "post": 2.0}),
        "latency_ms.infer",
    ),
    "latency-nan": (
        messages.INFERENCE,
        inference(2, latency_ms={"pre": NAN, "infer": 20.0, "post": 2.0}),
        "latency_ms.pre",
    ),
    "latency-1e308": (
        messages.INFERENCE,
        inference(2, latency_ms={"pre": BIG, "infer": BIG, "post": BIG}),
        "latency_ms.pre",
    ),
    "latency-not-object": (messages.INFERENCE, inference(2, latency_ms="fast"), "latency_ms"),
    "seq-missing": (messages.INFERENCE, {k: v for k, v in inference(2).items() if k != "seq"}, "seq"),
    "seq-string": (messages.INFERENCE, inference("2"), "seq"),
    # the same fault in the other fields the report reads
    "r-string": (messages.INFERENCE, inference(2, R="high"), "R"),
    "r-nan": (messages.INFERENCE, inference(2, R=NAN), "R"),
    "vru-string": (messages.INFERENCE, inference(2, vru="yes"), "vru"),
    "capture-string": (messages.INFERENCE, inference(2, capture_time="now"), "capture_time"),
    "capture-nsec-too-big": (
        messages.INFERENCE,
        inference(2, capture_time={"sec": 1, "nsec": 10**9}),
        "capture_time.nsec",
    ),
    "detections-object": (messages.INFERENCE, inference(2, detections={"label": "person"}), "detections"),
    "detection-conf-string": (
        messages.INFERENCE,
        inference(2, detections=[{"label": "person", "class_id": 0, "conf": "high", "box": [0, 0, 1, 1]}]),
        "detections[0].conf",
    ),
    "detection-box-short": (
        messages.INFERENCE,
        inference(2, detections=[{"label": "person", "class_id": 0, "conf": 0.5, "box": [0, 0, 1]}]),
        "detections[0].box",
    ),
    "detection-label-int": (
        messages.INFERENCE,
        inference(2, detections=[{"label": 3, "class_id": 0, "conf": 0.5, "box": [0, 0, 1, 1]}]),
        "detections[0].label",
    ),
    "gt-objects-string": (messages.GROUND_TRUTH, {"seq": 1, "source": "kitti/x", "objects": "none"}, "objects"),
    "gt-box-nan": (
        messages.GROUND_TRUTH,
        {
            "seq": 1,
            "source": "kitti/x",
            "objects": [{"label": "person", "kitti_type": "Pedestrian", "box": [0, 0, NAN, 1], "ignore": False}],
        },
        "objects[0].box",
    ),
    "gt-seq-null": (messages.GROUND_TRUTH, {"seq": None, "source": "kitti/x", "objects": []}, "seq"),
    "config-accuracy-string": (
        messages.CONFIG,
        {"config": {"models": {"nano": {"accuracy": "high"}}}},
        "config.models.nano.accuracy",
    ),
    "config-models-list": (messages.CONFIG, {"config": {"models": [1, 2]}}, "config.models"),
    "config-vru-conf-nan": (messages.CONFIG, {"config": {"policy": {"vru_conf": NAN}}}, "config.policy.vru_conf"),
    "config-not-object": (messages.CONFIG, {"config": 7}, "config"),
    "event-count-string": (
        messages.EVENTS,
        {"kind": "dropped-frames", "t": 1.0, "detail": {"count": "many"}},
        "detail.count",
    ),
    "event-detail-list": (messages.EVENTS, {"kind": "dropped-frames", "t": 1.0, "detail": [3]}, "detail"),
}


@pytest.mark.parametrize("case", sorted(BAD_RECORDS))
def test_report_skips_a_bad_record_and_counts_it(tmp_path, case):
    topic, payload, field = BAD_RECORDS[case]
    path = record(tmp_path, [(messages.INFERENCE, inference(1)), (topic, payload)])
    res = report(path)
    no_traceback(res)
    assert res.returncode == 0, res.stderr
    assert f"warning: skipped 1 bad record(s) in {path}; first: {topic}: {field}" in res.stderr
    assert f"{path}: 1 skipped; first: {topic}: {field}" in res.stdout
    # the good record still makes its run, the bad inference is not counted
    assert "| safety2 @ x | 1 |" in res.stdout and res.stdout.count(" @ ") == 1


def test_report_json_and_plots_over_every_bad_record(tmp_path):
    gt = {
        "seq": 1,
        "source": "kitti/x",
        "objects": [{"label": "person", "kitti_type": "Pedestrian", "box": [0, 0, 10, 20], "ignore": False}],
    }
    path = record(
        tmp_path / "rec",
        [(messages.GROUND_TRUTH, gt), (messages.INFERENCE, inference(1))]
        + [(topic, payload) for topic, payload, _ in BAD_RECORDS.values()],
    )
    res = report(path, "--json", "--plots", tmp_path / "plots")
    no_traceback(res)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["files"][0]["skipped"] == len(BAD_RECORDS)
    assert out["files"][0]["skipped_first"].startswith(messages.INFERENCE + ": ")
    assert [(r["policy"], r["source"], r["N"]) for r in out["runs"]] == [("safety2", "kitti/x", 1)]
    assert out["runs"][0]["vru"]["tp"] == 1  # the good ground truth matched the good detection
    assert len(list((tmp_path / "plots").glob("*.png"))) == 4


def test_report_skips_records_that_are_not_json(tmp_path):
    good = json.dumps(inference(1)).encode()
    path = raw_record(
        tmp_path / "crafted.mcap",
        [
            (messages.INFERENCE, good),
            (messages.INFERENCE, b"\xff\xfe{"),
            (messages.INFERENCE, b"[1, 2]"),
            (messages.GROUND_TRUTH, b"{"),
        ],
    )
    res = report(path)
    no_traceback(res)
    assert res.returncode == 0, res.stderr
    assert f"skipped 3 bad record(s) in {path}" in res.stderr
    assert "not JSON" in res.stderr
    assert "| safety2 @ x | 1 |" in res.stdout  # the good record still makes a run
    assert "## Skipped records" in res.stdout


def test_bad_records_do_not_change_the_figures(tmp_path):
    good = [(messages.INFERENCE, inference(i)) for i in range(1, 4)]
    clean = record(tmp_path / "clean", good)
    dirty = record(
        tmp_path / "dirty",
        good[:2]
        + [(messages.INFERENCE, inference(9, tier="XYZ")), (messages.INFERENCE, inference(9, latency_ms={"pre": NAN}))]
        + good[2:],
    )
    a, b = (json.loads(report(p, "--json").stdout)["runs"] for p in (clean, dirty))
    assert a == b


@pytest.mark.parametrize(
    "content",
    [os.urandom(4096), b"", b"\x89MCAP0\r\n", b"not an mcap at all\n"],
    ids=["random", "empty", "magic-only", "text"],
)
def test_report_refuses_a_file_that_is_not_a_rams_recording(tmp_path, content):
    path = tmp_path / "x.mcap"
    path.write_bytes(content)
    res = report(path)
    no_traceback(res)
    assert res.returncode == EX_DATAERR
    assert f"{path}: not a RAMS recording" in res.stderr
    assert res.stdout == ""


def test_report_refuses_an_mcap_of_another_profile(tmp_path):
    path = raw_record(tmp_path / "ros.mcap", [], profile="ros2")
    res = report(path)
    no_traceback(res)
    assert res.returncode == EX_DATAERR
    assert f"{path}: not a RAMS recording (MCAP profile 'ros2'" in res.stderr


def test_report_missing_or_unreadable_input_is_noinput(tmp_path):
    res = report(tmp_path / "none.mcap")
    assert res.returncode == EX_NOINPUT and "no such file or directory" in res.stderr
    good = record(tmp_path, [(messages.INFERENCE, inference(1))])
    if os.geteuid() != 0:
        good.chmod(0)
        res = report(good)
        no_traceback(res)
        assert res.returncode == EX_NOINPUT and f"{good}: cannot read" in res.stderr


# ----------------------------------------------------------------- replay
LABEL = b"Pedestrian 0.00 0 -0.20 10.0 5.0 30.0 40.0 1.89 0.48 1.20 1.84 1.47 8.41 0.01\n"
TRACK_LABEL = b"0 1 Pedestrian 0 0 -0.20 10.0 5.0 30.0 40.0 1.89 0.48 1.20 1.84 1.47 8.41 0.01\n"


def replay_tool(*args, overrides=()) -> subprocess.CompletedProcess:
    cmd = [sys.executable, str(REPO / "tools" / "replay.py"), *map(str, args)]
    for o in overrides:
        cmd += ["--set", o]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300)


def image(path: Path) -> Path:
    import cv2
    import numpy as np

    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), np.full((48, 64, 3), 100, np.uint8))
    return path


def huge_png(path: Path) -> Path:
    """A valid PNG whose header claims 40000 x 40000 pixels (OpenCV raises instead of returning None)."""
    import struct
    import zlib

    data = bytearray(image(path).read_bytes())
    data[16:24] = struct.pack(">II", 40000, 40000)
    data[29:33] = struct.pack(">I", zlib.crc32(bytes(data[12:29])))
    path.write_bytes(bytes(data))
    return path


def kitti_object_dir(root: Path, label: bytes | None = LABEL) -> Path:
    image(root / "image_2" / "000000.png")
    if label is not None:
        (root / "label_2").mkdir(parents=True)
        (root / "label_2" / "000000.txt").write_bytes(label)
    return root


def kitti_tracking_dir(root: Path, names=("000000.png",), label: bytes = TRACK_LABEL) -> Path:
    for name in names:
        image(root / "image_02" / "0000" / name)
    (root / "label_02").mkdir(parents=True)
    (root / "label_02" / "0000.txt").write_bytes(label)
    return root


def kitti_raw_dir(root: Path, stamps: bytes) -> Path:
    image(root / "image_02" / "data" / "0000000000.png")
    image(root / "image_02" / "data" / "0000000001.png")
    (root / "image_02" / "timestamps.txt").write_bytes(stamps)
    return root


GOOD_STAMPS = b"2011-09-26 13:02:25.964389445\n2011-09-26 13:02:26.068543000\n"
BAD_INPUTS = {
    "object-label-latin1": (
        lambda r: kitti_object_dir(r, LABEL + b"Cyclist 0 0 0 1 2 3 4 # caf\xe9\n"),
        "label_2/000000.txt:2: not UTF-8 text (byte 0xe9",
    ),
    "object-label-nan-box": (
        lambda r: kitti_object_dir(r, b"Pedestrian 0 0 0 nan 5 30 40\n"),
        "label_2/000000.txt:1: bad KITTI label line",
    ),
    "tracking-label-latin1": (
        lambda r: kitti_tracking_dir(r, label=b"0 1 Pedestrian 0 0 0 1 2 3 4 \xe9\n"),
        "label_02/0000.txt:1: not UTF-8 text (byte 0xe9",
    ),
    "tracking-image-abc": (
        lambda r: kitti_tracking_dir(r, names=("000000.png", "abc.png")),
        "image_02/0000/abc.png: not a KITTI frame name",
    ),
    "raw-timestamps-garbage": (
        lambda r: kitti_raw_dir(r, b"yesterday\nlater\n"),
        "image_02/timestamps.txt:1: bad timestamp 'yesterday'",
    ),
    "raw-timestamps-latin1": (
        lambda r: kitti_raw_dir(r, GOOD_STAMPS + b"\xe9t\xe9\n"),
        "image_02/timestamps.txt:3: not UTF-8 text",
    ),
    "raw-timestamps-backwards": (
        lambda r: kitti_raw_dir(r, b"2011-09-26 13:02:26.0\n2011-09-26 13:02:25.0\n"),
        "image_02/timestamps.txt:2: timestamp '2011-09-26 13:02:25.0' is earlier",
    ),
    "raw-timestamps-trailing": (
        lambda r: kitti_raw_dir(r, b"2011-09-26 13:02:25.964389445 UTC\n" * 2),
        "image_02/timestamps.txt:1: bad timestamp",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_INPUTS))
def test_replay_bad_input_is_a_data_error(tmp_path, case):
    make, message = BAD_INPUTS[case]
    root = make(tmp_path / "in")
    res = replay_tool(root, "--out", tmp_path / "out.mcap")
    no_traceback(res)
    assert res.returncode == EX_DATAERR, res.stderr
    assert f"error: {root}/{message}" in res.stderr
    assert not (tmp_path / "out.mcap").exists()


def test_replay_missing_input_is_noinput(tmp_path):
    res = replay_tool(tmp_path / "none", "--out", tmp_path / "out.mcap")
    no_traceback(res)
    assert res.returncode == EX_NOINPUT and f"{tmp_path / 'none'}: no such file or directory" in res.stderr


@pytest.mark.parametrize("out", ["plain/out.mcap", "plain/dir", "plain"])
def test_replay_out_that_cannot_be_created_is_cantcreat(tmp_path, out):
    from rams_daemon.exitcodes import EX_CANTCREAT

    (tmp_path / "plain").write_bytes(b"a regular file, kept")
    res = replay_tool(kitti_object_dir(tmp_path / "in", label=None), "--out", tmp_path / out)
    no_traceback(res)
    assert res.returncode == EX_CANTCREAT, res.stderr
    assert f"{tmp_path / 'plain'}: exists and is not a directory (--out {tmp_path / out})" in res.stderr
    assert (tmp_path / "plain").read_bytes() == b"a regular file, kept"


def test_replay_skips_an_image_opencv_refuses_and_counts_it(tmp_path):
    from assets import dev_overrides

    root = tmp_path / "in"
    image(root / "image_2" / "000000.png")
    huge_png(root / "image_2" / "000001.png")
    image(root / "image_2" / "000002.png")
    res = replay_tool(
        root, "--out", tmp_path / "out.mcap", "--pressure", "const:0.1", overrides=dev_overrides(tmp_path)
    )
    no_traceback(res)
    assert res.returncode == 0, res.stderr
    assert "replayed:  2 frames" in res.stdout and "1 unreadable skipped" in res.stdout
    assert (tmp_path / "out.mcap").is_file()


@pytest.mark.parametrize(
    "args, message",
    [
        (["--fps", "0"], "argument --fps: expected a finite number in (0, 1e+06], got '0'"),  # was ZeroDivisionError
        (["--fps", "nan"], "argument --fps: expected a finite number in (0, 1e+06], got 'nan'"),  # was ValueError
        (["--r-idle", "nan"], "argument --r-idle: expected a finite number in [0, 1], got 'nan'"),  # was accepted
        (["--max-frames", "-3"], "argument --max-frames: expected a whole number >= 1, got '-3'"),  # was 0 frames, rc 0
    ],
    ids=["fps-zero", "fps-nan", "r-idle-nan", "max-frames-negative"],
)
def test_replay_refuses_bad_numbers_on_the_command_line(tmp_path, args, message):
    res = replay_tool(kitti_object_dir(tmp_path / "in", label=None), "--out", tmp_path / "o.mcap", *args)
    no_traceback(res)
    assert res.returncode == 64 and message in res.stderr  # EX_USAGE (argparse's own code was 2)


GOOD_STEP = b'{"t": 0, "pressure": 0.1}\n'
BAD_TRACES = {
    "nested": (b"[" * 3000 + b"\n", ":2: not valid JSON: RecursionError"),  # was RecursionError, rc 1
    "giant-int": (b'{"t": ' + b"9" * 5000 + b', "pressure": 0.1}\n', ":2: not valid JSON: ValueError"),
    "t-nan": (b'{"t": NaN, "pressure": 0.1}\n', ":2: 't' must be a number, got nan"),  # was accepted
    "pressure-inf": (b'{"t": 1, "pressure": Infinity}\n', ":2: 'pressure' must be a number or null, got inf"),
    "latency-inf": (b'{"t": 1, "pressure": 0.1, "latency_ms": 1e400}\n', ":2: 'latency_ms' must be a non-negative"),
    "class-id-inf": (
        b'{"t": 1, "pressure": 0.1, "detections": [{"label": "person", "conf": 0.5, '
        b'"box": [0, 0, 1, 1], "class_id": 1e400}]}\n',
        ":2: bad detection",
    ),  # was OverflowError
    "conf-nan": (
        b'{"t": 1, "pressure": 0.1, "detections": [{"label": "person", "conf": NaN, "box": [0, 0, 1, 1]}]}\n',
        ":2: bad detection",
    ),
    "latin1": (b'{"t": 1, "pressure": 0.1, "note": "caf\xe9"}\n', ": not UTF-8 text"),
}


@pytest.mark.parametrize("case", sorted(BAD_TRACES))
def test_replay_trace_bad_line_is_a_data_error(tmp_path, case):
    line, message = BAD_TRACES[case]
    trace = tmp_path / "t.jsonl"
    trace.write_bytes(GOOD_STEP + line)
    res = replay_tool("trace", trace, "--policy", "safety2", "--r-idle", "0.05")
    no_traceback(res)
    assert res.returncode == EX_DATAERR, res.stderr
    assert f"error: {trace}{message}" in res.stderr


def test_bad_recorded_frames_are_skipped_not_the_rest_of_the_file(tmp_path):
    """A RAMS recording as replay input: one bad JPEG payload used to end the whole file."""
    import base64

    import numpy as np

    from rams_daemon.config import ImagesConfig
    from rams_daemon.replay import open_input

    cfg = RecordingConfig(
        dir=str(tmp_path / "rec"), budget_bytes=0, min_free_bytes=0, images=ImagesConfig(enabled=True, rate_hz=1000)
    )
    rec = Recorder(cfg, header=dict).open()
    frame = np.full((48, 64, 3), 90, np.uint8)
    huge = base64.b64encode(huge_png(tmp_path / "huge.png").read_bytes()).decode()
    rec.image(frame, capture_ns=1_000, t=0.0)
    for data in (5, huge, "!!not base64!!"):
        assert rec.write(
            messages.IMAGE, {"timestamp": {"sec": 0, "nsec": 0}, "frame_id": "camera", "data": data, "format": "jpeg"}
        )
    rec.image(frame, capture_ns=2_000, t=1.0)
    frames = open_input(rec.close())
    assert [f.image.shape for f in frames] == [(48, 64, 3)] * 2
    assert frames.skipped == 3


def test_report_plots_under_a_regular_file_is_cantcreat(tmp_path):
    from rams_daemon.exitcodes import EX_CANTCREAT

    path = record(tmp_path / "rec", [(messages.INFERENCE, inference(1))])
    (tmp_path / "plain").write_text("kept\n")
    res = report(path, "--plots", tmp_path / "plain" / "plots")
    no_traceback(res)
    assert res.returncode == EX_CANTCREAT
    plots = tmp_path / "plain" / "plots"
    assert res.stderr.splitlines() == [f"error: {tmp_path / 'plain'}: exists and is not a directory (--plots {plots})"]
    assert res.stdout == ""  # checked before the report: before, the whole report was printed first


def test_replay_never_replaces_an_existing_out_file_unless_asked(tmp_path):
    from rams_daemon.exitcodes import EX_CANTCREAT

    out = tmp_path / "out.mcap"
    out.write_bytes(b"an earlier replay, kept")
    res = replay_tool(kitti_object_dir(tmp_path / "in", label=None), "--out", out)
    no_traceback(res)
    assert res.returncode == EX_CANTCREAT and f"{out}: exists" in res.stderr and "--overwrite" in res.stderr
    assert out.read_bytes() == b"an earlier replay, kept"  # before: silently replaced
    assert not list(tmp_path.glob(".rams-replay-*"))


def test_replay_skips_a_fifo_among_the_images_instead_of_blocking(tmp_path):
    from sources.test_sources import release_fifo

    from assets import dev_overrides

    root = tmp_path / "in"
    image(root / "image_2" / "000000.png")
    os.mkfifo(root / "image_2" / "000001.png")
    image(root / "image_2" / "000002.png")
    try:
        res = replay_tool(
            root, "--out", tmp_path / "out.mcap", "--pressure", "const:0.1", overrides=dev_overrides(tmp_path)
        )  # before: blocked opening the FIFO until the timeout
    finally:
        release_fifo(root / "image_2" / "000001.png")
    no_traceback(res)
    assert res.returncode == 0, res.stderr
    assert "replayed:  2 frames" in res.stdout and "1 unreadable skipped" in res.stdout


def test_export_into_a_folder_below_a_regular_file_is_cantcreat(tmp_path):
    from rams_daemon.exitcodes import EX_CANTCREAT

    path = record(tmp_path / "rec", [(messages.INFERENCE, inference(1))])
    (tmp_path / "plain").write_text("kept\n")
    bag = tmp_path / "plain" / "bag"
    res = subprocess.run(
        [sys.executable, "-m", "rams_daemon", "export", str(path), "--ros2", str(bag)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    no_traceback(res)
    assert res.returncode == EX_CANTCREAT  # before: "plain: no such directory", which it is not
    assert res.stderr.strip().splitlines() == [
        f"error: {tmp_path / 'plain'}: exists and is not a directory (--ros2 {bag})"
    ]


def as_nobody(*args) -> subprocess.CompletedProcess:
    """A ``rams`` command run as the unprivileged user nobody."""
    import pwd

    uid = pwd.getpwnam("nobody").pw_uid

    def drop():
        os.setgroups([])
        os.setgid(uid)
        os.setuid(uid)

    return subprocess.run(
        [sys.executable, "-m", "rams_daemon", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=drop,
        cwd=REPO,
    )


@pytest.mark.parametrize(
    "args, code, message",
    [
        (["recover", "{d}/x.mcap.active"], 74, "error: {d}/x.mcap.active: cannot read: Permission denied"),
        (["report", "{d}/x.mcap"], 66, "error: {d}/x.mcap: cannot read: Permission denied"),
        (["sweep", "{d}/c.mcap", "--pressure", "const:0.5"], 66, "error: {d}/c.mcap: cannot read: Permission denied"),
    ],
    ids=["recover", "report", "sweep"],
)
def test_inputs_below_a_folder_that_may_not_be_searched_are_one_line_errors(args, code, message):
    import shutil
    import tempfile

    if os.geteuid() != 0:
        pytest.skip("needs root to run the command as another user")
    locked = tempfile.mkdtemp(prefix="rams-locked-")  # 0700, owned by root
    try:
        res = as_nobody(*[a.format(d=locked) for a in args])
    finally:
        shutil.rmtree(locked)
    no_traceback(res)  # before: PermissionError tracebacks, exit 70 or 1
    assert res.returncode == code, res.stderr
    assert [ln for ln in res.stderr.splitlines() if "onnxruntime" not in ln] == [message.format(d=locked)]
