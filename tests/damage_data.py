"""A small closed RAMS recording with every reader's topics, written by the real Recorder, and bit flips.

Frames carry real detections near their ground truth, a JPEG of a real KITTI
frame (scaled down, so the file stays small), pressure samples and events; a
small chunk size spreads them over many chunks, as a long recording would be.
Where the chunks are comes from mcap's own reader (its summary), not from
RAMS' reader under test.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
from mcap.reader import make_reader

from rams_daemon.config import ImagesConfig, RecordingConfig
from rams_daemon.controller import StepResult
from rams_daemon.models import InferenceResult, Latency
from rams_daemon.pressure import PressureSample
from rams_daemon.recording import Recorder, messages
from rams_daemon.replay.frames import GTObject
from rams_daemon.tiers import Tier
from rams_daemon.yolo import Detection

START_NS = 1_780_000_000 * 10**9
FPS = 10.0


def write_recording(out: Path, image_path: Path, frames: int = 40, chunk_size: int = 4096) -> Path:
    """A closed recording of ``frames`` frames (one JPEG each) under ``out``; returns its path."""
    image = cv2.resize(cv2.imread(str(image_path)), (96, 32))
    header = {
        messages.CONFIG: {
            "config": {"policy": {"name": "safety2", "vru_conf": 0.25}},
            "run": {"id": "r1", "pressure": "x", "policy": {}},
        },
    }
    cfg = RecordingConfig(
        dir=str(out),
        max_file_bytes=2**40,
        max_file_s=1e9,
        budget_bytes=0,
        min_free_bytes=0,
        flush_interval_s=3600.0,
        fsync_interval_s=3600.0,
        images=ImagesConfig(enabled=True, rate_hz=1000.0, annotations=False),
    )
    rec = Recorder(cfg, host="damage", header=lambda: header, chunk_size=chunk_size).open()
    rec.event("start", t=0.0, policy="safety2", source="cam")
    for seq in range(1, frames + 1):
        t = seq / FPS
        ns = START_NS + int(t * 1e9)
        tier = list(Tier)[(seq // 7) % 3]
        box = (10.0 + seq, 5.0, 40.0 + seq, 30.0)
        gt = [GTObject("person", "Pedestrian", box, False)]
        dets = [Detection("person", 0, 0.5 + (seq % 5) / 10, (box[0] + 1, box[1], box[2], box[3] + 1))]
        if seq % 3 == 0:
            dets.append(Detection("car", 2, 0.7, (60.0, 10.0, 90.0, 30.0)))
        rec.pressure(PressureSample(seq, t, 0.2 + (seq % 4) / 10, 0.2, 0.3, None, None, ("cpu",), "system"))
        rec.ground_truth(seq, gt, source="cam", name=f"{seq:06d}", capture_ns=ns)
        res = InferenceResult(tier, dets, Latency(1.0, 20.0 + seq % 7, 0.5), (96, 32))
        rec.inference(StepResult(seq, t, tier, "safety2", None, False, res, None, True), source="cam", capture_ns=ns)
        rec.image(image, capture_ns=ns, t=t)
    rec.event("stop", t=frames / FPS, frames=frames)
    path = rec.close()
    assert path is not None
    return path


def chunks(path: Path) -> list[tuple[int, int]]:
    """(offset, length) of every chunk record, from the file's own summary (mcap's reader)."""
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    return sorted((c.chunk_start_offset, c.chunk_length) for c in summary.chunk_indexes)


def flipped(src: Path, dst: Path, byte: int, bit: int) -> Path:
    """A copy of ``src`` with one bit changed."""
    shutil.copyfile(src, dst)
    with open(dst, "r+b") as fh:
        fh.seek(byte)
        b = fh.read(1)[0]
        fh.seek(byte)
        fh.write(bytes([b ^ (1 << bit)]))
    return dst


def topic_counts(path: Path) -> dict[str, int]:
    """Messages per topic of an intact file, by mcap's reader."""
    out: dict[str, int] = {}
    with open(path, "rb") as fh:
        for _s, ch, _m in make_reader(fh).iter_messages():
            out[ch.topic] = out.get(ch.topic, 0) + 1
    return out
