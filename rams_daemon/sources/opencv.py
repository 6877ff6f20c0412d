"""OpenCV-backed sources: video files (``file:``) and V4L2 cameras (``v4l2://``)."""

from __future__ import annotations

import os
import time
from typing import Any

import cv2
import numpy as np
import structlog

from ..errors import SourceError

log = structlog.get_logger(__name__)

# A container's frame rate outside this range is not a rate (4.66e-10 Hz is 1/2^31, a rate
# field with a scale of 2^31): paced by it, one frame would take 68 years.
SANE_FPS = (0.1, 1000.0)


class FileSource:
    """A video file; ``loop`` restarts at the end, ``realtime`` paces reads at the file's fps.

    ``fps`` (source.fps) when set, else the file's own rate when it is within
    SANE_FPS; a rate that is missing or absurd is unknown: the reads are paced
    by the decoder alone, with one warning.
    """

    finite = True

    def __init__(self, path: str, *, loop: bool = False, realtime: bool = True, fps: float = 0.0):
        self.uri = f"file:{path}"
        self.path = path
        self.loop = loop
        self.realtime = realtime
        self.fps_override = fps
        self.finite = not loop
        self.lossless = not realtime  # unpaced: every frame is processed, none dropped
        self._cap: cv2.VideoCapture | None = None
        self._period = 0.0
        self._next = 0.0
        self._warned_fps = False  # open() runs again at every loop: one warning per source

    def open(self) -> None:
        if not os.path.isfile(self.path):
            raise SourceError(f"{self.path}: video file not found")
        cap = cv2.VideoCapture(self.path)
        if not cap.isOpened():
            raise SourceError(f"{self.path}: cannot open video")
        fps = self.fps_override or self._file_fps(cap)
        self._period = 1.0 / fps if fps else 0.0
        self._cap = cap
        self._next = time.monotonic()

    def _file_fps(self, cap: cv2.VideoCapture) -> float:
        """The container's frame rate, or 0 (unknown) when it is missing or outside SANE_FPS."""
        fps = cap.get(cv2.CAP_PROP_FPS)
        if SANE_FPS[0] <= fps <= SANE_FPS[1]:
            return float(fps)
        if not self._warned_fps and self.realtime:
            self._warned_fps = True
            log.warning(
                "video frame rate unknown or out of range; reading at the decode rate (set source.fps to pace it)",
                path=self.path,
                fps=fps,
                sane_range=list(SANE_FPS),
            )
        return 0.0

    @property
    def frame_interval_s(self) -> float | None:
        """The pacing interval (None unpaced or unknown): the stall watchdog's expectation."""
        return self._period if self.realtime and self._period > 0 else None

    def read(self) -> np.ndarray | None:
        if self._cap is None:
            raise SourceError(f"{self.path}: not open")
        ok, frame = self._cap.read()
        if not ok:
            if not self.loop:
                return None
            self.close()
            self.open()  # raises SourceError if the file has gone
            ok, frame = self._cap.read()
            if not ok:
                raise SourceError(f"{self.path}: no frames after rewinding")
        if self.realtime:
            delay = self._next - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            self._next = max(self._next + self._period, time.monotonic() - self._period)
        return frame

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None


class V4L2Source:
    """A V4L2 camera through OpenCV's ``CAP_V4L2`` backend (thin: no device exists in CI)."""

    finite = False
    lossless = False

    def __init__(
        self,
        device: str,
        *,
        width: int = 0,
        height: int = 0,
        fps: float = 0.0,
        fourcc: str = "",
        opener=cv2.VideoCapture,
    ):
        self.uri = f"v4l2://{device}"
        self.device = device
        self.request: dict[str, Any] = {"width": width, "height": height, "fps": fps, "fourcc": fourcc}
        self._opener = opener
        self._cap = None
        self.frame_interval_s: float | None = None  # from the granted rate once open

    def open(self) -> None:
        cap = self._opener(self.device, cv2.CAP_V4L2)
        if not cap.isOpened():
            raise SourceError(f"{self.device}: cannot open V4L2 device")
        req = self.request
        if req["fourcc"]:
            cap.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter.fourcc(*req["fourcc"][:4].ljust(4)))
        if req["width"]:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, req["width"])
        if req["height"]:
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, req["height"])
        if req["fps"]:
            cap.set(cv2.CAP_PROP_FPS, req["fps"])
        granted = {
            "width": int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)),
            "height": int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)),
            "fps": cap.get(cv2.CAP_PROP_FPS),
        }
        log.info("v4l2 opened", device=self.device, requested=req, granted=granted)
        fps = granted["fps"]
        self.frame_interval_s = 1.0 / fps if SANE_FPS[0] <= fps <= SANE_FPS[1] else None
        self._cap = cap

    def read(self) -> np.ndarray | None:
        if self._cap is None:
            raise SourceError(f"{self.device}: not open")
        ok, frame = self._cap.read()
        if not ok or frame is None:
            raise SourceError(f"{self.device}: read failed (device disconnected?)")
        return frame

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None
