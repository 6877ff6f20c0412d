import subprocess
import sys

import pytest

from rams_daemon.loadgen import LoadGenerator, LoadSpecError, parse_level, parse_steps, run_schedule


def test_levels_and_steps():
    assert parse_level("heavy") == 0.75 and parse_level("0.3") == 0.3
    assert parse_steps("0:0,5:0.8,15:idle") == [(0.0, 0.0), (5.0, 0.8), (15.0, 0.0)]
    for bad in ("2", "-0.1", "loud"):
        with pytest.raises(LoadSpecError):
            parse_level(bad)
    for bad in ("0:0,0:1", "5:0,1:0", "x"):
        with pytest.raises(LoadSpecError):
            parse_steps(bad)


@pytest.mark.slow
def test_achieved_cpu_follows_the_level():
    with LoadGenerator(0.6) as gen:  # the workers' own CPU time: true on a busy machine too
        gen.cpu_share(0.5)
        high = gen.cpu_share(2.0)
        gen.set_level(0.1)
        gen.cpu_share(0.5)
        low = gen.cpu_share(2.0)
    assert high == pytest.approx(0.6, abs=0.15) and low == pytest.approx(0.1, abs=0.15)
    assert gen._procs == []


@pytest.mark.slow
def test_schedule_and_cli():
    reports = run_schedule([(0.0, 0.0), (2.0, 0.5)], 4.0, settle_s=0.5)
    assert [r.requested for r in reports] == [0.0, 0.5]
    assert reports[1].achieved > reports[0].achieved + 0.25
    res = subprocess.run([sys.executable, "-m", "rams_daemon", "loadgen", "--level", "light", "--duration", "2"],
                         capture_output=True, text=True)
    assert res.returncode == 0 and "largest deviation" in res.stdout
    bad = subprocess.run([sys.executable, "-m", "rams_daemon", "loadgen", "--level", "2"], capture_output=True, text=True)
    assert bad.returncode == 64 and "within [0, 1]" in bad.stderr  # EX_USAGE


@pytest.mark.slow
def test_workers_leave_when_the_loadgen_is_killed():
    """SIGTERM/SIGKILL skip the clean-up that sets the stop event; the workers must not spin on."""
    import signal
    import time

    import psutil

    proc = subprocess.Popen([sys.executable, "-m", "rams_daemon", "loadgen", "--level", "0.2", "--duration", "120"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    parent = psutil.Process(proc.pid)
    end = time.monotonic() + 60
    workers = []
    while time.monotonic() < end and len(workers) < psutil.cpu_count():
        workers = [c for c in parent.children() if "spawn_main" in " ".join(c.cmdline())]
        time.sleep(0.2)
    assert workers, "loadgen started no workers"
    proc.send_signal(signal.SIGTERM)
    proc.wait(timeout=30)
    gone, alive = psutil.wait_procs(workers, timeout=10)
    for p in alive:  # do not leave them behind if the fix regresses
        p.kill()
    assert not alive
