import json
import subprocess
import sys

import pytest

from assets import REPO

from rams_daemon import make_policy
from rams_daemon.errors import TraceError
from rams_daemon.replay.trace import parse_trace, run_trace

REPLAY = [sys.executable, str(REPO / "tools" / "replay.py"), "trace"]


def lines(*objs):
    return [json.dumps(o) for o in objs]


def run(policy, *objs, frame_size=(1242, 375)):
    return [s["tier"] for s in run_trace(parse_trace(lines(*objs)), policy, frame_size)]


def test_stall_uses_medium_and_leaves_policy_untouched():
    p = make_policy("threshold", 0.3, 0.5, hysteresis=3)
    out = run(
        p,
        {"t": 0.0, "pressure": 0.9},
        {"t": 0.1, "pressure": 0.9},
        {"t": 0.2, "pressure": None},
        {"t": 0.3, "pressure": None},
        {"t": 0.4, "pressure": 0.9},
    )
    assert out == ["SMALL", "SMALL", "MEDIUM", "MEDIUM", "NANO"]  # counter 2 survived the stalls


def test_stall_does_not_touch_ewma():
    p = make_policy("predictive", 0.3, 0.5)
    run(p, {"t": 0.0, "pressure": 0.6}, {"t": 0.1, "pressure": None}, {"t": 0.2, "pressure": 0.0})
    assert p.forecast == pytest.approx(0.39)


def test_detections_affect_following_steps_and_stall_detections_observed():
    p = make_policy("safety", 0.3, 0.5, hysteresis=1)
    person = {"label": "person", "conf": 0.6, "box": [0, 0, 10, 10]}
    out = run(
        p,
        {"t": 0.0, "pressure": 0.9, "detections": [person]},
        {"t": 0.1, "pressure": 0.9},
        {"t": 0.7, "pressure": None, "detections": [person]},
        {"t": 0.8, "pressure": 0.9},
        {"t": 1.4, "pressure": 0.9},
    )
    # step 1 itself is NANO (its detections come after its inference)
    assert out == ["NANO", "SMALL", "MEDIUM", "SMALL", "NANO"]


def test_malformed_lines_name_the_line():
    good = json.dumps({"t": 0, "pressure": 0.1})
    for bad, msg in [
        ("{nope", "not valid JSON"),
        ('{"pressure": 0.1}', "'t' must be a number"),
        ('{"t": 1, "pressure": "x"}', "'pressure' must be a number or null"),
        ('{"t": 1, "pressure": 0.1, "detections": [{"label": "person"}]}', "lacks 'box'"),
        ('{"t": -1, "pressure": 0.1}', "goes backwards"),
    ]:
        with pytest.raises(TraceError, match=f"trace.jsonl:2: .*{msg}"):
            list(parse_trace([good, bad], "trace.jsonl"))


def test_cli_prints_one_json_object_per_step(tmp_path):
    trace = tmp_path / "trace.jsonl"
    trace.write_text(
        "\n".join(
            lines(
                {"t": 0.00, "pressure": 0.31, "detections": []},
                {
                    "t": 0.10,
                    "pressure": 0.52,
                    "detections": [{"label": "person", "conf": 0.61, "box": [100, 80, 140, 180]}],
                },
                {"t": 0.20, "pressure": None, "detections": []},
                {"t": 0.30, "pressure": 0.52, "detections": []},
            )
        )
        + "\n"
    )
    res = subprocess.run(
        REPLAY + [str(trace), "--policy", "safety2", "--r-idle", "0.05"], capture_output=True, text=True
    )
    assert res.returncode == 0, res.stderr
    steps = [json.loads(x) for x in res.stdout.splitlines()]
    assert [s["tier"] for s in steps] == ["SMALL", "SMALL", "MEDIUM", "SMALL"]
    assert [s["t"] for s in steps] == [0.0, 0.1, 0.2, 0.3]
    # --set reaches the policy: the 4000 px^2 person is "near" only with a low A_theta
    res = subprocess.run(
        REPLAY
        + [
            str(trace),
            "--policy",
            "safety2",
            "--r-idle",
            "0.05",
            "--set",
            "policy.safety2.area_threshold=1000",
            "--frame-size",
            "640x480",
        ],
        capture_output=True,
        text=True,
    )
    assert [json.loads(x)["tier"] for x in res.stdout.splitlines()][-1] == "MEDIUM"


def test_cli_bad_line_exit_code(tmp_path):
    trace = tmp_path / "t.jsonl"
    trace.write_text('{"t": 0, "pressure": 0.1}\n[1,2]\n')
    res = subprocess.run(
        REPLAY + [str(trace), "--policy", "threshold", "--r-idle", "0"], capture_output=True, text=True
    )
    assert res.returncode == 65 and "t.jsonl:2" in res.stderr
