import pytest

from assets import asset

from rams_daemon.experiments.harness import StepRec
from rams_daemon.experiments.suite import blind_delays, reference_tracks
from rams_daemon.tiers import Tier
from rams_daemon.yolo import Detection


def rec(i, boxes):
    return StepRec(i / 10, Tier.NANO, 0.5, False, False, 10.0,
                   [Detection("person", 0, 0.8, b) for b in boxes], Tier.NANO)


def test_reference_tracks_and_blind_delays():
    a = (100.0, 100.0, 150.0, 200.0)
    b = (600.0, 100.0, 640.0, 180.0)
    ref = [rec(i, [a] + ([b] if 3 <= i <= 6 else [])) for i in range(10)]
    tracks = reference_tracks(ref)
    assert sorted(len(t) for t in tracks) == [4, 10]
    # the policy sees a from frame 4 on, never b
    pol = [rec(i, [a] if i >= 4 else []) for i in range(10)]
    delays, missed = blind_delays(tracks, pol, fps=10.0)
    assert delays == [pytest.approx(0.4)] and missed == 1


@pytest.mark.slow
def test_quick_suite_writes_tables_and_plots(tmp_path):
    asset("models")
    from rams_daemon.experiments.suite import run_all

    out = run_all(tmp_path / "docs" / "results.md", quick=True, only=["exp3", "exp7", "beyond"], command="test")
    text = out.read_text()
    for heading in ("Exp. 3", "Exp. 7", "Exp. 8", "Exp. 5 and Exp. 10", "Beyond the paper", "Blind time"):
        assert f"## {heading}" in text or f"### {heading}" in text
    pngs = sorted((tmp_path / "docs" / "img").glob("*.png"))
    assert {p.name for p in pngs} >= {"exp3_hysteresis.png", "exp5_exp10_pareto.png", "beyond_pareto.png"}
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)
    assert "QUICK MODE" in text and "safety2+probe" in text
