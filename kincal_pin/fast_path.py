"""The identification Jacobian of the most common problem, in a score of array operations.

The case: one marker (pose, position or orientation) on a serial chain whose first joint
hangs from the universe, the full joint-placement model (``full``, ``shrunk``), pose
residuals: a camera, a laser tracker or an attitude sensor on an arm. ``Problem.residuals``
takes this path when it asks for the Jacobian; the general path gives the same rows to
round-off (tests), and both are checked against finite differences.

What makes it short:

- The marker is a Pinocchio frame of a work model of its own (placement: the link frame's
  times ``M_k``, set per evaluation), so the one frame kinematic regressor per pose is
  already the marker's local twist per joint-placement error ``G`` (n, 6, 6 n_joints).
- The root joint's block of ``G`` is ``Ad(Y)``, ``Y = oMm^-1 M_0`` (``M_0`` the root joint's
  placement), so it gives the marker's pose ``oMm = M_0 Y^-1`` and the base columns:
  ``B exp6(V dz) oMm = B oMm exp6(Ad(oMm^-1) V dz)``, ``Ad(oMm^-1) = Ad(Y) Ad(M_0^-1)``.
- The marker's local Jacobian per parameter
  ``Ml = [G blockdiag(Jexp6(xi_j)) | Ad(Y) Ad(M_0^-1) V | Jk]`` (n, 6, n_x) then gives every
  measurement row in one batched product per kind:

      position rows      R_pred Ml_lin / sigma_p       R_pred = R_B R_0 R_Y^T
      orientation rows   Jlog3(E) Ml_ang / sigma_o     E = R_meas^T R_pred

  (``log3_jlog3_batch`` of ``E^T = R_pred^T R_meas``, which is ``-log3(E)`` and ``Jlog3(E)^T``
  exactly.)
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .measurements.pose import log3_jlog3_batch
from .parameters.joint_placement import JointPlacementErrors
from .problem import _pose_from_regressor, _regressor_root

class OneMarkerPath:
    """Residuals and Jacobian of a one-marker, full-model, serial problem (see the module)."""

    @classmethod
    def for_problem(cls, prob) -> "OneMarkerPath | None":
        """This path for ``prob`` if its case is the one above, else None."""
        if prob.robot.kinematics.closed or prob.residual_kind != "pose" or len(prob.meas.markers) != 1:
            return None
        if {b.kind for b in prob.layout} - {"position", "orientation"}:
            return None  # (a tool-point kind: the general path)
        if len(prob.blocks) != 1 or type(prob.blocks[0]) is not JointPlacementErrors:
            return None
        fid = prob.frame_ids[prob.meas.markers[0].index]
        root = _regressor_root(prob.nominal, fid)
        return None if root is None else cls(prob, fid, root)

    def __init__(self, prob, fid: int, root: int):
        """``root``: the first joint of the marker link's chain (its parent the universe)."""
        self.prob = prob
        self.block = prob.blocks[0]
        self.marker = prob.meas.markers[0]
        model = prob.nominal.copy()
        link = model.frames[fid]
        self._link_placement = link.placement.copy()
        self.frame = model.addFrame(pin.Frame("kincal_marker", link.parentJoint, fid,
                                              link.placement, pin.FrameType.OP_FRAME))
        self.model, self.data = model, model.createData()
        self.root, self._root_cols = root, slice(6 * (root - 1), 6 * root)
        n, nx = len(prob.qs), prob.n
        # (allocated per evaluation, not kept: with freed memory reused they cost ~1 us, and
        # a problem of 10^5 poses would otherwise hold 0.4 GB between evaluations)
        self._shapes = (n, 6, 6 * (model.njoints - 1)), (n, 6, nx)
        m = self.marker
        self._R_meas = np.ascontiguousarray(m.rotation) if m.has_orientation else None
        self._ng = prob.n_geometric
        nb = len(prob.blocks)
        self._base_cols, self._marker_cols = prob._slices[nb], prob._slices[nb + 1]

    def residuals(self, x: np.ndarray, kinematic: bool = False):
        """Weighted residuals (n_residuals,) and Jacobian (n_residuals, n) at x; the prior's
        rows are left to the problem."""
        prob, b, m, model, data = self.prob, self.block, self.marker, self.model, self.data
        xg, xb, xm = x[:self._ng], x[self._base_cols], x[self._marker_cols]
        b.apply(model, xg)
        b.prepare(model, xg)
        base, mk = prob.base, prob.markers[m.index]
        B, V = base.placement_and_jacobian(xb)
        Mk, Jk = mk.placement_and_jacobian(xm)
        model.frames[self.frame].placement = self._link_placement * Mk
        raw, f = np.empty(self._shapes[0]), self.frame
        fk, reg, L = pin.forwardKinematics, pin.computeFrameKinematicRegressor, pin.LOCAL
        for i, q in enumerate(prob.reading_rows):
            fk(model, data, q)
            raw[i] = reg(model, data, f, L)
        n = len(raw)
        # the marker's predicted pose in the sensor frame from the root block Ad(Y): the
        # pose B oMm = (B M_0) Y^-1 that _pose_from_regressor reads for the placement B M_0
        M0 = model.jointPlacements[self.root]
        root = raw[:, :, self._root_cols]
        Rp, p = _pose_from_regressor(root, B * M0)
        RpT = Rp.transpose(0, 2, 1)  # (contiguous: Rp is a transposed view)
        r = np.empty(prob.n_residuals)
        J = np.empty((prob.n_residuals, prob.n))
        # the marker's local Jacobian: geometry joint by joint, base, marker
        Ml, ng = np.empty(self._shapes[1]), self._ng
        b.finish(raw, out=Ml[:, :, :ng])
        Ml[:, :, self._base_cols] = (root.reshape(6 * n, 6) @ (M0.inverse().action @ V)
                                     ).reshape(n, 6, 6)
        Ml[:, :, self._marker_cols] = Jk
        row, sp, so = 0, prob.sigmas.position, prob.sigmas.orientation
        if m.has_position:
            np.divide(p - m.position, sp, out=r[:3 * n].reshape(n, 3))
            np.matmul(Rp * (1 / sp), Ml[:, :3], out=J[:3 * n].reshape(n, 3, -1))
            row = 3 * n
        if m.has_orientation:
            wT, JT = log3_jlog3_batch(RpT @ self._R_meas)  # -log3(E), Jlog3(E)^T
            np.multiply(wT, -1 / so, out=r[row:row + 3 * n].reshape(n, 3))
            Jo = J[row:row + 3 * n].reshape(n, 3, -1)
            if kinematic:  # the predicted orientation's own Jacobian (no Jlog3)
                np.multiply(Ml[:, 3:], 1 / so, out=Jo)
            else:
                np.matmul(JT.transpose(0, 2, 1) * (1 / so), Ml[:, 3:], out=Jo)
            row += 3 * n
        J[row:] = 0.0
        return r, J
