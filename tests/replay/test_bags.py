"""ROS bags as replay input, each written by rosbags: raw encodings, bags without embedded type
definitions, bag directories named ``*.bag``, a storage file given instead of its directory, and
a ROS 1 bag given to the tools that read RAMS recordings."""

import shutil
import sqlite3
import subprocess
import sys

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader

from assets import RAMS, REPO, asset, dev_overrides, dev_sets

from rams_daemon import load_config
from rams_daemon.errors import DataError, SourceError
from rams_daemon.recording import messages
from rams_daemon.replay import detect_format, open_input, replay

TOPIC = "/camera/image_raw"


@pytest.fixture(scope="module")
def frame():
    """A real colour frame (the bus photo), cropped to even sizes for the 2x2 Bayer and 4:2:2 layouts."""
    img = cv2.imread(str(asset("media", "bus.jpg")))
    return np.ascontiguousarray(img[:480, :640])


def image_msg(store, encoding, pixels, stamp, pad=0, bigendian=False):
    t = store.types
    h, w = pixels.shape[:2]
    rows = (
        pixels.reshape(h, -1).view(np.uint8)
        if pixels.dtype == np.uint8
        else pixels.astype(">u2" if bigendian else "<u2").reshape(h, -1).view(np.uint8)
    )
    if pad:
        rows = np.hstack([rows, np.full((h, pad), 7, np.uint8)])
    header = t["std_msgs/msg/Header"](
        stamp=t["builtin_interfaces/msg/Time"](sec=stamp // 10**9, nanosec=stamp % 10**9), frame_id="cam"
    )
    return t["sensor_msgs/msg/Image"](
        header=header,
        height=h,
        width=w,
        encoding=encoding,
        is_bigendian=int(bigendian),
        step=rows.shape[1],
        data=np.ascontiguousarray(rows).ravel(),
    )


def write_bag(path, msgs, storage="sqlite3", distro="humble", extra_topic=True):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores[f"ROS2_{distro.upper()}"])
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9 if storage == "mcap" else 8, storage_plugin=plugin) as w:
        conn = w.add_connection(TOPIC, "sensor_msgs/msg/Image", typestore=store) if msgs else None
        if extra_topic:
            w.add_connection("/chatter", "std_msgs/msg/String", typestore=store)
        for i, make in enumerate(msgs):
            stamp = 10**9 + i * 100_000_000
            w.write(conn, stamp, store.serialize_cdr(make(store, stamp), "sensor_msgs/msg/Image"))
    return path


def frames_of(path, **kw):
    return [f.image for f in open_input(path, **kw)]


def mosaic(bgr, pattern):
    """The raw Bayer frame a sensor with colour filter ``pattern`` (e.g. 'rggb') would deliver."""
    idx = {"r": 2, "g": 1, "b": 0}
    raw = np.empty(bgr.shape[:2], np.uint8)
    for k, (dy, dx) in enumerate([(0, 0), (0, 1), (1, 0), (1, 1)]):
        raw[dy::2, dx::2] = bgr[dy::2, dx::2, idx[pattern[k]]]
    return raw


def err(a, b):
    return float(np.abs(a.astype(np.int16) - b.astype(np.int16)).mean())


@pytest.mark.parametrize("encoding", ["rgba8", "bgra8"])
def test_four_channel_encodings_with_padded_rows(encoding, frame, tmp_path):
    code = cv2.COLOR_BGR2RGBA if encoding == "rgba8" else cv2.COLOR_BGR2BGRA
    px = cv2.cvtColor(frame, code)
    bag = write_bag(tmp_path / "b", [lambda s, t: image_msg(s, encoding, px, t, pad=12)])
    (img,) = frames_of(bag)
    assert np.array_equal(img, frame)


