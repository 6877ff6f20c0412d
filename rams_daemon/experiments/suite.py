"""The paper's experiments and the beyond-the-paper evaluation, written to docs/results.md."""

from __future__ import annotations

import math
import platform
import statistics
import time
from dataclasses import dataclass, field, replace
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable, Optional, Sequence

import psutil

from .. import __version__
from ..boxes import iou
from ..calibration import calibrate
from ..config import Config
from ..loadgen import PROFILES, LoadGenerator, measure_cpu
from ..models import ModelLibrary
from ..pressure import PressureSampler
from ..report.render import add_weighted_recall
from ..tiers import Tier
from ..tracker import VruTracker
from ..vru import VRU_LABELS
from .harness import Frame, RunResult, clip_frames, dev_config, find_assets, kitti_frames, person_injector, run_policy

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
    kitti_frames: Optional[int] = None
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
    def quick(cls) -> "Sizes":
        return cls(live_frames=3, sweep_frames=2, w_frames=6, inject_frames=4, step_seconds=(0.6, 1.2, 1.8),
                   kitti_frames=6, clip_frames=12, slideshow_repeat=2, pareto_repeat=1, calib_n=3, loadgen_s=0.6,
                   levels=("idle", "heavy"), lambdas=(0.0, 1.0), ws=(1, 3), rates=(0.0, 1.0))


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
    sections: list[str] = field(default_factory=list)
    figures: dict[str, float] = field(default_factory=dict)
    plt: object = None

    def level(self, lam: float) -> Callable[[float], float]:
        r = self.r_idle + self.cfg.monitor.w_c * lam
        return lambda t: r


# ---------------------------------------------------------------- helpers

def _f(x, nd=1):
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return f"{x:.{nd}f}" if isinstance(x, float) else str(x)


