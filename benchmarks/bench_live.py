"""Daemon frames/s with one live-view subscriber against none, in one run; or the memory
and log lines of viewers that stop reading (``--stalled N``).

    .venv/bin/python benchmarks/bench_live.py [--frames N] [--rounds R] [--policy fixed-nano]
                                              [--image-rate-hz HZ]
    .venv/bin/python benchmarks/bench_live.py --stalled 40 [--seconds 30] [--image-rate-hz HZ]
                                              [--set live.max_clients=40 ...]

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
clock, the server's tokio threads and the relay's thread from /proc) as a share
of the daemon's CPU time: 1 - share is the frame rate ratio a CPU-bound daemon
would see.
Target: median ratio >= 0.98.

``--stalled N``: ``rams run`` in a subprocess (recording on, the clip looped in real
time, live images at 5 Hz unless ``--image-rate-hz``), then N viewers that subscribe
to the image, annotations and inference and never read (tests/foxglove_client.py's
``stall``; the ones past ``live.max_clients`` are refused). Prints the daemon's RSS
growth over ``--seconds`` against its RSS before they connected (after a viewer that
reads has watched for 8 s: the live path's one-time costs), the status' live
counts, and, once they have all reset their connections and the daemon has stopped,
its stderr lines: in all and not JSON.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import signal
import socket
import statistics
import struct
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import replace
from pathlib import Path

TESTS = Path(__file__).resolve().parent.parent / "tests"
sys.path.insert(0, str(TESTS))
from assets import RAMS, asset, dev_overrides, dev_sets  # noqa: E402
from foxglove_client import stall, watch  # noqa: E402

from rams_daemon import live  # noqa: E402
from rams_daemon.daemon import Daemon, RunOptions, effective_config  # noqa: E402
from rams_daemon.logsetup import configure  # noqa: E402
from rams_daemon.recording import messages  # noqa: E402
from rams_daemon.systemd import Notifier  # noqa: E402


class LiveCpu:
    """CPU seconds spent by the live view itself, on whichever thread: its hooks, the JPEG
    worker, the SDK's tokio threads and the relay's thread (live_relay.py)."""

    def __init__(self, sink: live.LiveSink):
        self.hooks_s = 0.0
        self.relay_tid = sink.relay._thread.native_id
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
            if stat[stat.index("(") + 1 : stat.rindex(")")].startswith("tokio-rt") or tid == str(self.relay_tid):
                fields = stat[stat.rindex(")") + 2 :].split()
                server += int(fields[11]) + int(fields[12])  # utime, stime
        return self.hooks_s + server / os.sysconf("SC_CLK_TCK")


def round_fps(d: Daemon, frames: int, cpu: LiveCpu) -> tuple[float, float, float, float]:
    """Frames per wall second, frames per CPU second of this process, the live view's share of
    that CPU time and its CPU ms per wall second, over one round."""
    d.opts = replace(d.opts, max_frames=frames)  # a limit on this run of the loop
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
    while not all(sink.channels[t].has_sinks() for t in (messages.INFERENCE, messages.IMAGE)):
        if time.monotonic() > end or client.poll() is not None:
            raise SystemExit("the client did not subscribe")
        time.sleep(0.02)
    fps = round_fps(d, frames, cpu)
    client.send_signal(signal.SIGINT)
    out, _ = client.communicate(timeout=30)
    while sink.channels[messages.INFERENCE].has_sinks():  # the server has seen it go
        time.sleep(0.02)
    return fps, json.loads(out)["counts"]


def rss_mib(pid: int) -> float:
    with open(f"/proc/{pid}/status") as fh:
        return int(fh.read().split("VmRSS:")[1].split()[0]) / 1024


def stalled(n: int, seconds: float, image_rate_hz: float | None, policy: str, sets: list[str]) -> None:
    """RSS and log lines of ``rams run`` with ``n`` viewers that never read."""
    with tempfile.TemporaryDirectory() as tmp:
        status = Path(tmp) / "run" / "status.json"
        more = ["live.enabled=true", "live.port=0", 'calibration.mode="fixed"', "source.loop=true"]
        more += ["daemon.status_interval_s=0.5", f"live.image_rate_hz={image_rate_hz or 5}", *sets]
        cmd = [*RAMS, "run", "--config", "/dev/null", "--source", f"file:{asset('media', 'vtest.avi')}"]
        cmd += ["--policy", policy]  # one tier: no other tier's first run (its arena) in the figures
        proc = subprocess.Popen(cmd + dev_sets(Path(tmp), *more), stderr=subprocess.PIPE, text=True)
        assert proc.stderr is not None
        port = 0
        for line in proc.stderr:
            if '"live view listening"' in line:
                port = json.loads(line)["port"]
                break
        lines: list[str] = []
        reader = threading.Thread(target=lambda: lines.extend(proc.stderr or ()), daemon=True)
        reader.start()

        def st() -> dict:
            try:
                return json.loads(status.read_text())
            except (OSError, ValueError):
                return {}

        while st().get("frames", 0) < 20:
            time.sleep(0.2)
        # a viewer that reads, for a while: the live path's one-time costs (JPEG encoder, the
        # server's and the relay's buffers) before the baseline
        asyncio.run(watch(f"ws://127.0.0.1:{port}", lambda s: False, 8.0, keep=False))
        time.sleep(2)
        base = rss_mib(proc.pid)
        held, refused = [], 0
        for _ in range(n):
            try:
                held.append(stall(f"ws://127.0.0.1:{port}", [messages.IMAGE, messages.ANNOTATIONS, messages.INFERENCE]))
            except ConnectionError:
                refused += 1
        print(f"{len(held)} viewers stalled, {refused} refused; daemon RSS {base:.1f} MiB before them")
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            time.sleep(min(5.0, seconds - (time.monotonic() - t0)))
            grown = rss_mib(proc.pid) - base
            each = grown / max(1, len(held))
            print(f"  {time.monotonic() - t0:5.1f} s: RSS +{grown:.1f} MiB ({each:.2f} per viewer)")
        print(f"status live: {st().get('live')}")
        for sock in held:  # a reset, as a viewer that crashed or lost its link leaves
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
            sock.close()
        time.sleep(5)
        proc.send_signal(signal.SIGTERM)
        proc.wait(60)
        reader.join(10)
        plain = [line for line in lines if line.strip() and not line.startswith("{")]
        print(f"stderr after the stall: {len(lines)} lines, {len(plain)} not JSON, {sum(map(len, lines))} bytes")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=60, help="frames per round")
    ap.add_argument("--rounds", type=int, default=6, help="rounds per condition")
    ap.add_argument("--policy", default="fixed-nano", help="fastest tier: the largest relative overhead")
    ap.add_argument("--image-rate-hz", type=float, default=None, help="live.image_rate_hz (default: its default)")
    ap.add_argument("--stalled", type=int, default=0, metavar="N", help="N viewers that never read: RSS, log")
    ap.add_argument("--seconds", type=float, default=30.0, help="--stalled: how long they stall")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="--stalled: a config override")
    args = ap.parse_args()
    if args.stalled:
        stalled(args.stalled, args.seconds, args.image_rate_hz, args.policy, args.set)
        return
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
