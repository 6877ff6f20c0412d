"""Atomic replacement of small state files (calibration, status).

The temporary is created by ``tempfile.mkstemp`` in the target's directory
(O_CREAT | O_EXCL | O_NOFOLLOW, random name), so a planted ``<file>.tmp``
symlink cannot redirect the write; ``os.replace`` then swaps it in whole.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path


def fsync_dir(path: str | os.PathLike[str]) -> None:
    """fsync a directory, so a file created or renamed in it survives a power cut (best effort)."""
    try:
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError:
        pass


def write_atomic(path: str | os.PathLike[str], data: bytes, *, mode: int = 0o644, fsync: bool = True) -> Path:
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            os.fchmod(fh.fileno(), mode)  # mkstemp's 0600 would hide status.json from `rams status`
            fh.write(data)
            if fsync:
                fh.flush()
                os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return path
