"""WATCHDOG=1 flows only while frames are processed: a stuck inference lets it lapse."""

import threading
import time

import pytest

from assets import asset, dev_overrides

from rams_daemon.daemon import Daemon, RunOptions, effective_config
from rams_daemon.systemd import Notifier


def test_notifier_is_silent_without_socket():
    sent = []
    n = Notifier(environ={})
    n._send = sent.append
    n.ready(), n.status("x"), n.watchdog(), n.stopping()
    assert sent == [] and n.watchdog_interval_s is None


def test_watchdog_interval_is_half_and_rate_limited():
    sent, now = [], [0.0]
    n = Notifier(environ={"NOTIFY_SOCKET": "/x", "WATCHDOG_USEC": "2000000"}, send=sent.append, clock=lambda: now[0])
    assert n.watchdog_interval_s == 1.0
    assert n.watchdog() and not n.watchdog()
    now[0] = 1.0
    assert n.watchdog()
    assert sent == ["WATCHDOG=1", "WATCHDOG=1"]
    other = Notifier(environ={"NOTIFY_SOCKET": "/x", "WATCHDOG_USEC": "2000000", "WATCHDOG_PID": "1"}, send=sent.append)
    assert other.watchdog_interval_s is None  # the watchdog is for another process


@pytest.mark.slow
def test_stuck_inference_stops_the_pings(tmp_path):
    sent = []
    notifier = Notifier(
        environ={"NOTIFY_SOCKET": "/x", "WATCHDOG_USEC": "100000"}, send=lambda m: sent.append((time.monotonic(), m))
    )
    opts = RunOptions(
        "/dev/null",
        dev_overrides(tmp_path) + ['calibration.mode="fixed"', "source.loop=true"],
        source=f"file:{asset('media', 'vtest.avi')}",
        policy="fixed-nano",
        duration_s=4.0,
    )
    d = Daemon(opts, effective_config(opts), notifier)
    d.start()
    assert "READY=1" in [m for _, m in sent]
    gate = threading.Event()
    gate.set()
    real_infer = d.controller.infer

    def infer(tier, frame):
        gate.wait()
        return real_infer(tier, frame)

    d.controller.infer = infer
    runner = threading.Thread(target=d.run)
    runner.start()
    time.sleep(1.0)
    gate.clear()  # inference hangs
    stuck_at = time.monotonic()
    time.sleep(1.0)
    gate.set()
    runner.join(10)
    d.shutdown()
    pings = [t for t, m in sent if m == "WATCHDOG=1"]
    assert any(t < stuck_at for t in pings)
    assert not [t for t in pings if stuck_at + 0.3 < t < stuck_at + 1.0]  # silent while stuck
    assert any(t > stuck_at + 1.0 for t in pings)  # and back once frames flow again
    assert sent[-1][1] == "STOPPING=1"


@pytest.mark.slow
def test_a_stalled_source_is_in_status_and_events_and_the_pings_stop(tmp_path):
    """A read that hangs (a driver, a network mount): the daemon says so, counts it, tells the
    sinks, and sends no WATCHDOG=1, so systemd restarts it; frames again make it connected."""
    import json

    from mcap.reader import make_reader
    from test_daemon import status_now, wait_for

    from rams_daemon.recording import messages

    sent = []
    notifier = Notifier(
        environ={"NOTIFY_SOCKET": "/x", "WATCHDOG_USEC": "100000"}, send=lambda m: sent.append((time.monotonic(), m))
    )
    opts = RunOptions(
        "/dev/null",
        dev_overrides(tmp_path) + ['calibration.mode="fixed"', "source.loop=true", "daemon.status_interval_s=0.1"],
        source=f"file:{asset('media', 'vtest.avi')}",
        policy="fixed-nano",
    )
    d = Daemon(opts, effective_config(opts), notifier)
    d.start()
    d.capture.stall_floor_s = 0.5  # the 5 s floor, shortened: 10 of vtest.avi's 0.1 s intervals rule
    source, gate = d.capture.source, threading.Event()
    gate.set()
    real_read = source.read

    def read():
        gate.wait()
        return real_read()

    source.read = read
    runner = threading.Thread(target=d.run)
    runner.start()
    try:
        assert wait_for(lambda: d.controller.frames >= 3, 120)
        gate.clear()  # the next read hangs
        assert wait_for(lambda: status_now(tmp_path / "run").get("source_state") == "stalled", 60)
        st = status_now(tmp_path / "run")
        assert st["source_stalls"] == 1 and st["source_errors"] >= 1
        assert st["source_waiting"].startswith(f"waiting for source file:{asset('media', 'vtest.avi')} (stalled")
        frames = d.controller.frames
        assert wait_for(lambda: time.sleep(1.0) or d.controller.frames == frames, 60)  # the last frame is done
        quiet_from = time.monotonic()
        time.sleep(1.0)
        assert not [t for t, m in sent if m == "WATCHDOG=1" and t > quiet_from]  # systemd's watchdog will fire
        gate.set()
        assert wait_for(lambda: d.controller.frames > frames + 2, 60)
        assert d.capture.state == "connected" and d.capture.stalls == 1
    finally:  # whatever failed, the daemon's thread ends with the test
        gate.set()
        d.stop_event.set()
        runner.join(30)
        d.shutdown()
    events = []
    for path in sorted((tmp_path / "rec").glob("rams-*.mcap")):
        with open(path, "rb") as fh:
            events += [json.loads(m.data) for _, _, m in make_reader(fh).iter_messages(topics=[messages.EVENTS])]
    kinds = [e["kind"] for e in events]
    assert kinds.count("source-stalled") == 1  # the sinks were told once
    (stalled,) = [e for e in events if e["kind"] == "source-stalled"]
    limit = d.capture.stall_after_s()
    assert limit == pytest.approx(1.0) and stalled["detail"]["stall_after_s"] == limit
    assert stalled["detail"]["no_frame_s"] >= limit
    assert "source-connected" in kinds[kinds.index("source-stalled") :]  # and when frames came back
