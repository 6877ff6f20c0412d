"""End-to-end daemon frames/s per fixed tier next to bare ``session.run``, in one run.

    .venv/bin/python benchmarks/bench_daemon.py [--frames N] [--rounds N] [--overlap off|on|both] [--set KEY=VALUE]

The daemon runs in-process on the demo clip without real-time pacing (every
frame is processed), with recording on; bare is ``InferenceSession.run`` on the
same frames, preprocessed beforehand, same session options. Target ratio >= 0.98.
``--overlap both`` (default) runs the daemon sequential and with
``inference.overlap = true`` in each round, alternating; ``--set`` passes
config overrides to both (e.g. ``inference.intra_op_threads=1``).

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


def daemon_fps(tier: Tier, frames: int, tmp: Path, overrides: list[str]) -> tuple[float, float, Daemon]:
    """(frames/s, process CPU s per frame, the daemon) of one in-process run."""
    opts = RunOptions(
        "/dev/null",
        dev_overrides(tmp) + ["source.realtime=false", 'calibration.mode="fixed"'] + overrides,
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
    ap.add_argument("--overlap", choices=["off", "on", "both"], default="both")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a config override, repeatable")
    args = ap.parse_args()
    configure("error")
    modes = {"off": ["off"], "on": ["on"], "both": ["off", "on"]}[args.overlap]
    cap = cv2.VideoCapture(str(asset("media", "vtest.avi")))
    raw = [cap.read()[1] for _ in range(args.frames)]
    cores = len(os.sched_getaffinity(0))
    print(
        f"demo clip 768x576, {args.rounds} alternating rounds of {args.frames} frames per tier and mode, "
        f"recording on (zstd), {cores} cores, overrides {args.set or 'none'}; median [min-max] of per-round values"
    )
    print(
        "tier    overlap  daemon fps          bare fps            daemon/bare          CPU ms/frame daemon / bare"
        "               ceiling              daemon/ceiling"
    )
    print("(ceiling = bare wall / max(bare wall, daemon CPU / cores): the most the cores allow)")
    for tier in Tier:
        rows: dict[str, dict[str, list[float]]] = {
            m: {k: [] for k in ("fps", "bare", "ratio", "cpu", "bare_cpu", "ceiling", "of_ceiling")} for m in modes
        }
        for _ in range(args.rounds):
            for mode in modes:
                with tempfile.TemporaryDirectory() as tmp:
                    overrides = args.set + [f"inference.overlap={'true' if mode == 'on' else 'false'}"]
                    fps, cpu, d = daemon_fps(tier, args.frames, Path(tmp), overrides)
                    model = d.library.models[tier]
                    blobs = [preprocess(f, model.input_size)[0] for f in raw]
                    t0, c0 = time.perf_counter(), time.process_time()
                    for b in blobs:
                        model.run(b)
                    wall, bare_cpu = time.perf_counter() - t0, time.process_time() - c0
                bare = len(blobs) / wall
                bound = (1 / bare) / max(1 / bare, cpu / cores)
                row = rows[mode]
                row["fps"].append(fps)
                row["bare"].append(bare)
                row["ratio"].append(fps / bare)
                row["cpu"].append(cpu * 1e3)
                row["bare_cpu"].append(bare_cpu / len(blobs) * 1e3)
                row["ceiling"].append(bound)
                row["of_ceiling"].append(fps / bare / bound)
        for mode, row in rows.items():
            print(
                f"{tier.name:<7} {mode:<8} {spread(row['fps'], '.1f'):<19} {spread(row['bare'], '.1f'):<19} "
                f"{spread(row['ratio'], '.3f'):<20} {spread(row['cpu'], '.1f')} / {spread(row['bare_cpu'], '.1f')}  "
                f"{spread(row['ceiling'], '.3f'):<20} {spread(row['of_ceiling'], '.3f')}"
            )


if __name__ == "__main__":
    main()
