"""Which of the paper's claims hold here: its figures, and explicit rules from the measured numbers to a verdict.

A claim is judged by checks. A *direction* check is what the claim cannot do
without (the sign of an effect, a parity it asserts, a qualitative property); a
*size* check compares a measured figure with the paper's. The verdict:

- ``does not reproduce``: a direction check fails, or a figure it needs is missing (NaN);
- ``direction only``: every direction check holds and a size check fails;
- ``reproduces``: every check holds.

Sizes: a figure is the paper's when within ``SIZE_TOL`` (20 %) of it, relative: a
factor ("5.6x faster") as the factor, a gain or a cut ("25 % more", "24 % lower")
as that percentage, so that +4 % is not taken for the paper's +20 %; a tier share
within ``SHARE_TOL`` (5 percentage points); "matches" (a parity claim) means within
``PARITY_TOL`` (5 %). The paper's numbers are from
its tables and text (Jetson Orin TensorRT unless said), cited next to each builder.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from .prose import Table

REPRODUCES = "reproduces"
DIRECTION_ONLY = "direction only"
DOES_NOT_REPRODUCE = "does not reproduce"

SIZE_TOL = 0.20
SHARE_TOL = 0.05
PARITY_TOL = 0.05


@dataclass(frozen=True)
class Check:
    kind: str  # "direction" or "size"
    holds: bool


def direction(holds: bool) -> Check:
    return Check("direction", bool(holds))


def size(holds: bool) -> Check:
    return Check("size", bool(holds))


def verdict(checks: Sequence[Check]) -> str:
    """The rule above; a claim without a direction check is a bug (nothing it could fail on)."""
    if not any(c.kind == "direction" for c in checks):
        raise ValueError("a claim needs at least one direction check")
    if not all(c.holds for c in checks if c.kind == "direction"):
        return DOES_NOT_REPRODUCE
    if not all(c.holds for c in checks if c.kind == "size"):
        return DIRECTION_ONLY
    return REPRODUCES


def finite(*values: float | None) -> bool:
    return all(v is not None and math.isfinite(v) for v in values)


def close(here: float | None, paper: float, tol: float = SIZE_TOL) -> bool:
    """``here`` within ``tol`` of ``paper``, relative (NaN or None never is)."""
    return here is not None and finite(here) and abs(here - paper) <= tol * abs(paper)


def at_most(here: float | None, paper: float, tol: float = SIZE_TOL) -> bool:
    """``here`` no more than ``tol`` above the paper's bound (a time "within X s")."""
    return here is not None and finite(here) and here <= paper * (1 + tol)


def ratio(a: float | None, b: float | None) -> float:
    return a / b if a is not None and b is not None and finite(a, b) and b != 0 else math.nan


@dataclass(frozen=True)
class Claim:
    exp: str  # "Exp. 5"
    claim: str  # the paper's claim, in words
    paper: str  # its figures and conditions
    here: str  # the figures measured here, with N and conditions
    checks: tuple[Check, ...]

    @property
    def verdict(self) -> str:
        return verdict(self.checks)


def table(claims: Sequence[Claim]) -> Table:
    return Table(["paper's claim", "paper", "here", "verdict"], [[c.claim, c.paper, c.here, c.verdict] for c in claims])


def summary_table(claims: Sequence[Claim]) -> Table:
    return Table(
        ["exp.", "paper's claim", "paper", "here", "verdict"],
        [[c.exp, c.claim, c.paper, c.here, c.verdict] for c in claims],
    )


def _pct(x: float) -> str:
    return f"{100 * x:.0f} %" if finite(x) else "-"


def _x(x: float) -> str:
    return f"{x:.2f}x" if finite(x) else "-"


def _s(x: float | None) -> str:
    return f"{x:.2f} s" if x is not None and finite(x) else "never"


# ---------------------------------------------------------------- the claims, one builder per figure

Shares = Mapping[str, float]  # tier name -> share of frames


def _largest(shares: Shares) -> str:
    return max(shares, key=lambda t: shares.get(t, 0.0)) if shares else "-"


def exp1_idle_medium(idle: Mapping[str, Shares], n: int) -> Claim:
    """Paper Exp. 1 (Table exp1, N = 60): "At idle, all policies select MEDIUM" (M:100 each)."""
    low = min((s.get("MEDIUM", 0.0) for s in idle.values()), default=math.nan)
    return Claim(
        "Exp. 1",
        "at idle every policy runs MEDIUM",
        "M:100 for all five, N = 60",
        f"lowest MEDIUM share {_pct(low)} over {len(idle)} policies, N = {n} each",
        (
            direction(bool(idle) and all(_largest(s) == "MEDIUM" for s in idle.values())),
            size(finite(low) and low >= 1.0 - SHARE_TOL),
        ),
    )


