"""The paper's experiments and the beyond-the-paper evaluation, written to docs/results.md.

Each experiment runs policies and returns a :class:`Result`: the numbers and tables
its block of templates/results.md.in describes, headline figures, and its plots.
The words live in the template (see prose.py); tables render through report/render.
"""

from __future__ import annotations

import math
import platform
import statistics
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import psutil

from .. import __version__
from ..boxes import iou
from ..calibration import calibrate
from ..config import Config
from ..loadgen import PROFILES, LoadGenerator, measure_cpu
from ..models import ModelLibrary
from ..pressure import PressureSampler
from ..report.render import add_weighted_recall, fmt, tier_mix
from ..tiers import Tier
from ..tracker import VruTracker
from ..vru import VRU_LABELS
from . import prose
from .harness import Frame, RunResult, clip_frames, dev_config, find_assets, kitti_frames, person_injector, run_policy
from .prose import Table

PAPER_POLICIES = ("threshold", "predictive", "adaptive", "safety", "safety2")
FIXED = ("fixed-nano", "fixed-small", "fixed-medium")
TIER_NAMES = [t.name for t in Tier]


@dataclass
class Sizes:
    """How much each experiment runs (``quick`` for the smoke test)."""

    live_frames: int = 30
    sweep_frames: int = 100  # Exp. 2: N per lambda, as the paper
    w_frames: int = 60  # Exp. 3: N per cell, as the paper
    inject_frames: int = 50  # Exp. 4: N per cell, as the paper
    step_seconds: tuple[float, float, float] = (4.0, 10.0, 14.0)  # up at, down at, end
    kitti_frames: int | None = None
    clip_frames: int = 200
    slideshow_repeat: int = 5
    pareto_repeat: int = 4  # Exp. 5/10: 50 KITTI frames x 4 = N 200, the paper's N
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
            sweep_frames=2,
            w_frames=6,
            inject_frames=4,
            step_seconds=(0.6, 1.2, 1.8),
            kitti_frames=6,
            clip_frames=12,
            slideshow_repeat=2,
            pareto_repeat=1,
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

    def level(self, lam: float) -> Callable[[float], float]:
        r = self.r_idle + self.cfg.monitor.w_c * lam
        return lambda t: r

    def run(self, cfg: Config, policy: str, frames: Sequence[Frame], **kw: Any) -> RunResult:
        """One policy run at the calibrated thresholds (a tick of the progress bar)."""
        result = run_policy(self.lib, cfg, policy, frames, theta=self.theta, **kw)
        if self.progress is not None:
            self.progress.update(1)
        return result


Draw = Callable[[Any], Any]  # pyplot -> figure


@dataclass
class Result:
    """What one experiment measured: the values of its template block (tables among them),
    headline figures for the summary, plots (placeholder -> file name, draw), and runs that
    later experiments reuse."""

    block: str
    values: dict[str, object]
    figures: dict[str, float] = field(default_factory=dict)
    plots: dict[str, tuple[str, Draw]] = field(default_factory=dict)
    runs: dict = field(default_factory=dict)


# ---------------------------------------------------------------- helpers


def _f(x: object, nd: int = 1) -> str:
    return fmt(x, nd)


def _mix(s: dict) -> str:
    return tier_mix(s, sep="/")


def _p95(values: Sequence[float]) -> float:
    v = sorted(values)
    return v[min(len(v) - 1, math.ceil(0.95 * len(v)) - 1)] if v else float("nan")


def _lat(run: RunResult) -> tuple[float, float]:
    lat = [s.latency_ms for s in run.steps]
    return (statistics.fmean(lat) if lat else float("nan")), _p95(lat)


def _pct(values: Sequence[float], q: float) -> float:
    v = sorted(values)
    return v[min(len(v) - 1, max(0, math.ceil(q * len(v)) - 1))] if v else float("nan")


def _spread(run: RunResult) -> str:
    """Mean latency with its P5-P95 spread."""
    lat = [s.latency_ms for s in run.steps]
    if not lat:
        return "-"
    return f"{statistics.fmean(lat):.1f} [{_pct(lat, 0.05):.1f}-{_pct(lat, 0.95):.1f}]"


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


def _with(cfg: Config, **policy_changes: Any) -> Config:
    return replace(cfg, policy=replace(cfg.policy, **policy_changes))


