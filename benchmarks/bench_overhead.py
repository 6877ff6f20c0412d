"""Where ModelLibrary.infer's time goes beyond the bare session.run floor, per tier.

    .venv/bin/python benchmarks/bench_overhead.py [--rounds 7] [--frames 10] [--source demo|kitti]

One process, the default inference options. Per round and tier: bare
``session.run`` on blobs preprocessed beforehand, then ``library.infer`` on
the same frames (a fixed frame geometry, as from a camera). Printed: the
floor and infer medians and their ratio (median [min-max] over rounds), and
the overhead split measured inside each infer call (so the noise of the run
itself does not enter): preprocess, postprocess and the rest (timing, result
objects), in microseconds, with its share of the floor. On a loaded machine
a wall-clock stage is often preempted (a time slice is 4-8 ms), so the CPU
microseconds of preprocess and postprocess alone (``time.thread_time``, the
same calls) are printed too: the overhead a quiet machine would see.
The issue's floor is one global ONNX Runtime pool that spins (created once
per process, so it runs in a child process each round, alternating with this
one): infer/global is infer over that floor, the target <= 1.02.
Last, the same frames through rams_daemon.prefetch.Prefetcher (letterbox of
frame n+1 on a worker thread while n runs): wall ms per frame as the loop
thread sees it (mean over the round: each frame's wait for its preprocessing
included), and its ratio to the floor.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import cv2

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from assets import asset, dev_models  # noqa: E402

from rams_daemon import ModelLibrary, Tier  # noqa: E402
from rams_daemon.config import InferenceConfig  # noqa: E402
from rams_daemon.logsetup import configure  # noqa: E402
from rams_daemon.prefetch import Prefetcher  # noqa: E402
from rams_daemon.yolo import postprocess, preprocess  # noqa: E402


def load_frames(source: str, n: int) -> list:
    if source == "demo":
        cap = cv2.VideoCapture(str(asset("media", "vtest.avi")))
        return [cap.read()[1] for _ in range(n)]
    frame = cv2.imread(str(asset("data", "kitti_object", "training", "image_2", "000010.png")))
    return [frame] * n


def global_floor(source: str, n: int) -> dict[str, float]:
    """Median bare session.run ms per tier with one spinning global pool (run in a child)."""
    frames = load_frames(source, n)
    lib = ModelLibrary.from_paths(
        {t: (str(p), s) for t, (p, s) in dev_models().items()}, InferenceConfig(thread_pool="global")
    )
    out = {}
    for t in Tier:
        blobs = [preprocess(f, lib.models[t].input_size)[0].copy() for f in frames]
        lib.models[t].run(blobs[0])
        bare = []
        for b in blobs:
            t0 = time.perf_counter()
            lib.models[t].run(b)
            bare.append((time.perf_counter() - t0) * 1e3)
        out[t.name] = statistics.median(bare)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument(
        "--source",
        choices=["demo", "kitti"],
        default="demo",
        help="demo clip 768x576 (default) or KITTI 000010 1242x375 (8-9 detections)",
    )
    ap.add_argument("--cv-threads", type=int, help="cv2.setNumThreads before anything runs")
    ap.add_argument("--child-global-floor", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    configure("error")
    if args.child_global_floor:
        print(json.dumps(global_floor(args.source, args.frames)))
        return
    if args.cv_threads is not None:
        cv2.setNumThreads(args.cv_threads)
    frames = load_frames(args.source, args.frames)
    lib = ModelLibrary.from_paths({t: (str(p), s) for t, (p, s) in dev_models().items()})
    blobs = {t: [preprocess(f, lib.models[t].input_size)[0].copy() for f in frames] for t in Tier}
    floor = {t: [] for t in Tier}
    gfloor: dict[Tier, list[float]] = {t: [] for t in Tier}  # the global-pool floor, from a child process
    full = {t: [] for t in Tier}
    ahead = {t: [] for t in Tier}  # per frame on the loop thread with the Prefetcher
    split = {t: {"pre": [], "post": [], "rest": []} for t in Tier}
    for t in Tier:
        lib.infer(t, frames[0])
    for _ in range(args.rounds):
        for t in Tier:
            bare = []
            for b in blobs[t]:
                t0 = time.perf_counter()
                lib.models[t].run(b)
                bare.append((time.perf_counter() - t0) * 1e3)
            inf = []
            for f in frames:
                t0 = time.perf_counter()
                lat = lib.infer(t, f).latency_ms
                wall = (time.perf_counter() - t0) * 1e3
                inf.append(wall)
                split[t]["pre"].append(lat.pre * 1e3)
                split[t]["post"].append(lat.post * 1e3)
                split[t]["rest"].append((wall - lat.total) * 1e3)
            pf = Prefetcher(lib, newest=False, first_tier=t)
            t0 = time.perf_counter()
            for fr in pf.frames(SimpleNamespace(image=f) for f in frames):
                if fr is not None:  # None: the worker has not finished the next frame yet
                    pf.infer(t, fr.image)
            ahead[t].append((time.perf_counter() - t0) * 1e3 / len(frames))
            pf.close()
            floor[t].append(statistics.median(bare))
            full[t].append(statistics.median(inf))
        child = [sys.executable, __file__, "--child-global-floor", "--source", args.source]
        child += ["--frames", str(args.frames)]
        got = json.loads(subprocess.run(child, capture_output=True, text=True, check=True).stdout.splitlines()[-1])
        for t in Tier:
            gfloor[t].append(got[t.name])
    cpu = {}
    for t in Tier:  # CPU time of the two stages alone, the calls infer makes
        m, cfg = lib.models[t], lib.inference
        out = m.run(blobs[t][0])
        pre_c, post_c = [], []
        for f in frames * 3:
            c0 = time.thread_time()
            lb = m.buffer.fill(f)
            c1 = time.thread_time()
            postprocess(
                out,
                lb,
                m.names,
                conf_threshold=cfg.conf_threshold,
                iou_threshold=cfg.iou_threshold,
                max_detections=cfg.max_detections,
            )
            c2 = time.thread_time()
            pre_c.append((c1 - c0) * 1e6)
            post_c.append((c2 - c1) * 1e6)
        cpu[t] = (statistics.median(pre_c), statistics.median(post_c))
    fmt = lambda v, f: f"{format(statistics.median(v), f)} [{format(min(v), f)}-{format(max(v), f)}]"  # noqa: E731
    print(
        f"source {args.source} ({frames[0].shape[1]}x{frames[0].shape[0]}), {args.rounds} alternating "
        f"rounds x {args.frames} frames, thread_pool={lib.inference.thread_pool}, OpenCV threads "
        f"{cv2.getNumThreads()}; median [min-max] over rounds"
    )
    print(
        "tier    floor ms             infer ms             infer/floor        global floor ms      infer/global       "
        "pre us  post us  rest us  overhead/floor  CPU us pre  post  prefetched ms/frame  prefetched/floor"
    )
    for t in Tier:
        ratio = [i / f for f, i in zip(floor[t], full[t])]
        gratio = [i / g for g, i in zip(gfloor[t], full[t])]
        pre, post, rest = (statistics.median(split[t][k]) for k in ("pre", "post", "rest"))
        share = (pre + post + rest) / 1e3 / statistics.median(floor[t])
        print(
            f"{t.name:<7} {fmt(floor[t], '.1f'):<20} {fmt(full[t], '.1f'):<20} {fmt(ratio, '.3f'):<18} "
            f"{fmt(gfloor[t], '.1f'):<20} {fmt(gratio, '.3f'):<18} "
            f"{pre:6.0f}  {post:7.0f}  {rest:7.0f}  {share:6.1%}          {cpu[t][0]:6.0f}  {cpu[t][1]:5.0f}  "
            f"{fmt(ahead[t], '.1f'):<20} {fmt([a / f for f, a in zip(floor[t], ahead[t])], '.3f')}"
        )


if __name__ == "__main__":
    main()
