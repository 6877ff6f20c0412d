"""report/render: tables with known runs render the expected cells, in every format."""

import csv
import io
import json
import math

import pytest

from rams_daemon.report.render import (
    MAIN_COLUMNS,
    TIER_COLUMNS,
    add_weighted_recall,
    fmt,
    main_rows,
    markdown,
    md_table,
    tier_mix,
    tier_rows,
    to_csv,
    to_json,
    to_latex,
)
from rams_daemon.report.runs import DEFAULT_ACCURACY, RunStats

PERSON = {"label": "person", "box": [0, 0, 10, 30]}
HIT = {"label": "person", "conf": 0.8, "box": [0, 0, 10, 30]}


def msg(seq, tier, vru=False, dets=(), ms=12.0, stalled=False):
    return {
        "seq": seq,
        "tier": tier,
        "vru": vru,
        "stalled": stalled,
        "detections": list(dets),
        "latency_ms": {"pre": 0.0, "infer": ms, "post": 0.0},
        "capture_ns": seq * 10**8,
        "R": 0.3,
    }


def stats(policy, source, frames, label=""):
    run = RunStats(policy, source, dict(DEFAULT_ACCURACY), beta=2.0, label=label)
    for seq, (tier, gt, dets) in enumerate(frames):
        run.add(msg(seq, tier, vru=bool(dets), dets=dets, ms={"NANO": 10.0, "SMALL": 20.0, "MEDIUM": 40.0}[tier]), gt)
    return run


@pytest.fixture
def summaries():
    # fixed-nano misses the one person, fixed-medium finds it; safety2 runs half NANO, half MEDIUM
    nano = stats("fixed-nano", "kitti", [("NANO", [PERSON], []), ("NANO", [], [])])
    medium = stats("fixed-medium", "kitti", [("MEDIUM", [PERSON], [HIT]), ("MEDIUM", [], [])])
    mixed = stats(
        "safety2",
        "kitti",
        [("NANO", [PERSON], []), ("MEDIUM", [PERSON], [HIT]), ("MEDIUM", [], []), ("NANO", [], [])],
        label="safety2 +probe @ kitti",
    )
    out = [r.summary() for r in (nano, medium, mixed)]
    add_weighted_recall(out)
    return out


def test_main_row_cells(summaries):
    row = dict(zip(MAIN_COLUMNS, main_rows(summaries)[2]))
    assert row["run"] == "safety2 +probe @ kitti"
    assert row["N"] == "4" and row["N/S/M %"] == "50 / 0 / 50"
    assert row["lat mean"] == "25.0" and row["sw/inf"] == "0.500"  # NANO>MEDIUM, MEDIUM>NANO: 2 of 4
    assert row["stalls"] == "0" and row["drops"] == "0"
    assert row["a_bar"] == f"{(DEFAULT_ACCURACY['NANO'] + DEFAULT_ACCURACY['MEDIUM']) / 2:.3f}"
    assert row["VRU recall"] == "0.500" and row["frame miss"] == "0.500"
    # weighted by the fixed runs' recall (0 for NANO, 1 for MEDIUM) at the 50/50 mix
    assert summaries[2]["weighted_recall_ref"] == "fixed" and row["w. recall"] == "0.500"


def test_an_unlabelled_run_is_named_by_policy_and_source(summaries):
    summaries[0]["label"] = ""
    summaries[0]["source"] = "/data/kitti/"
    assert main_rows(summaries)[0][0] == "fixed-nano @ kitti"


def test_missing_figures_render_as_a_dash(summaries):
    s = dict(summaries[0], vru=None, weighted_recall=None, swas_oracle=math.nan)
    row = dict(zip(MAIN_COLUMNS, main_rows([s])[0]))
    assert row["VRU recall"] == row["frame miss"] == row["w. recall"] == row["SWAS*"] == "-"


def test_weighted_recall_falls_back_to_the_runs_own_tiers_without_fixed_runs(summaries):
    alone = [summaries[2]]
    add_weighted_recall(alone)
    assert alone[0]["weighted_recall_ref"] == "own"
    assert alone[0]["weighted_recall"] == pytest.approx(0.5)  # own per-tier: NANO 0, MEDIUM 1


def test_tier_rows(summaries):
    rows = [dict(zip(TIER_COLUMNS, r)) for r in tier_rows(summaries)]
    mixed = [r for r in rows if r["run"] == "safety2 +probe @ kitti"]
    assert [r["tier"] for r in mixed] == ["NANO", "MEDIUM"]
    nano, medium = mixed
    assert (nano["frames"], nano["TP"], nano["FN"], nano["recall"]) == ("2", "0", "1", "0.000")
    assert (medium["frames"], medium["TP"], medium["FP"], medium["recall"]) == ("2", "1", "0", "1.000")
    assert medium["recall 95% CI"].startswith("[0.") and medium["recall 95% CI"].endswith(", 1.000]")


def test_markdown_tables_and_file_notes(summaries):
    files = [
        {"path": "a.mcap", "messages": 9, "truncated": "EndOfFile", "skipped": 0, "skipped_first": None},
        {"path": "b.mcap", "messages": 5, "truncated": None, "skipped": 2, "skipped_first": "no tier"},
    ]
    text = markdown(summaries, files)
    lines = text.splitlines()
    assert lines[0].startswith("## Runs (beta = 2;")
    header = "| " + " | ".join(MAIN_COLUMNS) + " |"
    assert lines[2] == header and lines[3] == "|" + "---|" * len(MAIN_COLUMNS)
    assert lines[4 + 2] == "| " + " | ".join(main_rows(summaries)[2]) + " |"
    assert "## Per-tier VRU detection" in text
    assert "- a.mcap: 9 messages read; EndOfFile" in text
    assert "- b.mcap: 2 skipped; first: no tier" in text


def test_csv_has_the_main_columns_and_one_row_per_run(summaries):
    rows = list(csv.reader(io.StringIO(to_csv(summaries))))
    assert rows[0] == MAIN_COLUMNS and rows[1:] == main_rows(summaries)


def test_json_is_valid_with_nan_as_null(summaries):
    summaries[0]["swas_oracle"] = math.nan
    data = json.loads(to_json(summaries, []))
    assert [r["policy"] for r in data["runs"]] == ["fixed-nano", "fixed-medium", "safety2"]
    assert data["runs"][0]["swas_oracle"] is None and data["files"] == []


def test_latex_picks_its_columns_and_escapes_underscores(summaries):
    summaries[2]["label"] = "safety2 window_s=0.8"
    lines = to_latex(summaries).splitlines()
    assert lines[0] == "\\begin{tabular}{lrrrrrrrr}" and lines[-1] == "\\end{tabular}"
    row = lines[6].removesuffix(" \\\\").split(" & ")
    assert row[:4] == ["safety2 window\\_s=0.8", "4", "50 / 0 / 50", "25.0"]
    assert row[-2:] == ["0.500", "0.500"]  # recall, weighted recall


def test_md_table_writes_cells_with_str():
    assert md_table(["a", "b"], [[1, None], ["x", 2.5]]).splitlines() == [
        "| a | b |",
        "|---|---|",
        "| 1 | None |",
        "| x | 2.5 |",
    ]


def test_fmt_and_tier_mix():
    assert (fmt(None), fmt(math.nan), fmt(0.12345), fmt(0.12345, 1), fmt(7)) == ("-", "-", "0.123", "0.1", "7")
    s = {"tier_share": {"MEDIUM": 0.25, "NANO": 0.75}}
    assert tier_mix(s) == "75 / 0 / 25" and tier_mix(s, sep="/") == "75/0/25"
