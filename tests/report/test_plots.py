"""report/plots: each plot is a valid PNG of the expected size that draws one series per run."""

import pytest

from rams_daemon.errors import OutputError
from rams_daemon.report.render import add_weighted_recall
from rams_daemon.report.runs import DEFAULT_ACCURACY, RunStats

pytest.importorskip("matplotlib")
np = pytest.importorskip("numpy")
from matplotlib import colors as mcolors  # noqa: E402
from matplotlib import image as mimage  # noqa: E402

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
                "capture_ns": seq * 10**8,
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
        "tier_and_pressure_over_time.png": (660, 990),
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
