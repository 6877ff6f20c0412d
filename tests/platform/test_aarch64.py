"""The real RAMS code on aarch64 under qemu-user, compared with the same steps on x86.

Deselected from the default run (marker ``aarch64``); CI runs
``pytest -m aarch64 tests/platform`` after the main suite. The arm64 Debian 12
root and the aarch64 wheels come from tools/emulate-aarch64.sh (cached). Where
the tools are missing the tests skip, except under CI=true where that fails;
a failed build (registries unreachable) always fails.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader
from packaging.requirements import Requirement

from assets import dev_sets

from rams_daemon.boxes import iou
from rams_daemon.recording import messages

pytestmark = pytest.mark.aarch64

REPO = Path(__file__).resolve().parents[2]
EMULATE = REPO / "tools" / "emulate-aarch64.sh"
PROBE = REPO / "tests" / "platform" / "probe.py"
IOU_MIN, CONF_TOL = 0.99, 0.01
EX_TOOLS_MISSING = 3  # tools/emulate-aarch64.sh: no qemu/mmdebstrap and not root


def emulate(*args: str, timeout: float = 900) -> subprocess.CompletedProcess:
    return subprocess.run([str(EMULATE), *args], capture_output=True, text=True, timeout=timeout, cwd=REPO)


def check(res: subprocess.CompletedProcess, what: str) -> str:
    assert res.returncode == 0, f"{what}: exit {res.returncode}\n{res.stdout}\n{res.stderr}"
    return res.stdout


@pytest.fixture(scope="module")
def arm_env() -> dict:
    """Build (or find cached) the root and site; its paths."""
    res = emulate("env")
    if res.returncode == EX_TOOLS_MISSING and os.environ.get("CI") != "true":
        pytest.skip(res.stderr.strip())
    out = check(res, "tools/emulate-aarch64.sh env")
    return dict(line.split("=", 1) for line in out.splitlines() if "=" in line)


@pytest.fixture(scope="module")
def probes(arm_env, tmp_path_factory) -> dict:
    """tests/platform/probe.py on x86 (this interpreter) and on aarch64 under qemu."""
    out = {}
    for arch, cmd in (("x86", [sys.executable, str(PROBE)]), ("arm", [str(EMULATE), "python", str(PROBE)])):
        d = tmp_path_factory.mktemp(arch)
        check(
            subprocess.run([*cmd, str(d)], capture_output=True, text=True, timeout=1200, cwd=REPO), f"probe on {arch}"
        )
        out[arch] = (d, json.loads((d / "probe.json").read_text()))
    return out


def compare(x86: list[dict], arm: list[dict]) -> tuple[float, float]:
    """Same labels, one to one, IoU >= IOU_MIN and |dconf| <= CONF_TOL; (min IoU, max |dconf|)."""
    assert sorted(d["label"] for d in arm) == sorted(d["label"] for d in x86)
    worst_iou, worst_conf = 1.0, 0.0
    left = list(arm)
    for d in x86:
        best = max((a for a in left if a["label"] == d["label"]), key=lambda a: iou(a["box"], d["box"]))
        left.remove(best)
        worst_iou = min(worst_iou, iou(best["box"], d["box"]))
        worst_conf = max(worst_conf, abs(best["conf"] - d["conf"]))
    assert worst_iou >= IOU_MIN and worst_conf <= CONF_TOL, (worst_iou, worst_conf, x86, arm)
    return worst_iou, worst_conf


def inference_messages(path: Path) -> list[dict]:
    """/rams/inference payloads of a finished MCAP, read through its summary index."""
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        assert reader.get_summary() is not None, f"{path}: no summary section"
        return [json.loads(m.data) for _, _, m in reader.iter_messages(topics=[messages.INFERENCE])]


def declared(name: str, text: str) -> Requirement:
    """The requirement on ``name`` in a pyproject dependency list or a requirements file."""
    reqs = [Requirement(line) for line in text.splitlines() if line and not line.startswith("#")]
    return next(r for r in reqs if r.name == name)


def pyproject_dependencies() -> str:
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    return "\n".join(project["dependencies"] + project["optional-dependencies"]["cpu"])


def report(capsys, title: str, rows: dict) -> None:
    with capsys.disabled():
        print(f"\n{title}")
        for name, (n, worst_iou, worst_conf) in rows.items():
            print(
                f"  {name:<12} {n:3d} detections  max IoU deviation {1 - worst_iou:.2e}  max |dconf| {worst_conf:.2e}"
            )


def test_unreachable_registry_fails_loudly(tmp_path):
    """A cold cache with no Debian mirror is an error, in the script and in the CI step."""
    env = {
        **os.environ,
        "CI": "true",
        "RAMS_AARCH64_CACHE": str(tmp_path / "cache"),
        "RAMS_DEBIAN_MIRROR": "http://127.0.0.1:9/debian",
        "PIP_INDEX_URL": "http://127.0.0.1:9/simple",
    }
    res = subprocess.run([str(EMULATE), "env"], capture_output=True, text=True, env=env, timeout=300)
    assert res.returncode not in (0, EX_TOOLS_MISSING) and "mmdebstrap failed" in res.stderr, res.stderr
    assert list((tmp_path / "cache").iterdir()) == []  # the failed build left nothing to reuse
    ci = subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "-m",
            "aarch64",
            "-p",
            "no:cacheprovider",
            f"{__file__}::test_cli_runs_and_pi_overlay_loads",
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
        cwd=REPO,
    )
    assert ci.returncode == 1 and "1 error" in ci.stdout and "skipped" not in ci.stdout, ci.stdout


def test_cli_runs_and_pi_overlay_loads(arm_env, tmp_path):
    out = check(emulate("rams", "version"), "rams version")
    assert out.startswith("rams ")
    sets = dev_sets(tmp_path)
    out = check(emulate("rams", "check-config", "raspi/rams.toml", *sets, "--no-models"), "rams check-config")
    assert out.strip() == "raspi/rams.toml with --set overrides: OK"
    bad = emulate("rams", "check-config", "raspi/rams.toml", "--set", "inference.intra_op_threads=-1")
    assert bad.returncode == 78 and "intra_op_threads" in bad.stderr, bad.stderr


def test_nano_detections_equal_x86(probes, capsys):
    (_, x86), (_, arm) = probes["x86"], probes["arm"]
    assert (x86["machine"], arm["machine"]) == ("x86_64", "aarch64")
    assert arm["providers"] == ["CPUExecutionProvider"]
    pinned = declared("onnxruntime", (REPO / "tools" / "aarch64-requirements.txt").read_text())
    assert arm["onnxruntime"] in pinned.specifier  # the emulation pin is what ran ...
    assert arm["onnxruntime"] in declared("onnxruntime", pyproject_dependencies()).specifier  # ... and allowed
    assert set(arm["detections"]) == {"bus.jpg", "000015.png", "000049.png"}
    rows = {}
    for name, dets in x86["detections"].items():
        assert dets, f"{name}: no detections on x86, nothing to compare"
        rows[name] = (len(dets), *compare(dets, arm["detections"][name]))
    assert sorted(d["label"] for d in arm["detections"]["bus.jpg"])[:2] == ["bus", "person"]
    report(capsys, f"ModelLibrary NANO, x86 onnxruntime {x86['onnxruntime']} vs aarch64 {arm['onnxruntime']}:", rows)


def test_replay_mcap_equals_x86(probes, capsys):
    (xd, x86), (ad, arm) = probes["x86"], probes["arm"]
    assert arm["replay"] == {**x86["replay"], "outputs": [str(ad / "replay.mcap")]}
    assert arm["replay"]["tiers"] == {"NANO": 5}
    xs, ars = inference_messages(xd / "replay.mcap"), inference_messages(ad / "replay.mcap")
    assert [m["seq"] for m in ars] == [m["seq"] for m in xs] == [1, 2, 3, 4, 5]
    rows = {}
    for xm, am in zip(xs, ars):
        assert (am["tier"], am["policy"]) == (xm["tier"], xm["policy"])
        assert Path(am["source"]).relative_to(ad) == Path(xm["source"]).relative_to(xd)
        rows[f"frame {xm['seq']}"] = (len(xm["detections"]), *compare(xm["detections"], am["detections"]))
    assert sum(n for n, _, _ in rows.values()) > 0
    report(capsys, "replay /rams/inference, x86 vs aarch64:", rows)


def test_recover_truncated_recording(probes, tmp_path):
    """Cut the aarch64 recording inside its last chunk, as a power loss would, and recover it."""
    src = probes["arm"][0] / "replay.mcap"
    with open(src, "rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    # The recorder closes a chunk every flush_interval_s of wall time; emulated frames take seconds.
    assert len(chunks) >= 2, f"{src}: {len(chunks)} chunk(s), nothing to cut between"
    last = max(chunks, key=lambda c: c.chunk_start_offset)
    active = tmp_path / "rams-cut.mcap.active"
    active.write_bytes(src.read_bytes()[: last.chunk_start_offset + last.chunk_length // 2])
    out = check(emulate("rams", "recover", str(active)), "rams recover")
    assert "damaged region(s) skipped" in out and not active.exists(), out
    recovered, original = inference_messages(tmp_path / "rams-cut.mcap"), inference_messages(src)
    assert 0 < len(recovered) <= len(original)
    assert recovered == original[: len(recovered)]
    with open(tmp_path / "rams-cut.mcap", "rb") as a, open(src, "rb") as b:  # the cut chunk is gone
        kept, whole = (sum(1 for _ in make_reader(f).iter_messages()) for f in (a, b))
    assert 0 < kept < whole


def test_pi_sensor_readers(arm_env):
    """tests/test_sensors.py (fake Pi 5 sysfs and vcgencmd) run by the aarch64 interpreter."""
    out = check(
        emulate("python", "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests/test_sensors.py"),
        "pytest tests/test_sensors.py under qemu",
    )
    assert " passed" in out and "failed" not in out and "skipped" not in out, out
