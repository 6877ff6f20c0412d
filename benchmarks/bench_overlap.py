"""Frames per second with recording on: sequential loop vs prefetch + background recorder, vs the floor.

    .venv/bin/python benchmarks/bench_overlap.py [--rounds 5] [--frames 24] [--threads 2,1]
                                                 [--image-hz 1000]

Drives ModelLibrary directly (one tier at a time, as a steady camera does):
- floor: ``session.run`` back to back on blobs preprocessed beforehand;
- sequential: ``infer`` then the recorder (``/rams/inference`` message and a
  JPEG image at --image-hz, default every frame) on the same thread, as the
  daemon's loop does today;
- overlap: rams_daemon.prefetch.Prefetcher (letterbox of frame n+1 on a
  worker while n runs) and the recorder behind a BackgroundSink.
Frames are the demo clip (768x576), decoded beforehand so decoding is not
measured. One library per intra-op thread count (per-session pools), modes
alternating round by round. Printed per tier: fps of each mode and the ratios
to the floor of the first thread count, median [min-max] over rounds.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import cv2

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from assets import asset, dev_models  # noqa: E402

from rams_daemon import ModelLibrary, Tier  # noqa: E402
from rams_daemon.config import ImagesConfig, InferenceConfig, RecordingConfig  # noqa: E402
from rams_daemon.logsetup import configure  # noqa: E402
from rams_daemon.prefetch import BackgroundSink, Prefetcher  # noqa: E402
from rams_daemon.recording.writer import Recorder  # noqa: E402
from rams_daemon.yolo import preprocess  # noqa: E402


class RecorderSink:
    """What the daemon records per step: the inference message and the image."""

    def __init__(self, recorder: Recorder):
        self.recorder = recorder

    def on_step(self, step, frame) -> None:
        self.recorder.inference(step, source="bench", capture_ns=frame.capture_ns)
        self.recorder.image(frame.image, capture_ns=frame.capture_ns, t=frame.t, detections=step.result.detections)

    def close(self) -> None:
        pass


def step_of(result, seq: int):
    return SimpleNamespace(
        frame_seq=seq,
        t=0.0,
        tier=result.tier,
        policy="bench",
        pressure=None,
        stalled=False,
        result=result,
        switch=None,
        vru=False,
        probe=False,
    )


def frame_of(image, seq: int):
    return SimpleNamespace(image=image, t=time.monotonic(), seq=seq, capture_ns=time.time_ns())


def run_floor(lib, tier, blobs) -> float:
    t0 = time.perf_counter()
    for b in blobs:
        lib.models[tier].run(b)
    return len(blobs) / (time.perf_counter() - t0)


def run_sequential(lib, tier, images, sink) -> float:
    t0 = time.perf_counter()
    for i, img in enumerate(images):
        frame = frame_of(img, i)
        sink.on_step(step_of(lib.infer(tier, img), i), frame)
    return len(images) / (time.perf_counter() - t0)


def run_overlap(lib, tier, images, sink) -> float:
    pf = Prefetcher(lib, newest=False, first_tier=tier)
    bg = BackgroundSink(sink)
    t0 = time.perf_counter()
    for frame in pf.frames(frame_of(img, i) for i, img in enumerate(images)):
        if frame is None:
            continue
        bg.on_step(step_of(pf.infer(tier, frame.image), frame.seq), frame)
    bg.close()  # drained: every record written before the clock stops
    fps = len(images) / (time.perf_counter() - t0)
    pf.close()
    assert pf.hits == len(images), (pf.hits, pf.misses)
    return fps


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--threads", default="2,1", help="intra-op thread counts to compare (comma-separated)")
    ap.add_argument("--image-hz", type=float, default=1000.0, help="JPEG image rate (1000: every frame)")
    args = ap.parse_args()
    configure("error")
    cap = cv2.VideoCapture(str(asset("media", "vtest.avi")))
    images = [cap.read()[1] for _ in range(args.frames)]
    threads = [int(x) for x in args.threads.split(",")]
    paths = {t: (str(p), s) for t, (p, s) in dev_models().items()}
    libs = {n: ModelLibrary.from_paths(paths, InferenceConfig(intra_op_threads=n)) for n in threads}
    blobs = {t: [preprocess(f, s)[0].copy() for f in images] for t, (_, s) in paths.items()}
    modes = [(n, m) for n in threads for m in ("floor", "sequential", "overlap")]
    fps = {(t, n, m): [] for t in Tier for n, m in modes}
    with tempfile.TemporaryDirectory() as tmp:
        rec = Recorder(RecordingConfig(dir=tmp, images=ImagesConfig(enabled=True, rate_hz=args.image_hz))).open()
        sink = RecorderSink(rec)
        for lib in libs.values():  # warm every path once
            for t in Tier:
                run_sequential(lib, t, images[:2], sink)
                run_overlap(lib, t, images[:2], sink)
        for r in range(args.rounds):
            for t in Tier:
                order = modes if r % 2 == 0 else modes[::-1]
                for n, m in order:
                    lib = libs[n]
                    if m == "floor":
                        v = run_floor(lib, t, blobs[t])
                    elif m == "sequential":
                        v = run_sequential(lib, t, images, sink)
                    else:
                        v = run_overlap(lib, t, images, sink)
                    fps[(t, n, m)].append(v)
        rec.close()
    fmt = lambda v, f: f"{format(statistics.median(v), f)} [{format(min(v), f)}-{format(max(v), f)}]"  # noqa: E731
    print(
        f"demo clip 768x576, {args.rounds} alternating rounds x {args.frames} frames, recording on "
        f"(inference messages + JPEG at {args.image_hz:g} Hz), per-session pools; median [min-max] over rounds"
    )
    base = threads[0]
    print(f"tier    intra  mode        fps                  fps / floor(intra={base}) same round")
    for t in Tier:
        for n, m in modes:
            ratio = [v / f for v, f in zip(fps[(t, n, m)], fps[(t, base, "floor")])]
            print(f"{t.name:<7} {n:<6} {m:<11} {fmt(fps[(t, n, m)], '.1f'):<20} {fmt(ratio, '.3f')}")


if __name__ == "__main__":
    main()