def _machine() -> dict[str, object]:
    return {"machine": platform.machine(), "cores": psutil.cpu_count()}


def render(ctx: Context, result: Result) -> str:
    """The experiment's block of the template, its plots saved under ``ctx.img_dir``."""
    values = dict(result.values)
    for placeholder, (name, draw) in result.plots.items():
        fig = draw(ctx.plt)
        fig.tight_layout()
        fig.savefig(ctx.img_dir / name, dpi=100)
        ctx.plt.close(fig)
        values[placeholder] = f"![{name}](img/{name})"
    return prose.fill(result.block, **values)


# ---------------------------------------------------------------- experiments


def exp_loadgen(ctx: Context) -> Result:
    rows = []
    with LoadGenerator(0.0) as gen:
        for name, lam in PROFILES.items():
            gen.set_level(lam)
            measure_cpu(0.5)
            got = measure_cpu(ctx.sizes.loadgen_s)
            rows.append([name, f"{lam:.2f}", f"{got:.3f}", f"{100 * (got - lam):+.1f}"])
            if ctx.progress is not None:
                ctx.progress.update(1)
    return Result(
        "loadgen",
        {"cores": psutil.cpu_count(), "table": Table(["profile", "requested", "achieved", "points off"], rows)},
    )


def exp1(ctx: Context) -> Result:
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
                        _spread(run),
                        _mix(s),
                        _f(s["a_bar"], 3),
                        _f(s["switches_per_inference"], 3),
                        s["stalls"],
                    ]
                )
    stalls = sum(r.summary["stalls"] for r in results.values())
    frames_total = sum(r.summary["N"] for r in results.values())
    levels = ctx.sizes.levels

    def draw(plt: Any) -> Any:
        fig, ax = plt.subplots(figsize=(9, 4))
        for pol in PAPER_POLICIES + FIXED:
            ax.plot(levels, [_lat(results[(lv, pol)])[0] for lv in levels], marker="o", label=pol)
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
        runs=results,
    )


def exp2(ctx: Context) -> Result:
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
            rows.append([f"{lam:.1f}", run.summary["N"], f"{mean_r:.3f}", _mix(run.summary), _spread(run)])
    r_breaks = [i for i, (a, b) in enumerate(zip(rs, rs[1:])) if b < a]
    tier_mono, t_breaks = cumulative_monotone(mixes)
    lams = ctx.sizes.lambdas

    def where(idx: list[int]) -> str:
        return ", ".join(f"{lams[i]:.1f} -> {lams[i + 1]:.1f}" for i in idx)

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
            **_machine(),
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
    )


def exp3(ctx: Context) -> Result:
    frames = clip_frames(ctx.assets, ctx.sizes.w_frames)
    rows, stuck = [], []
    sw: dict[str, list[float]] = {}
    with LoadGenerator(0.0) as gen:
        for level in ("moderate", "heavy"):
            gen.set_level(PROFILES[level])
            time.sleep(1.0)
            for w in ctx.sizes.ws:
                cfg = _with(ctx.cfg, threshold=replace(ctx.cfg.policy.threshold, hysteresis=w))
                run = ctx.run(cfg, "threshold", frames, sampler=ctx.sampler, source="vtest.avi")
                s = run.summary
                left = any(st.tier != Tier.SMALL for st in run.steps)  # the committed start tier is SMALL
                if not left:
                    stuck.append(f"W = {w} at {level}")
                sw.setdefault(level, []).append(s["switches_per_inference"])
                rows.append(
                    [
                        level,
                        w,
                        s["N"],
                        _spread(run),
                        _f(s["switches_per_inference"], 3),
                        _mix(s),
                        "yes" if left else "no (never left SMALL)",
                    ]
                )
    ws = ctx.sizes.ws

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
            **_machine(),
            "stuck_sentence": prose.fill("exp3.stuck", stuck="; ".join(stuck))
            if stuck
            else prose.fill("exp3.none_stuck"),
            "table": Table(
                ["load", "W", "N", "latency ms mean [P5-P95]", "switches/inf", "tier mix N/S/M %", "left start tier"],
                rows,
            ),
        },
        plots={"plot": ("exp3_hysteresis.png", draw)},
    )


