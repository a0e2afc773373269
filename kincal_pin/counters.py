"""Counts of the work done, owned by whoever asks for them: no process-wide counter.

    from kincal_pin.counters import counting
    with counting() as n:
        kp.calibrate(...)
    n.residual_evaluations      # every residual evaluation of the calls inside the block

Each residual evaluation (``Problem.residuals``, the joint-space loop residuals) is added to
every counter active in the current context (``contextvars``: each thread, and each asyncio
task, has its own; nested blocks all count), so two calibrations in two threads count their
own work. ``evaluations()`` is the running total of the calling thread; the difference of
two reads around a synchronous call is that call's own count (nothing else runs on the
thread meanwhile). ``Problem.evaluations`` reads it, for code written against the old
process-wide class counter.
"""

from __future__ import annotations

import contextlib
import contextvars
import threading
from dataclasses import dataclass


@dataclass
class Counter:
    """What the calls inside one ``counting()`` block did."""
    #: residual evaluations, with or without the Jacobian
    residual_evaluations: int = 0


_ACTIVE: contextvars.ContextVar[tuple[Counter, ...]] = contextvars.ContextVar(
    "kincal_counters", default=())
_THREAD = threading.local()  # .total: the Counter of everything this thread evaluated


@contextlib.contextmanager
def counting(counter: Counter | None = None):
    """Count the work of the calls inside the block into ``counter`` (a new one by default),
    which it yields."""
    counter = Counter() if counter is None else counter
    token = _ACTIVE.set(_ACTIVE.get() + (counter,))
    try:
        yield counter
    finally:
        _ACTIVE.reset(token)


def _thread_total() -> Counter:
    total = getattr(_THREAD, "total", None)
    if total is None:
        total = _THREAD.total = Counter()
    return total


def count_evaluation() -> None:
    """One residual evaluation: added to the thread's total and to every active counter."""
    _thread_total().residual_evaluations += 1
    for c in _ACTIVE.get():
        c.residual_evaluations += 1


def evaluations() -> int:
    """Residual evaluations done by the calling thread so far."""
    return _thread_total().residual_evaluations
