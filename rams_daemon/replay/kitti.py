"""KITTI layouts as frame streams with ground truth: object, tracking and raw."""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Optional

import cv2

from ..errors import SourceError
from .frames import GTObject, ReplayFrame

# KITTI types -> RAMS ground-truth labels. DontCare marks ignore regions.
KITTI_LABELS = {"Pedestrian": "person", "Person_sitting": "person", "Cyclist": "cyclist"}


def gt_object(kitti_type: str, box: tuple[float, float, float, float]) -> GTObject:
    return GTObject(KITTI_LABELS.get(kitti_type, "other"), kitti_type, box, kitti_type == "DontCare")


def read_object_labels(path: Path) -> list[GTObject]:
    """One ``label_2/NNNNNN.txt`` (type, truncated, occluded, alpha, left top right bottom, ...)."""
    objs = []
    for no, line in enumerate(path.read_text().splitlines(), 1):
        if line.strip():
            parts = line.split()
            try:
                box = (float(parts[4]), float(parts[5]), float(parts[6]), float(parts[7]))
            except (IndexError, ValueError):
                raise SourceError(f"{path}:{no}: bad KITTI label line {line.strip()!r}") from None
            objs.append(gt_object(parts[0], box))
    return objs


def read_tracking_labels(path: Path) -> dict[int, list[GTObject]]:
    """``label_02/<seq>.txt``: frame, track id, type, truncated, occluded, alpha, box, ..."""
    by_frame: dict[int, list[GTObject]] = defaultdict(list)
    for no, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        parts = line.split()
        try:
            frame = int(parts[0])
            box = (float(parts[6]), float(parts[7]), float(parts[8]), float(parts[9]))
        except (IndexError, ValueError):
            raise SourceError(f"{path}:{no}: bad KITTI tracking label line {line.strip()!r}") from None
        by_frame[frame].append(gt_object(parts[2], box))
    return by_frame


@dataclass
class ImageSequence:
    """Images in name order at a fixed rate (or with timestamps), with optional labels."""

    images: list[Path]
    labels: Optional[list[Optional[list[GTObject]]]]
    fps: float
    source: str
    timestamps: Optional[list[float]] = None
    skipped: int = 0

    def __iter__(self) -> Iterator[ReplayFrame]:
        for i, path in enumerate(self.images):
            image = cv2.imread(str(path), cv2.IMREAD_COLOR)
            if image is None:
                self.skipped += 1
                continue
            t = self.timestamps[i] if self.timestamps else i / self.fps
            gt = self.labels[i] if self.labels is not None else None
            yield ReplayFrame(image, t, self.source, path.name, gt)


def _images(folder: Path) -> list[Path]:
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in (".png", ".jpg", ".jpeg"))
    if not files:
        raise SourceError(f"{folder}: no images")
    return files


def kitti_object(root: Path, fps: float) -> ImageSequence:
    """``root`` is the split folder (with ``image_2``) or ``image_2`` itself."""
    image_dir = root if root.name == "image_2" else root / "image_2"
    if not image_dir.is_dir():
        raise SourceError(f"{root}: no image_2 folder (KITTI object layout)")
    images = _images(image_dir)
    label_dir = image_dir.parent / "label_2"
    labels = None
    if label_dir.is_dir():
        labels = []
        for img in images:
            lp = label_dir / (img.stem + ".txt")
            if not lp.is_file():
                raise SourceError(f"{lp}: label file missing for {img.name}")
            labels.append(read_object_labels(lp))
    return ImageSequence(images, labels, fps, str(image_dir))


def kitti_tracking(root: Path, seq: Optional[str], fps: float) -> ImageSequence:
    """``root/image_02/<seq>/*.png`` with ``root/label_02/<seq>.txt``."""
    seqs = sorted(p.name for p in (root / "image_02").iterdir() if p.is_dir())
    if not seqs:
        raise SourceError(f"{root}/image_02: no sequences")
    seq = seq or seqs[0]
    if seq not in seqs:
        raise SourceError(f"{root}/image_02/{seq}: no such sequence (have {', '.join(seqs)})")
    images = _images(root / "image_02" / seq)
    label_file = root / "label_02" / f"{seq}.txt"
    labels = None
    if label_file.is_file():
        by_frame = read_tracking_labels(label_file)
        labels = [by_frame.get(int(p.stem), []) for p in images]
    return ImageSequence(images, labels, fps, f"{root}/image_02/{seq}")


def kitti_raw(root: Path, fps: float) -> ImageSequence:
    """``image_02/data/*.png`` with ``image_02/timestamps.txt`` when present, and ground
    truth from ``tracklet_labels.xml`` projected through the drive's calibration."""
    data = root / "image_02" / "data"
    if not data.is_dir():
        raise SourceError(f"{root}: no image_02/data folder (KITTI raw layout)")
    images = _images(data)
    stamps = None
    ts_file = root / "image_02" / "timestamps.txt"
    if ts_file.is_file():
        from datetime import datetime

        raw = [ln.strip() for ln in ts_file.read_text().splitlines() if ln.strip()]
        if len(raw) >= len(images):
            parsed = [datetime.strptime(s[:26], "%Y-%m-%d %H:%M:%S.%f").timestamp() for s in raw]
            stamps = [p - parsed[0] for p in parsed[: len(images)]]
    labels = None
    xml = root / "tracklet_labels.xml"
    if xml.is_file():
        from .tracklets import find_calib, read_tracklets, velo_to_image

        calib = find_calib(root)
        if calib is None:
            raise SourceError(f"{xml}: needs calib_velo_to_cam.txt and calib_cam_to_cam.txt "
                              f"in {root} or {root.parent}")
        first = cv2.imread(str(images[0]))
        if first is None:
            raise SourceError(f"{images[0]}: unreadable image")
        by_frame = read_tracklets(xml, velo_to_image(*calib), (first.shape[1], first.shape[0]))
        labels = [by_frame.get(int(p.stem), []) for p in images]
    return ImageSequence(images, labels, fps, str(data), timestamps=stamps)


def detect_kitti(path: Path) -> Optional[str]:
    """``kitti-object``, ``kitti-tracking``, ``kitti-raw`` or None."""
    if path.name == "image_2" or (path / "image_2").is_dir():
        return "kitti-object"
    if (path / "image_02" / "data").is_dir():
        return "kitti-raw"
    if (path / "image_02").is_dir():
        return "kitti-tracking"
    return None
