"""Constant-memory accumulators and the report's formulas (SWAS, Wilson CI, AP)."""

from __future__ import annotations

import bisect
import itertools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

from ..vru import VRU_GT_CLASSES


def swas(accuracies: Sequence[float], vru: Sequence[bool], beta: float = 2.0) -> float:
    """Eq. (SWAS): 1/(N(1+beta)) * sum a_i (1 + beta v_i)."""
    n = len(accuracies)
    if n == 0:
        return float("nan")
    return sum(a * (1 + beta * v) for a, v in zip(accuracies, vru)) / (n * (1 + beta))


def swas_normalised(accuracies: Sequence[float], vru: Sequence[bool], beta: float = 2.0) -> float:
    """sum a_i (1 + beta v_i) / sum (1 + beta v_i): bounded by [a_min, a_max] (Proposition 1)."""
    den = sum(1 + beta * v for v in vru)
    return sum(a * (1 + beta * v) for a, v in zip(accuracies, vru)) / den if den else float("nan")


def wilson(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """95 % Wilson score interval of a proportion; (nan, nan) for n = 0."""
    if n == 0:
        return float("nan"), float("nan")
    p = successes / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    # rounding puts the bound of 10/10 at 0.9999999999999999: the interval must hold p itself
    return max(0.0, min(p, centre - half)), min(1.0, max(p, centre + half))


class Moments:
    """Welford mean and sample standard deviation."""

    def __init__(self) -> None:
        self.n, self.mean, self._m2 = 0, 0.0, 0.0

    def add(self, x: float) -> None:
        self.n += 1
        d = x - self.mean
        self.mean += d / self.n
        self._m2 += d * (x - self.mean)

    @property
    def sd(self) -> float:
        return math.sqrt(self._m2 / (self.n - 1)) if self.n > 1 else 0.0


class Histogram:
    """Log-spaced bins (1 % wide) for percentiles of positive values in constant memory."""

    def __init__(self, lo: float = 1e-3, hi: float = 1e6, ratio: float = 1.01):
        self.lo, self.log_r = lo, math.log(ratio)
        self.bins = [0] * (int(math.log(hi / lo) / self.log_r) + 2)
        self.n = 0

    def add(self, x: float) -> None:
        i = 0 if x <= self.lo else min(len(self.bins) - 1, int(math.log(x / self.lo) / self.log_r) + 1)
        self.bins[i] += 1
        self.n += 1

    def add_many(self, xs: Iterable[float]) -> None:
        """``add`` of every value."""
        lo, log_r, top, bins = self.lo, self.log_r, len(self.bins) - 1, self.bins
        found = [0 if x <= lo else min(top, int(math.log(x / lo) / log_r) + 1) for x in xs]
        for i in found:
            bins[i] += 1
        self.n += len(found)

    def merge(self, other: Histogram) -> None:
        if (self.lo, self.log_r, len(self.bins)) != (other.lo, other.log_r, len(other.bins)):
            raise ValueError("histograms with different bins do not merge")
        self.bins = [a + b for a, b in zip(self.bins, other.bins)]
        self.n += other.n

    def percentile(self, q: float) -> float:
        """Value at quantile ``q`` in [0, 1] (bin geometric centre; within 0.5 %)."""
        if self.n == 0:
            return float("nan")
        rank = max(1, math.ceil(q * self.n))
        i = bisect.bisect_left(list(itertools.accumulate(self.bins)), rank)  # first bin reaching the rank
        return self.lo if i == 0 else self.lo * math.exp((i - 0.5) * self.log_r)


class APAccumulator:
    """Average precision at one IoU from confidence-binned TP/FP counts (constant memory)."""

    def __init__(self, bins: int = 1000):
        self.tp = [0] * bins
        self.fp = [0] * bins
        self.npos = 0

    def add(self, scored: Iterable[tuple[float, bool]], npos: int) -> None:
        nb = len(self.tp)
        for conf, is_tp in scored:
            i = min(nb - 1, max(0, int(conf * nb)))
            if is_tp:
                self.tp[i] += 1
            else:
                self.fp[i] += 1
        self.npos += npos

    def merge(self, other: APAccumulator) -> None:
        if len(self.tp) != len(other.tp):
            raise ValueError("AP accumulators with different bins do not merge")
        self.tp = [a + b for a, b in zip(self.tp, other.tp)]
        self.fp = [a + b for a, b in zip(self.fp, other.fp)]
        self.npos += other.npos

    def ap(self) -> float:
        """All-point interpolated AP (VOC 2010+ / COCO style, on binned scores)."""
        if self.npos == 0:
            return float("nan")
        precisions, recalls = [], []
        tp = fp = 0
        for t, f in zip(reversed(self.tp), reversed(self.fp)):
            if t or f:
                tp += t
                fp += f
                precisions.append(tp / (tp + fp))
                recalls.append(tp / self.npos)
        best = precisions[:]  # best[k] = max(precisions[k:]), the interpolated precision
        for k in range(len(best) - 2, -1, -1):
            best[k] = max(best[k], best[k + 1])
        ap, prev_r = 0.0, 0.0
        for k, r in enumerate(recalls):
            ap += (r - prev_r) * best[k]
            prev_r = r
        return ap


@dataclass
class DetectionCounts:
    """VRU detection quality of one tier (or a whole run)."""

    tp: int = 0
    fp: int = 0
    fn: int = 0
    gt_frames: int = 0  # frames with a ground-truth VRU
    missed_frames: int = 0  # ... and no matched VRU detection
    ap: dict[str, APAccumulator] = field(default_factory=lambda: {c: APAccumulator() for c in VRU_GT_CLASSES})

    def merge(self, other: DetectionCounts) -> None:
        self.tp += other.tp
        self.fp += other.fp
        self.fn += other.fn
        self.gt_frames += other.gt_frames
        self.missed_frames += other.missed_frames
        for cls, acc in other.ap.items():
            self.ap.setdefault(cls, APAccumulator()).merge(acc)

    def summary(self) -> dict:
        rec_n, prec_n = self.tp + self.fn, self.tp + self.fp
        recall = self.tp / rec_n if rec_n else float("nan")
        precision = self.tp / prec_n if prec_n else float("nan")
        f1 = (
            2 * precision * recall / (precision + recall) if rec_n and prec_n and (precision + recall) else float("nan")
        )
        ap50 = {k: a.ap() for k, a in self.ap.items()}
        aps = [ap50[k] for k, a in self.ap.items() if a.npos]
        return {
            "tp": self.tp,
            "fp": self.fp,
            "fn": self.fn,
            "recall": recall,
            "recall_ci95": list(wilson(self.tp, rec_n)),
            "precision": precision,
            "precision_ci95": list(wilson(self.tp, prec_n)),
            "f1": f1,
            "fnr": 1 - recall if rec_n else float("nan"),
            "gt_frames": self.gt_frames,
            "frame_miss_rate": self.missed_frames / self.gt_frames if self.gt_frames else float("nan"),
            "map50": sum(aps) / len(aps) if aps else float("nan"),
            "ap50": ap50,
        }


def weighted(values: dict[str, float | None], shares: dict[str, float]) -> float | None:
    """sum over tiers of share x value; None when a tier with a share has no value."""
    total = 0.0
    for tier, share in shares.items():
        if share == 0:
            continue
        v = values.get(tier)
        if v is None or math.isnan(v):
            return None
        total += share * v
    return total
