"""The YOLOv8 ONNX contract: letterbox preprocessing, decoding and class-aware NMS."""

from __future__ import annotations

import ast
import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from .boxes import area

PAD_VALUE = 114

COCO80 = (
    "person",
    "bicycle",
    "car",
    "motorcycle",
    "airplane",
    "bus",
    "train",
    "truck",
    "boat",
    "traffic light",
    "fire hydrant",
    "stop sign",
    "parking meter",
    "bench",
    "bird",
    "cat",
    "dog",
    "horse",
    "sheep",
    "cow",
    "elephant",
    "bear",
    "zebra",
    "giraffe",
    "backpack",
    "umbrella",
    "handbag",
    "tie",
    "suitcase",
    "frisbee",
    "skis",
    "snowboard",
    "sports ball",
    "kite",
    "baseball bat",
    "baseball glove",
    "skateboard",
    "surfboard",
    "tennis racket",
    "bottle",
    "wine glass",
    "cup",
    "fork",
    "knife",
    "spoon",
    "bowl",
    "banana",
    "apple",
    "sandwich",
    "orange",
    "broccoli",
    "carrot",
    "hot dog",
    "pizza",
    "donut",
    "cake",
    "chair",
    "couch",
    "potted plant",
    "bed",
    "dining table",
    "toilet",
    "tv",
    "laptop",
    "mouse",
    "remote",
    "keyboard",
    "cell phone",
    "microwave",
    "oven",
    "toaster",
    "sink",
    "refrigerator",
    "book",
    "clock",
    "vase",
    "scissors",
    "teddy bear",
    "hair drier",
    "toothbrush",
)


@dataclass(frozen=True, slots=True)
class Detection:
    """One detected object; ``box`` is (x1, y1, x2, y2) in original frame pixels."""

    label: str
    class_id: int
    conf: float
    box: tuple[float, float, float, float]

    @property
    def area(self) -> float:
        return area(self.box)

    def to_dict(self) -> dict:
        return {"label": self.label, "class_id": self.class_id, "conf": self.conf, "box": list(self.box)}


LAYOUTS = ("auto", "letterbox", "fold")
MAX_STRIPS = 3
SEAM_TOLERANCE_PX = 3.0  # input pixels: a box ending this close to a strip's inner edge was cut by it


@dataclass(frozen=True, slots=True)
class Letterbox:
    """How a frame was mapped into the square model input.

    ``strips`` > 1 is the fold: the frame is cut into that many vertical strips
    of ``strip_width`` frame pixels starting at ``offsets`` (neighbours share
    the overlap), stacked top to bottom, and the stack is letterboxed; each
    strip is ``strip_height`` input pixels high.
    """

    scale: float
    pad_x: float
    pad_y: float
    width: int
    height: int
    strips: int = 1
    strip_width: int = 0  # frame px; 0 with one strip (the whole width)
    strip_height: int = 0  # input px of one strip in the stack; 0 with one strip
    offsets: tuple[int, ...] = (0,)


def parse_names(raw: str | None) -> tuple[str, ...]:
    """Class names from ONNX metadata (``"{0: 'person', ...}"``), else COCO-80."""
    if raw:
        try:
            names = ast.literal_eval(raw)
            if isinstance(names, dict):
                return tuple(str(names[i]) for i in sorted(names))
            if isinstance(names, (list, tuple)):
                return tuple(str(n) for n in names)
        except (ValueError, SyntaxError, KeyError, TypeError):
            pass
    return COCO80


def strip_width(width: int, strips: int, overlap: float) -> int:
    """Frame pixels of one of ``strips`` strips whose neighbours share ``overlap`` of the width."""
    if strips == 1:
        return width
    return min(width, math.ceil((width + (strips - 1) * round(overlap * width)) / strips))


def choose_strips(width: int, height: int, layout: str = "letterbox", overlap: float = 0.0) -> int:
    """How many strips fill a square input best: the k of {1, 2, 3} (``fold``: {2, 3})
    with the largest input scale min(1 / strip width, 1 / (k * height)); ties keep fewer."""
    if layout == "letterbox":
        return 1
    candidates = range(1, MAX_STRIPS + 1) if layout == "auto" else range(2, MAX_STRIPS + 1)
    return max(candidates, key=lambda k: min(1 / strip_width(width, k, overlap), 1 / (k * height)))


