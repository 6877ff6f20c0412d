"""The warm model library: one resident ONNX Runtime session per tier."""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import structlog

from .config import Config, InferenceConfig, ModelConfig
from .errors import ModelError
from .onnx_runtime import onnxruntime as ort
from .tensorrt import TRT_PROVIDER, engine_cache_dir, provider_options, tensorrt_version
from .tiers import Tier
from .yolo import (
    Detection,
    Letterbox,
    choose_strips,
    letterbox,
    parse_names,
    postprocess,
    preprocess,
    stack_shape,
)

log = structlog.get_logger(__name__)


@dataclass(frozen=True, slots=True)
class Latency:
    """Wall-clock milliseconds of one inference, split by stage."""

    pre: float
    infer: float
    post: float

    @property
    def total(self) -> float:
        return self.pre + self.infer + self.post


@dataclass(frozen=True, slots=True)
class InferenceResult:
    tier: Tier
    detections: list[Detection]
    latency_ms: Latency
    frame_size: tuple[int, int]  # (width, height)
    strips: int = 1  # the input layout: 1 letterboxed, 2-3 folded (yolo.Letterbox)


def choose_providers(
    tier: Tier, requested: Sequence[str], fallback: Sequence[str], available: Sequence[str]
) -> list[str]:
    """Requested providers if all exist; else the first usable fallback list; else an error."""
    missing = [p for p in requested if p not in available]
    if not missing:
        return list(requested)
    usable = [p for p in fallback if p in available]
    if fallback and usable:
        log.warning("execution provider missing, using fallback", tier=tier.name, missing=missing, using=usable)
        return usable
    raise ModelError(
        f"tier {tier.name}: execution provider(s) {', '.join(missing)} not available "
        f"(this onnxruntime has {', '.join(available)}); set "
        f"models.{tier.key}.fallback_providers to run anyway"
    )


def with_options(providers: Sequence[str], model: Path, input_size: int, inference: InferenceConfig) -> list[Any]:
    """Providers as ONNX Runtime takes them; TensorRT gets its keyed engine cache."""
    out: list[Any] = []
    for name in providers:
        if name == TRT_PROVIDER:
            trt = inference.tensorrt
            cache = engine_cache_dir(trt.engine_cache_dir, model, input_size, trt, tensorrt_version())
            out.append((name, provider_options(cache, trt)))
        else:
            out.append(name)
    return out


_global_pool: tuple[int, int] | None = None  # (intra, inter) of this process's ORT pool


def global_thread_pool(intra: int, inter: int) -> tuple[int, int]:
    """Create ONNX Runtime's process-wide pools once; returns the sizes in force.

    ORT lets a process create them once (a second call raises), so a later
    library asking for other sizes shares the first pool and says so. The
    Python API (1.32) takes sizes only: the global pool always spins; ORT's
    spin control for it (``SetGlobalSpinControl``) exists in the C API alone.
    """
    global _global_pool
    if _global_pool is None:
        ort.set_global_thread_pool_sizes(intra, inter)
        _global_pool = (intra, inter)
    elif _global_pool != (intra, inter):
        log.warning(
            "ONNX Runtime global thread pool already created; sharing it", have=_global_pool, asked=(intra, inter)
        )
    return _global_pool


def session_options(cfg: InferenceConfig) -> ort.SessionOptions:
    opts = ort.SessionOptions()
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    if cfg.thread_pool == "global":
        # One pool for all resident tiers: their workers never compete for the
        # cores, so spinning (fast hand-offs inside a run) no longer slows the
        # next tier down. The per-session settings below do not apply to it.
        global_thread_pool(cfg.intra_op_threads, cfg.inter_op_threads)
        opts.use_per_session_threads = False
        return opts
    if cfg.intra_op_threads:
        opts.intra_op_num_threads = cfg.intra_op_threads
    if cfg.inter_op_threads:
        opts.inter_op_num_threads = cfg.inter_op_threads
    # Spinning workers hand work over fast inside a run (3-9 % off each run here),
    # but left spinning after it they burn the cores between frames and steal
    # those of the next resident tier (interleaved 1.9-2.2x slower). ORT's
    # force_spinning_stop ends the spin when run() returns: the speed of
    # spinning at the CPU cost of not spinning (docs/benchmarks.md).
    spin = "1" if cfg.allow_spinning else "0"
    opts.add_session_config_entry("session.intra_op.allow_spinning", spin)
    opts.add_session_config_entry("session.inter_op.allow_spinning", spin)
    opts.add_session_config_entry("session.force_spinning_stop", "0" if cfg.spin_between_runs else "1")
    return opts


