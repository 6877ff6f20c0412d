"""What results.md says it ran on: the commit, the calibration in force (never a busy one unless
forced, and then stamped), and the SWAS weights. Samples are injected: no real load."""

import json
import subprocess

import pytest

from assets import REPO, asset
from scripted_pressure import no_sleep, scripted

from rams_daemon import calibration as calib
from rams_daemon.config import CalibrationConfig, Config, load_config
from rams_daemon.errors import DataError, NoInputError
from rams_daemon.experiments import provenance
from rams_daemon.experiments.provenance import choose_calibration, source_commit, weights, weights_sentence
from rams_daemon.experiments.suite import header

CFG = load_config("/dev/null")  # max_theta_high 0.95, max_r_idle 0.75, deltas 0.10 / 0.25
LOADED = [0.767] * 4  # what the audit's loaded host measured: theta 0.867 / 1.017


def test_a_busy_measurement_is_refused_with_exit_75_and_the_way_out():
    with pytest.raises(calib.CalibrationBusy) as err:
        choose_calibration(CFG, 3, sample=scripted(LOADED), sleep=no_sleep)
    text = str(err.value)
    assert err.value.exit_code == 75 and err.value.calibration.r_idle == pytest.approx(0.767)
    assert "measured at the start of this run (3 samples at 10 Hz" in text
    assert "the device is busy (theta_high 1.017 >= max_theta_high 0.95)" in text
    assert "--r-idle X or --calibration FILE" in text and "--force" in text


def test_an_idle_measurement_is_used_and_said_so():
    chosen = choose_calibration(CFG, 3, sample=scripted([0.5, 0.04, 0.05, 0.06]), sleep=no_sleep)
    assert chosen.busy is None and chosen.cal.mode == "measured"
    assert chosen.cal.r_idle == pytest.approx(0.05) and chosen.cal.theta_high == pytest.approx(0.30)
    assert chosen.source.startswith("measured at the start of this run (3 samples at 10 Hz, std 0.010")


def test_forced_busy_calibration_is_used_and_stamped_at_the_top():
    chosen = choose_calibration(CFG, 3, sample=scripted(LOADED), sleep=no_sleep, force=True)
    assert chosen.cal.mode == "forced" and chosen.busy == "theta_high 1.017 >= max_theta_high 0.95"
    head = header(
        command="rams-experiments --force",
        seconds=1.0,
        load_start="3.00 / 2.00 / 1.00",
        load_end="4.00 / 3.00 / 2.00",
        commit="0123456789ab +uncommitted changes",
        chosen=chosen,
        cfg=CFG,
        quick=False,
    )
    lines = head.splitlines()
    assert lines[0] == "# Results (generated)"
    assert lines[2].startswith("> **FORCED CALIBRATION, NOT FOR CITING") and chosen.busy in lines[2]
    assert "Calibration in force: R_idle 0.767, thresholds 0.867 / 1.017 (cpu_source = external), measured" in head
    assert "Load average (1 / 5 / 15 min): 3.00 / 2.00 / 1.00 at the start, 4.00 / 3.00 / 2.00 at the end" in head
    assert "from commit 0123456789ab +uncommitted changes" in head
    quiet = choose_calibration(CFG, 3, r_idle=0.05)
    assert "FORCED" not in header(
        command="", seconds=1.0, load_start="", load_end="", commit="x", chosen=quiet, cfg=CFG, quick=False
    )


def test_r_idle_from_the_command_line_uses_the_configs_deltas_and_the_same_rule():
    chosen = choose_calibration(CFG, 3, r_idle=0.05)
    assert (chosen.cal.theta_low, chosen.cal.theta_high) == pytest.approx((0.15, 0.30))
    assert chosen.cal.mode == "given" and chosen.source.startswith("given on the command line (--r-idle 0.05)")
    with pytest.raises(calib.CalibrationBusy, match="R_idle 0.760 >= max_r_idle 0.75"):
        choose_calibration(Config(calibration=CalibrationConfig(delta_high=0.15)), 3, r_idle=0.76)
    assert choose_calibration(CFG, 3, r_idle=0.8, force=True).cal.mode == "forced"


