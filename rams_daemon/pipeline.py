"""The one path for frames: a frame source, one controller, a list of sinks.

The daemon, replay, the experiment harness and the trace driver differ only
in where frames come from and which sinks receive the steps; building the
controller and the loop itself live here, once.
"""

from __future__ import annotations

import copy
import math
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import IO, Any, Protocol

import structlog

from .calibration import Calibration
from .config import Config
from .controller import Controller, InferFn, StepResult, TierSwitch
from .guards import LatencyDeadline, ProbeSchedule, guards_from_config
from .policies import Policy, policy_from_config
from .pressure import PressureSample, PressureSource
from .status import Status

log = structlog.get_logger(__name__)


@dataclass(frozen=True, slots=True)
class PipelineFrame:
    """One frame as every source hands it to the loop.

    ``t`` is the controller's time (monotonic s, or seconds from the start of
    a recorded input); ``capture_ns`` the wall-clock stamp written to MCAP;
    ``gt`` the ground truth when the input has labels (None: no labels);
    ``frame_size`` (w, h) only where ``image`` is not a pixel array (the trace driver).
    """

    image: Any
    t: float
    seq: int
    capture_ns: int
    source: str = ""
    name: str = ""
    gt: list[Any] | None = None
    frame_size: tuple[int, int] | None = None


class Sink(Protocol):
    """Receives every step of the loop, every tier switch and every event.

    A sink must not raise for one bad step; the loop logs and counts what a
    sink raises and carries on.
    """

    def on_step(self, step: StepResult, frame: PipelineFrame) -> None: ...

    def on_switch(self, switch: TierSwitch) -> None: ...

    def on_event(self, kind: str, detail: dict[str, Any]) -> None: ...

    def on_pressure(self, sample: PressureSample) -> None: ...

    def on_status(self, status: Status) -> None: ...

    def on_header(self, header: dict[str, dict[str, Any]]) -> None: ...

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

    def on_status(self, status: Status) -> None:
        """The daemon's status (Daemon.status()) every daemon.status_interval_s."""

    def on_header(self, header: dict[str, dict[str, Any]]) -> None:
        """The messages each recording file starts with ({topic: payload}: calibration, the
        effective configuration), at start and again whenever they change."""

    def close(self) -> None:
        pass


class Sinks(list[Sink]):
    """The sinks of one run, a plain list (append to add one) that also fans a
    switch or an event out to each; one sink that raises never stops the others."""

    errors = 0

    def _each(self, method: str, *args: Any) -> None:
        for sink in self:
            try:
                getattr(sink, method)(*args)
            except Exception:
                self.errors += 1
                log.exception("sink failed", sink=type(sink).__name__, call=method)

    def on_switch(self, switch: TierSwitch) -> None:
        self._each("on_switch", switch)

    def on_event(self, kind: str, detail: dict[str, Any]) -> None:
        self._each("on_event", kind, detail)

    def on_pressure(self, sample: PressureSample) -> None:
        self._each("on_pressure", sample)

    def on_status(self, status: Status) -> None:
        self._each("on_status", status)

    def on_header(self, header: dict[str, dict[str, Any]]) -> None:
        self._each("on_header", header)

    def close(self) -> None:
        self._each("close")


# ------------------------------------------------------------------ the controller

Guards = tuple[ProbeSchedule | None, LatencyDeadline | None]


def policy_and_guards(
    cfg: Config, calibration: Calibration | None, policy: str | Policy | None = None, guards: Guards | None = None
) -> tuple[Policy, ProbeSchedule | None, LatencyDeadline | None]:
    """The policy and its guards (probe, deadline) from ``[policy]`` and the thresholds.

    ``policy`` names another policy than ``cfg.policy.name``, or is one already
    built (the trace driver's tests); ``guards`` replaces the configured ones.
    ``calibration`` may be None only when nothing is built from the config.
    """
    if isinstance(policy, Policy):
        pol = policy
    else:
        assert calibration is not None, "a policy built from the config needs the calibration"
        pol = policy_from_config(cfg.policy, calibration.theta_low, calibration.theta_high, name=policy)
    if guards is None:
        assert calibration is not None, "guards built from the config need the calibration"
        guards = guards_from_config(cfg.policy, calibration.theta_high)
    return pol, guards[0], guards[1]


def build_controller(
    cfg: Config,
    calibration: Calibration | None,
    infer: InferFn,
    pressure: PressureSource,
    clock: Callable[[], float] = time.monotonic,
    *,
    policy: str | Policy | None = None,
    guards: Guards | None = None,
    on_switch: Callable[[TierSwitch], None] | None = None,
) -> Controller:
    """The one place configuration becomes a Controller with its guards (see
    :func:`policy_and_guards` for ``policy`` and ``guards``)."""
    pol, probe, deadline = policy_and_guards(cfg, calibration, policy, guards)
    return Controller(
        infer,
        pol,
        pressure,
        stall_after_s=cfg.monitor.stall_tolerance / cfg.monitor.hz,
        clock=clock,
        on_switch=on_switch,
        probe=probe,
        deadline=deadline,
    )


