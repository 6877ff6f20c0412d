"""End-to-end: ``rams run`` as a subprocess with the real models, real sources, real MCAP."""

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from assets import RAMS, asset, dev_sets

from rams_daemon.recording import messages
from rams_daemon.status import read_status

pytestmark = pytest.mark.slow


def start(tmp_path, source, *extra, env=None):
    args = RAMS + ["run", "--config", "/dev/null", "--source", source]
    args += dev_sets(tmp_path, "daemon.status_interval_s=0.5", 'logging.format="json"')
    return subprocess.Popen(
        args + list(extra), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env={**os.environ, **(env or {})}
    )


def wait_for(pred, timeout=60.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.1)
    return False


def status_now(runtime_dir) -> dict:
    """The daemon's status.json read the way ``rams status`` reads it; {} before the first one."""
    try:
        return dict(read_status(runtime_dir))
    except FileNotFoundError:
        return {}


def frames_processed(tmp_path):
    return status_now(tmp_path / "run").get("frames", 0)


def read_recordings(directory):
    topics = {}
    inference = []
    for f in sorted(Path(directory).glob("rams-*.mcap")):
        with open(f, "rb") as fh:
            for _, ch, msg in make_reader(fh).iter_messages():
                topics[ch.topic] = topics.get(ch.topic, 0) + 1
                if ch.topic == messages.INFERENCE:
                    inference.append(json.loads(msg.data))
    return topics, inference


def stop(proc, timeout=30):
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


def log_events(err):
    events = []
    for line in err.splitlines():
        try:
            events.append(json.loads(line))
        except ValueError:
            pass
    return events


def check_recording(tmp_path, err):
    rec = tmp_path / "rec"
    assert not list(rec.glob("*.active")), "clean exit leaves no active file"
    topics, inference = read_recordings(rec)
    stopped = [e for e in log_events(err) if e.get("event") == "stopped"]
    assert stopped, err[-2000:]
    assert len(inference) == stopped[-1]["frames"] > 0  # one message per processed frame
    assert {m["tier"] for m in inference} <= {"NANO", "SMALL", "MEDIUM"}
    assert [m["seq"] for m in inference] == sorted(m["seq"] for m in inference)
    assert topics[messages.CALIBRATION] >= 1 and topics[messages.CONFIG] >= 1
    assert topics[messages.PRESSURE] > 0
    return inference


def test_demo_clip_sigterm_clean_recording(tmp_path):
    proc = start(tmp_path, f"file:{asset('media', 'vtest.avi')}")
    assert wait_for(lambda: frames_processed(tmp_path) >= 5 or proc.poll() is not None, 120)
    code, out, err = stop(proc)
    assert code == 0, err[-3000:]
    inference = check_recording(tmp_path, err)
    assert inference[0]["frame_w"] == 768 and inference[0]["frame_h"] == 576
    assert "recording:" in out and "frames:" in out
    persons = sum(1 for m in inference for d in m["detections"] if d["label"] == "person")
    assert persons > 0 and any(m["vru"] for m in inference)


def test_videotestsrc_pipeline(tmp_path):
    pytest.importorskip("gi", reason="python3-gi (Debian) is needed for gst: sources")
    proc = start(
        tmp_path, "gst:videotestsrc is-live=true pattern=ball ! video/x-raw,width=320,height=240,framerate=15/1"
    )
    assert wait_for(lambda: frames_processed(tmp_path) >= 5 or proc.poll() is not None, 120)
    code, out, err = stop(proc)
    assert code == 0, err[-3000:]
    inference = check_recording(tmp_path, err)
    assert inference[0]["frame_w"] == 320 and inference[0]["frame_h"] == 240


def test_max_frames_on_image_folder(tmp_path):
    proc = start(
        tmp_path,
        f"dir:{asset('data', 'kitti_object', 'training', 'image_2')}",
        "--max-frames",
        "4",
        "--policy",
        "fixed-nano",
        "--set",
        "source.realtime=false",
    )
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err[-3000:]
    inference = check_recording(tmp_path, err)
    assert len(inference) == 4 and {m["tier"] for m in inference} == {"NANO"}
    assert [m["seq"] for m in inference] == [1, 2, 3, 4]  # lossless: no frame dropped


def test_sigkill_then_restart_recovers_leftover(tmp_path):
    src = f"file:{asset('media', 'vtest.avi')}"
    proc = start(tmp_path, src, "--set", "recording.flush_interval_s=0.2")
    assert wait_for(lambda: frames_processed(tmp_path) >= 5 or proc.poll() is not None, 120)
    time.sleep(0.5)
    proc.kill()
    proc.wait()
    (leftover,) = (tmp_path / "rec").glob("*.mcap.active")
    proc = start(tmp_path, src, "--max-frames", "2")
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err[-3000:]
    assert not leftover.exists()
    recovered = leftover.with_name(leftover.name[: -len(".active")])
    with open(recovered, "rb") as fh:
        n = sum(1 for _, c, _ in make_reader(fh).iter_messages() if c.topic == messages.INFERENCE)
    assert n >= 3
    assert any(e.get("event") == "recovered leftover recording" for e in log_events(err))