def _table(cols: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    out = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def _mix(s: dict) -> str:
    return "/".join(f"{100 * s['tier_share'].get(t, 0):.0f}" for t in TIER_NAMES)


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


def _conditions(rows: Sequence[Sequence[str]]) -> str:
    return _table(["", "paper", "here", "why different"], rows) + "\n\n"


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


def _save(ctx: Context, fig, name: str) -> str:
    path = ctx.img_dir / name
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    ctx.plt.close(fig)
    return f"![{name}](img/{name})"


def _with(cfg: Config, **policy_changes) -> Config:
    return replace(cfg, policy=replace(cfg.policy, **policy_changes))


# ---------------------------------------------------------------- experiments

def exp_loadgen(ctx: Context) -> None:
    rows = []
    with LoadGenerator(0.0) as gen:
        for name, lam in PROFILES.items():
            gen.set_level(lam)
            measure_cpu(0.5)
            got = measure_cpu(ctx.sizes.loadgen_s)
            rows.append([name, f"{lam:.2f}", f"{got:.3f}", f"{100 * (got - lam):+.1f}"])
    ctx.sections.append("## Load generator: requested vs achieved system CPU\n\n"
                        f"`rams loadgen` workers: one process per core ({psutil.cpu_count()}), 10 ms duty cycle; "
                        "achieved = psutil system CPU while the level was held.\n\n"
                        + _table(["profile", "requested", "achieved", "points off"], rows))


def exp1(ctx: Context) -> dict:
    frames = clip_frames(ctx.assets, ctx.sizes.live_frames)
    results: dict[tuple[str, str], RunResult] = {}
    rows = []
    with LoadGenerator(0.0) as gen:
        for level in ctx.sizes.levels:
            gen.set_level(PROFILES[level])
            time.sleep(1.0)
            for pol in PAPER_POLICIES + FIXED:
                run = run_policy(ctx.lib, ctx.cfg, pol, frames, theta=ctx.theta, sampler=ctx.sampler,
                                 source="vtest.avi")
                results[(level, pol)] = run
                s = run.summary
                rows.append([level, pol, s["N"], _spread(run), _mix(s), _f(s["a_bar"], 3),
                             _f(s["switches_per_inference"], 3), s["stalls"]])
    stalls = sum(r.summary["stalls"] for r in results.values())
    frames_total = sum(r.summary["N"] for r in results.values())
    ctx.figures["exp1_stall_rate"] = stalls / max(1, frames_total)
    ctx.sections.append(
        "## Exp. 1 — latency and tier mix per load profile (real load, live monitor)\n\n"
        f"Fail-safe stalls: {stalls} in {frames_total} frames (stall = no new sample for more than one "
        f"interval past the one expected, stall_tolerance = {ctx.cfg.monitor.stall_tolerance:g}; "
        "benchmarks/bench_failsafe.py measures it under rams loadgen).\n\n"
        f"Demo clip, {ctx.sizes.live_frames} frames per run back to back, `rams loadgen` at each profile, "
        f"pressure from the real monitor (cpu_source = {ctx.cfg.monitor.cpu_source}); thresholds "
        f"{ctx.theta[0]:.3f} / {ctx.theta[1]:.3f} from idle calibration.\n\n"
        + _table(["load", "policy", "N", "latency ms mean [P5-P95]", "tier mix N/S/M %", "a_bar", "switches/inf",
                  "stalls"], rows))
    plt = ctx.plt
    fig, ax = plt.subplots(figsize=(9, 4))
    for pol in PAPER_POLICIES + FIXED:
        ax.plot(ctx.sizes.levels, [_lat(results[(lv, pol)])[0] for lv in ctx.sizes.levels], marker="o", label=pol)
    ax.set_ylabel("mean latency (ms)")
    ax.set_xlabel("load profile")
    ax.legend(fontsize=7, ncol=2)
    ctx.sections.append(_save(ctx, fig, "exp1_latency_per_load.png"))
    return results


def exp2(ctx: Context) -> None:
    frames = clip_frames(ctx.assets, ctx.sizes.sweep_frames)
    rows, rs, mixes = [], [], []
    w = ctx.cfg.policy.safety.hysteresis
    with LoadGenerator(0.0) as gen:
        for lam in ctx.sizes.lambdas:
            gen.set_level(lam)
            time.sleep(1.0)
            run = run_policy(ctx.lib, ctx.cfg, "safety", frames, theta=ctx.theta, sampler=ctx.sampler,
                             source="vtest.avi")
            r = [s.r for s in run.steps if s.r is not None]
            mean_r = statistics.fmean(r) if r else float("nan")
            rs.append(mean_r)
            mixes.append(run.summary["tier_share"])
            rows.append([f"{lam:.1f}", run.summary["N"], f"{mean_r:.3f}", _mix(run.summary), _spread(run)])
    r_breaks = [i for i, (a, b) in enumerate(zip(rs, rs[1:])) if b < a]
    tier_mono, t_breaks = cumulative_monotone(mixes)
    lam = ctx.sizes.lambdas
    where = lambda idx: ", ".join(f"{lam[i]:.1f} -> {lam[i + 1]:.1f}" for i in idx)  # noqa: E731
    r_text = ("Mean R is monotone (non-decreasing) in lambda." if not r_breaks
              else f"Mean R is NOT monotone: it falls at lambda {where(r_breaks)}.")
    tier_text = ("The tier assignment is monotone: the share at or below each tier never falls as lambda grows"
                 if tier_mono else
                 f"The tier assignment is NOT monotone: the share at or below a tier falls at lambda {where(t_breaks)}")
    ctx.figures["exp2_r_monotone"] = float(not r_breaks)
    ctx.figures["exp2_tier_monotone"] = float(tier_mono)
    ctx.sections.append(
        f"## Exp. 2 — lambda sweep (real load, safety policy, W = {w})\n\n"
        + _conditions([
            ["policy, W", "safety, W = 3", f"safety, W = {w}", "-"],
            ["N per lambda", "100", str(ctx.sizes.sweep_frames), "-"],
            ["device", "i7-1165G7", f"{platform.machine()}, {psutil.cpu_count()} cores, shared",
             "the machine at hand; other jobs add load the monitor sees"],
            ["input", "KITTI replay", "demo clip (vtest.avi), back to back", "live load needs frames in real time"]])
        + r_text + " " + tier_text + " (checked on the whole mix, not the modal tier).\n\n"
        + _table(["lambda", "N", "mean R", "tier mix N/S/M %", "latency ms mean [P5-P95]"], rows))
    fig, ax = ctx.plt.subplots(figsize=(7, 3.5))
    ax.plot(lam, rs, marker="o", label="mean R")
    for th, name in zip(ctx.theta, ("theta_low", "theta_high")):
        ax.axhline(th, ls="--", lw=0.8, color="gray")
        ax.annotate(name, (lam[-1], th), xytext=(2, 2), textcoords="offset points", fontsize=7, ha="right")
    ax.set_xlabel("requested load lambda")
    ax.set_ylabel("R")
    ax.legend(fontsize=7, loc="upper left")
    ctx.sections.append(_save(ctx, fig, "exp2_lambda_sweep.png"))


def exp3(ctx: Context) -> None:
    frames = clip_frames(ctx.assets, ctx.sizes.w_frames)
    rows, stuck = [], []
    sw: dict[str, list[float]] = {}
    with LoadGenerator(0.0) as gen:
        for level in ("moderate", "heavy"):
            gen.set_level(PROFILES[level])
            time.sleep(1.0)
            for w in ctx.sizes.ws:
                cfg = _with(ctx.cfg, threshold=replace(ctx.cfg.policy.threshold, hysteresis=w))
                run = run_policy(ctx.lib, cfg, "threshold", frames, theta=ctx.theta, sampler=ctx.sampler,
                                 source="vtest.avi")
                s = run.summary
                left = any(st.tier != Tier.SMALL for st in run.steps)  # the committed start tier is SMALL
                if not left:
                    stuck.append(f"W = {w} at {level}")
                sw.setdefault(level, []).append(s["switches_per_inference"])
                rows.append([level, w, s["N"], _spread(run), _f(s["switches_per_inference"], 3), _mix(s),
                             "yes" if left else "no (never left SMALL)"])
    ctx.sections.append(
        "## Exp. 3 — hysteresis W (real load, live monitor, threshold policy)\n\n"
        + _conditions([
            ["load", "moderate and heavy", "rams loadgen moderate and heavy", "-"],
            ["W", "1, 2, 3, 4, 5, 7, 10", ", ".join(map(str, ctx.sizes.ws)), "the issue's subset"],
            ["N per cell", "60", str(ctx.sizes.w_frames), "-"],
            ["device", "Jetson Orin TRT", f"{platform.machine()} CPU, shared", "no Jetson here"]])
        + ("Runs that never left the start tier (SMALL): " + "; ".join(stuck) + ". Each run starts from "
           "SMALL and needs W consecutive samples beyond a threshold to commit, so a long W on a short run "
           "can end before it commits.\n\n" if stuck else "Every run left the start tier (SMALL).\n\n")
        + _table(["load", "W", "N", "latency ms mean [P5-P95]", "switches/inf", "tier mix N/S/M %",
                  "left start tier"], rows))
    fig, ax = ctx.plt.subplots(figsize=(6, 3.5))
    for level, values in sw.items():
        ax.plot(ctx.sizes.ws, values, marker="o", label=level)
    ax.set_xlabel("W")
    ax.set_ylabel("switches per inference")
    ax.legend(fontsize=7)
    ctx.sections.append(_save(ctx, fig, "exp3_hysteresis.png"))


def exp4(ctx: Context) -> None:
    frames = kitti_frames(ctx.assets, ctx.sizes.inject_frames)
    sections = []
    for load, pols in (("idle", ("threshold", "safety")), ("heavy", ("threshold", "safety", "safety2"))):
        rows = []
        for pol in pols:
            for rate in ctx.sizes.rates:
                run = run_policy(ctx.lib, ctx.cfg, pol, frames, theta=ctx.theta, level=ctx.level(PROFILES[load]),
                                 inject=person_injector(rate, seed=4))
                s = run.summary
                rows.append([pol, f"{rate:.1f}", s["N"], _spread(run), _mix(s)])
        sections.append((load, rows))
    (_, idle_rows), (_, heavy_rows) = sections
    same = all(r[4] == idle_rows[0][4] for r in idle_rows)
    ctx.sections.append(
        "## Exp. 4 — VRU injection rate (a near person injected into the detections)\n\n"
        + _conditions([
            ["load", "idle", f"idle: synthetic R = R_idle ({ctx.r_idle:.3f}) < theta_low",
             "a shared machine is never idle; R_idle is what calibration measured"],
            ["policies", "safety vs threshold", "safety vs threshold (+ heavy variant with safety2)", "-"],
            ["rates", "0, .1, .2, .4, .6, .8, 1", ", ".join(f"{r:g}" for r in ctx.sizes.rates), "-"],
            ["N per cell", "50", str(ctx.sizes.inject_frames), "-"]])
        + "At idle the base tier is MEDIUM, so the lock (at least SMALL) "
        + ("has no effect: every cell has the same tier mix, as the paper reports.\n\n" if same else
           "changes the tier mix in some cells (see the table), unlike the paper's report.\n\n")
        + _table(["policy", "rate", "N", "latency ms mean [P5-P95]", "tier mix N/S/M %"], idle_rows)
        + "\n\nExtra, heavy synthetic pressure (the lock's effect):\n\n"
        + _table(["policy", "rate", "N", "latency ms mean [P5-P95]", "tier mix N/S/M %"], heavy_rows))


def exp6(ctx: Context) -> None:
    up, down, end = ctx.sizes.step_seconds
    frames = clip_frames(ctx.assets, 20)
    rows = []
    fig, ax = ctx.plt.subplots(figsize=(9, 4))
    for k, pol in enumerate(PAPER_POLICIES):
        with LoadGenerator(0.0) as gen:
            import threading

            timer_up = threading.Timer(up, gen.set_level, args=(0.9,))
            timer_down = threading.Timer(down, gen.set_level, args=(0.0,))
            timer_up.start()
            timer_down.start()
            run = run_policy(ctx.lib, ctx.cfg, pol, frames, theta=ctx.theta, sampler=ctx.sampler, seconds=end)
            timer_up.cancel()
            timer_down.cancel()
        before = [s.base for s in run.steps if s.t < up]
        t_up = next((s.t - up for s in run.steps if s.t >= up and s.base == Tier.NANO), None)
        t_dn = next((s.t - down for s in run.steps if s.t >= down and s.base != Tier.NANO), None)
        rows.append([pol, before[-1].name if before else "-", _f(t_up, 2), _f(t_dn, 2)])
        ax.step([s.t for s in run.steps], [int(s.base) + 0.05 * k for s in run.steps], where="post", label=pol, lw=0.9)
    ax.axvline(up, ls="--", color="gray")
    ax.axvline(down, ls="--", color="gray")
    ax.set_yticks(range(3), TIER_NAMES)
    ax.set_xlabel("time (s)")
    ax.legend(fontsize=7)
    ctx.sections.append(
        f"## Exp. 6 — step load (0 -> 0.9 at {up:g} s -> 0 at {down:g} s, real load, live monitor)\n\n"
        "Time to commit: from the step to the first frame whose committed (pressure) tier is NANO (up) / above "
        "NANO (down), so VRU locks on the clip's pedestrians do not hide the switch; '-' = never.\n\n"
        + _table(["policy", "committed before", "up: s to NANO", "down: s to leave NANO"], rows)
        + "\n\n" + _save(ctx, fig, "exp6_step_response.png"))


def exp7_8_10(ctx: Context, e1: dict) -> None:
    frames = kitti_frames(ctx.assets, ctx.sizes.kitti_frames)
    summaries: dict[str, list[dict]] = {}
    for level in ("moderate", "heavy"):
        runs = [run_policy(ctx.lib, ctx.cfg, pol, frames, theta=ctx.theta, level=ctx.level(PROFILES[level]),
                           source="kitti") for pol in PAPER_POLICIES + FIXED]
        sums = [r.summary for r in runs]
        add_weighted_recall(sums)
        for s, r in zip(sums, runs):
            s["mean_ms"] = _lat(r)[0]
        summaries[level] = sums
    rows = []
    for level, sums in summaries.items():
        for s in sums:
            rows.append([level, s["policy"], _mix(s), _f(s["mean_ms"]), _f(s["a_bar"], 3), _f(s["swas"], 3),
                         _f(s["swas_normalised"], 3), _f(s["swas_oracle"], 3), _f(s["swas_oracle_normalised"], 3),
                         _f(s["weighted_recall"], 3)])
    by = {s["policy"]: s for s in summaries["heavy"]}
    gain = (by["safety2"]["swas_oracle"] - by["threshold"]["swas_oracle"]) / by["threshold"]["swas_oracle"]
    ctx.figures["swas_star_gain_heavy"] = gain
    ctx.sections.append(
        "## Exp. 7 — SWAS and SWAS* per policy (KITTI frames, synthetic moderate/heavy pressure, beta = 2)\n\n"
        "SWAS as eq. (SWAS); (norm.) divides by sum(1 + beta v_i). Latency here is idle-machine latency "
        "of the tiers chosen (the pressure is synthetic).\n\n"
        + _table(["load", "policy", "tier mix N/S/M %", "mean ms", "a_bar", "SWAS", "SWAS (norm.)", "SWAS*",
                  "SWAS* (norm.)", "weighted VRU recall"], rows)
        + f"\n\nsafety2's SWAS* over threshold under heavy load: {100 * gain:+.1f} % (paper: +25.4 %).")
    trows = []
    for s in summaries["moderate"]:
        if s["policy"] in FIXED:
            c = s["per_tier"][s["policy"][6:].upper()]
            lo, hi = c["recall_ci95"]
            trows.append([s["policy"][6:].upper(), c["tp"], c["tp"] + c["fn"], _f(c["recall"], 3),
                          f"[{_f(lo, 3)}, {_f(hi, 3)}]", _f(c["precision"], 3), _f(c["map50"], 3),
                          _f(c["frame_miss_rate"], 3)])
    ctx.sections.append("## Exp. 8 — per-tier VRU recall (KITTI, IoU >= 0.5, Wilson 95 % CI)\n\n"
                        + _table(["tier", "TP", "GT VRUs", "recall", "95 % CI", "precision", "mAP50 (VRU)",
                                  "frame miss rate"], trows))
    heavy = {pol: run for (lv, pol), run in e1.items() if lv == "heavy"}
    if "safety2" in heavy and "fixed-medium" in heavy:
        speed = _lat(heavy["fixed-medium"])[0] / _lat(heavy["safety2"])[0]
        retention = heavy["safety2"].summary["a_bar"] / heavy["fixed-medium"].summary["a_bar"]
        ctx.figures["safety2_speedup_heavy"] = speed
        ctx.figures["safety2_retention_heavy"] = retention
        ctx.sections.append(
            "## Against the paper\n\n"
            + _table(["figure", "here", "paper"], [
                ["fixed-MEDIUM latency / safety2 latency, heavy load (Exp. 1)", f"{speed:.2f}x", "5.6x"],
                ["safety2 proxy accuracy retention vs fixed-MEDIUM, heavy", f"{100 * retention:.0f} %", "74 %"],
                ["safety2 SWAS* gain over threshold, heavy (Exp. 7)", f"{100 * gain:+.1f} %", "+25.4 %"]])
            + "\n\nThe dev tiers are one YOLOv8n at three input sizes (about 3.5x latency range here), not "
              "yolov8n/s/m (the paper's ~37x range), so speed-ups are bounded by the smaller range.")


def _pareto(ax, points: list[tuple[str, float, float]], ylabel: str, title: str) -> None:
    """Scatter with labels offset in turn above/below, fixed-MEDIUM marked as the reference."""
    for k, (name, x, y) in enumerate(sorted(points, key=lambda p: p[1])):
        ref = name == "fixed-medium"
        ax.scatter(x, y, marker="^" if name.startswith("fixed-") else "o", color="gray" if ref else None,
                   s=50 if ref else 30, zorder=3)
        ax.annotate(name + (" (reference)" if ref else ""), (x, y), xytext=(4, 8 if k % 2 else -12),
                    textcoords="offset points", fontsize=7)
    ax.set_xlabel("mean latency (ms)")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    ax.margins(0.15)


def exp5_10(ctx: Context) -> None:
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
                run = run_policy(ctx.lib, ctx.cfg, pol, frames, theta=ctx.theta, sampler=ctx.sampler,
                                 source="kitti-slideshow")
                s = run.summary
                s["spread"], s["mean_ms"] = _spread(run), _lat(run)[0]
                sums.append(s)
            add_weighted_recall(sums)
            found[level] = sums
    n = len(frames)
    cond = _conditions([
        ["input", "KITTI replay, N = 200", f"the {len(base)} shared KITTI frames as a slideshow x"
         f"{ctx.sizes.pareto_repeat}, N = {n}", "only 50 labelled frames are shared"],
        ["load", "heavy (Exp. 5); Exp. 10 across loads", "rams loadgen heavy (Exp. 5), moderate (Exp. 10), "
         "live monitor", "-"],
        ["device", "Jetson Orin TRT", f"{platform.machine()} CPU, shared", "no Jetson here"]])
    rows5 = [[s["policy"], s["N"], _mix(s), s["spread"], _f(s["a_bar"], 3)] for s in found["heavy"]]
    rows10 = [[s["policy"], s["N"], _mix(s), s["spread"], _f(s["weighted_recall"], 3),
               s["weighted_recall_ref"] or "-"] for s in found["moderate"]]
    fig, (a1, a2) = ctx.plt.subplots(1, 2, figsize=(12, 4.5))
    _pareto(a1, [(s["policy"], s["mean_ms"], s["a_bar"]) for s in found["heavy"]], "mean accuracy proxy a_bar",
            "Exp. 5, heavy load")
    _pareto(a2, [(s["policy"], s["mean_ms"], s["weighted_recall"]) for s in found["moderate"]
                 if s["weighted_recall"] is not None], "tier-weighted VRU recall", "Exp. 10, moderate load")
    ctx.sections.append(
        "## Exp. 5 and Exp. 10 — Pareto fronts\n\n" + cond
        + "Exp. 5, heavy load (fixed-medium is the reference):\n\n"
        + _table(["policy", "N", "tier mix N/S/M %", "latency ms mean [P5-P95]", "a_bar"], rows5)
        + "\n\nExp. 10, moderate load (weighted recall from the fixed-tier runs' per-tier recall):\n\n"
        + _table(["policy", "N", "tier mix N/S/M %", "latency ms mean [P5-P95]", "weighted VRU recall", "ref"],
                 rows10)
        + "\n\n" + _save(ctx, fig, "exp5_exp10_pareto.png"))


# ---------------------------------------------------------------- beyond the paper

VARIANTS = {  # label -> (policy, config changes)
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
        hit = next((i for i, box in track if any(
            d.label in VRU_LABELS and d.conf >= conf and iou(d.box, box) >= 0.5 for d in steps[i].detections)), None)
        if hit is None:
            missed += 1
        else:
            delays.append((hit - first) / fps)
    return delays, missed


def track_sentence(same: bool) -> str:
    if same:
        return ("- The track-held lock changed nothing measurable on these inputs (same tier mix and recall as "
                "safety2): the clip's pedestrians are re-detected within the 0.5 s window anyway, and the KITTI "
                "slideshow has no object continuity. It earns its place on sparse detections (a VRU that the "
                "cheap tier detects intermittently) and bounds lock time with max_hold_s. Default: off.\n")
    return ("- The track-held lock changed the tier mix or recall against safety2 (table above): see the rows "
            "marked safety2+track for which way. Default: off until measured on the deployment's own data.\n")


def beyond(ctx: Context) -> None:
    sizes = ctx.sizes
    labels = list(FIXED + PAPER_POLICIES) + list(VARIANTS)
    kitti = kitti_frames(ctx.assets, sizes.kitti_frames)
    clip = clip_frames(ctx.assets, sizes.clip_frames)
    rows = []
    pareto = {}
    blind_rows = []
    # pseudo ground truth on the clip: fixed-MEDIUM's VRU detections
    ref = run_policy(ctx.lib, ctx.cfg, "fixed-medium", clip, theta=ctx.theta, level=lambda t: 0.0)
    clip_gt = [Frame(f.image, [{"label": "person", "box": list(d.box), "ignore": False}
                               for d in s.detections if d.label in VRU_LABELS and d.conf >= 0.25])
               for f, s in zip(clip, ref.steps)]
    tracks = reference_tracks(ref.steps)
    long_tracks = [t for t in tracks if (t[-1][0] - t[0][0]) / 10.0 >= ctx.cfg.policy.probe.interval_s]
    for data_name, frames, repeat in (("KITTI slideshow", kitti, sizes.slideshow_repeat), ("demo clip", clip_gt, 1)):
        for level in ("moderate", "heavy"):
            sums = []
            runs = {}
            for label in labels:
                pol, changes = VARIANTS.get(label, (label, {}))
                run = run_policy(ctx.lib, _variant_cfg(ctx.cfg, changes), pol, frames, theta=ctx.theta,
                                 level=ctx.level(PROFILES[level]), repeat=repeat, label=label, source=data_name)
                runs[label] = run
                s = run.summary
                s["mean_ms"], s["p95_ms"] = _lat(run)
                s["probes"] = sum(st.probe for st in run.steps)
                sums.append(s)
            add_weighted_recall(sums)
            for s in sums:
                v = s["vru"] or {}
                rows.append([data_name, level, s["policy"], _f(s["mean_ms"]), _f(s["p95_ms"]), _mix(s),
                             _f(s["weighted_recall"], 3), _f(v.get("recall"), 3), _f(v.get("frame_miss_rate"), 3),
                             s["probes"]])
                pareto[(data_name, level, s["policy"])] = (s["mean_ms"], s["weighted_recall"])
            if data_name == "demo clip" and level == "heavy":
                for label, run in runs.items():
                    d, missed = blind_delays(tracks, run.steps, 10.0)
                    dl, ml = blind_delays(long_tracks, run.steps, 10.0)
                    blind_rows.append([label, len(tracks), missed, _f(statistics.median(d), 2) if d else "-",
                                       _f(_p95(d), 2) if d else "-", _f(max(d), 2) if d else "-",
                                       f"{len(long_tracks) - ml}/{len(long_tracks)}", _f(max(dl), 2) if dl else "-"])
                    ctx.figures[f"blind_max_long_{label}"] = max(dl) if dl else float("nan")
    ctx.sections.append(
        "## Beyond the paper — probes, track-held locks, latency deadline\n\n"
        f"Synthetic moderate/heavy pressure (R = R_idle + w_c * lambda). KITTI: the 50 labelled frames as a "
        f"slideshow, each shown {sizes.slideshow_repeat} frames at 10 fps, real ground truth. Demo clip: first "
        f"{sizes.clip_frames} frames at 10 fps; its 'ground truth' is fixed-MEDIUM's own VRU detections, so there "
        "fixed-MEDIUM scores 1.0 by construction. Probe: MEDIUM every 1.0 s; deadline: 50 ms (latency on this "
        "machine is idle latency, so it caps MEDIUM except under a lock); track: IoU 0.3, max hold 5 s.\n\n"
        + _table(["input", "load", "policy", "mean ms", "P95 ms", "tier mix N/S/M %", "weighted VRU recall",
                  "VRU recall", "frame miss rate", "probes"], rows))
    ctx.sections.append(
        "### Blind time on the demo clip (heavy)\n\n"
        "Reference tracks: fixed-MEDIUM's VRU detections, IoU-tracked. Delay: first reference detection to the "
        "first frame where the policy detects the object (IoU >= 0.5 with the reference box). 'long' = tracks "
        "lasting at least probe_interval_s (1.0 s), for which the probe bound (1.0 s + one frame) applies.\n\n"
        + _table(["policy", "tracks", "never found", "median s", "P95 s", "max s", "long tracks found",
                  "max s (long)"], blind_rows))
    # The deadline only matters when real load stretches latency: burst load, live monitor.
    live_rows = []
    live = {}
    with LoadGenerator(PROFILES["burst"]):
        time.sleep(1.0)
        for label, changes in (("fixed-medium", {}), ("safety2", {}),
                               ("safety2+deadline", VARIANTS["safety2+deadline"][1]),
                               ("safety2+probe", VARIANTS["safety2+probe"][1])):
            pol = label.split("+")[0]
            run = run_policy(ctx.lib, _variant_cfg(ctx.cfg, changes), pol, clip[: sizes.live_frames * 2],
                             theta=ctx.theta, sampler=ctx.sampler, label=label)
            live[label] = run
            mean, p95 = _lat(run)
            over = sum(s.latency_ms > 50.0 for s in run.steps) / max(1, len(run.steps))
            live_rows.append([label, _f(mean), _f(p95), _f(100 * over, 0), _mix(run.summary),
                              sum(s.probe for s in run.steps)])
    ctx.sections.append(
        "### Latency deadline under real burst load (live monitor, demo clip)\n\n"
        "With the CPU saturated by `rams loadgen --level burst`, every tier's latency grows; the deadline "
        "(50 ms) steps a tier down once its measured EWMA exceeds it, except under a VRU lock.\n\n"
        + _table(["policy", "mean ms", "P95 ms", "% frames over 50 ms", "tier mix N/S/M %", "probes"], live_rows))
    track_same = all(r[5:9] == s[5:9] for r in rows for s in rows
                     if r[2] == "safety2+track" and s[2] == "safety2" and r[:2] == s[:2])
    base_row = next(r for r in blind_rows if r[0] == "safety2") if blind_rows else None
    probe_row = next(r for r in blind_rows if r[0] == "safety2+probe") if blind_rows else None
    if base_row and probe_row and "safety2" in live and "safety2+probe" in live:
        cost_mean = _lat(live["safety2+probe"])[0] - _lat(live["safety2"])[0]
        cost_p95 = _lat(live["safety2+probe"])[1] - _lat(live["safety2"])[1]
        ctx.figures["probe_cost_mean_ms"] = cost_mean
        worst = ctx.figures.get("blind_max_long_safety2+probe", float("nan"))
        bound_word = "within" if worst <= ctx.cfg.policy.probe.interval_s + 0.1 + 1e-9 else "OUTSIDE"
        ctx.sections.append(
            "### Where the options lose, and the defaults\n\n"
            f"- Probes cost latency: one probe-tier (MEDIUM) inference per second, {cost_mean:+.1f} ms mean and "
            f"{cost_p95:+.1f} ms P95 against plain safety2 under burst load. In return, long reference tracks "
            f"found: safety2 {base_row[6]}, with probes {probe_row[6]}; the worst blind time of long "
            f"tracks was {probe_row[7]} s, {bound_word} the bound of 1.0 s + one frame. Default: off, to keep "
            "the paper's behaviour; enable `policy.probe` wherever VRU blind time matters more than P95.\n"
            + track_sentence(track_same) +
            "- The deadline only acts when real load stretches latency (table above); with synthetic pressure "
            "it is inert below the lock. Default: off (0); set it to the application's frame budget.")
    fig, axes = ctx.plt.subplots(1, 2, figsize=(11, 4))
    for ax, data_name in zip(axes, ("KITTI slideshow", "demo clip")):
        for (dn, level, pol), (x, y) in pareto.items():
            if dn == data_name and level == "heavy" and y is not None:
                ax.scatter(x, y, marker="s" if "+" in pol else "o")
                ax.annotate(pol, (x, y), fontsize=6)
        ax.set_title(f"{data_name}, heavy")
        ax.set_xlabel("mean latency (ms)")
        ax.set_ylabel("weighted VRU recall")
    ctx.sections.append(_save(ctx, fig, "beyond_pareto.png"))


# ---------------------------------------------------------------- driver

EXP9 = ("## Exp. 9 — cross-device deployment (not run here)\n\n"
        + _table(["", "paper", "here", "why different"], [
            ["what", "latency and tier mix per device under each load profile, KITTI replay, safety2",
             "not measured", "one x86 CPU here; no Pi 5 / Jetson"],
            ["how to run it", "-", "record `/rams/pressure` on the device with the daemon, then "
             "`tools/replay.py KITTI --pressure trace:DEVICE.mcap` replays that load through the same controller",
             "the tier mix carries over; the device's latency does not (it is this CPU's)"]])
        + "\n\nExp. 9 is not a power measurement; no power figure is reported.")


def source_commit() -> str:
    """The commit results.md is generated from (with '+changes' when the tree is dirty)."""
    import subprocess

    root = Path(__file__).resolve().parents[2]
    try:
        rev = subprocess.run(["git", "-C", str(root), "rev-parse", "--short=12", "HEAD"], capture_output=True,
                             text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown (no git)"
    return (rev + (" +uncommitted changes" if dirty else "")) if rev else "unknown (not a git checkout)"


def run_all(out: Path, quick: bool = False, only: Optional[Sequence[str]] = None, command: str = "") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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
    e1: dict = {}  # Exp. 1's runs feed the Exp. 5 Pareto and the paper comparison in exp7

    def run_exp1(c: Context) -> None:
        e1.update(exp1(c))

    steps = {"loadgen": exp_loadgen, "exp1": run_exp1, "exp2": exp2, "exp3": exp3, "exp4": exp4,
             "exp5": exp5_10, "exp6": exp6, "exp7": lambda c: exp7_8_10(c, e1), "beyond": beyond}
    for name, fn in steps.items():
        if not only or name in only:
            fn(ctx)
    head = [
        "# Results (generated)",
        "",
        f"Generated by `{command or 'rams-experiments'}` on {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, "
        f"rams {__version__}, {platform.machine()} {psutil.cpu_count()} cores, "
        f"{psutil.virtual_memory().total / 2**30:.0f} GiB, {platform.python_implementation()} "
        f"{platform.python_version()}, {time.monotonic() - t0:.0f} s. Dev tiers: yolov8n at 320/416/640 on the "
        f"CPU. Idle calibration: R_idle {cal.r_idle:.3f}, thresholds {cal.theta_low:.3f} / {cal.theta_high:.3f} "
        f"(cpu_source = {cfg.monitor.cpu_source}). Generated from commit {source_commit()}. "
        "Benchmarks (overhead, switching, recording, report throughput) are in docs/benchmarks.md."
        + (" QUICK MODE: tiny sizes, not for citing." if quick else ""),
        "",
    ]
    ctx.sections.append(EXP9)
    out.write_text("\n".join(head) + "\n\n".join(ctx.sections) + "\n")
    return out
