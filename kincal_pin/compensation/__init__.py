"""Using a calibration: compensated commands for new targets (inverse kinematics on the
calibrated model), corrected targets and taught programs for controllers that know only
their nominal model, each command's predicted accuracy.

- ``targets.py``: the targets CSV (tool positions, orientations, seeds) and programs;
- ``model.py``: the calibration's tool on its calibrated and nominal models, covariance;
- ``ik.py``: damped least squares, batched over targets;
- ``compensate.py``: ``compensate`` and ``map_program``.
"""

from .compensate import (
    FRAMES,
    OUTPUT_KINDS,
    Compensation,
    TargetError,
    compensate,
    map_program,
    solve_targets,
)
from .ik import IKOptions, IKSolution, solve_ik
from .model import CalibratedTool, ResultMismatch
from .targets import Targets, read_program, read_targets

__all__ = ["FRAMES", "OUTPUT_KINDS", "CalibratedTool", "Compensation", "IKOptions",
           "IKSolution", "ResultMismatch", "TargetError", "Targets", "compensate",
           "map_program", "read_program", "read_targets", "solve_ik", "solve_targets"]
