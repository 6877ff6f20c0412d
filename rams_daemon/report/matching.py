"""Matching detections to ground truth at IoU >= 0.5 (greedy, one-to-one, by confidence).

:func:`frame_match` scores one labelled frame the three ways the report needs
(class-agnostic VRU, and per class for AP) from one IoU matrix of all its
detections against all its objects, so no pair's overlap is computed twice.
The matrix is numpy's for crowded frames and plain Python's for the usual few
boxes, where numpy's per-call cost is larger than the arithmetic (both give
the same float64 values, operation for operation). :func:`match` is the same
greedy rule on box lists, for callers that have no frame. :func:`tally` sums
what :func:`frame_counts` gives over many frames, for the report's batches.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from operator import itemgetter

from ..boxes import Box, iou
from ..vru import CLASS_DETS, VRU_GT_CLASSES, VRU_LABELS

__all__ = [
    "Box",
    "Tally",
    "frame_counts",
    "frame_match",
    "iou",
    "iou_matrix",
    "match",
    "match_class",
    "match_vru",
    "tally",
]

NUMPY_PAIRS = 64  # from this many (detection, object) pairs on, the matrix is built with numpy


@dataclass(slots=True)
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
    threshold; of equal overlaps, the later box). One that matches nothing but
    overlaps an ignore (DontCare) region at IoU >= threshold is ignored;
    otherwise it is a false positive. Ties in confidence keep input order.
    """
    ordered = sorted(dets, key=lambda d: -d[0])
    boxes = list(gt_boxes) + list(ignore_boxes)
    m = iou_matrix([b for _c, b in ordered], boxes)
    n = len(gt_boxes)
    ranked = [(c, i) for i, (c, _b) in enumerate(ordered)]
    return FrameMatch(*_greedy(m, ranked, range(n), range(n, len(boxes)), iou_threshold))


def iou_matrix(dets: Sequence[Box], gts: Sequence[Box]) -> list[list[float]]:
    """``[[iou(d, g) for g in gts] for d in dets]``, through numpy when there are many pairs."""
    if len(dets) * len(gts) < NUMPY_PAIRS:
        return [[iou(d, g) for g in gts] for d in dets]
    import numpy as np

    a = np.asarray(dets, dtype=np.float64)
    b = np.asarray(gts, dtype=np.float64)
    ix = np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0])
    iy = np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1])
    inter = ix * iy
    area_a = np.maximum(0.0, a[:, 2] - a[:, 0]) * np.maximum(0.0, a[:, 3] - a[:, 1])
    area_b = np.maximum(0.0, b[:, 2] - b[:, 0]) * np.maximum(0.0, b[:, 3] - b[:, 1])
    union = area_a[:, None] + area_b[None, :] - inter
    ok = (ix > 0) & (iy > 0) & (union > 0)
    out: list[list[float]] = np.where(ok, inter / np.where(ok, union, 1.0), 0.0).tolist()
    return out


Counts = tuple[int, int, int, int, list[tuple[float, bool]]]  # tp, fp, fn, ignored, scored (FrameMatch's fields)


def _greedy(
    m: Mapping[int, list[float]] | Sequence[list[float]],
    dets: list[tuple[float, int]],
    gts: Sequence[int],
    ignore: Sequence[int],
    iou_threshold: float,
) -> Counts:
    """:func:`match`'s rule on rows of ``m``: ``dets`` (conf, row) in confidence order, ``gts`` and
    ``ignore`` the columns that are objects and DontCare regions."""
    if not dets:
        return 0, 0, len(gts), 0, []
    if not gts and not ignore:
        return 0, len(dets), 0, 0, [(c, False) for c, _i in dets]
    outcomes = _outcomes((i for _c, i in dets), m, gts, ignore, iou_threshold)
    scored = [(conf, hit) for (conf, _i), hit in zip(dets, outcomes) if hit is not None]
    tp, fp = outcomes.count(True), outcomes.count(False)
    return tp, fp, len(gts) - tp, len(outcomes) - tp - fp, scored


_CLASSES = tuple(CLASS_DETS)
_CLASS_OF = {label: k for k, cls in enumerate(_CLASSES) for label in CLASS_DETS[cls]}  # detector label -> class
_GT_CLASS = {cls: k for k, cls in enumerate(_CLASSES)}
assert _CLASSES == VRU_GT_CLASSES and len(_CLASS_OF) == len(VRU_LABELS)  # one class per label, VRU = all classes


