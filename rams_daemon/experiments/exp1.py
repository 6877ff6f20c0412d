"""Exp. 1: latency and tier mix per load profile, real load and the live monitor, every policy."""

from __future__ import annotations

import time
from typing import Any

from ..loadgen import PROFILES, LoadGenerator
from . import claims
from .common import FIXED, PAPER_POLICIES, Context, Result, f, latency, machine, mix, spread
from .harness import RunResult, clip_frames
from .prose import Table

PAPER_N = 60  # the paper's inferences per cell


def run(ctx: Context) -> Result:
    frames = clip_frames(ctx.assets, ctx.sizes.live_frames)
    results: dict[tuple[str, str], RunResult] = {}
    rows = []
    with LoadGenerator(0.0) as gen:
        for level in ctx.sizes.levels:
            gen.set_level(PROFILES[level])
            time.sleep(1.0)
            for pol in PAPER_POLICIES + FIXED:
                run = ctx.run(ctx.cfg, pol, frames, sampler=ctx.sampler, source="vtest.avi")
                results[(level, pol)] = run
                s = run.summary
                rows.append(
                    [
                        level,
                        pol,
                        s["N"],
                        spread(run),
                        mix(s),
                        f(s["a_bar"], 3),
                        f(s["switches_per_inference"], 3),
                        s["stalls"],
                    ]
                )
    stalls = sum(r.summary["stalls"] for r in results.values())
    frames_total = sum(r.summary["N"] for r in results.values())
    levels = ctx.sizes.levels
    found = []
    if "idle" in levels:
        idle = {pol: results[("idle", pol)].summary["tier_share"] for pol in PAPER_POLICIES}
        found.append(claims.exp1_idle_medium(idle, ctx.sizes.live_frames))
    if "heavy" in levels:
        heavy = {pol: results[("heavy", pol)].summary["tier_share"] for pol in ("threshold", "predictive", "adaptive")}
        found.append(claims.exp1_heavy_nano(heavy, ctx.sizes.live_frames))

    def draw(plt: Any) -> Any:
        fig, ax = plt.subplots(figsize=(9, 4))
        for pol in PAPER_POLICIES + FIXED:
            ax.plot(levels, [latency(results[(lv, pol)])[0] for lv in levels], marker="o", label=pol)
        ax.set_ylabel("mean latency (ms)")
        ax.set_xlabel("load profile")
        ax.legend(fontsize=7, ncol=2)
        return fig

    return Result(
        "exp1",
        {
            "stalls": stalls,
            "frames": frames_total,
            "stall_tolerance": f"{ctx.cfg.monitor.stall_tolerance:g}",
            "live_frames": ctx.sizes.live_frames,
            "cpu_source": ctx.cfg.monitor.cpu_source,
            "theta_low": f"{ctx.theta[0]:.3f}",
            "theta_high": f"{ctx.theta[1]:.3f}",
            "levels": ", ".join(levels),
            "n_why": "-" if ctx.sizes.live_frames >= PAPER_N else "a full run's time: 40 live runs",
            **machine(),
            "table": Table(
                [
                    "load",
                    "policy",
                    "N",
                    "latency ms mean [P5-P95]",
                    "tier mix N/S/M %",
                    "a_bar",
                    "switches/inf",
                    "stalls",
                ],
                rows,
            ),
        },
        figures={"exp1_stall_rate": stalls / max(1, frames_total)},
        plots={"plot": ("exp1_latency_per_load.png", draw)},
        claims=found,
    )
