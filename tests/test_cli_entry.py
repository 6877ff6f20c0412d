"""The installed ``rams`` command carries the offline tools: an appliance has no checkout."""

import json
import subprocess
import sys
from pathlib import Path

from assets import REPO, asset, dev_sets

from rams_daemon import __version__

RAMS = Path(sys.executable).parent / "rams"  # the console script pip installed, not tools/


def rams(*args):
    return subprocess.run([str(RAMS), *map(str, args)], capture_output=True, text=True)


def test_version_flag():
    res = rams("--version")
    assert res.returncode == 0 and res.stdout.strip() == f"rams {__version__}"


def test_installed_replay_then_report(tmp_path):
    kitti = asset("data", "kitti_object", "training")
    args = [
        "replay",
        kitti,
        "--out",
        tmp_path / "o",
        "--policy",
        "safety2",
        "--max-frames",
        "3",
        "--pressure",
        "profile:light",
        *dev_sets(tmp_path),
    ]
    res = rams(*args)
    assert res.returncode == 0, res.stderr
    assert "replayed:  3 frames" in res.stdout
    rep = rams("report", tmp_path / "o", "--json")
    assert rep.returncode == 0, rep.stderr
    (run,) = json.loads(rep.stdout)["runs"]
    assert run["N"] == 3 and run["policy"] == "safety2"


def test_installed_replay_trace_and_errors(tmp_path):
    trace = tmp_path / "t.jsonl"
    trace.write_text('{"t": 0.0, "pressure": 0.9}\n{"t": 0.1, "pressure": null}\n')
    res = rams("replay", "trace", trace, "--policy", "threshold", "--r-idle", "0.05")
    assert res.returncode == 0, res.stderr
    tiers = [json.loads(line)["tier"] for line in res.stdout.splitlines()]
    assert tiers == ["SMALL", "MEDIUM"]  # starts SMALL; a stall is MEDIUM
    missing = rams("report", tmp_path / "none.mcap")
    assert missing.returncode == 66 and "no such file or directory" in missing.stderr
    assert rams("replay", "--help").stdout.startswith("usage: rams replay")


def closed_stdout(cmd):
    """Run ``cmd`` with a stdout whose reader has gone before it writes (``| head`` after its
    first line, ``| true``): the return code and stderr."""
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)
    proc.stdout.close()  # the reader goes away before the first write
    err = proc.stderr.read()
    return proc.wait(timeout=300), err


def test_a_closed_stdout_ends_every_printing_command_quietly(tmp_path):
    from assets import RAMS as MODULE

    from rams_daemon.config import RecordingConfig
    from rams_daemon.recording import Recorder, messages

    rec = Recorder(RecordingConfig(dir=str(tmp_path / "rec"), budget_bytes=0, min_free_bytes=0), header=dict).open()
    for seq in range(1, 4):
        rec.write(messages.EVENTS, {"kind": "start", "t": float(seq), "detail": {}})
    rec.close()
    trace = tmp_path / "t.jsonl"
    trace.write_text("".join(f'{{"t": {i / 10}, "pressure": 0.5}}\n' for i in range(2000)))
    commands = {
        "info": [*MODULE, "info", tmp_path / "rec"],
        "version": [*MODULE, "version"],
        "help": [*MODULE, "--help"],
        "replay trace": [*MODULE, "replay", "trace", trace, "--policy", "threshold", "--r-idle", "0.05"],
        "tools/replay.py": [
            sys.executable,
            REPO / "tools" / "replay.py",
            "trace",
            trace,
            "--policy",
            "safety2",
            "--r-idle",
            "0.05",
        ],
        "report": [sys.executable, REPO / "tools" / "swas_report.py", tmp_path / "rec"],
    }
    for name, cmd in commands.items():
        code, err = closed_stdout([str(c) for c in cmd])
        assert code == 141, (name, code, err)  # 128 + SIGPIPE, as a shell reports cat; before: 70 or 1
        assert "Traceback" not in err and "Exception ignored" not in err and "BrokenPipe" not in err, (name, err)


def test_numbers_that_cannot_work_are_usage_errors_in_every_command(tmp_path):
    from assets import RAMS as MODULE

    cases = {
        "loadgen --duration -5": ["loadgen", "--level", "0.1", "--duration", "-5"],  # before: ran 0 s, exit 0
        "loadgen --duration nan": ["loadgen", "--level", "0.1", "--duration", "nan"],
        "quantize --frames 0": [
            "models",
            "quantize",
            "m.onnx",
            "--calib",
            tmp_path,
            "--out",
            "o.onnx",
            "--frames",
            "0",
        ],
        "cache --max-frames 0": ["cache", tmp_path, "--out", tmp_path / "c.mcap", "--max-frames", "0"],
        "sweep --beta nan": ["sweep", tmp_path / "c.mcap", "--pressure", "const:0.5", "--beta", "nan"],
        "report --beta -1": ["report", tmp_path, "--beta", "-1"],
    }
    for name, args in cases.items():
        res = subprocess.run([*MODULE, *map(str, args)], capture_output=True, text=True, cwd=REPO, timeout=120)
        assert res.returncode == 64, (name, res.returncode, res.stderr)
        (line,) = res.stderr.strip().splitlines()
        assert ": error: argument --" in line and "(see rams " in line, (name, line)
