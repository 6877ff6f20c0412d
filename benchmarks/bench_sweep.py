"""Counterfactual sweep over a detection cache against full replay of the same configurations.

    .venv/bin/python benchmarks/bench_sweep.py [--frames N] [--replays K] [--grid KEY=V1,V2 ...]

Builds a detection cache of the shared KITTI frames once (every tier on every
frame, timed), runs K configurations as a full replay (models on every frame,
recording and report, as tools/replay.py + swas_report do) and the whole grid
(every policy x grid point x pressure) as a sweep over the cache. Prints
frames per second per configuration of both and their ratio (target >= 1000x).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from assets import asset, dev_overrides  # noqa: E402

from rams_daemon import load_config  # noqa: E402
from rams_daemon.config import POLICY_NAMES  # noqa: E402
from rams_daemon.fleet.cache import build_cache, load_cache  # noqa: E402
from rams_daemon.fleet.sweep import SweepMemo, parse_grid, points, row, run_point  # noqa: E402
from rams_daemon.logsetup import configure  # noqa: E402
from rams_daemon.models import ModelLibrary  # noqa: E402
from rams_daemon.replay import open_input, replay  # noqa: E402
from rams_daemon.report import build_report  # noqa: E402

PRESSURES = ["const:0.5", "profile:steps:0:0,2:0.9,4:0.1"]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=50, help="KITTI frames (the shared set has 50)")
    ap.add_argument("--replays", type=int, default=3, help="configurations run as a full replay")
    ap.add_argument("--grid", action="append", default=None)
    args = ap.parse_args()
    configure("error")
    kitti = asset("data", "kitti_object", "training")
    tmp = Path(tempfile.mkdtemp(prefix="bench-sweep-"))
    overrides = dev_overrides(tmp)
    cfg = load_config("/dev/null", overrides)
    library = ModelLibrary.from_config(cfg)
    cache_path = tmp / "cache.mcap"
    t0 = time.perf_counter()
    n = build_cache(open_input(kitti), library, cache_path, max_frames=args.frames)
    cache_s = time.perf_counter() - t0
    cache = load_cache(cache_path)
    grid = parse_grid(args.grid or ["policy.safety2.window_s=0.3,0.8,1.5", "policy.vru_conf=0.25,0.4"])
    pts = points(list(POLICY_NAMES), grid, PRESSURES)

    replay_fps = []
    for p in pts[:: max(1, len(pts) // args.replays)][: args.replays]:
        out = tmp / f"replay-{len(replay_fps)}.mcap"
        c = load_config("/dev/null", [*overrides, *p.params])
        t0 = time.perf_counter()
        replay(
            open_input(kitti),
            c,
            out=out,
            policy=p.policy,
            pressure=p.pressure,
            library=library,
            progress=False,
            max_frames=args.frames,
        )
        build_report([out])
        replay_fps.append(n / (time.perf_counter() - t0))
        out.unlink()

    memo = SweepMemo(0.05)
    t0 = time.perf_counter()
    per_point = []
    for p in pts:
        t1 = time.perf_counter()
        row(run_point(cache, p, overrides=overrides, memo=memo))
        per_point.append(n / (time.perf_counter() - t1))
    sweep_s = time.perf_counter() - t0
    sweep_fps = n * len(pts) / sweep_s  # configurations x frames per second

    rep = statistics.median(replay_fps)
    swp = statistics.median(per_point)
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} over the minute before")
    print(
        f"cache: {n} frames x {len(cache.tiers)} tiers in {cache_s:.1f} s "
        f"({n / cache_s:.1f} frames/s), {cache_path.stat().st_size / 1024:.0f} KiB"
    )
    print(
        f"grid: {len(POLICY_NAMES)} policies x {len(grid)} points x {len(PRESSURES)} pressures "
        f"= {len(pts)} configurations"
    )
    print(f"{'':28}{'frames/s per config':>22}{'configs x frames/s':>22}")
    print(f"{'full replay (' + str(len(replay_fps)) + ' configs)':28}{rep:22.1f}{rep:22.1f}")
    print(f"{'sweep over cache':28}{swp:22.0f}{sweep_fps:22.0f}")
    print(
        f"speed-up per configuration: {swp / rep:.0f}x (target >= 1000x); "
        f"whole grid of {len(pts)} in {sweep_s:.2f} s vs ~{len(pts) * n / rep:.0f} s by full replay"
    )


if __name__ == "__main__":
    main()
