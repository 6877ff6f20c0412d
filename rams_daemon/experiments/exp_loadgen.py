"""The load generator itself: requested against achieved system CPU per profile."""

from __future__ import annotations

import psutil

from ..loadgen import PROFILES, LoadGenerator, measure_cpu
from .common import Context, Result
from .prose import Table


def run(ctx: Context) -> Result:
    rows = []
    with LoadGenerator(0.0) as gen:
        for name, lam in PROFILES.items():
            gen.set_level(lam)
            measure_cpu(0.5)
            got = measure_cpu(ctx.sizes.loadgen_s)
            rows.append([name, f"{lam:.2f}", f"{got:.3f}", f"{100 * (got - lam):+.1f}"])
            ctx.tick()
    return Result(
        "loadgen",
        {"cores": psutil.cpu_count(), "table": Table(["profile", "requested", "achieved", "points off"], rows)},
    )
