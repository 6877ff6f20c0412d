"""Frames from ROS 1/2 bags (rosbags AnyReader) and from RAMS recordings' JPEG channel."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import structlog

from ..errors import DataError, SourceError
from ..recording import messages
from .frames import ReplayFrame

log = structlog.get_logger(__name__)

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")


# ROS encoding -> OpenCV conversion to BGR (sensor_msgs/image_encodings.h; cv_bridge's Bayer mapping:
# OpenCV names a Bayer pattern by its second row's first two pixels)
_BAYER = {
    "bayer_rggb": cv2.COLOR_BayerBG2BGR,
    "bayer_bggr": cv2.COLOR_BayerRG2BGR,
    "bayer_gbrg": cv2.COLOR_BayerGR2BGR,
    "bayer_grbg": cv2.COLOR_BayerGB2BGR,
}
_YUV422 = {
    "yuv422": cv2.COLOR_YUV2BGR_UYVY,
    "uyvy": cv2.COLOR_YUV2BGR_UYVY,
    "yuv422_yuy2": cv2.COLOR_YUV2BGR_YUY2,
    "yuyv": cv2.COLOR_YUV2BGR_YUY2,
}
ENCODINGS = (
    "rgb8",
    "bgr8",
    "rgba8",
    "bgra8",
    "mono8",
    "8UC1",
    "mono16",
    "16UC1",
    *(f"{b}{d}" for b in _BAYER for d in (8, 16)),
    *_YUV422,
)


def _to_8bit(img16: np.ndarray) -> np.ndarray:
    """16-bit pixels stretched to 8 bits by the frame's own maximum (depth in mm, 12-bit sensors)."""
    top = int(img16.max())
    return (
        (img16.astype(np.float32) * (255.0 / top)).round().astype(np.uint8) if top else np.zeros(img16.shape, np.uint8)
    )


def image_from_msg(msg: object, msgtype: str) -> np.ndarray:
    """BGR image from a sensor_msgs CompressedImage, or an Image in one of ``ENCODINGS``."""
    if msgtype.endswith("CompressedImage"):
        image = cv2.imdecode(np.frombuffer(bytes(msg.data), np.uint8), cv2.IMREAD_COLOR)  # type: ignore[attr-defined]
        if image is None:
            raise ValueError("cannot decode compressed image")
        return image
    enc = msg.encoding.lower()  # type: ignore[attr-defined]
    h, w, step = msg.height, msg.width, msg.step  # type: ignore[attr-defined]
    data = np.frombuffer(bytes(msg.data), np.uint8)  # type: ignore[attr-defined]
    if data.size < h * step:
        raise ValueError(f"image data too short ({data.size} < {h * step})")
    rows = data[: h * step].reshape(h, step)

    def pixels(channels: int, nbytes: int = 1) -> np.ndarray:
        if step < w * channels * nbytes:
            raise ValueError(f"step {step} is less than width {w} x {channels * nbytes} bytes")
        px = rows[:, : w * channels * nbytes]
        if nbytes == 2:
            px = px.copy().view(">u2" if msg.is_bigendian else "<u2")  # type: ignore[attr-defined]
        return px.reshape(h, w, channels) if channels > 1 else px.reshape(h, w)

    if enc in ("rgb8", "bgr8"):
        img = pixels(3)
        return cv2.cvtColor(img, cv2.COLOR_RGB2BGR) if enc == "rgb8" else img.copy()
    if enc in ("rgba8", "bgra8"):
        return cv2.cvtColor(
            np.ascontiguousarray(pixels(4)), cv2.COLOR_RGBA2BGR if enc == "rgba8" else cv2.COLOR_BGRA2BGR
        )
    if enc in ("mono8", "8uc1"):
        return cv2.cvtColor(np.ascontiguousarray(pixels(1)), cv2.COLOR_GRAY2BGR)
    if enc in ("mono16", "16uc1"):
        return cv2.cvtColor(_to_8bit(pixels(1, 2)), cv2.COLOR_GRAY2BGR)
    if (enc[:-1] in _BAYER and enc.endswith("8")) or (enc[:-2] in _BAYER and enc.endswith("16")):
        raw = np.ascontiguousarray(pixels(1)) if enc.endswith("8") else _to_8bit(pixels(1, 2))
        return cv2.cvtColor(raw, _BAYER[enc[:10]])
    if enc in _YUV422:
        return cv2.cvtColor(np.ascontiguousarray(pixels(2)), _YUV422[enc])
    raise ValueError(f"unsupported image encoding {msg.encoding!r} ({', '.join(ENCODINGS)})")  # type: ignore[attr-defined]