@pytest.mark.parametrize("pattern", ["rggb", "bggr", "gbrg", "grbg"])
@pytest.mark.parametrize("depth", [8, 16])
def test_bayer_is_debayered_with_the_right_pattern(pattern, depth, frame, tmp_path):
    from rosbags.typesys import Stores, get_typestore

    from rams_daemon.replay.bags import image_from_msg

    raw = mosaic(frame, pattern)
    px = raw if depth == 8 else raw.astype(np.uint16) * 257  # full 16-bit range
    bag = write_bag(tmp_path / "b", [lambda s, t: image_msg(s, f"bayer_{pattern}{depth}", px, t)])
    (img,) = frames_of(bag)
    assert img.shape == frame.shape and err(img, frame) < 7  # bilinear demosaicing of a real photo
    store = get_typestore(Stores.ROS2_HUMBLE)
    for other in {"rggb", "bggr", "gbrg", "grbg"} - {pattern}:  # the same raw read as another pattern
        wrong = image_from_msg(image_msg(store, f"bayer_{other}{depth}", px, 0), "sensor_msgs/msg/Image")
        assert err(img, frame) < err(wrong, frame) / 2


@pytest.mark.parametrize(
    "encoding,code",
    [
        ("yuv422", cv2.COLOR_BGR2YUV_UYVY),
        ("uyvy", cv2.COLOR_BGR2YUV_UYVY),
        ("yuv422_yuy2", cv2.COLOR_BGR2YUV_YUY2),
        ("yuyv", cv2.COLOR_BGR2YUV_YUY2),
    ],
)
def test_yuv422_byte_orders(encoding, code, frame, tmp_path):
    px = cv2.cvtColor(frame, code)  # h x w x 2: the packed 4:2:2 layout
    bag = write_bag(tmp_path / "b", [lambda s, t: image_msg(s, encoding, px, t)])
    (img,) = frames_of(bag)
    assert err(img, frame) < 6  # chroma at half resolution; the wrong byte order is garbage (> 50)


@pytest.mark.parametrize("bigendian", [False, True])
def test_sixteen_bit_mono_and_depth_scaled_to_8_bit(bigendian, frame, tmp_path):
    gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    full = gray.astype(np.uint16) * 257  # mono16 over its full range
    depth = gray.astype(np.uint16) * 16  # 16UC1 depth in mm, 0..4080
    bag = write_bag(
        tmp_path / "b",
        [
            lambda s, t: image_msg(s, "mono16", full, t, bigendian=bigendian),
            lambda s, t: image_msg(s, "16UC1", depth, t, bigendian=bigendian),
        ],
    )
    a, b = frames_of(bag)
    want = np.round(gray.astype(np.float32) * 255.0 / gray.max()).astype(np.uint8)
    assert np.array_equal(a[:, :, 0], np.round(full * (255.0 / full.max())).astype(np.uint8))
    assert np.array_equal(b[:, :, 0], want) and np.array_equal(b[:, :, 0], b[:, :, 2])


def strip_definitions(bag):
    """A bag as rosbag2 before Iron writes it: no message definitions in the .db3."""
    (db,) = bag.glob("*.db3")
    with sqlite3.connect(db) as con:
        con.execute("DELETE FROM message_definitions")
    return bag


@pytest.mark.parametrize("distro", ["humble", "jazzy"])
def test_bag_without_embedded_definitions_uses_the_distro_messages(distro, frame, tmp_path, library):
    px = cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
    bag = strip_definitions(write_bag(tmp_path / "b", [lambda s, t: image_msg(s, "rgb8", px, t)] * 3, distro=distro))
    cfg = load_config("/dev/null", dev_overrides(tmp_path))
    s = replay(
        open_input(bag, ros_distro=distro),
        cfg,
        out=tmp_path / "o.mcap",
        policy="fixed-nano",
        library=library,
        progress=False,
    )
    assert s.frames == 3


