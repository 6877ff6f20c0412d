"""Warm tiers side by side in one run: alone vs interleaved, first-after-switch, overhead.

    .venv/bin/python benchmarks/bench_tiers.py [--frames N] [--spinning]

Prints, per tier: median ms alone, median ms interleaved (switching every 3
frames) and their ratio (target <= 1.05), first inference after a switch over
the tier's median (target <= 1.2), and library.infer over bare session.run on
the same preprocessed tensors (the pre/post share).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from functools import partial
from pathlib import Path

import cv2

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from assets import asset, dev_models  # noqa: E402

from rams_daemon import ModelLibrary, Tier  # noqa: E402
from rams_daemon.config import InferenceConfig  # noqa: E402
from rams_daemon.logsetup import configure  # noqa: E402
from rams_daemon.yolo import preprocess  # noqa: E402


def ms(f):
    t0 = time.perf_counter()
    f()
    return (time.perf_counter() - t0) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--spinning", action="store_true", help="allow_spinning=1 (the ORT default)")
    args = ap.parse_args()
    configure("warning")
    frames = [
        cv2.imread(str(p)) for p in sorted(asset("data", "kitti_object", "training", "image_2").glob("*.png"))[:10]
    ]
    t0 = time.perf_counter()
    lib = ModelLibrary.from_paths(
        {t: (str(p), s) for t, (p, s) in dev_models().items()}, InferenceConfig(allow_spinning=args.spinning)
    )
    load_ms = (time.perf_counter() - t0) * 1e3
    n = args.frames
    for t in Tier:  # settle caches and clocks before anything is timed
        for i in range(5):
            lib.infer(t, frames[i])
    alone = {t: [ms(partial(lib.infer, t, frames[i % 10])) for i in range(n)] for t in Tier}
    inter = {t: [] for t in Tier}
    first = {t: [] for t in Tier}
    order = [Tier.NANO, Tier.MEDIUM, Tier.SMALL]
    for k in range(n):
        t = order[k % 3]
        for j in range(3):
            v = ms(partial(lib.infer, t, frames[(k + j) % 10]))
            (first[t] if j == 0 else inter[t]).append(v)
    bare = {}
    for t in Tier:  # alternate bare session.run and library.infer on the same frames
        blobs = [preprocess(frames[i % 10], lib.models[t].input_size)[0] for i in range(n)]
        b, full, shares = [], [], []
        for i in range(n):
            b.append(ms(partial(lib.models[t].run, blobs[i])))
            t0 = time.perf_counter()
            lat = lib.infer(t, frames[i % 10]).latency_ms
            full.append((time.perf_counter() - t0) * 1e3)
            shares.append((lat.pre + lat.post) / lat.total)
        bare[t] = (statistics.median(full) / statistics.median(b), statistics.median(shares))
    print(f"spinning={'on' if args.spinning else 'off'}  frames/tier={n}  load+warm all tiers: {load_ms:.0f} ms")
    print("tier    alone_ms  interleaved_ms  ratio   first_after_switch/median  infer/bare  pre+post share")
    for t in Tier:
        a, i = statistics.median(alone[t]), statistics.median(inter[t])
        f = statistics.median(first[t])
        ratio, share = bare[t]
        print(f"{t.name:<7} {a:8.1f}  {i:14.1f}  {i / a:5.2f}   {f / a:25.2f}  {ratio:10.2f}  {share:6.1%}")


if __name__ == "__main__":
    main()