def exp4(ctx: Context) -> Result:
    frames = kitti_frames(ctx.assets, ctx.sizes.inject_frames)
    cols = ["policy", "rate", "N", "latency ms mean [P5-P95]", "tier mix N/S/M %"]
    tables = {}
    for load, pols in (("idle", ("threshold", "safety")), ("heavy", ("threshold", "safety", "safety2"))):
        rows = []
        for pol in pols:
            for rate in ctx.sizes.rates:
                run = ctx.run(
                    ctx.cfg, pol, frames, level=ctx.level(PROFILES[load]), inject=person_injector(rate, seed=4)
                )
                s = run.summary
                rows.append([pol, f"{rate:.1f}", s["N"], _spread(run), _mix(s)])
        tables[load] = rows
    same = all(r[4] == tables["idle"][0][4] for r in tables["idle"])
    return Result(
        "exp4",
        {
            "r_idle": f"{ctx.r_idle:.3f}",
            "rates": ", ".join(f"{r:g}" for r in ctx.sizes.rates),
            "n": ctx.sizes.inject_frames,
            "lock_sentence": prose.fill("exp4.same" if same else "exp4.differs"),
            "idle_table": Table(cols, tables["idle"]),
            "heavy_table": Table(cols, tables["heavy"]),
        },
    )


def exp6(ctx: Context) -> Result:
    up, down, end = ctx.sizes.step_seconds
    frames = clip_frames(ctx.assets, 20)
    rows, runs = [], {}
    for pol in PAPER_POLICIES:
        with LoadGenerator(0.0) as gen:
            timer_up = threading.Timer(up, gen.set_level, args=(0.9,))
            timer_down = threading.Timer(down, gen.set_level, args=(0.0,))
            timer_up.start()
            timer_down.start()
            run = ctx.run(ctx.cfg, pol, frames, sampler=ctx.sampler, seconds=end)
            timer_up.cancel()
            timer_down.cancel()
        runs[pol] = run
        before = [s.base for s in run.steps if s.t < up]
        t_up = next((s.t - up for s in run.steps if s.t >= up and s.base == Tier.NANO), None)
        t_dn = next((s.t - down for s in run.steps if s.t >= down and s.base != Tier.NANO), None)
        rows.append([pol, before[-1].name if before else "-", _f(t_up, 2), _f(t_dn, 2)])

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
            "table": Table(["policy", "committed before", "up: s to NANO", "down: s to leave NANO"], rows),
        },
        plots={"plot": ("exp6_step_response.png", draw)},
    )


def exp7_8_10(ctx: Context, e1: dict) -> Result:
    frames = kitti_frames(ctx.assets, ctx.sizes.kitti_frames)
    summaries: dict[str, list[dict]] = {}
    for level in ("moderate", "heavy"):
        runs = [
            ctx.run(ctx.cfg, pol, frames, level=ctx.level(PROFILES[level]), source="kitti")
            for pol in PAPER_POLICIES + FIXED
        ]
        sums = [r.summary for r in runs]
        add_weighted_recall(sums)
        for s, r in zip(sums, runs):
            s["mean_ms"] = _lat(r)[0]
        summaries[level] = sums
    rows = [
        [
            level,
            s["policy"],
            _mix(s),
            _f(s["mean_ms"]),
            _f(s["a_bar"], 3),
            _f(s["swas"], 3),
            _f(s["swas_normalised"], 3),
            _f(s["swas_oracle"], 3),
            _f(s["swas_oracle_normalised"], 3),
            _f(s["weighted_recall"], 3),
        ]
        for level, sums in summaries.items()
        for s in sums
    ]
    by = {s["policy"]: s for s in summaries["heavy"]}
    gain = (by["safety2"]["swas_oracle"] - by["threshold"]["swas_oracle"]) / by["threshold"]["swas_oracle"]
    figures = {"swas_star_gain_heavy": gain}
    trows = []
    for s in summaries["moderate"]:
        if s["policy"] in FIXED:
            c = s["per_tier"][s["policy"][6:].upper()]
            lo, hi = c["recall_ci95"]
            trows.append(
                [
                    s["policy"][6:].upper(),
                    c["tp"],
                    c["tp"] + c["fn"],
                    _f(c["recall"], 3),
                    f"[{_f(lo, 3)}, {_f(hi, 3)}]",
                    _f(c["precision"], 3),
                    _f(c["map50"], 3),
                    _f(c["frame_miss_rate"], 3),
                ]
            )
    against = ""
    heavy = {pol: run for (lv, pol), run in e1.items() if lv == "heavy"}
    if "safety2" in heavy and "fixed-medium" in heavy:
        speed = _lat(heavy["fixed-medium"])[0] / _lat(heavy["safety2"])[0]
        retention = heavy["safety2"].summary["a_bar"] / heavy["fixed-medium"].summary["a_bar"]
        figures.update(safety2_speedup_heavy=speed, safety2_retention_heavy=retention)
        against = prose.fill(
            "exp7.against_the_paper",
            speedup=f"{speed:.2f}x",
            retention=f"{100 * retention:.0f} %",
            gain=f"{100 * gain:+.1f} %",
        )
    return Result(
        "exp7",
        {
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
            "tier_table": Table(
                ["tier", "TP", "GT VRUs", "recall", "95 % CI", "precision", "mAP50 (VRU)", "frame miss rate"], trows
            ),
            "against_the_paper": against,
        },
        figures=figures,
    )


