"""Probe schedule, track-held lock and latency deadline (issue: bounded VRU blind time)."""

import pytest

from rams_daemon import Tier, make_policy
from rams_daemon.config import DeadlineParams, ProbeParams, TrackParams
from rams_daemon.guards import LatencyDeadline, ProbeSchedule
from rams_daemon.pressure import PressureSample
from rams_daemon.replay.trace import TraceStep, run_trace
from rams_daemon.tracker import VruTracker
from rams_daemon.yolo import Detection


def steps(n, r=0.9, dt=0.1, dets=None, lat=None):
    return [TraceStep(i + 1, round(i * dt, 6), r, (dets or {}).get(i, []), (lat or {}).get(i, 0.0)) for i in range(n)]


def person(box=(0, 0, 400, 370), conf=0.7):
    return Detection("person", 0, conf, box)


def test_probe_every_interval_while_below_probe_tier():
    pol = make_policy("threshold", 0.3, 0.5, hysteresis=1)
    out = list(run_trace(steps(36), pol, probe=ProbeSchedule(ProbeParams(enabled=True, interval_s=1.0))))
    probes = [o["t"] for o in out if o["probe"]]
    assert probes == [0.0, 1.0, 2.0, 3.0]
    assert all(o["tier"] == "MEDIUM" for o in out if o["probe"])
    assert all(o["tier"] == "NANO" for o in out if not o["probe"])
    assert [o["switch"] for o in out if o["probe"]][1:] == ["probe"] * 3


def test_no_probe_needed_while_at_probe_tier():
    pol = make_policy("threshold", 0.3, 0.5, hysteresis=1)
    out = list(run_trace(steps(20, r=0.0), pol, probe=ProbeSchedule(ProbeParams(enabled=True))))
    assert not any(o["probe"] for o in out[1:]) and {o["tier"] for o in out[1:]} == {"MEDIUM"}


def test_adaptive_interval_stretches_with_pressure_up_to_max():
    p = ProbeSchedule(ProbeParams(enabled=True, interval_s=1.0, adaptive=True, max_interval_s=3.0), theta_high=0.5)
    assert p.interval(0.4) == 1.0 and p.interval(0.75) == pytest.approx(2.0) and p.interval(1.0) == 3.0
    pol = make_policy("threshold", 0.3, 0.5, hysteresis=1)
    out = list(run_trace(steps(70, r=1.0), pol, probe=p))
    assert [o["t"] for o in out if o["probe"]] == [0.0, 3.0, 6.0]


def test_probe_that_finds_a_vru_starts_the_lock():
    pol = make_policy("safety2", 0.3, 0.5, hysteresis=1)
    # the cheap tier sees nothing; the probe at t=1.0 sees a near pedestrian
    out = list(
        run_trace(steps(20, dets={10: [person()]}), pol, probe=ProbeSchedule(ProbeParams(enabled=True, interval_s=1.0)))
    )
    by_t = {o["t"]: o for o in out}
    assert by_t[1.0]["probe"] and by_t[1.1]["tier"] == "MEDIUM" and by_t[1.1]["switch"] is None
    assert by_t[1.5]["tier"] == "MEDIUM" and by_t[1.6]["tier"] == "NANO"


def test_tracker_association_across_tiers_and_death():
    tr = VruTracker(iou_threshold=0.3, window_s=0.5)
    (a,) = tr.update([(100, 100, 150, 200)], 0.0)
    (b,) = tr.update([(105, 102, 152, 205)], 0.1)  # same person, box from another tier
    assert a is b and len(tr.tracks) == 1 and a.last_seen == 0.1
    tr.update([(105, 102, 152, 205), (600, 100, 640, 180)], 0.2)
    assert len(tr.tracks) == 2
    assert [t.id for t in tr.alive(0.7)] == [a.id, 2] and tr.alive(0.71) == []
    tr.update([], 0.8)
    assert tr.tracks == []


def test_tracker_one_to_one_greedy_by_iou():
    tr = VruTracker(0.3, 1.0)
    tr.update([(0, 0, 10, 10), (8, 0, 18, 10)], 0.0)
    matched = tr.update([(7, 0, 17, 10)], 0.1)
    assert [m.id for m in matched] == [2] and len(tr.tracks) == 2


