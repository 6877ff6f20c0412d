"""Crafted and damaged inputs to the offline tools: a clear message and an exit code, never a traceback.

Recordings are written with the project's Recorder (or, for bytes the Recorder
cannot produce, the mcap Writer with the RAMS profile); the real tools run as
subprocesses.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.writer import Writer

from rams_daemon.config import RecordingConfig
from rams_daemon.exitcodes import EX_DATAERR, EX_NOINPUT
from rams_daemon.recording import Recorder, schemas

REPO = Path(__file__).resolve().parent.parent


def report(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(REPO / "tools" / "swas_report.py"), *map(str, args)],
                          capture_output=True, text=True, timeout=120)


def inference(seq: int = 1, **changes) -> dict:
    msg = {"seq": seq, "capture_ns": 1_000_000 * seq, "inference_ns": 2_000_000 * seq, "source": "kitti/x",
           "frame_w": 1242, "frame_h": 375, "tier": "SMALL", "policy": "safety2", "R": 0.2,
           "stalled": False, "probe": False, "latency_ms": {"pre": 1.0, "infer": 20.0, "post": 2.0},
           "detections": [{"label": "person", "class_id": 0, "conf": 0.9, "box": [0, 0, 10, 20]}],
           "vru": True}
    msg.update(changes)
    return msg


def record(path: Path, messages: list[tuple[str, dict]]) -> Path:
    """A closed RAMS recording holding ``messages``, written by the Recorder; returns its path."""
    cfg = RecordingConfig(dir=str(path), budget_bytes=0, min_free_bytes=0)
    rec = Recorder(cfg, host="crafted", header=lambda: {schemas.CONFIG: {"config": {}}}).open()
    for topic, payload in messages:
        assert rec.write(topic, payload)
    return rec.close()


def raw_record(path: Path, messages: list[tuple[str, bytes]], profile: str = schemas.PROFILE) -> Path:
    """An MCAP file with the RAMS channels and raw message bytes the Recorder would never write."""
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile=profile, library="crafted")
        channels = {}
        for topic, (name, schema) in schemas.SCHEMAS.items():
            sid = w.register_schema(name, "jsonschema", json.dumps(schema).encode())
            channels[topic] = w.register_channel(topic, "json", sid)
        for i, (topic, data) in enumerate(messages):
            w.add_message(channels[topic], log_time=i, data=data, publish_time=i)
        w.finish()
    return path


def no_traceback(res: subprocess.CompletedProcess) -> None:
    assert "Traceback" not in res.stderr, res.stderr
    assert "Traceback" not in res.stdout


NAN, BIG = float("nan"), 1e308
BAD_RECORDS = {
    # the nine crafted recordings of issue 12 that crashed the report
    "source-int": (schemas.INFERENCE, inference(2, source=5), "source"),
    "tier-unknown": (schemas.INFERENCE, inference(2, tier="XYZ"), "tier"),
    "policy-int": (schemas.INFERENCE, inference(2, policy=7), "policy"),
    "latency-string": (schemas.INFERENCE, inference(2, latency_ms={"pre": 1.0, "infer": "20", "post": 2.0}),
                       "latency_ms.infer"),
    "latency-nan": (schemas.INFERENCE, inference(2, latency_ms={"pre": NAN, "infer": 20.0, "post": 2.0}),
                    "latency_ms.pre"),
    "latency-1e308": (schemas.INFERENCE, inference(2, latency_ms={"pre": BIG, "infer": BIG, "post": BIG}),
                      "latency_ms.pre"),
    "latency-not-object": (schemas.INFERENCE, inference(2, latency_ms="fast"), "latency_ms"),
    "seq-missing": (schemas.INFERENCE, {k: v for k, v in inference(2).items() if k != "seq"}, "seq"),
    "seq-string": (schemas.INFERENCE, inference("2"), "seq"),
    # the same fault in the other fields the report reads
    "r-string": (schemas.INFERENCE, inference(2, R="high"), "R"),
    "r-nan": (schemas.INFERENCE, inference(2, R=NAN), "R"),
    "vru-string": (schemas.INFERENCE, inference(2, vru="yes"), "vru"),
    "capture-float": (schemas.INFERENCE, inference(2, capture_ns="now"), "capture_ns"),
    "detections-object": (schemas.INFERENCE, inference(2, detections={"label": "person"}), "detections"),
    "detection-conf-string": (schemas.INFERENCE, inference(2, detections=[
        {"label": "person", "class_id": 0, "conf": "high", "box": [0, 0, 1, 1]}]), "detections[0].conf"),
    "detection-box-short": (schemas.INFERENCE, inference(2, detections=[
        {"label": "person", "class_id": 0, "conf": 0.5, "box": [0, 0, 1]}]), "detections[0].box"),
    "detection-label-int": (schemas.INFERENCE, inference(2, detections=[
        {"label": 3, "class_id": 0, "conf": 0.5, "box": [0, 0, 1, 1]}]), "detections[0].label"),
    "gt-objects-string": (schemas.GROUND_TRUTH, {"seq": 1, "source": "kitti/x", "objects": "none"}, "objects"),
    "gt-box-nan": (schemas.GROUND_TRUTH, {"seq": 1, "source": "kitti/x", "objects": [
        {"label": "person", "kitti_type": "Pedestrian", "box": [0, 0, NAN, 1], "ignore": False}]},
        "objects[0].box"),
    "gt-seq-null": (schemas.GROUND_TRUTH, {"seq": None, "source": "kitti/x", "objects": []}, "seq"),
    "config-accuracy-string": (schemas.CONFIG, {"config": {"models": {"nano": {"accuracy": "high"}}}},
                               "config.models.nano.accuracy"),
    "config-models-list": (schemas.CONFIG, {"config": {"models": [1, 2]}}, "config.models"),
    "config-vru-conf-nan": (schemas.CONFIG, {"config": {"policy": {"vru_conf": NAN}}}, "config.policy.vru_conf"),
    "config-not-object": (schemas.CONFIG, {"config": 7}, "config"),
    "event-count-string": (schemas.EVENTS, {"kind": "dropped-frames", "t": 1.0, "detail": {"count": "many"}},
                           "detail.count"),
    "event-detail-list": (schemas.EVENTS, {"kind": "dropped-frames", "t": 1.0, "detail": [3]}, "detail"),
}


@pytest.mark.parametrize("case", sorted(BAD_RECORDS))
def test_report_skips_a_bad_record_and_counts_it(tmp_path, case):
    topic, payload, field = BAD_RECORDS[case]
    path = record(tmp_path, [(schemas.INFERENCE, inference(1)), (topic, payload)])
    res = report(path)
    no_traceback(res)
    assert res.returncode == 0, res.stderr
    assert f"warning: skipped 1 bad record(s) in {path}; first: {topic}: {field}" in res.stderr
    assert f"{path}: 1 skipped; first: {topic}: {field}" in res.stdout
    # the good record still makes its run, the bad inference is not counted
    assert "| safety2 @ x | 1 |" in res.stdout and res.stdout.count(" @ ") == 1


def test_report_json_and_plots_over_every_bad_record(tmp_path):
    gt = {"seq": 1, "source": "kitti/x", "objects": [
        {"label": "person", "kitti_type": "Pedestrian", "box": [0, 0, 10, 20], "ignore": False}]}
    path = record(tmp_path / "rec", [(schemas.GROUND_TRUTH, gt), (schemas.INFERENCE, inference(1))]
                  + [(topic, payload) for topic, payload, _ in BAD_RECORDS.values()])
    res = report(path, "--json", "--plots", tmp_path / "plots")
    no_traceback(res)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["files"][0]["skipped"] == len(BAD_RECORDS)
    assert out["files"][0]["skipped_first"].startswith(schemas.INFERENCE + ": ")
    assert [(r["policy"], r["source"], r["N"]) for r in out["runs"]] == [("safety2", "kitti/x", 1)]
    assert out["runs"][0]["vru"]["tp"] == 1  # the good ground truth matched the good detection
    assert len(list((tmp_path / "plots").glob("*.png"))) == 4


def test_report_skips_records_that_are_not_json(tmp_path):
    good = json.dumps(inference(1)).encode()
    path = raw_record(tmp_path / "crafted.mcap", [(schemas.INFERENCE, good), (schemas.INFERENCE, b"\xff\xfe{"),
                                                  (schemas.INFERENCE, b"[1, 2]"), (schemas.GROUND_TRUTH, b"{")])
    res = report(path)
    no_traceback(res)
    assert res.returncode == 0, res.stderr
    assert f"skipped 3 bad record(s) in {path}" in res.stderr
    assert "not JSON" in res.stderr
    assert "| safety2 @ x | 1 |" in res.stdout  # the good record still makes a run
    assert "## Skipped records" in res.stdout


def test_bad_records_do_not_change_the_figures(tmp_path):
    good = [(schemas.INFERENCE, inference(i)) for i in range(1, 4)]
    clean = record(tmp_path / "clean", good)
    dirty = record(tmp_path / "dirty", good[:2] + [(schemas.INFERENCE, inference(9, tier="XYZ")),
                                                   (schemas.INFERENCE, inference(9, latency_ms={"pre": NAN}))]
                   + good[2:])
    a, b = (json.loads(report(p, "--json").stdout)["runs"] for p in (clean, dirty))
    assert a == b


@pytest.mark.parametrize("content", [os.urandom(4096), b"", b"\x89MCAP0\r\n", b"not an mcap at all\n"],
                         ids=["random", "empty", "magic-only", "text"])
def test_report_refuses_a_file_that_is_not_a_rams_recording(tmp_path, content):
    path = tmp_path / "x.mcap"
    path.write_bytes(content)
    res = report(path)
    no_traceback(res)
    assert res.returncode == EX_DATAERR
    assert f"{path}: not a RAMS recording" in res.stderr
    assert res.stdout == ""


def test_report_refuses_an_mcap_of_another_profile(tmp_path):
    path = raw_record(tmp_path / "ros.mcap", [], profile="ros2")
    res = report(path)
    no_traceback(res)
    assert res.returncode == EX_DATAERR
    assert f"{path}: not a RAMS recording (MCAP profile 'ros2'" in res.stderr


def test_report_missing_or_unreadable_input_is_noinput(tmp_path):
    res = report(tmp_path / "none.mcap")
    assert res.returncode == EX_NOINPUT and "no such file or directory" in res.stderr
    good = record(tmp_path, [(schemas.INFERENCE, inference(1))])
    if os.geteuid() != 0:
        good.chmod(0)
        res = report(good)
        no_traceback(res)
        assert res.returncode == EX_NOINPUT and f"{good}: cannot read" in res.stderr
