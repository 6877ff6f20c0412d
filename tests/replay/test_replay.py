"""Replay real inputs built from the shared KITTI frames, end to end with the dev models."""

import json
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import cv2
import pytest
from mcap.reader import make_reader

from assets import RAMS, REPO, asset, dev_overrides, dev_sets

from rams_daemon import load_config
from rams_daemon.config import ImagesConfig, RecordingConfig
from rams_daemon.errors import SourceError
from rams_daemon.loadgen import parse_steps
from rams_daemon.pipeline import BaseSink, FrameClock
from rams_daemon.recording import Recorder, messages
from rams_daemon.replay import detect_format, open_input, replay
from rams_daemon.replay.pressure import PressureSpecError, make_pressure
from rams_daemon.report import build_report

N = 6


@pytest.fixture(scope="module")
def kitti():
    return asset("data", "kitti_object", "training")


@pytest.fixture
def cfg(tmp_path):
    return load_config("/dev/null", dev_overrides(tmp_path))


def frames_of(kitti, n=N):
    return sorted((kitti / "image_2").glob("*.png"))[:n]


def topics(path):
    out = {}
    with open(path, "rb") as fh:  # decoded through the layout's codec, as any mcap user would
        for _, ch, _, decoded in make_reader(fh, decoder_factories=[messages.DecoderFactory()]).iter_decoded_messages():
            out.setdefault(ch.topic, []).append(decoded)
    return out


def run(frames, cfg, library, tmp_path, **kw):
    out = tmp_path / "out.mcap"
    summary = replay(frames, cfg, out=out, library=library, progress=False, **kw)
    return summary, topics(out)


def test_kitti_object_with_labels(kitti, cfg, library, tmp_path):
    root = tmp_path / "training"
    (root / "image_2").mkdir(parents=True)
    (root / "label_2").mkdir()
    for p in frames_of(kitti):
        shutil.copy(p, root / "image_2")
        shutil.copy(kitti / "label_2" / (p.stem + ".txt"), root / "label_2")
    assert detect_format(root) == "kitti-object"
    s, t = run(open_input(root), cfg, library, tmp_path, policy="fixed-medium")
    assert s.frames == N and s.gt_frames == N and s.tier_counts == {"MEDIUM": N}
    assert len(t[messages.INFERENCE]) == N and len(t[messages.GROUND_TRUTH]) == N
    gt0 = t[messages.GROUND_TRUTH][0]
    assert gt0["seq"] == 1 and gt0["objects"][0]["label"] == "person"
    assert any(o["ignore"] for g in t[messages.GROUND_TRUTH] for o in g["objects"])  # DontCare kept
    assert t[messages.CALIBRATION][0]["mode"] == "replay" and t[messages.CONFIG]


def test_kitti_object_without_labels_and_missing_label(kitti, cfg, library, tmp_path):
    img = tmp_path / "nolabels" / "image_2"
    img.mkdir(parents=True)
    for p in frames_of(kitti, 2):
        shutil.copy(p, img)
    s, t = run(open_input(img), cfg, library, tmp_path, policy="fixed-nano")
    assert s.frames == 2 and s.gt_frames == 0 and messages.GROUND_TRUTH not in t
    (img.parent / "label_2").mkdir()
    with pytest.raises(SourceError, match=r"label_2/000000.txt: label file missing"):
        open_input(img.parent)


def test_unreadable_frame_is_skipped_and_counted(kitti, cfg, library, tmp_path):
    img = tmp_path / "x" / "image_2"
    img.mkdir(parents=True)
    for p in frames_of(kitti, 3):
        shutil.copy(p, img)
    (img / "000001.png").write_bytes(b"broken")
    frames = open_input(img)
    s, t = run(frames, cfg, library, tmp_path, policy="fixed-nano")
    assert s.frames == 2 and s.skipped == 1


