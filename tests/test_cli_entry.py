"""The installed ``rams`` command carries the offline tools: an appliance has no checkout."""

import json
import subprocess
import sys
from pathlib import Path

from assets import asset, dev_sets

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