def test_track_lock_never_shortens_the_window():
    params = TrackParams(enabled=True, iou=0.3, max_hold_s=2.0)
    pol = make_policy("safety", 0.3, 0.5, hysteresis=1, window_s=0.5, track=params)
    tiers = []
    for i in range(40):
        t = i * 0.1
        tiers.append(pol.select_tier(PressureSample(i + 1, t, 0.9, 0.9, 0, None, None, (), "s"), now=t))
        pol.observe([person((100 + i, 100, 150 + i, 200))] if t < 3.0 else [], t=t)
    # seen until t=2.9: the paper's window holds to 3.4 although the track is past max_hold_s at 2.1
    assert tiers[1:35] == [Tier.SMALL] * 34 and tiers[35:] == [Tier.NANO] * 5


def test_near_person_on_every_frame_holds_medium_past_max_hold():
    """The issue's trace: with the track lock on, the lock used to end at max_hold_s (5.1 s) and drop to NANO."""
    pol = make_policy(
        "safety2", 0.3, 0.5, hysteresis=1, window_s=0.5, track=TrackParams(enabled=True, iou=0.3, max_hold_s=5.0)
    )
    near = [person((500, 100, 600, 300))]  # 20,000 frame px^2
    out = list(run_trace(steps(100, r=0.9, dets={i: near for i in range(100)}), pol))
    assert [o["tier"] for o in out[1:]] == ["MEDIUM"] * 99  # t = 0.1 .. 9.9, far past max_hold_s
    assert out[0]["tier"] == "NANO" and out[-1]["base"] == "NANO"


def test_max_hold_bounds_only_the_track_extension():
    # MEDIUM saw the person large once, the cheap tier keeps seeing a smaller box of the same track
    pol = make_policy(
        "safety2", 0.3, 0.5, hysteresis=1, window_s=0.5, track=TrackParams(enabled=True, iou=0.3, max_hold_s=0.3)
    )
    big, small = person((100, 100, 190, 200)), person((110, 120, 160, 180))  # 9000 and 3000 px^2, IoU 1/3
    dets = {0: [big], **{i: [small] for i in range(1, 20)}}
    out = list(run_trace(steps(20, r=0.9, dets=dets), pol))
    tiers = [o["tier"] for o in out]
    # the track extends the window's SMALL to MEDIUM until max_hold_s after the first sighting ...
    assert tiers[1:4] == ["MEDIUM"] * 3
    # ... then the paper's window lock remains: SMALL while the person is seen, never NANO
    assert tiers[4:] == ["SMALL"] * 16


def test_track_near_far_uses_largest_recent_box():
    params = TrackParams(enabled=True, iou=0.3, max_hold_s=5.0)
    pol = make_policy("safety2", 0.3, 0.5, hysteresis=1, track=params)
    fs = (1242, 375)
    pol.observe([person((100, 50, 400, 370))], t=0.0, frame_size=fs)  # MEDIUM sees it big
    pol.observe([person((110, 60, 160, 160))], t=0.1, frame_size=fs)  # NANO's small box of it
    s = PressureSample(1, 0.2, 0.9, 0.9, 0, None, None, (), "s")
    assert pol.select_tier(s, now=0.2) == Tier.MEDIUM  # the fixed window would say SMALL
    plain = make_policy("safety2", 0.3, 0.5, hysteresis=1)
    plain.observe([person((100, 50, 400, 370))], t=0.0, frame_size=fs)
    plain.observe([person((110, 60, 160, 160))], t=0.1, frame_size=fs)
    assert plain.select_tier(s, now=0.2) == Tier.SMALL


def test_deadline_steps_down_with_scripted_latencies():
    pol = make_policy("threshold", 0.3, 0.5, hysteresis=1)
    dl = LatencyDeadline(DeadlineParams(deadline_ms=100.0, alpha=1.0))
    lat = {0: 300.0, 1: 150.0, 2: 40.0, 3: 40.0}
    out = list(run_trace(steps(5, r=0.0, lat=lat), pol, deadline=dl))
    assert [o["tier"] for o in out] == ["MEDIUM", "SMALL", "NANO", "NANO", "NANO"]
    assert out[1]["switch"] == "deadline" and dl.step_downs == 4


def test_deadline_ewma_while_within_fresh_figure_while_over():
    dl = LatencyDeadline(DeadlineParams(deadline_ms=100.0, alpha=0.5))
    dl.observe(Tier.MEDIUM, 60.0)
    dl.observe(Tier.MEDIUM, 80.0)
    assert dl.predicted[Tier.MEDIUM] == pytest.approx(70.0)  # averaged while it fits
    dl.observe(Tier.MEDIUM, 300.0)
    assert dl.limit(Tier.MEDIUM) == Tier.SMALL
    dl.observe(Tier.MEDIUM, 20.0)  # measured while over (a lock forced it): replaces the stale figure
    assert dl.predicted[Tier.MEDIUM] == 20.0 and dl.limit(Tier.MEDIUM) == Tier.MEDIUM


