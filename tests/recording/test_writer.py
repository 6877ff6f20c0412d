import json
import os
import random
import signal
import subprocess
import sys
import textwrap
import time

import pytest
from mcap.reader import make_reader

from assets import RAMS, REPO

from rams_daemon import Tier
from rams_daemon.config import ImagesConfig, RecordingConfig
from rams_daemon.controller import StepResult, TierSwitch
from rams_daemon.models import InferenceResult, Latency
from rams_daemon.pressure import PressureSample
from rams_daemon.recording import Recorder, messages, recover_dir, recover_file
from rams_daemon.recording.retention import enforce_retention
from rams_daemon.yolo import Detection


def step(seq, tier=Tier.SMALL, stalled=False):
    res = InferenceResult(
        tier, [Detection("person", 0, 0.8, (1.0, 2.0, 30.0, 60.0))], Latency(1.0, 20.0, 0.5), (1242, 375)
    )
    sample = PressureSample(seq, seq * 0.1, 0.42, 0.5, 0.3, None, None, ("cpu", "mem"), "system")
    return StepResult(seq, seq * 0.1, tier, "safety2", sample, stalled, res, None, True)


def header():
    return {
        messages.CALIBRATION: {
            "r_idle": 0.05,
            "theta_low": 0.15,
            "theta_high": 0.30,
            "n": 60,
            "std": 0.01,
            "min": 0.04,
            "max": 0.06,
            "host": "h",
            "time_unix": 1.0,
            "signals": ["cpu", "mem"],
            "mode": "measured",
            "attempts": 1,
        },
        messages.CONFIG: {"config": {"policy": {"name": "safety2"}}},
    }


def counts(path):
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        by_id = {c.id: c.topic for c in summary.channels.values()}
        stats = summary.statistics.channel_message_counts
        return {by_id[k]: v for k, v in stats.items() if v}, summary


def test_roundtrip_channels_schemas_and_payloads(tmp_path):
    rec = Recorder(RecordingConfig(dir=str(tmp_path)), host="pi5", header=header).open()
    for i in range(1, 6):
        rec.inference(step(i), source="file:x.avi", capture_ns=1_000 + i)
    rec.pressure(PressureSample(1, 0.1, 0.2, 0.3, 0.1, 45.0, None, ("cpu", "mem", "temp"), "external"))
    rec.tier_switch(TierSwitch(0.3, Tier.SMALL, Tier.MEDIUM, None, "stall"))
    rec.event("stall", seq=3)
    assert rec.active_path.name.endswith(".mcap.active")
    final = rec.close()
    assert final.name.startswith("rams-pi5-") and final.suffix == ".mcap"
    assert not list(tmp_path.glob("*.active"))
    n, summary = counts(final)
    assert n == {
        messages.INFERENCE: 5,
        messages.PRESSURE: 1,
        messages.TIER_SWITCH: 1,
        messages.EVENTS: 1,
        messages.CALIBRATION: 1,
        messages.CONFIG: 1,
    }
    names = {s.name: s for s in summary.schemas.values()}
    assert {"rams.Inference", "rams.Pressure", "foxglove.CompressedImage"} <= set(names)
    assert json.loads(names["rams.Inference"].data)["properties"]["tier"]["enum"] == ["NANO", "SMALL", "MEDIUM"]
    with open(final, "rb") as fh:
        msgs = [(c.topic, json.loads(m.data)) for _, c, m in make_reader(fh).iter_messages(topics=[messages.INFERENCE])]
    first = msgs[0][1]
    assert first["seq"] == 1 and first["tier"] == "SMALL" and first["R"] == 0.42 and first["vru"]
    assert first["detections"][0] == {"label": "person", "class_id": 0, "conf": 0.8, "box": [1.0, 2.0, 30.0, 60.0]}
    assert first["latency_ms"] == {"pre": 1.0, "infer": 20.0, "post": 0.5} and first["frame_w"] == 1242


