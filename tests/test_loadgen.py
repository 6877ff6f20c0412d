import os
import subprocess

import pytest

from assets import RAMS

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


def _free_cpu():
    """The share of a core each worker can get now (about 1.0 on an idle machine)."""
    with LoadGenerator(1.0) as probe:  # as many always-busy workers as a generator starts
        probe.cpu_share(0.3)
        return probe.cpu_share(1.0)


def _levels_that_fit(high):
    """``high`` scaled to what the machine can give now, so a busy machine tests it too.

    On a saturated machine (load 13 on 2 cores) a worker that wants 0.6 of a core gets
    0.25: no measurement could show 0.6 there. Below 0.2 free there is nothing to test.
    """
    free = _free_cpu()
    if free < 0.2:
        pytest.skip(
            f"the machine is saturated: a busy worker gets {free:.2f} of a core (load average {os.getloadavg()[0]:.1f})"
        )
    return min(high, 0.6 * free)


@pytest.mark.slow
def test_achieved_cpu_follows_the_level_not_the_machines_load():
    """The workers' own CPU time: another program's load (here a second generator) is not counted."""
    high = _levels_that_fit(0.6)
    low, other = high / 4, high / 2
    with LoadGenerator(other), LoadGenerator(high) as gen:
        gen.cpu_share(0.5)
        got_high = gen.cpu_share(2.0)
        gen.set_level(low)
        gen.cpu_share(0.5)
        got_low = gen.cpu_share(2.0)
    tol = 0.25 * high  # system CPU would read about high + other and low + other: outside it
    assert got_high == pytest.approx(high, abs=tol) and got_low == pytest.approx(low, abs=tol), (
        high,
        got_high,
        low,
        got_low,
    )
    assert gen._procs == []


@pytest.mark.slow
def test_schedule_and_cli():
    level = _levels_that_fit(0.5)
    reports = run_schedule([(0.0, 0.0), (2.0, level)], 4.0, settle_s=0.5)
    assert [r.requested for r in reports] == [0.0, level]
    assert reports[0].achieved < 0.05 and reports[1].achieved == pytest.approx(level, abs=0.25 * level)
    res = subprocess.run(
        [*RAMS, "loadgen", "--level", "light", "--duration", "2"],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0 and "largest deviation" in res.stdout
    bad = subprocess.run([*RAMS, "loadgen", "--level", "2"], capture_output=True, text=True)
    assert bad.returncode == 64 and "within [0, 1]" in bad.stderr  # EX_USAGE


@pytest.mark.slow
def test_workers_leave_when_the_loadgen_is_killed():
    """SIGTERM/SIGKILL skip the clean-up that sets the stop event; the workers must not spin on."""
    import signal
    import time

    import psutil

    proc = subprocess.Popen(
        [*RAMS, "loadgen", "--level", "0.2", "--duration", "120"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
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
