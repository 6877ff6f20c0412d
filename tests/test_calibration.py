import json

import pytest

from assets import RAMS
from scripted_pressure import no_sleep, scripted

from rams_daemon import calibration as calib
from rams_daemon.config import CalibrationConfig
from rams_daemon.pressure import PressureSample


def test_thresholds_from_idle_mean_discarding_warmup():
    cfg = CalibrationConfig(n_idle=4, retries=0)
    # 0.9 is the warm-up sample and must not count.
    cal = calib.calibrate(scripted([0.9, 0.10, 0.12, 0.14, 0.16]), cfg, 10.0, sleep=no_sleep, host="h")
    assert cal.r_idle == pytest.approx(0.13)
    assert cal.theta_low == pytest.approx(0.23) and cal.theta_high == pytest.approx(0.38)
    assert cal.n == 4 and cal.min == 0.10 and cal.max == 0.16
    assert cal.std == pytest.approx(0.0258198889747)
    assert cal.signals == ("cpu", "mem") and cal.host == "h"


def test_r_idle_is_the_mean_of_skewed_samples_not_their_median():
    """Skewed idle samples (one spike among quiet ones) tell the mean (eq. cal) from the median."""
    cfg = CalibrationConfig(n_idle=5, retries=0, max_std=1.0)
    cal = calib.calibrate(scripted([0.9, 0.10, 0.10, 0.10, 0.10, 0.60]), cfg, 10.0, sleep=no_sleep, host="h")
    assert cal.r_idle == pytest.approx(0.2)  # the median would be 0.10
    assert (cal.theta_low, cal.theta_high) == (pytest.approx(0.3), pytest.approx(0.45))


def test_vet_passes_an_idle_result_refuses_a_busy_one_and_marks_a_forced_one():
    cfg = CalibrationConfig(n_idle=3, retries=0)
    idle = calib.calibrate(scripted([0.0, 0.1, 0.1, 0.1]), cfg, 10.0, sleep=no_sleep, host="h")
    assert calib.vet(idle, cfg) is idle and calib.vet(idle, cfg, force=True) is idle
    busy = calib.calibrate(scripted([0.0, 0.8, 0.8, 0.8]), cfg, 10.0, sleep=no_sleep, host="h")
    with pytest.raises(calib.CalibrationBusy) as err:
        calib.vet(busy, cfg)
    assert err.value.exit_code == 75 and err.value.calibration is busy
    assert err.value.reason == "theta_high 1.050 >= max_theta_high 0.95"
    assert str(err.value) == "result refused, the device is busy (theta_high 1.050 >= max_theta_high 0.95)"
    forced = calib.vet(busy, cfg, force=True)
    assert forced.mode == "forced" and forced.r_idle == busy.r_idle and forced.theta_high == busy.theta_high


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


def test_unreachable_nano_warns(tmp_path):
    """An idle of 0.8 puts theta_high past 1 (NANO unreachable): a warning, and fallback thresholds."""
    from structlog.testing import capture_logs

    cfg = CalibrationConfig(n_idle=3, retries=0, mode="boot", state_file=str(tmp_path / "cal.json"))
    with capture_logs() as logs:
        cal = calib.resolve(cfg, scripted([0.8] * 4), 10, host="h", sleep=no_sleep)
    warnings = [e for e in logs if e["log_level"] == "warning"]
    assert len(warnings) == 1 and "NANO would be unreachable" in warnings[0]["event"], logs
    assert warnings[0]["theta_high"] == pytest.approx(1.05) and warnings[0]["kept"] == "fallback"
    assert cal.mode == "fallback" and (cal.theta_low, cal.theta_high) == (cfg.theta_low, cfg.theta_high)
    assert cal.rejected["theta_high"] == pytest.approx(1.05)
    assert not (tmp_path / "cal.json").exists()  # a busy measurement is not saved


