"""What the ``kincal`` command shows on the terminal while it works: the library's messages
(the ``kincal_pin`` loggers) as lines on stderr, and its progress bars (``kincal_pin.progress``)
drawn by tqdm, only when stderr is a terminal.

The library itself prints nothing: it logs, and reports progress to whoever asked
(``kincal_pin/progress.py``). ``showing()`` is that asker for one command: it installs both
for the block and takes them away after it, so calling ``kincal_pin.cli.main`` from Python
leaves the process as it found it.
"""

from __future__ import annotations

import contextlib
import logging
import sys
from collections.abc import Iterator

from . import progress

#: the package logger, parent of every module's ``logging.getLogger(__name__)``
PACKAGE_LOGGER = "kincal_pin"


class _Lines(logging.Formatter):
    """``[stage   1.2 s] message`` for the timed stage messages (``progress.stage_messages``),
    ``[stage] message`` for untimed ones, the bare message otherwise."""

    def format(self, record: logging.LogRecord) -> str:
        msg = record.getMessage()
        stage = getattr(record, "kincal_stage", None)
        if stage is None:
            return msg
        t = getattr(record, "kincal_elapsed_s", None)
        return f"[{stage}] {msg}" if t is None else f"[{stage} {t:6.1f} s] {msg}"


class _Stderr(logging.Handler):
    """Each record a line on the current ``sys.stderr``, written past any bar on screen."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            from tqdm import tqdm
            tqdm.write(self.format(record), file=sys.stderr)
            sys.stderr.flush()
        except Exception:  # noqa: BLE001 -- logging's own convention for a failed emit
            self.handleError(record)


def _bar(desc: str, total: int | None, unit: str):
    """A tqdm bar on stderr, drawn only when stderr is a terminal (``disable=None``) and
    cleared when done (what stays on screen is the messages, as without bars)."""
    from tqdm import tqdm
    return tqdm(desc=desc, total=total, unit=unit, file=sys.stderr, disable=None, leave=False,
                dynamic_ncols=True, mininterval=0.2)


@contextlib.contextmanager
def showing() -> Iterator[None]:
    """The library's INFO messages on stderr and its bars on a terminal, inside the block."""
    logger = logging.getLogger(PACKAGE_LOGGER)
    handler = _Stderr(logging.INFO)
    handler.setFormatter(_Lines())
    level = logger.level
    logger.addHandler(handler)
    if level == logging.NOTSET or level > logging.INFO:
        logger.setLevel(logging.INFO)
    try:
        with progress.shown(_bar):
            yield
    finally:
        logger.removeHandler(handler)
        logger.setLevel(level)
