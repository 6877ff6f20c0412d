"""What a path is, in words, for errors that refuse anything but a regular file, and the
reader that refuses the rest without waiting on it."""

from __future__ import annotations

import os
import stat


class NotRegularFile(Exception):
    """The path is a FIFO, a device, a directory or another special file (the message says which)."""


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


def read_regular(path: str | os.PathLike[str]) -> bytes:
    """The bytes of ``path`` when it is a regular file (a symlink to one counts), else NotRegularFile.

    Opened with O_NONBLOCK and checked with fstat on the open descriptor: a
    plain open() of a FIFO waits for a writer forever, and a check by name
    before opening can be raced. OSError as usual when it cannot be opened.
    """
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC | getattr(os, "O_NOCTTY", 0))
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise NotRegularFile(f"is {file_kind(mode)}, not a regular file")
        with os.fdopen(os.dup(fd), "rb") as fh:
            return fh.read()
    finally:
        os.close(fd)