def test_source_disappears_reconnects_while_loop_and_recording_go_on(tmp_path):
    clip = tmp_path / "clip.avi"
    clip.write_bytes(asset("media", "vtest.avi").read_bytes()[:1_500_000])  # a short clip
    proc = start(
        tmp_path,
        f"file:{clip}",
        "--set",
        "source.loop=true",
        "--set",
        "source.fps=60",
        "--set",
        "source.reconnect_initial_s=0.1",
        "--set",
        "source.reconnect_max_s=0.4",
    )
    assert wait_for(lambda: frames_processed(tmp_path) >= 3 or proc.poll() is not None, 120)
    clip.unlink()
    assert wait_for(lambda: '"reconnecting"' in (tmp_path / "run" / "status.json").read_text(), 60)
    time.sleep(1.0)
    assert proc.poll() is None  # still running
    clip.write_bytes(asset("media", "vtest.avi").read_bytes()[:1_500_000])
    before = frames_processed(tmp_path)
    assert wait_for(lambda: frames_processed(tmp_path) > before, 60)
    code, out, err = stop(proc)
    assert code == 0, err[-3000:]
    topics, _ = read_recordings(tmp_path / "rec")
    events = []
    for f in sorted((tmp_path / "rec").glob("rams-*.mcap")):
        with open(f, "rb") as fh:
            events += [
                json.loads(m.data)["kind"] for _, c, m in make_reader(fh).iter_messages(topics=[messages.EVENTS])
            ]
    assert "source-reconnecting" in events and events.count("source-connected") >= 1
    assert events[0] == "start" and events[-1] == "stop"


def test_bad_config_exits_78(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[policy]\nname = 3\n")
    res = subprocess.run(RAMS + ["run", "--config", str(bad)], capture_output=True, text=True)
    assert res.returncode == 78 and "policy.name" in res.stderr


def test_missing_model_exits_78(tmp_path):
    res = subprocess.run(
        RAMS
        + [
            "run",
            "--config",
            "/dev/null",
            "--set",
            'calibration.mode="fixed"',
            "--set",
            f'recording.dir="{tmp_path}"',
            "--set",
            'models.nano.path="/nope.onnx"',
            "--source",
            f"dir:{tmp_path}",
        ],
        capture_output=True,
        text=True,
    )  # exists: 66 otherwise
    assert res.returncode == 78 and "tier NANO: model file not found: /nope.onnx" in res.stderr


def test_status_command(tmp_path):
    (tmp_path / "run").mkdir()
    res = subprocess.run(RAMS + ["status", "--runtime-dir", str(tmp_path / "run")], capture_output=True, text=True)
    assert res.returncode == 3 and "not running" in res.stderr
    from rams_daemon.status import write_status

    write_status(
        tmp_path / "run",
        {
            "state": "running",
            "tier": "SMALL",
            "fps": 9.5,
            "R": 0.2,
            "theta_low": 0.1,
            "theta_high": 0.3,
            "recording": {"file": "x.mcap"},
        },
    )
    res = subprocess.run(RAMS + ["status", "--runtime-dir", str(tmp_path / "run")], capture_output=True, text=True)
    assert res.returncode == 0 and "SMALL" in res.stdout and "x.mcap" in res.stdout


def test_sighup_applies_policy_live_and_logs_restart_needs(tmp_path):
    cfg = tmp_path / "rams.toml"
    cfg.write_text('[policy]\nname = "safety2"\n')
    args = RAMS + ["run", "--config", str(cfg), "--source", f"file:{asset('media', 'vtest.avi')}"]
    args += dev_sets(tmp_path, "daemon.status_interval_s=0.5", 'logging.format="json"')
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert wait_for(lambda: frames_processed(tmp_path) >= 3 or proc.poll() is not None, 120)
    cfg.write_text('[policy]\nname = "fixed-nano"\n[monitor]\nhz = 5.0\n')
    proc.send_signal(signal.SIGHUP)
    assert wait_for(lambda: '"fixed-nano"' in (tmp_path / "run" / "status.json").read_text(), 30)
    before = frames_processed(tmp_path)
    assert wait_for(lambda: frames_processed(tmp_path) >= before + 3, 30)
    code, out, err = stop(proc)
    assert code == 0, err[-3000:]
    reloads = [e for e in log_events(err) if e.get("event") == "configuration reloaded"]
    assert reloads and reloads[0]["applied"] == ["policy"] and reloads[0]["needs_restart"] == ["monitor"]
    _, inference = read_recordings(tmp_path / "rec")
    policies = [m["policy"] for m in inference]
    assert policies[0] == "safety2" and policies[-1] == "fixed-nano"
    assert inference[-1]["tier"] == "NANO"


def test_pipeline_that_ends_reconnects_while_loop_and_recording_go_on(tmp_path):
    pytest.importorskip("gi", reason="python3-gi (Debian) is needed for gst: sources")
    # A live pipeline that stops after 10 buffers stands in for a camera that drops out.
    proc = start(
        tmp_path,
        "gst:videotestsrc is-live=true num-buffers=10 ! video/x-raw,width=160,height=120,framerate=20/1",
        "--set",
        "source.reconnect_initial_s=0.1",
        "--set",
        "source.reconnect_max_s=0.2",
    )
    assert wait_for(lambda: frames_processed(tmp_path) >= 25 or proc.poll() is not None, 120)
    assert proc.poll() is None
    code, out, err = stop(proc)
    assert code == 0, err[-3000:]
    events = []
    for f in sorted((tmp_path / "rec").glob("rams-*.mcap")):
        with open(f, "rb") as fh:
            events += [json.loads(m.data) for _, c, m in make_reader(fh).iter_messages(topics=[messages.EVENTS])]
    kinds = [e["kind"] for e in events]
    assert kinds.count("source-reconnecting") >= 2 and kinds.count("source-connected") >= 3
    assert any(e["detail"].get("error") == "end of stream" for e in events if e["kind"] == "source-reconnecting")
    check_recording(tmp_path, err)
