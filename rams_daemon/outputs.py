"""Output paths (``--out``, ``--plot``, ``--plots``, ``--ros2``) checked before the work.

A sweep, a cache or a replay can take minutes; an output that can never be
written (its folder is a regular file, it names a directory where a file is
written, it exists and may not be replaced, the folder is read-only or may
not be searched) must fail in a second with OutputError (exit 73,
EX_CANTCREAT), not after all of that work. The folder is created here and a
file is created and removed in it, which is the only sure test of "can write".
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from .errors import OutputError


def check_output_file(out: Path, option: str, *, overwrite: bool | None = None) -> None:
    """``out`` will be written as one file.

    ``overwrite`` False refuses an existing ``out`` (a recording, a cache: the
    user passes ``--overwrite``), True and None replace it (None: a plot, which
    is made again at will, so there is no option for it).
    """
    try:
        if out.is_dir():
            raise OutputError(f"{out}: is a directory; {option} names the file to write")
        exists = out.exists() or out.is_symlink()
    except OSError as exc:  # EACCES on a parent
        raise OutputError(f"{out}: cannot create: {exc.strerror or exc}") from None
    if exists and overwrite is False:
        raise OutputError(f"{out}: exists; choose another {option} or pass --overwrite to replace it")
    _writable_folder(out.parent, out, option)


def check_output_dir(out: Path, option: str, *, new: bool = False) -> None:
    """``out`` will be a directory of files, created now; ``new``: it must not exist yet
    (a ROS 2 bag), so only its parent is created."""
    if new:
        try:
            taken = out.exists() or out.is_symlink()
        except OSError as exc:
            raise OutputError(f"{out}: cannot create: {exc.strerror or exc}") from None
        if taken:
            raise OutputError(f"{out}: exists; {option} names a new directory")
    _writable_folder(out.parent if new else out, out, option)


def _writable_folder(folder: Path, out: Path, option: str) -> None:
    """Create ``folder`` (with its parents) and prove a file can be created in it."""
    try:
        existing = next(p for p in (folder, *folder.parents) if p.exists() or p == p.parent)
        if not existing.is_dir():
            raise OutputError(f"{existing}: exists and is not a directory ({option} {out})")
        folder.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()
    except OSError as exc:
        raise OutputError(f"{out}: cannot create: {exc.strerror or exc}") from None
