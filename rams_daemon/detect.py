"""``rams detect``: one tier on image files, a line per image, optionally saved with its boxes.

What an Ultralytics user runs first (``yolo predict source=...``): the
configured tier, with the configured input layout and thresholds, on a few
images or a folder, to see what it finds and how long it takes, before any
camera, policy or recording is involved.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from .errors import NoInputError, OutputError
from .imagefile import read_image
from .models import ModelLibrary
from .tiers import Tier
from .vru import VRU_LABELS
from .yolo import Detection

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".webp", ".tif", ".tiff")


@dataclass
class ImageResult:
    path: Path
    detections: list[Detection] = field(default_factory=list)
    size: tuple[int, int] = (0, 0)
    strips: int = 1
    ms: float = 0.0
    error: str = ""  # why the image could not be read ("" when it was)

    @property
    def counts(self) -> Counter[str]:
        return Counter(d.label for d in self.detections)

    def line(self) -> str:
        if self.error:
            return f"{self.path}: {self.error}"
        found = ", ".join(f"{label} {n}" for label, n in self.counts.most_common()) or "nothing"
        layout = f", {self.strips} strips" if self.strips > 1 else ""
        return f"{self.path}: {self.size[0]}x{self.size[1]}{layout}: {found} ({self.ms:.1f} ms)"

    def to_dict(self) -> dict:
        return {
            "path": str(self.path),
            "error": self.error or None,
            "width": self.size[0],
            "height": self.size[1],
            "strips": self.strips,
            "ms": self.ms,
            "counts": dict(self.counts),
            "detections": [d.to_dict() for d in self.detections],
        }


def images_in(paths: Iterable[Path]) -> Iterator[Path]:
    """Each named file, and the images of each named folder in name order."""
    for path in paths:
        if path.is_dir():
            yield from sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        elif path.exists() or path.is_symlink():
            yield path
        else:
            raise NoInputError(f"{path}: no such file or directory")


def annotate(image: np.ndarray, detections: Iterable[Detection]) -> np.ndarray:
    """A copy with each box and its label drawn; VRUs in red, the rest in blue."""
    out = image.copy()
    for d in detections:
        x1, y1, x2, y2 = (round(v) for v in d.box)
        colour = (0, 0, 255) if d.label in VRU_LABELS else (255, 128, 0)
        cv2.rectangle(out, (x1, y1), (x2, y2), colour, 2)
        cv2.putText(out, f"{d.label} {d.conf:.2f}", (x1, max(12, y1 - 4)), cv2.FONT_HERSHEY_SIMPLEX, 0.5, colour, 1)
    return out


def detect(
    library: ModelLibrary, tier: Tier, images: Iterable[Path], save: Path | None = None
) -> Iterator[ImageResult]:
    """Run ``tier`` on every image (:func:`images_in`); with ``save``, write each annotated image there."""
    for path in images:
        image, why = read_image(path)
        if image is None:
            yield ImageResult(path, error=why)
            continue
        res = library.infer(tier, image)
        if save is not None:
            target = save / path.name
            if not cv2.imwrite(str(target), annotate(image, res.detections)):
                raise OutputError(f"{target}: cannot write the annotated image")
        yield ImageResult(path, res.detections, res.frame_size, res.strips, res.latency_ms.total)
