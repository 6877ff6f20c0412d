import pytest

from assets import asset

from rams_daemon.experiments import prose
from rams_daemon.experiments.harness import StepRec
from rams_daemon.experiments.suite import (
    Context,
    Result,
    Sizes,
    blind_delays,
    cumulative_monotone,
    reference_tracks,
    render,
    track_sentence,
)
from rams_daemon.tiers import Tier
from rams_daemon.yolo import Detection


def rec(i, boxes):
    return StepRec(
        i / 10, Tier.NANO, 0.5, False, False, 10.0, [Detection("person", 0, 0.8, b) for b in boxes], Tier.NANO
    )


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


def test_tier_monotonicity_checks_the_whole_mix_not_the_modal_tier():
    mix = lambda n, s, m: {"NANO": n, "SMALL": s, "MEDIUM": m}  # noqa: E731
    # modal tier MEDIUM -> SMALL -> SMALL looks monotone, but MEDIUM's share rises again at the last step
    mixes = [mix(0, 0.4, 0.6), mix(0.3, 0.6, 0.1), mix(0.0, 0.6, 0.4)]
    assert cumulative_monotone(mixes) == (False, [1])
    assert cumulative_monotone([mix(0, 0, 1), mix(0, 0.5, 0.5), mix(0.2, 0.8, 0), mix(1, 0, 0)]) == (True, [])


def test_template_blocks_fill_with_tables_and_refuse_a_missing_value():
    text = prose.fill("loadgen", cores=2, table=prose.Table(["profile", "requested"], [["idle", "0.00"]]))
    assert text.splitlines() == [
        "## Load generator: requested vs achieved system CPU",
        "",
        "`rams loadgen` workers: one process per core (2), 10 ms duty cycle; achieved = psutil system CPU "
        "while the level was held.",
        "",
        "| profile | requested |",
        "|---|---|",
        "| idle | 0.00 |",
    ]
    with pytest.raises(KeyError, match="table"):
        prose.fill("loadgen", cores=2)


def test_every_block_the_suite_fills_is_in_the_template():
    import re
    from pathlib import Path

    import rams_daemon.experiments.suite as suite

    code = Path(suite.__file__).read_text()
    named = set(re.findall(r'(?:prose\.fill|Result)\(\s*"([\w.]+)"', code))
    named |= {n for pair in re.findall(r'prose\.fill\("([\w.]+)" if \w+ else "([\w.]+)"\)', code) for n in pair}
    assert named >= {"loadgen", "exp1", "exp7.against_the_paper", "beyond.defaults", "exp4.same", "exp4.differs"}
    assert named - set(prose.blocks()) == set()


def test_alternative_sentences():
    assert track_sentence(True).startswith("- The track-held lock changed nothing measurable")
    assert track_sentence(False).startswith("- The track-held lock changed the tier mix or recall")
    assert not track_sentence(True).endswith("\n")


def test_render_saves_the_plots_and_links_them(tmp_path):
    plt = pytest.importorskip("matplotlib.pyplot")

    def draw(p):
        fig, ax = p.subplots()
        ax.plot([0, 1], [1, 0])
        return fig

    ctx = Context(None, None, None, 0.1, (0.3, 0.5), Sizes.quick(), tmp_path, tmp_path, plt=plt)
    result = Result(
        "exp6",
        {"up": "4", "down": "10", "table": prose.Table(["policy"], [["safety"]])},
        plots={"plot": ("exp6_step_response.png", draw)},
    )
    text = render(ctx, result)
    assert text.startswith("## Exp. 6 — step load (0 -> 0.9 at 4 s -> 0 at 10 s")
    assert text.endswith("| safety |\n\n![exp6_step_response.png](img/exp6_step_response.png)")
    assert (tmp_path / "exp6_step_response.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_quick_suite_writes_tables_and_plots(tmp_path):
    asset("models")
    from rams_daemon.experiments.suite import run_all

    out = run_all(
        tmp_path / "docs" / "results.md",
        quick=True,
        only=["exp2", "exp3", "exp4", "exp5", "exp7", "beyond"],
        command="test",
    )
    text = out.read_text()
    assert "Generated from commit " in text and "not a power measurement" in text
    assert "| paper | here | why different |" in text
    for heading in (
        "Exp. 2",
        "Exp. 3",
        "Exp. 4",
        "Exp. 7",
        "Exp. 8",
        "Exp. 5 and Exp. 10",
        "Exp. 9",
        "Beyond the paper",
        "Blind time",
    ):
        assert f"## {heading}" in text or f"### {heading}" in text
    pngs = sorted((tmp_path / "docs" / "img").glob("*.png"))
    assert {p.name for p in pngs} >= {"exp3_hysteresis.png", "exp5_exp10_pareto.png", "beyond_pareto.png"}
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)
    assert "QUICK MODE" in text and "safety2+probe" in text
