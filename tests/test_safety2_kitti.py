"""safety2's MEDIUM lock on real KITTI frames.

The near/far split is the paper's: the detection box area in the frame's own
pixels against A_theta = 8000 px^2. Frame 000000 has a pedestrian at 8.4 m
(label box ~16,000 px^2); frame 000043's pedestrians are at 12-20 m (label
boxes <= 3,200 px^2); frame 000010 has no VRU at all.
"""

import cv2
import pytest

from assets import asset

from rams_daemon import Controller, Tier, make_policy
from rams_daemon.config import load_config
from rams_daemon.pressure import PressureSample
from rams_daemon.replay import open_input, replay
from rams_daemon.report import build_report

HEAVY = 0.9  # above theta_high: the pressure-driven tier is NANO
LO, HI = 0.15, 0.30


class ConstPressure:
    """A fresh sample at every frame (the replay's synthetic pressure does the same)."""

    def __init__(self, r):
        self.r, self.seq, self.t = r, 0, 0.0

    def at(self, t):
        self.seq, self.t = self.seq + 1, t

    def latest(self):
        return PressureSample(self.seq, self.t, self.r, self.r, 0.0, None, None, ("synthetic",), "test")


@pytest.fixture(scope="module")
def frames():
    folder = asset("data", "kitti_object", "training", "image_2")
    return {name: cv2.imread(str(folder / f"{name}.png")) for name in ("000000", "000043", "000010")}


def half(img):
    """A copy as a ~620 px wide camera would see it."""
    return cv2.resize(img, (img.shape[1] // 2, img.shape[0] // 2), interpolation=cv2.INTER_AREA)


def tiers_after(library, first, empty, **params):
    """Tiers at 10 Hz: ``first`` at t=0, then frames without VRU up to t=1.0."""
    pressure = ConstPressure(HEAVY)
    policy = make_policy("safety2", LO, HI, hysteresis=1, window_s=0.5, **params)
    ctl = Controller(library.infer, policy, pressure, stall_after_s=0.2, clock=lambda: pressure.t)
    out = []
    for i, img in enumerate([first] + [empty] * 10):
        t = round(i * 0.1, 6)
        pressure.at(t)
        out.append(ctl.step(img, t=t).tier)
    return out, policy


def test_near_pedestrian_locks_medium_for_the_window(library, frames):
    tiers, policy = tiers_after(library, frames["000000"], frames["000010"])
    assert tiers[1:6] == [Tier.MEDIUM] * 5  # t = 0.1 .. 0.5: within window_s of the VRU frame
    assert tiers[6:] == [Tier.NANO] * 5
    assert policy.a_vru >= 8000


def test_far_pedestrian_locks_small(library, frames):
    tiers, policy = tiers_after(library, frames["000043"], frames["000010"])
    assert tiers[1:6] == [Tier.SMALL] * 5 and tiers[6:] == [Tier.NANO] * 5
    assert 0 < policy.a_vru < 8000


def test_area_ref_width_carries_the_threshold_to_a_smaller_camera(library, frames):
    near, far, empty = (half(frames[k]) for k in ("000000", "000043", "000010"))
    ref = frames["000000"].shape[1]
    tiers, _ = tiers_after(library, near, empty, area_ref_width=ref)
    assert tiers[1:6] == [Tier.MEDIUM] * 5 and tiers[6:] == [Tier.NANO] * 5
    tiers, _ = tiers_after(library, far, empty, area_ref_width=ref)
    assert tiers[1:6] == [Tier.SMALL] * 5 and tiers[6:] == [Tier.NANO] * 5
    # without it the near pedestrian is a quarter of the area on the small frame: only SMALL
    tiers, _ = tiers_after(library, near, empty)
    assert tiers[1:6] == [Tier.SMALL] * 5


def test_check_config_explains_the_removed_s_ref(tmp_path):
    from rams_daemon.errors import ConfigError

    path = tmp_path / "old.toml"
    path.write_text("[policy.safety2]\ns_ref = 640\n")
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert "policy.safety2.s_ref: removed" in str(err.value) and "area_ref_width" in str(err.value)


def test_safety2_differs_from_safety_on_the_shared_kitti_frames_under_heavy_pressure(library, tmp_path):
    kitti = asset("data", "kitti_object", "training")
    cfg = load_config("/dev/null")
    outs = []
    for pol in ("safety", "safety2"):
        out = tmp_path / f"{pol}.mcap"
        replay(open_input(kitti), cfg, out=out, policy=pol, library=library, pressure="profile:heavy", progress=False)
        outs.append(out)
    summaries, _, _ = build_report(outs)
    by = {s["policy"]: s for s in summaries}
    safety, safety2 = by["safety"]["tier_share"], by["safety2"]["tier_share"]
    assert safety["MEDIUM"] == 0 and safety2["MEDIUM"] > 0  # only safety2's near lock reaches MEDIUM
    assert safety2 != safety
