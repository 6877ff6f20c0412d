"""Recording cost per frame and bytes per hour with real detections of the demo clip, fsync cost.

    .venv/bin/python benchmarks/bench_recording.py [--seconds S] [--rounds N] [--fps F]
                                                   [--tier NANO|SMALL|MEDIUM] [--frames N] [--dir DIR]

The detections are the real ones: the dev model of ``--tier`` run once over
the first ``--frames`` frames of ../shared/media/vtest.avi (a street at
10 frames/s), then recorded in that order, cycling, at ``--fps``; the bytes per
hour follow from what the detector finds, not from a fixed set of boxes.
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
from recording.test_writer import header  # noqa: E402

from assets import asset, dev_models  # noqa: E402

from rams_daemon import ModelLibrary, Tier  # noqa: E402
from rams_daemon.config import RecordingConfig  # noqa: E402
from rams_daemon.controller import StepResult  # noqa: E402
from rams_daemon.logsetup import configure  # noqa: E402
from rams_daemon.models import InferenceResult, Latency  # noqa: E402
from rams_daemon.pressure import PressureSample  # noqa: E402
from rams_daemon.recording import Recorder  # noqa: E402
from rams_daemon.yolo import Detection  # noqa: E402

MODES = {"fsync off": 3600.0, "fsync 5 s": 5.0, "fsync 0 s": 0.0}


def clip_detections(tier: Tier, frames: int) -> tuple[list[list[Detection]], tuple[int, int]]:
    """What ``tier`` detects in each of the clip's first ``frames`` frames, and the frame size."""
    import cv2

    path, size = dev_models()[tier]
    library = ModelLibrary.from_paths({tier: (str(path), size)})
    cap = cv2.VideoCapture(str(asset("media", "vtest.avi")))
    out: list[list[Detection]] = []
    geometry = (0, 0)
    while len(out) < frames:
        ok, image = cap.read()
        if not ok:
            break
        res = library.infer(tier, image)
        out.append(res.detections)
        geometry = res.frame_size
    cap.release()
    if not out:
        raise SystemExit("vtest.avi: no frames")
    return out, geometry


def one_round(
    seconds: float,
    fsync_interval_s: float,
    parent: str | None,
    clip: list[list[Detection]],
    geometry: tuple[int, int],
    tier: Tier,
    fps: float,
) -> dict:
    with tempfile.TemporaryDirectory(dir=parent) as d:
        cfg = RecordingConfig(dir=d)
        if "fsync_interval_s" in RecordingConfig.__dataclass_fields__:
            cfg = RecordingConfig(dir=d, fsync_interval_s=fsync_interval_s)
        rec = Recorder(cfg, header=header).open()
        costs = []
        n = int(seconds * fps)
        every = max(1, round(fps / 10))  # the 10 Hz monitor
        start = time.monotonic()
        for i in range(1, n + 1):
            dets = clip[(i - 1) % len(clip)]
            sample = PressureSample(i, time.monotonic(), 0.3, 0.4, 0.3, None, None, ("cpu", "mem"), "external")
            vru = any(det.label == "person" for det in dets)
            step = StepResult(
                i,
                time.monotonic(),
                tier,
                "safety2",
                sample,
                False,
                InferenceResult(tier, dets, Latency(1.0, 40.0, 0.8), geometry),
                None,
                vru,
            )
            t0 = time.perf_counter()
            rec.inference(step, source="file:vtest.avi", capture_ns=time.time_ns())
            if i % every == 0:
                rec.pressure(sample)
            costs.append((time.perf_counter() - t0) * 1e6)
            time.sleep(max(0.0, start + i / fps - time.monotonic()))
        elapsed = time.monotonic() - start
        final = rec.close()
        size = final.stat().st_size
    costs.sort()
    stats = rec.stats
    fsyncs = getattr(stats, "fsyncs", 0)
    return {
        "median": statistics.median(costs),
        "p99": costs[int(len(costs) * 0.99)],
        "mib_h": size / elapsed * 3600 / 2**20,
        "mb_h": size / elapsed * 3600 / 1e6,
        "fsyncs": fsyncs,
        "fsync_ms": 1e3 * getattr(stats, "fsync_seconds", 0.0) / fsyncs if fsyncs else 0.0,
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--dir", default=None)
    ap.add_argument("--fps", type=float, default=10.0, help="frames recorded per second (default 10, the clip's)")
    ap.add_argument("--tier", default="SMALL", choices=[t.name for t in Tier])
    ap.add_argument("--frames", type=int, default=300, help="clip frames to detect on (default 300 = 30 s)")
    args = ap.parse_args()
    configure("warning")
    tier = Tier[args.tier]
    clip, geometry = clip_detections(tier, args.frames)
    counts = [len(d) for d in clip]
    people = sum(det.label == "person" for d in clip for det in d)
    results: dict[str, list[dict]] = {m: [] for m in MODES}
    for _ in range(args.rounds):
        for mode, interval in MODES.items():
            results[mode].append(one_round(args.seconds, interval, args.dir, clip, geometry, tier, args.fps))
    print(
        f"{args.rounds} rounds x {args.seconds:.0f} s per mode, {args.fps:g} fps, real {tier.name} detections "
        f"of vtest.avi ({len(clip)} frames {geometry[0]}x{geometry[1]}: {statistics.mean(counts):.1f} "
        f"per frame, {min(counts)}-{max(counts)}, {people / max(1, sum(counts)):.0%} person), "
        f"10 Hz pressure, zstd, flush 1 s; dir {args.dir or tempfile.gettempdir()}"
    )
    print(
        f"{'mode':<10} {'median us/frame (min-max over rounds)':<40} {'p99 us':>8} {'MiB/h':>6} {'MB/h':>6} "
        f"{'fsyncs/round':>12} {'ms/fsync':>9}"
    )
    base = statistics.median(r["median"] for r in results["fsync off"])
    for mode, rs in results.items():
        med = [r["median"] for r in rs]
        print(
            f"{mode:<10} {statistics.median(med):6.0f} ({min(med):.0f}-{max(med):.0f}) "
            f"= {statistics.median(med) / base:4.2f}x off{'':<14} {statistics.median(r['p99'] for r in rs):8.0f} "
            f"{statistics.median(r['mib_h'] for r in rs):6.1f} {statistics.median(r['mb_h'] for r in rs):6.1f} "
            f"{statistics.median(r['fsyncs'] for r in rs):12.0f} "
            f"{statistics.median(r['fsync_ms'] for r in rs):9.2f}"
        )


if __name__ == "__main__":
    main()
