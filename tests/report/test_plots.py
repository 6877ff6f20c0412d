"""report/plots: each plot is a valid PNG that draws one series per run, has a title, keeps its
legend inside the figure, names the runs it cannot show and shows the thresholds in force."""

import pytest

from rams_daemon.errors import OutputError
from rams_daemon.report.render import add_weighted_recall
from rams_daemon.report.runs import DEFAULT_ACCURACY, RunStats

pytest.importorskip("matplotlib")
np = pytest.importorskip("numpy")
from matplotlib import colors as mcolors  # noqa: E402
from matplotlib import image as mimage  # noqa: E402

from rams_daemon.report import plots  # noqa: E402
from rams_daemon.report.plots import write_plots  # noqa: E402

PERSON = {"label": "person", "box": [0, 0, 10, 30]}
HIT = {"label": "person", "conf": 0.8, "box": [0, 0, 10, 30]}
# matplotlib's default cycle: run k is drawn in colour Ck
C = [np.array(mcolors.to_rgb(f"C{k}")) for k in range(4)]


def run(policy, tiers, label):
    r = RunStats(policy, "kitti", dict(DEFAULT_ACCURACY), beta=2.0, label=label)
    for seq, tier in enumerate(tiers):
        dets = [HIT] if tier == "MEDIUM" else []
        r.add(
            {
                "seq": seq,
                "tier": tier,
                "vru": bool(dets),
                "detections": dets,
                "R": 0.1 * (seq % 8),
                "latency_ms": {"infer": {"NANO": 10.0, "SMALL": 20.0, "MEDIUM": 40.0}[tier]},
                "capture_time": {"sec": seq // 10, "nsec": seq % 10 * 10**8},
            },
            [PERSON],
        )
    return r


@pytest.fixture
def two_runs():
    runs = [run("fixed-nano", ["NANO"] * 20, "nano"), run("safety2", ["NANO", "SMALL", "MEDIUM", "MEDIUM"] * 5, "mix")]
    summaries = [r.summary() for r in runs]
    add_weighted_recall(summaries)
    return summaries, runs


def has_colour(img, rgb, tol=0.02, min_pixels=20):
    return int((np.abs(img[..., :3] - rgb) < tol).all(axis=-1).sum()) >= min_pixels


def test_four_pngs_of_the_expected_size(two_runs, tmp_path):
    summaries, runs = two_runs
    paths = write_plots(summaries, runs, tmp_path / "plots")
    assert [p.name for p in paths] == [
        "latency_per_tier.png",
        "tier_and_pressure_over_time.png",
        "vru_recall_per_tier.png",
        "pareto_latency_recall.png",
    ]
    sizes = {
        "latency_per_tier.png": (440, 880),
        "tier_and_pressure_over_time.png": (638, 990),  # one panel per run: 1.0 + 2.4 * 2 inches
        "vru_recall_per_tier.png": (440, 880),
        "pareto_latency_recall.png": (550, 660),
    }  # figsize * 110 dpi
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert mimage.imread(p).shape[:2] == sizes[p.name]


def test_each_run_is_one_series(two_runs, tmp_path):
    summaries, runs = two_runs
    paths = {p.name: mimage.imread(p) for p in write_plots(summaries, runs, tmp_path)}
    for name in (
        "latency_per_tier.png",
        "tier_and_pressure_over_time.png",
        "vru_recall_per_tier.png",
        "pareto_latency_recall.png",
    ):
        img = paths[name]
        assert has_colour(img, C[0]) and has_colour(img, C[1]), name
        assert not has_colour(img, C[2]) and not has_colour(img, C[3]), name  # no third series


def test_one_run_draws_one_series(two_runs, tmp_path):
    summaries, runs = two_runs
    img = mimage.imread(write_plots(summaries[:1], runs[:1], tmp_path)[0])
    assert has_colour(img, C[0]) and not has_colour(img, C[1])


def test_recall_plot_is_left_out_without_ground_truth(two_runs, tmp_path):
    summaries, runs = two_runs
    for s in summaries:
        s["per_tier"] = {}
    names = [p.name for p in write_plots(summaries, runs, tmp_path)]
    assert "vru_recall_per_tier.png" not in names and len(names) == 3


def test_unwritable_directory_is_an_output_error(two_runs, tmp_path):
    summaries, runs = two_runs
    (tmp_path / "file").write_text("")
    with pytest.raises(OutputError, match="cannot create the plot directory"):
        write_plots(summaries, runs, tmp_path / "file" / "plots")


@pytest.fixture
def figures(monkeypatch):
    """Each figure write_plots saves, by file name, drawn as saved (for its titles, lines and legend)."""
    seen = {}
    save = plots._save

    def keep(fig, path):
        out = save(fig, path)
        seen[path.name] = fig
        return out

    monkeypatch.setattr(plots, "_save", keep)
    return seen


def legend_texts(fig):
    return [t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().get_texts()]


def test_each_run_has_its_own_panel_with_the_thresholds_in_force(two_runs, figures, tmp_path):
    summaries, runs = two_runs
    runs[1].thresholds = (0.2, 0.35)
    write_plots(summaries, runs, tmp_path)
    fig = figures["tier_and_pressure_over_time.png"]
    panels = [ax for ax in fig.axes if ax.get_ylabel() == "R(t)"]
    assert [ax.get_title(loc="left") for ax in panels] == ["nano", "mix"]
    assert fig.get_suptitle()
    flat = [sorted({ln.get_ydata()[0] for ln in ax.get_lines() if len(set(ln.get_ydata())) == 1}) for ax in panels]
    assert flat[1] == [0.2, 0.35]  # the mix run's thresholds, drawn on its own panel only
    assert 0.2 not in flat[0] and any("not recorded" in t.get_text() for t in panels[0].texts)


def test_every_plot_has_a_title_and_its_legend_inside_the_figure(two_runs, figures, tmp_path):
    summaries, runs = two_runs
    for s in summaries:
        s["label"] = s["label"] + " @ a rather long description of the source and its pressure"
    write_plots(summaries, runs, tmp_path)
    for name, fig in figures.items():
        fig.canvas.draw()
        assert fig.get_suptitle() or all(ax.get_title() or ax.get_title(loc="left") for ax in fig.axes[:1]), name
        box = fig.bbox
        for ax in fig.axes:
            for artist in [ax.get_legend(), *ax.texts]:
                if artist is None:
                    continue
                ext = artist.get_window_extent()
                assert box.x0 <= ext.x0 and ext.x1 <= box.x1 and box.y0 <= ext.y0 and ext.y1 <= box.y1, name


def test_a_run_without_ground_truth_is_named_not_left_out(two_runs, figures, tmp_path):
    summaries, runs = two_runs
    summaries[1]["per_tier"], summaries[1]["vru"], summaries[1]["weighted_recall"] = {}, None, None
    write_plots(summaries, runs, tmp_path)
    for name in ("vru_recall_per_tier.png", "pareto_latency_recall.png"):
        texts = legend_texts(figures[name])
        assert "nano" in texts and "mix (not shown: no ground truth)" in texts, name
