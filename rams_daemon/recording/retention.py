"""Retention: keep the recording directory within a byte budget, a free-space floor and an age.

Only what retention can prove it may delete is ever deleted: closed regular
files named ``rams-*.mcap`` whose MCAP header says RAMS wrote them, never the
newest one and never one closed in the last ``protect_s``. A filesystem too
small for the floor therefore keeps its recent recordings; the caller logs that
the floor cannot be reached. Symlinks are counted at their own size and never
followed or deleted.

By age (``max_age_s``), a file closed longer ago than that goes, except one
that holds VRU frames, which is kept ``keep_vru_s`` (Frigate keeps event
footage longer than continuous footage the same way). The recorder marks
each file it closes with a ``rams.retention`` metadata record counting its VRU
frames; a file without the mark (recovered after a crash, or older) might hold
VRU frames and is kept as long as one that does.
"""

from __future__ import annotations

import os
import shutil
import stat
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypedDict

from mcap.reader import make_reader

from .container import written_by_rams

VRU_METADATA = "rams.retention"  # metadata record {"vru_frames": "N"} written when a file is closed


def vru_frames(path: Path) -> int | None:
    """The VRU frame count the recorder marked ``path`` with; None when unmarked or unreadable."""
    try:
        with open(path, "rb") as fh:
            for record in make_reader(fh).iter_metadata():
                if record.name == VRU_METADATA:
                    return int(record.metadata["vru_frames"])
    except Exception:  # any damage (mcap raises its own types) is "unknown": kept longer
        return None
    return None


def _age_limit(path: Path, max_age_s: float, keep_vru_s: float) -> float:
    if keep_vru_s <= max_age_s:
        return max_age_s
    held = vru_frames(path)
    return max_age_s if held == 0 else keep_vru_s


@dataclass
class RetentionResult:
    deleted: list[tuple[Path, int]] = field(default_factory=list)
    expired: int = 0  # of ``deleted``, how many went for their age
    total_bytes: int = 0
    free_bytes: int = 0
    budget_unreachable: bool = False
    floor_unreachable: bool = False


def _free_bytes(directory: Path) -> int:
    return shutil.disk_usage(directory).free


def enforce_retention(
    directory: Path,
    budget_bytes: int,
    min_free_bytes: int,
    *,
    protect_s: float,
    protect: Path | None = None,
    now: float | None = None,
    free_bytes: Callable[[Path], int] = _free_bytes,
    max_age_s: float = 0.0,
    keep_vru_s: float = 0.0,
) -> RetentionResult:
    """Delete deletable recordings older than their age limit, then the oldest while a byte limit is exceeded.

    ``budget_bytes`` / ``min_free_bytes`` / ``max_age_s`` 0 disable that limit;
    ``keep_vru_s`` above ``max_age_s`` is the age limit of files with VRU frames.
    ``protect`` (the active file) is never deleted, nor the newest closed
    recording, nor any closed within ``protect_s`` of ``now``.
    """
    directory = Path(directory)
    result = RetentionResult()
    if not directory.is_dir():
        return result
    now = time.time() if now is None else now
    entries = []
    for p in directory.glob("rams-*.mcap*"):
        try:
            st = os.lstat(p)
        except OSError:
            continue
        if stat.S_ISREG(st.st_mode) or stat.S_ISLNK(st.st_mode):
            result.total_bytes += st.st_size
            entries.append((p, st))
    closed = sorted(
        (
            (st.st_mtime, p.name, p, st.st_size)
            for p, st in entries
            if p.suffix == ".mcap" and stat.S_ISREG(st.st_mode) and p != protect and written_by_rams(p)
        )
    )
    deletable = [(p, size) for mtime, _, p, size in closed[:-1] if now - mtime >= protect_s]
    result.free_bytes = free_bytes(directory)
    if max_age_s > 0:
        mtimes = {p: mtime for mtime, _, p, _ in closed}
        kept = []
        for path, size in deletable:
            if now - mtimes[path] > _age_limit(path, max_age_s, keep_vru_s):
                os.unlink(path)
                result.total_bytes -= size
                result.free_bytes += size
                result.deleted.append((path, size))
                result.expired += 1
            else:
                kept.append((path, size))
        deletable = kept
    for path, size in deletable:
        over_budget = bool(budget_bytes) and result.total_bytes > budget_bytes
        low_space = bool(min_free_bytes) and result.free_bytes < min_free_bytes
        if not (over_budget or low_space):
            break
        os.unlink(path)
        result.total_bytes -= size
        result.free_bytes += size
        result.deleted.append((path, size))
    result.budget_unreachable = bool(budget_bytes) and result.total_bytes > budget_bytes
    result.floor_unreachable = bool(min_free_bytes) and result.free_bytes < min_free_bytes
    return result


class AgeLimits(TypedDict):
    max_age_s: float
    keep_vru_s: float


def age_limits(cfg: Any) -> AgeLimits:
    """``max_age_s`` / ``keep_vru_s`` for enforce_retention from a RecordingConfig."""
    return {"max_age_s": cfg.max_age_days * 86400.0, "keep_vru_s": cfg.keep_vru_days * 86400.0}
