"""kincal_pin: model-based kinematic calibration on Pinocchio and URDF.

The public API fits on one screen: load a robot, read or simulate measurements, build or
solve the problem, and use the result (report, JSON, corrected URDF).

Messages go through the standard ``logging`` module, on the ``kincal_pin`` logger (one child
per module); the package adds only a ``NullHandler``, so nothing shows unless the
application configures logging (the ``kincal`` command does). Progress bars: see
``kincal_pin.progress``.
"""

import logging as _logging

from .calibrate import calibrate
from .compensation import Compensation, IKOptions, Targets, compensate, map_program
from .errors import (
    KincalError,
    MeasurementError,
    ModelError,
    NotEnoughData,
    RobotLoadError,
    UnknownFrame,
    UnknownJoint,
    UnknownRobot,
)
from .measurements import Measurements, from_arrays, read_csv, write_csv
from .problem import CANDIDATES, Problem, Sigmas, build_problem
from .result import CalibrationResult
from .robot import Robot, load_robot
from .simulate import Simulation, simulate, simulate_attained, simulate_contact
from .verification import Verification, verify

__version__ = "0.2.0.dev0"  # the one version string: pyproject.toml reads it (dynamic version)
_logging.getLogger(__name__).addHandler(_logging.NullHandler())

__all__ = [
    "CANDIDATES", "CalibrationResult", "Compensation", "IKOptions", "KincalError",
    "MeasurementError", "Measurements", "ModelError", "NotEnoughData", "Problem", "Robot",
    "RobotLoadError", "Sigmas", "Simulation", "Targets", "UnknownFrame", "UnknownJoint",
    "UnknownRobot", "Verification", "build_problem", "calibrate", "compensate", "from_arrays",
    "load_robot", "map_program", "read_csv", "simulate", "simulate_attained",
    "simulate_contact", "verify", "write_csv",
]