def test_stalled_step_records_no_pressure(tmp_path):
    rec = Recorder(RecordingConfig(dir=str(tmp_path)), header=header).open()
    rec.inference(step(1, Tier.MEDIUM, stalled=True), source="s", capture_ns=1)
    final = rec.close()
    with open(final, "rb") as fh:
        ((_, _, m),) = make_reader(fh).iter_messages(topics=[messages.INFERENCE])
    assert "R" not in json.loads(m.data) and json.loads(m.data)["stalled"]  # absent: left out


def test_images_and_annotations_rate_limited(tmp_path):
    import numpy as np

    cfg = RecordingConfig(dir=str(tmp_path), images=ImagesConfig(enabled=True, rate_hz=2.0, annotations=True))
    rec = Recorder(cfg, header=header).open()
    frame = np.full((48, 64, 3), 128, np.uint8)
    written = [
        rec.image(frame, capture_ns=i, t=i * 0.1, detections=[Detection("person", 0, 0.9, (1, 2, 3, 4))])
        for i in range(10)
    ]
    final = rec.close()
    assert written.count(True) == 2
    n, _ = counts(final)
    assert n[messages.IMAGE] == 2 and n[messages.ANNOTATIONS] == 2


def test_rotation_by_size_and_every_file_self_contained(tmp_path):
    rec = Recorder(RecordingConfig(dir=str(tmp_path), max_file_bytes=5000), header=header, chunk_size=2048).open()
    for i in range(1, 400):
        rec.inference(step(i), source="s", capture_ns=i)
    rec.close()
    files = sorted(tmp_path.glob("rams-*.mcap"))
    assert len(files) >= 3
    total = 0
    for f in files:
        n, _ = counts(f)
        assert n[messages.CALIBRATION] == 1 and n[messages.CONFIG] == 1
        total += n.get(messages.INFERENCE, 0)
    assert total == 399
    assert [f.name for f in files] == sorted(f.name for f in files)


def test_rotation_by_duration(tmp_path):
    rec = Recorder(RecordingConfig(dir=str(tmp_path), max_file_s=1.0), header=header).open()
    rec.inference(step(1), source="s", capture_ns=1)
    time.sleep(1.1)
    rec.inference(step(2), source="s", capture_ns=2)
    rec.close()
    assert len(list(tmp_path.glob("rams-*.mcap"))) == 2


def test_retention_deletes_oldest_closed_never_protected(tmp_path):
    from recording.test_safety import rams_file

    paths = [
        rams_file(tmp_path / f"rams-h-2026010{i}T000000000Z-0001.mcap", size=1000, age_s=10_000 - i) for i in range(5)
    ]
    active = tmp_path / "rams-h-20260109T000000000Z-0002.mcap.active"
    active.write_bytes(b"y" * 1000)
    size = paths[0].stat().st_size
    res = enforce_retention(tmp_path, budget_bytes=2 * size + 1500, min_free_bytes=0, protect=active, protect_s=600)
    assert [p for p, _ in res.deleted] == paths[:3]
    assert active.exists() and paths[3].exists() and paths[4].exists()
    # a free-space floor no filesystem can meet deletes every old closed file but the newest
    res = enforce_retention(tmp_path, 0, 1 << 62, protect=active, protect_s=600)
    assert [p for p, _ in res.deleted] == [paths[3]] and paths[4].exists() and active.exists()


def test_recorder_runs_retention_on_rotation(tmp_path):
    rec = Recorder(
        RecordingConfig(dir=str(tmp_path), max_file_bytes=8000, budget_bytes=30_000, min_free_bytes=0),
        header=header,
        chunk_size=2048,
    ).open()
    largest = 0
    for i in range(1, 1500):
        rec.inference(step(i), source="s", capture_ns=i)
        if i % 10 == 0:  # age every closed file past protect_s (max_file_s)
            for p in tmp_path.glob("rams-*.mcap"):
                largest = max(largest, p.stat().st_size)
                os.utime(p, (p.stat().st_mtime - 3600, p.stat().st_mtime - 3600))
    rec.close()
    sizes = [p.stat().st_size for p in tmp_path.glob("rams-*.mcap")]
    # within the budget but for the newest file, which retention never deletes
    assert rec.stats.deleted_files > 0 and sum(sizes) <= 30_000 + largest


