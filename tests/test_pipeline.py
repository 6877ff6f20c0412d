"""The one frame loop and its sinks, with a scripted inference (no models needed)."""

import io
from dataclasses import replace

import numpy as np
import pytest

from rams_daemon.config import Config, ImagesConfig, RecordingConfig
from rams_daemon.models import InferenceResult, Latency
from rams_daemon.pipeline import (
    BaseSink,
    FrameClock,
    PipelineFrame,
    ProgressSink,
    RecorderSink,
    Sinks,
    build_controller,
    fixed_calibration,
    run_frames,
)
from rams_daemon.pressure import PressureMonitor, PressureSample
from rams_daemon.recording import Recorder, messages
from rams_daemon.tiers import Tier

CAL = fixed_calibration(0.3, 0.5)


class SteadyPressure:
    """A fresh sample at the clock's time, R chosen by the test."""

    def __init__(self, clock, r=0.1):
        self.clock, self.r, self.seq = clock, r, 0

    def latest(self):
        self.seq += 1
        t = self.clock()
        return PressureSample(self.seq, t, self.r, self.r, 0.0, None, None, ("cpu",), "test")


def infer(tier, image):
    if image is None:
        raise RuntimeError("broken frame")
    return InferenceResult(tier, [], Latency(1.0, 2.0, 0.5), (64, 48))


def frames(n, broken=()):
    for i in range(1, n + 1):
        image = None if i in broken else np.zeros((48, 64, 3), np.uint8)
        yield PipelineFrame(image, 0.1 * i, i, 10**18 + i * 10**8, source="test")


class Collect(BaseSink):
    def __init__(self):
        self.steps, self.switches, self.events, self.closed = [], [], [], False

    def on_step(self, step, frame):
        self.steps.append((step.frame_seq, step.tier))

    def on_switch(self, switch):
        self.switches.append((switch.from_tier, switch.to_tier, switch.reason))

    def on_event(self, kind, detail):
        self.events.append((kind, detail))

    def close(self):
        self.closed = True


class Raises(BaseSink):
    def on_step(self, step, frame):
        raise ValueError("sink bug")

    def on_switch(self, switch):
        raise ValueError("sink bug")


def controller(sinks, policy="threshold", r=0.1):
    clock = FrameClock()
    ctl = build_controller(
        Config(), CAL, infer, SteadyPressure(clock, r), clock, policy=policy, on_switch=sinks.on_switch
    )
    return ctl, clock


def test_a_failing_sink_or_frame_never_stops_the_loop_or_the_other_sinks():
    good = Collect()
    sinks = Sinks([Raises(), good])
    ctl, clock = controller(sinks, policy="fixed-nano")
    failed = []
    stats = run_frames(
        clock.follow(frames(5, broken={3})),
        ctl,
        sinks,
        on_frame_error=lambda frame, exc: failed.append((frame.seq, str(exc))),
    )
    assert good.steps == [(1, Tier.NANO), (2, Tier.NANO), (4, Tier.NANO), (5, Tier.NANO)]
    assert failed == [(3, "broken frame")]
    assert (stats.frames, stats.frame_errors, stats.sink_errors) == (4, 1, 4)
    assert good.switches == [(None, Tier.NANO, "start")] and sinks.errors == 1  # the switch reached both


def test_without_a_frame_error_handler_a_broken_frame_raises():
    sinks = Sinks()
    ctl, clock = controller(sinks)
    with pytest.raises(RuntimeError, match="broken frame"):
        run_frames(clock.follow(frames(3, broken={2})), ctl, sinks)


def test_max_frames_and_stop_take_no_frame_more_from_the_source():
    pulled = []

    def source():
        for frame in frames(10):
            pulled.append(frame.seq)
            yield frame

    sinks = Sinks([Collect()])
    ctl, _ = controller(sinks)
    stats = run_frames(source(), ctl, sinks, max_frames=3)
    assert pulled == [1, 2, 3] and stats.frames == 3 and stats.limit_reached
    pulled.clear()
    stats = run_frames(source(), ctl, sinks, should_stop=lambda: len(pulled) >= 2)
    assert pulled == [1, 2] and stats.frames == 2 and not stats.limit_reached


def test_the_controller_runs_on_the_frames_clock():
    sinks = Sinks()
    ctl, clock = controller(sinks, r=0.9)  # fresh samples at the frame time: never a stall
    seen = []
    sink = Collect()
    sink.on_step = lambda step, frame: seen.append((clock(), frame.t, step.stalled))
    run_frames(clock.follow(frames(3)), ctl, [sink])
    assert seen == [(pytest.approx(0.1 * i), pytest.approx(0.1 * i), False) for i in (1, 2, 3)]


