"""Plain facts about a description's geometry, shared by the loader (``robot.py``) and the
loop definitions (``loops/``) without either importing the other: the bounds on its numbers
and the kind of a Pinocchio joint. A leaf: it imports nothing of kincal_pin."""

from __future__ import annotations

import pinocchio as pin

#: |xyz| [m] of a joint origin or loop frame beyond which a description is refused: the largest
#: robots (gantries, cranes) span tens of metres; 1 km is past any of them while keeping
#: float64 positions exact to 1e-13 m (an origin of 1e308 loads, then every residual is inf)
MAX_LENGTH_M = 1e3
#: |rpy| [rad] of an origin beyond which it is refused: +-2 pi is the natural range; 100 rad
#: (16 turns) leaves room for generated files and is no angle anyone means
MAX_ANGLE_RAD = 100.0


def is_prismatic(model: pin.Model, joint_id: int) -> bool:
    """True for a translational one-dof joint of a Pinocchio model."""
    short = model.joints[joint_id].shortname()
    return "Prismatic" in short or short.startswith("JointModelP")


__all__ = ["MAX_ANGLE_RAD", "MAX_LENGTH_M", "is_prismatic"]