def test_bag_directory_named_dot_bag_and_a_storage_file_inside(frame, tmp_path):
    px = cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
    for storage in ("sqlite3", "mcap"):
        bag = write_bag(tmp_path / f"drive_{storage}.bag", [lambda s, t: image_msg(s, "rgb8", px, t)] * 2, storage)
        assert bag.is_dir() and detect_format(bag) == "rosbag"
        assert len(frames_of(bag)) == 2
        (inner,) = [p for p in bag.iterdir() if p.suffix in (".db3", ".mcap")]
        assert detect_format(inner) == "rosbag"
        frames = list(open_input(inner))
        assert len(frames) == 2 and np.array_equal(frames[0].image, frame)
        assert frames[0].source == f"{bag}#{TOPIC}"
        alone = tmp_path / f"alone{inner.suffix}"
        inner.rename(alone)  # without its metadata.yaml: the file lists its own topics and types
        frames = list(open_input(alone))
        assert len(frames) == 2 and np.array_equal(frames[0].image, frame) and frames[0].source == f"{alone}#{TOPIC}"


def test_bag_without_image_topics_says_so(tmp_path):
    bag = write_bag(tmp_path / "b", [])
    with pytest.raises(SourceError, match=r": no image topics \(topics: /chatter\)"):
        list(open_input(bag))
    with pytest.raises(SourceError, match=r"unknown topic '/x' \(no image topics\)"):
        list(open_input(bag, topic="/x"))


def test_ros1_bag_given_to_the_report_and_info_is_not_a_rams_recording(frame, tmp_path):
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    from rams_daemon.report import build_report

    store = get_typestore(Stores.ROS1_NOETIC)
    bag = tmp_path / "drive.bag"
    with Writer(bag) as w:
        conn = w.add_connection(TOPIC, "sensor_msgs/msg/Image", typestore=store)
        t = store.types
        px = cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
        msg = t["sensor_msgs/msg/Image"](
            header=t["std_msgs/msg/Header"](
                seq=0, stamp=t["builtin_interfaces/msg/Time"](sec=1, nanosec=0), frame_id="c"
            ),
            height=px.shape[0],
            width=px.shape[1],
            encoding="rgb8",
            is_bigendian=0,
            step=px.shape[1] * 3,
            data=px.ravel(),
        )
        w.write(conn, 10**9, store.serialize_ros1(msg, "sensor_msgs/msg/Image"))
    assert len(frames_of(bag)) == 1  # a real bag: replay reads it
    with pytest.raises(DataError, match=f"{bag}: not a RAMS recording"):
        build_report([bag])
    for cmd in (
        [sys.executable, str(REPO / "tools" / "swas_report.py"), str(bag)],
        [*RAMS, "info", str(bag)],
    ):
        res = subprocess.run(cmd, capture_output=True, text=True)
        assert res.returncode == 65 and "not a RAMS recording" in res.stderr
        assert "truncated" not in res.stderr + res.stdout


STAMP_2023 = 1_690_000_000_123_456_789  # 2023-07-22, the camera's header stamp of the first frame