def _pareto(ax: Any, points: list[tuple[str, float, float]], ylabel: str, title: str) -> None:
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


def exp5_10(ctx: Context) -> Result:
    """Exp. 5 (latency vs proxy accuracy, heavy) and Exp. 10 (latency vs weighted recall, moderate)."""
    base = kitti_frames(ctx.assets, ctx.sizes.kitti_frames)
    frames = base * ctx.sizes.pareto_repeat
    found: dict[str, list[dict]] = {}
    with LoadGenerator(0.0) as gen:
        for level in ("heavy", "moderate"):
            gen.set_level(PROFILES[level])
            time.sleep(1.0)
            sums = []
            for pol in PAPER_POLICIES + FIXED:
                run = ctx.run(ctx.cfg, pol, frames, sampler=ctx.sampler, source="kitti-slideshow")
                s = run.summary
                s["spread"], s["mean_ms"] = _spread(run), _lat(run)[0]
                sums.append(s)
            add_weighted_recall(sums)
            found[level] = sums
    rows5 = [[s["policy"], s["N"], _mix(s), s["spread"], _f(s["a_bar"], 3)] for s in found["heavy"]]
    rows10 = [
        [s["policy"], s["N"], _mix(s), s["spread"], _f(s["weighted_recall"], 3), s["weighted_recall_ref"] or "-"]
        for s in found["moderate"]
    ]

    def draw(plt: Any) -> Any:
        fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 4.5))
        _pareto(
            a1,
            [(s["policy"], s["mean_ms"], s["a_bar"]) for s in found["heavy"]],
            "mean accuracy proxy a_bar",
            "Exp. 5, heavy load",
        )
        _pareto(
            a2,
            [
                (s["policy"], s["mean_ms"], s["weighted_recall"])
                for s in found["moderate"]
                if s["weighted_recall"] is not None
            ],
            "tier-weighted VRU recall",
            "Exp. 10, moderate load",
        )
        return fig

    return Result(
        "exp5",
        {
            "base": len(base),
            "repeat": ctx.sizes.pareto_repeat,
            "n": len(frames),
            "machine": platform.machine(),
            "heavy_table": Table(["policy", "N", "tier mix N/S/M %", "latency ms mean [P5-P95]", "a_bar"], rows5),
            "moderate_table": Table(
                ["policy", "N", "tier mix N/S/M %", "latency ms mean [P5-P95]", "weighted VRU recall", "ref"], rows10
            ),
        },
        plots={"plot": ("exp5_exp10_pareto.png", draw)},
    )


# ---------------------------------------------------------------- beyond the paper

VARIANTS: dict[str, tuple[str, dict]] = {  # label -> (policy, config changes)
    "safety2+probe": ("safety2", {"probe": {"enabled": True}}),
    "safety2+track": ("safety2", {"track": {"enabled": True}}),
    "safety2+deadline": ("safety2", {"deadline": {"deadline_ms": 50.0}}),
    "safety2+probe+track": ("safety2", {"probe": {"enabled": True}, "track": {"enabled": True}}),
}


def _variant_cfg(cfg: Config, changes: dict) -> Config:
    pol = cfg.policy
    for key, vals in changes.items():
        pol = replace(pol, **{key: replace(getattr(pol, key), **vals)})
    return replace(cfg, policy=pol)