def test_a_recorded_calibration_file_is_read_and_checked(tmp_path):
    three = CalibrationConfig(n_idle=3)
    good = calib.calibrate(scripted([0.5, 0.04, 0.06, 0.05]), three, 10, sleep=no_sleep)
    path = tmp_path / "calibration.json"
    calib.save(good, path)
    chosen = choose_calibration(CFG, 3, path=path)
    assert chosen.cal == good and chosen.busy is None
    assert chosen.source.startswith(f"read from {path} (mode measured, 3 samples, std 0.010, host ")
    forced = calib.vet(calib.calibrate(scripted(LOADED), three, 10, sleep=no_sleep), three, force=True)
    calib.save(forced, path)  # `rams calibrate --force` on a loaded host: still busy for the experiments
    with pytest.raises(calib.CalibrationBusy, match="read from .*: refused, the device is busy"):
        choose_calibration(CFG, 3, path=path)
    calib.save(calib.fixed_calibration(CFG.calibration), path)
    with pytest.raises(DataError, match="holds no R_idle") as err:
        choose_calibration(CFG, 3, path=path)
    assert err.value.exit_code == 65
    path.write_text(json.dumps({"r_idle": 0.1}))
    with pytest.raises(DataError, match="invalid calibration: theta_low: missing"):
        choose_calibration(CFG, 3, path=path)
    with pytest.raises(NoInputError) as missing:
        choose_calibration(CFG, 3, path=tmp_path / "none.json")
    assert missing.value.exit_code == 66


def git(root, *args):
    subprocess.run(
        ["git", "-C", str(root), "-c", "user.name=t", "-c", "user.email=t@example.org", *args],
        check=True,
        capture_output=True,
    )


def test_the_commit_stamp_counts_untracked_and_changed_files_but_not_the_runs_outputs(tmp_path):
    git(tmp_path, "init", "-q")
    (tmp_path / "a.py").write_text("x = 1\n")
    git(tmp_path, "add", "a.py")
    git(tmp_path, "commit", "-q", "-m", "one")
    clean = source_commit(tmp_path)
    assert len(clean) == 12 and "+" not in clean
    (tmp_path / "docs" / "img").mkdir(parents=True)
    (tmp_path / "docs" / "results.md").write_text("generated\n")
    (tmp_path / "docs" / "img" / "plot.png").write_bytes(b"png")
    assert source_commit(tmp_path) == clean  # what the run writes is not a change of the source
    (tmp_path / "new_module.py").write_text("y = 2\n")  # untracked source
    assert source_commit(tmp_path) == clean + " +uncommitted changes"
    (tmp_path / "new_module.py").unlink()
    (tmp_path / "a.py").write_text("x = 2\n")
    assert source_commit(tmp_path) == clean + " +uncommitted changes"
    assert source_commit(tmp_path.parent / "nowhere") == "unknown (not a git checkout)"


def test_the_weights_say_where_each_came_from(tmp_path):
    found = weights(CFG)
    assert [(t, a) for t, a, _ in found] == [("NANO", 0.286), ("SMALL", 0.319), ("MEDIUM", 0.356)]
    assert {w for _, _, w in found} == {
        "the built-in default: mAP50 measured by `rams models profile`, etc/tier-accuracy.json"
    }
    assert weights_sentence(found).startswith("NANO 0.286, SMALL 0.319, MEDIUM 0.356 (the built-in default")
    mixed = weights(load_config("/dev/null", ["models.nano.accuracy=0.3"]))
    assert mixed[0][2] == "models.nano.accuracy in the configuration" and mixed[1][2].startswith("the built-in")
    shipped = REPO / "etc" / "tier-accuracy.json"
    from_file = weights(load_config("/dev/null", [f'models.accuracy_file="{shipped}"']))
    assert {w for _, _, w in from_file} == {f"models.accuracy_file ({shipped})"}
    # a checkout without the shipped measurement names the default alone
    assert weights(CFG, root=tmp_path)[0][2] == "the built-in default"


def test_rams_experiments_on_a_busy_device_exits_75_and_writes_nothing(monkeypatch, capsys, tmp_path):
    asset("models")
    from rams_daemon.experiments import __main__ as experiments_main
    from rams_daemon.experiments import suite

    class BusySampler:
        def __init__(self, _cfg):
            self.sample = scripted(LOADED * 3)

    monkeypatch.setattr(suite, "PressureSampler", BusySampler)
    monkeypatch.setattr("rams_daemon.logsetup.configure", lambda *a, **k: None)  # the session's logging stays
    out = tmp_path / "docs" / "results.md"
    assert experiments_main.main(["--quick", "--out", str(out)]) == 75
    err = capsys.readouterr().err
    assert "error: calibration measured at the start of this run" in err and "device is busy" in err
    assert not out.exists() and not (tmp_path / "docs" / "img").exists()


def test_an_r_idle_outside_the_unit_interval_is_a_usage_error(capsys):
    from rams_daemon.experiments import __main__ as experiments_main

    with pytest.raises(SystemExit) as exc:
        experiments_main.main(["--r-idle", "1.5"])
    assert exc.value.code != 0 and "expected a number in [0, 1], got '1.5'" in capsys.readouterr().err
    assert provenance.HINT.startswith(": stop the load and retry")
