"""Retention by age: recording.max_age_days, and keep_vru_days for files that hold VRU frames."""

import dataclasses
import os
import time

import pytest

from rams_daemon import load_config
from rams_daemon.config import RecordingConfig, config_from_dict
from rams_daemon.errors import ConfigError
from rams_daemon.recording import Recorder, prepare_dir
from rams_daemon.recording.retention import enforce_retention, vru_frames
from recording.test_safety import rams_file
from recording.test_writer import header, step

DAY = 86400.0


def recorded(directory, vru_flags, age_days):
    """One closed file written by the real Recorder, its frames' ``vru`` as given, ``age_days`` old."""
    rec = Recorder(RecordingConfig(dir=str(directory)), header=header).open()
    for i, vru in enumerate(vru_flags, 1):
        rec.inference(dataclasses.replace(step(i), vru=vru), source="s", capture_ns=i)
    path = rec.close()
    t = time.time() - age_days * DAY
    os.utime(path, (t, t))
    return path


def test_the_recorder_marks_each_file_with_its_vru_frames(tmp_path):
    assert vru_frames(recorded(tmp_path / "a", [True, False, True], 0)) == 2
    assert vru_frames(recorded(tmp_path / "b", [False, False], 0)) == 0
    assert vru_frames(rams_file(tmp_path / "rams-unmarked.mcap")) is None  # recovered or older files


def test_age_deletes_old_files_and_keeps_vru_files_longer(tmp_path):
    plain = recorded(tmp_path, [False] * 3, 10)
    vru = recorded(tmp_path, [False, True], 9)
    unmarked = rams_file(tmp_path / "rams-h-20260101T000000000Z-0009.mcap", age_s=8 * DAY)
    newest = recorded(tmp_path, [False], 8)
    limits = {"max_age_s": 7 * DAY, "keep_vru_s": 30 * DAY}
    res = enforce_retention(tmp_path, 0, 0, protect_s=600, **limits)
    assert [p for p, _ in res.deleted] == [plain] and res.expired == 1  # before: no age limit at all
    assert vru.exists() and unmarked.exists() and newest.exists()
    res = enforce_retention(tmp_path, 0, 0, protect_s=600, now=time.time() + 25 * DAY, **limits)
    assert sorted(p for p, _ in res.deleted) == sorted([vru, unmarked])
    assert newest.exists()  # 33 days old, but the newest closed file is never deleted


def test_age_never_deletes_the_active_or_a_recent_file(tmp_path):
    old = recorded(tmp_path, [False], 10)
    recent = recorded(tmp_path, [False], 300 / DAY)  # closed 5 min ago: inside protect_s
    newest = recorded(tmp_path, [False], 10 / DAY)
    active = tmp_path / "rams-h-20990101T000000000Z-0001.mcap.active"
    active.write_bytes(b"y" * 100)
    os.utime(active, (0, 0))  # 1970: older than any limit
    res = enforce_retention(tmp_path, 0, 0, protect=active, protect_s=600, max_age_s=60.0)
    assert [p for p, _ in res.deleted] == [old]
    assert recent.exists() and newest.exists() and active.exists()


def test_start_up_applies_the_configured_age(tmp_path):
    old = recorded(tmp_path, [False], 5)
    kept = recorded(tmp_path, [True], 5)
    newest = recorded(tmp_path, [False], 0)
    cfg = RecordingConfig(dir=str(tmp_path), max_age_days=2.0, keep_vru_days=14.0)
    prepare_dir(cfg)
    assert not old.exists() and kept.exists() and newest.exists()


@pytest.mark.parametrize("protect_s, deleted", [(600.0, 0), (60.0, 2)])
def test_retention_protects_by_protect_s_not_by_the_rotation_period(tmp_path, protect_s, deleted):
    """Files closed 5 min ago, a 1-byte budget: deleted only once protect_s is below their age,
    whatever max_file_s (the rotation period) is."""
    files = [recorded(tmp_path, [False], 300 / DAY) for _ in range(3)]
    cfg = RecordingConfig(dir=str(tmp_path), budget_bytes=1, max_file_s=3600.0, protect_s=protect_s)
    prepare_dir(cfg)
    assert sum(not f.exists() for f in files) == deleted and files[-1].exists()  # never the newest


def test_config_keys_defaults_and_checks():
    rec = load_config("/dev/null").recording
    assert (rec.max_age_days, rec.keep_vru_days) == (0.0, 0.0)  # off: byte limits only, as before
    with pytest.raises(ConfigError, match="recording.keep_vru_days: needs recording.max_age_days > 0"):
        config_from_dict({"recording": {"keep_vru_days": 30}})
    with pytest.raises(ConfigError, match="recording.keep_vru_days: must be 0 or at least"):
        config_from_dict({"recording": {"max_age_days": 30, "keep_vru_days": 7}})
    with pytest.raises(ConfigError, match="recording.max_age_days"):
        config_from_dict({"recording": {"max_age_days": -1}})
    assert config_from_dict({"recording": {"max_age_days": 7, "keep_vru_days": 30}}).recording.keep_vru_days == 30