def reference_tracks(steps, window_s: float = 0.5, conf: float = 0.25) -> list[list[tuple[int, tuple]]]:
    """VRU tracks from a run's detections: lists of (frame index, box)."""
    tr = VruTracker(0.3, window_s)
    tracks: dict[int, list] = {}
    for i, s in enumerate(steps):
        boxes = [d.box for d in s.detections if d.label in VRU_LABELS and d.conf >= conf]
        for track, box in zip(tr.update(boxes, s.t), boxes):
            tracks.setdefault(track.id, []).append((i, box))
    return list(tracks.values())


def blind_delays(tracks, steps, fps: float, conf: float = 0.25) -> tuple[list[float], int]:
    """Delay from each reference track's first detection to the policy's first matching one."""
    delays, missed = [], 0
    for track in tracks:
        first = track[0][0]
        hit = next(
            (
                i
                for i, box in track
                if any(d.label in VRU_LABELS and d.conf >= conf and iou(d.box, box) >= 0.5 for d in steps[i].detections)
            ),
            None,
        )
        if hit is None:
            missed += 1
        else:
            delays.append((hit - first) / fps)
    return delays, missed


def track_sentence(same: bool) -> str:
    return prose.fill("beyond.track_same" if same else "beyond.track_differs")


@dataclass
class _Synthetic:
    """The beyond-the-paper runs under synthetic pressure: table rows, Pareto points, blind-time rows."""

    rows: list = field(default_factory=list)
    pareto: dict = field(default_factory=dict)
    blind_rows: list = field(default_factory=list)
    worst_long: dict[str, float] = field(default_factory=dict)  # label -> max blind s of long tracks


def _beyond_synthetic(ctx: Context, kitti: list[Frame], clip: list[Frame]) -> _Synthetic:
    labels = list(FIXED + PAPER_POLICIES) + list(VARIANTS)
    out = _Synthetic()
    # pseudo ground truth on the clip: fixed-MEDIUM's VRU detections
    ref = ctx.run(ctx.cfg, "fixed-medium", clip, level=lambda t: 0.0)
    clip_gt = [
        Frame(
            f.image,
            [
                {"label": "person", "box": list(d.box), "ignore": False}
                for d in s.detections
                if d.label in VRU_LABELS and d.conf >= 0.25
            ],
        )
        for f, s in zip(clip, ref.steps)
    ]
    tracks = reference_tracks(ref.steps)
    long_tracks = [t for t in tracks if (t[-1][0] - t[0][0]) / 10.0 >= ctx.cfg.policy.probe.interval_s]
    inputs = (("KITTI slideshow", kitti, ctx.sizes.slideshow_repeat), ("demo clip", clip_gt, 1))
    for data_name, frames, repeat in inputs:
        for level in ("moderate", "heavy"):
            runs = {}
            for label in labels:
                pol, changes = VARIANTS.get(label, (label, {}))
                runs[label] = ctx.run(
                    _variant_cfg(ctx.cfg, changes),
                    pol,
                    frames,
                    level=ctx.level(PROFILES[level]),
                    repeat=repeat,
                    label=label,
                    source=data_name,
                )
            sums = []
            for run in runs.values():
                s = run.summary
                s["mean_ms"], s["p95_ms"] = _lat(run)
                s["probes"] = sum(st.probe for st in run.steps)
                sums.append(s)
            add_weighted_recall(sums)
            for s in sums:
                v = s["vru"] or {}
                out.rows.append(
                    [
                        data_name,
                        level,
                        s["policy"],
                        _f(s["mean_ms"]),
                        _f(s["p95_ms"]),
                        _mix(s),
                        _f(s["weighted_recall"], 3),
                        _f(v.get("recall"), 3),
                        _f(v.get("frame_miss_rate"), 3),
                        s["probes"],
                    ]
                )
                out.pareto[(data_name, level, s["policy"])] = (s["mean_ms"], s["weighted_recall"])
            if data_name == "demo clip" and level == "heavy":
                for label, run in runs.items():
                    d, missed = blind_delays(tracks, run.steps, 10.0)
                    dl, ml = blind_delays(long_tracks, run.steps, 10.0)
                    out.blind_rows.append(
                        [
                            label,
                            len(tracks),
                            missed,
                            _f(statistics.median(d), 2) if d else "-",
                            _f(_p95(d), 2) if d else "-",
                            _f(max(d), 2) if d else "-",
                            f"{len(long_tracks) - ml}/{len(long_tracks)}",
                            _f(max(dl), 2) if dl else "-",
                        ]
                    )
                    out.worst_long[label] = max(dl) if dl else float("nan")
    return out