def test_kitti_tracking(kitti, cfg, library, tmp_path):
    root = tmp_path / "tracking"
    seq = root / "image_02" / "0003"
    seq.mkdir(parents=True)
    (root / "label_02").mkdir()
    lines = []
    for i, p in enumerate(frames_of(kitti, 3)):
        shutil.copy(p, seq / f"{i:06d}.png")
        for k, ln in enumerate((kitti / "label_2" / (p.stem + ".txt")).read_text().splitlines()):
            lines.append(f"{i} {k} {ln}")
    (root / "label_02" / "0003.txt").write_text("\n".join(lines) + "\n")
    assert detect_format(root) == "kitti-tracking"
    s, t = run(open_input(root), cfg, library, tmp_path, policy="fixed-nano")
    assert s.frames == 3 and s.gt_frames == 3
    assert t[messages.GROUND_TRUTH][0]["objects"][0]["kitti_type"] == "Pedestrian"


def test_kitti_raw_with_timestamps(kitti, cfg, library, tmp_path):
    data = tmp_path / "drive" / "image_02" / "data"
    data.mkdir(parents=True)
    for i, p in enumerate(frames_of(kitti, 3)):
        shutil.copy(p, data / f"{i:010d}.png")
    (tmp_path / "drive" / "image_02" / "timestamps.txt").write_text(
        "2011-09-26 13:02:25.964389445\n2011-09-26 13:02:26.068700000\n2011-09-26 13:02:26.172000000\n"
    )
    assert detect_format(tmp_path / "drive") == "kitti-raw"
    frames = list(open_input(tmp_path / "drive"))
    assert [round(f.t, 3) for f in frames] == [0.0, 0.104, 0.208]
    s, t = run(iter(frames), cfg, library, tmp_path, policy="fixed-nano")
    assert s.frames == 3 and s.gt_frames == 0
    # the drive's own times are the capture times, to the nanosecond: the detections join back to it
    drive_ns = [1317042145964389445, 1317042146068700000, 1317042146172000000]  # 2011-09-26 13:02:25.96... UTC
    assert [messages.ns_of(m["capture_time"]) for m in t[messages.INFERENCE]] == drive_ns