STORAGE_SUFFIXES = (".mcap", ".db3")


def storage_files(path: Path) -> list[Path]:
    """The ROS 2 storage files to read without a metadata.yaml: ``path`` itself when it is one, or
    those in the folder ``path`` (not RAMS recordings); [] for a bag with its metadata.yaml or a ROS 1 bag.

    ``ros2 bag record -s mcap`` leaves a folder with metadata.yaml; the .mcap copied out of it alone
    is what Foxglove opens and what people pass around. It lists its own topics, types and (from
    Iron on) message definitions, so the metadata is not needed to read it.
    """
    from ..recording.container import is_rams_recording

    if path.is_file():
        return [path] if path.suffix in STORAGE_SUFFIXES else []
    if not path.is_dir() or (path / "metadata.yaml").is_file():
        return []
    return sorted(
        p for p in path.iterdir() if p.is_file() and p.suffix in STORAGE_SUFFIXES and not is_rams_recording(p)
    )


class _StorageFile:
    """One storage file read by rosbags' own storage reader, as AnyReader opens a bag's readers."""

    def __init__(self, path: Path):
        from rosbags.rosbag2.storage_mcap import McapReader
        from rosbags.rosbag2.storage_sqlite3 import Sqlite3Reader

        self.storage = McapReader(path) if path.suffix == ".mcap" else Sqlite3Reader(path)

    @property
    def connections(self) -> list:
        return self.storage.connections

    def __enter__(self) -> _StorageFile:
        self.storage.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.storage.close()


def _files_reader(files: list[Path], default_typestore):
    """AnyReader over storage files without their metadata.yaml. Only its constructor wants a bag
    directory's metadata.yaml; opening (types from the files' definitions, else ``default_typestore``),
    reading (messages merged by time) and deserializing are AnyReader's own."""
    from rosbags.highlevel import AnyReader

    class FilesReader(AnyReader):
        def __init__(self) -> None:  # AnyReader.__init__'s state, with these files as its readers
            self.paths, self.is2, self.stack, self.connections = files, True, None, []
            self.default_typestore = self.typestore = default_typestore
            self.readers = [_StorageFile(f) for f in files]  # type: ignore[assignment]

    return FilesReader()


def open_bag(path: Path, distro: str = "humble"):
    """An open rosbags AnyReader for a ROS 1 ``.bag`` file, a ROS 2 bag directory, or ROS 2
    storage files without their metadata.yaml (:func:`storage_files`).

    Bags without embedded message definitions (rosbag2 before Iron) are read with
    the standard messages of ``distro``. AnyReader tells ROS 1 by the ``.bag``
    suffix; a ROS 2 bag is a directory, whatever its name.
    """
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import Reader as Reader2

    from ..ros2 import typestore

    files = storage_files(path)
    if path.is_dir() and not files and not (path / "metadata.yaml").is_file():
        raise SourceError(f"{path}: not a ROS 2 bag: no metadata.yaml and no .mcap or .db3 file in it")
    try:
        if files:
            reader = _files_reader(files, typestore(distro))
        else:
            reader = AnyReader([path], default_typestore=typestore(distro))
            if path.is_dir() and not reader.is2:
                reader.is2, reader.readers = True, [Reader2(path)]
        reader.open()
    except Exception as exc:  # rosbags raises its own error types per format
        raise SourceError(f"{path}: cannot open bag: {exc}") from None
    return reader


def _capture_ns(d: dict, log_time: int) -> int:
    """A recorded frame's capture time (its ``timestamp``; the writer logs it at the same time)."""
    t = d.get("timestamp")
    return messages.ns_of(t) if t else log_time


def _stamp_ns(msg: object, log_time: int) -> int:
    """The message's header stamp (the camera's time of the frame), or its log time when it has
    none (a zero stamp: a driver that never sets it)."""
    stamp = getattr(getattr(msg, "header", None), "stamp", None)
    ns = stamp.sec * 1_000_000_000 + stamp.nanosec if stamp is not None else 0
    return ns if ns > 0 else log_time


