"""Exp. 2: the lambda sweep, real load, the safety policy."""

from __future__ import annotations

import statistics
import time
from collections.abc import Sequence
from typing import Any

from ..loadgen import LoadGenerator
from . import claims, prose
from .common import Context, Result, machine, mix, spread
from .harness import clip_frames
from .prose import Table


def cumulative_monotone(mixes: Sequence[dict]) -> tuple[bool, list[int]]:
    """Tier assignment monotone in load: the share at or below each tier never falls.

    Returns (monotone, indices i where step i -> i+1 breaks it). A modal-tier
    trend can look monotone while the mix is not; this checks the whole mix.
    """
    breaks = []
    for i, (a, b) in enumerate(zip(mixes, mixes[1:])):
        ca = (a.get("NANO", 0), a.get("NANO", 0) + a.get("SMALL", 0))
        cb = (b.get("NANO", 0), b.get("NANO", 0) + b.get("SMALL", 0))
        if cb[0] < ca[0] - 1e-9 or cb[1] < ca[1] - 1e-9:
            breaks.append(i)
    return not breaks, breaks


PAPER_RANGE = 0.8  # the paper claims monotone tiers for lambda in [0, 0.8]


def run(ctx: Context) -> Result:
    frames = clip_frames(ctx.assets, ctx.sizes.sweep_frames)
    rows, rs, mixes = [], [], []
    w = ctx.cfg.policy.safety.hysteresis
    with LoadGenerator(0.0) as gen:
        for lam in ctx.sizes.lambdas:
            gen.set_level(lam)
            time.sleep(1.0)
            run = ctx.run(ctx.cfg, "safety", frames, sampler=ctx.sampler, source="vtest.avi")
            r = [s.r for s in run.steps if s.r is not None]
            mean_r = statistics.fmean(r) if r else float("nan")
            rs.append(mean_r)
            mixes.append(run.summary["tier_share"])
            rows.append([f"{lam:.1f}", run.summary["N"], f"{mean_r:.3f}", mix(run.summary), spread(run)])
    r_breaks = [i for i, (a, b) in enumerate(zip(rs, rs[1:])) if b < a]
    tier_mono, t_breaks = cumulative_monotone(mixes)
    lams = ctx.sizes.lambdas

    def where(idx: list[int]) -> str:
        return ", ".join(f"{lams[i]:.1f} -> {lams[i + 1]:.1f}" for i in idx)

    in_range = [i for i in t_breaks if lams[i + 1] <= PAPER_RANGE + 1e-9]
    claim = claims.exp2_monotone(not in_range, "falls at lambda " + where(in_range), ctx.sizes.sweep_frames)

    def draw(plt: Any) -> Any:
        fig, ax = plt.subplots(figsize=(7, 3.5))
        ax.plot(lams, rs, marker="o", label="mean R")
        for th, name in zip(ctx.theta, ("theta_low", "theta_high")):
            ax.axhline(th, ls="--", lw=0.8, color="gray")
            ax.annotate(name, (lams[-1], th), xytext=(2, 2), textcoords="offset points", fontsize=7, ha="right")
        ax.set_xlabel("requested load lambda")
        ax.set_ylabel("R")
        ax.legend(fontsize=7, loc="upper left")
        return fig

    return Result(
        "exp2",
        {
            "w": w,
            "n": ctx.sizes.sweep_frames,
            **machine(),
            "r_sentence": prose.fill("exp2.r_not_monotone", where=where(r_breaks))
            if r_breaks
            else prose.fill("exp2.r_monotone"),
            "tier_sentence": prose.fill("exp2.tier_monotone")
            if tier_mono
            else prose.fill("exp2.tier_not_monotone", where=where(t_breaks)),
            "table": Table(["lambda", "N", "mean R", "tier mix N/S/M %", "latency ms mean [P5-P95]"], rows),
        },
        figures={"exp2_r_monotone": float(not r_breaks), "exp2_tier_monotone": float(tier_mono)},
        plots={"plot": ("exp2_lambda_sweep.png", draw)},
        claims=[claim],
    )
