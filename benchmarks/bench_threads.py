"""ONNX Runtime thread-pool modes side by side: latency alone and interleaved, CPU per frame.

    .venv/bin/python benchmarks/bench_threads.py [--rounds 5] [--frames 8] [--intra N]

Each mode (per-session pools spinning always, never, or only inside a run
(``session.force_spinning_stop``, the default), one global pool) runs in
its own process, because ORT's global pool is created once per process; the
modes alternate round by round so the machine's drift hits them all alike.
Per round and tier: median bare ``session.run`` ms on preprocessed KITTI
frames, alone (one tier back to back) and interleaved (NANO, MEDIUM, SMALL
switching every frame), and process CPU seconds per frame when the tier runs
paced at 10 fps (what spinning burns between and inside runs). Printed: the
median over rounds with the min-max spread.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import cv2

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from assets import asset, dev_models  # noqa: E402

from rams_daemon import ModelLibrary, Tier  # noqa: E402
from rams_daemon.config import InferenceConfig  # noqa: E402
from rams_daemon.logsetup import configure  # noqa: E402
from rams_daemon.yolo import preprocess  # noqa: E402

MODES = {  # name: (thread_pool, allow_spinning, spin_between_runs)
    "per-session, spins always": ("per-session", True, True),
    "per-session, never spins": ("per-session", False, False),
    "per-session, spins in runs": ("per-session", True, False),
    "global pool (spins)": ("global", True, True),
}


def child(mode: str, spinning: bool, between: bool, intra: int, frames: int) -> dict:
    configure("error")
    images = [
        cv2.imread(str(p)) for p in sorted(asset("data", "kitti_object", "training", "image_2").glob("*.png"))[:frames]
    ]
    lib = ModelLibrary.from_paths(
        {t: (str(p), s) for t, (p, s) in dev_models().items()},
        InferenceConfig(thread_pool=mode, allow_spinning=spinning, spin_between_runs=between, intra_op_threads=intra),
    )
    blobs = {t: [preprocess(f, lib.models[t].input_size)[0].copy() for f in images] for t in Tier}

    def run(t: Tier, i: int) -> float:
        t0 = time.perf_counter()
        lib.models[t].run(blobs[t][i % frames])
        return (time.perf_counter() - t0) * 1e3

    for t in Tier:
        for i in range(3):
            run(t, i)
    alone = {t.name: statistics.median([run(t, i) for i in range(frames)]) for t in Tier}
    order = [Tier.NANO, Tier.MEDIUM, Tier.SMALL]
    inter: dict[str, list[float]] = {t.name: [] for t in Tier}
    for i in range(frames * 3):
        t = order[i % 3]
        inter[t.name].append(run(t, i // 3))
    cpu = {}
    for t in Tier:  # paced at 10 fps: CPU seconds per frame, spinning between frames included
        c0, next_at = time.process_time(), time.perf_counter()
        for i in range(frames):
            run(t, i)
            next_at += 0.1
            time.sleep(max(0.0, next_at - time.perf_counter()))
        cpu[t.name] = (time.process_time() - c0) / frames
    return {"alone": alone, "inter": {k: statistics.median(v) for k, v in inter.items()}, "cpu": cpu}


def spread(values: list[float], fmt: str) -> str:
    return f"{format(statistics.median(values), fmt)} [{format(min(values), fmt)}-{format(max(values), fmt)}]"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--frames", type=int, default=8, help="frames per tier and measurement")
    ap.add_argument("--intra", type=int, default=0, help="intra-op threads (0 = ORT default, one per core)")
    ap.add_argument("--child", nargs=3, metavar=("MODE", "SPIN", "BETWEEN"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(args.child[0], args.child[1] == "1", args.child[2] == "1", args.intra, args.frames)))
        return
    results: dict[str, list[dict]] = {name: [] for name in MODES}
    for _ in range(args.rounds):
        for name, (mode, spin, between) in MODES.items():
            out = subprocess.run(
                [
                    sys.executable,
                    __file__,
                    "--child",
                    mode,
                    "1" if spin else "0",
                    "1" if between else "0",
                    "--intra",
                    str(args.intra),
                    "--frames",
                    str(args.frames),
                ],
                capture_output=True,
                text=True,
                check=True,
            ).stdout
            results[name].append(json.loads(out.strip().splitlines()[-1]))
    print(
        f"{args.rounds} alternating rounds, {args.frames} KITTI frames per tier and measurement, "
        f"intra_op_threads={args.intra or 'default'}; median [min-max] over rounds"
    )
    print(
        f"{'mode':<27} {'tier':<7} {'alone ms':>18} {'interleaved ms':>18} {'inter/alone':>18} "
        f"{'CPU s/frame @10fps':>20}"
    )
    for name, rounds in results.items():
        for t in Tier:
            a = [r["alone"][t.name] for r in rounds]
            i = [r["inter"][t.name] for r in rounds]
            ratio = [r["inter"][t.name] / r["alone"][t.name] for r in rounds]
            c = [r["cpu"][t.name] for r in rounds]
            print(
                f"{name:<27} {t.name:<7} {spread(a, '.1f'):>18} {spread(i, '.1f'):>18} "
                f"{spread(ratio, '.2f'):>18} {spread(c, '.3f'):>20}"
            )


if __name__ == "__main__":
    main()
