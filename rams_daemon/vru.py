"""What counts as a vulnerable road user (VRU), in detector labels and in ground truth.

One home for the label sets, so the policies' VRU lock, the report's matching,
replay's ground truth and the experiments agree on the same people and riders.
"""

from __future__ import annotations

# Ground-truth classes that are VRUs (replay maps KITTI Pedestrian/Person_sitting/Cyclist onto these).
VRU_GT_CLASSES = ("person", "cyclist")

# Which detector labels (COCO names and the KITTI-style names custom models use) stand for
# each ground-truth VRU class; the report's per-class AP matches by these.
CLASS_DETS = {
    "person": frozenset({"person", "pedestrian"}),
    "cyclist": frozenset({"cyclist", "bicycle", "motorbike", "motorcycle"}),
}

# Detector labels that count as a VRU (the policies' lock, the report's class-agnostic recall).
VRU_LABELS = CLASS_DETS["person"] | CLASS_DETS["cyclist"]


def is_vru_gt(label: str, ignore: bool = False) -> bool:
    """A ground-truth object that a detector should find as a VRU (DontCare regions never are)."""
    return label in VRU_GT_CLASSES and not ignore
