"""Run a policy over frames through the real controller and models, under synthetic or real load."""

from __future__ import annotations

import os
import random
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Optional, Sequence

import cv2
import numpy as np

from ..config import Config, load_config
from ..controller import Controller
from ..errors import RamsError
from ..guards import guards_from_config
from ..models import InferenceResult, ModelLibrary
from ..policies import policy_from_config
from ..pressure import PressureMonitor, PressureSampler
from ..recording import messages
from ..replay.kitti import kitti_object
from ..replay.pressure import ScheduledPressure
from ..report.runs import RunStats
from ..tiers import Tier
from ..yolo import Detection


def find_assets() -> Path:
    """``$RAMS_ASSETS`` or ``../shared`` beside the checkout (or the working directory)."""
    here = Path(__file__).resolve().parents[2]
    for c in filter(None, [os.environ.get("RAMS_ASSETS"), here.parent / "shared", Path.cwd().parent / "shared"]):
        if (Path(c) / "models").is_dir():
            return Path(c)
    raise RamsError("shared assets not found: set $RAMS_ASSETS or put them at ../shared")


def dev_config(assets: Path, overrides: Sequence[str] = ()) -> Config:
    sets = [f'models.nano.path="{assets}/models/yolov8n-320.onnx"',
            f'models.small.path="{assets}/models/yolov8n-416.onnx"',
            f'models.medium.path="{assets}/models/yolov8n-640.onnx"']
    return load_config("/dev/null", sets + list(overrides))


@dataclass(frozen=True)
class Frame:
    image: np.ndarray
    gt: Optional[list[dict]]  # recorded-format ground truth, or None


def kitti_frames(assets: Path, n: Optional[int] = None) -> list[Frame]:
    seq = kitti_object(assets / "data" / "kitti_object" / "training", 10.0)
    out = [Frame(f.image, [o.to_dict() for o in f.gt] if f.gt is not None else None) for f in seq]
    return out[:n] if n else out


def clip_frames(assets: Path, n: int) -> list[Frame]:
    cap = cv2.VideoCapture(str(assets / "media" / "vtest.avi"))
    out = []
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
    r: Optional[float]
    stalled: bool
    probe: bool
    latency_ms: float
    detections: list[Detection]
    base: Tier  # the policy's committed (pressure) tier


@dataclass
class RunResult:
    label: str
    steps: list[StepRec] = field(default_factory=list)
    stats: Optional[RunStats] = None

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


def run_policy(lib: ModelLibrary, cfg: Config, policy: str, frames: Sequence[Frame], *,
               theta: tuple[float, float], label: Optional[str] = None,
               level: Optional[Callable[[float], float]] = None, sampler: Optional[PressureSampler] = None,
               fps: float = 10.0, repeat: int = 1, seconds: Optional[float] = None,
               inject: Optional[Callable[[InferenceResult], InferenceResult]] = None,
               source: str = "frames", beta: float = 2.0) -> RunResult:
    """One run. ``level`` gives synthetic R by frame time (frames at ``fps``, each
    shown ``repeat`` times); with ``sampler`` instead, the real monitor runs and
    frames go through back to back in real time (looping for ``seconds`` if given)."""
    lo, hi = theta
    pol = policy_from_config(cfg.policy, lo, hi, name=policy)
    probe, deadline = guards_from_config(cfg.policy, hi)
    accuracy = {t.name: getattr(cfg.models, t.key).accuracy for t in Tier}
    stats = RunStats(label or pol.name, source, accuracy, beta, cfg.policy.vru_conf)
    result = RunResult(label or pol.name, stats=stats)
    infer = lib.infer if inject is None else (lambda tier, img: inject(lib.infer(tier, img)))
    live = sampler is not None
    now = [0.0]
    if live:
        sampler.sample()  # restart the CPU meters' interval: the first reading would span the gap
        monitor = PressureMonitor(sampler, cfg.monitor.hz).start()
        pressure = monitor
        while monitor.latest() is None:  # as in the daemon, frames start once R exists
            time.sleep(0.01)
    else:
        pressure = ScheduledPressure(level or (lambda t: 0.0), "synthetic")
    ctl = Controller(infer, pol, pressure, stall_after_s=cfg.monitor.stall_tolerance / cfg.monitor.hz,
                     clock=time.monotonic if live else (lambda: now[0]), probe=probe, deadline=deadline)
    try:
        start = time.monotonic()
        i = 0
        while True:
            if live:
                if seconds is not None:
                    if time.monotonic() - start >= seconds:
                        break
                elif i >= len(frames):
                    break
                frame = frames[i % len(frames)]
                t = time.monotonic()
            else:
                if i >= len(frames) * repeat:
                    break
                frame = frames[i // repeat]
                t = now[0] = i / fps
                pressure.at(t)
            i += 1
            step = ctl.step(frame.image, t=t, frame_seq=i)
            res = step.result
            lat = res.latency_ms
            r = None if step.stalled or step.pressure is None else step.pressure.r
            result.steps.append(StepRec(t - (start if live else 0.0), step.tier, r, step.stalled, step.probe,
                                        lat.total, res.detections, pol.committed))
            stamp = int(max(t, 0.0) * 1e9)
            stats.add(dict(messages.inference(step, source=source, capture_ns=stamp, inference_ns=stamp)),
                      frame.gt)
    finally:
        if live:
            monitor.stop()
    return result
