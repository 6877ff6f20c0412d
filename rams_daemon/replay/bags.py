"""Frames from ROS 1/2 bags (rosbags AnyReader) and from RAMS recordings' JPEG channel."""

from __future__ import annotations

import base64
import json
from pathlib import Path
from typing import Iterator, Optional

import cv2
import numpy as np
import structlog

from ..errors import SourceError
from ..recording import schemas
from .frames import ReplayFrame

log = structlog.get_logger(__name__)

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")


def image_from_msg(msg: object, msgtype: str) -> np.ndarray:
    """BGR image from a sensor_msgs Image (rgb8, bgr8, mono8) or CompressedImage."""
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
    if enc in ("rgb8", "bgr8"):
        img = rows[:, : w * 3].reshape(h, w, 3)
        return cv2.cvtColor(img, cv2.COLOR_RGB2BGR) if enc == "rgb8" else img.copy()
    if enc in ("mono8", "8uc1"):
        return cv2.cvtColor(rows[:, :w].copy(), cv2.COLOR_GRAY2BGR)
    raise ValueError(f"unsupported image encoding {msg.encoding!r} (rgb8, bgr8, mono8)")  # type: ignore[attr-defined]


class BagFrames:
    """Image messages of one topic from a ROS 1 ``.bag`` or a ROS 2 bag folder."""

    def __init__(self, path: Path, topic: Optional[str]):
        self.path, self.topic = path, topic
        self.skipped = 0

    def __iter__(self) -> Iterator[ReplayFrame]:
        from rosbags.highlevel import AnyReader

        try:
            reader = AnyReader([self.path])
            reader.open()
        except Exception as exc:  # rosbags raises its own error types per format
            raise SourceError(f"{self.path}: cannot open bag: {exc}") from None
        try:
            images = {c.topic: c for c in reader.connections if c.msgtype in IMAGE_TYPES}
            if self.topic is None:
                if len(images) != 1:
                    raise SourceError(f"{self.path}: choose an image topic with --topic "
                                      f"(image topics: {', '.join(sorted(images)) or 'none'})")
                self.topic = next(iter(images))
            conns = [c for c in reader.connections if c.topic == self.topic]
            if not conns:
                raise SourceError(f"{self.path}: unknown topic {self.topic!r} "
                                  f"(image topics: {', '.join(sorted(images)) or 'none'})")
            if conns[0].msgtype not in IMAGE_TYPES:
                raise SourceError(f"{self.path}: topic {self.topic} is {conns[0].msgtype}, not an image")
            t0 = None
            messages = reader.messages(connections=conns)
            while True:
                try:
                    conn, stamp, raw = next(messages)
                except StopIteration:
                    break
                except Exception as exc:  # truncated bag: keep what was read
                    log.warning("bag truncated", path=str(self.path), error=str(exc))
                    raise SourceError(f"{self.path}: bag is truncated or corrupt after "
                                      f"{self.skipped} skipped frames: {exc}") from None
                t0 = stamp if t0 is None else t0
                try:
                    image = image_from_msg(reader.deserialize(raw, conn.msgtype), conn.msgtype)
                except Exception as exc:
                    self.skipped += 1
                    log.warning("unreadable bag frame skipped", topic=self.topic, error=str(exc))
                    continue
                yield ReplayFrame(image, (stamp - t0) / 1e9, f"{self.path}#{self.topic}", str(stamp), None)
        finally:
            reader.close()


class RamsFrames:
    """JPEG frames recorded on ``/camera/image/compressed`` (schemas.IMAGE) in RAMS recordings."""

    def __init__(self, paths: list[Path]):
        self.paths = paths
        self.skipped = 0

    def __iter__(self) -> Iterator[ReplayFrame]:
        from mcap.reader import NonSeekingReader

        t0 = None
        found = False
        for path in self.paths:
            with open(path, "rb") as fh:
                try:
                    for _schema, channel, msg in NonSeekingReader(fh).iter_messages(log_time_order=False):
                        if channel.topic != schemas.IMAGE:
                            continue
                        found = True
                        t0 = msg.log_time if t0 is None else t0
                        try:
                            payload = json.loads(msg.data)
                            buf = np.frombuffer(base64.b64decode(payload["data"]), np.uint8)
                            image = cv2.imdecode(buf, cv2.IMREAD_COLOR)
                            if image is None:
                                raise ValueError("undecodable JPEG")
                        except (ValueError, KeyError, TypeError, cv2.error) as exc:
                            self.skipped += 1
                            log.warning("unreadable recorded frame skipped", path=str(path), error=str(exc))
                            continue
                        yield ReplayFrame(image, (msg.log_time - t0) / 1e9, str(path),
                                          str(msg.log_time), None)
                except Exception as exc:  # truncated recording: keep the frames read so far
                    log.warning("recording truncated", path=str(path), error=str(exc))
        if not found:
            raise SourceError(f"{', '.join(map(str, self.paths))}: no {schemas.IMAGE} frames "
                              "(record with recording.images.enabled = true)")
