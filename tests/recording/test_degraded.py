"""A write error's ``recording-degraded`` event reaches a recording: the next file that opens carries it.

The disk fills up for real (RLIMIT_FSIZE in a child process: EFBIG, as a full
card gives ENOSPC); the recorder's events go through a RecorderSink, as the
daemon routes them.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

from mcap.reader import make_reader

from assets import REPO

from rams_daemon.recording import messages

SCRIPT = textwrap.dedent(
    """
    import resource, signal, sys, time
    sys.path.insert(0, {repo!r})
    from rams_daemon.config import RecordingConfig
    from rams_daemon.pipeline import RecorderSink
    from rams_daemon.recording import Recorder
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # EFBIG instead of a kill, like a full disk
    rec = Recorder(RecordingConfig(dir={dir!r}, retry_s=0.05), header=dict, chunk_size=1024)
    rec.on_event = RecorderSink(rec).on_event  # the daemon's route: recorder -> sinks -> recorder
    rec.open()
    _soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (rec.active_bytes + 4000, hard))
    i = 0
    while not rec.degraded:
        i += 1
        rec.event("frame-error", seq=i, error="x" * 200)
    resource.setrlimit(resource.RLIMIT_FSIZE, (hard, hard))  # space again
    time.sleep(0.2)
    while rec.degraded or rec.active_path is None:
        i += 1
        rec.event("frame-error", seq=i, error="y")
        time.sleep(0.01)
    rec.event("stop", frames=i)
    print(rec.close())
    """
)


def events(path):
    with open(path, "rb") as fh:
        return [
            (m.log_time, json.loads(m.data))
            for _s, _c, m in make_reader(fh).iter_messages(topics=[messages.EVENTS], log_time_order=False)
        ]


def test_the_degraded_event_is_in_the_next_file_with_its_time_and_reason(tmp_path):
    res = subprocess.run(
        [sys.executable, "-c", SCRIPT.format(repo=str(REPO), dir=str(tmp_path))],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    resumed_file = res.stdout.strip().splitlines()[-1]
    got = events(resumed_file)
    kinds = [e["kind"] for _t, e in got]
    assert kinds[:2] == ["recording-degraded", "recording-resumed"], kinds  # before: recording-resumed first
    (t_deg, degraded), (t_res, resumed) = got[:2]
    assert degraded["detail"]["error"].startswith("OSError: File too large") and degraded["detail"]["errno"] == 27
    assert degraded["t"] < resumed["t"] and t_deg < t_res  # when it began, not when it was written
    assert resumed["detail"]["path"].endswith(".mcap.active")
