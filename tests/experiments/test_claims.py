"""The rules from measured numbers to a verdict on each of the paper's claims (experiments/claims.py)."""

import math

import pytest

from rams_daemon.experiments import claims
from rams_daemon.experiments.claims import DIRECTION_ONLY, DOES_NOT_REPRODUCE, REPRODUCES, direction, size, verdict
from rams_daemon.experiments.exp3 import share_spread
from rams_daemon.experiments.exp6 import commit_times
from rams_daemon.experiments.harness import StepRec
from rams_daemon.tiers import Tier


def test_verdict_rule():
    assert verdict([direction(True), size(True)]) == REPRODUCES
    assert verdict([direction(True), size(False)]) == DIRECTION_ONLY
    assert verdict([direction(False), size(True)]) == DOES_NOT_REPRODUCE
    assert verdict([direction(True), direction(False), size(False)]) == DOES_NOT_REPRODUCE
    assert verdict([direction(True)]) == REPRODUCES  # a qualitative claim: no size to miss
    with pytest.raises(ValueError, match="direction check"):
        verdict([size(True)])


def test_size_tolerances():
    assert claims.close(1.2, 1.0) and claims.close(0.8, 1.0) and not claims.close(1.21, 1.0)
    assert not claims.close(math.nan, 1.0) and not claims.close(None, 1.0)
    assert claims.at_most(0.36, 0.3) and not claims.at_most(0.37, 0.3) and not claims.at_most(None, 0.3)
    assert math.isnan(claims.ratio(1.0, 0.0)) and math.isnan(claims.ratio(None, 1.0))


def test_exp5_speedup_at_a_fifth_of_the_papers_size_is_direction_only():
    # the figures the audit found: 2.0x at 88 % (paper 5.6x at 74 %)
    c = claims.exp5_speedup(2.0, 0.88, 0.313, 0.286, 200)
    assert c.verdict == DIRECTION_ONLY and c.here == "2.00x at 88 %, N = 200"
    assert claims.exp5_speedup(5.0, 0.80, 0.30, 0.286, 200).verdict == REPRODUCES
    assert claims.exp5_speedup(0.9, 0.95, 0.34, 0.286, 200).verdict == DOES_NOT_REPRODUCE  # slower
    assert claims.exp5_speedup(5.6, 0.74, 0.286, 0.286, 200).verdict == DOES_NOT_REPRODUCE  # just NANO
    assert claims.exp5_speedup(math.nan, 0.74, 0.3, 0.286, 200).verdict == DOES_NOT_REPRODUCE


def test_exp10_recall_at_half_of_fixed_medium_does_not_reproduce():
    c = claims.exp10_matches_fixed_medium(0.229, 0.467, 74.8, 127.4, 200)
    assert c.verdict == DOES_NOT_REPRODUCE and c.here == "0.229 vs 0.467 at -41 %, N = 200"
    assert claims.exp10_matches_fixed_medium(0.586, 0.590, 6.9, 9.1, 200).verdict == REPRODUCES
    assert claims.exp10_matches_fixed_medium(0.586, 0.590, 4.0, 9.1, 200).verdict == DIRECTION_ONLY
    # the paper's own table: parity, but safety2 slower than fixed-MEDIUM (13.7 vs 9.1 ms)
    assert claims.exp10_matches_fixed_medium(0.586, 0.590, 13.7, 9.1, 200).verdict == DOES_NOT_REPRODUCE


def test_exp7_claims():
    # the audit's numbers: FIXED-MEDIUM 0.275 > safety2 0.237 at moderate
    c = claims.exp7_beats_fixed_medium(0.237, 0.275, 50)
    assert c.verdict == DOES_NOT_REPRODUCE and c.here == "0.237 vs 0.275 (0.86x), N = 50"
    assert claims.exp7_beats_fixed_medium(0.270, 0.224, 100).verdict == REPRODUCES
    assert claims.exp7_beats_fixed_medium(0.25, 0.24, 100).verdict == DIRECTION_ONLY
    assert claims.exp7_oracle_gain(0.146, 50).verdict == DIRECTION_ONLY
    assert claims.exp7_oracle_gain(0.021, 50).verdict == DIRECTION_ONLY  # the busy calibration's +2.1 %
    assert claims.exp7_oracle_gain(0.254, 50).verdict == REPRODUCES
    assert claims.exp7_oracle_gain(-0.01, 50).verdict == DOES_NOT_REPRODUCE
    assert claims.exp7_oracle_gain(math.nan, 50).verdict == DOES_NOT_REPRODUCE