def kitti_bag(path, n=3, header_stamps=True, compressed=False):
    """A ROS 2 mcap bag as rosbag2 records a camera: real KITTI frames as sensor_msgs/Image (rgb8)
    or CompressedImage (JPEG), header stamped by the camera, logged 5 ms later on arrival; zero
    header stamps when ``header_stamps`` is False (a driver that never sets them)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    t = store.types
    images = [cv2.imread(str(p)) for p in sorted(asset("data", "kitti_object", "training", "image_2").glob("*.png"))]
    msgtype = "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image"
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection("/kitti/camera_color_left/image_raw", msgtype, typestore=store)
        w.add_connection("/chatter", "std_msgs/msg/String", typestore=store)
        for i, img in enumerate(images[:n]):
            stamp = STAMP_2023 + i * 100_000_000 if header_stamps else 0
            header = t["std_msgs/msg/Header"](
                stamp=t["builtin_interfaces/msg/Time"](sec=stamp // 10**9, nanosec=stamp % 10**9), frame_id="cam2"
            )
            if compressed:
                msg = t[msgtype](header=header, format="jpeg", data=cv2.imencode(".jpg", img)[1].ravel())
            else:
                rgb = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
                h, wd = rgb.shape[:2]
                msg = t[msgtype](
                    header=header, height=h, width=wd, encoding="rgb8", is_bigendian=0, step=wd * 3, data=rgb.ravel()
                )
            w.write(conn, STAMP_2023 + i * 100_000_000 + 5_000_000, store.serialize_cdr(msg, msgtype))
    return path, images[:n]


def log_times(path):
    with open(path, "rb") as fh:
        return [m.log_time for _s, _c, m in make_reader(fh).iter_messages()]


def test_a_bare_ros2_mcap_replays_on_its_own_timeline(tmp_path):
    """The .mcap of a bag copied out without its metadata.yaml (what Foxglove opens) replays; its
    frames keep the camera's header stamps, so the detections join back to the bag."""
    bag, images = kitti_bag(tmp_path / "drive")
    (inner,) = bag.glob("*.mcap")
    alone = tmp_path / "copied" / "drive.mcap"
    alone.parent.mkdir()
    shutil.copy(inner, alone)
    assert detect_format(alone) == "rosbag" and detect_format(alone.parent) == "rosbag"
    frames = list(open_input(alone))
    assert len(frames) == 3 and all(np.array_equal(f.image, img) for f, img in zip(frames, images))
    assert [f.stamp_ns for f in frames] == [STAMP_2023 + i * 100_000_000 for i in range(3)]
    assert len(list(open_input(alone.parent))) == 3  # the folder it was copied into reads the same
    out = tmp_path / "out.mcap"
    res = subprocess.run(
        [*RAMS, "replay", str(alone), "--out", str(out), "--policy", "fixed-nano", *dev_sets(tmp_path)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    with open(out, "rb") as fh:
        inference = [
            d
            for _s, ch, _m, d in make_reader(fh, decoder_factories=[messages.DecoderFactory()]).iter_decoded_messages()
            if ch.topic == messages.INFERENCE
        ]
    assert [messages.ns_of(m["capture_time"]) for m in inference] == [f.stamp_ns for f in frames]
    assert all(messages.ns_of(m["inference_time"]) > STAMP_2023 + 10**9 * 3600 for m in inference)  # wall clock
    # every message of the replay is on the bag's timeline: header, pressure, switches, events too
    times = log_times(out)
    assert min(times) == STAMP_2023 and max(times) == STAMP_2023 + 200_000_000
    from rams_daemon.report import build_report

    (summary,), _files, (run,) = build_report([out])
    assert summary["N"] == 3 and run.first_ns == STAMP_2023  # the report's times are the bag's
    assert [s[0] for s in run.series] == pytest.approx([STAMP_2023 / 1e9 + i / 10 for i in range(3)])
    res = subprocess.run(
        [*RAMS, "report", str(out), "--plots", str(tmp_path / "plots")], capture_output=True, text=True
    )
    assert res.returncode == 0, res.stderr
    assert list((tmp_path / "plots").glob("*.png"))


def test_bag_stamps_the_frames_header_else_its_log_time(tmp_path):
    bag, _images = kitti_bag(tmp_path / "b", n=2, header_stamps=False, compressed=True)
    assert [f.stamp_ns for f in open_input(bag)] == [STAMP_2023 + 5_000_000, STAMP_2023 + 105_000_000]


def test_a_folder_that_is_no_bag_is_named_as_such(tmp_path):
    empty = tmp_path / "nothing"
    empty.mkdir()
    (empty / "notes.txt").write_text("x")
    with pytest.raises(SourceError, match=f"^{empty}: not a ROS 2 bag: no metadata.yaml and no .mcap or .db3 file"):
        list(open_input(empty, "rosbag"))