class BagFrames:
    """Image messages of one topic from a ROS 1 ``.bag`` or a ROS 2 bag (its folder, or a file in it)."""

    def __init__(self, path: Path, topic: str | None, ros_distro: str = "humble"):
        self.path, self.topic, self.ros_distro = path, topic, ros_distro
        self.skipped = 0

    def __iter__(self) -> Iterator[ReplayFrame]:
        if self.path.suffix in STORAGE_SUFFIXES and (self.path.parent / "metadata.yaml").is_file():
            self.path = self.path.parent  # the storage file of a bag directory: the whole bag
        reader = open_bag(self.path, self.ros_distro)
        try:
            images = {c.topic: c for c in reader.connections if c.msgtype in IMAGE_TYPES}
            listed = ", ".join(sorted(images))
            if self.topic is None:
                if not images:
                    raise SourceError(
                        f"{self.path}: no image topics (topics: "
                        f"{', '.join(sorted({c.topic for c in reader.connections})) or 'none'})"
                    )
                if len(images) > 1:
                    raise SourceError(f"{self.path}: choose an image topic with --topic (image topics: {listed})")
                self.topic = next(iter(images))
            conns = [c for c in reader.connections if c.topic == self.topic]
            if not conns:
                raise SourceError(
                    f"{self.path}: unknown topic {self.topic!r} "
                    + (f"(image topics: {listed})" if images else "(no image topics)")
                )
            if conns[0].msgtype not in IMAGE_TYPES:
                raise SourceError(f"{self.path}: topic {self.topic} is {conns[0].msgtype}, not an image")
            t0 = None
            stream = reader.messages(connections=conns)
            while True:
                try:
                    conn, stamp, raw = next(stream)
                except StopIteration:
                    break
                except Exception as exc:  # truncated bag: keep what was read
                    log.warning("bag truncated", path=str(self.path), error=str(exc))
                    raise SourceError(
                        f"{self.path}: bag is truncated or corrupt after {self.skipped} skipped frames: {exc}"
                    ) from None
                t0 = stamp if t0 is None else t0
                try:
                    msg = reader.deserialize(raw, conn.msgtype)
                    image = image_from_msg(msg, conn.msgtype)
                except Exception as exc:
                    self.skipped += 1
                    log.warning("unreadable bag frame skipped", topic=self.topic, error=str(exc))
                    continue
                yield ReplayFrame(
                    image, (stamp - t0) / 1e9, f"{self.path}#{self.topic}", str(stamp), None, _stamp_ns(msg, stamp)
                )
        finally:
            reader.close()


class RamsFrames:
    """JPEG frames recorded on ``/camera/image/compressed`` (messages.IMAGE) in RAMS recordings.

    Read through the recordings' one reader (recording/read.py): a damaged chunk
    is skipped, counted in ``damaged_chunks`` and named in a warning, and the
    replay goes on with the frames after it.
    """

    def __init__(self, paths: list[Path]):
        self.paths = paths
        self.skipped = 0
        self.damaged_chunks = 0
        self.damage: list[str] = []  # each damaged place (and a cut end) of the inputs, by path and byte

    def __iter__(self) -> Iterator[ReplayFrame]:
        from ..recording import damage
        from ..recording.read import RecordingReader

        t0 = None
        found = False
        for path in self.paths:
            try:
                reader = RecordingReader(path)
            except DataError as exc:  # another tool's .mcap beside the recordings
                log.warning("not a RAMS recording, skipped", path=str(path), error=str(exc))
                continue
            for _topic, log_time, d, error in reader.messages({messages.IMAGE}):
                found = True
                t0 = log_time if t0 is None else t0
                try:
                    if d is None:
                        raise ValueError(error)
                    image = cv2.imdecode(np.frombuffer(d["data"], np.uint8), cv2.IMREAD_COLOR)
                    if image is None:
                        raise ValueError("undecodable JPEG")
                except (ValueError, cv2.error) as exc:
                    self.skipped += 1
                    log.warning("unreadable recorded frame skipped", path=str(path), error=str(exc))
                    continue
                yield ReplayFrame(
                    image, (log_time - t0) / 1e9, str(path), str(log_time), None, _capture_ns(d, log_time)
                )
            self.damaged_chunks += reader.damaged_chunks
            self.damage += [f"{path}: {d}" for d in reader.damage] + ([f"{path}: {reader.cut}"] if reader.cut else [])
            if reader.damage:
                log.warning("damaged recording: frames skipped", path=str(path), damage=damage.summary(reader.damage))
            if reader.cut:
                log.warning("recording truncated", path=str(path), error=reader.cut)
        if not found:
            raise SourceError(
                f"{', '.join(map(str, self.paths))}: no {messages.IMAGE} frames "
                "(record with recording.images.enabled = true)"
            )
