"""A VRU region pass, measured: NANO once more on a native-resolution crop around each live VRU track.

    .venv/bin/python benchmarks/bench_region.py [--frames N] [--rounds R] [--regions K]

Frigate's "regions" idea aimed at the people the policy cares about: when a
VRU track is alive, a square crop around it (at least NANO's input size, so
the crop runs at native resolution) goes through NANO too, and its boxes are
merged with the full frame's (class-aware NMS). KITTI object frames are not a
sequence, so this runs on vtest.avi (real pedestrians, 768x576), with fixed
MEDIUM's people (conf >= 0.25) as the reference. Per configuration: people of
the reference found (IoU >= 0.5), CPU ms per frame (process CPU time of the
inference calls, all ORT threads), and people found per CPU second, for NANO
with and without the region pass, SMALL and MEDIUM; R rounds, alternating.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from assets import asset, dev_models  # noqa: E402

from rams_daemon import ModelLibrary, Tier  # noqa: E402
from rams_daemon.logsetup import configure  # noqa: E402
from rams_daemon.report.matching import match  # noqa: E402
from rams_daemon.tracker import VruTracker  # noqa: E402
from rams_daemon.vru import VRU_LABELS  # noqa: E402
from rams_daemon.yolo import nms  # noqa: E402

FPS = 10.0


def people(dets) -> list:
    return [d for d in dets if d.label in VRU_LABELS and d.conf >= 0.25]


def region_pass(lib: ModelLibrary, image: np.ndarray, tracks, regions: int) -> list:
    """NANO on a square crop around each of the ``regions`` largest live tracks, boxes in frame pixels."""
    h, w = image.shape[:2]
    side_min = lib.models[Tier.NANO].input_size
    out = []
    for tr in sorted(tracks, key=lambda t: -t.largest_recent_area)[:regions]:
        x1, y1, x2, y2 = tr.box
        side = int(min(max(side_min, 1.5 * max(x2 - x1, y2 - y1)), w, h))
        cx, cy = (x1 + x2) / 2, (y1 + y2) / 2
        x0 = int(np.clip(cx - side / 2, 0, w - side))
        y0 = int(np.clip(cy - side / 2, 0, h - side))
        crop = np.ascontiguousarray(image[y0 : y0 + side, x0 : x0 + side])
        for d in lib.infer(Tier.NANO, crop).detections:
            b = d.box
            out.append(type(d)(d.label, d.class_id, d.conf, (b[0] + x0, b[1] + y0, b[2] + x0, b[3] + y0)))
    return out


def merged(dets: list, iou_threshold: float) -> list:
    if not dets:
        return []
    boxes = np.array([d.box for d in dets], np.float32)
    keep = nms(boxes, np.array([d.conf for d in dets], np.float32), np.array([d.class_id for d in dets]), iou_threshold)
    return [dets[i] for i in keep]


def run(lib: ModelLibrary, images, mode: str, regions: int) -> tuple[list[list], float]:
    """Each frame's people and the process CPU seconds the inference calls took."""
    tracker = VruTracker(window_s=0.5)
    found, cpu = [], 0.0
    for i, image in enumerate(images):
        t = i / FPS
        c0 = time.process_time()
        if mode == "nano+region":
            dets = lib.infer(Tier.NANO, image).detections
            alive = tracker.alive(t)
            if alive:
                dets = merged(dets + region_pass(lib, image, alive, regions), lib.inference.iou_threshold)
        else:
            dets = lib.infer(Tier[mode.upper()], image).detections
        cpu += time.process_time() - c0
        ps = people(dets)
        tracker.update([d.box for d in ps], t)
        found.append(ps)
    return found, cpu


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--regions", type=int, default=2, help="crops per frame at most")
    args = ap.parse_args()
    configure("warning")
    cap = cv2.VideoCapture(str(asset("media", "vtest.avi")))
    images = []
    while len(images) < args.frames:
        ok, im = cap.read()
        if not ok:
            break
        images.append(im)
    lib = ModelLibrary.from_paths({t: (str(p), s) for t, (p, s) in dev_models().items()})
    reference, _ = run(lib, images, "medium", 0)
    n_ref = sum(len(r) for r in reference)
    modes = ["nano", "nano+region", "small", "medium"]
    results: dict[str, list[tuple[int, float]]] = {m: [] for m in modes}
    for r in range(args.rounds):
        for mode in modes if r % 2 == 0 else reversed(modes):
            found, cpu = run(lib, images, mode, args.regions)
            tp = sum(
                match([d.box for d in ref], [], [(d.conf, d.box) for d in got]).tp for ref, got in zip(reference, found)
            )
            results[mode].append((tp, cpu))
    print(f"vtest.avi, {len(images)} frames; reference: fixed MEDIUM's {n_ref} people (conf >= 0.25)")
    print(f"{args.rounds} alternating rounds, at most {args.regions} region crop(s) per frame")
    print("| configuration | people found (of the reference) | CPU ms per frame [min-max] | found per CPU s |")
    print("|---|---|---|---|")
    for mode in modes:
        tps = [tp for tp, _ in results[mode]]
        ms = [cpu * 1e3 / len(images) for _, cpu in results[mode]]
        per_s = [tp / cpu for tp, cpu in results[mode]]
        print(
            f"| {mode} | {tps[0]} ({tps[0] / n_ref:.3f}) | {statistics.median(ms):.1f} [{min(ms):.1f}-{max(ms):.1f}] |"
            f" {statistics.median(per_s):.0f} |"
        )


if __name__ == "__main__":
    main()
