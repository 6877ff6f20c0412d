"""The YOLOv8 ONNX contract: letterbox preprocessing, decoding and class-aware NMS."""

from __future__ import annotations

import ast
from dataclasses import dataclass

import cv2
import numpy as np

from .boxes import area

PAD_VALUE = 114

COCO80 = (
    "person", "bicycle", "car", "motorcycle", "airplane", "bus", "train", "truck", "boat",
    "traffic light", "fire hydrant", "stop sign", "parking meter", "bench", "bird", "cat", "dog",
    "horse", "sheep", "cow", "elephant", "bear", "zebra", "giraffe", "backpack", "umbrella",
    "handbag", "tie", "suitcase", "frisbee", "skis", "snowboard", "sports ball", "kite",
    "baseball bat", "baseball glove", "skateboard", "surfboard", "tennis racket", "bottle",
    "wine glass", "cup", "fork", "knife", "spoon", "bowl", "banana", "apple", "sandwich", "orange",
    "broccoli", "carrot", "hot dog", "pizza", "donut", "cake", "chair", "couch", "potted plant",
    "bed", "dining table", "toilet", "tv", "laptop", "mouse", "remote", "keyboard", "cell phone",
    "microwave", "oven", "toaster", "sink", "refrigerator", "book", "clock", "vase", "scissors",
    "teddy bear", "hair drier", "toothbrush",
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
        return {"label": self.label, "class_id": self.class_id, "conf": self.conf,
                "box": list(self.box)}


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


def preprocess(frame_bgr: np.ndarray, size: int, out: np.ndarray | None = None,
               padded: bool = False) -> tuple[np.ndarray, Letterbox]:
    """Centred letterbox to ``size`` x ``size`` (pad 114), BGR->RGB, [0,1], NCHW float32.

    ``out`` (shape ``[1, 3, size, size]`` float32) is filled and returned when
    given, so a caller can reuse one buffer per model; ``padded=True`` says it
    already holds the padding of this frame geometry, so only the image area is
    written (the padding of a fixed camera never changes).
    """
    h, w = frame_bgr.shape[:2]
    lb, nw, nh = letterbox(w, h, size)
    resized = frame_bgr if (nw, nh) == (w, h) else cv2.resize(
        frame_bgr, (nw, nh), interpolation=cv2.INTER_LINEAR)
    blob = np.empty((1, 3, size, size), np.float32) if out is None else out
    if out is None or not padded:
        blob.fill(PAD_VALUE / 255.0)
    top, left = int(lb.pad_y), int(lb.pad_x)
    # Per-channel scaled copies into the image area, reversed for RGB: several
    # times faster than cv2.dnn.blobFromImage (measured 0.7 vs 3.6 ms at 640 px).
    scale = np.float32(1 / 255.0)
    for i, channel in enumerate(cv2.split(resized)):
        np.multiply(channel, scale, out=blob[0, 2 - i, top:top + nh, left:left + nw], casting="unsafe")
    return blob, lb


def postprocess(output: np.ndarray, lb: Letterbox, names: tuple[str, ...], *,
                conf_threshold: float = 0.25, iou_threshold: float = 0.45,
                max_detections: int = 300) -> list[Detection]:
    """Decode ``[1, 4+C, N]``, filter by confidence, class-aware NMS, undo the letterbox."""
    pred = output[0]
    scores_all = pred[4:]
    keep = scores_all.max(axis=0) >= conf_threshold  # max is ~5x cheaper than argmax: filter first
    if not keep.any():
        return []
    kept = scores_all[:, keep]
    class_ids = kept.argmax(axis=0)
    scores = kept[class_ids, np.arange(kept.shape[1])]
    cx, cy, bw, bh = pred[:4, keep]
    x1 = (cx - bw / 2 - lb.pad_x) / lb.scale
    y1 = (cy - bh / 2 - lb.pad_y) / lb.scale
    x2 = (cx + bw / 2 - lb.pad_x) / lb.scale
    y2 = (cy + bh / 2 - lb.pad_y) / lb.scale
    boxes = np.stack([x1, y1, x2, y2], axis=1)
    np.clip(boxes[:, 0::2], 0, lb.width, out=boxes[:, 0::2])
    np.clip(boxes[:, 1::2], 0, lb.height, out=boxes[:, 1::2])
    order = nms(boxes, scores, class_ids, iou_threshold)[:max_detections]
    dets = []
    for i in order:
        c = int(class_ids[i])
        x1_, y1_, x2_, y2_ = boxes[i].tolist()
        dets.append(Detection(names[c] if c < len(names) else str(c), c, float(scores[i]),
                              (x1_, y1_, x2_, y2_)))
    return dets


def nms(boxes: np.ndarray, scores: np.ndarray, class_ids: np.ndarray, iou_threshold: float) -> list[int]:
    """Class-aware NMS on (x1, y1, x2, y2) boxes; indices kept, by descending score."""
    if len(boxes) == 0:
        return []
    # Offset each class into its own region so one pass never suppresses across classes.
    offset = (class_ids.astype(np.float32) * (float(boxes.max()) + 1.0))[:, None]
    shifted = boxes + offset
    x1, y1, x2, y2 = shifted.T
    areas = (x2 - x1) * (y2 - y1)
    order = np.argsort(-scores, kind="stable")
    kept: list[int] = []
    while order.size:
        i = int(order[0])
        kept.append(i)
        rest = order[1:]
        w = np.clip(np.minimum(x2[i], x2[rest]) - np.maximum(x1[i], x1[rest]), 0, None)
        h = np.clip(np.minimum(y2[i], y2[rest]) - np.maximum(y1[i], y1[rest]), 0, None)
        inter = w * h
        iou = inter / (areas[i] + areas[rest] - inter + 1e-9)
        order = rest[iou <= iou_threshold]
    return kept
