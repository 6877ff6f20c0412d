"""Finite inputs fail fast; live sources wait (a camera may come late) and say so."""

import json
import subprocess
import time

import cv2
import numpy as np
import pytest
from test_daemon import log_events, start, stop, wait_for

from assets import RAMS, dev_sets

from rams_daemon.config import SourceConfig
from rams_daemon.errors import NoInputError
from rams_daemon.sources import Capture, DirSource, FileSource
from rams_daemon.sources.outcome import check_inputs


def test_missing_inputs_are_named_and_a_live_fallback_is_left_to_the_capture(tmp_path):
    with pytest.raises(NoInputError, match=f"source.uri file:{tmp_path}/x.avi: no such file or directory"):
        check_inputs(SourceConfig(uri=f"file:{tmp_path}/x.avi"))
    with pytest.raises(NoInputError, match=r"source.fallback_uris\[0\] dir:/nope"):
        check_inputs(SourceConfig(uri=f"dir:{tmp_path}/d", fallback_uris=["dir:/nope"]))
    check_inputs(SourceConfig(uri=f"file:{tmp_path}/x.avi", fallback_uris=["v4l2:///dev/video0"]))
    check_inputs(SourceConfig(uri=f"dir:{tmp_path}"))


def test_a_finite_source_that_keeps_failing_gives_up(tmp_path):
    junk = tmp_path / "junk.avi"
    junk.write_bytes(b"not a video")
    cap = Capture(FileSource(str(junk)), initial_backoff_s=0.01).start()  # max_attempts 0 = forever ...
    assert cap.ended.wait(10.0) and cap.state == "failed"  # ... for live sources only
    assert cap.reconnects == Capture.FINITE_ATTEMPTS
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "a.png").write_bytes(b"not a png")
    cap = Capture(DirSource(str(tmp_path / "d"), realtime=False), initial_backoff_s=0.01).start()
    assert cap.ended.wait(10.0) and cap.state == "failed"  # before: retried forever


@pytest.mark.slow
@pytest.mark.parametrize("uri", ["file:{t}/none.avi", "dir:{t}/none"])
def test_missing_input_is_exit_66_before_anything_loads(tmp_path, uri):
    uri = uri.format(t=tmp_path)
    sets = dev_sets(tmp_path)
    t0 = time.monotonic()
    res = subprocess.run(
        [*RAMS, "run", "--config", "/dev/null", "--source", uri, *sets, "--set", 'logging.format="json"'],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 66, res.stderr[-2000:]  # before: READY, then reconnecting forever
    assert f"error: source.uri {uri}: no such file or directory" in res.stderr
    events = [e.get("event") for e in log_events(res.stderr)]
    assert "calibration in force" not in events and "tier loaded" not in events and "ready" not in events
    assert time.monotonic() - t0 < 60
    assert not (tmp_path / "rec").exists() or not list((tmp_path / "rec").glob("*.mcap*"))


@pytest.mark.slow
def test_a_run_that_processed_no_frame_is_not_exit_0(tmp_path):
    junk = tmp_path / "junk.avi"
    junk.write_bytes(b"not a video")
    proc = start(tmp_path, f"file:{junk}", "--set", "source.reconnect_initial_s=0.05")
    out, err = proc.communicate(timeout=180)
    assert proc.returncode == 65, err[-3000:]  # before: retried forever (and 0 had it ended)
    assert "frames:    0 in" in out


@pytest.mark.slow
def test_a_live_source_that_comes_late_is_waited_for_and_said_so(tmp_path):
    png = tmp_path / "cam.png"
    uri = f"gst:multifilesrc location={png} loop=true caps=image/png,framerate=10/1 ! pngdec ! videoconvert"
    proc = start(tmp_path, uri, "--set", "source.reconnect_initial_s=0.2", "--set", "source.reconnect_max_s=1.0")
    status = tmp_path / "run" / "status.json"

    def waiting():
        try:
            return json.loads(status.read_text()).get("source_waiting") or ""
        except (OSError, ValueError):
            return ""

    assert wait_for(lambda: waiting().startswith(f"waiting for source {uri}") or proc.poll() is not None, 120)
    assert proc.poll() is None, proc.communicate()[1][-3000:]
    shown = subprocess.run([*RAMS, "status", "--runtime-dir", str(tmp_path / "run")], capture_output=True, text=True)
    assert f"waiting for source {uri}" in shown.stdout and "attempt" in shown.stdout
    cv2.imwrite(str(png), np.full((48, 64, 3), 90, np.uint8))  # the camera arrives
    assert wait_for(lambda: json.loads(status.read_text()).get("frames", 0) > 0, 60)
    assert wait_for(lambda: waiting() == "" and proc.poll() is None, 10)
    code, out, err = stop(proc)
    assert code == 0, err[-3000:]
    delays = [e["retry_in_s"] for e in log_events(err) if e.get("event") == "source failed, retrying"]
    assert delays[:3] == [0.2, 0.4, 0.8][: len(delays[:3])] and len(delays) >= 1


@pytest.mark.slow
def test_a_live_source_that_never_delivers_ends_a_limited_run_non_zero(tmp_path):
    proc = start(
        tmp_path, "gst:no_such_element_rams ! appsink", "--duration", "3", "--set", "source.reconnect_initial_s=0.2"
    )
    out, err = proc.communicate(timeout=180)
    assert proc.returncode == 75, err[-3000:]  # EX_TEMPFAIL; before: 0
