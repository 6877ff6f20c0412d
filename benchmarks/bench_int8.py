"""INT8 tiers next to their fp32 tiers: latency and VRU recall on the shared KITTI frames.

    .venv/bin/python benchmarks/bench_int8.py [--out-dir DIR] [--rounds 5] [--calib-frames N]

Quantises each dev model with ``rams models quantize``'s code (static QDQ,
per-channel, calibrated on the KITTI frames) into --out-dir (a temporary
directory by default: model files never go into the repository), then per
input size: median bare ``session.run`` ms of fp32 and int8 in alternating
rounds in one process (median [min-max] over rounds) and VRU recall
(person/cyclist, IoU >= 0.5, DontCare ignored, conf >= 0.25) over all 50
labelled frames. The calibration frames are the evaluation frames: recall is
a check that quantisation keeps what fp32 finds, not a held-out accuracy.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import cv2

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from assets import asset, dev_models  # noqa: E402

from rams_daemon import ModelLibrary, Tier  # noqa: E402
from rams_daemon.config import InferenceConfig  # noqa: E402
from rams_daemon.logsetup import configure  # noqa: E402
from rams_daemon.quantize import quantize  # noqa: E402
from rams_daemon.replay.kitti import read_object_labels  # noqa: E402
from rams_daemon.report.matching import match_vru  # noqa: E402
from rams_daemon.yolo import preprocess  # noqa: E402


def recall(lib: ModelLibrary, tier: Tier, frames: list, labels: list) -> tuple[int, int]:
    tp = n = 0
    for image, gt in zip(frames, labels):
        dets = [d.to_dict() for d in lib.infer(tier, image).detections]
        m = match_vru([g.to_dict() for g in gt], dets)
        tp, n = tp + m.tp, n + m.tp + m.fn
    return tp, n


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out-dir", type=Path, help="where the int8 models go (default: a temporary dir)")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--frames", type=int, default=5, help="frames per latency round")
    ap.add_argument("--calib-frames", type=int, default=50)
    ap.add_argument("--method", default="minmax")
    args = ap.parse_args()
    configure("error")
    image_dir = asset("data", "kitti_object", "training", "image_2")
    paths = sorted(image_dir.glob("*.png"))
    frames = [cv2.imread(str(p)) for p in paths]
    labels = [read_object_labels(image_dir.parent / "label_2" / f"{p.stem}.txt") for p in paths]
    with tempfile.TemporaryDirectory() as tmp:
        out_dir = args.out_dir or Path(tmp)
        rows = []
        for path, size in dev_models().values():
            q = out_dir / f"{Path(path).stem}-int8.onnx"
            t0 = time.perf_counter()
            if not q.exists():
                quantize(Path(path), image_dir, q, max_frames=args.calib_frames, method=args.method)
            q_s = time.perf_counter() - t0
            lib = ModelLibrary.from_paths(
                {Tier.NANO: (str(path), size), Tier.MEDIUM: (str(q), size)}, InferenceConfig()
            )
            blobs = [preprocess(f, size)[0].copy() for f in frames[: args.frames]]
            lat: dict[Tier, list[float]] = {Tier.NANO: [], Tier.MEDIUM: []}
            for r in range(args.rounds):
                for t in (Tier.NANO, Tier.MEDIUM) if r % 2 == 0 else (Tier.MEDIUM, Tier.NANO):
                    one = []
                    for b in blobs:
                        s = time.perf_counter()
                        lib.models[t].run(b)
                        one.append((time.perf_counter() - s) * 1e3)
                    lat[t].append(statistics.median(one))
            ratio = [i / f for f, i in zip(lat[Tier.NANO], lat[Tier.MEDIUM])]
            rec_f, rec_i = recall(lib, Tier.NANO, frames, labels), recall(lib, Tier.MEDIUM, frames, labels)
            rows.append(
                (
                    size,
                    lat[Tier.NANO],
                    lat[Tier.MEDIUM],
                    ratio,
                    rec_f,
                    rec_i,
                    q_s,
                    Path(path).stat().st_size,
                    q.stat().st_size,
                )
            )
    fmt = lambda v, f=".1f": f"{format(statistics.median(v), f)} [{format(min(v), f)}-{format(max(v), f)}]"  # noqa: E731
    print(
        f"{args.rounds} alternating rounds x {args.frames} KITTI frames; calibration: {args.calib_frames} "
        f"KITTI frames, {args.method}; median [min-max] over rounds"
    )
    print(
        "size  fp32 ms              int8 ms              int8/fp32          VRU recall fp32   int8     "
        "quantise s  MB fp32/int8"
    )
    for size, f, i, ratio, (tf, nf), (ti, ni), q_s, bf, bi in rows:
        print(
            f"{size:<5} {fmt(f):<20} {fmt(i):<20} {fmt(ratio, '.2f'):<18} {tf}/{nf} = {tf / nf:.3f}  "
            f"{ti}/{ni} = {ti / ni:.3f}  {q_s:8.1f}  {bf / 2**20:.1f}/{bi / 2**20:.1f}"
        )


if __name__ == "__main__":
    main()
