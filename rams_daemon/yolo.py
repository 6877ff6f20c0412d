"""The YOLOv8 ONNX contract: letterbox preprocessing, decoding and class-aware NMS."""

from __future__ import annotations

import ast
from dataclasses import dataclass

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


@dataclass(frozen=True, slots=True)
class Letterbox:
    """How a frame was mapped into the square model input."""

    scale: float
    pad_x: float
    pad_y: float
    width: int
    height: int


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


def letterbox(width: int, height: int, size: int) -> tuple[Letterbox, int, int]:
    """The centred letterbox of a ``width`` x ``height`` frame: (geometry, resized w, resized h)."""
    scale = min(size / width, size / height)
    nw, nh = max(1, round(width * scale)), max(1, round(height * scale))
    top, left = round((size - nh) / 2 - 0.1), round((size - nw) / 2 - 0.1)
    return Letterbox(scale, float(left), float(top), width, height), nw, nh


def preprocess(
    frame_bgr: np.ndarray,
    size: int,
    out: np.ndarray | None = None,
    padded: bool = False,
    resized: np.ndarray | None = None,
) -> tuple[np.ndarray, Letterbox]:
    """Centred letterbox to ``size`` x ``size`` (pad 114), BGR->RGB, [0,1], NCHW float32.

    ``out`` (shape ``[1, 3, size, size]`` float32) is filled and returned when
    given, so a caller can reuse one buffer per model; ``padded=True`` says it
    already holds the padding of this frame geometry, so only the image area is
    written (the padding of a fixed camera never changes). ``resized``, a
    uint8 HWC buffer of the resized frame's shape, saves the resize its
    allocation.
    """
    h, w = frame_bgr.shape[:2]
    lb, nw, nh = letterbox(w, h, size)
    if (nw, nh) == (w, h):
        image = frame_bgr
    elif resized is not None and resized.shape == (nh, nw, 3):
        image = cv2.resize(frame_bgr, (nw, nh), dst=resized, interpolation=cv2.INTER_LINEAR)
    else:
        image = cv2.resize(frame_bgr, (nw, nh), interpolation=cv2.INTER_LINEAR)
    blob = np.empty((1, 3, size, size), np.float32) if out is None else out
    top, left = int(lb.pad_y), int(lb.pad_x)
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
    boxes /= np.float32(lb.scale)
    np.clip(boxes, 0, np.array((lb.width, lb.height) * 2, np.float32), out=boxes)
    order = nms(boxes, scores, class_ids, iou_threshold)[:max_detections]
    n = len(names)
    return [
        Detection(names[c] if c < n else str(c), c, conf, (x1, y1, x2, y2))
        for c, conf, (x1, y1, x2, y2) in zip(class_ids[order].tolist(), scores[order].tolist(), boxes[order].tolist())
    ]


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
