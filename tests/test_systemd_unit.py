"""The real unit under a private ``systemd --user`` manager (../shared/tools/systemd-sandbox)."""

import json
import os
import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from mcap.reader import make_reader

from assets import asset, dev_overrides

REPO = Path(__file__).resolve().parent.parent
UNIT = REPO / "systemd" / "rams.service"
RAMS_BIN = Path(sys.executable).with_name("rams")
# System-manager-only directives a user manager refuses (see the sandbox's notes).
SYSTEM_ONLY = (
    "DynamicUser=",
    "SupplementaryGroups=",
    "PrivateUsers=",
    "StateDirectory=",
    "RuntimeDirectory=",
    "DevicePolicy=",
    "DeviceAllow=",
    "PrivateNetwork=",
    "ProtectClock=",
    "ProtectKernel",
    "ProtectControlGroups=",
    "ProtectHostname=",
    "RestrictNamespaces=",
    "CapabilityBoundingSet=",
    "AmbientCapabilities=",
    "SystemCall",
    "MemoryDenyWriteExecute=",
    "ProtectProc=",
    "ProcSubset=",
    "LockPersonality=",
    "RestrictRealtime=",
    "RestrictSUIDSGID=",
    "RemoveIPC=",
    "PrivateTmp=",
    "ProtectSystem=",
    "ProtectHome=",
    "NoNewPrivileges=",
    "RestrictAddressFamilies=",
)


def dev_unit(tmp_path: Path, watchdog_s: int = 30) -> Path:
    """The shipped unit with ExecStart pointed at this checkout and the dev assets."""
    text = UNIT.read_text()
    sets = " ".join(f"--set '{o}'" for o in dev_overrides(tmp_path))
    clip = asset("media", "vtest.avi")
    exec_start = (
        f"ExecStart={RAMS_BIN} run --config /dev/null --source file:{clip} {sets} "
        f"--set source.loop=true --set daemon.status_interval_s=0.5"
    )
    text = re.sub(r"^ExecStart=.*$", exec_start.replace("\\", "\\\\"), text, flags=re.M)
    text = re.sub(r"^WatchdogSec=.*$", f"WatchdogSec={watchdog_s}s", text, flags=re.M)
    text = text.replace("RestartSec=5s", "RestartSec=1s")
    text = "\n".join(line for line in text.splitlines() if not line.startswith(SYSTEM_ONLY))
    out = tmp_path / "rams.service"
    out.write_text(text + "\n")
    return out


def test_shipped_unit_verifies_and_scores_ok(tmp_path):
    if not shutil.which("systemd-analyze"):
        pytest.skip("systemd-analyze not installed")
    # The unit names the installed binary (/opt/rams/venv/bin/rams); verify the same
    # unit with ExecStart pointed at this checkout's binary.
    text = UNIT.read_text().replace("/opt/rams/venv/bin/rams", str(RAMS_BIN))
    unit = tmp_path / "rams.service"
    unit.write_text(text)
    res = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    res = subprocess.run(["systemd-analyze", "security", "--offline=true", str(unit)], capture_output=True, text=True)
    score = float(re.search(r"Overall exposure level for rams.service: ([0-9.]+)", res.stdout).group(1))
    assert score < 3.0


SCRIPT = textwrap.dedent("""
    set -u
    u=rams.service
    show() {{ systemctl --user show $u -p "$1" --value; }}
    systemctl --user start --no-block $u
    states=""
    for i in $(seq 600); do
        s=$(show ActiveState); states="$states $s"
        [ "$s" = active ] && break
        sleep 0.1
    done
    echo "STATES:$states"
    echo "STATUS_FILE_AT_ACTIVE:$(test -f {run}/status.json && echo yes || echo no)"
    sleep 3
    echo "STATUSTEXT:$(show StatusText)"
    systemctl --user stop $u
    echo "AFTER_STOP:$(show ActiveState) result=$(show Result)"
    ls {rec}
""")

WATCHDOG_SCRIPT = textwrap.dedent("""
    set -u
    u=rams.service
    show() { systemctl --user show $u -p "$1" --value; }
    systemctl --user start $u
    pid=$(show MainPID)
    echo "PID1:$pid"
    kill -STOP $pid
    for i in $(seq 300); do
        n=$(show NRestarts)
        [ "$n" -ge 1 ] && [ "$(show ActiveState)" = active ] && break
        sleep 0.1
    done
    echo "NRESTARTS:$(show NRestarts)"
    echo "PID2:$(show MainPID)"
    systemctl --user stop $u
""")


def sandbox(unit: Path, script: str, tmp_path: Path):
    tool = asset("tools", "systemd-sandbox")
    if os.geteuid() != 0:
        pytest.skip("systemd-sandbox needs root (mount namespace)")
    log = tmp_path / "manager.log"
    res = subprocess.run(
        [str(tool), "--unit", str(unit), "--", "bash", "-c", script],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "SANDBOX_LOG": str(log)},
    )
    return res, log


@pytest.mark.slow
def test_unit_active_only_after_ready_and_stop_leaves_clean_recording(tmp_path):
    unit = dev_unit(tmp_path)
    res, log = sandbox(unit, SCRIPT.format(run=tmp_path / "run", rec=tmp_path / "rec"), tmp_path)
    out = res.stdout
    assert res.returncode == 0, out + res.stderr
    states = out.split("STATES:")[1].splitlines()[0].split()
    assert states[-1] == "active", out + (log.read_text() if log.exists() else "")
    assert "activating" in states  # calibration + model loading happen before READY=1
    assert "tier=" in out.split("STATUSTEXT:")[1].splitlines()[0]
    assert "AFTER_STOP:inactive result=success" in out
    rec = tmp_path / "rec"
    assert not list(rec.glob("*.active"))
    (final,) = rec.glob("rams-*.mcap")
    with open(final, "rb") as fh:
        kinds = [json.loads(m.data)["kind"] for _, c, m in make_reader(fh).iter_messages() if c.topic == "/rams/events"]
    assert kinds[0] == "start" and kinds[-1] == "stop"


@pytest.mark.slow
def test_watchdog_restarts_a_silent_daemon(tmp_path):
    unit = dev_unit(tmp_path, watchdog_s=3)
    res, log = sandbox(unit, WATCHDOG_SCRIPT.replace("{{", "{").replace("}}", "}"), tmp_path)
    out = res.stdout
    assert res.returncode == 0, out + res.stderr
    pid1 = out.split("PID1:")[1].split()[0]
    pid2 = out.split("PID2:")[1].split()[0]
    assert int(out.split("NRESTARTS:")[1].split()[0]) >= 1, out + (log.read_text() if log.exists() else "")
    assert pid1 != pid2  # a SIGSTOPped daemon sends no WATCHDOG=1: only the watchdog restarts it


def test_unit_orders_what_it_wants_and_nothing_it_cannot_use():
    """Wants= without After= orders nothing; network.target means nothing with PrivateNetwork=yes."""
    directives = [line.split("=", 1) for line in UNIT.read_text().splitlines() if "=" in line and line[0] != "#"]
    values = {}
    for key, value in directives:
        values.setdefault(key.strip(), []).extend(value.split())
    assert set(values["Wants"]) <= set(values["After"])
    assert "PrivateNetwork" in values and values["PrivateNetwork"] == ["yes"]
    assert not {"network.target", "network-online.target"} & set(values.get("After", []) + values.get("Wants", []))
    assert "LogsDirectory" not in values  # logs go to the journal; an empty /var/log/rams misleads