def frame_counts(
    gt: Sequence[dict], detections: Sequence[dict], conf_floor: float = 0.25, iou_threshold: float = 0.5
) -> list[Counts]:
    """A labelled frame's matches as :data:`Counts`: class-agnostic VRU, then each class of CLASS_DETS.

    One pass sorts the frame's objects into the matchings, one sort ranks the
    detections that take part (stable: equal confidences keep input order, as
    :func:`match` does), and their overlaps are computed once.
    """
    ignore: list[int] = []
    vru_gts: list[int] = []
    gts: list[list[int]] = [[] for _ in _CLASSES]
    for j, o in enumerate(gt):
        if o.get("ignore"):
            ignore.append(j)
        else:
            k = _GT_CLASS.get(o["label"])
            if k is not None:
                gts[k].append(j)
                vru_gts.append(j)
    ranked = [(d["conf"], i, k) for i, d in enumerate(detections) if (k := _CLASS_OF.get(d["label"])) is not None]
    if not ranked:  # nothing of a matched class detected: every object is missed
        missed: list[Counts] = [(0, 0, len(vru_gts), 0, [])]
        return missed + [(0, 0, len(g), 0, []) for g in gts]
    ranked.sort(key=itemgetter(0), reverse=True)  # sort(reverse=True) is stable
    if not gt:  # nothing to find: every detection that counts is a false positive
        vru = [(c, False) for c, _i, _k in ranked if c >= conf_floor]
        return [(0, len(vru), 0, 0, vru)] + [
            (0, len(fp), 0, 0, fp) for fp in ([(c, False) for c, _i, kk in ranked if kk == k] for k in range(len(gts)))
        ]
    m = iou_matrix([detections[i]["box"] for _c, i, _k in ranked], [o["box"] for o in gt])  # rows in rank order
    out = [
        _greedy(m, [(c, r) for r, (c, _i, _k) in enumerate(ranked) if c >= conf_floor], vru_gts, ignore, iou_threshold)
    ]
    for k, objects in enumerate(gts):
        out.append(
            _greedy(m, [(c, r) for r, (c, _i, kk) in enumerate(ranked) if kk == k], objects, ignore, iou_threshold)
        )
    return out


def frame_match(
    gt: Sequence[dict], detections: Sequence[dict], conf_floor: float = 0.25, iou_threshold: float = 0.5
) -> tuple[FrameMatch, dict[str, FrameMatch]]:
    """A labelled frame's class-agnostic VRU match and its per-class matches (for AP)."""
    vru, *classes = frame_counts(gt, detections, conf_floor, iou_threshold)
    return FrameMatch(*vru), {cls: FrameMatch(*c) for cls, c in zip(CLASS_DETS, classes)}


def match_vru(
    gt: Sequence[dict], detections: Sequence[dict], conf_floor: float = 0.25, iou_threshold: float = 0.5
) -> FrameMatch:
    """Class-agnostic VRU matching of recorded detections against recorded ground truth."""
    return frame_match(gt, detections, conf_floor, iou_threshold)[0]


def match_class(cls: str, gt: Sequence[dict], detections: Sequence[dict], iou_threshold: float = 0.5) -> FrameMatch:
    """Per-class matching (``person`` or ``cyclist``) for AP."""
    return frame_match(gt, detections, 0.0, iou_threshold)[1][cls]


@dataclass(slots=True)
class Tally:
    """What :func:`frame_counts` gives for a set of labelled frames, summed: the class-agnostic
    VRU counts, and per class of CLASS_DETS the scored detections and the objects to find (AP)."""

    frames: int = 0
    tp: int = 0
    fp: int = 0
    fn: int = 0
    gt_frames: int = 0  # frames with a VRU to find
    missed: int = 0  # ... of which the VRU matching found none
    scored: list[list[tuple[float, bool]]] = field(default_factory=lambda: [[] for _ in _CLASSES])
    npos: list[int] = field(default_factory=lambda: [0 for _ in _CLASSES])


