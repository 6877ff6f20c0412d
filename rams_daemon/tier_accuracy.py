"""Each detector tier's accuracy on labelled frames, measured with the report's own matching.

What SWAS weights a tier by, and what the input layout is chosen on, should
be what the installed tiers detect, not a model card's mAP. ``measure`` runs
every tier of a :class:`~rams_daemon.models.ModelLibrary` over labelled frames
(KITTI layout) and counts VRU recall and precision at the VRU confidence floor,
and AP at IoU 0.5 per KITTI benchmark class (Car, Pedestrian, Cyclist) from the
detections the library returns (those at or above its ``conf_threshold``).

``rams models profile`` writes the result as a tier-accuracy file
(tier_profile.py, ``models.accuracy_file``).
"""

from __future__ import annotations

import math
import socket
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .models import ModelLibrary
from .report.matching import match
from .report.metrics import APAccumulator, DetectionCounts, Moments
from .report.runs import frame_matches
from .tier_profile import PROFILE_KIND, PROFILE_VERSION, WEIGHT
from .tiers import Tier
from .vru import VRU_LABELS, is_vru_gt

# KITTI's benchmark classes beyond the VRU ones, as (detector labels, KITTI types counted, KITTI types ignored)
# KITTI's own evaluation neither rewards nor punishes a Car detection on a Van.
OTHER_CLASSES = {"car": (frozenset({"car"}), frozenset({"Car"}), frozenset({"Van"}))}


@dataclass
class TierAccuracy:
    """One tier's counts over a set of labelled frames (mergeable by adding)."""

    frames: int = 0
    vru: DetectionCounts = field(default_factory=DetectionCounts)  # recall/precision, AP per VRU class
    vru_ap: APAccumulator = field(default_factory=APAccumulator)  # class-agnostic VRU AP
    other_ap: dict[str, APAccumulator] = field(default_factory=lambda: {c: APAccumulator() for c in OTHER_CLASSES})
    latency_ms: Moments = field(default_factory=Moments)

    def add(self, gt: list[dict[str, Any]], dets: list[dict[str, Any]], latency_ms: float, vru_conf: float) -> None:
        self.frames += 1
        self.latency_ms.add(latency_ms)
        m, by_class = frame_matches(gt, dets, vru_conf)
        c = self.vru
        c.tp, c.fp, c.fn = c.tp + m.tp, c.fp + m.fp, c.fn + m.fn
        if any(is_vru_gt(o["label"], o.get("ignore", False)) for o in gt):
            c.gt_frames += 1
            c.missed_frames += m.tp == 0
        for cls, cm in by_class.items():
            c.ap[cls].add(cm.scored, cm.tp + cm.fn)
        agnostic = match(
            [o["box"] for o in gt if is_vru_gt(o["label"], o.get("ignore", False))],
            [o["box"] for o in gt if o.get("ignore")],
            [(d["conf"], d["box"]) for d in dets if d["label"] in VRU_LABELS],
        )
        self.vru_ap.add(agnostic.scored, agnostic.tp + agnostic.fn)
        for cls, (labels, counted, ignored) in OTHER_CLASSES.items():
            om = match(
                [o["box"] for o in gt if o.get("kitti_type") in counted],
                [o["box"] for o in gt if o.get("ignore") or o.get("kitti_type") in ignored],
                [(d["conf"], d["box"]) for d in dets if d["label"] in labels],
            )
            self.other_ap[cls].add(om.scored, om.tp + om.fn)

    def summary(self) -> dict[str, Any]:
        """Recall (Wilson 95 % CI), precision, AP50 per class, over VRUs and over all classes."""
        s = self.vru.summary()
        per_class = {**s["ap50"], **{c: a.ap() for c, a in self.other_ap.items()}}
        counted = [v for c, v in per_class.items() if not math.isnan(v)]
        return {
            "frames": self.frames,
            "vru_tp": s["tp"],
            "vru_fp": s["fp"],
            "vru_fn": s["fn"],
            "vru_recall": s["recall"],
            "vru_recall_ci95": s["recall_ci95"],
            "vru_precision": s["precision"],
            "ap50_vru": self.vru_ap.ap(),
            "ap50": per_class,
            "map50": sum(counted) / len(counted) if counted else math.nan,
            "latency_ms_mean": self.latency_ms.mean,
        }


def measure(
    library: ModelLibrary,
    frames: Iterable[Any],
    *,
    tiers: Iterable[Tier] | None = None,
    vru_conf: float = 0.25,
) -> dict[Tier, TierAccuracy]:
    """Every frame (a ReplayFrame with ``gt``) through every tier; frames without labels are skipped."""
    chosen = list(tiers) if tiers is not None else library.tiers
    out = {t: TierAccuracy() for t in chosen}
    for frame in frames:
        if frame.gt is None:
            continue
        gt = [o.to_dict() for o in frame.gt]
        for tier in chosen:
            res = library.infer(tier, frame.image)
            out[tier].add(gt, [d.to_dict() for d in res.detections], res.latency_ms.total, vru_conf)
    return out


def profile(library: ModelLibrary, results: Mapping[Tier, TierAccuracy], *, labels: str) -> dict[str, Any]:
    """The tier-accuracy document of one measurement: per tier its model, its accuracy and the figures behind it."""
    inf = library.inference
    first = next(iter(results.values()))
    tiers = {}
    for tier, acc in results.items():
        model = library.models[tier]
        summary = acc.summary()
        tiers[tier.name] = {
            "model": Path(model.cfg.path).name,
            "input_size": model.input_size,
            "accuracy": summary[WEIGHT],
            **summary,
        }
    return {
        "kind": PROFILE_KIND,
        "version": PROFILE_VERSION,
        "weight": WEIGHT,
        "measured_unix": time.time(),
        "host": socket.gethostname(),
        "labels": labels,
        "frames": first.frames,
        "vru_boxes": first.vru.tp + first.vru.fn,
        "inference": {
            "layout": inf.layout,
            "fold_overlap": inf.fold_overlap,
            "conf_threshold": inf.conf_threshold,
            "iou_threshold": inf.iou_threshold,
        },
        "tiers": tiers,
    }
