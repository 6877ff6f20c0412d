"""What replay inputs yield: frames with a source time and optional ground truth, and the KITTI
label vocabulary and text files every KITTI reader (object, tracking, raw tracklets) shares."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DataError
from ..filekind import NotRegularFile, read_regular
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


# KITTI types -> RAMS ground-truth labels. DontCare marks ignore regions.
KITTI_LABELS = {"Pedestrian": "person", "Person_sitting": "person", "Cyclist": "cyclist"}


def gt_object(kitti_type: str, box: tuple[float, float, float, float]) -> GTObject:
    return GTObject(KITTI_LABELS.get(kitti_type, "other"), kitti_type, box, kitti_type == "DontCare")


def read_text(path: Path) -> str:
    """A KITTI text file (plain ASCII); other bytes are a DataError naming the file and line.
    A FIFO or a device is refused, never waited on (filekind.read_regular)."""
    try:
        data = read_regular(path)
    except NotRegularFile as exc:
        raise DataError(f"{path}: {exc}") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise DataError(
            f"{path}:{line}: not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start}); "
            "KITTI files are plain ASCII"
        ) from None
