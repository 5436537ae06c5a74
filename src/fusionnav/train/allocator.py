"""Keep the memory a training step frees for the next step, instead of handing it back to the OS.

PyTorch's CPU tensors come from the C library's `malloc`. glibc serves blocks above its mmap
threshold (at most 32 MB, raised at run time from 128 KB) with fresh `mmap` pages and returns them
to the OS when they are freed, and it trims the top of the heap whenever 2x that much lies free
there. A training step allocates and frees the same activations and gradients every time, so each
step faults in and zeroes its working memory anew: 41,000-77,000 page faults a step (160-300 MB)
for the paper-size NetEmb at batch 32, 2,500-3,000 for the quick one. With the thresholds raised
the freed blocks stay in the heap and the next step reuses them: under 8,000 and under 60 faults a
step (the quick one's median step faults none; about one step in twenty still faults in one 7 MB block;
`benchmarks/bench_allocator.py` measures the gain). The process's memory then stays at its peak
until it exits, which a training process reaches every step anyway.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import sys

log = logging.getLogger("fusionnav.train")

M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters (malloc.h)
KEPT_BLOCK_BYTES = 1 << 30  # blocks up to this size come from the heap and go back to it
KEPT_FREE_BYTES = (1 << 31) - 1  # the heap's top is trimmed only once this much lies free there (mallopt's int)

_applied = False


def keep_freed_memory() -> bool:
    """Raise glibc's mmap and trim thresholds for this process (once); False where there is no glibc
    (macOS, musl) or it refuses, and the allocator then stays as it was."""
    global _applied
    if _applied:
        return True
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    _applied = bool(mallopt(M_MMAP_THRESHOLD, KEPT_BLOCK_BYTES)) and bool(mallopt(M_TRIM_THRESHOLD, KEPT_FREE_BYTES))
    if not _applied:
        log.debug("fusionnav: glibc refused the allocator thresholds; training allocates as before")
    return _applied
