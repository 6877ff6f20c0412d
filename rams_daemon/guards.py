"""Controller options beyond the paper: a probe schedule and a latency deadline.

Order in a step: stall -> MEDIUM; else the policy's tier; then the deadline
may step it down (never below a VRU lock); then a due probe raises it to the
probe tier. Locks and probes win over the deadline.
"""

from __future__ import annotations

import math
from typing import Optional

from .config import DeadlineParams, PolicyConfig, ProbeParams
from .tiers import Tier


class ProbeSchedule:
    """At least one inference at ``tier`` every interval while the chosen tier is below it."""

    def __init__(self, params: ProbeParams, theta_high: float = 1.0):
        self.tier = Tier.parse(params.tier)
        self.interval_s = params.interval_s
        self.adaptive = params.adaptive
        self.max_interval_s = params.max_interval_s
        self.theta_high = theta_high
        self.last_at: float = -math.inf  # last inference at or above the probe tier
        self.probes = 0

    def interval(self, r: Optional[float]) -> float:
        """The interval in force: longer above theta_high when adaptive, never beyond the maximum."""
        if not self.adaptive or r is None or r <= self.theta_high:
            return self.interval_s
        frac = min(1.0, (r - self.theta_high) / max(1e-9, 1.0 - self.theta_high))
        return self.interval_s + (self.max_interval_s - self.interval_s) * frac

    def due(self, tier: Tier, now: float, r: Optional[float]) -> bool:
        return tier < self.tier and now - self.last_at >= self.interval(r) - 1e-9

    def ran(self, tier: Tier, now: float, probe: bool) -> None:
        if tier >= self.tier:
            self.last_at = now
        self.probes += probe


class LatencyDeadline:
    """Per-tier EWMA of measured latency; a tier predicted over the deadline is stepped down."""

    def __init__(self, params: DeadlineParams):
        self.deadline_ms = params.deadline_ms
        self.alpha = params.alpha
        self.predicted: dict[Tier, float] = {}
        self.step_downs = 0  # counted by the controller when the deadline changed the tier

    def observe(self, tier: Tier, latency_ms: float) -> None:
        old = self.predicted.get(tier)
        self.predicted[tier] = latency_ms if old is None else self.alpha * latency_ms + (1 - self.alpha) * old

    def limit(self, tier: Tier) -> Tier:
        """The highest tier at or below ``tier`` predicted within the deadline (unmeasured = fits)."""
        out = tier
        while out > Tier.NANO and self.predicted.get(out, 0.0) > self.deadline_ms:
            out = Tier(out - 1)
        return out


def guards_from_config(cfg: PolicyConfig, theta_high: float) -> tuple[Optional[ProbeSchedule], Optional[LatencyDeadline]]:
    probe = ProbeSchedule(cfg.probe, theta_high) if cfg.probe.enabled else None
    deadline = LatencyDeadline(cfg.deadline) if cfg.deadline.deadline_ms > 0 else None
    return probe, deadline
