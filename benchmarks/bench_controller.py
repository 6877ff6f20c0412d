"""Controller cost per policy and the monitor thread's CPU use.

    .venv/bin/python benchmarks/bench_controller.py [--steps N] [--monitor-s S]

Per policy: median and p99 of one select_tier + observe (microseconds) over
a pressure trace that crosses both thresholds, with a VRU detection every
tenth step. Then the monitor thread alone at 10 Hz: this process's CPU time
over wall time, as a percentage of one core.
"""

from __future__ import annotations

import argparse
import random
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from rams_daemon.config import MonitorConfig, PolicyConfig  # noqa: E402
from rams_daemon.logsetup import configure  # noqa: E402
from rams_daemon.policies import policy_from_config  # noqa: E402
from rams_daemon.pressure import PressureMonitor, PressureSample, PressureSampler  # noqa: E402
from rams_daemon.yolo import Detection  # noqa: E402

POLICIES = ("threshold", "predictive", "adaptive", "safety", "safety2", "fixed-medium")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--monitor-s", type=float, default=10.0)
    args = ap.parse_args()
    configure("error")
    rng = random.Random(0)
    rs = [min(1, max(0, 0.2 + 0.15 * rng.gauss(0, 1))) for _ in range(args.steps)]
    person = [Detection("person", 0, 0.8, (100, 100, 180, 300)), Detection("car", 2, 0.7, (400, 150, 600, 250))]
    none: list[Detection] = []
    print(f"{args.steps} steps per policy; one select_tier + observe per step")
    print("policy        median_us   p99_us")
    for name in POLICIES:
        pol = policy_from_config(PolicyConfig(), 0.15, 0.30, name=name)
        costs = []
        for i, r in enumerate(rs):
            sample = PressureSample(i + 1, i * 0.1, r, r, 0.0, None, None, ("cpu",), "bench")
            dets = person if i % 10 == 0 else none
            t0 = time.perf_counter_ns()
            pol.select_tier(sample, now=i * 0.1, frame_size=(1242, 375))
            pol.observe(dets, t=i * 0.1, frame_size=(1242, 375))
            costs.append((time.perf_counter_ns() - t0) / 1000)
        costs.sort()
        print(f"{name:<12} {statistics.median(costs):9.2f}  {costs[int(0.99 * len(costs))]:8.2f}")
    sampler = PressureSampler(MonitorConfig())
    mon = PressureMonitor(sampler, 10.0)
    c0, w0 = time.process_time(), time.monotonic()
    mon.start()
    time.sleep(args.monitor_s)
    mon.stop()
    cpu, wall = time.process_time() - c0, time.monotonic() - w0
    n = mon.latest().seq if mon.latest() else 0
    print(
        f"monitor at 10 Hz: {n} samples in {wall:.1f} s, {100 * cpu / wall:.2f} % of one core "
        f"({1e3 * cpu / max(1, n):.2f} ms CPU per sample)"
    )


if __name__ == "__main__":
    main()
