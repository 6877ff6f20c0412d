"""Peak RSS with all tiers resident, and RSS growth during a long daemon run.

    .venv/bin/python benchmarks/bench_memory.py [--minutes 10] [--fit-after 5] [--csv PATH]
                                                [--no-malloc-pin]

The daemon runs in-process on the demo clip (looping, real-time 10 fps,
recording on, safety2), with the malloc settings of ``rams run`` unless
--no-malloc-pin (glibc's own mmap threshold). RSS is sampled every 10 s;
growth per hour is the least-squares slope over the samples after the first
--fit-after minutes (warm-up), printed with its intercept and residual spread.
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
    return fit(points)[0]


def fit(points: list[tuple[float, float]]) -> tuple[float, float, float]:
    """Least squares v = a + b t: (b in MiB/hour, a in MiB, residual standard deviation in MiB)."""
    n = len(points)
    if n < 3:
        return float("nan"), float("nan"), float("nan")
    mt = sum(t for t, _ in points) / n
    mv = sum(v for _, v in points) / n
    num = sum((t - mt) * (v - mv) for t, v in points)
    den = sum((t - mt) ** 2 for t, _ in points)
    b = num / den if den else float("nan")
    a = mv - b * mt
    res = (sum((v - a - b * t) ** 2 for t, v in points) / (n - 2)) ** 0.5
    return b * 3600, a, res


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--fit-after", type=float, default=1.0, metavar="MIN", help="warm-up left out of the fit")
    ap.add_argument("--csv", type=Path, help="write the RSS samples (seconds, MiB) here")
    ap.add_argument("--no-malloc-pin", action="store_true", help="glibc defaults (no pinned mmap threshold)")
    args = ap.parse_args()
    configure("error")
    if not args.no_malloc_pin:
        from rams_daemon.memory import pin_malloc_mmap_threshold

        pin_malloc_mmap_threshold()
    proc = psutil.Process()
    base = proc.memory_info().rss
    with tempfile.TemporaryDirectory() as tmp:
        opts = RunOptions(
            "/dev/null",
            dev_overrides(Path(tmp)) + ["source.loop=true"],
            source=f"file:{asset('media', 'vtest.avi')}",
            duration_s=args.minutes * 60,
        )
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
    warm = [p for p in samples if p[0] >= args.fit_after * 60.0] or samples
    slope, intercept, resid = fit(warm)
    if args.csv:
        args.csv.write_text("seconds,rss_mib\n" + "".join(f"{t:.1f},{v:.2f}\n" for t, v in samples))
    print(
        f"RSS before loading: {base / MIB:.0f} MiB; all three tiers resident and warm, source and "
        f"recorder open: {loaded / MIB:.0f} MiB"
    )
    print(
        f"daemon run: {args.minutes:g} min, {frames} frames; RSS {samples[0][1]:.0f} -> {samples[-1][1]:.0f} MiB, "
        f"peak {peak_mib:.0f} MiB; malloc pin {'off' if args.no_malloc_pin else 'on'}"
    )
    print(
        f"fit over t >= {args.fit_after:g} min ({len(warm)} samples): RSS = {intercept:.1f} MiB "
        f"{slope:+.2f} MiB/hour x t, residual sd {resid:.2f} MiB; mean {sum(v for _, v in warm) / len(warm):.1f} MiB"
    )


if __name__ == "__main__":
    main()
