"""Detection cache + sweep: the real controller over cached detections equals a full replay."""

import json
import shutil
import subprocess

import pytest

from assets import (
    RAMS,
    REPO,
    asset,
    dev_overrides,
    dev_sets,
)
from fleet_data import same

from rams_daemon import load_config
from rams_daemon.config import POLICY_NAMES, RecordingConfig
from rams_daemon.errors import ConfigError, OutputError
from rams_daemon.fleet.cache import CacheError, build_cache, load_cache
from rams_daemon.fleet.sweep import (
    SweepPoint,
    pareto,
    parse_grid,
    points,
    row,
    run_point,
    run_sweep,
    to_csv,
    to_json,
    to_markdown,
)
from rams_daemon.pressure import PressureSample
from rams_daemon.recording import Recorder, messages
from rams_daemon.replay import open_input, replay
from rams_daemon.report import build_report

N = 12  # frames 000000-000011: pedestrians in 0, 1, 5, 7, 10, 11
PRESSURES = ("const:0.5", "profile:steps:0:0,0.5:0.9")
TIMING = {"latency_ms", "tier_latency_ms"}  # measured: the cache holds its own measurement
RUN_ONLY = {"label", "run_id", "source", "pressure"}  # how a run is named, not what it did


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    kitti = asset("data", "kitti_object", "training")
    root = tmp_path_factory.mktemp("sweep")
    (root / "kitti" / "image_2").mkdir(parents=True)
    (root / "kitti" / "label_2").mkdir()
    for p in sorted((kitti / "image_2").glob("*.png"))[:N]:
        shutil.copy(p, root / "kitti" / "image_2")
        shutil.copy(kitti / "label_2" / (p.stem + ".txt"), root / "kitti" / "label_2")
    return root


@pytest.fixture(scope="module")
def overrides(workdir):
    return dev_overrides(workdir)


@pytest.fixture(scope="module")
def cache_path(workdir, library):
    out = workdir / "cache.mcap"
    assert build_cache(open_input(workdir / "kitti"), library, out, input_name="kitti") == N
    return out


def full_replay(workdir, overrides, library, policy, pressure, tmp_path):
    out = tmp_path / f"{policy}-{abs(hash(pressure))}.mcap"
    cfg = load_config("/dev/null", overrides)
    replay(
        open_input(workdir / "kitti"), cfg, out=out, policy=policy, pressure=pressure, library=library, progress=False
    )
    summary = build_report([out])[0][0]
    with open(out, "rb") as fh:
        from mcap.reader import make_reader

        tiers = "".join(
            json.loads(m.data)["tier"][0]
            for _s, ch, m in make_reader(fh).iter_messages()
            if ch.topic == messages.INFERENCE
        )
    return summary, tiers


def assert_same_run(cache, res, summary, tiers):
    assert res.tiers == tiers
    mine = res.stats.summary()
    differ = [
        k
        for k in summary
        if k not in TIMING | RUN_ONLY | {"weighted_recall", "weighted_recall_ref"} and not same(summary[k], mine[k])
    ]
    assert differ == [], {k: (summary[k], mine[k]) for k in differ}
    # latency comes from the cache's own measurement of the tiers the controller chose
    chosen = [f.results[_tier(c)].latency_ms.total for f, c in zip(cache.frames, res.tiers)]
    assert mine["latency_ms"]["mean"] == pytest.approx(sum(chosen) / len(chosen), rel=1e-12)


def _tier(letter):
    from rams_daemon.tiers import Tier

    return {"N": Tier.NANO, "S": Tier.SMALL, "M": Tier.MEDIUM}[letter]


def test_cache_holds_every_tier_and_the_ground_truth(cache_path):
    cache = load_cache(cache_path)
    assert len(cache.frames) == N and [t.name for t in cache.tiers] == ["NANO", "SMALL", "MEDIUM"]
    first = cache.frames[0]
    assert first.gt and any(o["label"] == "person" for o in first.gt)
    assert all(len(f.results) == 3 and f.results[t].latency_ms.total > 0 for f in cache.frames for t in f.results)
    # the 640 tier finds frame 000000's pedestrian (tests/test_models.py)
    assert any(d["label"] == "person" for d in first.detections[_tier("M")])


