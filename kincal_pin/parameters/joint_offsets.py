"""Joint offsets: the true joint value is the reading plus a constant [rad or m]."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..robot import is_prismatic
from .base import ErrorModel, Parameter


class JointOffsets(ErrorModel):
    kind = "offsets"

    def __init__(self, model: pin.Model, joint_ids: list[int]):
        self.joint_ids = [j for j in joint_ids if model.joints[j].nv == 1]
        params = [Parameter(f"{model.names[j]}.offset", "m" if is_prismatic(model, j) else "rad",
                            "offset") for j in self.joint_ids]
        super().__init__(params)
        self.v_idx = np.array([model.joints[j].idx_v for j in self.joint_ids], dtype=int)

    def apply(self, model, x):
        pass  # offsets act on the readings, see offsets()

    def offsets(self, x, nv):
        dv = np.zeros(nv)
        dv[self.v_idx] = x
        return dv

    needs = "joint_jacobians"

    def record(self, model, data, frame_id):
        # d(frame)/d(offset) is the joint Jacobian column: no regressor needed
        return pin.getFrameJacobian(model, data, frame_id, pin.LOCAL)

    def finish(self, raw):
        return raw[:, :, self.v_idx]
