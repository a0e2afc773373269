"""One exception family. Every message names the culprit: file, line, row, column, joint."""

from __future__ import annotations

import os
from collections.abc import Iterable


class KincalError(Exception):
    """Base class of every error raised by kincal_pin."""


class RobotLoadError(KincalError):
    """A robot description could not be loaded.

    Attributes:
        source: the file or name that failed.
        line: line number in the file, where known.
    """

    def __init__(self, source: str | os.PathLike[str], message: str, line: int | None = None):
        self.source = str(source)
        self.line = line
        where = self.source if line is None else f"{self.source}:{line}"
        super().__init__(f"{where}: {message}")


class UnknownRobot(RobotLoadError):
    """A robot name that is neither in robots/ nor in example-robot-data."""

    def __init__(self, name: str, available: Iterable[str]):
        self.available = sorted(available)
        super().__init__(
            name,
            "unknown robot name and no such file; valid names: " + ", ".join(self.available),
        )


class UnknownJoint(KincalError):
    def __init__(self, joint: str, available: Iterable[str], where: str = ""):
        self.joint = joint
        self.available = list(available)
        prefix = f"{where}: " if where else ""
        super().__init__(
            f"{prefix}unknown joint {joint!r}; the robot's joints are: " + ", ".join(self.available)
        )


class UnknownFrame(KincalError):
    def __init__(self, frame: str, available: Iterable[str]):
        self.frame = frame
        self.available = list(available)
        super().__init__(
            f"unknown link or frame {frame!r}; available: " + ", ".join(self.available)
        )


class MeasurementError(KincalError):
    """Bad measurement input. Names the file, row (1-based, header is row 1) and column."""

    def __init__(self, message: str, source: str | None = None, row: int | None = None,
                 column: str | None = None):
        self.source, self.row, self.column = source, row, column
        parts = []
        if source:
            parts.append(str(source))
        if row is not None:
            parts.append(f"row {row}")
        if column is not None:
            parts.append(f"column {column!r}")
        prefix = ", ".join(parts)
        super().__init__(f"{prefix}: {message}" if prefix else message)


class NotEnoughData(MeasurementError):
    def __init__(self, n_rows: int, n_params: int, n_equations_per_row: int, source=None,
                 n_requested: int | None = None):
        self.n_rows, self.n_params = n_rows, n_params
        req = f" ({n_requested} requested)" if n_requested is not None else ""
        super().__init__(
            f"{n_rows} measurement rows give {n_rows * n_equations_per_row} equations, not more "
            f"than the {n_params} parameters to identify{req}; add rows or request fewer "
            "parameters (e.g. params='frames' or 'offsets')",
            source=source,
        )


class InvalidArgument(KincalError, ValueError):
    """An argument of the API out of its range (a negative sigma, an unknown loss ...)."""


class ModelError(KincalError):
    """An error model that does not fit the robot (e.g. DH on a prismatic joint)."""


class ExportError(KincalError):
    """The corrected URDF could not be written."""


class LoopDefinitionError(RobotLoadError):
    """A malformed loop definition: names the element and its line."""


class LoopNotClosed(KincalError):
    """A configuration where a loop cannot close (unreachable pose, singularity).

    Attributes:
        loops: names of the loops left open; residual: the largest closure residual
            [m or rad]; detail: where and why (the actuated values, the singularity met);
        source, row: the data (a file, ``"simulation"``) and its row (header = row 1), where
            known (``at``);
        hint: what to do about it, where known, in the library's terms (arguments);
            cli_hint: the same in the command line's (options), which ``kincal`` prints.

    The message says each of these once: ``source, row R: loop(s) ... do not close:
    residual ... (m / rad): detail; hint``.
    """

    def __init__(self, loops, residual: float, detail: str = "", source: str | None = None,
                 row: int | None = None, hint: str = "", cli_hint: str = ""):
        self.loops = list(loops)
        self.residual = float(residual)
        self.detail, self.source, self.row = detail, source, row
        self.hint, self.cli_hint = hint, cli_hint
        where = ", ".join([str(source)] * (source is not None)
                          + [f"row {row}"] * (row is not None))
        super().__init__(f"{where + ': ' if where else ''}loop(s) {', '.join(self.loops)} do not "
                         f"close: residual {self.residual:.3g} (m / rad)"
                         f"{': ' + detail if detail else ''}{'; ' + hint if hint else ''}")

    def at(self, source: str | None, row: int | None = None, hint: str | None = None,
           cli_hint: str | None = None) -> LoopNotClosed:
        """The same failure located in the data (``source``, ``row``; None: as it is) and with
        ``hint``/``cli_hint`` (None: as they are): one message naming the loops and the
        residual once (not this one's text wrapped in another's)."""
        return LoopNotClosed(self.loops, self.residual, self.detail,
                             self.source if source is None else source,
                             self.row if row is None else row,
                             self.hint if hint is None else hint,
                             self.cli_hint if cli_hint is None else cli_hint)

    def for_cli(self) -> LoopNotClosed:
        """This failure with the command line's hint in its message (where there is one)."""
        return self.at(None, hint=self.cli_hint) if self.cli_hint else self