class LaggingPressure:
    """A monitor whose newest sample is always ``age`` s old on the controller's clock (R 0.9: NANO)."""

    def __init__(self, clock, age):
        self.clock, self.age, self.seq = clock, age, 0

    def latest(self):
        self.seq += 1
        return PressureSample(self.seq, self.clock() - self.age, 0.9, 0.9, 0.0, None, None, ("cpu",), "test")


def lagging_run(age):
    """Ten frames at 10 fps through the controller built from the default config, the monitor lagging."""
    cfg = Config()
    assert (cfg.monitor.hz, cfg.monitor.stall_tolerance) == (10.0, 2.0)  # a stall: no sample for 2 / 10 s
    clock = FrameClock()
    ctl = build_controller(cfg, CAL, infer, LaggingPressure(clock, age), clock, policy="fixed-nano")
    seen = []
    sink = Collect()
    sink.on_step = lambda step, frame: seen.append((step.tier, step.stalled))
    run_frames(clock.follow(frames(10)), ctl, [sink])
    return seen


def test_the_configured_stall_rule_is_stall_tolerance_monitor_intervals():
    """build_controller's wiring: samples 0.15 s old are fresh enough (1.5 intervals), 0.25 s old are a
    stall on every frame (2.5 intervals), at monitor.hz 10 and stall_tolerance 2."""
    assert lagging_run(0.15) == [(Tier.NANO, False)] * 10
    assert lagging_run(0.25) == [(Tier.MEDIUM, True)] * 10


def test_sinks_fan_out_events_and_close_each():
    a, b = Collect(), Collect()
    sinks = Sinks([a, Raises(), b])
    sinks.on_event("reload", {"applied": ["policy"]})
    sinks.close()
    assert a.events == b.events == [("reload", {"applied": ["policy"]})] and a.closed and b.closed


def test_progress_shows_count_of_total():
    out = io.StringIO()
    sink = ProgressSink(3, enabled=True, file=out)
    sinks = Sinks([sink])
    ctl, clock = controller(sinks)
    run_frames(clock.follow(frames(3)), ctl, sinks)
    sinks.close()
    assert "3/3" in out.getvalue() and "tier" in out.getvalue()


def test_recorder_sink_writes_the_frame_layout_and_the_recorder_is_a_context_manager(tmp_path):
    import json

    from mcap.reader import make_reader

    cfg = RecordingConfig(dir=str(tmp_path), images=ImagesConfig(enabled=True, annotations=True, rate_hz=100.0))
    with Recorder(cfg, header=dict) as rec:
        sinks = Sinks([RecorderSink(rec, pressure_from_steps=True)])
        ctl, clock = controller(sinks)
        gt_frame = [replace(f, gt=[]) if f.seq == 2 else f for f in frames(3)]
        run_frames(clock.follow(gt_frame), ctl, sinks)
        sinks.on_event("recording-resumed", {"path": "x"})  # written: the file is open
        assert rec.active_path is not None
    assert rec.active_path is None  # closed on leaving the block
    (path,) = tmp_path.glob("*.mcap")
    got = {}
    with open(path, "rb") as fh:
        for _, ch, msg in make_reader(fh).iter_messages():
            got.setdefault(ch.topic, []).append(json.loads(msg.data))
    assert [m["seq"] for m in got[messages.INFERENCE]] == [1, 2, 3]
    assert len(got[messages.IMAGE]) == len(got[messages.ANNOTATIONS]) == 3
    assert [m["seq"] for m in got[messages.GROUND_TRUTH]] == [2]
    assert [m["seq"] for m in got[messages.PRESSURE]] == [1, 2, 3]
    assert [m["to"] for m in got[messages.TIER_SWITCH]] == ["SMALL", "MEDIUM"]  # R 0.1: MEDIUM after 3 samples
    assert [m["kind"] for m in got[messages.EVENTS]] == ["recording-resumed"]


def test_reconfigure_applies_recording_options_but_never_moves_the_directory(tmp_path):
    cfg = RecordingConfig(dir=str(tmp_path))
    rec = Recorder(cfg, header=dict)
    faster = replace(cfg, images=ImagesConfig(enabled=True, rate_hz=5.0))
    rec.reconfigure(faster)
    assert rec.cfg == faster
    with pytest.raises(ValueError, match="recording.dir cannot change"):
        rec.reconfigure(replace(cfg, dir=str(tmp_path / "elsewhere")))
    assert rec.cfg == faster


def test_pressure_monitor_is_a_context_manager():
    class Sampler:
        def sample(self):
            return PressureSample(1, 0.0, 0.2, 0.2, 0.0, None, None, ("cpu",), "test")

    with PressureMonitor(Sampler(), 50.0) as monitor:
        assert monitor._thread.is_alive()
    assert not monitor._thread.is_alive()
