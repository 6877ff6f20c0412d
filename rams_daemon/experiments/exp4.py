"""Exp. 4: the VRU injection rate, synthetic pressure (idle, and heavy for the lock's effect)."""

from __future__ import annotations

from ..loadgen import PROFILES
from . import claims, prose
from .common import Context, Result, mix, spread
from .harness import kitti_frames, person_injector
from .prose import Table

COLS = ["policy", "rate", "N", "latency ms mean [P5-P95]", "tier mix N/S/M %"]


def run(ctx: Context) -> Result:
    frames = kitti_frames(ctx.assets, ctx.sizes.inject_frames)
    tables: dict[str, list[list[object]]] = {}
    idle_mixes = []
    for load, pols in (("idle", ("threshold", "safety")), ("heavy", ("threshold", "safety", "safety2"))):
        rows: list[list[object]] = []
        for pol in pols:
            for rate in ctx.sizes.rates:
                run = ctx.run(
                    ctx.cfg, pol, frames, level=ctx.level(PROFILES[load]), inject=person_injector(rate, seed=4)
                )
                s = run.summary
                rows.append([pol, f"{rate:.1f}", s["N"], spread(run), mix(s)])
                if load == "idle":
                    idle_mixes.append(s["tier_share"])
        tables[load] = rows
    same = all(r[4] == tables["idle"][0][4] for r in tables["idle"])
    return Result(
        "exp4",
        {
            "r_idle": f"{ctx.r_idle:.3f}",
            "rates": ", ".join(f"{r:g}" for r in ctx.sizes.rates),
            "n": ctx.sizes.inject_frames,
            "lock_sentence": prose.fill("exp4.same" if same else "exp4.differs"),
            "idle_table": Table(COLS, tables["idle"]),
            "heavy_table": Table(COLS, tables["heavy"]),
        },
        claims=[claims.exp4_idle_lock_inert(idle_mixes, ctx.sizes.inject_frames)],
    )