def test_kitti_raw_timestamps_beyond_what_a_recording_holds_are_refused_by_line(kitti, tmp_path):
    data = tmp_path / "drive" / "image_02" / "data"
    data.mkdir(parents=True)
    for i, p in enumerate(frames_of(kitti, 3)):
        shutil.copy(p, data / f"{i:010d}.png")
    stamps = data.parent / "timestamps.txt"
    stamps.write_text("1970-01-01 00:00:00.000000000\n2011-09-26 13:02:26.068700000\n9999-12-31 23:59:59.999999999\n")
    out = tmp_path / "out" / "run.mcap"
    res = subprocess.run(
        [*RAMS, "replay", str(tmp_path / "drive"), "--out", str(out), "--policy", "fixed-nano", *dev_sets(tmp_path)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 65, res.stderr  # before: struct.error in the MCAP writer, exit 1
    assert f"{stamps}:3: timestamp '9999-12-31 23:59:59.999999999' is " in res.stderr and "Traceback" not in res.stderr
    assert not out.parent.exists() or not any(out.parent.iterdir())  # no .rams-replay-* folder, no output


def _image_msg(typestore, img, compressed, stamp):
    ts = typestore.types
    time_msg = ts["builtin_interfaces/msg/Time"](sec=stamp // 10**9, nanosec=stamp % 10**9)
    fields = {"stamp": time_msg, "frame_id": "camera"}
    if "seq" in ts["std_msgs/msg/Header"].__dataclass_fields__:  # ROS 1 headers carry a seq
        fields["seq"] = 0
    header = ts["std_msgs/msg/Header"](**fields)
    if compressed:
        ok, jpg = cv2.imencode(".jpg", img)
        return ts["sensor_msgs/msg/CompressedImage"](
            header=header, format="jpeg", data=jpg.ravel()
        ), "sensor_msgs/msg/CompressedImage"
    rgb = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    h, w = rgb.shape[:2]
    return ts["sensor_msgs/msg/Image"](
        header=header, height=h, width=w, encoding="rgb8", is_bigendian=0, step=w * 3, data=rgb.ravel()
    ), "sensor_msgs/msg/Image"


def write_ros2(path, images, storage, compressed):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9 if storage == "mcap" else 8, storage_plugin=plugin) as w:
        conn = None
        for i, img in enumerate(images):
            stamp = 10**9 + i * 100_000_000
            msg, msgtype = _image_msg(store, img, compressed, stamp)
            if conn is None:
                conn = w.add_connection("/kitti/camera_color_left/image_raw", msgtype, typestore=store)
                w.add_connection("/other", "std_msgs/msg/String", typestore=store)
            w.write(conn, stamp, store.serialize_cdr(msg, msgtype))


def write_ros1(path, images):
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    with Writer(path) as w:
        conn = None
        for i, img in enumerate(images):
            stamp = 10**9 + i * 100_000_000
            msg, msgtype = _image_msg(store, img, False, stamp)
            conn = conn or w.add_connection("/kitti/camera_color_left/image_raw", msgtype, typestore=store)
            w.write(conn, stamp, store.serialize_ros1(msg, msgtype))


@pytest.mark.parametrize("kind", ["ros1", "ros2-sqlite3", "ros2-mcap-compressed"])
def test_bags(kind, kitti, cfg, library, tmp_path):
    images = [cv2.imread(str(p)) for p in frames_of(kitti, 3)]
    if kind == "ros1":
        path = tmp_path / "kitti.bag"
        write_ros1(path, images)
    else:
        path = tmp_path / "bag2"
        write_ros2(path, images, "mcap" if "mcap" in kind else "sqlite3", "compressed" in kind)
    assert detect_format(path) == "rosbag"
    frames = open_input(path, topic="/kitti/camera_color_left/image_raw")
    s, t = run(frames, cfg, library, tmp_path, policy="fixed-nano")
    assert s.frames == 3
    inf = t[messages.INFERENCE]
    assert (inf[0]["frame_w"], inf[0]["frame_h"]) == (images[0].shape[1], images[0].shape[0])
    gap = messages.ns_of(inf[1]["capture_time"]) - messages.ns_of(inf[0]["capture_time"])
    assert gap == 100_000_000  # the bag's own timing
    if kind == "ros1":  # lossless rgb8: the same detections as on the PNG
        direct = library.infer(library.tiers[0], images[0]).detections
        assert [d["label"] for d in inf[0]["detections"]] == [d.label for d in direct]
    with pytest.raises(SourceError, match="unknown topic '/nope'"):
        list(open_input(path, topic="/nope"))
    if kind != "ros1":  # the ROS 2 bags also carry a non-image topic
        with pytest.raises(SourceError, match="is std_msgs/msg/String, not an image"):
            list(open_input(path, topic="/other"))


def test_truncated_bag_is_a_clear_error(kitti, tmp_path):
    images = [cv2.imread(str(p)) for p in frames_of(kitti, 3)]
    path = tmp_path / "k.bag"
    write_ros1(path, images)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(SourceError, match=str(path)):
        list(open_input(path, topic="/kitti/camera_color_left/image_raw"))


def test_rams_recording_frames(kitti, cfg, library, tmp_path):
    rec = Recorder(
        RecordingConfig(dir=str(tmp_path / "dev"), images=ImagesConfig(enabled=True, rate_hz=100)), header=lambda: {}
    ).open()
    for i, p in enumerate(frames_of(kitti, 3)):
        rec.image(cv2.imread(str(p)), capture_ns=10**9 + i * 10**8, t=i * 0.1)
    recording = rec.close()
    assert detect_format(recording) == "rams"
    s, t = run(open_input(recording), cfg, library, tmp_path, policy="fixed-nano")
    first = cv2.imread(str(frames_of(kitti, 1)[0]))
    assert s.frames == 3 and t[messages.INFERENCE][0]["frame_w"] == first.shape[1]
    # the recorded capture times stay the capture times
    assert [messages.ns_of(m["capture_time"]) for m in t[messages.INFERENCE]] == [10**9, 11 * 10**8, 12 * 10**8]


def test_frames_without_times_are_timed_from_now(kitti, cfg, library, tmp_path):
    """KITTI object frames carry no time: the replay times them from its start at --fps."""
    import time

    before = time.time_ns()
    s, t = run(open_input(kitti), cfg, library, tmp_path, policy="fixed-nano", max_frames=3)
    got = [messages.ns_of(m["capture_time"]) for m in t[messages.INFERENCE]]
    assert before <= got[0] <= time.time_ns() and [b - a for a, b in zip(got, got[1:])] == [10**8, 10**8]


def test_pressure_specs():
    clock = FrameClock()
    p = make_pressure("profile:heavy", 0.05, 0.5, clock=clock)
    clock.t = 1.0
    assert p.latest().r == pytest.approx(0.05 + 0.5 * 0.75)
    steps = make_pressure("profile:steps:0:0,5:0.8,15:0", 0.1, 0.5, clock=clock)
    got, seqs = [], []
    for t in (0, 4.9, 5, 14.9, 15):
        clock.t = t
        sample = steps.latest()
        got.append(round(sample.r, 3))
        seqs.append((sample.seq, sample.t))
        assert steps.latest().seq == sample.seq  # read again at the same time: the same sample
    assert got == [0.1, 0.1, 0.5, 0.5, 0.1]
    assert seqs == [(1, 0), (2, 4.9), (3, 5), (4, 14.9), (5, 15)]  # a fresh sample each time the clock moves
    assert make_pressure("const:0.7", 0, 0.5, clock=clock).latest().r == 0.7
    for bad in ("profile:nope", "const:x", "bogus", "live:x", "profile:steps:5:1,2:0"):
        with pytest.raises(PressureSpecError):
            make_pressure(bad, 0, 0.5, clock=clock)
    assert parse_steps("0:0,5:0.8") == [(0.0, 0.0), (5.0, 0.8)]


def test_trace_pressure_replays_a_device_load(kitti, cfg, library, tmp_path):
    dev = tmp_path / "device.mcap"
    rec = Recorder(RecordingConfig(dir=str(tmp_path / "d")), header=lambda: {}).open()
    from rams_daemon.pressure import PressureSample

    for i in range(40):  # 10 Hz, high load after 0.25 s, a 1 s gap (stall) after 2 s
        if 20 <= i < 30:
            continue
        r = 0.1 if i < 3 else 0.9
        rec.pressure(PressureSample(i + 1, 100 + i * 0.1, r, r, 0.2, None, None, ("cpu", "mem"), "system"))
    shutil.move(rec.close(), dev)
    img = tmp_path / "seq" / "image_2"
    img.mkdir(parents=True)
    for i, p in enumerate(sorted((kitti / "image_2").glob("*.png"))[:30]):
        shutil.copy(p, img / f"{i:06d}.png")
    s, t = run(open_input(img), cfg, library, tmp_path, policy="threshold", pressure=f"trace:{dev}", r_idle=0.0)
    tiers = [m["tier"] for m in t[messages.INFERENCE]]
    stalled = [m["stalled"] for m in t[messages.INFERENCE]]
    assert tiers[:2] == ["SMALL", "SMALL"] and tiers[10] == "NANO"
    assert any(stalled[21:30]) and tiers[25] == "MEDIUM"  # the device's monitor gap is a stall here too


def test_report_recall_on_the_shared_kitti_frames(kitti, cfg, library, tmp_path):
    """Hand-checked against data/README.md: 30 VRU boxes (23 Pedestrian + 7 Cyclist) in 16 frames;
    frame 000000's pedestrian is found by the 640 tier (tests/test_models.py)."""
    outs = []
    for pol in ("fixed-nano", "fixed-small", "fixed-medium", "safety2"):
        out = tmp_path / f"{pol}.mcap"
        replay(open_input(kitti), cfg, out=out, policy=pol, library=library, pressure="profile:heavy", progress=False)
        outs.append(out)
    summaries, files, _ = build_report(outs)
    by = {s["policy"]: s for s in summaries}
    for s in summaries:
        v = s["vru"]
        assert v["tp"] + v["fn"] == 30 and v["gt_frames"] == 16 and s["N"] == 50
    nano, med = by["fixed-nano"]["vru"], by["fixed-medium"]["vru"]
    assert med["recall"] > nano["recall"]
    # folded (layout auto): NANO 12/30, MEDIUM 20/30 (letterboxed they found 5/30 and 14/30)
    assert 0.5 <= med["recall"] <= 0.8 and 0.3 <= nano["recall"] <= 0.5
    assert by["fixed-medium"]["swas_normalised"] == pytest.approx(cfg.models.medium.accuracy)
    assert by["safety2"]["weighted_recall_ref"] == "fixed"
    res = subprocess.run(
        [sys.executable, str(REPO / "tools" / "swas_report.py"), str(tmp_path), "--json"],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stderr
    assert len(json.loads(res.stdout)["runs"]) == 4


def test_report_tolerates_truncated_files(kitti, cfg, library, tmp_path):
    from dataclasses import replace as dc_replace

    out = tmp_path / "r.mcap"
    cfg = dc_replace(cfg, recording=dc_replace(cfg.recording, flush_interval_s=0.001))  # many chunks
    replay(open_input(kitti), cfg, out=out, policy="fixed-nano", library=library, progress=False, max_frames=30)
    data = out.read_bytes()
    (summary_start,) = struct.unpack_from("<Q", data, len(data) - 8 - 20)  # the Footer's summary_start
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: summary_start * 2 // 3])  # two thirds into the messages
    summaries, files, _ = build_report([cut])
    assert files[0]["truncated"] and 0 < summaries[0]["N"] < 30
    res = subprocess.run(
        [sys.executable, str(REPO / "tools" / "swas_report.py"), str(cut)], capture_output=True, text=True
    )
    assert res.returncode == 0 and "Truncated files" in res.stdout and "truncated" in res.stderr


def test_replay_cli(kitti, tmp_path):
    args = [
        sys.executable,
        str(REPO / "tools" / "replay.py"),
        str(kitti),
        "--out",
        str(tmp_path / "o"),
        "--policy",
        "safety2",
        "--max-frames",
        "4",
        "--pressure",
        "profile:light",
        *dev_sets(tmp_path),
    ]
    res = subprocess.run(args, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert "replayed:  4 frames" in res.stdout and len(list((tmp_path / "o").glob("rams-*.mcap"))) == 1
    bad = subprocess.run(
        [sys.executable, str(REPO / "tools" / "replay.py"), str(tmp_path / "none"), "--out", str(tmp_path / "x.mcap")],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 66 and "no such file or directory" in bad.stderr  # EX_NOINPUT


TRACKLETS = """<?xml version="1.0" encoding="UTF-8" standalone="yes" ?>
<!DOCTYPE boost_serialization>
<boost_serialization signature="serialization::archive" version="9">
<tracklets class_id="0" tracking_level="0" version="0">
  <count>2</count>
  <item_version>1</item_version>
  <item class_id="1" tracking_level="0" version="1">
    <objectType>Pedestrian</objectType>
    <h>1.8</h><w>0.6</w><l>0.6</l>
    <first_frame>1</first_frame>
    <poses class_id="2" tracking_level="0" version="0">
      <count>2</count>
      <item_version>2</item_version>
      <item class_id="3" tracking_level="0" version="2">
        <tx>10.0</tx><ty>0.0</ty><tz>-1.0</tz><rx>0</rx><ry>0</ry><rz>0</rz>
        <state>1</state><occlusion>0</occlusion><occlusion_kf>0</occlusion_kf>
        <truncation>0</truncation><amt_occlusion>0</amt_occlusion><amt_occlusion_kf>0</amt_occlusion_kf>
        <amt_border_l>0</amt_border_l><amt_border_r>0</amt_border_r><amt_border_kf>0</amt_border_kf>
      </item>
      <item><tx>10.0</tx><ty>0.0</ty><tz>-1.0</tz><rx>0</rx><ry>0</ry><rz>0</rz><truncation>99</truncation></item>
    </poses>
    <finished>1</finished>
  </item>
  <item>
    <objectType>Car</objectType>
    <h>1.5</h><w>1.6</w><l>4.0</l>
    <first_frame>0</first_frame>
    <poses><count>1</count><item_version>2</item_version>
      <item><tx>-10.0</tx><ty>0.0</ty><tz>-1.0</tz><rx>0</rx><ry>0</ry><rz>0</rz><truncation>0</truncation></item>
    </poses>
  </item>
</tracklets>
</boost_serialization>
"""


def test_kitti_raw_tracklets_projected_to_2d(kitti, cfg, library, tmp_path):
    date = tmp_path / "2011_09_26"
    drive = date / "2011_09_26_drive_0001_sync"
    data = drive / "image_02" / "data"
    data.mkdir(parents=True)
    for i, p in enumerate(frames_of(kitti, 3)):
        shutil.copy(p, data / f"{i:010d}.png")
    # velodyne x forward, y left, z up -> camera x right, y down, z forward; f = 700, c = (600, 180)
    (date / "calib_velo_to_cam.txt").write_text("calib_time: x\nR: 0 -1 0 0 0 -1 1 0 0\nT: 0 0 0\n")
    (date / "calib_cam_to_cam.txt").write_text(
        "R_rect_00: 1 0 0 0 1 0 0 0 1\nP_rect_02: 700 0 600 0 0 700 180 0 0 0 1 0\n"
    )
    (drive / "tracklet_labels.xml").write_text(TRACKLETS)
    frames = list(open_input(drive))
    assert [len(f.gt) for f in frames] == [0, 1, 0]  # the car is behind the camera; frame 2 is out of image
    (ped,) = frames[1].gt
    assert ped.label == "person" and ped.kitti_type == "Pedestrian"
    # hand-computed: u = 600 + 700 X/Z, v = 180 + 700 Y/Z over the 8 corners
    assert ped.box == pytest.approx(
        (600 - 700 * 0.3 / 9.7, 180 - 700 * 0.8 / 9.7, 600 + 700 * 0.3 / 9.7, 180 + 700 * 1.0 / 9.7)
    )
    s, t = run(iter(frames), cfg, library, tmp_path, policy="fixed-nano")
    assert s.gt_frames == 3
    (drive / "tracklet_labels.xml").write_text("<broken")
    with pytest.raises(SourceError, match="cannot parse tracklets"):
        open_input(drive)


def test_live_pressure_uses_the_real_monitor(kitti, cfg, library, tmp_path):
    s, t = run(open_input(kitti), cfg, library, tmp_path, policy="threshold", pressure="live", max_frames=5)
    assert s.frames == 5 and t[messages.PRESSURE]
    assert t[messages.CALIBRATION][0]["mode"] == "measured"
    assert {p["cpu_source"] for p in t[messages.PRESSURE]} == {"external"}


def test_probe_flag_is_recorded(kitti, cfg, library, tmp_path):
    from dataclasses import replace as dc_replace

    pcfg = dc_replace(cfg, policy=dc_replace(cfg.policy, probe=dc_replace(cfg.policy.probe, enabled=True)))
    # threshold: no VRU lock, whose MEDIUM frames would reset the probe clock (frame 000000's
    # pedestrian is "near" for safety2 and locks MEDIUM until 0.5 s)
    s, t = run(open_input(kitti), pcfg, library, tmp_path, policy="threshold", pressure="profile:burst", max_frames=25)
    probes = [m for m in t[messages.INFERENCE] if m["probe"]]
    assert [m["seq"] for m in probes] == [1, 11, 21]  # 10 fps, interval 1 s
    assert all(m["tier"] == "MEDIUM" for m in probes)
    assert any(sw["reason"] == "probe" for sw in t[messages.TIER_SWITCH])


def _layout(value):
    """The shape of a decoded payload: field names and JSON types, not values."""
    if isinstance(value, dict):
        return {k: _layout(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_layout(value[0])] if value else []
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, (int, float)):
        return "number"
    return "null" if value is None else type(value).__name__


def _same_layout(a, b, nullable=("R",)):
    """Equal layouts, where a nullable field may be null on one side; an empty list matches any."""
    if isinstance(a, dict) and isinstance(b, dict):
        assert a.keys() == b.keys(), sorted(a.keys() ^ b.keys())
        for k in a:
            if k in nullable and "null" in (a[k], b[k]):
                continue
            _same_layout(a[k], b[k], nullable)
    elif isinstance(a, list) and isinstance(b, list):
        if a and b:
            _same_layout(a[0], b[0], nullable)
    else:
        assert a == b


class Seen(BaseSink):
    """A sink appended to the daemon's list: what it was handed (the rest: BaseSink's no-ops)."""

    def __init__(self):
        self.seqs, self.switches, self.kinds, self.closed = [], [], [], False

    def on_step(self, step, frame):
        self.seqs.append(step.frame_seq)

    def on_switch(self, switch):
        self.switches.append(switch.to_tier.name)

    def on_event(self, kind, detail):
        self.kinds.append(kind)

    def close(self):
        self.closed = True


def _validates_against_official_foxglove_schemas(path):
    """Every image and annotation payload of ``path`` validates against the schema embedded
    in the file, and that schema is the official Foxglove definition, unchanged."""
    import jsonschema

    official = Path(messages.__file__).parent / "foxglove"
    checked = set()
    with open(path, "rb") as fh:
        for schema, ch, msg in make_reader(fh).iter_messages():
            if ch.topic not in (messages.IMAGE, messages.ANNOTATIONS):
                continue
            embedded = json.loads(schema.data)
            assert embedded == json.loads((official / f"{schema.name.split('.')[-1]}.json").read_text())
            jsonschema.Draft202012Validator(embedded).validate(json.loads(msg.data))
            checked.add(ch.topic)
    assert checked == {messages.IMAGE, messages.ANNOTATIONS}


def test_replayed_kitti_records_images_annotations_and_the_daemons_inference_layout(kitti, library, tmp_path):
    """Replay writes what the daemon writes: with recording.images.enabled the replay of
    a KITTI folder holds JPEG frames and box annotations, and /rams/inference has the
    daemon's fields, field for field (the daemon here records a file: source)."""
    import numpy as np

    from rams_daemon.daemon import Daemon, RunOptions, effective_config
    from rams_daemon.systemd import Notifier

    images = ["recording.images.enabled=true", "recording.images.annotations=true", "recording.images.rate_hz=100"]
    cfg = load_config("/dev/null", dev_overrides(tmp_path / "r") + images)
    summary, rt = run(open_input(kitti), cfg, library, tmp_path, policy="fixed-nano", max_frames=3)
    assert summary.frames == 3
    assert len(rt[messages.IMAGE]) == len(rt[messages.ANNOTATIONS]) == len(rt[messages.INFERENCE]) == 3
    for img, ann, inf, png in zip(
        rt[messages.IMAGE], rt[messages.ANNOTATIONS], rt[messages.INFERENCE], frames_of(kitti, 3)
    ):
        jpeg = cv2.imdecode(np.frombuffer(img["data"], np.uint8), cv2.IMREAD_COLOR)  # the codec un-base64s
        assert img["format"] == "jpeg" and jpeg.shape == cv2.imread(str(png)).shape
        assert all(p["timestamp"] == img["timestamp"] for p in ann["points"])
        assert len(ann["points"]) == len(ann["texts"]) == len(inf["detections"])  # one box per detection
        assert img["timestamp"] == inf["capture_time"]
    _validates_against_official_foxglove_schemas(tmp_path / "out.mcap")
    assert sum(len(m["detections"]) for m in rt[messages.INFERENCE]) > 0  # boxes to draw, not just empty lists
    assert len(rt[messages.GROUND_TRUTH]) == 3

    opts = RunOptions(
        "/dev/null",
        dev_overrides(tmp_path / "d") + images + ["source.realtime=false", 'calibration.mode="fixed"'],
        source=f"file:{asset('media', 'vtest.avi')}",
        policy="fixed-nano",
        max_frames=3,
    )
    daemon = Daemon(opts, effective_config(opts), Notifier(environ={}))
    extra = Seen()
    daemon.sinks.append(extra)  # how the live view and metrics sinks join the daemon
    try:
        daemon.start()
        daemon.run()
    finally:
        daemon.shutdown()
    dt = topics(daemon.final_recording)
    assert len(dt[messages.INFERENCE]) == 3
    assert extra.seqs == [m["seq"] for m in dt[messages.INFERENCE]]
    assert extra.switches == [m["to"] for m in dt[messages.TIER_SWITCH]]
    assert extra.kinds[0] == "start" and extra.kinds[-1] == "stop" and extra.closed
    assert daemon.sinks.errors == 0  # no sink call failed
    assert extra.kinds == [m["kind"] for m in dt[messages.EVENTS]]
    for d, r in zip(dt[messages.INFERENCE], rt[messages.INFERENCE]):
        _same_layout(_layout(d), _layout(r))
    _same_layout(_layout(dt[messages.IMAGE][0]), _layout(rt[messages.IMAGE][0]))
    with_boxes = [
        (d, r) for d, r in zip(dt[messages.ANNOTATIONS], rt[messages.ANNOTATIONS]) if d["points"] and r["points"]
    ]
    for d, r in with_boxes[:1]:
        _same_layout(_layout(d), _layout(r))


def _image_2(root, kitti, scale=1.0):
    """Three KITTI frames (scaled by ``scale``) in ``root/training/image_2``."""
    img = root / "training" / "image_2"
    img.mkdir(parents=True)
    for p in frames_of(kitti, 3):
        frame = cv2.imread(str(p))
        cv2.imwrite(str(img / p.name), cv2.resize(frame, None, fx=scale, fy=scale) if scale != 1.0 else frame)
    return img


def test_runs_of_same_named_inputs_are_told_apart_by_their_paths(kitti, cfg, library, tmp_path):
    """Two replays differing only in their input (full-size and half-size frames, each in an
    image_2 folder) are named by the path parts that differ, not by run ids."""
    outs = []
    for name, scale in (("kitti", 1.0), ("kitti_half", 0.5)):
        out = tmp_path / f"{name}.mcap"
        replay(open_input(_image_2(tmp_path / name, kitti, scale)), cfg, out=out, policy="safety2", library=library)
        outs.append(out)
    summaries, _files, _runs = build_report(outs)
    assert sorted(s["label"] for s in summaries) == [
        "safety2 @ kitti/training/image_2",
        "safety2 @ kitti_half/training/image_2",
    ]


def _run_config(path):
    with open(path, "rb") as fh:  # the raw JSON, as any MCAP reader sees it
        return next(json.loads(m.data) for _s, ch, m in make_reader(fh).iter_messages() if ch.topic == messages.CONFIG)


def _replay_with_label(kitti, tmp_path, label):
    out = tmp_path / f"{label.replace(' ', '_')}.mcap"
    args = [*RAMS, "replay", str(kitti), "--out", str(out), "--policy", "safety2", "--max-frames", "3"]
    res = subprocess.run([*args, "--label", label, *dev_sets(tmp_path)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    return out


def test_replay_label_is_recorded_in_the_run(kitti, tmp_path):
    from rams_daemon.report.runs import label_runs, read_runs

    outs = [_replay_with_label(kitti, tmp_path, label) for label in ("low sun", "dusk")]
    assert [_run_config(o)["run"]["label"] for o in outs] == ["low sun", "dusk"]
    runs, _files = read_runs(outs)
    for run, out in zip(runs.values(), outs):  # a run whose identity has a label is named by it
        run.run["label"] = _run_config(out)["run"]["label"]
    label_runs(list(runs.values()))
    assert [r.label for r in runs.values()] == ["low sun", "dusk"]


def test_report_names_a_labelled_replay_by_its_label(kitti, tmp_path):
    outs = [_replay_with_label(kitti, tmp_path, label) for label in ("low sun", "dusk")]
    summaries, _files, _runs = build_report(outs)
    assert [s["label"] for s in summaries] == ["low sun", "dusk"]
