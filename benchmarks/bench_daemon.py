"""End-to-end daemon frames/s per fixed tier next to bare ``session.run``, in one run.

    .venv/bin/python benchmarks/bench_daemon.py [--frames N]

The daemon runs in-process on the demo clip without real-time pacing (every
frame is processed), with recording on; bare is ``InferenceSession.run`` on the
same frames, preprocessed beforehand, same session options. Target ratio >= 0.98.

Also printed, from process CPU seconds (all threads): the CPU each daemon
frame costs next to a bare run's, and the ceiling they set. N cores give at
most N CPU seconds a second, so a daemon frame can take no less wall time
than its CPU / N; its fps over the bare fps can reach at most
bare wall / max(bare wall, daemon CPU / N). daemon/ceiling near 1 says the
loop wastes nothing and what is left is work (the video decode, letterbox,
decode of the output, recording) that has no idle core to run on.
"""

from __future__ import annotations

import argparse
import os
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


def daemon_fps(tier: Tier, frames: int, tmp: Path) -> tuple[float, float, Daemon]:
    """(frames/s, process CPU s per frame, the daemon) of one in-process run."""
    opts = RunOptions(
        "/dev/null",
        dev_overrides(tmp) + ["source.realtime=false", 'calibration.mode="fixed"'],
        source=f"file:{asset('media', 'vtest.avi')}",
        policy=f"fixed-{tier.key}",
        max_frames=frames,
    )
    d = Daemon(opts, effective_config(opts), Notifier(environ={}))
    d.start()
    t0, c0 = time.perf_counter(), time.process_time()
    d.run()
    elapsed, cpu = time.perf_counter() - t0, time.process_time() - c0
    d.shutdown()
    n = d.controller.frames
    return n / elapsed, cpu / n, d


def spread(values: list[float], fmt: str) -> str:
    return f"{format(statistics.median(values), fmt)} [{format(min(values), fmt)}-{format(max(values), fmt)}]"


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
    cores = len(os.sched_getaffinity(0))
    print(
        f"{cores} cores. tier, daemon fps, bare fps, daemon/bare; CPU ms per frame daemon and bare; "
        "ceiling = bare wall / max(bare wall, daemon CPU / cores); daemon/ceiling. median [min-max] of per-round values"
    )
    for tier in Tier:
        fps_d, fps_b, ratios, cpu_d, cpu_b, ceiling, of_ceiling = [], [], [], [], [], [], []
        for _ in range(args.rounds):
            with tempfile.TemporaryDirectory() as tmp:
                fps, cpu, d = daemon_fps(tier, args.frames, Path(tmp))
                model = d.library.models[tier]
                blobs = [preprocess(f, model.input_size)[0] for f in raw]
                t0, c0 = time.perf_counter(), time.process_time()
                for b in blobs:
                    model.run(b)
                wall, bare_cpu = time.perf_counter() - t0, time.process_time() - c0
            bare = len(blobs) / wall
            fps_d.append(fps)
            fps_b.append(bare)
            ratios.append(fps / bare)
            cpu_d.append(cpu * 1e3)
            cpu_b.append(bare_cpu / len(blobs) * 1e3)
            bound = (1 / bare) / max(1 / bare, cpu / cores)
            ceiling.append(bound)
            of_ceiling.append(fps / bare / bound)
        print(
            f"{tier.name:<7} {spread(fps_d, '.1f')}  {spread(fps_b, '.1f')}  {spread(ratios, '.3f')}  "
            f"CPU {spread(cpu_d, '.1f')} / {spread(cpu_b, '.1f')} ms  ceiling {spread(ceiling, '.3f')}  "
            f"daemon/ceiling {spread(of_ceiling, '.3f')}"
        )


if __name__ == "__main__":
    main()
