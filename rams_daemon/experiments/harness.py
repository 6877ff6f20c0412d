"""Run a policy over frames through the real controller and models, under synthetic or real load."""

from __future__ import annotations

import itertools
import math
import os
import random
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np

from ..config import Config, load_config
from ..controller import StepResult
from ..errors import RamsError
from ..models import InferenceResult, ModelLibrary
from ..pipeline import BaseSink, FrameClock, PipelineFrame, build_controller, fixed_calibration, run_frames
from ..policies import Policy
from ..pressure import PressureMonitor, PressureSampler, PressureSource
from ..recording import messages
from ..replay.kitti import kitti_object
from ..replay.pressure import ScheduledPressure
from ..report.runs import RunStats
from ..tiers import Tier
from ..yolo import Detection


def find_assets() -> Path:
    """``$RAMS_ASSETS`` or ``../shared`` beside the checkout (or the working directory)."""
    here = Path(__file__).resolve().parents[2]
    candidates = [here.parent / "shared", Path.cwd().parent / "shared"]
    if env := os.environ.get("RAMS_ASSETS"):  # unset or empty: not a candidate
        candidates.insert(0, Path(env))
    for c in candidates:
        if (c / "models").is_dir():
            return c
    raise RamsError("shared assets not found: set $RAMS_ASSETS or put them at ../shared")


def dev_sets(assets: Path) -> list[str]:
    """The ``--set`` overrides that point the tiers at the dev models (a sweep loads its config from them)."""
    return [
        f'models.nano.path="{assets}/models/yolov8n-320.onnx"',
        f'models.small.path="{assets}/models/yolov8n-416.onnx"',
        f'models.medium.path="{assets}/models/yolov8n-640.onnx"',
    ]


def dev_config(assets: Path, overrides: Sequence[str] = ()) -> Config:
    return load_config("/dev/null", dev_sets(assets) + list(overrides))


@dataclass(frozen=True)
class Frame:
    image: np.ndarray
    gt: list[dict] | None  # recorded-format ground truth, or None


DEV = "kitti_object"  # the 50 labelled dev frames (30 VRU boxes)
EVAL = "kitti_object_eval"  # 375 more labelled frames (1,097 VRU boxes), for tight intervals


def kitti_root(assets: Path, split: str) -> Path:
    return assets / "data" / split / "training"


def kitti_frames(assets: Path, n: int | None = None, split: str = DEV) -> list[Frame]:
    """The first ``n`` frames of a shared KITTI object set (all: None), decoded into memory."""
    seq = itertools.islice(kitti_object(kitti_root(assets, split), 10.0), n or None)
    return [Frame(f.image, [o.to_dict() for o in f.gt] if f.gt is not None else None) for f in seq]


def clip_frames(assets: Path, n: int) -> list[Frame]:
    cap = cv2.VideoCapture(str(assets / "media" / "vtest.avi"))
    out: list[Frame] = []
    while len(out) < n:
        ok, img = cap.read()
        if not ok:
            break
        out.append(Frame(img, None))
    return out


@dataclass
class StepRec:
    t: float
    tier: Tier
    r: float | None
    stalled: bool
    probe: bool
    latency_ms: float
    detections: list[Detection]
    base: Tier  # the policy's committed (pressure) tier


@dataclass
class RunResult:
    label: str
    steps: list[StepRec] = field(default_factory=list)
    stats: RunStats | None = None

    @property
    def summary(self) -> dict:
        assert self.stats is not None
        return self.stats.summary()


def person_injector(rate: float, seed: int = 1, box=(500.0, 60.0, 760.0, 370.0)):
    """Adds a near synthetic person to an inference result with probability ``rate``."""
    rng = random.Random(seed)

    def inject(result: InferenceResult) -> InferenceResult:
        if rng.random() < rate:
            return replace(result, detections=[*result.detections, Detection("person", 0, 0.9, box)])
        return result

    return inject


