"""RAMS vs Ultralytics' own predict on the same ONNX files, side by side in one run.

    .venv/bin/python benchmarks/bench_ultralytics.py --ultralytics-python PY [--rounds 5] [--frames 8]

PY is a Python with ``ultralytics`` installed (it needs torch, so it is not
a RAMS dependency; see docs/benchmarks.md for the environment used). Each
round starts one process per contender, in alternating order, so neither
inherits the other's thread pools or caches: RAMS ``ModelLibrary.infer``
with the default options, RAMS with ``inference.thread_pool = "global"``,
and ``YOLO(path).predict(frame, imgsz=size)`` (its ONNX Runtime backend,
default session: per-session pool, spinning on). Each process warms every
tier, then times every KITTI frame once per tier (wall ms per call, a new
frame each call). Printed per tier: each contender's median ms and its
ratio to Ultralytics in the same round, median [min-max] over rounds, and
the detections each found at conf 0.25 (a check that both ran the same model).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve()
REPO = HERE.parent.parent
CONTENDERS = ("rams", "rams-global", "ultralytics")


def spec(n: int) -> dict:
    """The tiers [(name, path, size)] and the first n KITTI frame paths (found here, passed to workers)."""
    sys.path.insert(0, str(REPO / "tests"))
    from assets import asset, dev_models

    folder = asset("data", "kitti_object", "training", "image_2")
    return {
        "tiers": [(t.name, str(p), s) for t, (p, s) in dev_models().items()],
        "frames": [str(p) for p in sorted(folder.glob("*.png"))[:n]],
    }


def worker(kind: str, job: dict) -> dict:
    """One contender in this process: {tier: [ms per frame], tier + '#': detections}."""
    import cv2

    frames = [cv2.imread(p) for p in job["frames"]]
    tiers = job["tiers"]
    out: dict = {}
    if kind.startswith("rams"):
        from rams_daemon import ModelLibrary, Tier
        from rams_daemon.config import InferenceConfig
        from rams_daemon.logsetup import configure

        configure("error")
        cfg = InferenceConfig(thread_pool="global" if kind == "rams-global" else "per-session")
        lib = ModelLibrary.from_paths({Tier[name]: (p, s) for name, p, s in tiers}, cfg)
        calls = {name: (lambda f, t=Tier[name]: len(lib.infer(t, f).detections)) for name, _, _ in tiers}
    else:
        import types

        # The PyPI torchvision wheels are CUDA builds that do not load beside the CPU
        # torch; Ultralytics imports torchvision only to pick its NMS, and uses its
        # own torch NMS (ultralytics.utils.nms.TorchNMS) when torchvision is absent.
        tv = types.ModuleType("torchvision")
        tv.__version__ = "0.28.0"
        sys.modules["torchvision"] = tv
        from ultralytics.utils.nms import TorchNMS

        tv.ops = types.SimpleNamespace(nms=TorchNMS.nms)
        from ultralytics import YOLO

        models = {name: (YOLO(p, task="detect"), s) for name, p, s in tiers}
        calls = {
            name: (lambda f, m=m, s=s: len(m.predict(f, imgsz=s, conf=0.25, iou=0.45, verbose=False)[0].boxes))
            for name, (m, s) in models.items()
        }
    for call in calls.values():  # warm-up
        call(frames[0])
        call(frames[1])
    for name, call in calls.items():
        times, dets = [], 0
        for f in frames:
            t0 = time.perf_counter()
            dets += call(f)
            times.append((time.perf_counter() - t0) * 1e3)
        out[name] = times
        out[name + "#"] = dets
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--ultralytics-python", help="a Python with ultralytics installed")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--worker", choices=CONTENDERS, help=argparse.SUPPRESS)
    ap.add_argument("--job", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        print(json.dumps(worker(args.worker, json.loads(args.job))))
        return
    if not args.ultralytics_python:
        ap.error("--ultralytics-python is required (a Python where `import ultralytics` works)")
    env = {"YOLO_OFFLINE": "1", "PYTHONPATH": str(REPO)}
    import os

    env = {**os.environ, **env}
    job = spec(args.frames)
    tiers = job["tiers"]
    med: dict = {c: {} for c in CONTENDERS}
    dets: dict = {}
    for r in range(args.rounds):
        order = CONTENDERS if r % 2 == 0 else CONTENDERS[::-1]
        for c in order:
            py = args.ultralytics_python if c == "ultralytics" else sys.executable
            res = subprocess.run(
                [py, str(HERE), "--worker", c, "--job", json.dumps(job)],
                capture_output=True,
                text=True,
                env=env,
                check=False,
            )
            if res.returncode != 0:
                sys.exit(f"{c} worker failed:\n{res.stderr[-3000:]}")
            got = json.loads(res.stdout.strip().splitlines()[-1])
            for name, _, _ in tiers:
                med[c].setdefault(name, []).append(statistics.median(got[name]))
                dets[(c, name)] = got[name + "#"]
    fmt = lambda v, f: f"{format(statistics.median(v), f)} [{format(min(v), f)}-{format(max(v), f)}]"  # noqa: E731
    print(
        f"KITTI, {args.frames} frames x {args.rounds} alternating rounds, one process per contender per round; "
        "median [min-max] over rounds of the per-round median ms"
    )
    print("tier    contender     ms                       / ultralytics same round   detections (conf 0.25)")
    for name, _, _ in tiers:
        for c in CONTENDERS:
            ratio = [a / b for a, b in zip(med[c][name], med["ultralytics"][name])]
            print(f"{name:<7} {c:<13} {fmt(med[c][name], '.1f'):<24} {fmt(ratio, '.3f'):<26} {dets[(c, name)]}")


if __name__ == "__main__":
    main()
