"""The report keeps runs apart by run id and merges only a run's own files."""

import json
from dataclasses import replace as dc_replace
from pathlib import Path

import pytest

from assets import RAMS, asset, dev_overrides, dev_sets

from rams_daemon.config import load_config
from rams_daemon.recording import Recorder, messages
from rams_daemon.replay import open_input, replay
from rams_daemon.report import build_report

N = 20


@pytest.fixture
def cfg(tmp_path):
    return load_config("/dev/null", dev_overrides(tmp_path))


@pytest.fixture(scope="module")
def kitti():
    return asset("data", "kitti_object", "training")


def run(kitti, cfg, library, out, **kw):
    return replay(open_input(kitti), cfg, out=out, library=library, progress=False, max_frames=N, **kw)


def header_run(path: Path) -> dict:
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        for _schema, _channel, msg in make_reader(fh).iter_messages(topics=[messages.CONFIG]):
            return json.loads(msg.data).get("run")


def test_two_pressure_profiles_give_two_rows_with_their_own_figures(kitti, cfg, library, tmp_path):
    outs, replays = [], {}
    for profile in ("moderate", "heavy"):
        out = tmp_path / f"{profile}.mcap"
        replays[f"profile:{profile}"] = run(kitti, cfg, library, out, policy="safety2", pressure=f"profile:{profile}")
        outs.append(out)
    alone = {p: build_report([o])[0][0] for p, o in zip(replays, outs)}
    summaries, _, _ = build_report(outs)
    assert len(summaries) == 2
    by = {s["pressure"]: s for s in summaries}
    assert {s["label"] for s in summaries} == {"safety2 @ profile:moderate", "safety2 @ profile:heavy"}
    for pressure, rs in replays.items():
        s = by[pressure]
        assert s["N"] == N and s["run_id"] == header_run(outs[list(replays).index(pressure)])["id"]
        assert s["tier_share"] == {t: rs.tier_counts.get(t, 0) / N for t in ("NANO", "SMALL", "MEDIUM")}
        for key in ("swas", "swas_normalised", "a_bar", "switches", "vru"):
            assert s[key] == alone[pressure][key]
    assert by["profile:moderate"]["tier_share"] != by["profile:heavy"]["tier_share"]


def test_options_that_differ_label_the_rows(kitti, cfg, library, tmp_path):
    probe_cfg = dc_replace(cfg, policy=dc_replace(cfg.policy, probe=dc_replace(cfg.policy.probe, enabled=True)))
    a, b = tmp_path / "plain.mcap", tmp_path / "probe.mcap"
    run(kitti, cfg, library, a, policy="safety2", pressure="profile:heavy")
    run(kitti, probe_cfg, library, b, policy="safety2", pressure="profile:heavy")
    assert header_run(b)["policy"]["probe"]["enabled"] is True and header_run(b)["pressure"] == "profile:heavy"
    labels = sorted(s["label"] for s in build_report([a, b])[0])
    assert labels == ["safety2 +probe @ image_2", "safety2 @ image_2"]


def test_rotated_files_of_one_run_merge_and_two_runs_into_one_dir_do_not(kitti, cfg, library, tmp_path):
    small = dc_replace(cfg, recording=dc_replace(cfg.recording, max_file_bytes=4096, flush_interval_s=0.001))
    out = tmp_path / "rotated"
    run(kitti, small, library, out, policy="safety", pressure="profile:heavy")
    files = sorted(out.glob("rams-*.mcap"))
    assert len(files) > 1 and len({header_run(f)["id"] for f in files}) == 1
    run(kitti, small, library, out, policy="safety", pressure="profile:heavy")  # same everything, new run
    summaries, _, _ = build_report(sorted(out.glob("rams-*.mcap")))
    assert [s["N"] for s in summaries] == [N, N]
    assert len({s["label"] for s in summaries}) == 2  # told apart by a short run id


def test_files_without_a_run_id_are_still_read(tmp_path):
    rec = Recorder(
        load_config("/dev/null").recording.__class__(dir=str(tmp_path)),
        header=lambda: {messages.CONFIG: {"config": {}}},
    ).open()
    for seq in (1, 2):
        rec.write(
            messages.INFERENCE,
            {
                "seq": seq,
                "policy": "safety",
                "source": "cam",
                "tier": "SMALL",
                "vru": False,
                "stalled": False,
                "probe": False,
                "detections": [],
                "latency_ms": {"pre": 1.0, "infer": 10.0, "post": 1.0},
                "capture_time": {"sec": 0, "nsec": seq},
                "inference_time": {"sec": 0, "nsec": seq},
                "frame_w": 64,
                "frame_h": 48,
                "R": 0.5,
            },
        )
        path = rec.rotate()
    rec.close()
    summaries, _, _ = build_report([path.parent / p.name for p in sorted(tmp_path.glob("rams-*.mcap"))])
    assert len(summaries) == 1 and summaries[0]["N"] == 2 and summaries[0]["run_id"] is None
    assert summaries[0]["label"] == "safety @ cam"


def test_daemon_recording_carries_its_run(tmp_path):
    import subprocess

    args = RAMS + [
        "run",
        "--config",
        "/dev/null",
        "--source",
        f"dir:{asset('data', 'kitti_object', 'training', 'image_2')}",
    ]
    args += ["--max-frames", "3", "--policy", "fixed-nano", "--set", "source.realtime=false", *dev_sets(tmp_path)]
    res = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-3000:]
    (path,) = sorted((tmp_path / "rec").glob("rams-*.mcap"))
    info = header_run(path)
    assert info["kind"] == "daemon" and info["pressure"] == "live" and info["policy"]["name"] == "fixed-nano"
    assert info["source"].startswith("dir:") and len(info["id"]) == 32
    (s,) = build_report([path])[0]
    assert s["run_id"] == info["id"] and s["N"] == 3 and s["label"] == "fixed-nano @ image_2"


def test_a_run_keeps_the_thresholds_its_file_recorded(kitti, cfg, library, tmp_path):
    from mcap.reader import make_reader

    out = tmp_path / "heavy.mcap"
    run(kitti, cfg, library, out, policy="safety2", pressure="profile:heavy", r_idle=0.13)
    with open(out, "rb") as fh:
        (cal,) = [json.loads(m.data) for _s, _c, m in make_reader(fh).iter_messages(topics=[messages.CALIBRATION])]
    (stats,) = build_report([out])[2]
    assert stats.thresholds == (cal["theta_low"], cal["theta_high"])
    assert stats.thresholds[0] == pytest.approx(0.13 + cfg.calibration.delta_low)