class InputBuffer:
    """One reusable model input: the NCHW blob, the resized frame, and the
    frame geometry whose padding the blob already holds (a fixed camera's
    padding never changes, so only the image area is rewritten).

    The input layout (``inference.layout``: letterbox, fold or auto) is chosen
    once per frame geometry, so every tier of one camera folds alike.
    """

    def __init__(self, size: int, layout: str = "letterbox", overlap: float = 0.0):
        self.size, self.layout, self.overlap = size, layout, overlap
        self.blob = np.empty((1, 3, size, size), np.float32)
        self.geometry: tuple[int, int] | None = None
        self.strips = 1
        self.resized: np.ndarray | None = None  # uint8 HWC

    def fill(self, frame_bgr: np.ndarray) -> Letterbox:
        """Letterbox (or fold) ``frame_bgr`` into the blob; returns its geometry."""
        geometry = (frame_bgr.shape[1], frame_bgr.shape[0])
        same = geometry == self.geometry
        if not same:
            self.strips = choose_strips(geometry[0], geometry[1], self.layout, self.overlap)
            lb, nw, nh = letterbox(geometry[0], geometry[1], self.size, self.strips, self.overlap)
            self.resized = np.empty(stack_shape(lb, nw, nh, self.size), np.uint8)
            self.geometry = None  # until the padding of the new geometry is written
        _, lb = preprocess(
            frame_bgr,
            self.size,
            self.blob,
            padded=same,
            resized=self.resized,
            strips=self.strips,
            overlap=self.overlap,
        )
        self.geometry = geometry
        return lb


class TierModel:
    """One loaded, warmed YOLOv8 session."""

    def __init__(self, tier: Tier, cfg: ModelConfig, inference: InferenceConfig, available: Sequence[str]):
        self.tier, self.cfg, self.inference = tier, cfg, inference
        path = Path(cfg.path)
        if not path.is_file():
            raise ModelError(f"tier {tier.name}: model file not found: {path}")
        providers = choose_providers(tier, cfg.providers, cfg.fallback_providers, available)
        try:
            self.session = ort.InferenceSession(
                str(path),
                sess_options=session_options(inference),
                providers=with_options(providers, path, cfg.input_size, inference),
            )
        except Exception as exc:  # onnxruntime raises its own untyped errors
            raise ModelError(f"tier {tier.name}: cannot load model {path}: {exc}") from None
        inp = self.session.get_inputs()[0]
        self.input_name = inp.name
        shape = inp.shape
        if len(shape) != 4 or any(isinstance(d, int) and d != cfg.input_size for d in shape[2:]):
            raise ModelError(
                f"tier {tier.name}: {path} expects input {shape}, but models.{tier.key}.input_size is {cfg.input_size}"
            )
        out_shape = self.session.get_outputs()[0].shape
        meta = self.session.get_modelmeta().custom_metadata_map
        self.names = parse_names(meta.get("names"))
        if len(out_shape) != 3 or (isinstance(out_shape[1], int) and out_shape[1] != 4 + len(self.names)):
            raise ModelError(
                f"tier {tier.name}: {path} output {out_shape} is not the YOLOv8 "
                f"[1, 4+C, N] layout for {len(self.names)} classes"
            )
        self.providers = self.session.get_providers()
        self.input_size = cfg.input_size
        self.buffer = self.new_buffer()  # the one infer() fills, on the calling thread

    def new_buffer(self) -> InputBuffer:
        """An input buffer of this tier's size and the configured layout."""
        return InputBuffer(self.input_size, self.inference.layout, self.inference.fold_overlap)

    def run(self, blob: np.ndarray) -> np.ndarray:
        out: np.ndarray = self.session.run(None, {self.input_name: blob})[0]
        return out

    def warm(self) -> float:
        """One inference on a blank frame; returns its milliseconds."""
        t0 = time.perf_counter()
        self.run(np.zeros((1, 3, self.input_size, self.input_size), np.float32))
        return (time.perf_counter() - t0) * 1000.0


