"""Peak RSS with all tiers resident, and RSS growth during a long daemon run.

    .venv/bin/python benchmarks/bench_memory.py [--minutes 10]

The daemon runs in-process on the demo clip (looping, real-time 10 fps,
recording on, safety2). RSS is sampled every 10 s; growth per hour is the
least-squares slope over the samples after the first minute (warm-up).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import threading
import time
from pathlib import Path

import psutil

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from assets import asset, dev_overrides  # noqa: E402

from rams_daemon.daemon import Daemon, RunOptions, effective_config  # noqa: E402
from rams_daemon.logsetup import configure  # noqa: E402
from rams_daemon.systemd import Notifier  # noqa: E402

MIB = 2**20


def slope_per_hour(points: list[tuple[float, float]]) -> float:
    n = len(points)
    if n < 2:
        return float("nan")
    mt = sum(t for t, _ in points) / n
    mv = sum(v for _, v in points) / n
    num = sum((t - mt) * (v - mv) for t, v in points)
    den = sum((t - mt) ** 2 for t, _ in points)
    return num / den * 3600 if den else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--minutes", type=float, default=10.0)
    args = ap.parse_args()
    configure("error")
    proc = psutil.Process()
    base = proc.memory_info().rss
    with tempfile.TemporaryDirectory() as tmp:
        opts = RunOptions("/dev/null", dev_overrides(Path(tmp)) + ["source.loop=true"],
                          source=f"file:{asset('media', 'vtest.avi')}", duration_s=args.minutes * 60)
        d = Daemon(opts, effective_config(opts), Notifier(environ={}))
        d.start()
        loaded = proc.memory_info().rss
        samples: list[tuple[float, float]] = []
        t0 = time.monotonic()
        runner = threading.Thread(target=d.run)
        runner.start()
        while runner.is_alive():
            samples.append((time.monotonic() - t0, proc.memory_info().rss / MIB))
            runner.join(10.0)
        d.shutdown()
        frames = d.controller.frames
    import resource

    peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    warm = [p for p in samples if p[0] >= 60.0] or samples
    print(f"RSS before loading: {base / MIB:.0f} MiB; all three tiers resident and warm, source and "
          f"recorder open: {loaded / MIB:.0f} MiB")
    print(f"daemon run: {args.minutes:g} min, {frames} frames; RSS {samples[0][1]:.0f} -> {samples[-1][1]:.0f} MiB, "
          f"peak {peak_mib:.0f} MiB; growth after warm-up {slope_per_hour(warm):+.1f} MiB/hour "
          f"({len(warm)} samples)")


if __name__ == "__main__":
    main()