def fixed_calibration(
    theta_low: float, theta_high: float, r_idle: float = math.nan, mode: str = "replay"
) -> Calibration:
    """Thresholds given rather than measured (replay, experiments, traces)."""
    return Calibration(r_idle, theta_low, theta_high, 0, 0.0, r_idle, r_idle, mode, time.time(), (), mode)


class FrameClock:
    """The controller's clock on recorded time: reads the time of the frame in the loop.

    ``follow`` passes frames through, setting the clock to each one's ``t``
    before the controller sees it.
    """

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t

    def follow(self, frames: Iterable[PipelineFrame]) -> Iterator[PipelineFrame]:
        for frame in frames:
            self.t = frame.t
            yield frame


# ------------------------------------------------------------------ the loop


@dataclass
class LoopStats:
    frames: int = 0
    frame_errors: int = 0
    sink_errors: int = 0
    limit_reached: bool = False


def run_frames(
    frames: Iterable[PipelineFrame],
    controller: Controller,
    sinks: Sequence[Sink],
    *,
    max_frames: int | None = None,
    should_stop: Callable[[], bool] = lambda: False,
    on_frame_error: Callable[[PipelineFrame, Exception], None] | None = None,
) -> LoopStats:
    """The one frame loop: each frame -> ``controller.step`` -> every sink.

    ``max_frames`` and ``should_stop`` are checked before the next frame is
    taken (a lossless capture is not asked for one more). A frame whose step
    raises goes to ``on_frame_error`` and the loop carries on; without that
    handler it raises (offline tools stop on a broken model).
    """
    stats = LoopStats()
    it = iter(frames)
    while not should_stop():
        if max_frames is not None and stats.frames >= max_frames:
            stats.limit_reached = True
            break
        frame = next(it, None)
        if frame is None:
            break
        try:
            step = controller.step(frame.image, t=frame.t, frame_seq=frame.seq, frame_size=frame.frame_size)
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
    return stats


# ------------------------------------------------------------------ sinks


class RecorderSink(BaseSink):
    """The RAMS recording layout of a step, the same for the daemon and replay:
    ground truth (when the frame has it), the stall event, /rams/inference, the
    image and its annotations at ``recording.images.rate_hz``; tier switches and
    events; the pressure samples and a changed header. ``pressure_from_steps``
    records each new sample a step used (replayed pressure, which has no monitor
    thread to hand its samples over)."""

    def __init__(self, recorder: Any, *, pressure_from_steps: bool = False):
        self.recorder = recorder
        self.pressure_from_steps = pressure_from_steps
        self.stalls = 0
        self.gt_frames = 0
        self._last_seq: int | None = None
        self._header = copy.deepcopy(recorder.header())  # what every file starts with (the recorder writes it)

    def on_header(self, header: dict[str, dict[str, Any]]) -> None:
        """A header that changed (a reload; another policy is another run) goes into the open file;
        the header the file already starts with is not written again."""
        for topic, payload in header.items():
            if self._header.get(topic) != payload:
                self.recorder.write(topic, copy.deepcopy(payload))
        self._header = copy.deepcopy(header)

    def on_pressure(self, sample: PressureSample) -> None:
        """A live monitor's sample (replay's come with its steps, ``pressure_from_steps``)."""
        self.recorder.pressure(sample)

    def on_step(self, step: StepResult, frame: PipelineFrame) -> None:
        rec = self.recorder
        sample = step.pressure
        if self.pressure_from_steps and sample is not None and sample.seq != self._last_seq:
            self._last_seq = sample.seq
            self.on_pressure(sample)
        if frame.gt is not None:
            self.gt_frames += 1
            rec.ground_truth(frame.seq, frame.gt, source=frame.source, name=frame.name, capture_ns=frame.capture_ns)
        if step.stalled:
            self.stalls += 1
            if step.switch is not None:
                rec.event("stall", seq=step.frame_seq, stalls=self.stalls)
        rec.inference(step, source=frame.source, capture_ns=frame.capture_ns)
        rec.image(frame.image, capture_ns=frame.capture_ns, t=frame.t, detections=step.result.detections)

    def on_switch(self, switch: TierSwitch) -> None:
        self.recorder.tier_switch(switch)

    def on_event(self, kind: str, detail: dict[str, Any]) -> None:
        # The recorder's own state events are written only into an open file:
        # writing one while degraded would retry the open from inside its failure.
        if kind.startswith("recording-") and not self.recorder.active_path:
            return
        self.recorder.event(kind, **detail)


class ProgressSink(BaseSink):
    """A progress bar on stderr: count, rate, tier, and ETA when ``total`` is known."""

    def __init__(self, total: int | None = None, *, enabled: bool | None = None, file: IO[str] | None = None):
        from tqdm import tqdm

        file = file or sys.stderr
        enabled = file.isatty() if enabled is None else enabled
        self.bar = tqdm(total=total, unit="frame", file=file, disable=not enabled, mininterval=0.5, dynamic_ncols=True)

    def on_step(self, step: StepResult, frame: PipelineFrame) -> None:
        self.bar.set_postfix_str(f"tier {step.tier.name}", refresh=False)
        self.bar.update(1)

    def close(self) -> None:
        self.bar.close()