class HarnessSink(BaseSink):
    """One experiment run's steps (``StepRec``) and its report statistics."""

    def __init__(self, result: RunResult, stats: RunStats, policy: Policy, t0: float):
        self.result, self.stats, self.policy, self.t0 = result, stats, policy, t0
        self.stats_source = stats.source

    def on_step(self, step: StepResult, frame: PipelineFrame) -> None:
        res = step.result
        lat = res.latency_ms
        r = None if step.stalled or step.pressure is None else step.pressure.r
        self.result.steps.append(
            StepRec(
                frame.t - self.t0,
                step.tier,
                r,
                step.stalled,
                step.probe,
                lat.total,
                res.detections,
                self.policy.committed,
            )
        )
        stamp = int(max(frame.t, 0.0) * 1e9)
        self.stats.add(
            dict(messages.inference(step, source=self.stats_source, capture_ns=stamp, inference_ns=stamp)), frame.gt
        )


def _scheduled(frames: Sequence[Frame], fps: float, repeat: int) -> Iterator[PipelineFrame]:
    """Each frame ``repeat`` times at ``fps`` of synthetic time."""
    for i in range(len(frames) * repeat):
        t = i / fps
        frame = frames[i // repeat]
        yield PipelineFrame(frame.image, t, i + 1, int(t * 1e9), gt=frame.gt)


def _back_to_back(frames: Sequence[Frame], looping: bool) -> Iterator[PipelineFrame]:
    """Frames in real time, as fast as the controller takes them (looping when ``looping``)."""
    i = 0
    while looping or i < len(frames):
        frame = frames[i % len(frames)]
        i += 1
        t = time.monotonic()
        yield PipelineFrame(frame.image, t, i, int(t * 1e9), gt=frame.gt)


def run_policy(
    lib: ModelLibrary,
    cfg: Config,
    policy: str,
    frames: Sequence[Frame],
    *,
    theta: tuple[float, float],
    label: str | None = None,
    level: Callable[[float], float] | None = None,
    sampler: PressureSampler | None = None,
    fps: float = 10.0,
    repeat: int = 1,
    seconds: float | None = None,
    inject: Callable[[InferenceResult], InferenceResult] | None = None,
    source: str = "frames",
    beta: float = 2.0,
) -> RunResult:
    """One run. ``level`` gives synthetic R by frame time (frames at ``fps``, each
    shown ``repeat`` times); with ``sampler`` instead, the real monitor runs and
    frames go through back to back in real time (looping for ``seconds`` if given)."""
    infer = lib.infer if inject is None else (lambda tier, img: inject(lib.infer(tier, img)))
    cal = fixed_calibration(*theta, mode="experiment")
    live = sampler is not None
    clock: Callable[[], float]
    pressure: PressureSource
    with ExitStack() as parts:
        if sampler is not None:
            sampler.sample()  # restart the CPU meters' interval: the first reading would span the gap
            pressure = monitor = parts.enter_context(PressureMonitor(sampler, cfg.monitor.hz))
            while monitor.latest() is None:  # as in the daemon, frames start once R exists
                time.sleep(0.01)
            clock, feed = time.monotonic, _back_to_back(frames, looping=seconds is not None)
        else:
            clock = frame_clock = FrameClock()
            pressure = ScheduledPressure(level or (lambda t: 0.0), "synthetic", clock=clock)
            feed = frame_clock.follow(_scheduled(frames, fps, repeat))
        ctl = build_controller(cfg, cal, infer, pressure, clock, policy=policy)
        accuracy = {t.name: getattr(cfg.models, t.key).accuracy for t in Tier}
        stats = RunStats(label or ctl.policy.name, source, accuracy, beta, cfg.policy.vru_conf)
        result = RunResult(label or ctl.policy.name, stats=stats)
        start = time.monotonic() if live else 0.0
        limit_s = seconds if live and seconds is not None else math.inf
        run_frames(
            feed,
            ctl,
            [HarnessSink(result, stats, ctl.policy, start)],
            should_stop=lambda: time.monotonic() - start >= limit_s,
        )
    return result
