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
            [m or rad].
    """

    def __init__(self, loops, residual: float, detail: str = ""):
        self.loops = list(loops)
        self.residual = float(residual)
        super().__init__(f"loop(s) {', '.join(self.loops)} do not close: residual "
                         f"{self.residual:.3g} (m / rad){': ' + detail if detail else ''}")