def test_vru_lock_and_probe_win_over_the_deadline():
    pol = make_policy("safety2", 0.3, 0.5, hysteresis=1)
    dl = LatencyDeadline(DeadlineParams(deadline_ms=100.0, alpha=1.0))
    lat = {i: 500.0 for i in range(30)}
    out = list(run_trace(steps(12, r=0.0, dets={0: [person()]}, lat=lat), pol, deadline=dl))
    assert [o["tier"] for o in out[:6]] == ["MEDIUM"] * 6  # locked: MEDIUM despite 500 ms
    assert out[6]["tier"] == "SMALL"  # lock over (t=0.6): the deadline steps down
    dl2 = LatencyDeadline(DeadlineParams(deadline_ms=100.0, alpha=1.0))
    pol2 = make_policy("threshold", 0.3, 0.5, hysteresis=1)
    out = list(
        run_trace(
            steps(15, r=0.9, lat=lat),
            pol2,
            deadline=dl2,
            probe=ProbeSchedule(ProbeParams(enabled=True, interval_s=1.0)),
        )
    )
    assert [o["tier"] for o in out if o["probe"]] == ["MEDIUM", "MEDIUM"]


def deadline_trace(n, lat, dt=0.1):
    """MEDIUM-pressure trace (R = 0) with scripted latencies; deadline 100 ms, retry after 5 s."""
    dl = LatencyDeadline(DeadlineParams(deadline_ms=100.0, alpha=0.2, retry_s=5.0))
    pol = make_policy("threshold", 0.3, 0.5, hysteresis=1)
    return list(run_trace(steps(n, r=0.0, dt=dt, lat={i: lat(i) for i in range(n)}), pol, deadline=dl)), dl


def test_deadline_demoted_tier_is_retried_and_recovers():
    # MEDIUM at 200 ms for 5 frames, then 20 ms: the base tier is MEDIUM throughout
    out, dl = deadline_trace(100, lambda i: 200.0 if i < 5 else 20.0)
    tiers = [o["tier"] for o in out]
    assert tiers[0] == "MEDIUM" and tiers[1] != "MEDIUM"  # stepped down after the slow frame
    back = next(o["t"] for o in out[1:] if o["tier"] == "MEDIUM")
    assert back <= 5.0 + 1e-9  # MEDIUM went over at t=0; it is retried within retry_s
    assert {o["tier"] for o in out if o["t"] >= back} == {"MEDIUM"}  # met the deadline: stays
    assert out[int(round(back * 10))]["switch"] == "deadline-retry"
    assert dl.predicted[Tier.MEDIUM] == 20.0 and Tier.MEDIUM not in dl.retry_at


def test_deadline_tier_that_keeps_missing_is_retried_after_5_10_20_s():
    out, dl = deadline_trace(400, lambda i: 200.0)  # always over: 40 s at 10 Hz
    medium = [o["t"] for o in out if o["tier"] == "MEDIUM"]
    assert medium == pytest.approx([0.0, 5.0, 15.0, 35.0])  # waits of 5, 10, 20 s
    assert dl.backoff[Tier.MEDIUM] == 40.0


def test_deadline_retry_clock_restarts_when_a_tier_misses_again_after_recovering():
    dl = LatencyDeadline(DeadlineParams(deadline_ms=100.0, alpha=1.0, retry_s=5.0))
    dl.observe(Tier.MEDIUM, 300.0, now=0.0)
    assert dl.limit(Tier.MEDIUM, 4.9) == Tier.SMALL and dl.limit(Tier.MEDIUM, 5.0) == Tier.MEDIUM
    dl.observe(Tier.MEDIUM, 300.0, now=5.0)  # the retry missed: next in 10 s
    assert dl.limit(Tier.MEDIUM, 14.9) == Tier.SMALL and dl.limit(Tier.MEDIUM, 15.0) == Tier.MEDIUM
    dl.observe(Tier.MEDIUM, 50.0, now=15.0)  # met: reset
    dl.observe(Tier.MEDIUM, 300.0, now=20.0)
    assert dl.limit(Tier.MEDIUM, 24.9) == Tier.SMALL and dl.limit(Tier.MEDIUM, 25.0) == Tier.MEDIUM
