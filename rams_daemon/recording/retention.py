"""Retention: keep the recording directory within a byte budget and a free-space floor."""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Optional


def closed_recordings(directory: Path) -> list[Path]:
    """Closed ``rams-*.mcap`` files, oldest first (names sort by host, then UTC start)."""
    files = [p for p in directory.glob("rams-*.mcap") if p.is_file()]
    return sorted(files, key=lambda p: (p.stat().st_mtime, p.name))


def enforce_retention(directory: Path, budget_bytes: int, min_free_bytes: int,
                      protect: Optional[Path] = None) -> list[tuple[Path, int]]:
    """Delete oldest closed recordings until both limits hold; never ``protect``.

    ``budget_bytes`` 0 means no budget. Returns (path, size) of each deletion.
    """
    directory = Path(directory)
    if not directory.is_dir():
        return []
    files = closed_recordings(directory)
    total = sum(p.stat().st_size for p in directory.glob("rams-*.mcap*") if p.is_file())
    free = shutil.disk_usage(directory).free
    deleted: list[tuple[Path, int]] = []
    for path in files:
        over_budget = budget_bytes and total > budget_bytes
        low_space = min_free_bytes and free < min_free_bytes
        if not (over_budget or low_space):
            break
        if protect is not None and path == protect:
            continue
        size = path.stat().st_size
        os.unlink(path)
        total -= size
        free += size
        deleted.append((path, size))
    return deleted
