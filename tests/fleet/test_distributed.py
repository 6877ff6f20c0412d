"""Fleet reports and sweeps on a real dask.distributed LocalCluster equal the in-process result."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from assets import (
    REPO,
    asset,
    dev_overrides,
)
from fleet_data import same, write_fleet

from rams_daemon.fleet.cache import build_cache, load_cache
from rams_daemon.fleet.distributed import build_report_on, fleet_report, fleet_rows, host_of
from rams_daemon.fleet.sweep import parse_grid, points, row, run_sweep
from rams_daemon.replay import open_input
from rams_daemon.report import build_report, read_runs

HOSTS, DAYS, FILES_PER_DAY, FRAMES = 4, 2, 3, 40  # 24 files


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    return write_fleet(
        tmp_path_factory.mktemp("fleet"), hosts=HOSTS, days=DAYS, files_per_day=FILES_PER_DAY, frames_per_file=FRAMES
    )


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as c:
        yield c.scheduler_address


def test_in_process_fleet_report_equals_one_pass_and_groups_by_device_and_day(fleet):
    one, files = read_runs(fleet)
    rep = fleet_report(fleet)
    assert [f.path for f in rep.files] == [f.path for f in files] and len(files) == 24
    assert {k: r.summary() for k, r in rep.runs.items()}.keys() == one.keys()
    for k, r in rep.runs.items():
        assert same(r.summary(), one[k].summary())
    assert sorted(rep.devices) == [(f"pi5-{h:02d}", d) for h in range(HOSTS) for d in ("2026-05-28", "2026-05-29")]
    per_device = fleet_rows(rep.devices)
    assert [d.host for d in per_device] == [f"pi5-{h:02d}" for h in range(HOSTS)]
    for d in per_device:
        runs = [r for r in one.values() if r.run["host"] == d.host]
        assert d.files == DAYS * FILES_PER_DAY and d.frames == sum(r.n for r in runs) == DAYS * FILES_PER_DAY * FRAMES
        assert d.stalls == sum(r.stalls for r in runs) and d.dropped == sum(r.dropped for r in runs)
        assert d.vru_frames == sum(c for r in runs for (_t, v), c in r.by_vru.items() if v) > 0
        assert sum(d.tiers.values()) == d.frames
        # rotated files: hours are the frames' span in each file (30 fps), gaps between files excluded
        assert d.hours == pytest.approx(DAYS * FILES_PER_DAY * (FRAMES - 1) / 30 / 3600, rel=1e-6)


def test_host_comes_from_the_header_else_the_file_name(tmp_path):
    assert host_of(Path("rams-jetson_7-20260101T000000000Z-0003.mcap"), {}) == "jetson_7"
    assert host_of(Path("rams-jetson_7-20260101T000000000Z-0003.mcap"), {"host": "jetson-7"}) == "jetson-7"
    assert host_of(Path("other.mcap"), {}) == "?"


@pytest.mark.slow
def test_report_on_a_local_cluster_equals_in_process(fleet, cluster):
    s_local, f_local, _ = build_report(fleet)
    s_dask, f_dask, _ = build_report_on(cluster, fleet)
    assert len(s_local) == HOSTS * DAYS
    assert same(s_dask, s_local) and f_dask == f_local
    rep_local, rep_dask = fleet_report(fleet), fleet_report(fleet, scheduler=cluster)
    assert rep_dask.devices == rep_local.devices


@pytest.fixture(scope="module")
def cache_path(tmp_path_factory, library):
    kitti = asset("data", "kitti_object", "training")
    root = tmp_path_factory.mktemp("fleetcache")
    out = root / "cache.mcap"
    build_cache(open_input(kitti), library, out, max_frames=6)
    return out


@pytest.mark.slow
def test_sweep_on_a_local_cluster_equals_in_process(cache_path, cluster, tmp_path):
    from rams_daemon.fleet.distributed import sweep_on_dask

    ov = dev_overrides(tmp_path)
    pts = points(
        ["threshold", "safety2", "fixed-small"],
        parse_grid(["policy.vru_conf=0.25,0.5"]),
        ["const:0.5", "profile:steps:0:0,0.3:0.9"],
    )
    local = [row(r) for r in run_sweep(load_cache(cache_path), pts, overrides=ov)]
    dask_rows = sweep_on_dask(cluster, cache_path, pts, overrides=ov)
    assert len(local) == 12 and same(dask_rows, local)


@pytest.mark.slow
def test_report_cli_with_a_local_cluster(fleet, tmp_path):
    cmd = [sys.executable, str(REPO / "tools" / "swas_report.py"), *map(str, fleet[:8]), "--json"]
    plain = subprocess.run(cmd, capture_output=True, text=True)
    dask = subprocess.run([*cmd, "--scheduler", "local:2"], capture_output=True, text=True)
    assert plain.returncode == 0 and dask.returncode == 0, dask.stderr
    assert json.loads(dask.stdout) == json.loads(plain.stdout)
    md = subprocess.run([*cmd[:-1], "--fleet"], capture_output=True, text=True)
    assert md.returncode == 0 and "| pi5-00 | all | 6 |" in md.stdout and "## Fleet: all devices" in md.stdout


def test_daemon_and_default_paths_never_import_dask(fleet):
    code = (
        "import sys; import rams_daemon.daemon, rams_daemon.cli, rams_daemon.fleet.sweep;"
        "import rams_daemon.fleet.distributed;"
        "from rams_daemon.report import build_report;"
        f"build_report([{str(fleet[0])!r}]);"
        f"rams_daemon.fleet.distributed.fleet_report([{str(fleet[0])!r}]);"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed')];"
        "assert not bad, bad"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO)
    assert res.returncode == 0, res.stderr
    # a named scheduler without Dask installed is a clear error, not a traceback
    res = subprocess.run(
        [
            sys.executable,
            "-c",
            "import sys; sys.modules['dask'] = None;"
            "sys.modules['dask.distributed'] = None;"
            "from rams_daemon.fleet.distributed import dask_client\n"
            "try:\n  dask_client('local:1').__enter__()\n"
            "except Exception as e: print(type(e).__name__, e)",
        ],
        capture_output=True,
        text=True,
        cwd=REPO,
    )
    assert "UnavailableError" in res.stdout and "rams-daemon[fleet]" in res.stdout


def closed_port() -> int:
    """A port on 127.0.0.1 that nothing listens on."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def fleet_command(command, fleet, cache_path, *args):
    """``rams report`` over two recordings or ``rams sweep`` over the cache, with ``args``."""
    from assets import RAMS

    target = [*map(str, fleet[:2])] if command == "report" else [str(cache_path), "--pressure", "const:0.5"]
    return subprocess.run([*RAMS, command, *target, *args], capture_output=True, text=True, timeout=300, cwd=REPO)


