"""The one path for frames: a frame source, one controller, a list of sinks.

The daemon, replay, the experiment harness and the trace driver differ only
in where frames come from and which sinks receive the steps; building the
controller and the loop itself live here, once.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Optional, Protocol, Sequence

import structlog

from .calibration import Calibration
from .config import Config
from .controller import Controller, InferFn, StepResult, TierSwitch
from .guards import guards_from_config
from .policies import policy_from_config
from .pressure import PressureSample, PressureSource

log = structlog.get_logger(__name__)


@dataclass(frozen=True, slots=True)
class PipelineFrame:
    """One frame as every source hands it to the loop.

    ``t`` is the controller's time (monotonic s, or seconds from the start of
    a recorded input); ``capture_ns`` the wall-clock stamp written to MCAP;
    ``gt`` the ground truth when the input has labels (None: no labels).
    """

    image: Any
    t: float
    seq: int
    capture_ns: int
    source: str = ""
    name: str = ""
    gt: Optional[list[Any]] = None


class Sink(Protocol):
    """Receives every step of the loop. A sink must not raise for one bad step;
    the loop logs and counts what a sink raises and carries on."""

    def on_step(self, step: StepResult, frame: PipelineFrame) -> None: ...

    def on_switch(self, switch: TierSwitch) -> None: ...

    def on_event(self, kind: str, detail: dict[str, Any]) -> None: ...

    def on_pressure(self, sample: PressureSample) -> None: ...

    def on_status(self, status: dict[str, Any]) -> None: ...

    def close(self) -> None: ...


class BaseSink:
    """No-op defaults, so a sink implements only what it needs."""

    def on_step(self, step: StepResult, frame: PipelineFrame) -> None:
        pass

    def on_switch(self, switch: TierSwitch) -> None:
        pass

    def on_event(self, kind: str, detail: dict[str, Any]) -> None:
        pass

    def on_pressure(self, sample: PressureSample) -> None:
        """Every monitor sample, from the monitor's thread (not one per frame)."""

    def on_status(self, status: dict[str, Any]) -> None:
        """The daemon's status (Daemon.status()) every daemon.status_interval_s."""

    def close(self) -> None:
        pass


def build_controller(cfg: Config, calibration: Calibration, infer: InferFn, pressure: PressureSource,
                     clock: Callable[[], float] = time.monotonic, *, policy: Optional[str] = None,
                     on_switch: Optional[Callable[[TierSwitch], None]] = None) -> Controller:
    """The one place configuration becomes a Controller with its guards."""
    pol = policy_from_config(cfg.policy, calibration.theta_low, calibration.theta_high, name=policy)
    probe, deadline = guards_from_config(cfg.policy, calibration.theta_high)
    return Controller(infer, pol, pressure, stall_after_s=cfg.monitor.stall_tolerance / cfg.monitor.hz,
                      clock=clock, on_switch=on_switch, probe=probe, deadline=deadline)


@dataclass
class LoopStats:
    frames: int = 0
    frame_errors: int = 0
    sink_errors: int = 0


def run_frames(frames: Iterable[Optional[PipelineFrame]], controller: Controller, sinks: Sequence[Sink], *,
               max_frames: Optional[int] = None, should_stop: Callable[[], bool] = lambda: False,
               on_idle: Optional[Callable[[], None]] = None,
               on_frame_error: Optional[Callable[[PipelineFrame, Exception], None]] = None) -> LoopStats:
    """The one frame loop. ``frames`` may yield None when no frame is ready
    (a live camera), which calls ``on_idle`` so the caller can keep its
    watchdog and status going. A frame that raises is counted and skipped.
    """
    stats = LoopStats()
    for frame in frames:
        if should_stop():
            break
        if frame is None:
            if on_idle is not None:
                on_idle()
            continue
        if max_frames is not None and stats.frames >= max_frames:
            break
        try:
            step = controller.step(frame.image, t=frame.t, frame_seq=frame.seq)
        except Exception as exc:  # one bad frame never ends the loop
            stats.frame_errors += 1
            if on_frame_error is None:
                raise
            on_frame_error(frame, exc)
            continue
        stats.frames += 1
        for sink in sinks:
            try:
                sink.on_step(step, frame)
            except Exception:
                stats.sink_errors += 1
                log.exception("sink failed", sink=type(sink).__name__, seq=frame.seq)
        if on_idle is not None:
            on_idle()
    return stats
