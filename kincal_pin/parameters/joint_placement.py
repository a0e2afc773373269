"""Full joint-placement errors: six per joint, ``M_j <- M_j * exp6(xi_j)``.

``xi_j = [tx, ty, tz, rx, ry, rz]`` is a twist in the joint's parent-side frame
[m, rad]. The Jacobian is Pinocchio's frame kinematic regressor times the right Jacobian
of exp6, so it is exact at any ``xi``.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .base import AXES, AXIS_UNITS, ErrorModel, Parameter


class JointPlacementErrors(ErrorModel):
    kind = "full"

    def __init__(self, model: pin.Model, joint_ids: list[int]):
        self.joint_ids = list(joint_ids)
        params = [Parameter(f"{model.names[j]}.{a}", u, "placement")
                  for j in self.joint_ids for a, u in zip(AXES, AXIS_UNITS)]
        super().__init__(params)
        self._nominal = [model.jointPlacements[j].copy() for j in self.joint_ids]
        cols = np.concatenate([np.arange(6 * (j - 1), 6 * j) for j in self.joint_ids])
        self._cols = cols
        self._jr = np.zeros((len(self.joint_ids), 6, 6))

    def apply(self, model, x):
        for k, j in enumerate(self.joint_ids):
            model.jointPlacements[j] = self._nominal[k] * pin.exp6(x[6 * k:6 * k + 6])

    def prepare(self, model, x):
        for k in range(len(self.joint_ids)):
            self._jr[k] = pin.Jexp6(x[6 * k:6 * k + 6])
        self._jr_identity = bool(np.allclose(x, 0.0))

    def frame_jacobian(self, model, data, frame_id):
        reg = pin.computeFrameKinematicRegressor(model, data, frame_id, pin.LOCAL)
        J = reg[:, self._cols]
        if self._jr_identity:
            return J
        n = len(self.joint_ids)
        return np.einsum("iak,akl->ial", J.reshape(6, n, 6), self._jr).reshape(6, 6 * n)
