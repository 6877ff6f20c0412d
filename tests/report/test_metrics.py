import math

import pytest

from rams_daemon.recording.messages import time_of
from rams_daemon.report import swas, swas_normalised, wilson
from rams_daemon.report.matching import iou, match, match_vru
from rams_daemon.report.metrics import APAccumulator, Histogram, Moments, weighted
from rams_daemon.report.runs import RunStats


def test_swas_hand_computed():
    a = [0.372, 0.503, 0.448]
    v = [True, False, True]
    # (0.372*3 + 0.503*1 + 0.448*3) / (3 * 3)
    assert swas(a, v, beta=2) == pytest.approx((1.116 + 0.503 + 1.344) / 9)
    assert swas_normalised(a, v, beta=2) == pytest.approx((1.116 + 0.503 + 1.344) / 7)


def test_swas_beta_zero_is_mean_proxy():
    a = [0.372, 0.503, 0.448, 0.448]
    v = [True, False, True, False]
    assert swas(a, v, beta=0) == pytest.approx(sum(a) / 4)
    assert swas_normalised(a, v, beta=0) == pytest.approx(sum(a) / 4)


def test_swas_can_fall_below_a_min_but_normalised_cannot():
    a = [0.372] * 4
    v = [False] * 4
    assert swas(a, v) == pytest.approx(0.124)
    assert swas(a, v) < 0.372
    assert swas_normalised(a, v) == pytest.approx(0.372)


def test_wilson_known_values():
    lo, hi = wilson(14, 30)
    assert (round(lo, 3), round(hi, 3)) == (0.302, 0.639)
    assert wilson(0, 10)[0] == 0.0 and wilson(10, 10)[1] == pytest.approx(1.0)
    assert all(math.isnan(x) for x in wilson(0, 0))


def test_wilson_interval_holds_the_proportion():
    """Before: wilson(10, 10) ended at 0.9999999999999999, and the recall plot's error bar was negative."""
    for n in range(1, 60):
        for k in range(n + 1):
            lo, hi = wilson(k, n)
            assert 0.0 <= lo <= k / n <= hi <= 1.0, (k, n, lo, hi)


def test_iou():
    assert iou((0, 0, 10, 10), (0, 0, 10, 10)) == 1.0
    assert iou((0, 0, 10, 10), (5, 0, 15, 10)) == pytest.approx(50 / 150)
    assert iou((0, 0, 1, 1), (2, 2, 3, 3)) == 0.0


def test_greedy_matching_by_confidence_one_to_one():
    gt = [(0, 0, 10, 10)]
    dets = [(0.6, (0, 0, 10, 10)), (0.9, (0, 0, 10, 9))]  # the 0.9 one matches first
    m = match(gt, [], dets)
    assert (m.tp, m.fp, m.fn) == (1, 1, 0)
    assert m.scored == [(0.9, True), (0.6, False)]


def test_ties_keep_input_order():
    gt = [(0, 0, 10, 10)]
    m = match(gt, [], [(0.5, (0, 0, 10, 9)), (0.5, (0, 0, 10, 10))])
    assert m.scored == [(0.5, True), (0.5, False)]


def test_detection_takes_the_best_overlapping_gt():
    gt = [(0, 0, 10, 10), (2, 0, 12, 10)]
    m = match(gt, [], [(0.9, (2, 0, 12, 10)), (0.8, (0, 0, 10, 10))])
    assert (m.tp, m.fp, m.fn) == (2, 0, 0)


def test_dontcare_detections_are_ignored():
    m = match([], [(100, 100, 140, 180)], [(0.9, (101, 100, 140, 181)), (0.8, (0, 0, 5, 5))])
    assert (m.tp, m.fp, m.fn, m.ignored) == (0, 1, 0, 1)


def test_empty_frames():
    assert (match([], [], []).tp, match([], [], []).fn) == (0, 0)
    m = match([(0, 0, 1, 1)], [], [])
    assert (m.tp, m.fn) == (0, 1)


