"""Exp. 6: the step response, real load stepped up and down under the live monitor."""

from __future__ import annotations

import threading
from collections.abc import Sequence
from typing import Any

from ..loadgen import LoadGenerator
from ..tiers import Tier
from . import claims
from .common import PAPER_POLICIES, TIER_NAMES, Context, Result, f, machine
from .harness import StepRec, clip_frames
from .prose import Table

STEP_LEVEL = 0.9


def commit_times(steps: Sequence[StepRec], up: float, down: float) -> tuple[float | None, bool, float | None]:
    """(s from the step up to the first committed NANO, whether NANO was committed while the load was up,
    s from the step down to the first committed tier above NANO, None when never)."""
    t_up = next((s.t - up for s in steps if s.t >= up and s.base == Tier.NANO), None)
    entered = any(up <= s.t < down and s.base == Tier.NANO for s in steps)
    t_down = next((s.t - down for s in steps if s.t >= down and s.base != Tier.NANO), None) if entered else None
    return t_up, entered, t_down


def run(ctx: Context) -> Result:
    up, down, end = ctx.sizes.step_seconds
    frames = clip_frames(ctx.assets, 20)
    rows, runs, t_downs, entered_by = [], {}, {}, {}
    t_up_threshold = None
    for pol in PAPER_POLICIES:
        with LoadGenerator(0.0) as gen:
            timer_up = threading.Timer(up, gen.set_level, args=(STEP_LEVEL,))
            timer_down = threading.Timer(down, gen.set_level, args=(0.0,))
            timer_up.start()
            timer_down.start()
            run = ctx.run(ctx.cfg, pol, frames, sampler=ctx.sampler, seconds=end)
            timer_up.cancel()
            timer_down.cancel()
        runs[pol] = run
        before = [s.base for s in run.steps if s.t < up]
        t_up, entered, t_down = commit_times(run.steps, up, down)
        if pol == "threshold":
            t_up_threshold = t_up
        if not pol.startswith("safety"):
            t_downs[pol], entered_by[pol] = t_down, entered
        rows.append([pol, before[-1].name if before else "-", f(t_up, 2), f(t_down, 2) if entered else "never entered"])

    lengths = sorted(len(r.steps) for r in runs.values())

    def draw(plt: Any) -> Any:
        fig, ax = plt.subplots(figsize=(9, 4))
        for k, (pol, run) in enumerate(runs.items()):
            ax.step(
                [s.t for s in run.steps], [int(s.base) + 0.05 * k for s in run.steps], where="post", label=pol, lw=0.9
            )
        ax.axvline(up, ls="--", color="gray")
        ax.axvline(down, ls="--", color="gray")
        ax.set_yticks(range(3), TIER_NAMES)
        ax.set_xlabel("time (s)")
        ax.legend(fontsize=7)
        return fig

    return Result(
        "exp6",
        {
            "up": f"{up:g}",
            "down": f"{down:g}",
            "end": f"{end:g}",
            "level": f"{STEP_LEVEL:g}",
            "n": f"{lengths[0]}" if lengths[0] == lengths[-1] else f"{lengths[0]}-{lengths[-1]}",
            "hz": f"{ctx.cfg.monitor.hz:g}",
            **machine(),
            "table": Table(["policy", "committed before", "up: s to NANO", "down: s to leave NANO"], rows),
        },
        plots={"plot": ("exp6_step_response.png", draw)},
        claims=[claims.exp6_step_up(t_up_threshold), claims.exp6_step_down(t_downs, entered_by)],
    )
