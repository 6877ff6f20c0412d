"""A generated fleet of RAMS recordings, written by the real Recorder.

Each host records one run per day, rotated into ``files_per_day`` files: header
(config with run id and host, calibration), pressure samples (with gaps: stalls),
ground truth on a share of frames, one /rams/inference per frame with VRU and
other detections near the ground-truth boxes, and dropped-frames events.
Deterministic for a seed, so tests can rebuild it.
"""

from __future__ import annotations

import math
import random
import uuid
from dataclasses import asdict
from pathlib import Path

from rams_daemon.config import PolicyConfig, RecordingConfig
from rams_daemon.controller import StepResult
from rams_daemon.models import InferenceResult, Latency
from rams_daemon.pressure import PressureSample
from rams_daemon.recording import Recorder, messages
from rams_daemon.tiers import Tier
from rams_daemon.yolo import Detection

DAY_NS = 86_400 * 10**9
START_NS = 1_780_000_000 * 10**9  # 2026-05-28, a fixed day so file days are stable
LATENCY = {Tier.NANO: 18.0, Tier.SMALL: 31.0, Tier.MEDIUM: 72.0}
TIERS = list(Tier)

RECORDED_ACCURACY = {"NANO": 0.372, "SMALL": 0.448, "MEDIUM": 0.503}  # the tiers' weights the fleet records


def _frame(rng: random.Random, seq: int, tier: Tier, t: float):
    """(ground truth or None, detections) of one frame."""
    gt = None
    dets = []
    if rng.random() < 0.5:
        gt = []
        for _ in range(rng.randrange(0, 3)):
            x, y = rng.uniform(0, 1000), rng.uniform(0, 250)
            box = (x, y, x + rng.uniform(20, 80), y + rng.uniform(60, 120))
            label = rng.choice(("person", "person", "cyclist", "other"))
            gt.append({"label": label, "kitti_type": label.title(), "box": list(box), "ignore": rng.random() < 0.05})
            if rng.random() < 0.4 + 0.15 * int(tier):  # bigger tiers find more
                j = rng.uniform(-4, 4)
                dets.append(
                    Detection(
                        "person" if label != "cyclist" else "bicycle",
                        0,
                        round(rng.uniform(0.2, 0.95), 3),
                        (box[0] + j, box[1] + j, box[2], box[3]),
                    )
                )
    for _ in range(rng.randrange(0, 3)):
        x, y = rng.uniform(0, 1100), rng.uniform(0, 300)
        dets.append(
            Detection(rng.choice(("car", "car", "person")), 2, round(rng.uniform(0.1, 0.9), 3), (x, y, x + 60, y + 40))
        )
    return gt, dets


def write_host_day(
    out: Path, host: str, day: int, files: int, frames_per_file: int, seed: int, fps: float = 30.0
) -> list[Path]:
    """One host's run of one day, rotated into ``files`` files under ``out``; returns them."""
    rng = random.Random(f"{seed}-{host}-{day}")
    run = {
        "id": uuid.UUID(int=rng.getrandbits(128)).hex,
        "kind": "daemon",
        "started_unix": 0.0,
        "pressure": "live",
        "source": "v4l2:///dev/video0",
        "host": host,
        "policy": asdict(PolicyConfig(name="safety2")),
    }
    config = {
        "config": {
            "models": {t.lower(): {"accuracy": a} for t, a in RECORDED_ACCURACY.items()},
            "policy": {"name": "safety2", "vru_conf": 0.25},
        },
        "run": run,
        "host": host,
    }
    header = lambda: {messages.CONFIG: config}  # noqa: E731
    cfg = RecordingConfig(
        dir=str(out),
        max_file_bytes=2**40,
        max_file_s=1e9,
        budget_bytes=0,
        min_free_bytes=0,
        flush_interval_s=3600.0,
        fsync_interval_s=3600.0,
    )
    rec = Recorder(cfg, host=host, header=header).open()
    paths = []
    base = START_NS + day * DAY_NS + rng.randrange(0, 3600) * 10**9
    tier = rng.choice(TIERS)
    seq = 0
    for f in range(files):
        for _ in range(frames_per_file):
            seq += 1
            t = seq / fps
            ns = base + int(t * 1e9)
            if rng.random() < 0.05:
                tier = rng.choice(TIERS)
            stalled = rng.random() < 0.01
            gt, dets = _frame(rng, seq, tier, t)
            if seq % 3 == 0:
                r = rng.uniform(0.05, 0.95)
                rec.pressure(PressureSample(seq, t, r, r, 0.3, None, None, ("cpu",), "system"))
            if gt is not None:
                rec.write(
                    messages.GROUND_TRUTH,
                    {"seq": seq, "source": "cam", "name": f"{seq:06d}", "objects": gt},
                    log_time_ns=ns,
                )
            used = Tier.MEDIUM if stalled else tier
            lat = LATENCY[used]
            res = InferenceResult(
                used,
                dets,
                Latency(lat * 0.1 * rng.uniform(0.8, 1.2), lat * rng.uniform(0.8, 1.5), rng.uniform(0.2, 1.0)),
                (1242, 375),
            )
            vru = any(d.label in ("person", "bicycle") and d.conf >= 0.25 for d in dets)
            step = StepResult(seq, t, used, "safety2", None, stalled, res, None, vru)
            rec.inference(step, source="v4l2:///dev/video0", capture_ns=ns)
            if rng.random() < 0.003:
                rec.event("dropped-frames", t, count=rng.randrange(1, 5))
        if f < files - 1:
            paths.append(rec.rotate())
    paths.append(rec.close())
    return [p for p in paths if p is not None]


def write_fleet(
    root: Path, hosts: int = 4, days: int = 1, files_per_day: int = 5, frames_per_file: int = 60, seed: int = 0
) -> list[Path]:
    """``hosts`` x ``days`` runs, each in ``files_per_day`` rotated files; returns every file, sorted."""
    paths = []
    for h in range(hosts):
        host = f"pi5-{h:02d}"
        for d in range(days):
            paths += write_host_day(root / host / f"day{d}", host, d, files_per_day, frames_per_file, seed)
    return sorted(paths)


def same(a, b) -> bool:
    """Equality with NaN equal to NaN, through nested dicts and lists."""
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    return a == b