@pytest.mark.slow
@pytest.mark.parametrize("pressure", PRESSURES)
@pytest.mark.parametrize("policy", POLICY_NAMES)
def test_sweep_equals_full_replay(policy, pressure, workdir, overrides, library, cache_path, tmp_path):
    cache = load_cache(cache_path)
    summary, tiers = full_replay(workdir, overrides, library, policy, pressure, tmp_path)
    res = run_point(cache, SweepPoint(policy, (), pressure), overrides=overrides)
    assert_same_run(cache, res, summary, tiers)
    if policy in ("threshold", "safety2") and pressure.startswith("profile:steps"):
        assert len(set(tiers)) > 1  # the test exercises switching, not one constant tier


@pytest.mark.slow
def test_sweep_equals_full_replay_under_a_device_trace_with_a_stall(workdir, overrides, library, cache_path, tmp_path):
    dev = tmp_path / "device.mcap"
    rec = Recorder(RecordingConfig(dir=str(tmp_path / "d")), header=lambda: {}).open()
    for i in range(12):  # 10 Hz, loaded after 0.25 s, a gap (stall) from 0.5 s to 0.9 s
        if 5 <= i < 9:
            continue
        r = 0.1 if i < 3 else 0.9
        rec.pressure(PressureSample(i + 1, 100 + i * 0.1, r, r, 0.2, None, None, ("cpu",), "system"))
    shutil.move(rec.close(), dev)
    cache = load_cache(cache_path)
    summary, tiers = full_replay(workdir, overrides, library, "safety2", f"trace:{dev}", tmp_path)
    res = run_point(cache, SweepPoint("safety2", (), f"trace:{dev}"), overrides=overrides)
    assert summary["stalls"] > 0
    assert_same_run(cache, res, summary, tiers)


def test_grid_points_apply_their_overrides(cache_path, overrides):
    cache = load_cache(cache_path)
    grid = parse_grid(["policy.safety2.window_s=0.1,2.0", "policy.vru_conf=0.25,0.9"])
    assert len(grid) == 4 and grid[0] == ("policy.safety2.window_s=0.1", "policy.vru_conf=0.25")
    pts = points(["safety2", "fixed-nano"], grid, ["const:0.9"])
    results = list(run_sweep(cache, pts, overrides=overrides))
    rows = [row(r) for r in results]
    assert len(rows) == 8 and {r["params"] for r in rows} == {" ".join(p) for p in grid}
    safety = {r["params"]: r for r in rows if r["policy"] == "safety2"}
    # under high pressure a VRU lock holds MEDIUM: a longer window holds it longer,
    # a confidence floor no detection reaches never locks
    long_ = safety["policy.safety2.window_s=2.0 policy.vru_conf=0.25"]
    short = safety["policy.safety2.window_s=0.1 policy.vru_conf=0.25"]
    never = safety["policy.safety2.window_s=2.0 policy.vru_conf=0.9"]
    assert long_["share_medium"] > short["share_medium"] >= never["share_medium"]
    fixed = [r for r in rows if r["policy"] == "fixed-nano"]
    assert all(r["share_nano"] == 1.0 for r in fixed)
    front = pareto(rows)
    assert front and all(0 <= i < len(rows) for i in front)
    assert "| safety2 |" in to_markdown(rows)
    assert to_csv(rows).splitlines()[0].startswith("policy,params,pressure,N,swas")
    assert len(json.loads(to_json(rows))["rows"]) == 8
    with pytest.raises(ConfigError):
        parse_grid(["policy.vru_conf"])
    with pytest.raises(ConfigError, match="window_s"):
        list(
            run_sweep(
                cache,
                points(["safety2"], parse_grid(["policy.safety2.window_s=-1"]), ["const:0.5"]),
                overrides=overrides,
            )
        )


def test_not_a_cache_is_a_clear_error(tmp_path, workdir, library):
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"not mcap at all")
    with pytest.raises(CacheError, match="x.mcap"):
        load_cache(bad)
    existing = tmp_path / "exists.mcap"
    existing.write_bytes(b"keep me")
    with pytest.raises(OutputError, match="exists"):
        build_cache(open_input(workdir / "kitti"), library, existing)
    assert existing.read_bytes() == b"keep me"


