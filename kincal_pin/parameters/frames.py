"""The unknown frames: sensor-to-base transform and each marker's pose on its link.

Both are parameterized as a twist about a reference placement, ``T = T_ref * exp6(xi)``
[m, rad]; the reference comes from the closed-form initialization (``solvers/frames_init``)
or from the user. A position-only marker has three parameters (its translation).
"""

from __future__ import annotations

import functools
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
        rotation_only: three rotation parameters (a marker seen by an orientation-only
            sensor: its translation on the link has no effect).
        known: the placement is known (given by the user): its parameters stay at zero and
            the identifiability analysis does not count them.
    """

    name: str
    reference: pin.SE3
    full: bool = True
    known: bool = False
    rotation_only: bool = False

    @property
    def _cols(self) -> slice:
        return slice(0, 6) if self.full else slice(3, 6) if self.rotation_only else slice(0, 3)

    @property
    def parameters(self) -> list[Parameter]:
        c = self._cols
        return list(_parameters(self.name, c.start, c.stop))

    def __len__(self) -> int:
        return self._cols.stop - self._cols.start

    def twist(self, x: np.ndarray) -> np.ndarray:
        out = np.zeros(6)
        out[self._cols] = x
        return out

    def placement(self, x: np.ndarray) -> pin.SE3:
        return self.reference * pin.exp6(self.twist(x))

    def right_jacobian(self, x: np.ndarray) -> np.ndarray:
        """(6, len) local twist of the placement per unit parameter."""
        J = pin.Jexp6(self.twist(x))
        return J[:, self._cols]

    def placement_and_jacobian(self, x: np.ndarray) -> tuple[pin.SE3, np.ndarray]:
        """``placement(x)`` and ``right_jacobian(x)`` from one twist."""
        z = self.twist(x)
        return self.reference * pin.exp6(z), pin.Jexp6(z)[:, self._cols]


@functools.lru_cache(maxsize=256)
def _parameters(name: str, start: int, stop: int) -> tuple[Parameter, ...]:
    """A frame block's parameters (immutable), made once per name and columns (``_cols``):
    every problem builds its frame blocks anew (12 dataclasses of a pose marker's problem
    each time)."""
    c = slice(start, stop)
    return tuple(Parameter(f"{name}.{a}", u, "frames")
                 for a, u in zip(AXES[c], AXIS_UNITS[c], strict=True))
