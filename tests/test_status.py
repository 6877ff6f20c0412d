"""``rams status`` on a status file it did not expect: a clear message and exit 65, never a traceback."""

import subprocess

import pytest

from assets import RAMS

CORRUPT = {
    "truncated JSON": (b'{"state": "running", "fps": 9.', "not valid JSON"),
    "empty file": (b"", "not valid JSON"),
    "not an object": (b"[1, 2, 3]", "expected a JSON object"),
    "binary garbage": (bytes(range(256)) * 4, "not valid JSON"),
    "fps is a string": (b'{"state": "running", "fps": "fast"}', "fps"),
    "recording is a number": (b'{"state": "running", "recording": 5}', "recording"),
    "updated_unix is a string": (b'{"state": "running", "updated_unix": "yesterday"}', "updated_unix"),
    "degraded is a number": (b'{"state": "running", "recording": {"degraded": 28}}', "recording.degraded"),
}


def rams_status(runtime_dir, *extra):
    return subprocess.run(
        RAMS + ["status", "--runtime-dir", str(runtime_dir), *extra], capture_output=True, text=True, timeout=60
    )


@pytest.mark.parametrize("case", sorted(CORRUPT))
def test_corrupt_status_file_is_a_clear_error(tmp_path, case):
    content, reason = CORRUPT[case]
    (tmp_path / "status.json").write_bytes(content)
    res = rams_status(tmp_path)
    assert res.returncode == 65, res.stderr  # EX_DATAERR; before: a traceback and 1
    assert "Traceback" not in res.stderr
    (line,) = res.stderr.strip().splitlines()
    assert str(tmp_path / "status.json") in line and reason in line


def test_status_file_that_is_a_directory(tmp_path):
    (tmp_path / "status.json").mkdir()
    res = rams_status(tmp_path)
    assert res.returncode == 65 and "Traceback" not in res.stderr and "status.json" in res.stderr


def test_status_file_written_by_the_daemon_still_formats(tmp_path):
    from rams_daemon.status import format_status, read_status, write_status

    write_status(
        tmp_path,
        {
            "state": "running",
            "tier": "NANO",
            "fps": 3.0,
            "R": None,
            "recording": {"file": None, "degraded": "OSError: No space left on device"},
        },
    )
    text = format_status(read_status(tmp_path))
    assert "NANO" in text and "DEGRADED: OSError" in text
    assert rams_status(tmp_path, "--json").returncode == 0


@pytest.mark.slow
def test_after_a_stop_status_shows_the_closed_file_and_the_tier_mix_and_the_stop_event_the_final_counts(tmp_path):
    import json

    from mcap.reader import make_reader

    from assets import asset, dev_sets

    run = subprocess.run(
        RAMS
        + ["run", "--config", "/dev/null", *dev_sets(tmp_path, "source.realtime=false", "policy.name='fixed-small'")]
        + ["--source", f"dir:{asset('data', 'kitti_object', 'training', 'image_2')}", "--max-frames", "6"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr[-2000:]
    res = rams_status(tmp_path / "run")
    status = json.loads((tmp_path / "run" / "status.json").read_text())
    closed = status["recording"]["file"]
    size = (tmp_path / "rec" / closed.rsplit("/", 1)[1]).stat().st_size
    assert status["state"] == "stopped" and status["recording"]["bytes"] == size > 0
    assert f"{closed} ({size / 1024:.1f} KiB)" in res.stdout
    assert "tiers:      SMALL 6 (100%)" in res.stdout and "{" not in res.stdout
    with open(closed, "rb") as fh:
        events = [json.loads(m.data) for _, ch, m in make_reader(fh).iter_messages() if ch.topic == "/rams/events"]
    stop = next(e["detail"] for e in events if e["kind"] == "stop")
    assert stop == {
        "frames": 6,
        "tier_counts": {"SMALL": 6},
        "switches": status["switches"],
        "stalls": status["stalls"],
        "dropped": status["dropped"],
        "frame_errors": 0,
    }
    assert "R_idle not measured" not in run.stdout and "nan" not in run.stdout
