"""``rams export --ros2``: a daemon recording of the demo clip (images on) as a ROS 2 bag, read back
by rosbags' AnyReader with nothing but the bag (no RAMS types, no vision_msgs installed)."""

import base64
import json
import subprocess
from pathlib import Path

import pytest
from mcap.reader import make_reader

from assets import RAMS, asset, dev_sets

from rams_daemon.recording import schemas

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("export")
    args = RAMS + [
        "run",
        "--config",
        "/dev/null",
        "--source",
        f"file:{asset('media', 'vtest.avi')}",
        "--max-frames",
        "8",
        *dev_sets(tmp, "recording.images.enabled=true", "recording.images.rate_hz=1000.0", "source.realtime=false"),
    ]
    res = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    files = sorted((tmp / "rec").glob("rams-*.mcap"))
    assert len(files) == 1
    return files[0]


def recorded(path):
    out = {}
    with open(path, "rb") as fh:
        for _s, ch, msg in make_reader(fh).iter_messages():
            out.setdefault(ch.topic, []).append(json.loads(msg.data))
    return out


def read_bag(bag):
    from rosbags.highlevel import AnyReader

    out = {}
    with AnyReader([bag]) as reader:  # no default typestore: the bag's own definitions only
        types = {c.topic: c.msgtype for c in reader.connections}
        for conn, stamp, raw in reader.messages():
            out.setdefault(conn.topic, []).append((stamp, reader.deserialize(raw, conn.msgtype)))
    return types, out


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_exported_bag_reads_back_with_identical_detections_and_images(recording, tmp_path, storage):
    bag = tmp_path / "demo_bag"
    res = subprocess.run(
        RAMS + ["export", str(recording), "--ros2", str(bag), "--storage", storage], capture_output=True, text=True
    )
    assert res.returncode == 0, res.stderr
    assert (bag / "metadata.yaml").is_file() and list(bag.glob("*.db3" if storage == "sqlite3" else "*.mcap"))
    rec = recorded(recording)
    types, msgs = read_bag(bag)
    assert types["/rams/detections"] == "vision_msgs/msg/Detection2DArray"
    assert types[schemas.IMAGE] == "sensor_msgs/msg/CompressedImage"
    assert types["/rams/tier"] == "rams_msgs/msg/TierState" and types[schemas.PRESSURE] == "rams_msgs/msg/Pressure"

    inference = rec[schemas.INFERENCE]
    dets = msgs["/rams/detections"]
    assert len(dets) == len(inference) == 8
    assert sum(len(m["detections"]) for m in inference) > 0
    for m, (stamp, arr) in zip(inference, dets):
        capture_ns = m["capture_time"]["sec"] * 10**9 + m["capture_time"]["nsec"]  # layout v2
        assert stamp == capture_ns
        assert arr.header.stamp.sec * 10**9 + arr.header.stamp.nanosec == capture_ns
        got = [
            (
                d.results[0].hypothesis.class_id,
                d.results[0].hypothesis.score,
                [
                    d.bbox.center.position.x - d.bbox.size_x / 2,
                    d.bbox.center.position.y - d.bbox.size_y / 2,
                    d.bbox.center.position.x + d.bbox.size_x / 2,
                    d.bbox.center.position.y + d.bbox.size_y / 2,
                ],
            )
            for d in arr.detections
        ]
        want = [(d["label"], d["conf"], d["box"]) for d in m["detections"]]
        assert [(c, s) for c, s, _b in got] == [(c, s) for c, s, _b in want]  # classes, scores exact
        for (_c, _s, gb), (_c2, _s2, wb) in zip(got, want):  # centre/size in float64: within 1e-9 px
            assert gb == pytest.approx(wb, abs=1e-9)
    assert [s.tier for _t, s in msgs["/rams/tier"]] == [m["tier"] for m in inference]

    images = rec[schemas.IMAGE]
    assert len(images) == len(msgs[schemas.IMAGE]) > 0
    for m, (_stamp, img) in zip(images, msgs[schemas.IMAGE]):
        assert bytes(img.data) == base64.b64decode(m["data"]) and img.format == "jpeg"
    assert len(msgs[schemas.PRESSURE]) == len(rec[schemas.PRESSURE])
    assert [json.loads(s.data)["kind"] for _t, s in msgs[schemas.EVENTS]] == [e["kind"] for e in rec[schemas.EVENTS]]
    from rams_daemon.replay import (
        open_input,  # and the bag replays: its one image topic, every frame
    )

    assert len(list(open_input(bag))) == len(images)


def test_export_refuses_an_existing_output_and_foreign_input(recording, tmp_path):
    bag = tmp_path / "b"
    bag.mkdir()
    (bag / "keep").write_text("mine")
    res = subprocess.run(RAMS + ["export", str(recording), "--ros2", str(bag)], capture_output=True, text=True)
    assert res.returncode == 73 and f"{bag}: exists" in res.stderr
    assert [p.name for p in bag.iterdir()] == ["keep"]
    other = tmp_path / "x.bag"
    other.write_bytes(b"#ROSBAG V2.0\n" + b"\x00" * 64)
    res = subprocess.run(RAMS + ["export", str(other), "--ros2", str(tmp_path / "n")], capture_output=True, text=True)
    assert res.returncode == 65 and "not a RAMS recording" in res.stderr and not (tmp_path / "n").exists()


def test_jazzy_export_and_a_cut_recording_exports_what_it_holds(recording, tmp_path):
    cut = tmp_path / "cut.mcap"
    data = Path(recording).read_bytes()
    cut.write_bytes(data[: len(data) * 3 // 4])
    bag = tmp_path / "j"
    res = subprocess.run(
        RAMS + ["export", str(cut), "--ros2", str(bag), "--ros-distro", "jazzy"], capture_output=True, text=True
    )
    assert res.returncode == 0, res.stderr
    assert f"warning: {cut}: damaged after" in res.stderr
    _types, msgs = read_bag(bag)
    assert 0 < len(msgs["/rams/detections"]) <= 8


def test_records_the_bag_cannot_hold_are_skipped_and_counted(tmp_path):
    from rams_daemon.config import RecordingConfig
    from rams_daemon.recording import Recorder
    from rams_daemon.ros2.export import export_ros2

    rec = Recorder(RecordingConfig(dir=str(tmp_path / "r")), header=dict).open()
    rec.write(schemas.PRESSURE, {"seq": -1, "R": 0.5})  # uint64 seq in ROS
    rec.write(
        schemas.PRESSURE,
        {
            "seq": 2,
            "t": 1.0,
            "R": 0.5,
            "c": 0.4,
            "m": 0.2,
            "T": None,
            "b": None,
            "available": ["cpu", "mem"],
            "cpu_source": "system",
        },
    )
    rec.write(schemas.IMAGE, {"data": "not base64!", "format": "jpeg"})
    rec.write(schemas.TIER_SWITCH, {"t": 1.0, "from": None, "to": "NANO", "R": 0.1, "reason": "start"})
    final = rec.close()
    summary = export_ros2([final], tmp_path / "bag")
    assert summary.skipped == 2 and summary.messages == {schemas.PRESSURE: 1, schemas.TIER_SWITCH: 1}
    _types, msgs = read_bag(tmp_path / "bag")
    ((_t, p),) = msgs[schemas.PRESSURE]
    assert p.seq == 2 and p.r == 0.5 and p.temperature_c != p.temperature_c  # NaN: not measured
    ((_t, sw),) = msgs[schemas.TIER_SWITCH]
    assert (sw.from_tier, sw.to_tier, sw.reason) == ("", "NANO", "start")
