"""``rams export --ros2``: a daemon recording of the demo clip (images on) as a ROS 2 bag, read back
by rosbags' AnyReader with nothing but the bag (no RAMS types, no vision_msgs installed)."""

import base64
import json
import subprocess
from pathlib import Path

import pytest
from mcap.reader import make_reader

from assets import RAMS, asset, dev_sets

from rams_daemon.recording import messages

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
    assert types[messages.IMAGE] == "sensor_msgs/msg/CompressedImage"
    assert types["/rams/tier"] == "rams_msgs/msg/TierState" and types[messages.PRESSURE] == "rams_msgs/msg/Pressure"

    inference = rec[messages.INFERENCE]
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

    images = rec[messages.IMAGE]
    assert len(images) == len(msgs[messages.IMAGE]) > 0
    for m, (_stamp, img) in zip(images, msgs[messages.IMAGE]):
        assert bytes(img.data) == base64.b64decode(m["data"]) and img.format == "jpeg"
    assert len(msgs[messages.PRESSURE]) == len(rec[messages.PRESSURE])
    assert [json.loads(s.data)["kind"] for _t, s in msgs[messages.EVENTS]] == [e["kind"] for e in rec[messages.EVENTS]]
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
    rec.write(messages.PRESSURE, {"seq": -1, "R": 0.5})  # uint64 seq in ROS
    rec.write(
        messages.PRESSURE,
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
    rec.write(messages.IMAGE, {"data": "not base64!", "format": "jpeg"})
    rec.write(messages.TIER_SWITCH, {"t": 1.0, "from": None, "to": "NANO", "R": 0.1, "reason": "start"})
    final = rec.close()
    summary = export_ros2([final], tmp_path / "bag")
    assert summary.skipped == 2 and summary.messages == {messages.PRESSURE: 1, messages.TIER_SWITCH: 1}
    _types, msgs = read_bag(tmp_path / "bag")
    ((_t, p),) = msgs[messages.PRESSURE]
    assert p.seq == 2 and p.r == 0.5 and p.temperature_c != p.temperature_c  # NaN: not measured
    ((_t, sw),) = msgs[messages.TIER_SWITCH]
    assert (sw.from_tier, sw.to_tier, sw.reason) == ("", "NANO", "start")


# What each distro's rosbag2 reads: rosbag2_storage's BagMetadata on that distro's branch
# (metadata_io.cpp / yaml.hpp): the version it writes, and whether offered_qos_profiles is a
# YAML string (up to version 8) or a list (version 9).
READS = {"humble": 5, "iron": 7, "jazzy": 9}
INFINITE = {"sec": 9223372036, "nsec": 854775807}  # RMW_DURATION_INFINITE as rosbag2 writes it


def _humble_reads(info):
    """What Humble's YAML::convert<BagMetadata>::decode takes from metadata.yaml, field by field
    (rosbag2 humble, rosbag2_storage/src/rosbag2_storage/metadata_io.cpp): it fails on a missing
    key or one of the wrong YAML type; offered_qos_profiles must be a string."""
    assert isinstance(info["version"], int) and isinstance(info["storage_identifier"], str)
    assert isinstance(info["duration"]["nanoseconds"], int)
    assert isinstance(info["starting_time"]["nanoseconds_since_epoch"], int)
    assert isinstance(info["message_count"], int)
    for t in info["topics_with_message_count"]:
        meta = t["topic_metadata"]
        assert all(isinstance(meta[k], str) for k in ("name", "type", "serialization_format"))
        assert isinstance(meta["offered_qos_profiles"], str)  # a list here is what Humble cannot parse
        assert isinstance(t["message_count"], int)
    assert all(isinstance(p, str) for p in info["relative_file_paths"])
    assert isinstance(info["compression_format"], str) and isinstance(info["compression_mode"], str)
    for f in info["files"]:
        assert isinstance(f["path"], str) and isinstance(f["message_count"], int)
        assert isinstance(f["duration"]["nanoseconds"], int)
        assert isinstance(f["starting_time"]["nanoseconds_since_epoch"], int)


def _reliable_keep_last(profiles, named):
    """One profile, as rosbag2 writes a reliable, volatile keep-last publisher: enums as numbers
    up to version 8 (Humble's Rosbag2QoS), by name in version 9 (Jazzy's rclcpp::QoS encoder)."""
    (p,) = profiles
    want = (
        ("keep_last", "reliable", "volatile", "automatic") if named else (1, 1, 2, 1)
    )  # RMW_QOS_POLICY_HISTORY_KEEP_LAST, RELIABILITY_RELIABLE, DURABILITY_VOLATILE, LIVELINESS_AUTOMATIC
    assert (p["history"], p["reliability"], p["durability"], p["liveliness"]) == want
    assert p["depth"] == 10 and p["avoid_ros_namespace_conventions"] is False
    assert p["deadline"] == p["lifespan"] == p["liveliness_lease_duration"] == INFINITE


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
@pytest.mark.parametrize("distro", [None, "humble", "iron", "jazzy"])  # None: the default, the oldest
def test_bag_metadata_is_what_the_distros_rosbag2_reads(recording, tmp_path, storage, distro):
    import sqlite3

    from ruamel.yaml import YAML  # rosbags' own YAML library

    yaml = YAML(typ="safe")
    bag = tmp_path / "bag"
    args = ["export", str(recording), "--ros2", str(bag), "--storage", storage]
    res = subprocess.run(RAMS + args + (["--ros-distro", distro] if distro else []), capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    distro = distro or "humble"
    info = yaml.load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == READS[distro]
    assert ("ros_distro" in info) == (READS[distro] >= 8) and info.get("ros_distro", distro) == distro
    assert ("type_description_hash" in info["topics_with_message_count"][0]["topic_metadata"]) == (distro != "humble")
    if distro != "jazzy":
        _humble_reads(info)
    for t in info["topics_with_message_count"]:
        qos = t["topic_metadata"]["offered_qos_profiles"]
        _reliable_keep_last(qos if distro == "jazzy" else yaml.load(qos), named=distro == "jazzy")
    # the storage file's own QoS strings, which rosbag2 reads when it lists the topics
    if storage == "mcap":
        with open(bag / info["relative_file_paths"][0], "rb") as fh:
            channels = make_reader(fh).get_summary().channels.values()
            stored = [yaml.load(c.metadata["offered_qos_profiles"]) for c in channels]
    else:
        with sqlite3.connect(bag / info["relative_file_paths"][0]) as con:
            stored = [yaml.load(q) for (q,) in con.execute("SELECT offered_qos_profiles FROM topics")]
    assert stored
    for profiles in stored:
        _reliable_keep_last(profiles, named=distro == "jazzy")
    types, msgs = read_bag(bag)  # and rosbags reads the bag back
    assert sum(map(len, msgs.values())) == info["message_count"] > 0


@pytest.fixture(scope="module")
def replayed(tmp_path_factory):
    """A replay of three labelled KITTI frames (images on): ground truth and a known frame size."""
    tmp = tmp_path_factory.mktemp("replayed")
    out = tmp / "kitti.mcap"
    args = RAMS + [
        "replay",
        str(asset("data", "kitti_object", "training")),
        "--out",
        str(out),
        "--policy",
        "fixed-nano",
        "--max-frames",
        "3",
        *dev_sets(tmp, "recording.images.enabled=true", "recording.images.rate_hz=1000.0"),
    ]
    res = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    return out


def test_ground_truth_camera_info_and_frame_id(replayed, tmp_path):
    bag = tmp_path / "gt"
    res = subprocess.run(
        RAMS + ["export", str(replayed), "--ros2", str(bag), "--frame-id", "kitti_cam2"], capture_output=True, text=True
    )
    assert res.returncode == 0, res.stderr
    rec = recorded(replayed)
    types, msgs = read_bag(bag)
    assert types["/rams/ground_truth"] == "vision_msgs/msg/Detection2DArray"
    assert types["/camera/camera_info"] == "sensor_msgs/msg/CameraInfo"
    gts = msgs["/rams/ground_truth"]
    assert len(gts) == len(rec[messages.GROUND_TRUTH]) == 3
    for m, (_stamp, arr) in zip(rec[messages.GROUND_TRUTH], gts):
        got = [
            (
                d.results[0].hypothesis.class_id,
                d.results[0].hypothesis.score,
                d.bbox.center.position.x - d.bbox.size_x / 2,
                d.bbox.center.position.y - d.bbox.size_y / 2,
                d.bbox.center.position.x + d.bbox.size_x / 2,
                d.bbox.center.position.y + d.bbox.size_y / 2,
            )
            for d in arr.detections
        ]
        want = [(o["kitti_type"], 1.0, *o["box"]) for o in m["objects"]]  # DontCare regions too
        assert [g[:2] for g in got] == [w[:2] for w in want]
        assert [g[2:] for g in got] == [pytest.approx(w[2:], abs=1e-9) for w in want]
    inference = rec[messages.INFERENCE]
    infos = msgs["/camera/camera_info"]
    assert len(infos) == len(inference) == 3
    for m, (stamp, ci), (dstamp, _arr) in zip(inference, infos, msgs["/rams/detections"]):
        assert (ci.width, ci.height) == (m["frame_w"], m["frame_h"]) and ci.width > ci.height > 0
        assert not ci.k.any() and not ci.p.any() and len(ci.d) == 0  # uncalibrated: K = 0, as ROS has it
        assert stamp == dstamp and ci.header.stamp == _arr.header.stamp
    # every header carries the frame id given
    frame_ids = {
        topic: {m.header.frame_id for _t, m in entries}
        for topic, entries in msgs.items()
        if hasattr(entries[0][1], "header")
    }
    assert set(frame_ids) >= {"/rams/detections", "/rams/ground_truth", "/camera/camera_info", messages.IMAGE}
    assert all(ids == {"kitti_cam2"} for ids in frame_ids.values()), frame_ids
