"""The advisory lock (flock) on a recording directory.

A live Recorder holds it for its whole life; recovery holds it while it works.
So ``rams recover`` cannot rewrite (or delete) the file a running daemon is
writing, and two recorders cannot share a directory. The kernel drops the lock
when its holder dies, so a crashed writer never leaves a stale lock behind.
"""

from __future__ import annotations

import fcntl
import os
import time
from pathlib import Path

import structlog

from ..errors import RecordingIOError, RecordingLocked

log = structlog.get_logger(__name__)


class DirectoryLock:
    def __init__(self, directory: str | os.PathLike[str]):
        self.directory = Path(directory)
        self._fd: int | None = None

    def acquire(self, wait_s: float = 0.0) -> DirectoryLock:
        """Take the lock, polling up to ``wait_s``; RecordingLocked if a live holder keeps it."""
        try:
            fd = os.open(self.directory, os.O_RDONLY | os.O_DIRECTORY)
        except OSError as exc:
            raise RecordingIOError(
                f"{self.directory}: cannot open the recording directory: {exc.strerror or exc}"
            ) from exc
        deadline = time.monotonic() + wait_s
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except OSError as exc:
                if not isinstance(exc, BlockingIOError):  # a filesystem without flock: record unlocked
                    log.warning(
                        "recording directory cannot be locked", dir=str(self.directory), error=exc.strerror or str(exc)
                    )
                    break
                if time.monotonic() >= deadline:
                    os.close(fd)
                    raise RecordingLocked(
                        f"{self.directory}: locked by a running RAMS recorder (or a recovery in progress); "
                        "stop it (systemctl stop rams) or wait, then retry"
                    ) from None
                time.sleep(0.1)
        self._fd = fd
        return self

    def release(self) -> None:
        fd, self._fd = self._fd, None
        if fd is not None:
            os.close(fd)  # closing the descriptor drops the flock

    def __enter__(self) -> DirectoryLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()
