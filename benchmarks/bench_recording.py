"""Recording cost per frame at 30 frames/s with typical detections, and bytes per hour.

    .venv/bin/python benchmarks/bench_recording.py [--seconds S]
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


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=20.0)
    args = ap.parse_args()
    configure("warning")
    dets = [Detection("person" if i % 2 else "car", i % 3, 0.5 + i / 40, (10.0 * i, 20.0, 10.0 * i + 50, 180.0))
            for i in range(8)]
    with tempfile.TemporaryDirectory() as d:
        rec = Recorder(RecordingConfig(dir=d), header=header).open()
        costs = []
        n = int(args.seconds * 30)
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
    print(f"frames={n} at 30 fps, 8 detections/frame, zstd, flush 1 s")
    print(f"per-frame recording cost: median {statistics.median(costs):.0f} us, "
          f"p99 {costs[int(len(costs) * 0.99)]:.0f} us  "
          f"(= {statistics.median(costs) / 33333:.2%} of a 30 fps frame budget)")
    print(f"bytes: {size} in {elapsed:.1f} s -> {size / elapsed * 3600 / 2**20:.1f} MiB/hour")


if __name__ == "__main__":
    main()
