"""The process's allocator for the identification's large arrays.

Each residual evaluation allocates arrays of megabytes (the Jacobian of 1000 poses is
6000 x 60 doubles, 2.9 MB; scipy's solvers copy it). By default glibc hands blocks over
128 kB to ``mmap`` and gives freed heap memory back to the OS, so every evaluation
page-faults its arrays in again: on this project's 2-core VM that was ~1.2 ms of a 4.9 ms
Jacobian at 1000 poses, and it grows when the machine is busy. ``keep_freed_memory()``
raises glibc's thresholds (``mallopt``: mmap above 32 MiB only, trim above 256 MiB) once
per process, so freed blocks are reused. The cost: the process keeps up to 256 MiB it has
freed. Set ``KINCAL_MALLOPT=0`` to leave the allocator alone; other C libraries (macOS,
Windows, musl) are left alone.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import os
import sys

#: glibc's mallopt parameters (malloc.h)
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
#: mmap only above 32 MiB (glibc's largest allowed value on 64-bit), trim above 256 MiB
MMAP_THRESHOLD, TRIM_THRESHOLD = 32 << 20, 256 << 20


@functools.lru_cache(maxsize=1)
def keep_freed_memory() -> bool:
    """Raise glibc's mmap and trim thresholds once per process; True if they were set."""
    if os.environ.get("KINCAL_MALLOPT", "1") == "0" or not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD)
                and mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD))