def test_exp8_recall_claim():
    c = claims.exp8_recall_rises([0.317, 0.380, 0.458], 1097, 375)
    assert c.verdict == DIRECTION_ONLY and c.here == "31.7 / 38.0 / 45.8 % (1.44x), 375 frames, 1097 VRUs"
    assert claims.exp8_recall_rises([0.242, 0.412, 0.590], 1216, 1500).verdict == REPRODUCES
    assert claims.exp8_recall_rises([0.3, 0.29, 0.7], 30, 50).verdict == DOES_NOT_REPRODUCE


def test_exp1_to_exp4_claims():
    m, s, n = {"MEDIUM": 1.0}, {"SMALL": 1.0}, {"NANO": 1.0}
    assert claims.exp1_idle_medium({"threshold": m, "safety": m}, 30).verdict == REPRODUCES
    assert claims.exp1_idle_medium({"threshold": m, "safety": {"SMALL": 0.1, "MEDIUM": 0.9}}, 30).verdict == (
        DIRECTION_ONLY
    )
    assert claims.exp1_idle_medium({"threshold": m, "safety": s}, 30).verdict == DOES_NOT_REPRODUCE
    assert claims.exp1_heavy_nano({"threshold": n, "adaptive": {"NANO": 0.95, "SMALL": 0.05}}, 30).verdict == (
        REPRODUCES
    )
    assert claims.exp1_heavy_nano({"threshold": s}, 30).verdict == DOES_NOT_REPRODUCE
    assert claims.exp2_monotone(True, "", 100).verdict == REPRODUCES
    c = claims.exp2_monotone(False, "falls at lambda 0.3 -> 0.4", 100)
    assert c.verdict == DOES_NOT_REPRODUCE and c.here.startswith("not monotone (falls at lambda 0.3 -> 0.4)")
    gap, same = share_spread([{"NANO": 0.9, "SMALL": 0.1}, {"NANO": 0.8, "SMALL": 0.2}, n])
    assert gap == pytest.approx(0.2) and same
    assert claims.exp3_w_insensitive(gap, same, 60).verdict == DIRECTION_ONLY
    assert claims.exp3_w_insensitive(0.03, True, 60).verdict == REPRODUCES
    assert share_spread([n, s])[1] is False
    assert claims.exp4_idle_lock_inert([m, m, {"MEDIUM": 0.96, "SMALL": 0.04}], 50).verdict == REPRODUCES
    assert claims.exp4_idle_lock_inert([m, {"MEDIUM": 0.6, "SMALL": 0.4}], 50).verdict == DIRECTION_ONLY
    assert claims.exp4_idle_lock_inert([m, s], 50).verdict == DOES_NOT_REPRODUCE


def step(t, base):
    return StepRec(t, base, 0.5, False, False, 10.0, [], base)


def test_exp6_a_run_that_never_entered_nano_has_no_time_to_leave_it():
    up, down = 1.0, 2.0
    never = [step(0.1 * i, Tier.SMALL) for i in range(30)]
    assert commit_times(never, up, down) == (None, False, None)
    entered = [step(0.1 * i, Tier.NANO if 1.2 <= 0.1 * i < 2.25 else Tier.MEDIUM) for i in range(30)]
    t_up, was, t_down = commit_times(entered, up, down)
    assert (t_up, was, t_down) == (pytest.approx(0.2), True, pytest.approx(0.3))
    c = claims.exp6_step_down({"threshold": t_down, "predictive": None}, {"threshold": True, "predictive": False})
    assert c.verdict == DOES_NOT_REPRODUCE and c.here == "threshold 0.30 s, predictive never entered NANO"
    assert claims.exp6_step_down({"threshold": 0.3}, {"threshold": True}).verdict == REPRODUCES
    assert claims.exp6_step_down({"threshold": None}, {"threshold": True}).here == "threshold never left NANO"
    assert claims.exp6_step_up(None).verdict == DOES_NOT_REPRODUCE and claims.exp6_step_up(0.5).verdict == (
        DIRECTION_ONLY
    )
