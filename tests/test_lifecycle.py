"""Process-level faults of ``rams run``: silent stops, restart loops, signals during start-up.

Each test runs the real daemon as a subprocess (real models, sources, MCAP)
and asserts what systemd would see: the exit code, the time to stop, the log.
"""

import json
import os
import signal
import socket
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest

from assets import dev_overrides
from test_daemon import RAMS, frames_processed, log_events, read_recordings, start, wait_for
from test_sources import huge_png

pytestmark = pytest.mark.slow


def image_dir(path, names):
    """A folder with ``names``: ``ok`` a small real PNG, ``huge`` an oversized header, ``junk`` no image."""
    path.mkdir()
    for i, kind in enumerate(names):
        f = path / f"{i:03d}.png"
        if kind == "ok":
            cv2.imwrite(str(f), np.full((48, 64, 3), 40 * i, np.uint8))
        else:
            f.write_bytes(huge_png() if kind == "huge" else b"not a png")
    return path


# ------------------------------------------------------------ item 8: exceptions inside a source

def test_oversized_png_in_a_folder_is_skipped_and_the_rest_is_processed(tmp_path):
    folder = image_dir(tmp_path / "img", ["ok", "huge", "ok"])
    proc = start(tmp_path, f"dir:{folder}", "--set", "source.realtime=false")
    out, err = proc.communicate(timeout=180)
    assert proc.returncode == 0, err[-3000:]
    _, inference = read_recordings(tmp_path / "rec")
    assert len(inference) == 2  # before: the capture thread died on the second file
    assert any(e.get("event") == "unreadable image skipped" and "CV_IO_MAX_IMAGE_PIXELS" in e["error"]
               for e in log_events(err))


def test_source_that_fails_for_good_exits_non_zero(tmp_path):
    folder = image_dir(tmp_path / "img", ["huge"])
    proc = start(tmp_path, f"dir:{folder}", "--set", "source.realtime=false",
                 "--set", "source.reconnect_attempts=2", "--set", "source.reconnect_initial_s=0.1")
    out, err = proc.communicate(timeout=180)
    assert proc.returncode == 1, err[-3000:]  # before: 0 ("source ended"), so no restart
    assert any(e.get("event") == "source failed for good" for e in log_events(err))


# ------------------------------------------------------------ item 9: no busy loop on unreadable images

def test_looping_folder_of_unreadable_images_backs_off_and_stops_on_time(tmp_path):
    folder = image_dir(tmp_path / "img", ["junk", "junk", "junk"])
    proc = start(tmp_path, f"dir:{folder}", "--set", "source.loop=true", "--duration", "4",
                 "--set", "source.reconnect_initial_s=0.2", "--set", "source.reconnect_max_s=1.0")
    out, err = proc.communicate(timeout=180)
    assert proc.returncode == 0, err[-3000:]  # before: rc 134 (terminate called ...)
    events = log_events(err)
    skipped = [e for e in events if e.get("event") == "unreadable image skipped"]
    retries = [e for e in events if e.get("event") == "source failed, retrying"]
    assert 1 <= len(skipped) <= 3 and 1 <= len(retries) <= 6  # before: 685,670 lines in 13 s
    assert [e["retry_in_s"] for e in retries[:3]] == [0.2, 0.4, 0.8][:len(retries[:3])]
    st = json.loads((tmp_path / "run" / "status.json").read_text())
    assert st["source_state"] in ("reconnecting", "stopped") or st["state"] == "stopped"