class ModelLibrary:
    """All tiers loaded and warmed at construction; ``infer(tier, frame)`` runs one."""

    def __init__(self, models: Mapping[Tier, ModelConfig], inference: InferenceConfig | None = None):
        self.inference = inference or InferenceConfig()
        available = ort.get_available_providers()
        self.models: dict[Tier, TierModel] = {}
        for tier in sorted(models):
            t0 = time.perf_counter()
            model = TierModel(tier, models[tier], self.inference, available)
            warm_ms = model.warm()
            self.models[tier] = model
            log.info(
                "tier loaded",
                tier=tier.name,
                path=models[tier].path,
                input_size=model.input_size,
                providers=model.providers,
                load_ms=round((time.perf_counter() - t0) * 1000.0, 1),
                warm_ms=round(warm_ms, 1),
            )

    @classmethod
    def from_config(cls, config: Config) -> ModelLibrary:
        return cls({t: getattr(config.models, t.key) for t in Tier}, config.inference)

    @classmethod
    def from_paths(
        cls, paths: Mapping[Tier, tuple[str, int]], inference: InferenceConfig | None = None
    ) -> ModelLibrary:
        """Build from ``{tier: (path, input_size)}``."""
        return cls({t: ModelConfig(path=str(p), input_size=s) for t, (p, s) in paths.items()}, inference)

    @property
    def tiers(self) -> list[Tier]:
        return list(self.models)

    def infer(self, tier: Tier, frame_bgr: np.ndarray) -> InferenceResult:
        """Detect objects in one BGR frame with the given tier."""
        model = self.models[tier]
        t0 = time.perf_counter()
        lb = model.buffer.fill(frame_bgr)
        return self.run_prepared(tier, model.buffer.blob, lb, (time.perf_counter() - t0) * 1e3)

    def run_prepared(self, tier: Tier, blob: np.ndarray, lb: Letterbox, pre_ms: float) -> InferenceResult:
        """Run and decode a blob preprocessed elsewhere (``InputBuffer.fill``,
        e.g. on a prefetch thread); ``pre_ms`` is what that preprocessing took."""
        model = self.models[tier]
        cfg = self.inference
        t1 = time.perf_counter()
        out = model.run(blob)
        t2 = time.perf_counter()
        dets = postprocess(
            out,
            lb,
            model.names,
            conf_threshold=cfg.conf_threshold,
            iou_threshold=cfg.iou_threshold,
            max_detections=cfg.max_detections,
        )
        t3 = time.perf_counter()
        latency = Latency(pre_ms, (t2 - t1) * 1e3, (t3 - t2) * 1e3)
        return InferenceResult(tier, dets, latency, (lb.width, lb.height), lb.strips)


def check_models(config: Config) -> list[str]:
    """Load and warm every tier as ``rams run`` would (one at a time, then freed).

    For ``rams check-config``: a missing or broken model is found before the
    service starts. Returns one line per tier; raises the first ModelError.
    """
    available = ort.get_available_providers()
    lines = []
    for tier in Tier:
        cfg = getattr(config.models, tier.key)
        try:
            model = TierModel(tier, cfg, config.inference, available)
            model.warm()
        except ModelError as exc:
            raise ModelError(f"models.{tier.key}.path: {exc}") from None
        lines.append(f"models.{tier.key}: {cfg.path} loads ({', '.join(model.providers)})")
        del model
    return lines
