"""Recording cost per frame at 30 frames/s with typical detections, bytes per hour, fsync cost.

    .venv/bin/python benchmarks/bench_recording.py [--seconds S] [--rounds N] [--dir DIR]

Alternates rounds with ``fsync_interval_s`` off (3600 s), at its 5 s default
and at 0 (every flusher tick), so the modes see the same machine noise, and
prints the per-frame cost of ``write()`` side by side with its spread over
rounds, plus how long each fsync took. fsync runs in the flusher thread, so
its cost shows up in write() only through lock and I/O contention. ``--dir``
picks the filesystem (default: a temporary directory).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from test_recording import header  # noqa: E402

from rams_daemon import Tier  # noqa: E402
from rams_daemon.config import RecordingConfig  # noqa: E402
from rams_daemon.controller import StepResult  # noqa: E402
from rams_daemon.logsetup import configure  # noqa: E402
from rams_daemon.models import InferenceResult, Latency  # noqa: E402
from rams_daemon.pressure import PressureSample  # noqa: E402
from rams_daemon.recording import Recorder  # noqa: E402
from rams_daemon.yolo import Detection  # noqa: E402

MODES = {"fsync off": 3600.0, "fsync 5 s": 5.0, "fsync 0 s": 0.0}


def one_round(seconds: float, fsync_interval_s: float, parent: str | None) -> dict:
    dets = [Detection("person" if i % 2 else "car", i % 3, 0.5 + i / 40, (10.0 * i, 20.0, 10.0 * i + 50, 180.0))
            for i in range(8)]
    with tempfile.TemporaryDirectory(dir=parent) as d:
        cfg = RecordingConfig(dir=d)
        if "fsync_interval_s" in RecordingConfig.__dataclass_fields__:
            cfg = RecordingConfig(dir=d, fsync_interval_s=fsync_interval_s)
        rec = Recorder(cfg, header=header).open()
        costs = []
        n = int(seconds * 30)
        start = time.monotonic()
        for i in range(1, n + 1):
            sample = PressureSample(i, time.monotonic(), 0.3, 0.4, 0.3, None, None, ("cpu", "mem"), "external")
            step = StepResult(i, time.monotonic(), Tier.SMALL, "safety2", sample, False,
                              InferenceResult(Tier.SMALL, dets, Latency(1.0, 40.0, 0.8), (1242, 375)), None, True)
            t0 = time.perf_counter()
            rec.inference(step, source="v4l2:///dev/video0", capture_ns=time.time_ns())
            if i % 3 == 0:
                rec.pressure(sample)  # 10 Hz monitor
            costs.append((time.perf_counter() - t0) * 1e6)
            time.sleep(max(0.0, start + i / 30 - time.monotonic()))
        elapsed = time.monotonic() - start
        final = rec.close()
        size = final.stat().st_size
    costs.sort()
    stats = rec.stats
    fsyncs = getattr(stats, "fsyncs", 0)
    return {"median": statistics.median(costs), "p99": costs[int(len(costs) * 0.99)],
            "mib_h": size / elapsed * 3600 / 2**20, "fsyncs": fsyncs,
            "fsync_ms": 1e3 * getattr(stats, "fsync_seconds", 0.0) / fsyncs if fsyncs else 0.0}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--dir", default=None)
    args = ap.parse_args()
    configure("warning")
    results: dict[str, list[dict]] = {m: [] for m in MODES}
    for _ in range(args.rounds):
        for mode, interval in MODES.items():
            results[mode].append(one_round(args.seconds, interval, args.dir))
    print(f"{args.rounds} rounds x {args.seconds:.0f} s per mode, 30 fps, 8 detections/frame, 10 Hz pressure, "
          f"zstd, flush 1 s; dir {args.dir or tempfile.gettempdir()}")
    print(f"{'mode':<10} {'median us/frame (min-max over rounds)':<40} {'p99 us':>8} {'MiB/h':>6} "
          f"{'fsyncs/round':>12} {'ms/fsync':>9}")
    base = statistics.median(r["median"] for r in results["fsync off"])
    for mode, rs in results.items():
        med = [r["median"] for r in rs]
        print(f"{mode:<10} {statistics.median(med):6.0f} ({min(med):.0f}-{max(med):.0f}) "
              f"= {statistics.median(med) / base:4.2f}x off{'':<14} {statistics.median(r['p99'] for r in rs):8.0f} "
              f"{statistics.median(r['mib_h'] for r in rs):6.1f} {statistics.median(r['fsyncs'] for r in rs):12.0f} "
              f"{statistics.median(r['fsync_ms'] for r in rs):9.2f}")


if __name__ == "__main__":
    main()
