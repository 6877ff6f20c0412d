"""Daemon frames/s with one live-view subscriber against none, in one run.

    .venv/bin/python benchmarks/bench_live.py [--frames N] [--rounds R] [--policy fixed-nano]

One in-process daemon on the demo clip (looped, no real-time pacing: every
frame is processed), recording on, live view on 127.0.0.1 at its default
image rate. Rounds alternate (ABBA) between no client and one Foxglove
WebSocket client in its own process (tests/foxglove_client.py, as the
Foxglove app would be on another machine) subscribed to every channel.
Prints each pair's ratio subscribed/none, the median and the spread.
Target: median ratio >= 0.98.
"""

from __future__ import annotations

import argparse
import json
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

TESTS = Path(__file__).resolve().parent.parent / "tests"
sys.path.insert(0, str(TESTS))
from assets import asset, dev_overrides  # noqa: E402

from rams_daemon import live  # noqa: E402
from rams_daemon.daemon import Daemon, RunOptions, effective_config  # noqa: E402
from rams_daemon.logsetup import configure  # noqa: E402
from rams_daemon.recording import schemas  # noqa: E402
from rams_daemon.systemd import Notifier  # noqa: E402


def round_fps(d: Daemon, frames: int) -> float:
    d.opts = replace(d.opts, max_frames=d.controller.frames + frames)
    start_frames, t0 = d.controller.frames, time.perf_counter()
    d.run()
    return (d.controller.frames - start_frames) / (time.perf_counter() - t0)


def subscribed_round(d: Daemon, sink: live.LiveSink, frames: int) -> tuple[float, dict]:
    client = subprocess.Popen([sys.executable, str(TESTS / "foxglove_client.py"),
                               f"ws://127.0.0.1:{sink.port}", "--seconds", "3600"],
                              stdout=subprocess.PIPE, text=True)
    end = time.monotonic() + 30
    while not all(sink.channels[t].has_sinks() for t in (schemas.INFERENCE, schemas.IMAGE)):
        if time.monotonic() > end or client.poll() is not None:
            raise SystemExit("the client did not subscribe")
        time.sleep(0.02)
    fps = round_fps(d, frames)
    client.send_signal(signal.SIGINT)
    out, _ = client.communicate(timeout=30)
    while sink.channels[schemas.INFERENCE].has_sinks():  # the server has seen it go
        time.sleep(0.02)
    return fps, json.loads(out)["counts"]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=60, help="frames per round")
    ap.add_argument("--rounds", type=int, default=6, help="rounds per condition")
    ap.add_argument("--policy", default="fixed-nano", help="fastest tier: the largest relative overhead")
    args = ap.parse_args()
    configure("error")
    with tempfile.TemporaryDirectory() as tmp:
        opts = RunOptions("/dev/null", dev_overrides(Path(tmp)) + [
            "source.realtime=false", "source.loop=true", 'calibration.mode="fixed"',
            "live.enabled=true", "live.port=0"], source=f"file:{asset('media', 'vtest.avi')}",
            policy=args.policy)
        d = Daemon(opts, effective_config(opts), Notifier(environ={}))
        d.start()
        try:
            (sink,) = [s for s in d.sinks if isinstance(s, live.LiveSink)]
            round_fps(d, args.frames)  # warm-up: caches, the first file
            print(f"demo clip 768x576 looped, policy {args.policy}, recording on, live view at "
                  f"{d.cfg.live.image_rate_hz:g} Hz images; {args.rounds} ABBA pairs of {args.frames} frames")
            print("pair  none_fps  subscribed_fps  ratio  client received")
            ratios = []
            for i in range(args.rounds):
                if i % 2 == 0:
                    none = round_fps(d, args.frames)
                    sub, counts = subscribed_round(d, sink, args.frames)
                else:
                    sub, counts = subscribed_round(d, sink, args.frames)
                    none = round_fps(d, args.frames)
                ratios.append(sub / none)
                got = ", ".join(f"{t.rsplit('/', 1)[-1]} {n}" for t, n in sorted(counts.items()))
                print(f"{i + 1:>4}  {none:8.2f}  {sub:14.2f}  {sub / none:5.3f}  {got}")
            q = statistics.quantiles(ratios, n=4) if len(ratios) > 1 else ratios * 3
            print(f"ratio subscribed/none: median {statistics.median(ratios):.3f}, "
                  f"IQR {q[0]:.3f}-{q[2]:.3f}, min {min(ratios):.3f}, max {max(ratios):.3f} (target >= 0.98)")
        finally:
            d.shutdown()


if __name__ == "__main__":
    main()
