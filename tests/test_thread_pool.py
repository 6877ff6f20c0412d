"""Resident tiers do not slow each other down, and both ONNX Runtime pool modes work."""

import statistics
import time

import cv2
import numpy as np
import pytest

from assets import asset, dev_models

from rams_daemon import ModelLibrary, Tier
from rams_daemon.config import InferenceConfig, ModelConfig
from rams_daemon.models import session_options
from rams_daemon.yolo import preprocess


def _run_ms(lib: ModelLibrary, tier: Tier, blob: np.ndarray) -> float:
    t0 = time.perf_counter()
    lib.models[tier].run(blob)
    return (time.perf_counter() - t0) * 1e3


def _interleaved_over_alone(lib: ModelLibrary, blobs: dict, rounds: int) -> dict[str, float]:
    """Per tier: median over rounds of (t after another tier) / (t after t), samples adjacent in time."""
    ratios: dict[str, list[float]] = {t.name: [] for t in Tier}
    for k in range(rounds):
        for t in Tier:
            other = [u for u in Tier if u != t][k % 2]
            _run_ms(lib, t, blobs[t])
            alone = _run_ms(lib, t, blobs[t])
            _run_ms(lib, other, blobs[other])
            ratios[t.name].append(_run_ms(lib, t, blobs[t]) / alone)
    return {name: statistics.median(r) for name, r in ratios.items()}


@pytest.mark.slow
def test_interleaved_tiers_stay_within_5_percent_of_alone():
    """With the default options, a tier run right after another tier costs what it costs alone.

    Each round runs t, t, other, t: the second run of t is "alone", the fourth
    "interleaved", and their ratio is taken while both saw the same machine;
    the median over the rounds is the figure, a ratio, not a time. A shared
    machine can still spoil one measurement, so up to three are taken: a real
    slowdown (per-session pools that spin: 1.9-2.2x on the issue's machine)
    fails all three.
    """
    lib = ModelLibrary.from_paths({t: (str(p), s) for t, (p, s) in dev_models().items()},
                                  InferenceConfig())
    frame = cv2.imread(str(asset("data", "kitti_object", "training", "image_2", "000000.png")))
    blobs = {t: preprocess(frame, lib.models[t].input_size)[0].copy() for t in Tier}
    attempts = []
    for _ in range(3):
        attempts.append(_interleaved_over_alone(lib, blobs, rounds=16))
        if all(r <= 1.05 for r in attempts[-1].values()):
            return
    pytest.fail(f"interleaved/alone above 1.05 in three measurements: {attempts}")


def test_per_session_options_carry_threads_and_spinning():
    opts = session_options(InferenceConfig(thread_pool="per-session", intra_op_threads=3,
                                           allow_spinning=False))
    assert opts.use_per_session_threads and opts.intra_op_num_threads == 3
    assert opts.get_session_config_entry("session.intra_op.allow_spinning") == "0"


def test_global_pool_sessions_share_it_and_detect_the_same():
    """A global-pool library (in a child process: ORT's pool is once per process) detects the same."""
    import json
    import subprocess
    import sys

    path, size = dev_models()[Tier.NANO]
    bus = asset("media", "bus.jpg")
    code = f"""
import json, cv2
from rams_daemon import ModelLibrary, Tier
from rams_daemon.config import InferenceConfig, ModelConfig
from rams_daemon.models import session_options
from rams_daemon.logsetup import configure
configure("error")
cfg = InferenceConfig(thread_pool="global", intra_op_threads=2)
lib = ModelLibrary({{Tier.NANO: ModelConfig(path={str(path)!r}, input_size={size})}}, cfg)
from rams_daemon.models import global_thread_pool
other = ModelLibrary({{Tier.NANO: ModelConfig(path={str(path)!r}, input_size={size})}},
                     InferenceConfig(thread_pool="global", intra_op_threads=1))  # shares the first pool
assert other.infer(Tier.NANO, cv2.imread({str(bus)!r})).detections
dets = lib.infer(Tier.NANO, cv2.imread({str(bus)!r})).detections
print(json.dumps({{"per_session": session_options(cfg).use_per_session_threads,
                   "pool": global_thread_pool(1, 1),
                   "dets": [[d.label, d.conf, list(d.box)] for d in dets]}}))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    got = json.loads(out.stdout.strip().splitlines()[-1])
    lib = ModelLibrary({Tier.NANO: ModelConfig(path=str(path), input_size=size)},
                       InferenceConfig(thread_pool="per-session"))
    ref = [[d.label, d.conf, list(d.box)] for d in lib.infer(Tier.NANO, cv2.imread(str(bus))).detections]
    assert got["per_session"] is False and got["pool"] == [2, 1]  # created once, by the first library
    assert [d[0] for d in got["dets"]] == [d[0] for d in ref]
    assert np.allclose([d[1] for d in got["dets"]], [d[1] for d in ref], atol=1e-4)
