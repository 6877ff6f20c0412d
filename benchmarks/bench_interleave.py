"""Three resident tiers interleaved vs alone, with the default options (target <= 1.05).

    .venv/bin/python benchmarks/bench_interleave.py [--rounds 16] [--set inference.KEY=VALUE ...]

Per round and tier: t, t, other, t on a preprocessed KITTI frame; the second
run of t is "alone", the fourth "interleaved" (right after another tier),
so each ratio compares two runs that saw the same machine a few ms apart.
Printed per tier: interleaved/alone, median [min-max] over rounds, and
whether the median is within 1.05. Timing is not asserted by the tests
(a shared machine makes it flaky); tests/test_thread_pool.py checks the
configuration this figure depends on (no spinning per-session pool).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

import cv2

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from assets import asset, dev_models  # noqa: E402

from rams_daemon import ModelLibrary, Tier  # noqa: E402
from rams_daemon.config import InferenceConfig  # noqa: E402
from rams_daemon.logsetup import configure  # noqa: E402
from rams_daemon.yolo import preprocess  # noqa: E402


def run_ms(lib: ModelLibrary, tier: Tier, blob) -> float:
    t0 = time.perf_counter()
    lib.models[tier].run(blob)
    return (time.perf_counter() - t0) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=16)
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="an InferenceConfig field, e.g. allow_spinning=true, thread_pool=global",
    )
    args = ap.parse_args()
    configure("error")
    cfg = InferenceConfig()
    for item in args.set:
        key, value = item.split("=", 1)
        key = key.removeprefix("inference.")
        cur = getattr(cfg, key)
        cfg = replace(cfg, **{key: (value.lower() == "true") if isinstance(cur, bool) else type(cur)(value)})
    lib = ModelLibrary.from_paths({t: (str(p), s) for t, (p, s) in dev_models().items()}, cfg)
    frame = cv2.imread(str(asset("data", "kitti_object", "training", "image_2", "000000.png")))
    blobs = {t: preprocess(frame, lib.models[t].input_size)[0].copy() for t in Tier}
    ratios: dict[Tier, list[float]] = {t: [] for t in Tier}
    for k in range(args.rounds):
        for t in Tier:
            other = [u for u in Tier if u != t][k % 2]
            run_ms(lib, t, blobs[t])
            alone = run_ms(lib, t, blobs[t])
            run_ms(lib, other, blobs[other])
            ratios[t].append(run_ms(lib, t, blobs[t]) / alone)
    print(
        f"{args.rounds} rounds, thread_pool={cfg.thread_pool}, intra_op_threads={cfg.intra_op_threads}, "
        f"allow_spinning={cfg.allow_spinning}; interleaved/alone, median [min-max] over rounds"
    )
    for t in Tier:
        r = ratios[t]
        med = statistics.median(r)
        print(f"{t.name:<7} {med:.3f} [{min(r):.3f}-{max(r):.3f}]  {'within' if med <= 1.05 else 'ABOVE'} 1.05")


if __name__ == "__main__":
    main()
