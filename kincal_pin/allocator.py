"""Keep freed memory for reuse: the identification Jacobians are large temporaries.

glibc serves allocations above its mmap threshold with fresh pages from the kernel and gives
freed memory at the top of the heap back beyond its trim threshold; either way the next
Jacobian's arrays are touched for the first time, one page fault per 4 KiB. Measured on
UR10 with 1000 poses: one residual + Jacobian evaluation 4.8 ms, of which ~1.4 ms are those
faults; 3.4 ms with the arrays served from a heap that keeps them (benchmarks/bench_core.py).

``keep_freed_memory()`` raises both thresholds (64 MiB / 128 MiB) once per process: a
process that calibrates keeps up to 128 MiB of freed heap for reuse instead of returning it.
It is called by every ``Problem`` (``build_problem``, ``calibrate()``, ``fit()``) and the
``kincal`` command; set ``KINCAL_KEEP_MEMORY=0`` to leave the allocator alone. No effect
outside glibc.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os

M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
MMAP_THRESHOLD = 64 << 20
TRIM_THRESHOLD = 128 << 20
_done: list = []


def keep_freed_memory() -> bool:
    """Raise glibc's mmap and trim thresholds once; True when they are (or were) set."""
    if _done:
        return _done[0]
    ok = False
    if os.environ.get("KINCAL_KEEP_MEMORY", "1") != "0":
        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
            mallopt = libc.mallopt
        except (OSError, AttributeError):  # not glibc
            mallopt = None
        if mallopt is not None:
            ok = bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(
                mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))
    _done.append(ok)
    return ok
