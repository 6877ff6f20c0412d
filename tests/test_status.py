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
