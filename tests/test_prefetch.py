"""Prefetcher and BackgroundSink: same detections as the plain path, order kept, errors surface."""

import threading
import time
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from assets import asset

from rams_daemon import Tier
from rams_daemon.pipeline import BaseSink
from rams_daemon.prefetch import BackgroundSink, Prefetcher


def demo_frames(n):
    cap = cv2.VideoCapture(str(asset("media", "vtest.avi")))
    bus = cv2.imread(str(asset("media", "bus.jpg")))
    frames = [cap.read()[1] for _ in range(n)]
    frames[n // 2] = bus  # a geometry change in the middle
    return [SimpleNamespace(image=img, seq=i) for i, img in enumerate(frames)]


def boxes(result):
    return [(d.label, d.conf, d.box) for d in result.detections]


def test_prefetched_frames_detect_what_infer_detects_and_misses_fall_back(library):
    frames = demo_frames(8)
    tiers = [Tier.NANO] * 3 + [Tier.MEDIUM] * 3 + [Tier.SMALL, Tier.NANO]  # two switches
    pf = Prefetcher(library, newest=False, first_tier=Tier.NANO)
    got = []
    for frame, tier in zip(pf.frames(frames), tiers):
        got.append((frame.seq, boxes(pf.infer(tier, frame.image))))
    pf.close()
    want = [(f.seq, boxes(library.infer(t, f.image))) for f, t in zip(frames, tiers)]
    assert got == want
    # a switch is a miss (the worker prepared the previous tier), the others hit
    assert (pf.hits, pf.misses) == (5, 3)


def test_lossless_mode_hands_on_every_frame_in_order(library):
    frames = demo_frames(6)
    pf = Prefetcher(library, newest=False, first_tier=Tier.NANO)
    seen = []
    for frame in pf.frames(frames):
        time.sleep(0.02)  # a slow loop must not make the worker skip frames
        seen.append(frame.seq)
        pf.infer(Tier.NANO, frame.image)
    pf.close()
    assert seen == [f.seq for f in frames] and pf.superseded == 0


def test_newest_mode_replaces_an_untaken_frame(library):
    frames = demo_frames(6)
    release = threading.Event()

    def source():
        yield frames[0]
        release.wait(5)
        yield from frames[1:]

    pf = Prefetcher(library, newest=True, first_tier=Tier.NANO)
    it = pf.frames(source())
    first = next(f for f in it if f is not None)
    release.set()
    time.sleep(0.5)  # the loop is busy: frames 1-5 arrive meanwhile, only the newest stays
    pf.infer(Tier.NANO, first.image)
    rest = [f.seq for f in it if f is not None]
    pf.close()
    assert first.seq == 0 and rest[-1] == 5 and len(rest) < 5
    assert pf.superseded == 5 - len(rest)


def test_a_bad_frame_raises_in_infer_and_the_next_frame_works(library):
    good = demo_frames(2)
    bad = SimpleNamespace(image=np.zeros((0, 0, 3), np.uint8), seq=99)
    pf = Prefetcher(library, newest=False, first_tier=Tier.NANO)
    out = []
    for frame in pf.frames([good[0], bad, good[1]]):
        try:
            out.append((frame.seq, len(pf.infer(Tier.NANO, frame.image).detections) >= 0))
        except Exception as exc:
            out.append((frame.seq, type(exc).__name__))
    pf.close()
    assert out[0] == (0, True) and out[2] == (1, True)
    assert out[1][0] == 99 and out[1][1] not in (True, False)


def test_a_source_error_reaches_the_loop(library):
    def source():
        yield demo_frames(1)[0]
        raise OSError("camera unplugged")

    pf = Prefetcher(library, newest=False)
    with pytest.raises(OSError, match="unplugged"):
        for frame in pf.frames(source()):
            if frame is not None:
                pf.infer(pf.predicted, frame.image)
    pf.close()


class Recording:
    def __init__(self, slow_s=0.0, fail_on=None):
        self.calls, self.closed, self.slow_s, self.fail_on = [], False, slow_s, fail_on

    def on_step(self, step, frame):
        time.sleep(self.slow_s)
        if step == self.fail_on:
            raise ValueError("disk full")
        self.calls.append(("step", step, threading.current_thread().name))

    def on_switch(self, switch):
        self.calls.append(("switch", switch, threading.current_thread().name))

    def on_event(self, kind, detail):
        self.calls.append(("event", kind, threading.current_thread().name))

    def close(self):
        self.closed = True


def test_background_sink_keeps_order_drains_on_close_and_survives_an_error():
    inner = Recording(slow_s=0.005, fail_on=3)
    bg = BackgroundSink(inner, maxsize=2)  # smaller than the burst: put must block, not drop
    for i in range(8):
        bg.on_step(i, None)
        if i == 4:
            bg.on_switch("NANO->MEDIUM")
    bg.on_event("stall", {})
    bg.close()
    assert inner.closed and bg.errors == 1
    assert [c[1] for c in inner.calls] == [0, 1, 2, 4, "NANO->MEDIUM", 5, 6, 7, "stall"]
    assert {c[2] for c in inner.calls} == {"rams-sink-Recording"}


def test_background_sink_forwards_every_sink_call_and_flush_waits_for_them():
    """The daemon flushes the recorder's sink before it closes the file: nothing queued may be left."""
    seen = []

    class Inner(BaseSink):
        def on_step(self, step, frame):
            time.sleep(0.01)
            seen.append(("step", step))

        def on_pressure(self, sample):
            seen.append(("pressure", sample))

        def on_status(self, status):
            seen.append(("status", status["n"]))

    bg = BackgroundSink(Inner(), maxsize=16)
    for i in range(5):
        bg.on_step(i, None)
    bg.on_pressure("R=0.4")
    bg.on_status({"n": 1})
    bg.flush()
    assert seen == [("step", i) for i in range(5)] + [("pressure", "R=0.4"), ("status", 1)]
    bg.close()
    bg.close()  # the daemon's Sinks.close() after its own flush and close: a no-op
    assert bg.errors == 0