def exp1_heavy_nano(heavy: Mapping[str, Shares], n: int) -> Claim:
    """Paper Exp. 1: "At heavy load, threshold, safety, and predictive fully commit to NANO", adaptive too
    (N:99, N:100, N:100 for threshold, predictive, adaptive); safety's 99 % needs a scene without VRUs."""
    low = min((s.get("NANO", 0.0) for s in heavy.values()), default=math.nan)
    return Claim(
        "Exp. 1",
        "at heavy load threshold, predictive and adaptive run NANO",
        "N:99-100, N = 60",
        f"lowest NANO share {_pct(low)}, N = {n} each",
        (
            direction(bool(heavy) and all(_largest(s) == "NANO" for s in heavy.values())),
            size(finite(low) and low >= 0.99 - SHARE_TOL),
        ),
    )


def exp2_monotone(monotone: bool, where: str, n: int) -> Claim:
    """Paper Exp. 2 (i7-1165G7, N = 100 per lambda): "Across lambda in [0.0, 0.8] the tier assignments are
    monotone". Qualitative: direction only."""
    return Claim(
        "Exp. 2",
        "the tier assignment is monotone in lambda over [0, 0.8]",
        "monotone, i7-1165G7, N = 100 per lambda",
        ("monotone" if monotone else f"not monotone ({where})") + f", N = {n} per lambda",
        (direction(monotone),),
    )


def exp3_w_insensitive(spread: float, same_modal: bool, n: int) -> Claim:
    """Paper Exp. 3 (N = 60 per cell): "Tier distributions are identical for W in [1, 5] at both load levels".
    ``spread``: the largest difference of one tier's share between two W <= 5 at one load."""
    return Claim(
        "Exp. 3",
        "W <= 5 leaves the tier mix unchanged at moderate and heavy load",
        "identical for W <= 5, N = 60 per cell",
        f"largest share difference {100 * spread:.0f} points, N = {n} per cell" if finite(spread) else "-",
        (direction(same_modal), size(finite(spread) and spread <= SHARE_TOL)),
    )


def exp4_idle_lock_inert(idle_mixes: Sequence[Shares], n: int) -> Claim:
    """Paper Exp. 4 (N = 50 per cell): at idle "both policies select MEDIUM regardless of VRU injection rate"."""
    first = idle_mixes[0] if idle_mixes else {}
    spread = max(
        (abs(m.get(t, 0.0) - first.get(t, 0.0)) for m in idle_mixes for t in set(m) | set(first)), default=math.nan
    )
    return Claim(
        "Exp. 4",
        "at idle the VRU lock changes nothing: MEDIUM at every injection rate",
        "MEDIUM in every cell, N = 50",
        f"largest share difference from rate 0: {100 * spread:.0f} points, N = {n} per cell" if finite(spread) else "-",
        (
            direction(bool(idle_mixes) and all(_largest(m) == "MEDIUM" for m in idle_mixes)),
            size(finite(spread) and spread <= SHARE_TOL),
        ),
    )


PAPER_EXP5_SPEEDUP = 5.6  # fixed-MEDIUM 18.9 ms / safety2 3.41 ms (the latter from its Exp. 9 run)
PAPER_EXP5_RETENTION = 0.74  # safety2's proxy accuracy / fixed-MEDIUM's (0.372 / 0.503)
PAPER_TIER_RANGE = 18.9 / 3.9  # fixed-MEDIUM / fixed-NANO on one device (Jetson Orin TRT, Exp. 5): ~4.8x


def exp5_speedup(speedup: float, retention: float, safety2_abar: float, nano_abar: float, n: int) -> Claim:
    """Paper Exp. 5 (heavy, N = 200): safety2 at "5.6x lower latency than FIXED-MEDIUM at 74 % proxy
    retention", an operating point "not achievable by any fixed-tier policy". Direction: faster than
    fixed-MEDIUM while keeping more proxy accuracy than fixed-NANO; size: both figures."""
    return Claim(
        "Exp. 5",
        "safety2 is 5.6x faster than fixed-MEDIUM at 74 % of its proxy accuracy (heavy)",
        "5.6x at 74 %, N = 200",
        f"{_x(speedup)} at {_pct(retention)}, N = {n}",
        (
            direction(finite(speedup) and speedup > 1.0),
            direction(finite(safety2_abar, nano_abar) and safety2_abar > nano_abar),
            size(close(speedup, PAPER_EXP5_SPEEDUP)),
            size(close(retention, PAPER_EXP5_RETENTION)),
        ),
    )


PAPER_EXP6_COMMIT_S = 0.3  # W = 3 monitor samples at 10 Hz


def exp6_step_up(t_up: float | None) -> Claim:
    """Paper Exp. 6: "The threshold policy commits the tier change within W = 3 monitor samples (0.3 s)"."""
    return Claim(
        "Exp. 6",
        "threshold commits to NANO within W = 3 samples (0.3 s) of the step up",
        "within 0.3 s",
        _s(t_up),
        (direction(t_up is not None), size(at_most(t_up, PAPER_EXP6_COMMIT_S))),
    )