WRITER_SCRIPT = textwrap.dedent("""
    import sys, time
    sys.path.insert(0, {repo!r}); sys.path.insert(0, {tests!r})
    from recording.test_writer import step, header
    from rams_daemon.config import RecordingConfig
    from rams_daemon.recording import Recorder
    rec = Recorder(RecordingConfig(dir={dir!r}, flush_interval_s=0.2), header=header).open()
    i = 0
    while True:
        i += 1
        rec.inference(step(i), source="s", capture_ns=time.time_ns())
        if i % 50 == 0:
            print(i, time.time_ns(), flush=True)
        time.sleep(0.002)
""")


def test_sigkill_mid_file_recovers_everything_older_than_flush_interval(tmp_path):
    script = WRITER_SCRIPT.format(repo=str(REPO), tests=str(REPO / "tests"), dir=str(tmp_path))
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    lines = []
    while len(lines) < 12:
        lines.append(proc.stdout.readline())
    kill_ns = time.time_ns()
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    (active,) = tmp_path.glob("*.mcap.active")
    report = recover_file(active)
    assert not active.exists() and report.output.exists()
    with open(report.output, "rb") as fh:
        decode = messages.Decoder(messages.INFERENCE)
        caps = [
            messages.ns_of(decode(m.data)["capture_time"])
            for _, _, m in make_reader(fh).iter_messages(topics=[messages.INFERENCE])
        ]
    assert caps == sorted(caps)
    written_before = kill_ns - int(0.2e9)
    # every message captured more than flush_interval_s before the kill is there
    n_expected = int(lines[-1].split()[0]) - 50 if int(lines[-1].split()[1]) > written_before else 0
    assert len(caps) >= max(1, n_expected - 60)
    assert caps[-1] >= written_before - int(0.3e9)


def make_recording(tmp_path, n=300):
    rec = Recorder(RecordingConfig(dir=str(tmp_path / "src")), header=header, chunk_size=2048).open()
    for i in range(1, n):
        rec.inference(step(i), source="s", capture_ns=i)
    return rec.close()


def test_truncation_at_random_offsets_never_raises(tmp_path):
    good = make_recording(tmp_path).read_bytes()
    rng = random.Random(7)
    offsets = sorted({0, 1, 7, 8, 9, len(good) - 1} | {rng.randrange(len(good)) for _ in range(60)})
    last = -1
    for k, off in enumerate(offsets):
        for zero_tail in (False, True):
            p = tmp_path / f"cut{k}{int(zero_tail)}.mcap.active"
            p.write_bytes(good[:off] + (b"\x00" * 4096 if zero_tail else b""))
            rep = recover_file(p)
            if rep.output is None:  # nothing readable: no empty .mcap; an empty leftover is deleted
                assert rep.messages == 0 and not p.exists()
                assert rep.kept is None or rep.kept.read_bytes() == good[:off] + bytes(4096 if zero_tail else 0)
                continue
            with open(rep.output, "rb") as fh:
                got = sum(1 for _ in make_reader(fh).iter_messages())
            assert got == rep.messages
        assert rep.messages >= last  # longer prefixes never recover less
        last = rep.messages
    full = tmp_path / "full.mcap.active"
    full.write_bytes(good)
    assert recover_file(full).messages == 301  # 299 inference + calibration + config