def _beyond_live(ctx: Context, clip: list[Frame]) -> dict[str, RunResult]:
    """The deadline only matters when real load stretches latency: burst load, live monitor."""
    live = {}
    with LoadGenerator(PROFILES["burst"]):
        time.sleep(1.0)
        for label in ("fixed-medium", "safety2", "safety2+deadline", "safety2+probe"):
            pol, changes = VARIANTS.get(label, (label, {}))
            live[label] = ctx.run(
                _variant_cfg(ctx.cfg, changes), pol, clip[: ctx.sizes.live_frames * 2], sampler=ctx.sampler, label=label
            )
    return live


def _live_row(label: str, run: RunResult) -> list[object]:
    mean, p95 = _lat(run)
    over = sum(s.latency_ms > 50.0 for s in run.steps) / max(1, len(run.steps))
    return [label, _f(mean), _f(p95), _f(100 * over, 0), _mix(run.summary), sum(s.probe for s in run.steps)]


def _beyond_defaults(ctx: Context, syn: _Synthetic, live: dict[str, RunResult]) -> str:
    """Where the options lose (probe cost against blind time), and why the defaults are off."""
    blind = {r[0]: r for r in syn.blind_rows}
    if "safety2" not in blind or "safety2+probe" not in blind or "safety2" not in live or "safety2+probe" not in live:
        return ""
    rows = syn.rows
    track_same = all(
        r[5:9] == s[5:9] for r in rows for s in rows if r[2] == "safety2+track" and s[2] == "safety2" and r[:2] == s[:2]
    )
    (probe_mean, probe_p95), (base_mean, base_p95) = _lat(live["safety2+probe"]), _lat(live["safety2"])
    worst = syn.worst_long.get("safety2+probe", float("nan"))
    within = worst <= ctx.cfg.policy.probe.interval_s + 0.1 + 1e-9
    return prose.fill(
        "beyond.defaults",
        cost_mean=f"{probe_mean - base_mean:+.1f}",
        cost_p95=f"{probe_p95 - base_p95:+.1f}",
        found_without=blind["safety2"][6],
        found_with=blind["safety2+probe"][6],
        worst=blind["safety2+probe"][7],
        bound_word="within" if within else "OUTSIDE",
        track_sentence=track_sentence(track_same),
    )


def beyond(ctx: Context) -> Result:
    sizes = ctx.sizes
    kitti = kitti_frames(ctx.assets, sizes.kitti_frames)
    clip = clip_frames(ctx.assets, sizes.clip_frames)
    syn = _beyond_synthetic(ctx, kitti, clip)
    live = _beyond_live(ctx, clip)
    figures = {f"blind_max_long_{label}": v for label, v in syn.worst_long.items()}
    if "safety2" in live and "safety2+probe" in live:
        figures["probe_cost_mean_ms"] = _lat(live["safety2+probe"])[0] - _lat(live["safety2"])[0]

    def draw(plt: Any) -> Any:
        fig, axes = plt.subplots(1, 2, figsize=(11, 4))
        for ax, data_name in zip(axes, ("KITTI slideshow", "demo clip")):
            for (dn, level, pol), (x, y) in syn.pareto.items():
                if dn == data_name and level == "heavy" and y is not None:
                    ax.scatter(x, y, marker="s" if "+" in pol else "o")
                    ax.annotate(pol, (x, y), fontsize=6)
            ax.set_title(f"{data_name}, heavy")
            ax.set_xlabel("mean latency (ms)")
            ax.set_ylabel("weighted VRU recall")
        return fig

    return Result(
        "beyond",
        {
            "repeat": sizes.slideshow_repeat,
            "clip_frames": sizes.clip_frames,
            "table": Table(
                [
                    "input",
                    "load",
                    "policy",
                    "mean ms",
                    "P95 ms",
                    "tier mix N/S/M %",
                    "weighted VRU recall",
                    "VRU recall",
                    "frame miss rate",
                    "probes",
                ],
                syn.rows,
            ),
            "blind_table": Table(
                ["policy", "tracks", "never found", "median s", "P95 s", "max s", "long tracks found", "max s (long)"],
                syn.blind_rows,
            ),
            "live_table": Table(
                ["policy", "mean ms", "P95 ms", "% frames over 50 ms", "tier mix N/S/M %", "probes"],
                [_live_row(label, run) for label, run in live.items()],
            ),
            "defaults": _beyond_defaults(ctx, syn, live),
        },
        figures=figures,
        plots={"plot": ("beyond_pareto.png", draw)},
    )


