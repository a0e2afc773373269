"""kincal_pin: model-based kinematic calibration on Pinocchio and URDF."""

from .errors import KincalError
from .robot import Robot, load_robot

__version__ = "0.1.0"
__all__ = ["KincalError", "Robot", "load_robot"]