def test_corrupted_bytes_inside_a_chunk(tmp_path):
    path = make_recording(tmp_path)
    with open(path, "rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    hit = chunks[len(chunks) // 2]  # inside a chunk, not between chunks (its message index)
    data = bytearray(path.read_bytes())
    mid = hit.chunk_start_offset + hit.chunk_length // 2
    data[mid : mid + 64] = bytes(64)
    p = tmp_path / "bad.mcap.active"
    p.write_bytes(bytes(data))
    rep = recover_file(p)
    assert 0 < rep.messages < 301 and rep.truncated  # only the chunk the zeros hit is lost
    assert rep.messages >= 301 - 10 and rep.kept is None


def test_recover_dir_and_cli(tmp_path):
    good = make_recording(tmp_path).read_bytes()
    for i in range(2):
        (tmp_path / f"rams-h-x-000{i}.mcap.active").write_bytes(good[: len(good) // 2])
    res = subprocess.run([*RAMS, "recover", str(tmp_path)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert res.stdout.count("messages") == 2
    assert len(list(tmp_path.glob("rams-h-x-*.mcap"))) == 2 and not list(tmp_path.glob("*.active"))
    assert recover_dir(tmp_path) == []


ENOSPC_SCRIPT = textwrap.dedent("""
    import resource, sys, json, time
    sys.path.insert(0, {repo!r}); sys.path.insert(0, {tests!r})
    from recording.test_writer import step, header
    from rams_daemon.config import RecordingConfig
    from rams_daemon.recording import Recorder
    import signal
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # EFBIG instead of a kill, like a full disk
    cfg = RecordingConfig(dir={dir!r}, max_file_bytes=8000, retry_s=0.02)
    rec = Recorder(cfg, header=header, chunk_size=2048).open()
    for i in range(1, 200):
        rec.inference(step(i), source="s", capture_ns=i)
    closed = rec.stats.files_closed
    rec.cfg = RecordingConfig(dir={dir!r}, max_file_bytes=10**7, retry_s=0.02)
    limit = rec.active_bytes + 6000  # the disk fills up part-way through this file
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    degraded_seen = False
    for i in range(200, 2000):
        rec.inference(step(i), source="s", capture_ns=i)
        degraded_seen |= rec.degraded is not None
        time.sleep(0.0005)
    print(json.dumps({{"closed_before": closed, "errors": rec.stats.write_errors,
                      "dropped": rec.stats.dropped, "degraded_seen": degraded_seen}}))
""")


def test_write_errors_degrade_and_keep_closed_files(tmp_path):
    script = ENOSPC_SCRIPT.format(repo=str(REPO), tests=str(REPO / "tests"), dir=str(tmp_path))
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["degraded_seen"] and out["errors"] > 0 and out["dropped"] > 0
    closed = sorted(tmp_path.glob("rams-*.mcap"))
    assert len(closed) >= out["closed_before"] >= 1
    for f in closed:  # every closed file is intact and readable
        n, _ = counts(f)
        assert n[messages.CALIBRATION] == 1
    for a in tmp_path.glob("*.active"):  # the broken one is recoverable
        recover_file(a)


@pytest.mark.parametrize("compression", ["lz4", "none"])
def test_other_compressions_round_trip(tmp_path, compression):
    rec = Recorder(RecordingConfig(dir=str(tmp_path), compression=compression), header=header).open()
    for i in range(1, 4):
        rec.inference(step(i), source="s", capture_ns=i)
    final = rec.close()
    n, summary = counts(final)
    assert n[messages.INFERENCE] == 3
    with open(final, "rb") as fh:
        from mcap.reader import make_reader as mr

        chunks = list(mr(fh).get_summary().chunk_indexes)
    assert {c.compression for c in chunks} == {"" if compression == "none" else compression}


def test_a_non_finite_reading_is_left_out_not_dropped(tmp_path):
    rec = Recorder(RecordingConfig(dir=str(tmp_path)), header=header).open()
    rec.pressure(PressureSample(1, 0.1, float("nan"), 0.3, 0.1, float("inf"), None, ("cpu", "mem"), "system"))
    rec.event("probe", value=float("-inf"))
    final = rec.close()
    assert rec.stats.dropped == 0
    with open(final, "rb") as fh:
        raw = [m.data for _, _, m in make_reader(fh).iter_messages(topics=[messages.PRESSURE, messages.EVENTS])]
    assert all(b"NaN" not in d and b"Infinity" not in d for d in raw)
    pressure = json.loads(raw[0])
    assert "R" not in pressure and "T" not in pressure and pressure["c"] == 0.3
