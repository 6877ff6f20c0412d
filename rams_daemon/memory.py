"""Process memory settings for a daemon that runs for months.

glibc raises its mmap threshold each time a large block is freed, so after
the first frames every frame-sized buffer (decoded frames, recorder chunks,
transient arrays of 0.1-3 MiB, allocated on one thread and freed on another)
comes from the heap arenas, whose fragmentation then grows RSS slowly and
without bound. Pinning the threshold keeps such buffers mmapped: returned to
the system when freed, at the cost of page faults on the next allocation
(the per-tier input and resize buffers are reused, so the inference path
does not pay it).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

import structlog

log = structlog.get_logger(__name__)

M_MMAP_THRESHOLD = -3  # glibc malloc.h
MMAP_THRESHOLD_BYTES = 256 * 1024


def pin_malloc_mmap_threshold(nbytes: int = MMAP_THRESHOLD_BYTES) -> bool:
    """Fix glibc's mmap threshold (which also stops its dynamic growth); False where not glibc."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # musl and others have no mallopt
        return False
    ok = bool(mallopt(M_MMAP_THRESHOLD, nbytes))
    if not ok:
        log.warning("mallopt(M_MMAP_THRESHOLD) refused", bytes=nbytes)
    return ok
