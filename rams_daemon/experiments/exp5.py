"""Exp. 5 (latency against proxy accuracy, heavy load) and Exp. 10 (latency against weighted VRU recall,
moderate load): every policy over the first kitti_object_eval frames, real load, live monitor."""

from __future__ import annotations

import time
from typing import Any

from ..loadgen import PROFILES, LoadGenerator
from ..report.render import add_weighted_recall
from . import claims, prose
from .claims import PAPER_TIER_RANGE, ratio
from .common import FIXED, PAPER_POLICIES, Context, Result, f, machine, mix, spread
from .harness import EVAL, kitti_frames
from .prose import Table


def pareto(ax: Any, points: list[tuple[str, float, float]], ylabel: str, title: str) -> None:
    """Scatter with labels offset in turn above/below, fixed-MEDIUM marked as the reference."""
    for k, (name, x, y) in enumerate(sorted(points, key=lambda p: p[1])):
        ref = name == "fixed-medium"
        ax.scatter(
            x,
            y,
            marker="^" if name.startswith("fixed-") else "o",
            color="gray" if ref else None,
            s=50 if ref else 30,
            zorder=3,
        )
        ax.annotate(
            name + (" (reference)" if ref else ""),
            (x, y),
            xytext=(4, 8 if k % 2 else -12),
            textcoords="offset points",
            fontsize=7,
        )
    ax.set_xlabel("mean latency (ms)")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    ax.margins(0.15)


def run(ctx: Context) -> Result:
    frames = kitti_frames(ctx.assets, ctx.sizes.pareto_frames, EVAL)
    found: dict[str, dict[str, dict]] = {}
    with LoadGenerator(0.0) as gen:
        for level in ("heavy", "moderate"):
            gen.set_level(PROFILES[level])
            time.sleep(1.0)
            sums = []
            for pol in PAPER_POLICIES + FIXED:
                run = ctx.run(ctx.cfg, pol, frames, sampler=ctx.sampler, source=EVAL)
                s = run.summary
                s["spread"], s["mean_ms"] = spread(run), s["latency_ms"]["mean"]
                sums.append(s)
            add_weighted_recall(sums)
            found[level] = {s["policy"]: s for s in sums}
    heavy, moderate = found["heavy"], found["moderate"]
    rows5 = [[s["policy"], s["N"], mix(s), s["spread"], f(s["a_bar"], 3)] for s in heavy.values()]
    rows10 = [
        [s["policy"], s["N"], mix(s), s["spread"], f(s["weighted_recall"], 3), s["weighted_recall_ref"] or "-"]
        for s in moderate.values()
    ]
    n = len(frames)
    s2, med, nano = heavy["safety2"], heavy["fixed-medium"], heavy["fixed-nano"]
    speedup = ratio(med["mean_ms"], s2["mean_ms"])
    retention = ratio(s2["a_bar"], med["a_bar"])
    tier_range = ratio(med["mean_ms"], nano["mean_ms"])
    m2, mmed = moderate["safety2"], moderate["fixed-medium"]
    found_claims = [
        claims.exp5_speedup(speedup, retention, s2["a_bar"], nano["a_bar"], n),
        claims.exp10_matches_fixed_medium(
            m2["weighted_recall"], mmed["weighted_recall"], m2["mean_ms"], mmed["mean_ms"], n
        ),
    ]

    def draw(plt: Any) -> Any:
        fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 4.5))
        pareto(
            a1,
            [(s["policy"], s["mean_ms"], s["a_bar"]) for s in heavy.values()],
            "mean accuracy proxy a_bar",
            "Exp. 5, heavy load",
        )
        pareto(
            a2,
            [
                (s["policy"], s["mean_ms"], s["weighted_recall"])
                for s in moderate.values()
                if s["weighted_recall"] is not None
            ],
            "tier-weighted VRU recall",
            "Exp. 10, moderate load",
        )
        return fig

    return Result(
        "exp5",
        {
            "n": n,
            **machine(),
            "heavy_table": Table(["policy", "N", "tier mix N/S/M %", "latency ms mean [P5-P95]", "a_bar"], rows5),
            "moderate_table": Table(
                ["policy", "N", "tier mix N/S/M %", "latency ms mean [P5-P95]", "weighted VRU recall", "ref"], rows10
            ),
            "against_the_paper": prose.fill(
                "exp5.range",
                tier_range=f"{tier_range:.1f}x",
                paper_range=f"{PAPER_TIER_RANGE:.1f}x",
                speedup=f"{speedup:.2f}x",
            ),
        },
        figures={
            "safety2_speedup_heavy": speedup,
            "safety2_retention_heavy": retention,
            "tier_range_heavy": tier_range,
        },
        plots={"plot": ("exp5_exp10_pareto.png", draw)},
        claims=found_claims,
    )
