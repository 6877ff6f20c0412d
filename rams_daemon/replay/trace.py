"""The trace driver: run a policy through the real controller over a JSONL trace, no models.

Each line is one controller step with a fresh monitor sample::

    {"t": 0.10, "pressure": 0.52, "detections": [{"label": "person", "conf": 0.61,
                                                   "box": [100, 80, 180, 300]}]}

``pressure: null`` is a stalled monitor. A line's detections are that step's
inference output, so they affect the following steps.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import IO, Any

from ..calibration import Calibration
from ..command import StdoutClosed
from ..config import Config
from ..controller import StepResult
from ..errors import TraceError
from ..guards import LatencyDeadline, ProbeSchedule
from ..models import InferenceResult, Latency
from ..pipeline import BaseSink, FrameClock, PipelineFrame, build_controller, run_frames
from ..policies import Policy
from ..pressure import PressureSample
from ..tiers import Tier
from ..yolo import Detection


@dataclass(frozen=True)
class TraceStep:
    line: int
    t: float
    pressure: float | None
    detections: list[Detection]
    latency_ms: float = 0.0  # the step's scripted inference latency (for the deadline)


def _detection(obj: object, where: str) -> Detection:
    if not isinstance(obj, dict):
        raise TraceError(f"{where}: a detection must be an object, got {obj!r}")
    try:
        box = [float(v) for v in obj["box"]]
        if len(box) != 4:
            raise ValueError("box needs 4 numbers")
        conf = float(obj["conf"])
        if not all(math.isfinite(v) for v in (*box, conf)):
            raise ValueError("conf and box must be finite")
        return Detection(str(obj["label"]), int(obj.get("class_id", -1)), conf, (box[0], box[1], box[2], box[3]))
    except KeyError as exc:
        raise TraceError(f"{where}: detection lacks {exc.args[0]!r}") from None
    except (TypeError, ValueError, OverflowError) as exc:  # OverflowError: int(1e400)
        raise TraceError(f"{where}: bad detection {obj!r}: {exc}") from None


def parse_trace(lines: Iterable[str], name: str = "<trace>") -> Iterator[TraceStep]:
    """Parse and validate trace lines; a malformed line raises TraceError naming it."""
    last_t = -math.inf
    for no, text in enumerate(lines, 1):
        if not text.strip():
            continue
        where = f"{name}:{no}"
        try:
            obj = json.loads(text)
        except json.JSONDecodeError as exc:
            raise TraceError(f"{where}: not valid JSON: {exc.msg}") from None
        except (ValueError, RecursionError) as exc:  # a 5000-digit integer, 3000 nested [
            raise TraceError(f"{where}: not valid JSON: {type(exc).__name__}") from None
        if not isinstance(obj, dict):
            raise TraceError(f"{where}: expected a JSON object")
        t, p = obj.get("t"), obj.get("pressure", "missing")
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t):
            raise TraceError(f"{where}: 't' must be a number, got {t!r}")
        if t < last_t:
            raise TraceError(f"{where}: 't' goes backwards ({t} after {last_t})")
        if p is not None and (isinstance(p, bool) or not isinstance(p, (int, float)) or not math.isfinite(p)):
            raise TraceError(f"{where}: 'pressure' must be a number or null, got {p!r}")
        dets = obj.get("detections", [])
        if not isinstance(dets, list):
            raise TraceError(f"{where}: 'detections' must be a list")
        lat = obj.get("latency_ms", 0.0)
        if isinstance(lat, bool) or not isinstance(lat, (int, float)) or not 0 <= lat < math.inf:
            raise TraceError(f"{where}: 'latency_ms' must be a non-negative number, got {lat!r}")
        last_t = float(t)
        yield TraceStep(no, float(t), None if p is None else float(p), [_detection(d, where) for d in dets], float(lat))


class _TracePressure:
    """The newest sample is the current line's (fresh), or None when it is null.

    ``follow`` turns trace steps into the loop's frames, serving each line's
    pressure as that step's sample.
    """

    def __init__(self, frame_size: tuple[int, int]) -> None:
        self.sample: PressureSample | None = None
        self.frame_size = frame_size

    def latest(self) -> PressureSample | None:
        return self.sample

    def follow(self, steps: Iterable[TraceStep]) -> Iterator[PipelineFrame]:
        seq = 0
        for step in steps:
            if step.pressure is None:
                self.sample = None
            else:
                seq += 1
                self.sample = PressureSample(
                    seq, step.t, step.pressure, step.pressure, 0.0, None, None, ("trace",), "trace"
                )
            yield PipelineFrame(step, step.t, step.line, 0, frame_size=self.frame_size)


def _scripted_infer(frame_size: tuple[int, int]) -> Callable[[Tier, Any], InferenceResult]:
    """Inference that returns the line's own detections and latency (the frame is the TraceStep)."""

    def infer(tier: Tier, step: TraceStep) -> InferenceResult:
        return InferenceResult(tier, step.detections, Latency(0.0, step.latency_ms, 0.0), frame_size)

    return infer


class TraceRows(BaseSink):
    """One output object per step (t, line, tier, R, stalled, probe, committed base tier,
    switch reason) handed to ``emit``: the JSONL printer of ``replay.py trace``."""

    def __init__(self, policy: Policy, emit: Callable[[dict], None]):
        self.policy, self.emit = policy, emit

    def on_step(self, step: StepResult, frame: PipelineFrame) -> None:
        line: TraceStep = frame.image
        self.emit(
            {
                "t": line.t,
                "line": line.line,
                "tier": step.tier.name,
                "R": line.pressure,
                "stalled": step.stalled,
                "probe": step.probe,
                "base": self.policy.committed.name,
                "switch": step.switch.reason if step.switch else None,
            }
        )


def jsonl_printer(fh: IO[str]) -> Callable[[dict], None]:
    """One JSON line per row; a reader that has gone ends the run (the printer is a sink,
    whose exceptions the frame loop would log and go on from, once per step)."""

    def emit(row: dict) -> None:
        try:
            print(json.dumps(row), file=fh, flush=True)
        except BrokenPipeError:
            raise StdoutClosed from None

    return emit


def run_trace(
    steps: Iterable[TraceStep],
    policy: str | Policy,
    frame_size: tuple[int, int] = (1242, 375),
    probe: ProbeSchedule | None = None,
    deadline: LatencyDeadline | None = None,
    *,
    cfg: Config | None = None,
    calibration: Calibration | None = None,
    emit: Callable[[dict], None] | None = None,
) -> list[dict]:
    """Run ``policy`` (a name built from ``cfg`` and ``calibration``, or a Policy with
    the given ``probe`` and ``deadline``) over the trace; each output row goes to
    ``emit``, or is returned in a list when there is none."""
    cfg = cfg or Config()
    pressure = _TracePressure(frame_size)
    rows: list[dict] = []
    guards = (probe, deadline) if isinstance(policy, Policy) else None
    clock = FrameClock()
    ctl = build_controller(cfg, calibration, _scripted_infer(frame_size), pressure, clock, policy=policy, guards=guards)
    run_frames(clock.follow(pressure.follow(steps)), ctl, [TraceRows(ctl.policy, emit or rows.append)])
    return rows


def run_trace_file(
    fh: IO[str],
    policy: str | Policy,
    name: str,
    frame_size: tuple[int, int] = (1242, 375),
    probe: ProbeSchedule | None = None,
    deadline: LatencyDeadline | None = None,
    **kw: Any,
) -> list[dict]:
    return run_trace(parse_trace(fh, name), policy, frame_size, probe, deadline, **kw)