def letterbox(width: int, height: int, size: int, strips: int = 1, overlap: float = 0.0) -> tuple[Letterbox, int, int]:
    """The centred letterbox of a ``width`` x ``height`` frame cut into ``strips`` stacked
    strips: (geometry, resized w, resized h of the whole stack)."""
    if strips == 1:
        scale = min(size / width, size / height)
        nw, nh = max(1, round(width * scale)), max(1, round(height * scale))
        top, left = round((size - nh) / 2 - 0.1), round((size - nw) / 2 - 0.1)
        return Letterbox(scale, float(left), float(top), width, height), nw, nh
    sw = strip_width(width, strips, overlap)
    scale = min(size / sw, size / (strips * height))
    nw = min(size, max(1, round(sw * scale)))
    sh = min(size // strips, max(1, round(height * scale)))  # the stack never outgrows the input
    nh = strips * sh
    top, left = round((size - nh) / 2 - 0.1), round((size - nw) / 2 - 0.1)
    offsets = tuple(round(i * (width - sw) / (strips - 1)) for i in range(strips))
    return Letterbox(scale, float(left), float(top), width, height, strips, sw, sh, offsets), nw, nh


def stack_shape(lb: Letterbox, nw: int, nh: int, size: int) -> tuple[int, int, int]:
    """The uint8 HWC buffer ``preprocess`` resizes into: the frame's, or the fold's full-width stack."""
    return (nh, size, 3) if lb.strips > 1 else (nh, nw, 3)


def preprocess(
    frame_bgr: np.ndarray,
    size: int,
    out: np.ndarray | None = None,
    padded: bool = False,
    resized: np.ndarray | None = None,
    *,
    strips: int = 1,
    overlap: float = 0.0,
) -> tuple[np.ndarray, Letterbox]:
    """Centred letterbox to ``size`` x ``size`` (pad 114), BGR->RGB, [0,1], NCHW float32.

    ``strips`` > 1 folds the frame first (see :class:`Letterbox`). ``out``
    (shape ``[1, 3, size, size]`` float32) is filled and returned when given,
    so a caller can reuse one buffer per model; ``padded=True`` says it
    already holds the padding of this frame geometry, so only the image area
    is written (the padding of a fixed camera never changes). ``resized``, a
    uint8 HWC buffer of :func:`stack_shape`, saves the resize its allocation
    (and, with ``padded``, holds the fold's side padding already).
    """
    h, w = frame_bgr.shape[:2]
    lb, nw, nh = letterbox(w, h, size, strips, overlap)
    shape = stack_shape(lb, nw, nh, size)
    if resized is None or resized.shape != shape:
        resized, padded = None, False
    top, left = int(lb.pad_y), int(lb.pad_x)
    if strips > 1:
        # The stack is as wide as the input, its side columns already the padding,
        # so the normalising copies below write whole rows (about twice as fast).
        image = np.empty(shape, np.uint8) if resized is None else resized
        if not padded:
            image[:, :left].fill(PAD_VALUE)
            image[:, left + nw :].fill(PAD_VALUE)
        sh = lb.strip_height
        for i, x0 in enumerate(lb.offsets):  # each strip straight into its rows of the stack
            rows = image[i * sh : (i + 1) * sh, left : left + nw]
            cv2.resize(frame_bgr[:, x0 : x0 + lb.strip_width], (nw, sh), dst=rows, interpolation=cv2.INTER_LINEAR)
        nw, left = size, 0
    elif (nw, nh) == (w, h):
        image = frame_bgr
    elif resized is not None:
        image = cv2.resize(frame_bgr, (nw, nh), dst=resized, interpolation=cv2.INTER_LINEAR)
    else:
        image = cv2.resize(frame_bgr, (nw, nh), interpolation=cv2.INTER_LINEAR)
    blob = np.empty((1, 3, size, size), np.float32) if out is None else out
    if out is None or not padded:  # only the padding strips: the image area is written below
        pad = PAD_VALUE / 255.0
        blob[0, :, :top].fill(pad)
        blob[0, :, top + nh :].fill(pad)
        blob[0, :, top : top + nh, :left].fill(pad)
        blob[0, :, top : top + nh, left + nw :].fill(pad)
    # Per-channel scaled copies into the image area, reversed for RGB: several
    # times faster than cv2.dnn.blobFromImage (measured 0.7 vs 3.6 ms at 640 px).
    scale = np.float32(1 / 255.0)
    for i, channel in enumerate(cv2.split(image)):
        np.multiply(channel, scale, out=blob[0, 2 - i, top : top + nh, left : left + nw], casting="unsafe")
    return blob, lb


def postprocess(
    output: np.ndarray,
    lb: Letterbox,
    names: tuple[str, ...],
    *,
    conf_threshold: float = 0.25,
    iou_threshold: float = 0.45,
    max_detections: int = 300,
) -> list[Detection]:
    """Decode ``[1, 4+C, N]``, filter by confidence, class-aware NMS, undo the letterbox."""
    pred = output[0]
    best = pred[4:].max(axis=0)  # max is ~5x cheaper than argmax over all N: filter first
    idx = np.flatnonzero(best >= conf_threshold)
    if idx.size == 0:
        return []
    cand = pred[:, idx]  # one gather of the few candidates' rows
    scores = best[idx]
    class_ids = cand[4:].argmax(axis=0)
    # Whole-row operations on the (k, 4) candidates: a third fewer NumPy calls than
    # per-coordinate ones, the same float32 arithmetic (identical boxes).
    centre, half = cand[:2].T, cand[2:4].T / 2
    boxes = np.concatenate((centre - half, centre + half), axis=1)
    boxes -= np.array((lb.pad_x, lb.pad_y) * 2, np.float32)
    if lb.strips > 1:
        boxes, scores, class_ids = unfold(boxes, scores, class_ids, lb, iou_threshold)
        order: Any = slice(0, max_detections)  # unfold returns them by descending score
    else:
        boxes /= np.float32(lb.scale)
        np.clip(boxes, 0, np.array((lb.width, lb.height) * 2, np.float32), out=boxes)
        order = nms(boxes, scores, class_ids, iou_threshold)[:max_detections]
    n = len(names)
    return [
        Detection(names[c] if c < n else str(c), c, conf, (x1, y1, x2, y2))
        for c, conf, (x1, y1, x2, y2) in zip(class_ids[order].tolist(), scores[order].tolist(), boxes[order].tolist())
    ]


def unfold(
    boxes: np.ndarray, scores: np.ndarray, class_ids: np.ndarray, lb: Letterbox, iou_threshold: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Boxes of a folded input (input pixels, padding removed) in frame pixels, by descending score.

    NMS within the stack first (the strips lie apart there), then each box goes
    back to the strip its centre lies in, clipped to it; the seams are mended
    (:func:`mend_seams`) and a last class-aware NMS removes the duplicates that
    both strips saw whole in their shared band.
    """
    keep = nms(boxes, scores, class_ids, iou_threshold)
    boxes, scores, class_ids = boxes[keep], scores[keep], class_ids[keep]
    sh = lb.strip_height
    strip = np.clip(((boxes[:, 1] + boxes[:, 3]) / 2 // sh).astype(np.intp), 0, lb.strips - 1)
    boxes[:, 1::2] -= (strip * sh).astype(np.float32)[:, None]
    boxes /= np.float32(lb.scale)
    x0 = np.asarray(lb.offsets, np.float32)[strip][:, None]
    boxes[:, 0::2] += x0
    boxes[:, 0::2] = np.clip(boxes[:, 0::2], x0, np.minimum(x0 + lb.strip_width, lb.width))
    boxes[:, 1::2] = np.clip(boxes[:, 1::2], 0, lb.height)
    keep = mend_seams(boxes, scores, class_ids, strip, lb)
    boxes, scores, class_ids = boxes[keep], scores[keep], class_ids[keep]
    order = nms(boxes, scores, class_ids, iou_threshold)
    return boxes[order], scores[order], class_ids[order]


def mend_seams(
    boxes: np.ndarray, scores: np.ndarray, class_ids: np.ndarray, strip: np.ndarray, lb: Letterbox
) -> list[int]:
    """The boxes to keep once each object cut by an inner strip edge is counted once.

    A box touching the inner edge of its strip was cut there. Paired with the
    box of the same class that the neighbouring strip saw at the same place
    (rows overlapping by half, columns mostly shared, or both cut and both
    spanning the shared band: an object wider than the band), the two become
    one: the left strip sees the object's left edge whole, the right strip its
    right edge, and the wider view gives the rows. ``boxes`` and ``scores``
    are updated in place; returns the indices kept.
    """
    tol = SEAM_TOLERANCE_PX / lb.scale
    dropped = np.zeros(len(boxes), bool)
    for i in range(lb.strips - 1):
        left_edge, right_edge = lb.offsets[i + 1], lb.offsets[i] + lb.strip_width  # the shared band
        cut = ((strip == i) & (boxes[:, 2] >= right_edge - tol)) | ((strip == i + 1) & (boxes[:, 0] <= left_edge + tol))
        for a in sorted(np.flatnonzero(cut).tolist(), key=lambda j: -scores[j]):
            if dropped[a]:
                continue
            others = np.flatnonzero((strip == (i + 1 if strip[a] == i else i)) & (class_ids == class_ids[a]) & ~dropped)
            best, best_share = -1, 0.5
            for b in others.tolist():
                left, right = (a, b) if strip[a] == i else (b, a)
                if _overlap_1d(boxes[left, 1::2], boxes[right, 1::2]) < 0.5:
                    continue
                share = _share_1d(boxes[left, 0::2], boxes[right, 0::2])
                spans = boxes[left, 0] <= left_edge + tol and boxes[right, 2] >= right_edge - tol
                if cut[left] and cut[right] and spans:
                    share = max(share, 1.0)
                if share >= best_share:
                    best, best_share = b, share
            if best < 0:
                continue
            left, right = (a, best) if strip[a] == i else (best, a)
            wider = left if boxes[left, 2] - boxes[left, 0] >= boxes[right, 2] - boxes[right, 0] else right
            boxes[left] = (boxes[left, 0], boxes[wider, 1], boxes[right, 2], boxes[wider, 3])
            scores[left] = max(scores[left], scores[right])
            dropped[right] = True
    return [int(j) for j in np.flatnonzero(~dropped)]


def _share_1d(a: np.ndarray, b: np.ndarray) -> float:
    """How much of the narrower of two intervals the other covers."""
    inter = min(a[1], b[1]) - max(a[0], b[0])
    narrower = min(a[1] - a[0], b[1] - b[0])
    return float(inter / narrower) if inter > 0 and narrower > 0 else 0.0


def _overlap_1d(a: np.ndarray, b: np.ndarray) -> float:
    inter = min(a[1], b[1]) - max(a[0], b[0])
    union = max(a[1], b[1]) - min(a[0], b[0])
    return float(inter / union) if inter > 0 and union > 0 else 0.0


def nms(boxes: np.ndarray, scores: np.ndarray, class_ids: np.ndarray, iou_threshold: float) -> list[int]:
    """Class-aware NMS on (x1, y1, x2, y2) boxes; indices kept, by descending score.

    OpenCV's batched NMS keeps the same boxes as the former NumPy loop (checked
    on the shared frames, tests/test_reference_detections.py) at a fraction of
    its cost when many candidates pass the confidence floor.
    """
    if len(boxes) == 0:
        return []
    xywh = boxes.copy()
    xywh[:, 2:] -= boxes[:, :2]
    # score_threshold -1: the caller has filtered already (OpenCV keeps score > threshold).
    # OpenCV's stubs say Sequence; it takes (and is fastest with) the arrays as they are
    kept = cv2.dnn.NMSBoxesBatched(xywh, scores, class_ids, -1.0, iou_threshold)  # type: ignore[arg-type]
    return [int(i) for i in np.asarray(kept).reshape(-1)]
