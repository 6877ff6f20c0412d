"""``dir:`` sources: a sorted folder of images (KITTI ``image_2`` works)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import structlog

from ..errors import SourceError
from ..imagefile import read_image
from ..logsetup import LogThrottle

log = structlog.get_logger(__name__)

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm"}


def list_images(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)


class DirSource:
    """Images in name order at ``fps`` (when ``realtime``); unreadable images are skipped and counted.

    An image the decoder raises on (a header claiming more than
    CV_IO_MAX_IMAGE_PIXELS) is unreadable like any other, and so is a FIFO, a
    device or a directory with an image's name: only regular files are opened
    (imagefile.py), so none of them can block the capture. A whole pass over
    the folder that yields no frame raises SourceError, so the capture backs
    off instead of spinning over the same broken files.
    """

    def __init__(self, folder: str, *, fps: float = 10.0, loop: bool = False, realtime: bool = True):
        self.uri = f"dir:{folder}"
        self.folder = Path(folder)
        self.fps, self.loop, self.realtime = fps, loop, realtime
        self.finite = not loop
        self.lossless = not realtime  # unpaced: every image is processed, none dropped
        self.skipped = 0
        self._files: list[Path] = []
        self._i = 0
        self._pass_frames = 0
        self._next = 0.0
        self._skip_log = LogThrottle()

    def open(self) -> None:
        if not self.folder.is_dir():
            raise SourceError(f"{self.folder}: image folder not found")
        self._files = list_images(self.folder)
        if not self._files:
            raise SourceError(f"{self.folder}: no images ({', '.join(sorted(IMAGE_SUFFIXES))})")
        self._i = 0
        self._pass_frames = 0
        self._next = time.monotonic()

    def read(self) -> np.ndarray | None:
        while True:
            if self._i >= len(self._files):
                if not self._pass_frames:
                    raise SourceError(
                        f"{self.folder}: none of {len(self._files)} image(s) is readable "
                        f"({self.skipped} skipped in all)"
                    )
                if not self.loop:
                    return None
                self._i, self._pass_frames = 0, 0
            path = self._files[self._i]
            self._i += 1
            image = self._decode(path)
            if image is not None:
                break
        self._pass_frames += 1
        if self.realtime:
            delay = self._next - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            self._next = max(self._next + 1.0 / self.fps, time.monotonic() - 1.0 / self.fps)
        return image

    @property
    def frame_interval_s(self) -> float | None:
        """The pacing interval (None unpaced): the stall watchdog's expectation."""
        return 1.0 / self.fps if self.realtime else None

    def _decode(self, path: Path) -> np.ndarray | None:
        image, error = read_image(path)
        if image is None:
            self.skipped += 1
            held = self._skip_log.allow()
            if held is not None:
                log.warning(
                    "unreadable image skipped", path=str(path), error=error, skipped=self.skipped, not_logged=held
                )
        return image

    def close(self) -> None:
        pass
