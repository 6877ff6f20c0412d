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
    ctl = Controller(library.infer, make_policy("threshold", 0.3, 0.5, hysteresis=2), pressure,
                     stall_after_s=0.1, clock=lambda: clock[0], on_switch=switches.append)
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
        (None, S, "start"), (S, M, "pressure"), (M, N, "pressure"), (N, M, "stall"),
        (M, N, "stall-recovered"), (N, S, "pressure")]
    assert switches[2].r == 0.9 and switches[3].r is None
    assert ctl.stalls == 2 and ctl.frames == 12 and ctl.switches == 5
    assert ctl.tier_counts == {S: 3, M: 5, N: 4}


def test_no_sample_yet_is_a_stall(library, kitti_frames):
    ctl = Controller(library.infer, make_policy("fixed-nano", 0.3, 0.5), ScriptedPressure(),
                     stall_after_s=0.1)
    step = ctl.step(kitti_frames[0])
    assert step.stalled and step.tier == Tier.MEDIUM


def test_vru_lock_from_real_detections(library):
    # KITTI 000000: a pedestrian of ~3800 px^2 at the 640 scale; with A_theta=3000 it is "near".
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
