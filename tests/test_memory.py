"""rams run keeps frame-sized buffers mmapped, so freeing them gives the memory back."""

import os
import subprocess
import sys

import pytest

PROBE = r"""
import ctypes, sys
from rams_daemon.memory import pin_malloc_mmap_threshold

class MallInfo2(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in ("arena", "ordblks", "smblks", "hblks", "hblkhd",
                                              "usmblks", "fsmblks", "uordblks", "fordblks", "keepcost")]

libc = ctypes.CDLL("libc.so.6")
libc.malloc.restype = ctypes.c_void_p
libc.free.argtypes = [ctypes.c_void_p]
libc.mallinfo2.restype = MallInfo2
if sys.argv[1] == "pin":
    assert pin_malloc_mmap_threshold()
size = 1 << 20  # a decoded 768x576 frame is 1.3 MiB
libc.free(libc.malloc(size))  # glibc's dynamic threshold rises past 1 MiB here unless pinned
p = libc.malloc(size)
print(libc.mallinfo2().hblkhd >= size)  # the second frame-sized block is mmapped
libc.free(p)
"""


def _second_block_mmapped(mode: str) -> bool:
    # a clean environment: no malloc tunables (MALLOC_*, GLIBC_TUNABLES) inherited from the test run
    env = {k: v for k, v in os.environ.items() if not k.startswith(("MALLOC_", "GLIBC_TUNABLES", "LD_PRELOAD"))}
    out = subprocess.run([sys.executable, "-c", PROBE, mode], capture_output=True, text=True, check=True, env=env)
    return out.stdout.strip() == "True"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc only")
def test_pinned_threshold_keeps_frame_sized_blocks_mmapped():
    try:
        unpinned = _second_block_mmapped("default")
    except subprocess.CalledProcessError as exc:  # not glibc (no mallinfo2)
        pytest.skip(f"no glibc mallinfo2: {exc.stderr.strip()[-200:]}")
    assert unpinned is False  # glibc's default: after one free, frame-sized blocks come from the heap
    assert _second_block_mmapped("pin") is True
