"""Seeded fuzz of ``rams check-config``: every damaged file is exit 78 or 0,
never a traceback; the cases that are invalid whatever else changed are exit 78."""

import os
import subprocess

import pytest

from assets import RAMS
from config_fuzz import cases, pathological

from rams_daemon.cli import main

CASES = cases(n=240, seed=14)


def test_the_corpus_is_large_and_varied():
    assert len(CASES) >= 240 + len(pathological())
    assert len({data for _n, data, _f in CASES}) > 230  # distinct files
    assert sum(f for _n, _d, f in CASES) > 60 and sum(not f for _n, _d, f in CASES) > 60


@pytest.mark.parametrize("name, data, must_fail", CASES, ids=[c[0][:60] for c in CASES])
def test_check_config_never_raises(tmp_path, capsys, name, data, must_fail):
    path = tmp_path / "rams.toml"
    path.write_bytes(data)
    rc = main(["check-config", str(path), "--no-models"])  # an exception escaping main() fails the test
    out, err = capsys.readouterr()
    assert rc in (0, 78), (name, rc, err)
    if must_fail:
        assert rc == 78, (name, out)
    if rc == 78:
        assert err.startswith(f"error: {path}") and "Traceback" not in err, err
        assert len(err) < 20_000, "messages quote values cut short, not 1 MiB strings"


def _special_files(tmp_path):
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    (tmp_path / "dir.toml").mkdir()
    link = tmp_path / "link.toml"
    link.symlink_to("/dev/urandom")
    return [fifo, tmp_path / "dir.toml", link, "/dev/zero", "/dev/urandom", tmp_path / "missing.toml"]


def test_as_real_subprocesses(tmp_path):
    """The pathological cases, a sample of mutations and special files, run as `rams check-config`."""
    picked = pathological() + CASES[:240:24]
    paths = []
    for i, (_name, data, _f) in enumerate(picked):
        paths.append(tmp_path / f"case{i}.toml")
        paths[-1].write_bytes(data)
    paths += _special_files(tmp_path)
    for path in paths:
        res = subprocess.run(
            [*RAMS, "check-config", str(path), "--no-models"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert res.returncode in (0, 78), (path, res.stderr)
        assert "Traceback" not in res.stderr, res.stderr
    assert len(paths) >= 40
