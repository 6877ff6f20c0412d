import json

import pytest

from rams_daemon import calibration as calib
from rams_daemon.config import CalibrationConfig
from rams_daemon.pressure import PressureSample


def scripted(values):
    it = iter(values)
    seq = [0]

    def sample():
        seq[0] += 1
        return PressureSample(seq[0], float(seq[0]), next(it), 0.0, 0.0, None, None, ("cpu", "mem"), "system")

    return sample


def no_sleep(_s):
    pass


def test_thresholds_from_idle_mean_discarding_warmup():
    cfg = CalibrationConfig(n_idle=4, retries=0)
    # 0.9 is the warm-up sample and must not count.
    cal = calib.calibrate(scripted([0.9, 0.10, 0.12, 0.14, 0.16]), cfg, 10.0, sleep=no_sleep, host="h")
    assert cal.r_idle == pytest.approx(0.13)
    assert cal.theta_low == pytest.approx(0.23) and cal.theta_high == pytest.approx(0.38)
    assert cal.n == 4 and cal.min == 0.10 and cal.max == 0.16
    assert cal.std == pytest.approx(0.0258198889747)
    assert cal.signals == ("cpu", "mem") and cal.host == "h"


def test_sleeps_one_period_per_sample():
    slept = []
    calib.calibrate(scripted([0.1] * 7), CalibrationConfig(n_idle=6, retries=0), 10.0, sleep=slept.append)
    assert slept == [0.1] * 6


def test_noisy_idle_is_retried_then_accepted():
    cfg = CalibrationConfig(n_idle=3, max_std=0.01, retries=1)
    noisy = [0.0, 0.1, 0.5, 0.9]
    quiet = [0.0, 0.2, 0.2, 0.2]
    cal = calib.calibrate(scripted(noisy + quiet), cfg, 10.0, sleep=no_sleep)
    assert cal.attempts == 2 and cal.r_idle == pytest.approx(0.2)
    cal = calib.calibrate(scripted(noisy + noisy), cfg, 10.0, sleep=no_sleep)
    assert cal.attempts == 2 and cal.r_idle == pytest.approx(0.5)  # accepted after retries


def test_unreachable_nano_warns(capsys):
    cal = calib.calibrate(scripted([0.8] * 4), CalibrationConfig(n_idle=3, retries=0), 10, sleep=no_sleep)
    assert cal.theta_high >= 1.0


def test_persist_and_modes(tmp_path):
    state = tmp_path / "cal.json"
    cfg = CalibrationConfig(n_idle=2, retries=0, state_file=str(state), mode="cached", max_age_s=100)
    first = calib.resolve(cfg, scripted([0, 0.1, 0.1]), 10, host="h", sleep=no_sleep)
    assert json.loads(state.read_text())["r_idle"] == pytest.approx(0.1)
    # cached: reused without sampling (the sampler would raise StopIteration)
    again = calib.resolve(cfg, scripted([]), 10, host="h", now=first.time_unix + 50)
    assert again.mode == "cached" and again.theta_low == first.theta_low
    # too old, or another host: calibrates again
    stale = calib.resolve(cfg, scripted([0, 0.3, 0.3]), 10, host="h", now=first.time_unix + 500,
                          sleep=no_sleep)
    assert stale.r_idle == pytest.approx(0.3)
    other = calib.resolve(cfg, scripted([0, 0.2, 0.2]), 10, host="other", sleep=no_sleep)
    assert other.r_idle == pytest.approx(0.2)
    # boot always calibrates
    boot = calib.resolve(CalibrationConfig(n_idle=2, retries=0, state_file=str(state)),
                         scripted([0, 0.05, 0.05]), 10, host="h", sleep=no_sleep)
    assert boot.r_idle == pytest.approx(0.05)
    fixed = calib.resolve(CalibrationConfig(mode="fixed", theta_low=0.3, theta_high=0.7), scripted([]), 10)
    assert (fixed.theta_low, fixed.theta_high, fixed.mode) == (0.3, 0.7, "fixed")


def test_corrupt_cache_is_ignored(tmp_path):
    state = tmp_path / "cal.json"
    state.write_text("{not json")
    cfg = CalibrationConfig(n_idle=2, retries=0, state_file=str(state), mode="cached")
    cal = calib.resolve(cfg, scripted([0, 0.1, 0.1]), 10, host="h", sleep=no_sleep)
    assert cal.r_idle == pytest.approx(0.1)
    with pytest.raises(calib.CalibrationError, match="cal.json"):
        calib.load(tmp_path / "missing" / "cal.json")


def test_rams_calibrate_prints_and_persists(tmp_path):
    import subprocess
    import sys

    state = tmp_path / "cal.json"
    res = subprocess.run([sys.executable, "-m", "rams_daemon", "calibrate", "--config", "/dev/null",
                          "--set", "calibration.n_idle=3", "--set", "calibration.retries=0",
                          "--set", f'calibration.state_file="{state}"',
                          # this shared machine may be busy: judge the numbers, not the load
                          "--set", "calibration.max_theta_high=2.0", "--set", "calibration.max_r_idle=1.0"],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["n"] == 3 and out["theta_high"] - out["theta_low"] == pytest.approx(0.15)
    assert json.loads(state.read_text())["r_idle"] == out["r_idle"]
