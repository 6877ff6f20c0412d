"""One control step: pressure -> tier -> infer -> observe, with the MEDIUM fail-safe."""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import structlog

from .guards import LatencyDeadline, ProbeSchedule
from .models import InferenceResult
from .policies import Policy, vru_events
from .pressure import PressureSample, PressureSource
from .tiers import SwitchReason, Tier

log = structlog.get_logger(__name__)

FAILSAFE_TIER = Tier.MEDIUM

InferFn = Callable[[Tier, Any], InferenceResult]


@dataclass(frozen=True, slots=True)
class TierSwitch:
    t: float
    from_tier: Tier | None
    to_tier: Tier
    r: float | None
    reason: SwitchReason


@dataclass(frozen=True, slots=True)
class Decision:
    """What :meth:`Controller.select` chose for one step, and why."""

    tier: Tier
    sample: PressureSample | None
    stalled: bool
    reason: SwitchReason  # never "start": that is the first switch's
    probe: bool = False


@dataclass(frozen=True, slots=True)
class StepResult:
    """Everything one controller step decided and measured."""

    frame_seq: int
    t: float
    tier: Tier
    policy: str
    pressure: PressureSample | None
    stalled: bool
    result: InferenceResult
    switch: TierSwitch | None
    vru: bool
    probe: bool = False


class Controller:
    """Selects a tier per frame; knows nothing of where frames come from or results go.

    ``stall_after_s``: a newest sample older than this (or none at all) makes
    the step a stall: MEDIUM for that step only, no sample fed to the policy.
    """

    def __init__(
        self,
        infer: InferFn,
        policy: Policy,
        pressure: PressureSource,
        *,
        stall_after_s: float,
        clock: Callable[[], float] = time.monotonic,
        on_switch: Callable[[TierSwitch], None] | None = None,
        probe: ProbeSchedule | None = None,
        deadline: LatencyDeadline | None = None,
    ):
        self.infer = infer
        self.policy = policy
        self.pressure = pressure
        self.stall_after_s = stall_after_s
        self.clock = clock
        self.on_switch = on_switch
        self.probe = probe
        self.deadline = deadline
        self.tier: Tier | None = None
        self.frames = 0
        self.stalls = 0
        self.switches = 0
        self.tier_counts: Counter[Tier] = Counter()
        self._was_stalled = False

    def use(self, policy: Policy, probe: ProbeSchedule | None, deadline: LatencyDeadline | None) -> None:
        """Switch to another policy and guards (a reload); the current tier and counts stay."""
        self.policy, self.probe, self.deadline = policy, probe, deadline

    def is_stalled(self, sample: PressureSample | None, now: float) -> bool:
        return sample is None or now - sample.t > self.stall_after_s

    def select(self, now: float, t: float, frame_size: tuple[int, int] | None) -> Decision:
        """Choose this step's tier."""
        sample = self.pressure.latest()
        if self.is_stalled(sample, now):
            self.stalls += 1
            log.warning(
                "pressure monitor stalled, using fail-safe tier",
                tier=FAILSAFE_TIER.name,
                sample_age_s=None if sample is None else round(now - sample.t, 3),
                stalls=self.stalls,
            )
            return Decision(FAILSAFE_TIER, sample, True, "stall")
        assert sample is not None  # no sample is a stall
        tier, reason = self.policy.decide(sample, now=t, frame_size=frame_size)
        if self.deadline is not None:
            limited = self.deadline.limit(tier, t)
            lock = self.policy.lock(t)
            if lock is not None:  # a VRU lock is a floor the deadline cannot cross
                limited = max(limited, lock)
            if limited != tier:
                tier, reason = limited, "deadline"
                self.deadline.step_downs += 1
            elif self.deadline.retrying == tier:
                reason = "deadline-retry"
        probe = False
        if self.probe is not None and self.probe.due(tier, t, sample.r):
            tier, reason, probe = self.probe.tier, "probe", True
        if self._was_stalled:
            reason = "stall-recovered"
        return Decision(tier, sample, False, reason, probe)

    def step(
        self,
        frame: Any,
        *,
        t: float | None = None,
        frame_seq: int | None = None,
        frame_size: tuple[int, int] | None = None,
    ) -> StepResult:
        """Run one frame through the controller. ``t`` is the frame time (monotonic s)."""
        now = self.clock()
        t = now if t is None else t
        if frame_size is None and isinstance(frame, np.ndarray):
            frame_size = (frame.shape[1], frame.shape[0])
        d = self.select(now, t, frame_size)
        tier, sample, stalled = d.tier, d.sample, d.stalled
        switch = None
        if tier != self.tier:
            switch = TierSwitch(
                t,
                self.tier,
                tier,
                None if stalled or sample is None else sample.r,
                d.reason if self.tier is not None else "start",
            )
            if self.tier is not None:
                self.switches += 1
            log.info(
                "tier switch",
                from_tier=self.tier.name if self.tier is not None else None,
                to_tier=tier.name,
                R=switch.r,
                reason=switch.reason,
                t=t,
            )
            if self.on_switch:
                self.on_switch(switch)
        self.tier = tier
        self._was_stalled = stalled
        result = self.infer(tier, frame)
        if self.probe is not None:
            self.probe.ran(tier, t, d.probe)
        if self.deadline is not None:
            self.deadline.observe(tier, result.latency_ms.total, t)
        # Detections of a stalled cycle are still observed (the VRU window stays live).
        self.policy.observe(result.detections, t=t, frame_size=result.frame_size or frame_size)
        self.frames += 1
        self.tier_counts[tier] += 1
        vru = bool(vru_events(result.detections, self.policy.vru_conf))
        return StepResult(
            self.frames if frame_seq is None else frame_seq,
            t,
            tier,
            self.policy.name,
            sample,
            stalled,
            result,
            switch,
            vru,
            d.probe,
        )