def exp6_step_down(t_down: Mapping[str, float | None], entered: Mapping[str, bool]) -> Claim:
    """Paper Exp. 6: "For load step-down (heavy to idle), all non-safety policies reconverge to MEDIUM
    within 3 monitor samples". Here: leave NANO (the committed tier) within 0.3 s; a policy that never
    entered NANO has nothing to reconverge from, so the claim cannot hold for it."""
    worst = max((t for t in t_down.values() if t is not None), default=None)
    here = ", ".join(
        f"{p} " + ("never entered NANO" if not entered.get(p) else "never left NANO" if t is None else _s(t))
        for p, t in t_down.items()
    )
    left = bool(t_down) and all(entered.get(p) and t is not None for p, t in t_down.items())
    return Claim(
        "Exp. 6",
        "after the step down every non-safety policy leaves NANO within 3 samples (0.3 s)",
        "within 0.3 s",
        here or "-",
        (direction(left), size(left and at_most(worst, PAPER_EXP6_COMMIT_S))),
    )


PAPER_EXP7_GAIN = 0.254  # SWAS* 0.257 vs 0.205, heavy
PAPER_EXP7_MODERATE = 0.270 / 0.224  # safety2 SWAS over FIXED-MEDIUM's at moderate load


def exp7_oracle_gain(gain: float, n: int) -> Claim:
    """Paper Exp. 7 (N = 100, beta = 2): "the safety2 improvement over threshold is 25.4 % (SWAS*)"."""
    return Claim(
        "Exp. 7",
        "safety2's SWAS* is 25.4 % above threshold's (heavy)",
        "+25.4 % (0.257 vs 0.205), N = 100",
        f"{100 * gain:+.1f} %, N = {n}" if finite(gain) else "-",
        (direction(finite(gain) and gain > 0), size(close(gain, PAPER_EXP7_GAIN))),
    )


def exp7_beats_fixed_medium(safety2: float, fixed_medium: float, n: int) -> Claim:
    """Paper Exp. 7: "Under moderate load, safety2 (SWAS = 0.270) exceeds FIXED-MEDIUM (SWAS = 0.224)"."""
    r = ratio(safety2, fixed_medium)
    return Claim(
        "Exp. 7",
        "safety2's SWAS exceeds fixed-MEDIUM's at moderate load",
        "0.270 vs 0.224 (1.21x), N = 100",
        f"{safety2:.3f} vs {fixed_medium:.3f} ({_x(r)}), N = {n}" if finite(r) else "-",
        (direction(finite(r) and r > 1.0), size(close(r - 1.0, PAPER_EXP7_MODERATE - 1.0))),
    )


PAPER_EXP8_RECALL = (0.242, 0.412, 0.590)  # NANO, SMALL, MEDIUM; 1,500 images, 1,216 VRUs


def exp8_recall_rises(recall: Sequence[float], gt: int, frames: int) -> Claim:
    """Paper Exp. 8: VRU recall 24.2 / 41.2 / 59.0 % per tier, "MEDIUM reaches 59.0 % (2.4x over NANO)"."""
    r = ratio(recall[-1], recall[0]) if recall else math.nan
    rises = len(recall) > 1 and finite(*recall) and all(a < b for a, b in zip(recall, recall[1:]))
    return Claim(
        "Exp. 8",
        "VRU recall rises with the tier, MEDIUM 2.4x NANO",
        "24.2 / 41.2 / 59.0 % (2.44x), 1,500 images, 1,216 VRUs",
        " / ".join(f"{100 * x:.1f}" for x in recall) + f" % ({_x(r)}), {frames} frames, {gt} VRUs",
        (direction(rises), size(close(r, PAPER_EXP8_RECALL[2] / PAPER_EXP8_RECALL[0]))),
    )


PAPER_EXP10_LATENCY = 0.76  # "24 % lower latency" (its text; its own table has safety2 slower, 13.7 vs 9.1 ms)


def exp10_matches_fixed_medium(
    safety2_recall: float, medium_recall: float, safety2_ms: float, medium_ms: float, n: int
) -> Claim:
    """Paper Exp. 10 (moderate, N = 200): safety2 "matching FIXED-MEDIUM recall (0.590) at 24 % lower latency".
    Parity of recall and lower latency are direction checks (the claim is nothing without them);
    the 24 % is the size."""
    rec, lat = ratio(safety2_recall, medium_recall), ratio(safety2_ms, medium_ms)
    return Claim(
        "Exp. 10",
        "safety2 matches fixed-MEDIUM's weighted VRU recall at 24 % lower latency (moderate)",
        "0.586 vs 0.590 at -24 %, N = 200",
        f"{safety2_recall:.3f} vs {medium_recall:.3f} at {100 * (lat - 1):+.0f} %, N = {n}"
        if finite(rec, lat)
        else "-",
        (
            direction(finite(rec) and abs(rec - 1.0) <= PARITY_TOL),
            direction(finite(lat) and lat < 1.0),
            size(close(1.0 - lat, 1.0 - PAPER_EXP10_LATENCY)),
        ),
    )
