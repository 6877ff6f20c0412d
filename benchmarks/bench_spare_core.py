"""Is a spare core really spare? A one-thread session.run on core 0 while core 1 works.

    .venv/bin/python benchmarks/bench_spare_core.py [--rounds 4] [--runs 30]

The overlap design (``inference.overlap`` with intra-op threads = cores - 1)
moves the video decode, the letterbox and the recording onto the core the
inference leaves free. That only works where the cores are independent: two
vCPUs that are hyperthreads of one physical core, or a shared memory bus,
would slow the inference as soon as the other core is busy. Per round, the
median NANO ``session.run`` (intra-op threads 1, pinned to the first allowed
core) with the second core idle, then busy with each load in turn (a child
process pinned there): a Python spin, the demo clip's video decode, a 64 MB
memory copy, another ONNX Runtime session. Printed: ms and the ratio to
idle in the same round, median [min-max]. Linux only (sched_setaffinity).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from assets import asset, dev_models  # noqa: E402

from rams_daemon import Tier  # noqa: E402
from rams_daemon.onnx_runtime import onnxruntime as ort  # noqa: E402

PIN = "import os, sys\nos.sched_setaffinity(0, {int(sys.argv[1])})\n"
LOADS = {
    "python spin": "while True:\n    pass\n",
    "video decode": (
        "import cv2\ncv2.setNumThreads(1)\nwhile True:\n    cap = cv2.VideoCapture(sys.argv[2])\n"
        "    while cap.read()[0]:\n        pass\n"
    ),
    "64 MB copy": (
        "import numpy as np\na = np.ones(1 << 24, np.float32)\nb = np.empty_like(a)\nwhile True:\n    np.copyto(b, a)\n"
    ),
    "onnx run": (
        "import numpy as np, onnxruntime as ort\no = ort.SessionOptions()\no.intra_op_num_threads = 1\n"
        "s = ort.InferenceSession(sys.argv[3], o, providers=['CPUExecutionProvider'])\n"
        "x = np.random.rand(1, 3, 320, 320).astype(np.float32)\nwhile True:\n    s.run(None, {'images': x})\n"
    ),
}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--runs", type=int, default=30, help="session.run calls per measurement")
    args = ap.parse_args()
    cores = sorted(os.sched_getaffinity(0))
    if len(cores) < 2:
        sys.exit("needs two cores")
    mine, other = cores[0], cores[1]
    os.sched_setaffinity(0, {mine})
    model = str(dev_models()[Tier.NANO][0])
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    session = ort.InferenceSession(model, opts, providers=["CPUExecutionProvider"])
    x = np.random.default_rng(0).random((1, 3, 320, 320), dtype=np.float32)
    for _ in range(5):
        session.run(None, {"images": x})

    def median_ms() -> float:
        ms = []
        for _ in range(args.runs):
            t0 = time.perf_counter()
            session.run(None, {"images": x})
            ms.append((time.perf_counter() - t0) * 1e3)
        return statistics.median(ms)

    video = str(asset("media", "vtest.avi"))
    got: dict[str, list[float]] = {"idle": [], **{k: [] for k in LOADS}}
    for _ in range(args.rounds):
        for name in got:
            child = None
            if name != "idle":
                cmd = [sys.executable, "-c", PIN + LOADS[name], str(other), video, model]
                child = subprocess.Popen(cmd)
                time.sleep(1.5)  # imported, loaded, busy
            got[name].append(median_ms())
            if child is not None:
                child.kill()
                child.wait()
    print(f"NANO session.run, 1 thread on core {mine}; load on core {other}; {args.rounds} rounds x {args.runs} runs")
    print("load            ms                   ratio to idle (same round)")
    for name, ms in got.items():
        ratio = [a / b for a, b in zip(ms, got["idle"])]
        print(
            f"{name:<15} {statistics.median(ms):6.2f} [{min(ms):.2f}-{max(ms):.2f}]  "
            f"{statistics.median(ratio):.3f} [{min(ratio):.3f}-{max(ratio):.3f}]"
        )


if __name__ == "__main__":
    main()