# ---------------------------------------------------------------- driver


def source_commit() -> str:
    """The commit results.md is generated from (with '+changes' when the tree is dirty)."""
    import subprocess

    root = Path(__file__).resolve().parents[2]
    try:
        rev = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "--short=12", "HEAD"], capture_output=True, text=True, timeout=10
        ).stdout.strip()
        dirty = subprocess.run(
            # its own outputs (written before this is asked) do not make the tree dirty
            [
                "git",
                "-C",
                str(root),
                "status",
                "--porcelain",
                "--untracked-files=no",
                "--",
                ".",
                ":!docs/results.md",
                ":!docs/img",
            ],
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown (no git)"
    return (rev + (" +uncommitted changes" if dirty else "")) if rev else "unknown (not a git checkout)"


EXPERIMENTS = ("loadgen", "exp1", "exp2", "exp3", "exp4", "exp5", "exp6", "exp7", "beyond")


def run_all(
    out: Path, quick: bool = False, only: Sequence[str] | None = None, command: str = "", progress: bool | None = False
) -> Path:
    """Run the experiments (``only`` a subset), write ``out`` and its plots under ``out.parent/img``.

    ``progress``: a tqdm bar per experiment on stderr (one tick per policy run); None shows it
    on a terminal only.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from tqdm import tqdm

    assets = find_assets()
    sizes = Sizes.quick() if quick else Sizes()
    cfg = dev_config(assets)
    img = out.parent / "img"
    img.mkdir(parents=True, exist_ok=True)
    sampler = PressureSampler(cfg.monitor)
    t0 = time.monotonic()
    cal = calibrate(sampler.sample, replace(cfg.calibration, n_idle=sizes.calib_n, retries=0), cfg.monitor.hz)
    lib = ModelLibrary.from_config(cfg)
    ctx = Context(cfg, lib, sampler, cal.r_idle, (cal.theta_low, cal.theta_high), sizes, img, assets, plt=plt)
    e1: dict = {}  # Exp. 1's runs feed the paper comparison in exp7
    steps: dict[str, Callable[[Context], Result]] = {
        "loadgen": exp_loadgen,
        "exp1": exp1,
        "exp2": exp2,
        "exp3": exp3,
        "exp4": exp4,
        "exp5": exp5_10,
        "exp6": exp6,
        "exp7": lambda c: exp7_8_10(c, e1),
        "beyond": beyond,
    }
    sections = []
    for name in EXPERIMENTS:
        if only and name not in only:
            continue
        with tqdm(desc=name, unit="run", disable=None if progress is None else not progress, leave=True) as bar:
            ctx.progress = bar
            result = steps[name](ctx)
        ctx.progress = None
        if name == "exp1":
            e1.update(result.runs)
        ctx.figures.update(result.figures)
        sections.append(render(ctx, result))
    sections.append(prose.fill("exp9"))
    head = prose.fill(
        "head",
        command=command or "rams-experiments",
        date=f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M}",
        version=__version__,
        **_machine(),
        memory=f"{psutil.virtual_memory().total / 2**30:.0f}",
        python=f"{platform.python_implementation()} {platform.python_version()}",
        seconds=f"{time.monotonic() - t0:.0f}",
        r_idle=f"{cal.r_idle:.3f}",
        theta_low=f"{cal.theta_low:.3f}",
        theta_high=f"{cal.theta_high:.3f}",
        cpu_source=cfg.monitor.cpu_source,
        commit=source_commit(),
        quick=prose.fill("head.quick") if quick else "",
    )
    out.write_text(head + "\n\n" + "\n\n".join(sections) + "\n")
    return out
