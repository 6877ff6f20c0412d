"""Matching detections to ground truth at IoU >= 0.5 (greedy, one-to-one, by confidence)."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

from ..boxes import Box, iou
from ..vru import CLASS_DETS, VRU_LABELS, is_vru_gt

__all__ = ["Box", "iou", "match", "match_class", "match_vru"]


@dataclass
class FrameMatch:
    tp: int = 0
    fp: int = 0
    fn: int = 0
    ignored: int = 0
    # (confidence, is true positive) of every counted detection, for AP
    scored: list[tuple[float, bool]] = field(default_factory=list)


def match(
    gt_boxes: Sequence[Box], ignore_boxes: Sequence[Box], dets: Iterable[tuple[float, Box]], iou_threshold: float = 0.5
) -> FrameMatch:
    """Greedy one-to-one matching of ``(conf, box)`` detections, highest confidence first.

    A detection takes the unmatched ground-truth box it overlaps most (IoU >=
    threshold). One that matches nothing but overlaps an ignore (DontCare)
    region at IoU >= threshold is ignored; otherwise it is a false positive.
    Ties in confidence keep input order.
    """
    out = FrameMatch()
    taken = [False] * len(gt_boxes)
    for conf, box in sorted(dets, key=lambda d: -d[0]):
        best, best_iou = -1, iou_threshold
        for j, g in enumerate(gt_boxes):
            if not taken[j]:
                v = iou(box, g)
                if v >= best_iou:
                    best, best_iou = j, v
        if best >= 0:
            taken[best] = True
            out.tp += 1
            out.scored.append((conf, True))
        elif any(iou(box, ig) >= iou_threshold for ig in ignore_boxes):
            out.ignored += 1
        else:
            out.fp += 1
            out.scored.append((conf, False))
    out.fn = taken.count(False)
    return out


def match_vru(
    gt: Sequence[dict], detections: Sequence[dict], conf_floor: float = 0.25, iou_threshold: float = 0.5
) -> FrameMatch:
    """Class-agnostic VRU matching of recorded detections against recorded ground truth."""
    gts = [o["box"] for o in gt if is_vru_gt(o["label"], o.get("ignore", False))]
    ignore = [o["box"] for o in gt if o.get("ignore")]
    dets = [(d["conf"], d["box"]) for d in detections if d["label"] in VRU_LABELS and d["conf"] >= conf_floor]
    return match(gts, ignore, dets, iou_threshold)


def match_class(cls: str, gt: Sequence[dict], detections: Sequence[dict], iou_threshold: float = 0.5) -> FrameMatch:
    """Per-class matching (``person`` or ``cyclist``) for AP."""
    gts = [o["box"] for o in gt if o["label"] == cls and not o.get("ignore")]
    ignore = [o["box"] for o in gt if o.get("ignore")]
    labels = CLASS_DETS[cls]
    dets = [(d["conf"], d["box"]) for d in detections if d["label"] in labels]
    return match(gts, ignore, dets, iou_threshold)
