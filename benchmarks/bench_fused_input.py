"""Normalise and transpose folded into the graph (a uint8 input), against NumPy's normalise (not kept).

    .venv/bin/python benchmarks/bench_fused_input.py [--rounds 7] [--frames 10] [--source demo|kitti]

Each dev tier gets, in memory (the shared files are never touched), a model
whose input is the letterboxed frame as OpenCV holds it: uint8, NHWC, BGR.
In front of the original graph: BGR->RGB (``gather``: Gather on the channel
axis; ``slice``: Transpose first, then a reversed Slice), Cast to float and
Mul by 1/255, the same float32 arithmetic as ``yolo.preprocess``, so the
original graph sees the same values (checked: bit-identical outputs). The
Python side is then one ``cv2.resize`` into the uint8 buffer. A third model
(``slice+max``) also returns the class-score max that postprocess computes
first in NumPy.

Printed: whether outputs are identical; the median microseconds ONNX Runtime
spends in each added node (its profiler) next to what NumPy/OpenCV spend on
the same work right after a run; and per tier, alternating rounds, the
bare ``session.run`` floor, ``library.infer`` and the fused path, with
their ratios to the floor (median [min-max] over rounds). Needs the onnx
package (``pip install -e '.[test]'``).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import cv2
import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from bench_overhead import load_frames  # noqa: E402

from assets import dev_models  # noqa: E402

from rams_daemon import ModelLibrary, Tier  # noqa: E402
from rams_daemon.config import InferenceConfig  # noqa: E402
from rams_daemon.logsetup import configure  # noqa: E402
from rams_daemon.models import session_options  # noqa: E402
from rams_daemon.onnx_runtime import onnxruntime as ort  # noqa: E402
from rams_daemon.yolo import PAD_VALUE, letterbox, postprocess  # noqa: E402

VARIANTS = ("gather", "slice", "slice+max")
U8_INPUT = "images_bgr_u8"


def fused_model(path: Path, variant: str) -> bytes:
    """The model at ``path`` behind a uint8 NHWC BGR input (serialised)."""
    model = onnx.load(str(path))
    g = model.graph
    name, size = g.input[0].name, g.input[0].type.tensor_type.shape.dim[2].dim_value

    def const(name: str, value: np.ndarray) -> str:
        g.initializer.append(numpy_helper.from_array(value, name))
        return name

    axis1 = np.array([1], np.int64)
    if variant == "gather":
        front = [
            helper.make_node(
                "Gather", [U8_INPUT, const("rams_bgr", np.array([2, 1, 0], np.int64))], ["rams_rgb"], axis=3
            ),
            helper.make_node("Transpose", ["rams_rgb"], ["rams_nchw"], perm=[0, 3, 1, 2]),
        ]
    else:
        reverse = [
            const("rams_rev_start", np.array([-1], np.int64)),
            const("rams_rev_end", np.array([-(1 << 62)], np.int64)),
        ]
        reverse += [const("rams_axis1", axis1), const("rams_rev_step", np.array([-1], np.int64))]
        front = [
            helper.make_node("Transpose", [U8_INPUT], ["rams_bgr_nchw"], perm=[0, 3, 1, 2]),
            helper.make_node("Slice", ["rams_bgr_nchw", *reverse], ["rams_nchw"]),
        ]
    front += [
        helper.make_node("Cast", ["rams_nchw"], ["rams_float"], to=TensorProto.FLOAT),
        helper.make_node("Mul", ["rams_float", const("rams_inv255", np.array(1 / 255.0, np.float32))], [name]),
    ]
    nodes = front + list(g.node)
    del g.node[:]
    g.node.extend(nodes)
    del g.input[:]
    g.input.append(helper.make_tensor_value_info(U8_INPUT, TensorProto.UINT8, [1, size, size, 3]))
    if variant == "slice+max":
        classes = [
            const("rams_cls_start", np.array([4], np.int64)),
            const("rams_cls_end", np.array([1 << 30], np.int64)),
        ]
        g.node.extend(
            [
                helper.make_node("Slice", [g.output[0].name, *classes, "rams_axis1"], ["rams_cls"]),
                helper.make_node("ReduceMax", ["rams_cls"], ["rams_best"], axes=[1], keepdims=0),
            ]
        )
        g.output.append(helper.make_tensor_value_info("rams_best", TensorProto.FLOAT, [1, None]))
    onnx.checker.check_model(model)
    return model.SerializeToString()


class FusedPath:
    """Letterbox into a uint8 NHWC buffer (one resize), then the fused session."""

    def __init__(self, model: bytes, size: int, profile: str | None = None):
        opts = session_options(InferenceConfig())
        opts.log_severity_level = 3  # ORT warns about initializers its optimiser folds away
        if profile:
            opts.enable_profiling, opts.profile_file_prefix = True, profile
        self.session = ort.InferenceSession(model, opts, providers=["CPUExecutionProvider"])
        self.size = size
        self.buffer = np.full((1, size, size, 3), PAD_VALUE, np.uint8)
        self.geometry: tuple[int, int] | None = None

    def fill(self, frame: np.ndarray):
        h, w = frame.shape[:2]
        lb, nw, nh = letterbox(w, h, self.size)
        if self.geometry != (w, h):
            self.buffer.fill(PAD_VALUE)
            self.geometry = (w, h)
        top, left = int(lb.pad_y), int(lb.pad_x)
        view = self.buffer[0, top : top + nh, left : left + nw]
        resized = cv2.resize(frame, (nw, nh), dst=view, interpolation=cv2.INTER_LINEAR)
        assert np.shares_memory(resized, self.buffer), "OpenCV allocated instead of writing into the buffer"
        return lb

    def run(self) -> list[np.ndarray]:
        return self.session.run(None, {U8_INPUT: self.buffer})


def node_costs(model: bytes, size: int, frame: np.ndarray, runs: int = 30) -> dict[str, float]:
    """Median microseconds per added node (ORT's profiler), by op type."""
    with tempfile.TemporaryDirectory() as tmp:
        path = FusedPath(model, size, profile=str(Path(tmp) / "p"))
        path.fill(frame)
        for _ in range(runs):
            path.run()
        events = json.loads(Path(path.session.end_profiling()).read_text())
    per_node: dict[tuple[str, str], list[float]] = defaultdict(list)
    for e in events:
        if e.get("cat") == "Node" and e["name"].endswith("_kernel_time"):
            per_node[(e["args"]["op_name"], e["name"])].append(e["dur"])
    added = {"Gather", "Cast", "Mul", "ReduceMax"}
    out: dict[str, float] = defaultdict(float)
    for (op, node), durs in per_node.items():
        first = node.split("_kernel_time")[0]
        if op in added or (op in ("Transpose", "Slice") and "/" not in first):  # ours have no scope path
            out[op] += statistics.median(durs)
    return dict(out)


def numpy_costs(lib: ModelLibrary, tier: Tier, frames: list[np.ndarray]) -> dict[str, float]:
    """Median microseconds after a run: the library's letterbox, its normalise part, the class-score max."""
    m = lib.models[tier]
    pre, resize, amax = [], [], []
    for f in frames * 3:
        m.run(m.buffer.blob)
        t0 = time.perf_counter()
        m.buffer.fill(f)
        pre.append(time.perf_counter() - t0)
        out = m.run(m.buffer.blob)
        t0 = time.perf_counter()
        out[0, 4:].max(axis=0)
        amax.append(time.perf_counter() - t0)
        h, w = f.shape[:2]
        _, nw, nh = letterbox(w, h, m.input_size)
        m.run(m.buffer.blob)
        t0 = time.perf_counter()
        cv2.resize(f, (nw, nh), dst=m.buffer.resized, interpolation=cv2.INTER_LINEAR)
        resize.append(time.perf_counter() - t0)
    med = lambda v: statistics.median(v) * 1e6  # noqa: E731
    return {"letterbox": med(pre), "resize": med(resize), "class max": med(amax)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--source", choices=["demo", "kitti"], default="demo")
    args = ap.parse_args()
    configure("error")
    frames = load_frames(args.source, args.frames)
    lib = ModelLibrary.from_paths({t: (str(p), s) for t, (p, s) in dev_models().items()})
    cfg = lib.inference
    models = {t: {v: fused_model(p, v) for v in VARIANTS} for t, (p, _) in dev_models().items()}
    paths = {t: {v: FusedPath(models[t][v], lib.models[t].input_size) for v in VARIANTS} for t in Tier}

    print(
        f"source {args.source} ({frames[0].shape[1]}x{frames[0].shape[0]}), {args.rounds} rounds x {args.frames} frames"
    )
    print(
        "identical outputs (fused vs the original graph on the same float32 values), max |diff| vs the library's blob:"
    )
    for t in Tier:
        m = lib.models[t]
        same, worst = 0, 0.0
        for f in frames:
            fused = paths[t]["slice"]
            fused.fill(f)
            got = fused.run()[0]
            blob = np.ascontiguousarray(fused.buffer[..., ::-1].transpose(0, 3, 1, 2)).astype(np.float32)
            blob *= np.float32(1 / 255.0)
            same += np.array_equal(got, m.run(blob))
            m.buffer.fill(f)
            worst = max(worst, float(np.abs(got - m.run(m.buffer.blob)).max()))
        print(
            f"  {t.name:<7} {same}/{len(frames)} identical, {worst:.2e} vs the library (its pad: 114/255, an ulp off)"
        )

    print("microseconds, ORT nodes added (median of 30 runs) | NumPy/OpenCV after a run (median):")
    for t in Tier:
        nodes = {v: node_costs(models[t][v], lib.models[t].input_size, frames[0]) for v in VARIANTS}
        nump = numpy_costs(lib, t, frames)
        parts = "; ".join(f"{v}: " + ", ".join(f"{k} {us:.0f}" for k, us in c.items()) for v, c in nodes.items())
        print(f"  {t.name:<7} {parts} | " + ", ".join(f"{k} {us:.0f}" for k, us in nump.items()))

    floor: dict[Tier, list[float]] = {t: [] for t in Tier}
    timed: dict[Tier, dict[str, list[float]]] = {t: {"infer": [], "gather": [], "slice": []} for t in Tier}
    blobs: dict[Tier, list[np.ndarray]] = {t: [] for t in Tier}
    for t in Tier:
        for f in frames:
            lib.models[t].buffer.fill(f)
            blobs[t].append(lib.models[t].buffer.blob.copy())
    for r in range(args.rounds):
        for t in Tier:
            m = lib.models[t]
            order = ["floor", "infer", "gather", "slice"]
            for mode in order if r % 2 == 0 else order[::-1]:
                ms = []
                for i, f in enumerate(frames):
                    t0 = time.perf_counter()
                    if mode == "floor":
                        m.run(blobs[t][i])
                    elif mode == "infer":
                        lib.infer(t, f)
                    else:
                        fused = paths[t][mode]
                        lb = fused.fill(f)
                        out = fused.run()[0]
                        postprocess(
                            out,
                            lb,
                            m.names,
                            conf_threshold=cfg.conf_threshold,
                            iou_threshold=cfg.iou_threshold,
                            max_detections=cfg.max_detections,
                        )
                    ms.append((time.perf_counter() - t0) * 1e3)
                (floor[t] if mode == "floor" else timed[t][mode]).append(statistics.median(ms))
    fmt = lambda v, f: f"{format(statistics.median(v), f)} [{format(min(v), f)}-{format(max(v), f)}]"  # noqa: E731
    print("tier    floor ms             infer/floor          fused gather/floor   fused slice/floor")
    for t in Tier:
        ratio = {k: [x / f for x, f in zip(v, floor[t])] for k, v in timed[t].items()}
        print(
            f"{t.name:<7} {fmt(floor[t], '.1f'):<20} {fmt(ratio['infer'], '.3f'):<20} "
            f"{fmt(ratio['gather'], '.3f'):<20} {fmt(ratio['slice'], '.3f')}"
        )


if __name__ == "__main__":
    main()
