"""Input layouts side by side: letterbox vs fold (per overlap) vs auto, on labelled KITTI frames.

    .venv/bin/python benchmarks/bench_layout.py accuracy [--frames N] [--overlaps 0,0.05,0.1]
    .venv/bin/python benchmarks/bench_layout.py latency [--rounds R] [--frames N]
    .venv/bin/python benchmarks/bench_layout.py vtest [--frames N]

``accuracy``: every dev tier over ``kitti_object_eval`` (375 frames, 1,097 VRU
boxes) per layout: VRU recall with its Wilson 95 % interval, TP / FP,
precision, AP50 for person, cyclist and car (from the detections at the
library's confidence floor), measured with tier_accuracy.measure (the
report's own matching). ``latency``: ``library.infer`` per frame, letterbox
and fold in alternating rounds on the same frames; prints the fold/letterbox
ratio of the round medians per tier (min, median, max over rounds); ``--cpu``
times one intra-op thread by its CPU clock, which other jobs on a shared
machine barely move.
``vtest``: on the 768x576 demo clip auto must detect exactly what letterbox does.
``policy``: both layouts' detection caches of ``kitti_object_eval``, then the
real controller over each (the sweep) for safety2 and the fixed tiers under
``profile:heavy`` and ``profile:moderate``: SWAS, SWAS*, VRU recall and the
tier mix, with the configured (measured) tier weights.
``picture``: docs/img/fold.png, one KITTI frame as NANO's letterboxed and folded
input, each with the VRU boxes NANO found, drawn back on the frame.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import cv2

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from assets import asset, dev_models  # noqa: E402

from rams_daemon import ModelLibrary, Tier  # noqa: E402
from rams_daemon.config import InferenceConfig  # noqa: E402
from rams_daemon.logsetup import configure  # noqa: E402
from rams_daemon.replay.kitti import kitti_object  # noqa: E402
from rams_daemon.tier_accuracy import measure  # noqa: E402

DEFAULT_OVERLAP = InferenceConfig().fold_overlap


def library(layout: str, overlap: float = DEFAULT_OVERLAP, intra: int = 0) -> ModelLibrary:
    paths = {t: (str(p), s) for t, (p, s) in dev_models().items()}
    return ModelLibrary.from_paths(paths, InferenceConfig(layout=layout, fold_overlap=overlap, intra_op_threads=intra))


def eval_frames(n: int | None) -> list:
    frames = list(kitti_object(asset("data", "kitti_object_eval", "training"), 10.0))
    return frames[:n] if n else frames


def accuracy(args: argparse.Namespace) -> None:
    frames = eval_frames(args.frames)
    n_vru = sum(o.vru for f in frames for o in f.gt)
    print(f"kitti_object_eval: {len(frames)} frames, {n_vru} VRU boxes; IoU >= 0.5, conf >= 0.25\n")
    print(
        "| tier | layout | VRU recall [95 % CI] | TP / FP | precision | AP50 person | AP50 cyclist | AP50 car |"
        " mean ms |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    configs = [("letterbox", DEFAULT_OVERLAP), ("auto", DEFAULT_OVERLAP)]
    configs += [("fold", float(v)) for v in args.overlaps.split(",")]
    for layout, overlap in configs:
        results = measure(library(layout, overlap), frames)
        name = layout if layout == "letterbox" else f"{layout} {overlap:g}"
        for tier, acc in results.items():
            s = acc.summary()
            lo, hi = s["vru_recall_ci95"]
            ap = s["ap50"]
            print(
                f"| {tier.name} | {name} | {s['vru_recall']:.3f} [{lo:.3f}, {hi:.3f}] | {s['vru_tp']} / {s['vru_fp']} |"
                f" {s['vru_precision']:.3f} | {ap['person']:.3f} | {ap['cyclist']:.3f} | {ap['car']:.3f} |"
                f" {s['latency_ms_mean']:.1f} |",
                flush=True,
            )


def latency(args: argparse.Namespace) -> None:
    images = [f.image for f in eval_frames(args.frames)]
    intra = 1 if args.cpu else 0
    libs = {"letterbox": library("letterbox", intra=intra), "fold": library("fold", intra=intra)}
    clock = time.thread_time if args.cpu else time.perf_counter
    for lib in libs.values():  # settle caches and clocks
        for t in Tier:
            for im in images[:3]:
                lib.infer(t, im)
    ratios: dict[Tier, list[float]] = {t: [] for t in Tier}
    pre: dict[str, dict[Tier, list[float]]] = {k: {t: [] for t in Tier} for k in libs}
    for r in range(args.rounds):
        order = list(libs) if r % 2 == 0 else list(reversed(libs))
        for tier in Tier:
            med = {}
            for name in order:
                times = []
                for im in images:
                    t0 = clock()
                    res = libs[name].infer(tier, im)
                    times.append((clock() - t0) * 1e3)
                    pre[name][tier].append(res.latency_ms.pre)
                med[name] = statistics.median(times)
            ratios[tier].append(med["fold"] / med["letterbox"])
    what = "CPU time of the calling thread, 1 intra-op thread" if args.cpu else "wall time"
    print(f"library.infer {what}, fold / letterbox, medians of {len(images)} KITTI frames, {args.rounds} rounds")
    print("| tier | ratio min | median | max | pre ms letterbox | pre ms fold |")
    print("|---|---|---|---|---|---|")
    for tier in Tier:
        rs = ratios[tier]
        print(
            f"| {tier.name} | {min(rs):.3f} | {statistics.median(rs):.3f} | {max(rs):.3f} |"
            f" {statistics.median(pre['letterbox'][tier]):.2f} | {statistics.median(pre['fold'][tier]):.2f} |"
        )


def vtest(args: argparse.Namespace) -> None:
    cap = cv2.VideoCapture(str(asset("media", "vtest.avi")))
    libs = {"letterbox": library("letterbox"), "auto": library("auto")}
    same = total = 0
    for _ in range(args.frames):
        ok, im = cap.read()
        if not ok:
            break
        for tier in Tier:
            a, b = (libs[k].infer(tier, im) for k in ("letterbox", "auto"))
            total += 1
            same += a.detections == b.detections and b.strips == 1
    print(f"vtest.avi: auto == letterbox on {same} of {total} (frame, tier) pairs")


def policy(args: argparse.Namespace) -> None:
    import tempfile

    from rams_daemon.fleet.cache import build_cache, load_cache
    from rams_daemon.fleet.sweep import SweepPoint, row, run_sweep

    frames = eval_frames(args.frames)
    policies = ("safety2", "fixed-nano", "fixed-small", "fixed-medium")
    pressures = ("profile:heavy", "profile:moderate")
    print(f"kitti_object_eval: {len(frames)} frames as a 10 fps sequence; synthetic pressure, R_idle 0.05")
    print("| layout | pressure | policy | SWAS | SWAS* | VRU recall [95 % CI] | tier mix N/S/M % |")
    print("|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for layout in ("letterbox", "auto"):
            out = Path(tmp) / f"{layout}.mcap"
            build_cache(frames, library(layout), out, input_name=f"kitti_object_eval ({layout})")
            cache = load_cache(out)
            pts = [SweepPoint(pol, (), pres) for pres in pressures for pol in policies]
            for res in run_sweep(cache, pts):
                r = row(res)
                mix = "/".join(f"{100 * r[f'share_{t.key}']:.0f}" for t in Tier)
                print(
                    f"| {layout} | {r['pressure']} | {r['policy']} | {r['swas']:.3f} | {r['swas_star']:.3f} |"
                    f" {r['vru_recall']:.3f} [{r['vru_recall_lo']:.3f}, {r['vru_recall_hi']:.3f}] | {mix} |",
                    flush=True,
                )


def _draw(image, boxes, colour):
    for x1, y1, x2, y2 in boxes:
        cv2.rectangle(image, (round(x1), round(y1)), (round(x2), round(y2)), colour, 2)


def picture(args: argparse.Namespace) -> None:
    """The tier input each layout gives NANO, and what NANO finds in it, in frame pixels."""
    import numpy as np

    from rams_daemon.vru import VRU_LABELS

    frame = next(f for f in eval_frames(None) if f.name == args.frame)
    size = 320
    panels = []
    for layout in ("letterbox", "fold"):
        lib = library(layout)
        res = lib.infer(Tier.NANO, frame.image)
        model = lib.models[Tier.NANO]
        blob = model.buffer.blob[0]  # the input infer() just filled: RGB, [0, 1], CHW
        tensor = np.ascontiguousarray((blob[::-1].transpose(1, 2, 0) * 255).astype(np.uint8))
        tensor = cv2.resize(tensor, (2 * size, 2 * size), interpolation=cv2.INTER_NEAREST)
        vru = [d.box for d in res.detections if d.label in VRU_LABELS]
        shown = frame.image.copy()
        _draw(shown, [o.box for o in frame.gt if o.vru], (0, 200, 0))
        _draw(shown, vru, (0, 0, 255))
        scale = 2 * size / shown.shape[1]
        shown = cv2.resize(shown, (2 * size, round(shown.shape[0] * scale)))
        title = f"{layout}: {len(vru)} VRU boxes (red), ground truth green"
        cv2.putText(tensor, title, (8, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 2)
        panels.append(np.vstack([tensor, shown]))
    out = Path(args.out)
    cv2.imwrite(str(out), np.hstack([panels[0], np.full((panels[0].shape[0], 8, 3), 255, np.uint8), panels[1]]))
    print(f"wrote {out}")


def main() -> None:
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="mode", required=True)
    a = sub.add_parser("accuracy")
    a.add_argument("--frames", type=int, default=0, help="first N frames only (0: all 375)")
    a.add_argument("--overlaps", default="0,0.05,0.1,0.15,0.2")
    lat = sub.add_parser("latency")
    lat.add_argument("--rounds", type=int, default=6)
    lat.add_argument("--frames", type=int, default=20)
    lat.add_argument(
        "--cpu",
        action="store_true",
        help="one intra-op thread, timed by the thread's CPU clock: the cost, robust to other load on the machine",
    )
    v = sub.add_parser("vtest")
    v.add_argument("--frames", type=int, default=200)
    pol = sub.add_parser("policy")
    pol.add_argument("--frames", type=int, default=0, help="first N frames only (0: all 375)")
    pic = sub.add_parser("picture")
    pic.add_argument("--frame", default="000103.jpg", help="a frame of kitti_object_eval")
    pic.add_argument("--out", default=str(Path(__file__).resolve().parent.parent / "docs" / "img" / "fold.png"))
    args = ap.parse_args()
    configure("warning")
    {"accuracy": accuracy, "latency": latency, "vtest": vtest, "policy": policy, "picture": picture}[args.mode](args)


if __name__ == "__main__":
    main()