def test_persist_and_modes(tmp_path):
    state = tmp_path / "cal.json"
    cfg = CalibrationConfig(n_idle=2, retries=0, state_file=str(state), mode="cached", max_age_s=100)
    first = calib.resolve(cfg, scripted([0, 0.1, 0.1]), 10, host="h", sleep=no_sleep)
    assert json.loads(state.read_text())["r_idle"] == pytest.approx(0.1)
    # cached: reused without sampling (the sampler would raise StopIteration)
    again = calib.resolve(cfg, scripted([]), 10, host="h", now=first.time_unix + 50)
    assert again.mode == "cached" and again.theta_low == first.theta_low
    # too old, or another host: calibrates again
    stale = calib.resolve(cfg, scripted([0, 0.3, 0.3]), 10, host="h", now=first.time_unix + 500, sleep=no_sleep)
    assert stale.r_idle == pytest.approx(0.3)
    other = calib.resolve(cfg, scripted([0, 0.2, 0.2]), 10, host="other", sleep=no_sleep)
    assert other.r_idle == pytest.approx(0.2)
    # boot always calibrates
    boot = calib.resolve(
        CalibrationConfig(n_idle=2, retries=0, state_file=str(state)),
        scripted([0, 0.05, 0.05]),
        10,
        host="h",
        sleep=no_sleep,
    )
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

    state = tmp_path / "cal.json"
    res = subprocess.run(
        [
            *RAMS,
            "calibrate",
            "--config",
            "/dev/null",
            "--set",
            "calibration.n_idle=3",
            "--set",
            "calibration.retries=0",
            "--set",
            f'calibration.state_file="{state}"',
            # this shared machine may be busy: judge the numbers, not the load
            "--set",
            "calibration.max_theta_high=2.0",
            "--set",
            "calibration.max_r_idle=1.0",
        ],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["n"] == 3 and out["theta_high"] - out["theta_low"] == pytest.approx(0.15)
    assert json.loads(state.read_text())["r_idle"] == out["r_idle"]


# ---------------------------------------------------------------- values read back


def _good(**over):
    return {
        "r_idle": 0.1,
        "theta_low": 0.2,
        "theta_high": 0.35,
        "n": 60,
        "std": 0.01,
        "min": 0.09,
        "max": 0.12,
        "host": "h",
        "time_unix": 1000.0,
        "signals": ["cpu", "mem"],
        "mode": "measured",
        "attempts": 1,
        **over,
    }


BAD_STATES = {
    "inverted": json.dumps(_good(theta_low=0.9, theta_high=0.3)),
    "negative": json.dumps(_good(theta_low=0.9, theta_high=-3)),
    "NaN threshold": json.dumps(_good(theta_high=float("nan"))),
    "Infinity": json.dumps(_good(theta_low=float("inf"))),
    "string thresholds": json.dumps(_good(theta_low="0.2", theta_high="0.35")),
    "bool threshold": json.dumps(_good(theta_high=True)),
    "missing threshold": json.dumps({k: v for k, v in _good().items() if k != "theta_high"}),
    "list signals of numbers": json.dumps(_good(signals=[1, 2])),
    "giant n": json.dumps(_good()).replace('"n": 60', '"n": ' + "9" * 5000),
    "deep nesting": '{"theta_low": ' + "[" * 5000 + "]" * 5000 + "}",
    "not an object": "[0.2, 0.35]",
    "not JSON": "{not json",
    "binary": "\udcff\udcfe",
    "empty": "",
}


@pytest.mark.parametrize("content", BAD_STATES.values(), ids=BAD_STATES.keys())
def test_a_bad_state_file_is_ignored_with_a_warning_and_recalibration(tmp_path, content):
    state = tmp_path / "cal.json"
    state.write_bytes(content.encode("utf-8", "surrogateescape"))
    cfg = CalibrationConfig(n_idle=2, retries=0, state_file=str(state), mode="cached")
    with pytest.raises(calib.CalibrationError, match="cal.json"):
        calib.load(state)
    cal = calib.resolve(cfg, scripted([0, 0.1, 0.1]), 10, host="h", now=1001.0, sleep=no_sleep)
    assert cal.mode == "measured" and cal.theta_low == pytest.approx(0.2)  # sampled, not the file
    assert calib.load(state) == cal  # the bad file is replaced by the new result


def test_load_names_the_bad_field():
    with pytest.raises(calib.CalibrationError, match=r"theta_low: expected a number, got str '0.2'"):
        calib.Calibration.from_dict(_good(theta_low="0.2"), "cal.json")
    with pytest.raises(calib.CalibrationError, match=r"theta_high: must be above theta_low \(0.9\), got 0.3"):
        calib.Calibration.from_dict(_good(theta_low=0.9, theta_high=0.3), "cal.json")
    with pytest.raises(calib.CalibrationError, match=r"theta_high: -3.0 is out of range"):
        calib.Calibration.from_dict(_good(theta_low=0.9, theta_high=-3), "cal.json")
    with pytest.raises(calib.CalibrationError, match=r"theta_high: expected a finite number, got nan"):
        calib.Calibration.from_dict(_good(theta_high=float("nan")), "cal.json")


def test_extra_keys_are_ignored_and_null_measurements_read_back():
    cal = calib.Calibration.from_dict(
        {**_good(r_idle=None, min=None, max=None), "schema_version": 1, "added_in_a_later_version": {"x": 1}}
    )
    assert cal.theta_high == 0.35 and cal.r_idle != cal.r_idle  # NaN in memory, null on disk


def test_state_file_that_is_a_fifo_or_device_is_ignored_not_read(tmp_path):
    import os

    fifo = tmp_path / "cal.json"
    os.mkfifo(fifo)
    cfg = CalibrationConfig(n_idle=2, retries=0, state_file=str(fifo), mode="cached")
    with pytest.raises(calib.CalibrationError, match="is a FIFO"):
        calib.load(fifo)
    link = tmp_path / "link.json"
    link.symlink_to("/dev/urandom")
    with pytest.raises(calib.CalibrationError, match="is a device"):
        calib.load(link)
    assert calib.previous_result(cfg, "h") is None


def _trace(tmp_path, calibration):
    from rams_daemon.config import RecordingConfig
    from rams_daemon.recording import Recorder, messages

    rec = Recorder(
        RecordingConfig(dir=str(tmp_path / "d")), header=lambda: {messages.CALIBRATION: dict(calibration)}
    ).open()
    for i in range(20):
        rec.pressure(PressureSample(i + 1, 100 + i * 0.1, 0.5, 0.5, 0.2, None, None, ("cpu",), "system"))
    return rec.close()


def test_trace_with_inverted_thresholds_is_not_used(tmp_path):
    from rams_daemon.replay.pressure import TracePressure

    trace = TracePressure(_trace(tmp_path, _good(theta_low=0.9, theta_high=-3)), clock=lambda: 0.0)
    assert trace.calibration is None and len(trace.samples) == 20
    assert "theta_high: -3.0 is out of range" in trace.calibration_problem
    assert "/rams/calibration" in trace.calibration_problem


def test_trace_with_an_extra_calibration_key_is_used(tmp_path):
    from rams_daemon.replay.pressure import TracePressure

    trace = TracePressure(_trace(tmp_path, {**_good(), "gpu_idle": 0.3}), clock=lambda: 0.0)
    assert trace.calibration_problem is None
    assert calib.Calibration.from_dict(trace.calibration) == calib.Calibration.from_dict(_good())


@pytest.mark.slow
def test_replay_of_bad_and_extended_traces(tmp_path, library):
    from mcap.reader import make_reader

    from assets import asset, dev_overrides

    from rams_daemon.config import load_config
    from rams_daemon.recording import messages
    from rams_daemon.replay import open_input, replay

    cfg = load_config("/dev/null", dev_overrides(tmp_path))
    frames = asset("data", "kitti_object", "training", "image_2")
    for name, cal, want in [
        ("bad", _good(theta_low=0.9, theta_high=-3), (0.1, 0.25)),  # --r-idle 0 + deltas
        ("extra", {**_good(), "gpu_idle": 0.3}, (0.2, 0.35)),
    ]:
        out = tmp_path / f"{name}.mcap"
        replay(
            open_input(frames),
            cfg,
            out=out,
            library=library,
            pressure=f"trace:{_trace(tmp_path / name, cal)}",
            r_idle=0.0,
            max_frames=2,
            progress=False,
        )
        with open(out, "rb") as fh:
            recorded = [
                json.loads(m.data) for _s, ch, m in make_reader(fh).iter_messages() if ch.topic == messages.CALIBRATION
            ]
        assert (recorded[0]["theta_low"], recorded[0]["theta_high"]) == pytest.approx(want)


# ---------------------------------------------------------------- no NaN in JSON


def test_fixed_mode_leaves_the_unmeasured_values_out_not_nan(tmp_path):
    from mcap.reader import make_reader

    from rams_daemon.config import RecordingConfig
    from rams_daemon.recording import Recorder, messages
    from rams_daemon.recording.writer import encode

    cal = calib.fixed_calibration(CalibrationConfig(mode="fixed"), host="h")
    d = cal.to_dict()
    assert (d["r_idle"], d["min"], d["max"]) == (None, None, None)
    rec = Recorder(RecordingConfig(dir=str(tmp_path)), header=lambda: {messages.CALIBRATION: cal.to_dict()}).open()
    with open(rec.close(), "rb") as fh:
        raw = [m.data for _s, ch, m in make_reader(fh).iter_messages() if ch.topic == messages.CALIBRATION]

    def refuse(name):
        raise AssertionError(f"{name} is not JSON")

    assert "r_idle" not in json.loads(raw[0], parse_constant=refuse)
    assert encode({"R": float("nan")}) == b"{}"  # the recorder never writes invalid JSON


def test_state_file_never_holds_nan(tmp_path):
    cal = calib.accept(
        calib.calibrate(scripted([0.9] * 3), CalibrationConfig(n_idle=2, retries=0), 10, sleep=no_sleep, host="h"),
        CalibrationConfig(),
        None,
    )
    assert cal.mode == "fallback" and cal.rejected["kept"] == "fallback"
    calib.save(cal, tmp_path / "cal.json")
    assert "NaN" not in (tmp_path / "cal.json").read_text()


# ---------------------------------------------------------------- planted temporaries


def test_state_writer_does_not_follow_a_planted_tmp_symlink(tmp_path):
    import os
    import stat

    victim = tmp_path / "victim"
    victim.write_text("precious")
    state = tmp_path / "cal.json"
    (tmp_path / "cal.json.tmp").symlink_to(victim)
    cal = calib.calibrate(scripted([0, 0.1, 0.1]), CalibrationConfig(n_idle=2, retries=0), 10, sleep=no_sleep, host="h")
    calib.save(cal, state)
    assert victim.read_text() == "precious"
    assert calib.load(state) == cal and not state.is_symlink()
    assert stat.S_IMODE(os.stat(state).st_mode) == 0o644
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cal.json", "cal.json.tmp", "victim"]


def test_status_writer_does_not_follow_a_planted_tmp_symlink(tmp_path):
    import os

    from rams_daemon.status import read_status, write_status

    victim = tmp_path / "victim"
    victim.write_text("precious")
    run = tmp_path / "run"
    run.mkdir()
    (run / f".status.json.{os.getpid()}.tmp").symlink_to(victim)  # the old, predictable name
    (run / "status.json.tmp").symlink_to(victim)
    write_status(run, {"state": "running"})
    assert victim.read_text() == "precious" and read_status(run)["state"] == "running"
    assert len(list(run.iterdir())) == 3  # no temporary left behind


def test_failed_write_leaves_no_temporary(tmp_path):
    from rams_daemon.atomicfile import write_atomic

    (tmp_path / "target").mkdir()  # os.replace cannot put a file over a directory
    with pytest.raises(OSError):
        write_atomic(tmp_path / "target", b"x")
    assert [p.name for p in tmp_path.iterdir()] == ["target"]


# ---------------------------------------------------------------- once per host, never from a busy device

BUSY = [0.80] * 4  # R_idle 0.8: theta_high 1.05 >= 0.95 and R_idle >= 0.75
IDLE = [0.10] * 4


def _cfg(tmp_path, **kw):
    return CalibrationConfig(n_idle=3, retries=0, state_file=str(tmp_path / "cal.json"), **kw)


def test_default_is_cached_forever_and_busy_limits():
    cfg = CalibrationConfig()
    assert (cfg.mode, cfg.max_age_s, cfg.max_theta_high, cfg.max_r_idle) == ("cached", 0.0, 0.95, 0.75)


def test_busy_result_is_refused_and_the_previous_kept(tmp_path, capsys):
    cfg = _cfg(tmp_path, mode="boot")
    first = calib.resolve(cfg, scripted(IDLE), 10, host="h", sleep=no_sleep)
    assert first.mode == "measured" and first.rejected is None
    saved = (tmp_path / "cal.json").read_text()
    busy = calib.resolve(cfg, scripted(BUSY), 10, host="h", sleep=no_sleep)
    assert (busy.theta_low, busy.theta_high, busy.mode) == (first.theta_low, first.theta_high, "cached")
    assert busy.rejected["kept"] == "previous"
    assert busy.rejected["r_idle"] == pytest.approx(0.8) and busy.rejected["theta_high"] == pytest.approx(1.05)
    assert busy.rejected["reason"] == "theta_high 1.050 >= max_theta_high 0.95"
    assert (tmp_path / "cal.json").read_text() == saved  # the busy numbers are never persisted


def test_high_idle_alone_is_refused(tmp_path):
    cfg = _cfg(tmp_path, mode="boot", delta_high=0.15)  # theta_high 0.92 < 0.95, but R_idle 0.77
    cal = calib.resolve(cfg, scripted([0.77] * 4), 10, host="h", sleep=no_sleep)
    assert cal.mode == "fallback" and cal.rejected["reason"] == "R_idle 0.770 >= max_r_idle 0.75"


def test_first_boot_busy_uses_the_fallback_thresholds(tmp_path):
    cfg = _cfg(tmp_path, theta_low=0.3, theta_high=0.7)
    cal = calib.resolve(cfg, scripted(BUSY), 10, host="h", sleep=no_sleep)
    assert (cal.theta_low, cal.theta_high, cal.mode) == (0.3, 0.7, "fallback")
    assert cal.rejected["kept"] == "fallback" and cal.rejected["theta_high_in_force"] == 0.7
    assert not (tmp_path / "cal.json").exists()
    # the next start (device idle now) calibrates, since no valid result exists yet
    again = calib.resolve(cfg, scripted(IDLE), 10, host="h", sleep=no_sleep)
    assert again.mode == "measured" and again.theta_high == pytest.approx(0.35)


def test_cached_result_is_reused_across_restarts_without_expiry(tmp_path):
    cfg = _cfg(tmp_path)  # the default mode, cached, max_age_s 0
    first = calib.resolve(cfg, scripted(IDLE), 10, host="h", sleep=no_sleep)
    ten_years = first.time_unix + 10 * 365 * 86400
    again = calib.resolve(cfg, scripted([]), 10, host="h", now=ten_years)  # sampling would raise
    assert (again.theta_low, again.theta_high, again.mode) == (first.theta_low, first.theta_high, "cached")


def test_a_saved_busy_result_from_older_versions_is_not_reused(tmp_path):
    cfg = _cfg(tmp_path)
    (tmp_path / "cal.json").write_text(json.dumps(_good(r_idle=0.75, theta_low=0.85, theta_high=1.0)))
    cal = calib.resolve(cfg, scripted(IDLE), 10, host="h", sleep=no_sleep)
    assert cal.mode == "measured" and cal.theta_high == pytest.approx(0.35)


class _FakeSampler:
    """Stands in for PressureSampler in `rams calibrate`: scripted samples, no psutil."""

    values: list = []

    def __init__(self, _cfg):
        self.sample = scripted(list(self.values))


def _calibrate(monkeypatch, capsys, tmp_path, values, *extra):
    import rams_daemon.cli
    import rams_daemon.pressure
    from rams_daemon.cli import main

    # logging stays on the session's stream (capsys's stream is closed after this test)
    monkeypatch.setattr(rams_daemon.cli, "_setup_logging", lambda *a: None)
    monkeypatch.setattr(_FakeSampler, "values", values)
    monkeypatch.setattr(rams_daemon.pressure, "PressureSampler", _FakeSampler)
    monkeypatch.setattr(calib.time, "sleep", no_sleep)
    rc = main(
        [
            "calibrate",
            "--config",
            "/dev/null",
            "--set",
            "calibration.n_idle=3",
            "--set",
            "calibration.retries=0",
            "--set",
            f'calibration.state_file="{tmp_path / "cal.json"}"',
            *extra,
        ]
    )
    return rc, capsys.readouterr()


def test_rams_calibrate_overwrites_refuses_busy_and_forces(monkeypatch, capsys, tmp_path):
    state = tmp_path / "cal.json"
    state.write_text(json.dumps(_good(host="some-host", r_idle=0.05, theta_low=0.15, theta_high=0.3)))
    rc, _ = _calibrate(monkeypatch, capsys, tmp_path, [0.2] * 4)
    assert rc == 0 and calib.load(state).r_idle == pytest.approx(0.2)  # re-measured on purpose
    rc, out = _calibrate(monkeypatch, capsys, tmp_path, BUSY)
    assert rc == 75 and "device is busy (theta_high 1.050 >= max_theta_high 0.95)" in out.err
    assert calib.load(state).r_idle == pytest.approx(0.2)  # unchanged
    rc, out = _calibrate(monkeypatch, capsys, tmp_path, BUSY, "--force")
    forced = calib.load(state)
    assert rc == 0 and forced.mode == "forced" and forced.r_idle == pytest.approx(0.8)
    # an operator-forced result is then reused by the daemon's cached mode
    reused = calib.resolve(_cfg(tmp_path), scripted([]), 10, host=forced.host)
    assert reused.theta_high == forced.theta_high and reused.rejected is None


@pytest.mark.slow
def test_daemon_records_and_shows_a_rejected_calibration(tmp_path):
    import subprocess

    from mcap.reader import make_reader

    from assets import asset, dev_sets

    args = RAMS + ["run", "--config", "/dev/null", "--max-frames", "3", "--policy", "fixed-nano"]
    args += ["--source", f"dir:{asset('data', 'kitti_object', 'training', 'image_2')}"]
    # any real measurement is "busy" against max_theta_high 0.01: a first boot on a busy device
    args += dev_sets(
        tmp_path,
        "calibration.max_theta_high=0.01",
        "source.realtime=false",
        "calibration.theta_low=0.31",
        "calibration.theta_high=0.61",
    )
    res = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    assert res.stderr.count("calibration rejected") == 1
    events, cals = [], []
    for f in (tmp_path / "rec").glob("rams-*.mcap"):
        with open(f, "rb") as fh:
            for _s, ch, m in make_reader(fh).iter_messages():
                if ch.topic == "/rams/events":
                    events.append(json.loads(m.data))
                elif ch.topic == "/rams/calibration":
                    cals.append(json.loads(m.data))
    rejected = [e["detail"] for e in events if e["kind"] == "calibration-rejected"]
    assert len(rejected) == 1 and rejected[0]["kept"] == "fallback" and rejected[0]["max_theta_high"] == 0.01
    assert rejected[0]["theta_high"] >= 0.25 and rejected[0]["theta_high_in_force"] == 0.61
    assert cals[0]["mode"] == "fallback" and "r_idle" not in cals[0] and cals[0]["theta_high"] == 0.61
    status = json.loads((tmp_path / "run" / "status.json").read_text())
    assert status["calibration_rejected"]["kept"] == "fallback"
    shown = subprocess.run(
        [*RAMS, "status", "--runtime-dir", str(tmp_path / "run")],
        capture_output=True,
        text=True,
    )
    assert "CALIBRATION REJECTED: theta_high" in shown.stdout


def test_trace_skips_bad_samples_and_keeps_the_rest(tmp_path):
    from rams_daemon.config import RecordingConfig
    from rams_daemon.recording import Recorder, messages
    from rams_daemon.replay.pressure import PressureSpecError, TracePressure, make_pressure

    rec = Recorder(RecordingConfig(dir=str(tmp_path / "d")), header=lambda: {}).open()
    good = PressureSample(1, 100.0, 0.5, 0.5, 0.2, None, None, ("cpu",), "system").to_dict()
    for i, bad in enumerate(
        [{"t": "x"}, {"R": "0.5"}, {"R": 7.0}, {"c": True}, {"seq": None}, {"T": "hot"}, {"available": "cpu"}]
    ):
        rec.write(messages.PRESSURE, {**good, "seq": i + 1, "t": 100.0 + i, **bad})  # 7 bad samples
    rec.write(messages.PRESSURE, {k: v for k, v in good.items() if k != "R"})  # a missing key
    for i in range(5):
        rec.write(messages.PRESSURE, {**good, "seq": 20 + i, "t": 110.0 + i})
    trace = TracePressure(rec.close(), clock=lambda: 0.0)
    assert trace.skipped == 8 and [s.seq for s in trace.samples] == [20, 21, 22, 23, 24]
    for spec in ("const:nan", "const:inf", "const:-0.1", "const:1.5"):
        with pytest.raises(PressureSpecError, match="expected const:<R in"):
            make_pressure(spec, 0.0, 0.5, clock=lambda: 0.0)


def test_rams_calibrate_shows_progress_per_sample_and_attempt(monkeypatch, capsys, tmp_path):
    """In-process with scripted samples that vary, so that both attempts are noisy whatever the host's load."""
    import rams_daemon.cli
    import rams_daemon.pressure
    from rams_daemon.cli import main

    monkeypatch.setattr(rams_daemon.cli, "_setup_logging", lambda *a: None)
    monkeypatch.setattr(rams_daemon.pressure, "PressureSampler", _FakeSampler)
    monkeypatch.setattr(calib.time, "sleep", no_sleep)
    args = ["calibrate", "--config", "/dev/null", "--no-save"]
    for key in ("n_idle=5", "retries=1", "max_std=0.0", "max_theta_high=2.0", "max_r_idle=1.0"):
        args += ["--set", f"calibration.{key}"]  # max_std 0: every attempt counts as noisy, both are shown
    attempt = [0.5, 0.10, 0.12, 0.10, 0.12, 0.10]  # a discarded warm-up, then five samples
    monkeypatch.setattr(_FakeSampler, "values", attempt * 2)
    assert main(args + ["--progress"]) == 0
    err = capsys.readouterr().err
    assert "calibrating: 100%" in err and "5/5" in err and "R=0.100" in err
    assert "calibrating (attempt 2/2): 100%" in err  # before: nothing for the whole 6 s
    monkeypatch.setattr(_FakeSampler, "values", attempt * 2)
    assert main(args) == 0  # not a terminal: no bar by default
    assert "calibrating" not in capsys.readouterr().err