def test_vru_matching_is_class_agnostic_and_floors_confidence():
    gt = [
        {"label": "cyclist", "box": [0, 0, 10, 20]},
        {"label": "other", "box": [50, 50, 90, 70]},
        {"label": "other", "box": [200, 0, 240, 40], "ignore": True},
    ]
    dets = [
        {"label": "bicycle", "conf": 0.5, "box": [0, 1, 10, 20]},
        {"label": "person", "conf": 0.2, "box": [0, 0, 10, 20]},  # below the floor
        {"label": "car", "conf": 0.9, "box": [50, 50, 90, 70]},  # not VRU: not counted
        {"label": "person", "conf": 0.6, "box": [200, 0, 240, 40]},
    ]  # DontCare
    m = match_vru(gt, dets)
    assert (m.tp, m.fp, m.fn, m.ignored) == (1, 0, 0, 1)


def test_ap_perfect_and_half():
    acc = APAccumulator()
    acc.add([(0.9, True), (0.8, True)], npos=2)
    assert acc.ap() == pytest.approx(1.0)
    acc = APAccumulator()
    acc.add([(0.9, True), (0.8, False)], npos=2)  # recall 0.5 at precision 1
    assert acc.ap() == pytest.approx(0.5)
    acc = APAccumulator()
    acc.add([(0.9, False), (0.8, True)], npos=1)  # precision 0.5 at recall 1
    assert acc.ap() == pytest.approx(0.5)


def test_histogram_percentiles_within_one_percent():
    h, m = Histogram(), Moments()
    values = [float(x) for x in range(1, 1001)]
    for x in values:
        h.add(x)
        m.add(x)
    assert h.percentile(0.5) == pytest.approx(500, rel=0.01)
    assert h.percentile(0.99) == pytest.approx(990, rel=0.01)
    assert m.mean == pytest.approx(500.5) and m.sd == pytest.approx(288.8194361, rel=1e-6)


def test_weighted_recall():
    assert weighted({"NANO": 0.2, "MEDIUM": 0.6}, {"NANO": 0.5, "SMALL": 0.0, "MEDIUM": 0.5}) == pytest.approx(0.4)
    assert weighted({"NANO": 0.2}, {"NANO": 0.5, "MEDIUM": 0.5}) is None


def _msg(seq, tier, vru, dets=(), stalled=False):
    return {
        "seq": seq,
        "tier": tier,
        "vru": vru,
        "stalled": stalled,
        "detections": list(dets),
        "latency_ms": {"pre": 1.0, "infer": 10.0, "post": 1.0},
        "capture_time": time_of(seq * 10**8),
        "R": 0.3,
    }


def test_run_stats_swas_oracle_and_switches():
    acc = {"NANO": 0.372, "SMALL": 0.448, "MEDIUM": 0.503}
    run = RunStats("safety2", "src", acc, beta=2.0)
    person = {"label": "person", "box": [0, 0, 10, 30]}
    run.add(_msg(1, "NANO", False), [person])  # GT VRU missed
    run.add(_msg(2, "MEDIUM", True, [{"label": "person", "conf": 0.8, "box": [0, 0, 10, 30]}]), [person])
    run.add(_msg(3, "MEDIUM", False, stalled=True), [])
    run.add(_msg(4, "MEDIUM", False), None)  # no labels: in SWAS, not in SWAS*
    s = run.summary()
    assert s["N"] == 4 and s["gt_frames"] == 3 and s["switches"] == 1 and s["stalls"] == 1
    assert s["swas"] == pytest.approx((0.372 + 0.503 * 3 + 0.503 + 0.503) / 12)
    assert s["swas_oracle"] == pytest.approx((0.372 * 3 + 0.503 * 3 + 0.503) / 9)  # over the 3 labelled frames
    assert s["a_bar"] == pytest.approx((0.372 + 0.503 * 3) / 4)
    assert s["vru"]["recall"] == 0.5 and s["vru"]["frame_miss_rate"] == 0.5
    assert s["per_tier"]["NANO"]["recall"] == 0.0 and s["per_tier"]["MEDIUM"]["recall"] == 1.0
    assert s["latency_ms"]["mean"] == 12.0