@pytest.mark.slow
def test_cache_and_sweep_cli(workdir, tmp_path):
    env_set = dev_sets(tmp_path)
    cache = tmp_path / "c.mcap"
    res = subprocess.run(
        [
            *RAMS,
            "cache",
            str(workdir / "kitti"),
            "--out",
            str(cache),
            "--max-frames",
            "4",
            *env_set,
        ],
        capture_output=True,
        text=True,
        cwd=REPO,
    )
    assert res.returncode == 0, res.stderr
    res = subprocess.run(
        [
            *RAMS,
            "sweep",
            str(cache),
            "--pressure",
            "const:0.5",
            "--pressure",
            "const:0.9",
            "--policy",
            "threshold",
            "--policy",
            "safety2",
            "--grid",
            "policy.vru_conf=0.25,0.5",
            "--csv",
            "--plot",
            str(tmp_path / "p.png"),
            *env_set,
        ],
        capture_output=True,
        text=True,
        cwd=REPO,
    )
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert len(lines) == 1 + 2 * 2 * 2 and (tmp_path / "p.png").stat().st_size > 0
    res = subprocess.run(
        [*RAMS, "sweep", str(tmp_path / "nope.mcap"), "--pressure", "const:0.5"],
        capture_output=True,
        text=True,
        cwd=REPO,
    )
    assert res.returncode == 66 and "nope.mcap" in res.stderr


def rams_cli(*args) -> subprocess.CompletedProcess:
    return subprocess.run([*RAMS, *map(str, args)], capture_output=True, text=True, timeout=600, cwd=REPO)


def test_sweep_plot_that_cannot_be_written_fails_before_the_sweep(cache_path, tmp_path):
    plot = cache_path / "pareto.png"  # below a regular file
    res = rams_cli("sweep", cache_path, "--pressure", "const:0.5", "--policy", "safety2", "--plot", plot)
    assert res.returncode == 73, res.stderr  # EX_CANTCREAT; before: the whole sweep printed, then FileExistsError, 70
    assert res.stdout == ""
    assert res.stderr.strip().splitlines() == [f"error: {cache_path}: exists and is not a directory (--plot {plot})"]
    assert rams_cli("sweep", cache_path, "--pressure", "const:0.5", "--plot", tmp_path).returncode == 73  # a folder


def test_cache_out_that_is_a_directory_is_refused_before_any_frame(workdir, tmp_path):
    res = rams_cli("cache", workdir / "kitti", "--out", tmp_path, "--overwrite", *dev_sets(tmp_path / "w"))
    assert res.returncode == 73, res.stderr  # before: every frame through every tier, then IsADirectoryError, 70
    assert res.stderr.strip().splitlines() == [f"error: {tmp_path}: is a directory; --out names the file to write"]
    assert not list(tmp_path.glob(".rams-cache-*"))


@pytest.mark.parametrize("fps", ["0", "-1", "nan"])
def test_cache_fps_that_cannot_be_a_rate_is_a_usage_error(workdir, tmp_path, fps):
    res = rams_cli("cache", workdir / "kitti", "--out", tmp_path / "c.mcap", "--fps", fps, *dev_sets(tmp_path / "w"))
    assert res.returncode == 64, res.stderr  # EX_USAGE; before: ZeroDivisionError (0) or a cache of nonsense times
    (line,) = res.stderr.strip().splitlines()
    assert line.startswith(f"rams cache: error: argument --fps: expected a finite number in (0, 1e+06], got '{fps}'")
    assert not (tmp_path / "c.mcap").exists()


def test_a_changed_byte_between_the_caches_chunks_is_reported(cache_path, tmp_path):
    """The data section's CRC covers the message indexes between chunks, which no chunk CRC does."""
    from mcap.records import MessageIndex
    from mcap.stream_reader import StreamReader

    data = bytearray(cache_path.read_bytes())
    with open(cache_path, "rb") as fh:
        offsets = []
        for record in StreamReader(fh, skip_magic=False, record_size_limit=None).records:
            if isinstance(record, MessageIndex):
                offsets.append(fh.tell())
    assert offsets, "the cache holds message indexes between its chunks"
    damaged = tmp_path / "flipped.mcap"
    data[offsets[0] - 3] ^= 0x04  # inside the first message index record
    damaged.write_bytes(bytes(data))
    cache = load_cache(damaged)
    assert cache.damage and len(cache.frames) == N  # every frame still read, the damage named
