"""Per-file report partials merge to exactly the one-pass figures."""

import json
import math
import random
import statistics

import pytest
from mcap.reader import make_reader

from fleet_data import RECORDED_ACCURACY, same, write_fleet

from rams_daemon.recording import messages
from rams_daemon.report import RunStats, read_runs
from rams_daemon.report.matching import match_vru
from rams_daemon.report.metrics import Histogram, swas, swas_normalised, wilson
from rams_daemon.report.partials import ExactMoments, Segments, Series


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    return write_fleet(tmp_path_factory.mktemp("fleet"), hosts=2, days=2, files_per_day=3, frames_per_file=80)


def partials(paths):
    out = []
    for i, p in enumerate(paths):
        runs, _files = read_runs([p])
        for run in runs.values():
            run.segments.rekey((i,))
        out.append(runs)
    return out


def merge_all(parts):
    merged = {}
    for runs in parts:
        for key, run in runs.items():
            if key in merged:
                merged[key].merge(run)
            else:
                merged[key] = run
    return merged


def test_merged_partials_equal_one_pass_in_any_order_and_grouping(fleet):
    one, _ = read_runs(fleet)
    assert len(one) == 4 and all(r.n == 240 for r in one.values())
    expected = {k: r.summary() for k, r in one.items()}
    rng = random.Random(1)
    for trial in range(4):
        parts = partials(fleet)
        rng.shuffle(parts)
        if trial % 2:  # a tree: pairs first, then the pairs merged (associativity)
            parts = [merge_all(parts[i : i + 2]) for i in range(0, len(parts), 2)]
            rng.shuffle(parts)
        merged = merge_all(parts)
        assert merged.keys() == one.keys()
        for key, run in merged.items():
            got = run.summary()
            differ = [k for k in expected[key] if k != "label" and not same(expected[key][k], got[k])]
            assert differ == [], {k: (expected[key][k], got[k]) for k in differ}
            assert run.series == one[key].series
            assert run.run == one[key].run


def _messages(paths):
    """Inference messages with their ground truth, per run id, straight from the files."""
    by_run = {}
    for p in paths:
        gt = {}
        run_id = None
        with open(p, "rb") as fh:
            for _s, ch, m in make_reader(fh).iter_messages(log_time_order=False):
                d = json.loads(m.data)
                if ch.topic == messages.CONFIG:
                    run_id = d["run"]["id"]
                elif ch.topic == messages.GROUND_TRUTH:
                    gt[d["seq"]] = d["objects"]
                elif ch.topic == messages.INFERENCE:
                    by_run.setdefault(run_id, []).append((d, gt.pop(d["seq"], None)))
    return by_run


def test_figures_equal_a_direct_computation(fleet):
    """Today's figures, computed the plain way from every message, for each run."""
    one, _ = read_runs(fleet)
    for run_id, msgs in _messages(fleet).items():
        s = one[run_id].summary()
        lat = [sum(d["latency_ms"].values()) for d, _ in msgs]
        tiers = [d["tier"] for d, _ in msgs]
        acc = [RECORDED_ACCURACY[t] for t in tiers]
        assert s["N"] == len(msgs)
        assert s["latency_ms"]["mean"] == pytest.approx(statistics.fmean(lat), rel=1e-15)
        assert s["latency_ms"]["sd"] == pytest.approx(statistics.stdev(lat), rel=1e-12)
        exact = sorted(lat)
        for q in (0.5, 0.95, 0.99):  # the histogram's 1 % bins: within 0.5 % of the exact rank
            assert s["latency_ms"][f"p{round(q * 100)}"] == pytest.approx(
                exact[math.ceil(q * len(exact)) - 1], rel=0.006
            )
        assert s["swas"] == pytest.approx(swas(acc, [d["vru"] for d, _ in msgs]), rel=1e-12)
        assert s["swas_normalised"] == pytest.approx(swas_normalised(acc, [d["vru"] for d, _ in msgs]), rel=1e-12)
        labelled = [(d, g) for d, g in msgs if g is not None]
        v_star = [any(o["label"] in ("person", "cyclist") and not o["ignore"] for o in g) for _, g in labelled]
        assert s["swas_oracle"] == pytest.approx(
            swas([RECORDED_ACCURACY[d["tier"]] for d, _ in labelled], v_star), rel=1e-12
        )
        assert s["switches"] == sum(a != b for a, b in zip(tiers, tiers[1:]))
        assert s["stalls"] == sum(d["stalled"] for d, _ in msgs)
        tp = fn = 0
        for d, g in labelled:
            m = match_vru(g, d["detections"], 0.25)
            tp, fn = tp + m.tp, fn + m.fn
        assert tp > 0 and (s["vru"]["tp"], s["vru"]["fn"]) == (tp, fn)
        assert s["vru"]["recall_ci95"] == list(wilson(tp, tp + fn))


def test_batches_equal_the_frames_added_one_by_one(fleet):
    """read_runs takes each batch in columns and tallies its matches; RunStats.add (the sweep's
    path) takes one plain decoded message at a time: every figure and the plot series agree."""
    one, _ = read_runs(fleet)
    for run_id, msgs in _messages(fleet).items():
        batched = one[run_id]
        plain = RunStats(batched.policy, batched.source, batched.accuracy, batched.beta, batched.vru_conf)
        for d, gt in msgs:
            plain.add(d, gt)
        plain.dropped = batched.dropped  # events, not frames
        got, expected = batched.summary(), plain.summary()
        differ = [k for k in expected if k not in ("label", "run_id", "pressure") and not same(expected[k], got[k])]
        assert differ == [], {k: (expected[k], got[k]) for k in differ}
        assert batched.series == plain.series and batched.first_ns == plain.first_ns


def test_accumulators_are_order_free():
    rng = random.Random(3)
    xs = [rng.lognormvariate(3, 1) for _ in range(3000)]
    one, parts = ExactMoments(), [ExactMoments() for _ in range(7)]
    h1, hs = Histogram(), [Histogram() for _ in range(7)]
    for i, x in enumerate(xs):
        one.add(x)
        parts[i % 7].add(x)
        h1.add(x)
        hs[i % 7].add(x)
    rng.shuffle(parts)
    merged, hm = ExactMoments(), Histogram()
    for p, h in zip(parts, hs):
        merged.merge(p)
        hm.merge(h)
    assert (merged.mean, merged.sd) == (one.mean, one.sd)
    assert merged.mean == pytest.approx(statistics.fmean(xs), rel=1e-15)
    assert merged.sd == pytest.approx(statistics.stdev(xs), rel=1e-12)
    assert [hm.percentile(q) for q in (0.5, 0.95)] == [h1.percentile(q) for q in (0.5, 0.95)]

    pts = [(int(i * 3.3e7) + rng.randrange(1000), rng.random(), rng.choice("NSM")) for i in range(9000)]
    s1 = Series(500)
    for p in pts:
        s1.add(*p)
    pieces = [Series(500) for _ in range(5)]
    for i, p in enumerate(pts):
        pieces[(i // 700) % 5].add(*p)
    s2 = Series(500)
    for piece in reversed(pieces):
        s2.merge(piece)
    assert s2.points() == s1.points() and 250 < len(s1.points()) <= 500

    seg = Segments()
    for t in "NNSSM":
        seg.add(t)
    a, b = Segments(), Segments()
    for t in "NNS":
        a.add(t)
    for t in "SM":
        b.add(t)
    a.rekey((0,))
    b.rekey((1,))
    b.merge(a)
    assert b.switches == seg.switches == 2