def tally(
    frames: Iterable[tuple[Sequence[dict], Sequence[dict]]], conf_floor: float = 0.25, iou_threshold: float = 0.5
) -> Tally:
    """The sum of :func:`frame_counts` over ``(detections, ground truth)`` frames (scored lists
    in another order: AP bins them), with shorter ways for the usual frames.

    Most labelled frames have no VRU detection (every object missed), nothing to find
    (every detection false), or one object and no DontCare region: then a detection
    matches it when it is the first, in confidence order, to overlap it enough, and
    neither a matrix nor a greedy pass is needed. Where the frame's detections and
    objects are all of one class, the class-agnostic matching is that class's on the
    detections above the floor (they rank first), so one greedy pass gives both.
    """
    out = Tally()
    tp = fp = fn = gt_frames = missed = n_frames = 0
    scored, npos = out.scored, out.npos
    for detections, gt in frames:
        n_frames += 1
        boxes: list[Box] = []
        classes: list[int] = []
        ignore: list[Box] = []
        for o in gt:
            if o.get("ignore"):
                ignore.append(o["box"])
            else:
                k = _GT_CLASS.get(o["label"])
                if k is not None:
                    boxes.append(o["box"])
                    classes.append(k)
                    npos[k] += 1
        n = len(boxes)
        gt_frames += n > 0
        ranked = [(d["conf"], k, d["box"]) for d in detections if (k := _CLASS_OF.get(d["label"])) is not None]
        if not ranked:
            fn += n
            missed += n > 0
            continue
        if not n and not ignore:
            for c, k, _b in ranked:
                scored[k].append((c, False))
                fp += c >= conf_floor
            continue
        ranked.sort(key=itemgetter(0), reverse=True)  # stable: equal confidences keep input order
        if n == 1 and not ignore:
            kb = classes[0]
            vru = found = False  # the object taken by the VRU matching, by its class's
            for c, k, b in ranked:
                above = c >= conf_floor
                hit = ((above and not vru) or (k == kb and not found)) and _iou_row(b, boxes)[0] >= iou_threshold
                if above:
                    if hit and not vru:
                        vru = True
                    else:
                        fp += 1
                if hit and k == kb and not found:
                    found = True
                    scored[k].append((c, True))
                else:
                    scored[k].append((c, False))
            tp += vru
            fn += not vru
            missed += not vru
            continue
        cols = boxes + ignore
        if len(ranked) * len(cols) >= NUMPY_PAIRS:
            rows = iou_matrix([b for _c, _k, b in ranked], cols)
        else:
            rows = [_iou_row(b, cols) for _c, _k, b in ranked]
        ignored = range(n, len(cols))
        kinds = {k for _c, k, _b in ranked}
        kinds.update(classes)
        if len(kinds) == 1:
            (k,) = kinds
            got = _outcomes(range(len(ranked)), rows, range(n), ignored, iou_threshold)
            above = sum(1 for c, _k, _b in ranked if c >= conf_floor)
            found_vru = got[:above].count(True)
            fp += got[:above].count(False)
            scored[k] += [(c, g) for (c, _k, _b), g in zip(ranked, got) if g is not None]
        else:
            got = _outcomes(
                [r for r, x in enumerate(ranked) if x[0] >= conf_floor], rows, range(n), ignored, iou_threshold
            )
            found_vru = got.count(True)
            fp += got.count(False)
            for k in kinds:
                mine = [r for r, x in enumerate(ranked) if x[1] == k]
                if mine:
                    objects = [j for j in range(n) if classes[j] == k]
                    got = _outcomes(mine, rows, objects, ignored, iou_threshold)
                    scored[k] += [(ranked[r][0], g) for r, g in zip(mine, got) if g is not None]
        tp += found_vru
        fn += n - found_vru
        missed += n > 0 and not found_vru
    out.frames, out.tp, out.fp, out.fn, out.gt_frames, out.missed = n_frames, tp, fp, fn, gt_frames, missed
    return out


def _iou_row(b: Box, boxes: Sequence[Box]) -> list[float]:
    """``[iou(b, o) for o in boxes]``: boxes.iou's arithmetic written out (the same values), as this
    runs for most labelled frames, where the calls would cost more than the sums."""
    x1, y1, x2, y2 = b
    w, h = x2 - x1, y2 - y1
    area = (w if w > 0.0 else 0.0) * (h if h > 0.0 else 0.0)  # max(0.0, w): the same value, NaN included
    out = []
    for o1, o2, o3, o4 in boxes:
        ix = (o3 if o3 < x2 else x2) - (o1 if o1 > x1 else x1)  # min(x2, o3) - max(x1, o1)
        iy = (o4 if o4 < y2 else y2) - (o2 if o2 > y1 else y1)
        if ix <= 0 or iy <= 0:
            out.append(0.0)
        else:
            inter = ix * iy
            w, h = o3 - o1, o4 - o2
            union = area + (w if w > 0.0 else 0.0) * (h if h > 0.0 else 0.0) - inter
            out.append(inter / union if union > 0 else 0.0)
    return out


def _outcomes(
    dets: Iterable[int],
    rows: Mapping[int, list[float]] | Sequence[list[float]],
    objects: Sequence[int],
    ignore: Sequence[int],
    iou_threshold: float,
) -> list[bool | None]:
    """The greedy match, per detection (rows of ``rows``, in confidence order): True matched
    one of the ``objects`` columns, None ignored (overlaps an ``ignore`` column), False a false positive."""
    out: list[bool | None] = []
    taken: set[int] = set()
    for r in dets:
        row = rows[r]
        best, best_iou = -1, iou_threshold
        for j in objects:
            if j not in taken:
                v = row[j]
                if v >= best_iou:
                    best, best_iou = j, v
        if best >= 0:
            taken.add(best)
            out.append(True)
        elif any(row[j] >= iou_threshold for j in ignore):
            out.append(None)
        else:
            out.append(False)
    return out
