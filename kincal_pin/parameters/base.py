"""The error-model interface: named scalar parameters that perturb a Pinocchio model.

A geometric error model owns a block of parameters ``x`` (zero = nominal). It knows how to
perturb a copy of the nominal model exactly (``apply``), and how the placement of a frame
moves, to first order, when ``x`` moves: a 6 x n matrix per pose of the frame's local twist
[m, rad] per unit parameter, from Pinocchio quantities recorded per pose (``record``) and
combined for all poses at once with numpy (``finish``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

AXES = ("tx", "ty", "tz", "rx", "ry", "rz")
AXIS_UNITS = ("m", "m", "m", "rad", "rad", "rad")
#: the scale of a compliance [rad/(N m) or m/N] where a length or an angle scale is asked for
COMPLIANCE_SCALE = 2e-5
#: the tolerance of a geometric error its model does not declare: length [m], angle [rad]
DEFAULT_TOLERANCE = (1e-3, np.deg2rad(0.1))


def unit_scale(unit: str, length: float, angle: float) -> float:
    """``length`` for a parameter in m, ``angle`` in rad, ``COMPLIANCE_SCALE`` otherwise."""
    return length if unit == "m" else angle if unit == "rad" else COMPLIANCE_SCALE


def display(unit: str) -> tuple[float, str]:
    """(scale, label) to print a value in ``unit``: mm, deg, urad/(N m), um/N."""
    return {"m": (1e3, "mm"), "rad": (np.rad2deg(1), "deg"), "rad/(N m)": (1e6, "urad/(N m)"),
            "m/N": (1e6, "um/N")}.get(unit, (1.0, unit))


@dataclass(frozen=True)
class Parameter:
    """One scalar parameter: ``name`` (``<joint or frame>.<component>``), ``unit``, ``group``."""

    name: str
    unit: str
    group: str


class ErrorModel(ABC):
    """A block of geometric parameters."""

    #: short name used in reports and in ``params=`` ("full", "offsets", "dh", "mdh")
    kind: str = ""

    def __init__(self, parameters: list[Parameter]):
        self.parameters = parameters

    @property
    def has_offsets(self) -> bool:
        """Whether the block overrides ``offsets`` (the evaluations skip the call if not)."""
        return type(self).offsets is not ErrorModel.offsets

    @property
    def has_pose_offsets(self) -> bool:
        """Whether the block overrides ``pose_offsets``."""
        return type(self).pose_offsets is not ErrorModel.pose_offsets

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.parameters]

    def __len__(self) -> int:
        return len(self.parameters)

    @abstractmethod
    def apply(self, model: pin.Model, x: np.ndarray) -> None:
        """Perturb ``model`` (a copy of the nominal one) in place by parameter values ``x``."""

    def offsets(self, x: np.ndarray, nv: int) -> np.ndarray | None:
        """Tangent-space joint offsets added to every reading [rad or m], or None."""
        return None

    def pose_offsets(self, x: np.ndarray, nv: int) -> np.ndarray | None:
        """(N, nv) offsets that differ per pose of the problem's own measurements (joint
        deflections under load), or None."""
        return None

    #: the per-pose Pinocchio quantities ``record`` reads: "fk" (joint placements only) or
    #: "joint_jacobians" (``computeJointJacobians`` was called for this pose)
    needs: str = "fk"
    #: True when ``record`` itself updates ``data.oMf[frame_id]`` (saves a call per pose)
    updates_frame: bool = False

    def prepare(self, model: pin.Model, x: np.ndarray) -> None:  # noqa: B027 (optional hook)
        """Cache what ``record``/``finish`` need at values ``x`` (once per evaluation)."""

    @abstractmethod
    def record(self, model: pin.Model, data: pin.Data, frame_id: int) -> np.ndarray:
        """Per-pose raw Jacobian data of frame ``frame_id`` (an array of fixed shape).

        Called after the kinematics of one configuration of the perturbed ``model``; kept
        to the Pinocchio call(s) alone, the rest is batched in ``finish``.
        """

    def finish(self, raw: np.ndarray) -> np.ndarray:
        """(N, 6, n) local-twist Jacobian [m or rad per unit parameter] from the stacked
        ``record`` outputs of N poses."""
        return raw
