"""What replay inputs yield: frames with a source time and optional ground truth."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..vru import is_vru_gt


@dataclass(frozen=True, slots=True)
class GTObject:
    """A ground-truth box: ``label`` person / cyclist / other; ``ignore`` for DontCare."""

    label: str
    kitti_type: str
    box: tuple[float, float, float, float]
    ignore: bool = False

    @property
    def vru(self) -> bool:
        return is_vru_gt(self.label, self.ignore)

    def to_dict(self) -> dict:
        return {"label": self.label, "kitti_type": self.kitti_type, "box": list(self.box), "ignore": self.ignore}


@dataclass(frozen=True, slots=True)
class ReplayFrame:
    """``stamp_ns`` is the input's own time of the frame (a bag's header stamp, a raw drive's
    timestamps.txt, a recording's capture time), kept as the replay's capture time so that its
    detections join back to the input; None where the input has no times (KITTI object frames)."""

    image: np.ndarray  # BGR
    t: float  # seconds from the start of the input
    source: str
    name: str
    gt: list[GTObject] | None  # None: no labels for this input
    stamp_ns: int | None = None  # ns since the epoch
