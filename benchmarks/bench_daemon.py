"""End-to-end daemon frames/s per fixed tier next to bare ``session.run``, in one run.

    .venv/bin/python benchmarks/bench_daemon.py [--frames N]

The daemon runs in-process on the demo clip without real-time pacing (every
frame is processed), with recording on; bare is ``InferenceSession.run`` on the
same frames, preprocessed beforehand, same session options. Target ratio >= 0.95.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import cv2

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from assets import asset, dev_overrides  # noqa: E402

from rams_daemon.daemon import Daemon, RunOptions, effective_config  # noqa: E402
from rams_daemon.logsetup import configure  # noqa: E402
from rams_daemon.systemd import Notifier  # noqa: E402
from rams_daemon.tiers import Tier  # noqa: E402
from rams_daemon.yolo import preprocess  # noqa: E402


def daemon_fps(tier: Tier, frames: int, tmp: Path) -> tuple[float, Daemon]:
    opts = RunOptions(
        "/dev/null",
        dev_overrides(tmp) + ["source.realtime=false", 'calibration.mode="fixed"'],
        source=f"file:{asset('media', 'vtest.avi')}",
        policy=f"fixed-{tier.key}",
        max_frames=frames,
    )
    d = Daemon(opts, effective_config(opts), Notifier(environ={}))
    d.start()
    t0 = time.perf_counter()
    d.run()
    elapsed = time.perf_counter() - t0
    d.shutdown()
    return d.controller.frames / elapsed, d


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    configure("error")
    cap = cv2.VideoCapture(str(asset("media", "vtest.avi")))
    raw = [cap.read()[1] for _ in range(args.frames)]
    print(
        f"demo clip 768x576, {args.rounds} alternating rounds of {args.frames} frames per tier, "
        "recording on (zstd); medians over rounds"
    )
    print("tier    daemon_fps  bare_fps  ratio (median of per-round ratios)")
    for tier in Tier:
        fps_d, fps_b, ratios = [], [], []
        for _ in range(args.rounds):
            with tempfile.TemporaryDirectory() as tmp:
                fps, d = daemon_fps(tier, args.frames, Path(tmp))
                model = d.library.models[tier]
                blobs = [preprocess(f, model.input_size)[0] for f in raw]
                t0 = time.perf_counter()
                for b in blobs:
                    model.run(b)
                bare = len(blobs) / (time.perf_counter() - t0)
            fps_d.append(fps)
            fps_b.append(bare)
            ratios.append(fps / bare)
        print(
            f"{tier.name:<7} {statistics.median(fps_d):10.2f}  {statistics.median(fps_b):8.2f}  "
            f"{statistics.median(ratios):5.2f}"
        )


if __name__ == "__main__":
    main()
