"""Progress of long work: the library says how far it is, the application decides what shows.

    from kincal_pin import progress
    for item in progress.steps(items, "reading the bag", unit="msg"):
        ...                                   # one step per item
    with progress.bar("cross-validation", total=n, unit="model") as bar:
        ...; bar.set_postfix_str(name); bar.update(1)

By default nothing is shown and nothing is printed: the bar is a silent stand-in. An
application shows the bars of the calls inside a block by giving a factory of bars,
``factory(desc=..., total=..., unit=...)`` returning an object with ``update(n)``,
``set_postfix_str(text)`` and ``close()`` (``tqdm.tqdm`` is one):

    with progress.shown(tqdm.tqdm):
        kp.calibrate(...)

The ``kincal`` command does so with tqdm, drawn only when stderr is a terminal. The factory
is held in a context variable (``contextvars``), so a block changes nothing for the rest of
the process nor for other threads.

Messages about the work (which stage runs now) go through the standard ``logging`` module,
on the ``kincal_pin`` loggers (one per module, ``logging.getLogger(__name__)``), never to a
stream: ``stage_messages`` gives the timed ones of calibrate, plan and sensitivity. The
package logger has only a ``NullHandler``; show them with e.g.
``logging.basicConfig(level=logging.INFO)``. Their records carry ``kincal_stage`` (e.g.
"kincal", "plan") and, for timed ones, ``kincal_elapsed_s`` (seconds since the call began),
which the ``kincal`` command prints as ``[kincal   1.2 s] message``.
"""

from __future__ import annotations

import contextlib
import contextvars
import logging
import time
from collections.abc import Callable, Iterable, Iterator
from typing import Any, Protocol


class Bar(Protocol):
    """What the library calls on a bar (tqdm's names)."""

    def update(self, n: int = 1) -> Any: ...

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> Any: ...

    def close(self) -> Any: ...


class _Silent:
    """The bar when no application asked for bars: does nothing."""

    def update(self, n: int = 1) -> None:
        pass

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        pass

    def close(self) -> None:
        pass


_FACTORY: contextvars.ContextVar[Callable[..., Bar] | None] = contextvars.ContextVar(
    "kincal_progress_factory", default=None)


@contextlib.contextmanager
def shown(factory: Callable[..., Bar] | None) -> Iterator[None]:
    """Show the bars of the calls inside the block with ``factory`` (None: none)."""
    token = _FACTORY.set(factory)
    try:
        yield
    finally:
        _FACTORY.reset(token)


@contextlib.contextmanager
def bar(desc: str, total: int | None = None, unit: str = "it") -> Iterator[Bar]:
    """A bar of ``total`` steps (None: unknown) for the work inside the block, closed after it."""
    factory = _FACTORY.get()
    b = _Silent() if factory is None else factory(desc=desc, total=total, unit=unit)
    try:
        yield b
    finally:
        b.close()


def steps(items: Iterable, desc: str, total: int | None = None, unit: str = "it",
          label: Callable[[Any], str] | None = None) -> Iterator:
    """The items of ``items``, one step of a bar each, counted when the caller asks for the
    next (``total`` defaults to ``len(items)`` where it has one; ``label(item)``, if given,
    is shown beside the bar while the item is worked on)."""
    if total is None and hasattr(items, "__len__"):
        total = len(items)  # type: ignore[arg-type]
    with bar(desc, total, unit) as b:
        for item in items:
            if label is not None:
                b.set_postfix_str(label(item))
            yield item
            b.update(1)


def stage_messages(logger: logging.Logger, stage: str, verbose: bool = True,
                   timed: bool = True) -> Callable[[str], None]:
    """A ``say(message)`` that logs on ``logger``: at INFO when ``verbose``, else at DEBUG,
    with the record's ``kincal_stage`` and (``timed``) ``kincal_elapsed_s`` [s] since now."""
    t0 = time.perf_counter()
    level = logging.INFO if verbose else logging.DEBUG

    def say(message: str) -> None:
        if logger.isEnabledFor(level):
            extra: dict[str, Any] = {"kincal_stage": stage}
            if timed:
                extra["kincal_elapsed_s"] = time.perf_counter() - t0
            logger.log(level, "%s", message, extra=extra)
    return say
