"""tools/install.sh --uninstall removes only a dedicated RAMS directory inside DESTDIR.

One real staged install (DESTDIR) is shared by every case: each refused
uninstall must leave every file of the staging tree, and a sentinel outside it,
exactly as they were. Never run these without DESTDIR.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.slow


def install(*args: str, destdir: Path) -> subprocess.CompletedProcess:
    assert str(destdir).startswith("/") and destdir != Path("/")
    return subprocess.run(
        ["bash", str(REPO / "tools" / "install.sh"), *args],
        capture_output=True,
        text=True,
        env={**os.environ, "DESTDIR": str(destdir)},
        timeout=600,
    )


def tree(base: Path) -> dict[str, int]:
    """Every path under ``base`` (links not followed) with its size, to compare before and after."""
    out = {}
    for dirpath, dirs, files in os.walk(base):
        for name in dirs + files:
            p = os.path.join(dirpath, name)
            out[p] = os.lstat(p).st_size
    return out


@pytest.fixture(scope="module")
def staged(tmp_path_factory):
    base = tmp_path_factory.mktemp("uninstall")
    root = base / "stage" / "root"
    res = install("--platform", "generic", destdir=root)
    assert res.returncode == 0, res.stderr[-3000:]
    rec = root / "var/lib/rams/recordings"
    rec.mkdir()
    (rec / "rams-pi-20260101T000000000Z-0001.mcap").write_bytes(b"a recording")
    (root / "etc/other.conf").write_text("not RAMS's\n")
    (root / "home/u/rams").mkdir(parents=True)  # a user's checkout named rams: not an installation
    (root / "home/u/rams/notes.txt").write_text("mine\n")
    (base / "x" / "rams" / "venv" / "bin").mkdir(parents=True)  # outside DESTDIR
    (base / "x" / "rams" / "venv" / "bin" / "rams").write_text("outside\n")
    (root / "srv").symlink_to(base / "x")  # DESTDIR/srv/rams resolves outside DESTDIR
    return base, root


REFUSED = {
    "prefix-escapes-destdir": (
        ["--prefix", "/../../x"],
        "--prefix /../../x resolves to {base}/x, which is not inside DESTDIR {root}",
    ),
    "prefix-empty": (["--prefix", ""], "--prefix '' must be an absolute path"),
    "prefix-relative": (["--prefix", "opt/rams"], "--prefix 'opt/rams' must be an absolute path"),
    "prefix-usr": (["--prefix", "/usr"], "--prefix /usr is not a dedicated RAMS directory"),
    "prefix-root": (["--prefix", "/"], "--prefix / resolves to {root}, which is not inside DESTDIR"),
    "prefix-dotdot-to-system": (["--prefix", "/opt/rams/../../var"], "is not a dedicated RAMS directory"),
    "prefix-symlink-out": (
        ["--prefix", "/srv/rams"],
        "--prefix /srv/rams resolves to {base}/x/rams, which is not inside DESTDIR",
    ),
    "prefix-not-an-install": (["--prefix", "/home/u/rams"], "does not look like a RAMS installation"),
    "prefix-is-statedir": (
        ["--prefix", "/var/lib/rams"],
        "--prefix /var/lib/rams ({root}/var/lib/rams) does not look like a RAMS installation",
    ),
    "prefix-holds-statedir": (
        ["--statedir", "/opt/rams/recordings-here"],
        "--prefix /opt/rams holds /opt/rams/recordings-here or /etc/rams.toml, which --uninstall keeps",
    ),
    "prefix-holds-config": (["--sysconfdir", "/opt/rams/etc"], "holds /var/lib/rams or /opt/rams/etc/rams.toml"),
    "statedir-root-purge": (["--statedir", "/", "--purge"], "--statedir / resolves to {root}, which is not inside"),
    "statedir-escapes-purge": (
        ["--statedir", "/../../x/rams", "--purge"],
        "--statedir /../../x/rams resolves to {base}/x/rams, which is not inside",
    ),
    "statedir-var-lib-purge": (["--statedir", "/var/lib", "--purge"], "--statedir /var/lib is not a dedicated"),
    "sysconfdir-escapes": (["--sysconfdir", "/../../.."], "--sysconfdir /../../.. resolves to"),
    "unitdir-escapes": (["--unitdir", "/../../x"], "--unitdir /../../x resolves to {base}/x, which is not inside"),
}


@pytest.mark.parametrize("case", list(REFUSED))
def test_uninstall_refuses_paths_that_are_not_a_rams_directory(staged, case):
    base, root = staged
    args, message = REFUSED[case]
    before = tree(base)
    res = install("--uninstall", *args, destdir=root)
    assert res.returncode == 2, res.stdout + res.stderr
    assert message.format(base=base, root=root) in res.stderr
    assert "removed" not in res.stdout
    assert tree(base) == before


def test_install_refuses_what_uninstall_would_refuse(staged):
    base, root = staged
    before = tree(base)
    for args in (["--prefix", "/usr"], ["--prefix", "/../../x"], ["--statedir", "/var/lib"]):
        res = install(*args, destdir=root)
        assert res.returncode == 2 and "install.sh: " in res.stderr, res.stderr
    assert tree(base) == before


def test_uninstall_then_purge_remove_only_rams(staged):
    base, root = staged
    rec = root / "var/lib/rams/recordings/rams-pi-20260101T000000000Z-0001.mcap"
    res = install("--uninstall", destdir=root)
    assert res.returncode == 0, res.stderr
    assert not (root / "opt/rams").exists() and not (root / "etc/systemd/system/rams.service").exists()
    assert rec.read_bytes() == b"a recording" and (root / "etc/rams.toml").is_file()
    assert "kept /etc/rams.toml and recordings in /var/lib/rams/recordings" in res.stdout
    res = install("--uninstall", "--purge", destdir=root)
    assert res.returncode == 0, res.stderr
    assert not (root / "var/lib/rams").exists() and not (root / "etc/rams.toml").exists()
    assert (root / "etc/other.conf").read_text() == "not RAMS's\n"
    assert (root / "home/u/rams/notes.txt").read_text() == "mine\n"
    assert (base / "x/rams/venv/bin/rams").read_text() == "outside\n"
