"""Daemon frames/s with one live-view subscriber against none, in one run.

    .venv/bin/python benchmarks/bench_live.py [--frames N] [--rounds R] [--policy fixed-nano]
                                              [--image-rate-hz HZ]

One in-process daemon on the demo clip (looped, no real-time pacing: every
frame is processed), recording on, live view on 127.0.0.1 at its default
image rate. Rounds alternate (ABBA) between no client and one Foxglove
WebSocket client in its own process (tests/foxglove_client.py, as the
Foxglove app would be on another machine) subscribed to every channel.
Prints each pair's ratio subscribed/none, the median and the spread, by
wall clock (frames/s) and by the daemon process's CPU time (frames per CPU
second, all its threads: ONNX Runtime's, the recorder's, the JPEG worker's,
the WebSocket server's), which a shared, loaded machine disturbs less. On a
loaded machine both still wander by more than the effect, so it also counts
the live view's own CPU time directly (its hooks and JPEG worker by thread CPU
clock, the server's tokio threads from /proc) as a share of the daemon's CPU
time: 1 - share is the frame rate ratio a CPU-bound daemon would see.
Target: median ratio >= 0.98.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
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


class LiveCpu:
    """CPU seconds spent by the live view itself, on whichever thread."""

    def __init__(self, sink: live.LiveSink):
        self.hooks_s = 0.0
        self._lock = threading.Lock()
        for name in ("on_step", "on_switch", "on_pressure", "on_event", "_send_image"):
            setattr(sink, name, self._timed(getattr(sink, name)))

    def _timed(self, fn):  # type: ignore[no-untyped-def]
        def timed(*args):  # type: ignore[no-untyped-def]
            c0 = time.thread_time()
            try:
                return fn(*args)
            finally:
                with self._lock:
                    self.hooks_s += time.thread_time() - c0

        return timed

    def seconds(self) -> float:
        server = 0
        for tid in os.listdir("/proc/self/task"):
            with open(f"/proc/self/task/{tid}/stat") as fh:
                stat = fh.read()
            if stat[stat.index("(") + 1 : stat.rindex(")")].startswith("tokio-rt"):
                fields = stat[stat.rindex(")") + 2 :].split()
                server += int(fields[11]) + int(fields[12])  # utime, stime
        return self.hooks_s + server / os.sysconf("SC_CLK_TCK")


def round_fps(d: Daemon, frames: int, cpu: LiveCpu) -> tuple[float, float, float, float]:
    """Frames per wall second, frames per CPU second of this process, the live view's share of
    that CPU time and its CPU ms per wall second, over one round."""
    d.opts = replace(d.opts, max_frames=d.controller.frames + frames)
    start_frames, t0, c0, l0 = d.controller.frames, time.perf_counter(), time.process_time(), cpu.seconds()
    d.run()
    n, used, wall = d.controller.frames - start_frames, time.process_time() - c0, time.perf_counter() - t0
    live_s = cpu.seconds() - l0
    return n / wall, n / used, live_s / used, 1000 * live_s / wall


def subscribed_round(
    d: Daemon, sink: live.LiveSink, frames: int, cpu: LiveCpu
) -> tuple[tuple[float, float, float, float], dict]:
    client = subprocess.Popen(
        [sys.executable, str(TESTS / "foxglove_client.py"), f"ws://127.0.0.1:{sink.port}", "--seconds", "3600"],
        stdout=subprocess.PIPE,
        text=True,
    )
    end = time.monotonic() + 30
    while not all(sink.channels[t].has_sinks() for t in (schemas.INFERENCE, schemas.IMAGE)):
        if time.monotonic() > end or client.poll() is not None:
            raise SystemExit("the client did not subscribe")
        time.sleep(0.02)
    fps = round_fps(d, frames, cpu)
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
    ap.add_argument("--image-rate-hz", type=float, default=None, help="live.image_rate_hz (default: its default)")
    args = ap.parse_args()
    configure("error")
    with tempfile.TemporaryDirectory() as tmp:
        opts = RunOptions(
            "/dev/null",
            dev_overrides(Path(tmp))
            + [
                "source.realtime=false",
                "source.loop=true",
                'calibration.mode="fixed"',
                "live.enabled=true",
                "live.port=0",
            ]
            + ([] if args.image_rate_hz is None else [f"live.image_rate_hz={args.image_rate_hz}"]),
            source=f"file:{asset('media', 'vtest.avi')}",
            policy=args.policy,
        )
        d = Daemon(opts, effective_config(opts), Notifier(environ={}))
        d.start()
        try:
            (sink,) = [s for s in d.sinks if isinstance(s, live.LiveSink)]
            cpu = LiveCpu(sink)
            round_fps(d, args.frames, cpu)  # warm-up: caches, the first file
            print(
                f"demo clip 768x576 looped, policy {args.policy}, recording on, live view at "
                f"{d.cfg.live.image_rate_hz:g} Hz images; {args.rounds} ABBA pairs of {args.frames} frames"
            )
            print(
                "pair  none_fps  subscribed_fps  ratio | none_cpu_fps  subscribed_cpu_fps  ratio | "
                "live CPU share none/subscribed, ms/s | client received"
            )
            ratios: dict[str, list[float]] = {"wall": [], "cpu": [], "1 - live CPU share": []}
            live_ms: list[float] = []
            for i in range(args.rounds):
                if i % 2 == 0:
                    none = round_fps(d, args.frames, cpu)
                    sub, counts = subscribed_round(d, sink, args.frames, cpu)
                else:
                    sub, counts = subscribed_round(d, sink, args.frames, cpu)
                    none = round_fps(d, args.frames, cpu)
                ratios["wall"].append(sub[0] / none[0])
                ratios["cpu"].append(sub[1] / none[1])
                ratios["1 - live CPU share"].append(1 - sub[2])
                live_ms.append(sub[3])
                got = ", ".join(f"{t.rsplit('/', 1)[-1]} {n}" for t, n in sorted(counts.items()))
                print(
                    f"{i + 1:>4}  {none[0]:8.2f}  {sub[0]:14.2f}  {sub[0] / none[0]:5.3f} | {none[1]:12.2f}  "
                    f"{sub[1]:18.2f}  {sub[1] / none[1]:5.3f} | {none[2]:.4f} / {sub[2]:.4f}, {sub[3]:4.1f} | {got}"
                )
            for kind, r in ratios.items():
                q = statistics.quantiles(r, n=4) if len(r) > 1 else r * 3
                print(
                    f"ratio subscribed/none, {kind}: median {statistics.median(r):.3f}, "
                    f"IQR {q[0]:.3f}-{q[2]:.3f}, min {min(r):.3f}, max {max(r):.3f} (target >= 0.98)"
                )
            ms = statistics.median(live_ms)
            print(
                f"live view with one subscriber: median {ms:.1f} CPU ms per second (min {min(live_ms):.1f}, "
                f"max {max(live_ms):.1f}): the ratio of a CPU-bound daemon owning one core is "
                f"{1 - ms / 1000:.3f}, four cores {1 - ms / 4000:.3f}"
            )
        finally:
            d.shutdown()


if __name__ == "__main__":
    main()
