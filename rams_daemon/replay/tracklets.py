"""KITTI raw ``tracklet_labels.xml``: 3D tracklets projected to 2D boxes in ``image_02``.

Needs the drive's ``calib_velo_to_cam.txt`` (R, T) and ``calib_cam_to_cam.txt``
(R_rect_00, P_rect_02), found beside the drive or in its date folder.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections import defaultdict
from pathlib import Path

import numpy as np

from ..errors import SourceError
from .frames import GTObject, gt_object, read_text

OUT_OF_IMAGE = 99  # KITTI tracklet truncation state


def read_calib(path: Path) -> dict[str, np.ndarray]:
    out = {}
    for line in read_text(path).splitlines():
        key, sep, rest = line.partition(":")
        if not sep:
            continue
        try:
            out[key.strip()] = np.array([float(v) for v in rest.split()])
        except ValueError:
            continue  # e.g. calib_time
    return out


def find_calib(drive: Path) -> tuple[Path, Path] | None:
    for folder in (drive, drive.parent):
        velo, cam = folder / "calib_velo_to_cam.txt", folder / "calib_cam_to_cam.txt"
        if velo.is_file() and cam.is_file():
            return velo, cam
    return None


def velo_to_image(velo_calib: Path, cam_calib: Path) -> np.ndarray:
    """3x4 matrix P_rect_02 * R_rect_00 * [R|T]: velodyne points -> image_02 pixels."""
    v, c = read_calib(velo_calib), read_calib(cam_calib)
    try:
        rt = np.eye(4)
        rt[:3, :3] = v["R"].reshape(3, 3)
        rt[:3, 3] = v["T"].reshape(3)
        rect = np.eye(4)
        rect[:3, :3] = c["R_rect_00"].reshape(3, 3)
        p = c["P_rect_02"].reshape(3, 4)
    except KeyError as exc:
        raise SourceError(f"{velo_calib.parent}: calibration lacks {exc.args[0]}") from None
    except ValueError as exc:  # a matrix with the wrong number of values
        raise SourceError(f"{velo_calib.parent}: bad calibration matrix ({exc})") from None
    return p @ rect @ rt


def box_corners(h: float, w: float, length: float, t: np.ndarray, rz: float) -> np.ndarray:
    """8 corners (3x8) of a tracklet box in velodyne coordinates (KITTI devkit convention)."""
    x = np.array([length, length, -length, -length, length, length, -length, -length]) / 2
    y = np.array([w, -w, -w, w, w, -w, -w, w]) / 2
    z = np.array([0, 0, 0, 0, h, h, h, h], float)
    c, s = np.cos(rz), np.sin(rz)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    return rot @ np.vstack([x, y, z]) + t.reshape(3, 1)


def project_box(
    corners: np.ndarray, proj: np.ndarray, size: tuple[int, int]
) -> tuple[float, float, float, float] | None:
    """2D box of the projected corners, clipped to the image; None if behind or outside."""
    pts = proj @ np.vstack([corners, np.ones(8)])
    if (pts[2] <= 0.1).any():
        return None
    u, v = pts[0] / pts[2], pts[1] / pts[2]
    w, h = size
    x1, y1 = max(0.0, float(u.min())), max(0.0, float(v.min()))
    x2, y2 = min(float(w), float(u.max())), min(float(h), float(v.max()))
    if x2 - x1 < 1 or y2 - y1 < 1:
        return None
    return x1, y1, x2, y2


def _f(node: ET.Element, tag: str) -> float:
    el = node.find(tag)
    if el is None or el.text is None:
        raise ValueError(f"missing <{tag}>")
    return float(el.text)


def read_tracklets(xml_path: Path, proj: np.ndarray, size: tuple[int, int]) -> dict[int, list[GTObject]]:
    """Ground truth per frame index from a ``tracklet_labels.xml``."""
    try:
        root = ET.parse(xml_path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise SourceError(f"{xml_path}: cannot parse tracklets: {exc}") from None
    by_frame: dict[int, list[GTObject]] = defaultdict(list)
    tracklets = root.find("tracklets")
    if tracklets is None:
        raise SourceError(f"{xml_path}: no <tracklets> element")
    for k, item in enumerate(tracklets.findall("item")):
        try:
            kind = (item.findtext("objectType") or "").strip()
            h, w, length = _f(item, "h"), _f(item, "w"), _f(item, "l")
            first = int(_f(item, "first_frame"))
            poses = item.find("poses")
            for i, pose in enumerate(poses.findall("item") if poses is not None else []):
                trunc = pose.findtext("truncation")
                if trunc is not None and int(float(trunc)) == OUT_OF_IMAGE:
                    continue
                t = np.array([_f(pose, "tx"), _f(pose, "ty"), _f(pose, "tz")])
                box = project_box(box_corners(h, w, length, t, _f(pose, "rz")), proj, size)
                if box is not None:
                    by_frame[first + i].append(gt_object(kind, box))
        except (ValueError, OverflowError) as exc:  # OverflowError: int(inf)
            raise SourceError(f"{xml_path}: tracklet {k}: {exc}") from None
    return by_frame
