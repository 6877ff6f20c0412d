import pytest

from assets import asset

from rams_daemon.experiments import claims, prose
from rams_daemon.experiments.beyond import blind_delays, reference_tracks, track_sentence
from rams_daemon.experiments.common import Context, Result, Sizes, render
from rams_daemon.experiments.exp2 import cumulative_monotone
from rams_daemon.experiments.harness import StepRec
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

    import rams_daemon.experiments as package

    code = "\n".join(p.read_text() for p in Path(package.__file__).parent.glob("*.py"))
    named = set(re.findall(r'(?:prose\.fill|Result)\(\s*"([\w.]+)"', code))
    named |= {n for pair in re.findall(r'prose\.fill\("([\w.]+)" if \w+ else "([\w.]+)"\)', code) for n in pair}
    assert named >= {"loadgen", "exp1", "exp5.range", "beyond.defaults", "exp4.same", "exp4.differs", "claims"}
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
    values = {
        "up": "4",
        "down": "10",
        "level": "0.9",
        "end": "14",
        "hz": "10",
        "n": "120",
        "machine": "x86_64",
        "cores": 2,
    }
    result = Result(
        "exp6",
        {**values, "table": prose.Table(["policy"], [["safety"]])},
        plots={"plot": ("exp6_step_response.png", draw)},
        claims=[claims.exp6_step_up(0.25)],
    )
    text = render(ctx, result)
    assert text.startswith("## Exp. 6 — step load (0 -> 0.9 at 4 s -> 0 at 10 s")
    assert "| threshold commits to NANO within W = 3 samples (0.3 s) of the step up | within 0.3 s | 0.25 s | " in text
    assert text.endswith("| safety |\n\n![exp6_step_response.png](img/exp6_step_response.png)")
    assert (tmp_path / "exp6_step_response.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def tables_after(text, marker):
    """The rows of each Markdown table between ``marker`` and the next heading of its level or above."""
    level = marker.split(" ")[0]
    part = text.split(marker, 1)[1]
    part = part.split("\n" + level + " ", 1)[0]
    tables, rows = [], []
    for line in part.splitlines() + [""]:
        if line.startswith("|"):
            rows.append([c.strip() for c in line.strip("|").split("|")])
        elif rows:
            tables.append([r for r in rows[2:]])  # header and rule dropped
            rows = []
    return tables


@pytest.mark.slow
def test_quick_suite_writes_tables_plots_and_verdicts_computed_from_its_numbers(tmp_path):
    asset("models")
    from rams_daemon.experiments.suite import run_all

    out = run_all(
        tmp_path / "docs" / "results.md",
        quick=True,
        only=["exp2", "exp3", "exp4", "exp5", "exp7", "beyond"],
        command="test",
        r_idle=0.05,
    )
    text = out.read_text()
    assert "Generated by `test`" in text and "from commit " in text and "not a power measurement" in text
    assert "Calibration in force: R_idle 0.050, thresholds 0.150 / 0.300" in text and "--r-idle 0.05" in text
    assert "Load average (1 / 5 / 15 min): " in text and "SWAS weights (each tier's accuracy" in text
    assert "FORCED" not in text and "| paper | here | why different |" in text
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

    # the claims head the file: one row per claim of the experiments run, each with a verdict of the rule
    (summary,) = tables_after(text, "## Which of the paper's claims hold here")
    assert [r[0] for r in summary] == ["Exp. 2", "Exp. 3", "Exp. 4", "Exp. 5", "Exp. 10", "Exp. 7", "Exp. 7", "Exp. 8"]
    assert {r[4] for r in summary} <= {claims.REPRODUCES, claims.DIRECTION_ONLY, claims.DOES_NOT_REPRODUCE}
    # Exp. 7's rows and N are the run's: 8 policies x 2 loads over the 6 quick frames
    conditions, claims7, swas_table = tables_after(text, "## Exp. 7")
    assert conditions[0][2].startswith("all 6 kitti_object_eval frames") and len(swas_table) == 16
    swas = {(r[0], r[1]): float(r[5]) for r in swas_table}
    expected = claims.exp7_beats_fixed_medium(swas["moderate", "safety2"], swas["moderate", "fixed-medium"], 6)
    row = next(r for r in claims7 if r[0] == expected.claim)
    assert row[2].startswith(f"{swas['moderate', 'safety2']:.3f} vs {swas['moderate', 'fixed-medium']:.3f}")
    assert row[2].endswith("N = 6") and row[3] == expected.verdict
    assert row in [r[1:] for r in summary]  # the summary repeats the experiment's own row
    # Exp. 5's speed-up is fixed-MEDIUM's mean latency over safety2's, from its own table
    _, claims5, heavy, _ = tables_after(text, "## Exp. 5 and Exp. 10")
    mean = {r[0]: float(r[3].split(" ")[0]) for r in heavy}
    assert {r[1] for r in heavy} == {"6"}
    speedup = float(claims5[0][2].split("x at ")[0])
    assert speedup == pytest.approx(mean["fixed-medium"] / mean["safety2"], abs=0.02)