@pytest.mark.parametrize("command", ["report", "sweep"])
def test_a_scheduler_that_does_not_answer_is_one_line_and_exit_69(command, fleet, cache_path):
    pytest.importorskip("dask.distributed")
    address = f"tcp://127.0.0.1:{closed_port()}"
    res = fleet_command(command, fleet, cache_path, "--scheduler", address, "--scheduler-timeout", "2")
    assert res.returncode == 69, res.stderr  # EX_UNAVAILABLE; before: two tracebacks after 30 s, exit 1 or 70
    assert res.stderr.strip().splitlines() == [
        f"error: cannot reach the Dask scheduler at {address}: no answer within 2 s (--scheduler-timeout)"
    ]
    assert res.stdout == ""


@pytest.mark.parametrize("command", ["report", "sweep"])
@pytest.mark.parametrize("spec", ["bogus", "local:0", "local:two", "tcp://host"])
def test_a_scheduler_that_is_not_one_is_a_usage_error(command, spec, fleet, cache_path):
    res = fleet_command(command, fleet, cache_path, "--scheduler", spec)
    assert res.returncode == 64, res.stderr  # EX_USAGE; before: a ValueError traceback
    (line,) = res.stderr.strip().splitlines()
    assert line.startswith(f"rams {command}: error: argument --scheduler: expected local:N") and repr(spec) in line


@pytest.mark.parametrize("command", ["report", "sweep"])
def test_more_local_workers_than_two_per_core_need_force(command, fleet, cache_path):
    import os

    cores = len(os.sched_getaffinity(0))
    n = 2 * cores + 1
    res = fleet_command(command, fleet, cache_path, "--scheduler", f"local:{n}")
    assert res.returncode == 64, res.stderr  # before: n worker processes started (local:999: hundreds)
    (line,) = res.stderr.strip().splitlines()
    assert line.startswith(f"error: --scheduler local:{n}: {n} worker processes on {cores} core(s)")
    assert "pass --force" in line and res.stdout == ""
    from rams_daemon.fleet.scheduler import Scheduler, check_workers

    check_workers(Scheduler(f"local:{n}"), force=True)  # --force lets them start
    check_workers(Scheduler(f"local:{2 * cores}"))  # two per core need nothing
