"""The unknown frames: sensor-to-base transform and each marker's pose on its link.

Both are parameterized as a twist about a reference placement, ``T = T_ref * exp6(xi)``
[m, rad]; the reference comes from the closed-form initialization (``solvers/frames_init``)
or from the user. A position-only marker has three parameters (its translation).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .base import AXES, AXIS_UNITS, Parameter


@dataclass
class FrameBlock:
    """Parameters of one unknown frame.

    Attributes:
        name: ``"base"`` or ``"marker<k>"``.
        reference: the placement at zero parameters.
        full: six parameters (pose) or three (position only).
        known: the placement is known (given by the user): its parameters stay at zero and
            the identifiability analysis does not count them.
    """

    name: str
    reference: pin.SE3
    full: bool = True
    known: bool = False

    @property
    def parameters(self) -> list[Parameter]:
        axes = AXES if self.full else AXES[:3]
        return [Parameter(f"{self.name}.{a}", u, "frames") for a, u in zip(axes, AXIS_UNITS)]

    def __len__(self) -> int:
        return 6 if self.full else 3

    def twist(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(x, float) if self.full else np.concatenate([x, np.zeros(3)])

    def placement(self, x: np.ndarray) -> pin.SE3:
        return self.reference * pin.exp6(self.twist(x))

    def right_jacobian(self, x: np.ndarray) -> np.ndarray:
        """(6, len) local twist of the placement per unit parameter."""
        J = pin.Jexp6(self.twist(x))
        return J if self.full else J[:, :3]
