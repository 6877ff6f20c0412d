import statistics

import pytest

from rams_daemon import Tier, make_policy
from rams_daemon.policies import raw_tier, reference_area, vru_events
from rams_daemon.pressure import PressureSample
from rams_daemon.yolo import Detection

LO, HI = 0.3, 0.5


def sample(seq, r, t=None):
    return PressureSample(seq, seq * 0.1 if t is None else t, r, r, 0.0, None, None, ("cpu",), "system")


def feed(policy, values):
    return [policy.select_tier(sample(i + 1, r)) for i, r in enumerate(values)]


def person(conf=0.6, box=(0, 0, 10, 10)):
    return Detection("person", 0, conf, box)


@pytest.mark.parametrize(
    "r, tier",
    [
        (0.0, Tier.MEDIUM),
        (0.2999, Tier.MEDIUM),
        (0.3, Tier.SMALL),
        (0.4999, Tier.SMALL),
        (0.5, Tier.NANO),
        (1.0, Tier.NANO),
    ],
)
def test_raw_tier_boundaries(r, tier):
    assert raw_tier(r, LO, HI) == tier


def test_threshold_starts_small_and_needs_w_samples():
    p = make_policy("threshold", LO, HI, hysteresis=3)
    assert feed(p, [0.1, 0.1, 0.1, 0.1]) == [Tier.SMALL, Tier.SMALL, Tier.MEDIUM, Tier.MEDIUM]


def test_threshold_counter_resets_on_agreement():
    p = make_policy("threshold", LO, HI, hysteresis=3)
    out = feed(p, [0.1, 0.1, 0.4, 0.1, 0.1, 0.1])
    assert out == [Tier.SMALL] * 5 + [Tier.MEDIUM]


def test_threshold_commits_to_raw_tier_of_wth_sample():
    # Mismatches of different raw tiers still count; commit to the raw tier of the W-th.
    p = make_policy("threshold", LO, HI, hysteresis=3)
    assert feed(p, [0.1, 0.9, 0.9]) == [Tier.SMALL, Tier.SMALL, Tier.NANO]


def test_threshold_w1_is_immediate():
    p = make_policy("threshold", LO, HI, hysteresis=1)
    assert feed(p, [0.9, 0.1, 0.4]) == [Tier.NANO, Tier.MEDIUM, Tier.SMALL]


def test_hysteresis_counts_monitor_samples_not_frames():
    p = make_policy("threshold", LO, HI, hysteresis=3)
    s1, s2 = sample(1, 0.1), sample(2, 0.1)
    # Many frames see the same two samples: still only two counts.
    for s in (s1, s1, s1, s2, s2, s2, s2):
        assert p.select_tier(s) == Tier.SMALL
    assert p.counter == 2
    assert p.select_tier(sample(3, 0.1)) == Tier.MEDIUM


def test_predictive_ewma_initialisation_and_update():
    p = make_policy("predictive", LO, HI, alpha=0.35)
    p.select_tier(sample(1, 0.6))
    assert p.forecast == 0.6  # Rhat(0) = R(0)
    p.select_tier(sample(2, 0.0))
    assert p.forecast == pytest.approx(0.39)
    out = p.select_tier(sample(3, 0.0))
    assert p.forecast == pytest.approx(0.2535) and out == Tier.MEDIUM


def test_predictive_has_no_hysteresis():
    p = make_policy("predictive", LO, HI, alpha=1.0)
    assert feed(p, [0.9, 0.1, 0.4]) == [Tier.NANO, Tier.MEDIUM, Tier.SMALL]


def test_predictive_same_sample_does_not_update():
    p = make_policy("predictive", LO, HI)
    s = sample(1, 0.6)
    p.select_tier(s)
    p.select_tier(sample(2, 0.0))
    p.select_tier(sample(2, 0.0))
    assert p.forecast == pytest.approx(0.39)


def alpha_for(window, amin=0.10, amax=0.70, s0=0.30):
    sigma = statistics.stdev(window) if len(window) >= 2 else 0.0
    return amin + (amax - amin) * min(1.0, sigma / s0)


