"""KITTI layouts as frame streams with ground truth: object, tracking and raw."""

from __future__ import annotations

import math
import re
from collections import defaultdict
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from ..errors import DataError, SourceError
from ..imagefile import read_image as decode_image
from .frames import GTObject, ReplayFrame, gt_object, read_text


def _box(parts: list[str], at: int) -> tuple[float, float, float, float]:
    box = tuple(float(v) for v in parts[at : at + 4])
    if len(box) != 4 or not all(math.isfinite(v) for v in box):
        raise ValueError
    return box


def frame_number(path: Path) -> int:
    """KITTI names frames by number (``000042.png``); labels are keyed by it."""
    if not re.fullmatch(r"[0-9]+", path.stem):
        raise DataError(
            f"{path}: not a KITTI frame name (frames are numbered, e.g. 000000.png); "
            "move other files out of the sequence folder"
        )
    return int(path.stem)


def read_object_labels(path: Path) -> list[GTObject]:
    """One ``label_2/NNNNNN.txt`` (type, truncated, occluded, alpha, left top right bottom, ...)."""
    objs = []
    for no, line in enumerate(read_text(path).splitlines(), 1):
        if line.strip():
            parts = line.split()
            try:
                box = _box(parts, 4)
            except ValueError:
                raise SourceError(f"{path}:{no}: bad KITTI label line {line.strip()!r}") from None
            objs.append(gt_object(parts[0], box))
    return objs


def read_tracking_labels(path: Path) -> dict[int, list[GTObject]]:
    """``label_02/<seq>.txt``: frame, track id, type, truncated, occluded, alpha, box, ..."""
    by_frame: dict[int, list[GTObject]] = defaultdict(list)
    for no, line in enumerate(read_text(path).splitlines(), 1):
        if not line.strip():
            continue
        parts = line.split()
        try:
            frame = int(parts[0])
            box = _box(parts, 6)
            kind = parts[2]
        except (IndexError, ValueError):
            raise SourceError(f"{path}:{no}: bad KITTI tracking label line {line.strip()!r}") from None
        by_frame[frame].append(gt_object(kind, box))
    return by_frame


@dataclass
class ImageSequence:
    """Images in name order at a fixed rate (or with timestamps), with optional labels."""

    images: list[Path]
    labels: Sequence[list[GTObject] | None] | None
    fps: float
    source: str
    timestamps: list[int] | None = None  # ns since the epoch, one per image
    skipped: int = 0

    def __len__(self) -> int:  # known up front: replay's progress shows an ETA
        return len(self.images)

    def __iter__(self) -> Iterator[ReplayFrame]:
        for i, path in enumerate(self.images):
            image = read_image(path)
            if image is None:
                self.skipped += 1
                continue
            gt = self.labels[i] if self.labels is not None else None
            if self.timestamps:
                ns = self.timestamps[i]
                yield ReplayFrame(image, (ns - self.timestamps[0]) / 1e9, self.source, path.name, gt, ns)
            else:
                yield ReplayFrame(image, i / self.fps, self.source, path.name, gt)


def read_image(path: Path):
    """BGR image, or None when unreadable: not an image, a header that claims more than
    CV_IO_MAX_IMAGE_PIXELS, or not a regular file (a FIFO would block a plain open)."""
    return decode_image(path)[0]


def read_timestamps(path: Path) -> list[int]:
    """``timestamps.txt`` of a raw drive: one ``YYYY-MM-DD HH:MM:SS.fffffffff`` (UTC) per line, in order,
    as ns since the epoch, each within what a recording holds (the replay keeps them as capture times)."""
    from ..recording.writer import LAST_NS

    out: list[int] = []
    for no, line in enumerate(read_text(path).splitlines(), 1):
        text = line.strip()
        if not text:
            continue
        try:
            frac = text[20:]
            if text[19:20] != "." or not frac.isdigit() or len(frac) > 9:
                raise ValueError
            day = datetime.strptime(text[:19], "%Y-%m-%d %H:%M:%S").replace(tzinfo=timezone.utc)
            ns = int(day.timestamp()) * 1_000_000_000 + int(frac.ljust(9, "0"))
        except ValueError:
            raise DataError(
                f"{path}:{no}: bad timestamp {text[:60]!r} (expected YYYY-MM-DD HH:MM:SS.fffffffff)"
            ) from None
        if out and ns < out[-1]:
            raise DataError(f"{path}:{no}: timestamp {text!r} is earlier than the line before")
        if not 0 <= ns <= LAST_NS:
            raise DataError(
                f"{path}:{no}: timestamp {text!r} is outside what a recording holds (1970-01-01 to 2106-02-07)"
            )
        out.append(ns)
    return out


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


def kitti_tracking(root: Path, seq: str | None, fps: float) -> ImageSequence:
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
        labels = [by_frame.get(frame_number(p), []) for p in images]
    return ImageSequence(images, labels, fps, f"{root}/image_02/{seq}")


def kitti_raw(root: Path, fps: float) -> ImageSequence:
    """``image_02/data/*.png`` with ``image_02/timestamps.txt`` when present (the frames' times), and ground
    truth from ``tracklet_labels.xml`` projected through the drive's calibration."""
    data = root / "image_02" / "data"
    if not data.is_dir():
        raise SourceError(f"{root}: no image_02/data folder (KITTI raw layout)")
    images = _images(data)
    stamps = None
    ts_file = root / "image_02" / "timestamps.txt"
    if ts_file.is_file():
        parsed = read_timestamps(ts_file)
        if len(parsed) >= len(images):
            stamps = parsed[: len(images)]
    labels = None
    xml = root / "tracklet_labels.xml"
    if xml.is_file():
        from .tracklets import find_calib, read_tracklets, velo_to_image

        calib = find_calib(root)
        if calib is None:
            raise SourceError(f"{xml}: needs calib_velo_to_cam.txt and calib_cam_to_cam.txt in {root} or {root.parent}")
        first = read_image(images[0])
        if first is None:
            raise SourceError(f"{images[0]}: unreadable image")
        by_frame = read_tracklets(xml, velo_to_image(*calib), (first.shape[1], first.shape[0]))
        labels = [by_frame.get(frame_number(p), []) for p in images]
    return ImageSequence(images, labels, fps, str(data), timestamps=stamps)


def detect_kitti(path: Path) -> str | None:
    """``kitti-object``, ``kitti-tracking``, ``kitti-raw`` or None."""
    if path.name == "image_2" or (path / "image_2").is_dir():
        return "kitti-object"
    if (path / "image_02" / "data").is_dir():
        return "kitti-raw"
    if (path / "image_02").is_dir():
        return "kitti-tracking"
    return None
