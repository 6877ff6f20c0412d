"""What a path is, in words, for errors that refuse anything but a regular file."""

from __future__ import annotations

import stat


def file_kind(mode: int) -> str:
    """``a directory``, ``a symlink``, ``a FIFO``, ``a device`` or ``a special file`` (from an lstat/fstat mode)."""
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISLNK(mode):
        return "a symlink"
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    return "a special file"
