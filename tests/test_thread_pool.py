"""Resident tiers are configured not to contend for cores, and both ONNX Runtime pool modes work."""

import cv2
import numpy as np

from assets import asset, dev_models

from rams_daemon import ModelLibrary, Tier
from rams_daemon.config import InferenceConfig, ModelConfig
from rams_daemon.models import session_options


def test_default_resident_tiers_cannot_steal_each_others_cores():
    """With the default options every resident session is one that does not contend.

    Contention between resident tiers (per-session pools left spinning after a
    run: 1.9-2.2x slower interleaved) is a speed figure, and speed lives in
    benchmarks/ (bench_interleave.py prints interleaved/alone per tier, target
    <= 1.05). What a test can hold without timing anything is the configuration
    that figure depends on, read back from the sessions ONNX Runtime built:
    each has its own pool that stops spinning when run() returns (or never
    spins), or shares the global pool.
    """
    lib = ModelLibrary.from_paths({t: (str(p), s) for t, (p, s) in dev_models().items()}, InferenceConfig())
    assert sorted(lib.models) == sorted(Tier)
    for tier, model in lib.models.items():
        opts = model.session.get_session_options()
        if opts.use_per_session_threads:
            entry = opts.get_session_config_entry
            spins = entry("session.intra_op.allow_spinning") == "1" or entry("session.inter_op.allow_spinning") == "1"
            assert not spins or entry("session.force_spinning_stop") == "1", tier
        else:
            assert lib.inference.thread_pool == "global", tier


def test_default_sessions_spin_inside_a_run_only():
    """The default is the fast one: spinning hand-offs inside a run, no spin after it."""
    path, size = dev_models()[Tier.NANO]
    lib = ModelLibrary({Tier.NANO: ModelConfig(path=str(path), input_size=size)}, InferenceConfig())
    opts = lib.models[Tier.NANO].session.get_session_options()
    assert opts.use_per_session_threads
    assert opts.get_session_config_entry("session.intra_op.allow_spinning") == "1"
    assert opts.get_session_config_entry("session.force_spinning_stop") == "1"


def test_pools_left_spinning_are_what_the_check_above_rejects():
    """The check above can fail: ORT's own default (spinning on, also between runs) is read back as such."""
    path, size = dev_models()[Tier.NANO]
    lib = ModelLibrary(
        {Tier.NANO: ModelConfig(path=str(path), input_size=size)}, InferenceConfig(spin_between_runs=True)
    )
    opts = lib.models[Tier.NANO].session.get_session_options()
    assert opts.use_per_session_threads
    assert opts.get_session_config_entry("session.intra_op.allow_spinning") == "1"
    assert opts.get_session_config_entry("session.force_spinning_stop") == "0"


def test_per_session_options_carry_threads_and_spinning():
    opts = session_options(InferenceConfig(thread_pool="per-session", intra_op_threads=3, allow_spinning=False))
    assert opts.use_per_session_threads and opts.intra_op_num_threads == 3
    assert opts.get_session_config_entry("session.intra_op.allow_spinning") == "0"
    assert opts.get_session_config_entry("session.inter_op.allow_spinning") == "0"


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
    lib = ModelLibrary(
        {Tier.NANO: ModelConfig(path=str(path), input_size=size)}, InferenceConfig(thread_pool="per-session")
    )
    ref = [[d.label, d.conf, list(d.box)] for d in lib.infer(Tier.NANO, cv2.imread(str(bus))).detections]
    assert got["per_session"] is False and got["pool"] == [2, 1]  # created once, by the first library
    assert [d[0] for d in got["dets"]] == [d[0] for d in ref]
    assert np.allclose([d[1] for d in got["dets"]], [d[1] for d in ref], atol=1e-4)
