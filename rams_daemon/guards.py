"""Controller options beyond the paper: a probe schedule and a latency deadline.

Order in a step: stall -> MEDIUM; else the policy's tier; then the deadline
may step it down (never below a VRU lock); then a due probe raises it to the
probe tier. Locks and probes win over the deadline.
"""

from __future__ import annotations

import math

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

    def interval(self, r: float | None) -> float:
        """The interval in force: longer above theta_high when adaptive, never beyond the maximum."""
        if not self.adaptive or r is None or r <= self.theta_high:
            return self.interval_s
        frac = min(1.0, (r - self.theta_high) / max(1e-9, 1.0 - self.theta_high))
        return self.interval_s + (self.max_interval_s - self.interval_s) * frac

    def due(self, tier: Tier, now: float, r: float | None) -> bool:
        return tier < self.tier and now - self.last_at >= self.interval(r) - 1e-9

    def ran(self, tier: Tier, now: float, probe: bool) -> None:
        if tier >= self.tier:
            self.last_at = now
        self.probes += probe


class LatencyDeadline:
    """Per-tier EWMA of measured latency; a tier predicted over the deadline is stepped down.

    A stepped-down tier is never measured while it is avoided, so its
    prediction would stay stale for good: it is retried ``retry_s`` after it
    went over (the interval doubling after each retry that still misses,
    reset once it meets the deadline). A retry's measurement replaces the
    prediction instead of being averaged into it.
    """

    def __init__(self, params: DeadlineParams):
        self.deadline_ms = params.deadline_ms
        self.alpha = params.alpha
        self.retry_s = params.retry_s
        self.predicted: dict[Tier, float] = {}
        self.backoff: dict[Tier, float] = {}  # retry interval in force, per tier over the deadline
        self.retry_at: dict[Tier, float] = {}  # when each tier over the deadline is retried
        self.step_downs = 0  # counted by the controller when the deadline changed the tier
        self.retries = 0
        self.retrying: Tier | None = None  # the tier the last limit() let through as a retry

    def over(self, tier: Tier) -> bool:
        return self.predicted.get(tier, 0.0) > self.deadline_ms

    def observe(self, tier: Tier, latency_ms: float, now: float = 0.0) -> None:
        if not self.over(tier):
            old = self.predicted.get(tier)
            self.predicted[tier] = latency_ms if old is None else self.alpha * latency_ms + (1 - self.alpha) * old
            if self.over(tier):  # went over now: first retry after retry_s
                self.backoff[tier] = self.retry_s
                self.retry_at[tier] = now + self.retry_s
            return
        # Measured while over (a retry, or a VRU lock / probe that forced it): a fresh figure.
        self.predicted[tier] = latency_ms
        if not self.over(tier):
            del self.backoff[tier], self.retry_at[tier]
        elif now >= self.retry_at[tier] - 1e-9:  # the scheduled retry missed again: wait twice as long
            self.backoff[tier] *= 2
            self.retry_at[tier] = now + self.backoff[tier]

    def limit(self, tier: Tier, now: float = 0.0) -> Tier:
        """The highest tier at or below ``tier`` that fits the deadline or is due for a retry.

        A tier never measured is assumed to fit.
        """
        out = tier
        self.retrying = None
        while out > Tier.NANO and self.over(out):
            if now >= self.retry_at[out] - 1e-9:
                self.retrying = out
                self.retries += 1
                break
            out = Tier(out - 1)
        return out


def guards_from_config(cfg: PolicyConfig, theta_high: float) -> tuple[ProbeSchedule | None, LatencyDeadline | None]:
    probe = ProbeSchedule(cfg.probe, theta_high) if cfg.probe.enabled else None
    deadline = LatencyDeadline(cfg.deadline) if cfg.deadline.deadline_ms > 0 else None
    return probe, deadline
