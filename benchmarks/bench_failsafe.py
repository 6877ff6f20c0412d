"""Fail-safe frames of a healthy monitor on a loaded machine.

    .venv/bin/python benchmarks/bench_failsafe.py [--seconds 600] [--level heavy] [--fps 10]

The daemon runs in-process on the demo clip (looped, paced at ``--fps``) with
the monitor at its configured 10 Hz, while ``rams loadgen --level LEVEL``
runs beside it. Every frame's newest-sample age is noted, so the same run
prints the fail-safe frames at the default tolerance (2 intervals, the real
count) next to what the old one-interval rule would have counted. Target: 0
fail-safe frames at the default. A really stopped monitor is covered by
tests/test_controller.py (MEDIUM on the next frame).
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from assets import asset, dev_overrides  # noqa: E402

from rams_daemon.daemon import Daemon, RunOptions, effective_config  # noqa: E402
from rams_daemon.logsetup import configure  # noqa: E402
from rams_daemon.systemd import Notifier  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=600.0)
    ap.add_argument("--level", default="heavy", help="rams loadgen level (default heavy)")
    ap.add_argument("--fps", type=float, default=10.0)
    ap.add_argument("--policy", default="safety2")
    args = ap.parse_args()
    configure("error")
    with tempfile.TemporaryDirectory() as tmp:
        opts = RunOptions(
            "/dev/null",
            dev_overrides(Path(tmp))
            + [
                'calibration.mode="fixed"',
                "source.loop=true",
                "source.realtime=true",
                f"source.fps={args.fps}",
                "recording.enabled=false",
            ],
            source=f"file:{asset('media', 'vtest.avi')}",
            policy=args.policy,
            duration_s=args.seconds,
        )
        cfg = effective_config(opts)
        load = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "rams_daemon",
                "loadgen",
                "--level",
                args.level,
                "--duration",
                str(args.seconds + 30),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        try:
            time.sleep(2.0)  # let the load settle
            d = Daemon(opts, cfg, Notifier(environ={}))
            d.start()
            ages: list[float] = []
            judge = d.controller.is_stalled

            def noting(sample, now):
                ages.append(float("inf") if sample is None else now - sample.t)
                return judge(sample, now)

            d.controller.is_stalled = noting
            t0 = time.monotonic()
            d.run()
            elapsed = time.monotonic() - t0
            load_avg = os.getloadavg()
            d.shutdown()
        finally:
            load.send_signal(signal.SIGINT)  # the loadgen stops its workers on the way out
            load.communicate(timeout=60)
    ctl, period = d.controller, 1.0 / cfg.monitor.hz
    ages.sort()
    p99 = ages[int(0.99 * (len(ages) - 1))] if ages else float("nan")
    old = sum(a > period for a in ages)
    print(
        f"demo clip at {args.fps:g} fps, {elapsed:.0f} s, policy {args.policy}, monitor {cfg.monitor.hz:g} Hz, "
        f"rams loadgen --level {args.level} beside it (load average {load_avg[0]:.1f} / {os.cpu_count()} cores)"
    )
    print(f"frames {ctl.frames}; sample age P99 {p99 * 1000:.0f} ms, max {ages[-1] * 1000:.0f} ms")
    print("rule                         fail-safe frames")
    print(f"age > 1/hz (old default 1.0)  {old}")
    print(f"age > {cfg.monitor.stall_tolerance:g}/hz (default)        {ctl.stalls}")
    verdict = "PASS" if ctl.stalls == 0 else "FAIL"
    print(f"{verdict}: {ctl.stalls} fail-safe frames in {ctl.frames} (target 0)")
    return 0 if ctl.stalls == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
