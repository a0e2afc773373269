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
                  for j in self.joint_ids for a, u in zip(AXES, AXIS_UNITS, strict=True)]
        super().__init__(params)
        self._nominal = [model.jointPlacements[j].copy() for j in self.joint_ids]
        cols = np.concatenate([np.arange(6 * (j - 1), 6 * j) for j in self.joint_ids])
        self._cols = None if np.array_equal(cols, np.arange(6 * (model.njoints - 1))) else cols
        # per joint the right Jacobian of exp6 at its twist, stacked (n_joints, 6, 6)
        self._jr = np.tile(np.eye(6), (len(self.joint_ids), 1, 1))

    def apply(self, model, x):
        placements, exp6 = model.jointPlacements, pin.exp6
        for k, (j, M0) in enumerate(zip(self.joint_ids, self._nominal, strict=True)):
            placements[j] = M0 * exp6(x[6 * k:6 * k + 6])

    #: the regressor call updates data.oMf[frame] itself
    updates_frame = True
    #: record() is the frame's whole kinematic regressor (every joint's block)
    records_full_regressor = True

    def prepare(self, model, x):
        # the right Jacobians of exp6, applied joint by joint to all poses in one product
        self._jr_identity = not x.any()
        if not self._jr_identity:
            jr, jexp6 = self._jr, pin.Jexp6
            for k in range(len(jr)):
                jr[k] = jexp6(x[6 * k:6 * k + 6])

    def record(self, model, data, frame_id):
        # also updates data.oMf[frame_id]
        return pin.computeFrameKinematicRegressor(model, data, frame_id, pin.LOCAL)

    def finish(self, raw, out=None):
        """The chain's columns of the regressors ``raw`` (N, 6, 6 (njoints - 1)) times the
        right Jacobians of exp6: (N, 6, 6 n_joints), written into ``out`` if given (an
        array or a view of that shape whose first two axes merge into one, e.g. a slice of
        the last axis of a contiguous array)."""
        J = raw if self._cols is None else raw[:, :, self._cols]
        if self._jr_identity:
            if out is None:
                return J
            out[...] = J
            return out
        # joint k's columns of every row, (n_joints, rows, 6) @ (n_joints, 6, 6): the
        # block-diagonal product without its zero blocks
        nj = len(self.joint_ids)
        out = np.empty(J.shape) if out is None else out
        blocks = out.reshape(-1, nj, 6)
        if not np.may_share_memory(blocks, out):  # (reshape copied: the product would be lost)
            raise ValueError("finish(out=...): out's first two axes must merge into one")
        np.matmul(J.reshape(-1, nj, 6).transpose(1, 0, 2), self._jr, out=blocks.transpose(1, 0, 2))
        return out
