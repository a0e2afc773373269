"""Joint compliance (elastostatic model): each joint yields to the gravity torque it carries
by its compliance, ``dq_j = -c_j tau_j(q)`` [rad = rad/(N m) x N m; m/N x N for prismatic
joints]: ``tau = g(q)`` is the torque the joint must exert to hold the arm (Pinocchio's
generalized gravity), the arm sags the other way, and ``c_j >= 0`` for a physical joint.

The torques come from Pinocchio (``computeGeneralizedGravity``) on the nominal model with the
URDF's link inertias, at the read configuration, plus an optional payload: a point mass
[kg] at the origin of the (first) marker's link (``Measurements.payload_kg``, the CLI's
``--payload-kg``). They are computed once per problem (they do not depend on the
parameters), so the model is exact in the compliances and its Jacobian is the joint
Jacobian column times the torque, per pose.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..errors import ModelError
from ..robot import is_prismatic
from .base import ErrorModel, Parameter

#: units of a compliance parameter
UNITS = {False: "rad/(N m)", True: "m/N"}
#: the default scale of compliances (simulation, search bounds): 2e-5 rad/(N m), about
#: 0.1 deg under 100 N m
DEFAULT = 2e-5


class JointCompliance(ErrorModel):
    kind = "compliance"
    needs = "joint_jacobians"

    def __init__(self, model: pin.Model, joint_ids: list[int], qs: np.ndarray,
                 payload: dict | None = None):
        """``qs``: (N, nq) read configurations; ``payload``: {frame id: mass [kg]}."""
        self.joint_ids = [j for j in joint_ids if model.joints[j].nv == 1]
        params = [Parameter(f"{model.names[j]}.compliance", UNITS[is_prismatic(model, j)],
                            "compliance") for j in self.joint_ids]
        super().__init__(params)
        self.v_idx = np.array([model.joints[j].idx_v for j in self.joint_ids], dtype=int)
        m = model.copy()
        for fid, mass in (payload or {}).items():
            f = model.frames[fid]
            m.appendBodyToJoint(f.parentJoint, pin.Inertia(mass, f.placement.translation,
                                                            np.zeros((3, 3))), pin.SE3.Identity())
        data = m.createData()
        self.tau = np.array([pin.computeGeneralizedGravity(m, data, q)[self.v_idx] for q in qs])
        if not np.any(self.tau):
            raise ModelError("the compliance model needs link inertias: the robot's gravity "
                             "torques are zero on these poses (no <inertial> in the URDF?)")

    def apply(self, model, x):
        pass  # deflections act on the readings, per pose: see pose_offsets()

    def pose_offsets(self, x, nv):
        """(N, nv) deflections [rad or m] to add to each pose's reading."""
        out = np.zeros((len(self.tau), nv))
        out[:, self.v_idx] = -self.tau * np.asarray(x, float)
        return out

    def record(self, model, data, frame_id):
        return pin.getFrameJacobian(model, data, frame_id, pin.LOCAL)

    def finish(self, raw):
        return raw[:, :, self.v_idx] * -self.tau[:, None, :]
