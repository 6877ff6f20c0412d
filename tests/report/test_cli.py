"""`rams report` end to end on a recording written by the real Recorder: SWAS worked out by hand."""

import json

import numpy as np
import pytest

from rams_daemon import make_policy
from rams_daemon.config import Config, RecordingConfig
from rams_daemon.models import InferenceResult, Latency
from rams_daemon.pipeline import FrameClock, PipelineFrame, RecorderSink, build_controller, run_frames
from rams_daemon.pressure import PressureSample
from rams_daemon.recording import Recorder, messages
from rams_daemon.report.cli import main
from rams_daemon.yolo import Detection

ACCURACY = {"nano": 0.2, "small": 0.3, "medium": 0.5}
R = [0.9, 0.9, 0.1, 0.1]  # threshold 0.3 / 0.5, W = 1: NANO, NANO, MEDIUM, MEDIUM
PERSON_ON = {1, 4}  # frames whose detections hold a near person (a VRU, v_i = 1)


class ScriptedPressure:
    def __init__(self, clock):
        self.clock = clock

    def latest(self):
        i = round(self.clock() * 10)  # frame i at t = i / 10
        return PressureSample(i, self.clock(), R[i - 1], R[i - 1], 0.0, None, None, ("cpu",), "test")


def record(tmp_path):
    def infer(tier, image):
        seq = int(image[0, 0, 0])
        dets = [Detection("person", 0, 0.9, (10.0, 10.0, 40.0, 90.0))] if seq in PERSON_ON else []
        return InferenceResult(tier, dets, Latency(1.0, 2.0, 0.5), (64, 48))

    config = {"models": {k: {"accuracy": a} for k, a in ACCURACY.items()}}
    clock = FrameClock()
    policy = make_policy("threshold", 0.3, 0.5, hysteresis=1)
    ctl = build_controller(Config(), None, infer, ScriptedPressure(clock), clock, policy=policy, guards=(None, None))
    frames = [
        PipelineFrame(np.full((48, 64, 3), i, np.uint8), i / 10, i, 10**18 + i * 10**8, source="test")
        for i in range(1, 5)
    ]
    with Recorder(RecordingConfig(dir=str(tmp_path)), header=lambda: {messages.CONFIG: {"config": config}}) as rec:
        run_frames(clock.follow(frames), ctl, [RecorderSink(rec)])
    (path,) = tmp_path.glob("*.mcap")
    return path


def test_report_cli_default_beta_is_2_with_swas_by_hand(tmp_path, capsys):
    path = record(tmp_path)
    assert main([str(path), "--json"]) == 0
    (run,) = json.loads(capsys.readouterr().out)["runs"]
    assert run["N"] == 4 and run["tier_share"] == {"NANO": 0.5, "SMALL": 0.0, "MEDIUM": 0.5}
    # eq. (SWAS): sum a_i (1 + beta v_i) / (N (1 + beta)), v = 1, 0, 0, 1 over NANO, NANO, MEDIUM, MEDIUM
    assert run["swas"] == pytest.approx((0.2 * 3 + 0.2 + 0.5 + 0.5 * 3) / (4 * 3))  # 0.2333; beta 3: 0.21875
    assert run["beta"] == 2.0
    assert run["swas_normalised"] == pytest.approx((0.2 * 3 + 0.2 + 0.5 + 0.5 * 3) / 8)
    assert main([str(path), "--json", "--beta", "3"]) == 0
    (run3,) = json.loads(capsys.readouterr().out)["runs"]
    assert run3["swas"] == pytest.approx((0.2 * 4 + 0.2 + 0.5 + 0.5 * 4) / (4 * 4))


def test_rams_report_loads_no_heavy_module(tmp_path):
    """A report's start-up is most of a small report's time: numpy (only for a frame of 64 box
    pairs or more), structlog, OpenCV and ONNX Runtime stay unloaded."""
    import subprocess
    import sys

    path = record(tmp_path)
    code = (
        "import runpy, sys; sys.argv = ['rams', 'report', '--json', sys.argv[1]]\n"
        "try:\n    runpy.run_module('rams_daemon', run_name='__main__')\n"
        "except SystemExit as exc:\n    assert exc.code == 0, exc.code\n"
        "print(sorted(m for m in ('numpy', 'structlog', 'cv2', 'onnxruntime') if m in sys.modules), file=sys.stderr)"
    )
    res = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["runs"][0]["N"] == 4
    assert res.stderr.strip().splitlines()[-1] == "[]"
