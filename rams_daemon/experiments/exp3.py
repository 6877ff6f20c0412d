"""Exp. 3: the hysteresis window W, real load, the threshold policy."""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

from ..loadgen import PROFILES, LoadGenerator
from ..tiers import Tier
from . import claims, prose
from .common import TIER_NAMES, Context, Result, f, machine, mix, spread, with_policy
from .harness import clip_frames
from .prose import Table

LEVELS = ("moderate", "heavy")


def share_spread(mixes: Sequence[Mapping[str, float]]) -> tuple[float, bool]:
    """(the largest difference of one tier's share between two of ``mixes``, whether they share the modal tier)."""
    if not mixes:
        return float("nan"), False
    gap = max(max(m.get(t, 0.0) for m in mixes) - min(m.get(t, 0.0) for m in mixes) for t in TIER_NAMES)
    modal = {max(TIER_NAMES, key=lambda t: m.get(t, 0.0)) for m in mixes}
    return gap, len(modal) == 1


def run(ctx: Context) -> Result:
    frames = clip_frames(ctx.assets, ctx.sizes.w_frames)
    rows, stuck = [], []
    sw: dict[str, list[float]] = {}
    mixes: dict[str, list[dict]] = {}
    with LoadGenerator(0.0) as gen:
        for level in LEVELS:
            gen.set_level(PROFILES[level])
            time.sleep(1.0)
            for w in ctx.sizes.ws:
                cfg = with_policy(ctx.cfg, threshold=replace(ctx.cfg.policy.threshold, hysteresis=w))
                run = ctx.run(cfg, "threshold", frames, sampler=ctx.sampler, source="vtest.avi")
                s = run.summary
                left = any(st.tier != Tier.SMALL for st in run.steps)  # the committed start tier is SMALL
                if not left:
                    stuck.append(f"W = {w} at {level}")
                sw.setdefault(level, []).append(s["switches_per_inference"])
                if w <= 5:
                    mixes.setdefault(level, []).append(s["tier_share"])
                rows.append(
                    [
                        level,
                        w,
                        s["N"],
                        spread(run),
                        f(s["switches_per_inference"], 3),
                        mix(s),
                        "yes" if left else "no (never left SMALL)",
                    ]
                )
    ws = ctx.sizes.ws
    per_level = [share_spread(m) for m in mixes.values()]
    claim = claims.exp3_w_insensitive(
        max((g for g, _ in per_level), default=float("nan")),
        bool(per_level) and all(same for _, same in per_level),
        ctx.sizes.w_frames,
    )

    def draw(plt: Any) -> Any:
        fig, ax = plt.subplots(figsize=(6, 3.5))
        for level, values in sw.items():
            ax.plot(ws, values, marker="o", label=level)
        ax.set_xlabel("W")
        ax.set_ylabel("switches per inference")
        ax.legend(fontsize=7)
        return fig

    return Result(
        "exp3",
        {
            "ws": ", ".join(map(str, ws)),
            "n": ctx.sizes.w_frames,
            **machine(),
            "stuck_sentence": prose.fill("exp3.stuck", stuck="; ".join(stuck))
            if stuck
            else prose.fill("exp3.none_stuck"),
            "table": Table(
                ["load", "W", "N", "latency ms mean [P5-P95]", "switches/inf", "tier mix N/S/M %", "left start tier"],
                rows,
            ),
        },
        plots={"plot": ("exp3_hysteresis.png", draw)},
        claims=[claim],
    )
