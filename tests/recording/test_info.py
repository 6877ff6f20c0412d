"""``rams info`` on real recordings: a replay through the real controller and models, and files
left as a crash, a cut or a foreign MCAP leaves them."""

import json
import shutil
import subprocess
from collections import Counter
from dataclasses import replace

import pytest
from mcap.reader import make_reader

from assets import RAMS, asset, dev_overrides

from rams_daemon import load_config
from rams_daemon.config import RecordingConfig
from rams_daemon.pressure import PressureSample
from rams_daemon.recording import Recorder, messages
from rams_daemon.recording.info import read_info, report
from rams_daemon.replay import open_input, replay


@pytest.fixture(scope="module")
def replayed(tmp_path_factory, library):
    """A replay of 25 KITTI frames whose pressure trace stops for 1 s: switches, a stall, probes."""
    tmp = tmp_path_factory.mktemp("info")
    trace = Recorder(RecordingConfig(dir=str(tmp / "trace")), header=dict).open()
    for i, t in enumerate([0.0, 0.1, 0.2, 0.3, 1.5, 1.6, 1.7, 1.8, 1.9, 2.0, 2.1, 2.2, 2.3, 2.4, 2.5]):
        r = 0.9 if t < 1.0 else 0.1
        trace.pressure(PressureSample(i, t, r, r, 0.2, None, None, ("cpu",), "trace"))
    trace_file = trace.close()
    cfg = load_config("/dev/null", dev_overrides(tmp))
    cfg = replace(cfg, policy=replace(cfg.policy, probe=replace(cfg.policy.probe, enabled=True)))
    out = tmp / "replay.mcap"
    kitti = asset("data", "kitti_object", "training")
    summary = replay(
        open_input(kitti),
        cfg,
        out=out,
        policy="threshold",
        pressure=f"trace:{trace_file}",
        library=library,
        progress=False,
        max_frames=25,
    )
    return out, summary


def test_info_agrees_with_the_controller_and_the_file(replayed):
    out, s = replayed
    res = subprocess.run(RAMS + ["info", str(out), "--json"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    info = json.loads(res.stdout)
    assert info["health"] == "closed" and info["frames"] == s.frames == 25
    assert {t: n for t, n in info["tiers"].items() if n} == s.tier_counts
    assert info["switches"] == s.switches > 0
    assert info["stalled_frames"] == s.stalls > 0 and info["stall_episodes"] == 1
    with open(out, "rb") as fh:
        summary = make_reader(fh).get_summary()
        names = {c.id: c.topic for c in summary.channels.values()}
        per_topic = {names[i]: n for i, n in summary.statistics.channel_message_counts.items() if n}
        fh.seek(0)
        inference = [
            json.loads(m.data) for _s, c, m in make_reader(fh).iter_messages() if c.topic == messages.INFERENCE
        ]
    assert info["topics"] == per_topic and info["messages"] == summary.statistics.message_count
    assert info["probes"] == sum(m["probe"] for m in inference) > 0
    assert info["R"]["n"] == per_topic[messages.PRESSURE] and 0.1 <= info["R"]["min"] < info["R"]["max"] <= 0.9
    assert info["calibration"][0]["mode"] == "replay"
    assert info["runs"][0]["kind"] == "replay" and info["runs"][0]["policy"] == "threshold"
    labels = Counter(d["label"] for m in inference for d in m["detections"])
    assert info["detections"] == dict(labels.most_common()) and labels["person"] > 0
    assert info["strips"] == {"2": 25}  # KITTI frames are folded (layout auto)
    text = subprocess.run(RAMS + ["info", str(out)], capture_output=True, text=True).stdout
    assert "health:      closed" in text and f"frames:      {s.frames}:" in text
    assert f"stalls:      1 ({s.stalls} frames" in text
    top, n = labels.most_common(1)[0]
    assert f"detections:  {sum(labels.values())}: {top} {n}," in text and "input:       folded in 2 strips 25" in text


def test_directory_lists_each_file_with_its_health_and_totals(replayed, tmp_path):
    out, s = replayed
    d = tmp_path / "rec"
    d.mkdir()
    data = out.read_bytes()
    shutil.copy(out, d / "rams-a-0001.mcap")
    (d / "rams-a-0002.mcap.active").write_bytes(data[: len(data) * 2 // 3])  # a crash leftover
    (d / "rams-a-0003.mcap").write_bytes(data[: len(data) // 2])  # a closed file cut short
    (d / "other.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 40)  # not a RAMS recording
    text, code = report([d])
    assert code == 65  # a damaged file
    lines = {ln.split()[0]: ln for ln in text.splitlines() if ln.startswith(("  rams-", "  other"))}
    assert set(lines) == {"rams-a-0001.mcap", "rams-a-0002.mcap.active", "rams-a-0003.mcap", "other.mcap"}
    assert " closed " in lines["rams-a-0001.mcap"] and " not closed " in lines["rams-a-0002.mcap.active"]
    assert " damaged " in lines["rams-a-0003.mcap"] and " not RAMS " in lines["other.mcap"]
    assert f"run rams recover {d}" in text and "rams-a-0003.mcap: the file ends inside a record" in text
    js, _ = report([d], as_json=True)
    js = json.loads(js)
    per_file = [f for f in js["files"] if f["health"] != "not RAMS"]
    assert js["total"]["files"] == 3 and js["total"]["frames"] == sum(f["frames"] for f in per_file)
    assert js["total"]["frames"] > s.frames  # the leftover and the cut file count what they hold
    assert js["total"]["health"] == "not RAMS"
    assert Counter(js["total"]["topics"]) == sum((Counter(f["topics"]) for f in per_file), Counter())


def test_active_file_of_a_running_recorder_is_not_a_leftover(tmp_path):
    rec = Recorder(RecordingConfig(dir=str(tmp_path)), header=dict).open()
    rec.event("start", t=0.0)
    rec._file.flush()
    try:
        info = read_info(rec.active_path)
        assert info.health == "recording" and "recover" not in info.note
    finally:
        final = rec.close()
    info = read_info(final)
    assert info.health == "closed" and info.events == {"start": 1}


def test_a_file_that_is_not_a_recording_is_named(tmp_path):
    bag = tmp_path / "x.bag"
    bag.write_bytes(b"#ROSBAG V2.0\n" + b"\x00" * 100)
    res = subprocess.run(RAMS + ["info", str(bag)], capture_output=True, text=True)
    assert res.returncode == 65 and f"{bag}: not a RAMS recording" in res.stderr
    res = subprocess.run(RAMS + ["info", str(tmp_path / "none.mcap")], capture_output=True, text=True)
    assert res.returncode == 66 and "no such file" in res.stderr


def test_records_that_do_not_match_the_layout_are_counted_not_fatal(tmp_path):
    rec = Recorder(RecordingConfig(dir=str(tmp_path)), header=dict).open()
    rec.write(messages.CALIBRATION, {"r_idle": "low", "theta_low": 0.2, "theta_high": 0.4, "time_unix": "x"})
    rec.write(messages.CONFIG, {"config": {"policy": {"name": 7}}, "run": ["not", "an", "object"]})
    rec.write(messages.INFERENCE, {"seq": 1, "tier": "XYZ"})
    rec.write(messages.PRESSURE, {"R": "high"})
    final = rec.close()
    text, code = report([final])
    # every RAMS channel is checked by the codec: all four are counted, the first one named
    assert code == 0 and "4 not matching the layout, first: /rams/calibration: r_idle: expected" in text
    assert "calibration: -" in text and "R:           -" in text and "frames:      0" in text