def test_adaptive_one_sample_alpha_min_and_rhat0():
    p = make_policy("adaptive", LO, HI)
    p.select_tier(sample(1, 0.8))
    assert p.last_alpha == pytest.approx(0.10) and p.forecast == 0.8


def test_adaptive_two_samples_n_minus_1_std():
    p = make_policy("adaptive", LO, HI)
    feed(p, [0.8, 0.2])
    a = alpha_for([0.8, 0.2])  # stdev = 0.4243 -> clipped to 1 -> 0.70
    assert p.last_alpha == pytest.approx(a) == pytest.approx(0.70)
    assert p.forecast == pytest.approx(0.7 * 0.2 + 0.3 * 0.8)


def test_adaptive_window_of_k_including_current():
    values = [0.1 * (i % 4) for i in range(20)]
    p = make_policy("adaptive", LO, HI, k=15)
    rhat = None
    for i, r in enumerate(values):
        p.select_tier(sample(i + 1, r))
        window = values[max(0, i - 14) : i + 1]
        a = alpha_for(window)
        rhat = r if rhat is None else a * r + (1 - a) * rhat
        assert p.last_alpha == pytest.approx(a)
        assert p.forecast == pytest.approx(rhat)
    assert len(p.window) == 15


def test_vru_event_labels_and_floor():
    dets = [
        Detection("person", 0, 0.25, (0, 0, 1, 1)),
        Detection("person", 0, 0.2499, (0, 0, 1, 1)),
        Detection("bicycle", 1, 0.9, (0, 0, 1, 1)),
        Detection("car", 2, 0.9, (0, 0, 1, 1)),
        Detection("cyclist", -1, 0.5, (0, 0, 1, 1)),
        Detection("motorbike", -1, 0.5, (0, 0, 1, 1)),
    ]
    assert [d.label for d in vru_events(dets)] == ["person", "bicycle", "cyclist", "motorbike"]
    assert len(vru_events(dets, 0.6)) == 1


def test_safety_window_edge_exactly_half_second():
    p = make_policy("safety", LO, HI, hysteresis=1, window_s=0.5)
    assert p.select_tier(sample(1, 0.9, t=0.0)) == Tier.NANO
    p.observe([person()], t=1.0)
    assert p.select_tier(sample(2, 0.9, t=1.2)) == Tier.SMALL
    assert p.select_tier(sample(3, 0.9, t=1.5)) == Tier.SMALL  # exactly 0.5 s: still locked
    assert p.select_tier(sample(4, 0.9, t=1.5001)) == Tier.NANO
    assert p.committed == Tier.NANO


def test_safety_override_never_feeds_base():
    p = make_policy("safety", LO, HI, hysteresis=3)
    p.observe([person()], t=0.0)
    out = [p.decide(sample(i, 0.9, t=0.1 * i)) for i in range(1, 4)]
    # base goes SMALL -> NANO after 3 samples; the output is at least SMALL while locked,
    # and the reason says the lock (not pressure) chose it only once it differs from the base
    assert [tier for tier, _ in out] == [Tier.SMALL] * 3 and p.committed == Tier.NANO
    assert [reason for _, reason in out] == ["pressure", "pressure", "vru-lock"]
    assert not hasattr(p, "reason")  # the reason travels with the decision, not as policy state


def test_safety_does_not_lower_medium():
    p = make_policy("safety", LO, HI, hysteresis=1)
    p.observe([person()], t=0.0)
    assert p.select_tier(sample(1, 0.0, t=0.1)) == Tier.MEDIUM


def test_safety_ignores_low_confidence():
    p = make_policy("safety", LO, HI, hysteresis=1)
    p.observe([person(conf=0.1)], t=0.0)
    assert p.select_tier(sample(1, 0.9, t=0.1)) == Tier.NANO


def test_safety2_area_is_in_frame_pixels_unless_a_reference_width_is_set():
    assert reference_area(100 * 200, (1242, 375), 0) == 20000  # the paper's A_d, frame pixels
    assert reference_area(100 * 200, None, 1242) == 20000
    # a 621 px wide copy of a KITTI frame: the same box is a quarter of the area, scaled back up
    assert reference_area(50 * 100, (621, 188), 1242) == pytest.approx(20000)


