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
