import cv2
import pytest

from assets import asset

from rams_daemon import Controller, Tier, make_policy
from rams_daemon.pressure import PressureSample


class ScriptedPressure:
    """Stands in for the monitor thread: the test decides the newest sample."""

    def __init__(self):
        self.sample = None

    def set(self, seq, t, r):
        self.sample = PressureSample(seq, t, r, r, 0.0, None, None, ("cpu", "mem"), "scripted")

    def latest(self):
        return self.sample


@pytest.fixture(scope="module")
def kitti_frames():
    folder = asset("data", "kitti_object", "training", "image_2")
    return [cv2.imread(str(p)) for p in sorted(folder.glob("*.png"))[:12]]


def test_tier_sequence_switch_log_and_stall(library, kitti_frames):
    pressure = ScriptedPressure()
    clock = [0.0]
    switches = []
    ctl = Controller(
        library.infer,
        make_policy("threshold", 0.3, 0.5, hysteresis=2),
        pressure,
        stall_after_s=0.1,
        clock=lambda: clock[0],
        on_switch=switches.append,
    )
    script = [0.1, 0.1, 0.1, 0.9, 0.9, 0.9, None, None, 0.9, 0.4, 0.4, 0.4]
    tiers, stalled = [], []
    for i, (frame, r) in enumerate(zip(kitti_frames, script)):
        clock[0] = t = i * 0.1
        if r is not None:
            pressure.set(i + 1, t, r)  # fresh sample; None keeps the old one (it goes stale)
        step = ctl.step(frame, t=t)
        tiers.append(step.tier)
        stalled.append(step.stalled)
        assert step.result.tier == step.tier  # the model that ran is the tier chosen
    S, M, N = Tier.SMALL, Tier.MEDIUM, Tier.NANO
    assert tiers == [S, M, M, M, N, N, M, M, N, N, S, S]
    assert stalled == [False] * 6 + [True, True] + [False] * 4
    assert [(s.from_tier, s.to_tier, s.reason) for s in switches] == [
        (None, S, "start"),
        (S, M, "pressure"),
        (M, N, "pressure"),
        (N, M, "stall"),
        (M, N, "stall-recovered"),
        (N, S, "pressure"),
    ]
    assert switches[2].r == 0.9 and switches[3].r is None
    assert ctl.stalls == 2 and ctl.frames == 12 and ctl.switches == 5
    assert ctl.tier_counts == {S: 3, M: 5, N: 4}


def test_no_sample_yet_is_a_stall(library, kitti_frames):
    ctl = Controller(library.infer, make_policy("fixed-nano", 0.3, 0.5), ScriptedPressure(), stall_after_s=0.1)
    step = ctl.step(kitti_frames[0])
    assert step.stalled and step.tier == Tier.MEDIUM


def test_vru_lock_from_real_detections(library):
    # KITTI 000000: a pedestrian of ~14,400 frame px^2; with A_theta=3000 it is "near".
    frame = cv2.imread(str(asset("data", "kitti_object", "training", "image_2", "000000.png")))
    pressure = ScriptedPressure()
    clock = [0.0]
    policy = make_policy("safety2", 0.3, 0.5, hysteresis=1, area_threshold=3000)
    ctl = Controller(library.infer, policy, pressure, stall_after_s=1.0, clock=lambda: clock[0])
    pressure.set(1, 0.0, 0.9)
    first = ctl.step(frame, t=0.0)
    assert first.tier == Tier.NANO and first.vru
    clock[0] = 0.1
    pressure.set(2, 0.1, 0.9)
    second = ctl.step(frame, t=0.1)
    assert second.tier == Tier.MEDIUM and second.switch.reason == "vru-lock"
    assert policy.committed == Tier.NANO


def stall_after_s(cfg):
    return cfg.monitor.stall_tolerance / cfg.monitor.hz


def test_default_stall_is_a_missed_sample_not_a_late_frame(library, kitti_frames):
    """A healthy 10 Hz sample ages to ~one interval just before the next; only a missed one is a stall."""
    from rams_daemon.config import load_config

    cfg = load_config("/dev/null")
    pressure, clock = ScriptedPressure(), [0.0]
    ctl = Controller(
        library.infer,
        make_policy("fixed-nano", 0.3, 0.5),
        pressure,
        stall_after_s=stall_after_s(cfg),
        clock=lambda: clock[0],
    )
    pressure.set(1, 0.0, 0.9)
    period = 1.0 / cfg.monitor.hz
    got = []
    for age in (0.0, period + 0.005, 1.9 * period, 2.0 * period + 0.005):
        clock[0] = age
        step = ctl.step(kitti_frames[0], t=age)
        got.append((step.stalled, step.tier))
    assert got == [(False, Tier.NANO)] * 3 + [(True, Tier.MEDIUM)]


def test_really_stopped_monitor_gives_medium_on_the_next_frame(library, kitti_frames):
    import time

    from rams_daemon.config import load_config
    from rams_daemon.pressure import PressureMonitor, PressureSampler

    cfg = load_config("/dev/null", ['monitor.cpu_source="system"'])
    monitor = PressureMonitor(PressureSampler(cfg.monitor), cfg.monitor.hz).start()
    ctl = Controller(library.infer, make_policy("fixed-nano", 0.3, 0.5), monitor, stall_after_s=stall_after_s(cfg))
    try:
        while monitor.latest() is None:
            time.sleep(0.01)
    finally:
        monitor.stop()
    assert not monitor._thread.is_alive()  # really stopped: no sample will ever come again
    last = monitor.latest()
    while time.monotonic() - last.t <= stall_after_s(cfg):
        time.sleep(0.01)
    step = ctl.step(kitti_frames[0])
    assert step.stalled and step.tier == Tier.MEDIUM and step.switch.reason == "start"
    assert ctl.step(kitti_frames[0]).tier == Tier.MEDIUM  # and stays there while it is stopped


def test_select_returns_a_frozen_decision_with_its_reason(library):
    import dataclasses

    from rams_daemon.controller import Decision

    pressure = ScriptedPressure()
    policy = make_policy("safety", 0.3, 0.5, hysteresis=1)
    ctl = Controller(library.infer, policy, pressure, stall_after_s=0.1, clock=lambda: 1.0)
    stalled = ctl.select(1.0, 1.0, None)  # no sample yet
    assert stalled == Decision(Tier.MEDIUM, None, True, "stall", False)
    pressure.set(1, 1.0, 0.9)
    policy.observe([person_at_the_kerb()], t=1.0)
    locked = ctl.select(1.0, 1.0, (1242, 375))
    assert (locked.tier, locked.stalled, locked.reason, locked.probe) == (Tier.SMALL, False, "vru-lock", False)
    assert locked.sample is pressure.sample
    with pytest.raises(dataclasses.FrozenInstanceError):
        locked.tier = Tier.NANO  # type: ignore[misc]


def person_at_the_kerb():
    from rams_daemon.yolo import Detection

    return Detection("person", 0, 0.9, (100.0, 80.0, 180.0, 300.0))
