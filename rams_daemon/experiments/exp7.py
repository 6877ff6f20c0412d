"""Exp. 7 (SWAS and SWAS* per policy) and Exp. 8 (per-tier VRU recall) on the kitti_object_eval frames.

The pressure is synthetic, so the tier a policy picks does not depend on how fast
this machine is: every frame goes through every tier once (the detection cache),
and each policy's run is the real controller replayed over those detections
(sweep.run_point), the same numbers a replay would give at a fraction of the time.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from ..fleet.cache import DetectionCache, build_cache, load_cache
from ..fleet.sweep import SweepMemo, SweepPoint, run_point
from ..replay.kitti import kitti_object
from ..report.render import add_weighted_recall
from . import claims
from .claims import ratio
from .common import FIXED, PAPER_POLICIES, Context, Result, f, machine, mix
from .harness import EVAL, kitti_root
from .prose import Table

LEVELS = ("moderate", "heavy")


def detections(ctx: Context) -> DetectionCache:
    """Every tier's detections of the first ``sizes.eval_frames`` kitti_object_eval frames (all: None)."""
    with tempfile.TemporaryDirectory(prefix="rams-experiments-") as tmp:
        out = Path(tmp) / "cache.mcap"
        build_cache(
            kitti_object(kitti_root(ctx.assets, EVAL), 10.0),
            ctx.lib,
            out,
            input_name=EVAL,
            max_frames=ctx.sizes.eval_frames,
        )
        return load_cache(out)


def run(ctx: Context) -> Result:
    cache = detections(ctx)
    ctx.tick()
    # the sweep derives its thresholds from R_idle and the deltas: these give the calibration in force
    overrides = (
        *ctx.overrides,
        f"calibration.delta_low={ctx.theta[0] - ctx.r_idle!r}",
        f"calibration.delta_high={ctx.theta[1] - ctx.r_idle!r}",
    )
    memo = SweepMemo(ctx.r_idle)
    summaries: dict[str, dict[str, dict]] = {}
    for level in LEVELS:
        sums = []
        for pol in PAPER_POLICIES + FIXED:
            point = SweepPoint(pol, (), f"profile:{level}")
            sums.append(run_point(cache, point, overrides=overrides, r_idle=ctx.r_idle, memo=memo).stats.summary())
            ctx.tick()
        add_weighted_recall(sums)
        summaries[level] = {s["policy"]: s for s in sums}
    rows = [
        [
            level,
            s["policy"],
            mix(s),
            f(s["latency_ms"]["mean"]),
            f(s["a_bar"], 3),
            f(s["swas"], 3),
            f(s["swas_normalised"], 3),
            f(s["swas_oracle"], 3),
            f(s["swas_oracle_normalised"], 3),
            f(s["weighted_recall"], 3),
        ]
        for level, sums in summaries.items()
        for s in sums.values()
    ]
    heavy, moderate = summaries["heavy"], summaries["moderate"]
    gain = ratio(heavy["safety2"]["swas_oracle"], heavy["threshold"]["swas_oracle"]) - 1.0
    trows, recall, gt_vru = [], [], 0
    for pol in FIXED:
        tier = pol[6:].upper()
        c = moderate[pol]["per_tier"][tier]
        lo, hi = c["recall_ci95"]
        gt_vru = c["tp"] + c["fn"]
        recall.append(c["recall"])
        trows.append(
            [
                tier,
                c["tp"],
                gt_vru,
                f(c["recall"], 3),
                f"[{f(lo, 3)}, {f(hi, 3)}]",
                f(c["precision"], 3),
                f(c["map50"], 3),
                f(c["frame_miss_rate"], 3),
            ]
        )
    n = len(cache.frames)
    found = [
        claims.exp7_oracle_gain(gain, n),
        claims.exp7_beats_fixed_medium(moderate["safety2"]["swas"], moderate["fixed-medium"]["swas"], n),
        claims.exp8_recall_rises(recall, gt_vru, n),
    ]
    return Result(
        "exp7",
        {
            "n": n,
            "gt_vru": gt_vru,
            **machine(),
            "weights": " / ".join(f"{getattr(ctx.cfg.models, t).accuracy:.3f}" for t in ("nano", "small", "medium")),
            "table": Table(
                [
                    "load",
                    "policy",
                    "tier mix N/S/M %",
                    "mean ms",
                    "a_bar",
                    "SWAS",
                    "SWAS (norm.)",
                    "SWAS*",
                    "SWAS* (norm.)",
                    "weighted VRU recall",
                ],
                rows,
            ),
            "gain": f"{100 * gain:+.1f} %",
            "claims7": claims.table(found[:2]),
            "claims8": claims.table(found[2:]),
            "tier_table": Table(
                ["tier", "TP", "GT VRUs", "recall", "95 % CI", "precision", "mAP50 (VRU)", "frame miss rate"], trows
            ),
        },
        figures={"swas_star_gain_heavy": gain},
        claims=found,
    )
