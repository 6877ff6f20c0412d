"""What the experiment modules share: how much each runs, the run context, what one returns, table cells."""

from __future__ import annotations

import platform
import statistics
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import psutil

from ..config import Config
from ..models import ModelLibrary
from ..policies import POLICIES
from ..pressure import PressureSampler
from ..report.metrics import Histogram
from ..report.render import fmt, tier_mix
from ..tiers import Tier
from . import prose
from .claims import Claim, table
from .harness import Frame, RunResult, run_policy

PAPER_POLICIES = tuple(POLICIES)  # the five of the paper, without the fixed baselines
FIXED = ("fixed-nano", "fixed-small", "fixed-medium")
TIER_NAMES = [t.name for t in Tier]


@dataclass
class Sizes:
    """How much each experiment runs (``quick`` for the smoke test)."""

    live_frames: int = 60  # Exp. 1: N per cell, as the paper
    deadline_frames: int = 60  # beyond: demo-clip frames per run under real burst load
    sweep_frames: int = 100  # Exp. 2: N per lambda, as the paper
    w_frames: int = 60  # Exp. 3: N per cell, as the paper
    inject_frames: int = 50  # Exp. 4: N per cell, as the paper
    step_seconds: tuple[float, float, float] = (4.0, 10.0, 14.0)  # Exp. 6: up at, down at, end
    pareto_frames: int = 200  # Exp. 5/10: the first N kitti_object_eval frames, the paper's N
    eval_frames: int | None = None  # Exp. 7/8: kitti_object_eval frames (None: all 375)
    kitti_frames: int | None = None  # beyond: the kitti_object frames of the slideshow
    clip_frames: int = 200
    slideshow_repeat: int = 5
    calib_n: int = 30
    loadgen_s: float = 3.0
    levels: tuple[str, ...] = ("idle", "light", "moderate", "heavy", "burst")
    lambdas: tuple[float, ...] = tuple(round(0.1 * i, 1) for i in range(11))
    ws: tuple[int, ...] = (1, 3, 5, 10)
    rates: tuple[float, ...] = (0.0, 0.1, 0.2, 0.4, 0.6, 0.8, 1.0)

    @classmethod
    def quick(cls) -> Sizes:
        return cls(
            live_frames=3,
            deadline_frames=6,
            sweep_frames=2,
            w_frames=6,
            inject_frames=4,
            step_seconds=(0.6, 1.2, 1.8),
            pareto_frames=6,
            eval_frames=6,
            kitti_frames=6,
            clip_frames=12,
            slideshow_repeat=2,
            calib_n=3,
            loadgen_s=0.6,
            levels=("idle", "heavy"),
            lambdas=(0.0, 1.0),
            ws=(1, 3),
            rates=(0.0, 1.0),
        )


@dataclass
class Context:
    cfg: Config
    lib: ModelLibrary
    sampler: PressureSampler
    r_idle: float
    theta: tuple[float, float]
    sizes: Sizes
    img_dir: Path
    assets: Path
    figures: dict[str, float] = field(default_factory=dict)
    plt: Any = None
    progress: Any = None  # a tqdm bar for the running experiment (one tick per policy run), or None
    overrides: tuple[str, ...] = ()  # the --set overrides ``cfg`` was loaded with (a sweep loads its own)

    def level(self, lam: float) -> Callable[[float], float]:
        r = self.r_idle + self.cfg.monitor.w_c * lam
        return lambda t: r

    def run(self, cfg: Config, policy: str, frames: Sequence[Frame], **kw: Any) -> RunResult:
        """One policy run at the calibrated thresholds (a tick of the progress bar)."""
        result = run_policy(self.lib, cfg, policy, frames, theta=self.theta, **kw)
        self.tick()
        return result

    def tick(self) -> None:
        if self.progress is not None:
            self.progress.update(1)


Draw = Callable[[Any], Any]  # pyplot -> figure


@dataclass
class Result:
    """What one experiment measured: the values of its template block (tables among them),
    headline figures, plots (placeholder -> file name, draw), and the paper's claims it judged
    (``$claims`` in its block; all of them also head the file)."""

    block: str
    values: dict[str, object]
    figures: dict[str, float] = field(default_factory=dict)
    plots: dict[str, tuple[str, Draw]] = field(default_factory=dict)
    claims: list[Claim] = field(default_factory=list)


def render(ctx: Context, result: Result) -> str:
    """The experiment's block of the template, its plots saved under ``ctx.img_dir``."""
    values = dict(result.values)
    values["claims"] = table(result.claims)
    for placeholder, (name, draw) in result.plots.items():
        fig = draw(ctx.plt)
        fig.tight_layout()
        fig.savefig(ctx.img_dir / name, dpi=100)
        ctx.plt.close(fig)
        values[placeholder] = f"![{name}](img/{name})"
    return prose.fill(result.block, **values)


# ---------------------------------------------------------------- table cells


def f(x: object, nd: int = 1) -> str:
    return fmt(x, nd)


def mix(s: dict) -> str:
    return tier_mix(s, sep="/")


def percentiles(values: Sequence[float], *qs: float) -> list[float]:
    """The report's percentiles (log-binned, within 0.5 %) of ``values``; NaN each when empty."""
    h = Histogram()
    h.add_many(values)
    return [h.percentile(q) for q in qs]


def latency(run: RunResult) -> tuple[float, float]:
    """Mean and P95 latency of a run, ms."""
    lat = [s.latency_ms for s in run.steps]
    return (statistics.fmean(lat) if lat else float("nan")), percentiles(lat, 0.95)[0]


def spread(run: RunResult) -> str:
    """Mean latency with its P5-P95 spread."""
    lat = [s.latency_ms for s in run.steps]
    if not lat:
        return "-"
    p5, p95 = percentiles(lat, 0.05, 0.95)
    return f"{statistics.fmean(lat):.1f} [{p5:.1f}-{p95:.1f}]"


def with_policy(cfg: Config, **policy_changes: Any) -> Config:
    return replace(cfg, policy=replace(cfg.policy, **policy_changes))


def machine() -> dict[str, object]:
    return {"machine": platform.machine(), "cores": psutil.cpu_count()}
