"""kincal_pin: model-based kinematic calibration on Pinocchio and URDF.

The public API fits on one screen: load a robot, read or simulate measurements, build or
solve the problem, and use the result (report, JSON, corrected URDF).
"""

from .calibrate import calibrate
from .compensation import Compensation, IKOptions, Targets, compensate, map_program
from .errors import (KincalError, MeasurementError, ModelError, NotEnoughData, RobotLoadError,
                     UnknownFrame, UnknownJoint, UnknownRobot)
from .measurements import Measurements, from_arrays, read_csv, write_csv
from .problem import CANDIDATES, Problem, Sigmas, build_problem
from .result import CalibrationResult
from .robot import Robot, load_robot
from .simulate import Simulation, simulate, simulate_attained, simulate_contact
from .verification import Verification, verify

__version__ = "0.1.0"
__all__ = [
    "CANDIDATES", "CalibrationResult", "Compensation", "IKOptions", "KincalError",
    "MeasurementError", "Measurements", "ModelError", "NotEnoughData", "Problem", "Robot",
    "RobotLoadError", "Sigmas", "Simulation", "Targets", "UnknownFrame", "UnknownJoint",
    "UnknownRobot", "Verification", "build_problem", "calibrate", "compensate", "from_arrays",
    "load_robot", "map_program", "read_csv", "simulate", "simulate_attained",
    "simulate_contact", "verify", "write_csv",
]