def test_safety2_near_vru_locks_medium_far_locks_small():
    p = make_policy("safety2", LO, HI, hysteresis=1, window_s=0.5, area_threshold=8000)
    side = 8000**0.5  # a square box of exactly A_theta frame pixels
    p.observe([person(box=(0, 0, side, side))], t=0.0, frame_size=(1242, 375))
    assert p.a_vru == pytest.approx(8000)
    assert p.select_tier(sample(1, 0.9, t=0.1)) == Tier.MEDIUM
    p.observe([person(box=(0, 0, 50, 150))], t=0.2, frame_size=(1242, 375))
    assert p.select_tier(sample(2, 0.9, t=0.3)) == Tier.SMALL


def test_safety2_holds_near_area_for_whole_window():
    p = make_policy("safety2", LO, HI, hysteresis=1)
    p.observe([person(box=(0, 0, 400, 400))], t=0.0, frame_size=(1242, 375))
    p.observe([], t=0.1)  # frame without VRU: area kept
    assert p.select_tier(sample(1, 0.9, t=0.4)) == Tier.MEDIUM
    assert p.select_tier(sample(2, 0.9, t=0.6)) == Tier.NANO


def test_safety2_uses_largest_box_of_the_frame():
    p = make_policy("safety2", LO, HI, hysteresis=1)
    p.observe(
        [
            person(box=(0, 0, 10, 10)),
            Detection("bicycle", 1, 0.5, (0, 0, 300, 300)),
            Detection("car", 2, 0.9, (0, 0, 1000, 370)),
        ],
        t=0.0,
        frame_size=(1242, 375),
    )
    assert p.a_vru == pytest.approx(90000)


def test_safety2_differs_from_safety_by_the_exact_tier_sequence():
    """Heavy pressure (base NANO); a near VRU, a far one, then none: safety locks SMALL throughout,
    safety2 locks MEDIUM while the most recent VRU frame was near, SMALL once it is far, both release."""
    script = [  # (t, detections of that step's inference)
        (0.0, [person(box=(0, 0, 200, 200))]),  # 40000 px: near (area_threshold 8000)
        (0.1, []),
        (0.2, [person(box=(0, 0, 20, 40))]),  # 800 px: far
        (0.3, []),
        (0.6, []),
        (0.8, []),  # 0.6 s after the last VRU: released
    ]

    def tiers(name):
        extra = {"area_threshold": 8000} if name == "safety2" else {}
        p = make_policy(name, LO, HI, hysteresis=1, window_s=0.5, **extra)
        out = []
        for i, (t, dets) in enumerate(script, 1):
            out.append(p.select_tier(sample(i, 0.9, t=t)).name[0])
            p.observe(dets, t=t, frame_size=(1242, 375))
        return "".join(out)

    assert tiers("safety") == "NSSSSN"
    assert tiers("safety2") == "NMMSSN"


@pytest.mark.parametrize(
    "name, tier", [("fixed-nano", Tier.NANO), ("fixed-small", Tier.SMALL), ("fixed-medium", Tier.MEDIUM)]
)
def test_fixed(name, tier):
    p = make_policy(name, LO, HI)
    assert feed(p, [0.0, 1.0, 0.5]) == [tier] * 3 and p.name == name


def test_unknown_policy():
    with pytest.raises(ValueError, match="unknown policy 'bogus'"):
        make_policy("bogus", LO, HI)
    with pytest.raises(ValueError, match="unknown policy"):
        make_policy("fixed-huge", LO, HI)


def test_float_pressure_is_a_new_sample_each_call():
    p = make_policy("threshold", LO, HI, hysteresis=2)
    assert [p.select_tier(0.9), p.select_tier(0.9)] == [Tier.SMALL, Tier.NANO]


def test_recent_detections_argument_is_observed():
    p = make_policy("safety", LO, HI, hysteresis=1)
    assert p.select_tier(sample(1, 0.9, t=0.0), [person()]) == Tier.SMALL
