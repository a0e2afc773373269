"""Error models: named scalar parameters that perturb the Pinocchio model.

One file per model: ``joint_placement`` (full, 6 per joint), ``joint_offsets``, ``dh``
(DH and Hayati MDH), ``frames`` (sensor-to-base and marker transforms), ``loop_geometry``
(closed-loop robots: joint placements, loop frames, actuator zeros, declared physical
parameters), ``compliance`` (joint deflection = compliance x gravity torque). ``models``:
the registry of named models (``params=``) built from these blocks.
"""

from .base import ErrorModel, Parameter
from .compliance import JointCompliance
from .dh import DHErrors, convert_to_dh
from .frames import FrameBlock
from .joint_offsets import JointOffsets
from .joint_placement import JointPlacementErrors
from .loop_geometry import LoopGeometryErrors

__all__ = ["ErrorModel", "Parameter", "DHErrors", "convert_to_dh", "FrameBlock", "JointOffsets",
           "JointPlacementErrors", "JointCompliance", "LoopGeometryErrors"]
