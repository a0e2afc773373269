"""Keep freed memory for reuse (glibc ``mallopt``): opt-in, a process-wide setting.

glibc serves allocations above its mmap threshold with fresh pages from the kernel and gives
freed memory at the top of the heap back beyond its trim threshold; either way the next
Jacobian's arrays are touched for the first time, one page fault per 4 KiB.
``keep_freed_memory()`` raises both thresholds (64 MiB / 128 MiB) once per process: the
process then keeps up to 128 MiB of freed heap for reuse instead of returning it.

It changes the allocator of the whole process, so the library never does it on its own:
call ``kincal_pin.allocator.keep_freed_memory()``, or set ``KINCAL_MALLOPT=1`` (every
``Problem`` then applies it). ``KINCAL_MALLOPT=0`` (or the former ``KINCAL_KEEP_MEMORY=0``)
refuses it everywhere, the ``kincal`` command included. No effect outside glibc.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os

M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
MMAP_THRESHOLD = 64 << 20
TRIM_THRESHOLD = 128 << 20
_done: list = []  # [whether the thresholds were set], once per process


def refused() -> bool:
    """True when the environment refuses the setting (``KINCAL_MALLOPT=0``,
    ``KINCAL_KEEP_MEMORY=0``)."""
    return os.environ.get("KINCAL_MALLOPT") == "0" or os.environ.get("KINCAL_KEEP_MEMORY") == "0"


def requested() -> bool:
    """True when the environment asks for the setting (``KINCAL_MALLOPT=1``)."""
    return os.environ.get("KINCAL_MALLOPT") == "1"


def applied() -> bool | None:
    """None if nothing asked for the setting in this process yet, else whether it is set."""
    return _done[0] if _done else None


def keep_freed_memory() -> bool:
    """Raise glibc's mmap and trim thresholds once; True when they are (or were) set.
    Nothing is done, and False returned, when the environment refuses it."""
    if _done:
        return _done[0]
    ok = False
    if not refused():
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


def from_environment() -> None:
    """``keep_freed_memory()`` if ``KINCAL_MALLOPT=1``, else nothing (called by ``Problem``)."""
    if not _done and requested():
        keep_freed_memory()
