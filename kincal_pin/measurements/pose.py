"""Orientation part of a pose measurement (camera, optical tracker, attitude sensor) [rad].

Residual: ``log3(R_meas^T R_pred)`` [rad]; Jacobian: ``Jlog3`` times the angular part of the
marker frame's local twist (``fast_path``). ``log3``/``Jlog3`` are Pinocchio's, batched over
poses with numpy in the leaf module ``lie`` (same formulas; checked against Pinocchio in the
tests), falling back to Pinocchio itself near a half turn.
"""

from __future__ import annotations

import numpy as np

# (the batched log3 / Jlog3 and skew live in the leaf module ``lie``; named here too, where
# they were first)
from ..lie import SMALL, log3_batch, log3_jlog3, log3_jlog3_batch, skew  # noqa: F401
from .kind import ResidualKind


def orientation_residual_and_jlog3(R_m: np.ndarray, R_meas: np.ndarray):
    """Residual log3(R_meas^T R_m) (N, 3) [rad] and its Jlog3 (N, 3, 3)."""
    return log3_jlog3(np.transpose(R_meas, (0, 2, 1)) @ R_m)


def orientation_residual(R_m: np.ndarray, R_meas: np.ndarray) -> np.ndarray:
    """Residual log3(R_meas^T R_m) (N, 3) [rad] (with its Jlog3:
    ``orientation_residual_and_jlog3``)."""
    return log3_batch(np.transpose(R_meas, (0, 2, 1)) @ R_m)


class Orientation(ResidualKind):
    """A marker's orientation in a sensor's frame: log3(R_meas^T R_pred) [rad], 3 rows (a
    pose marker has a position block and an orientation block)."""

    name = "orientation"
    rows_per_pose = 3
    unit = "rad"
    sigma = "orientation"
    columns = ("phix{k}", "phiy{k}", "phiz{k}")
    description = "marker orientation in the sensor frame [rad] (roll-pitch-yaw columns)"
    blind_spot = ("an orientation cannot see translations: no length parameter of the marker, "
                  "the sensor frame or the joints' positions")
    marker_frame = "rotation"

    def fill(self, prob, ctx, m, blk, r, J) -> None:
        """Rows: residual log3(E), E = R_meas^T R; Jacobian Jlog3(E) Ml_ang (the identity for
        Jlog3 in the kinematic Jacobian); both over sigma (``fast_path.MarkerRows``). Computed
        from E^T = R^T R_meas: log3(E^T) = -log3(E) and Jlog3(E^T) = Jlog3(E)^T exactly
        (``lie.log3_jlog3_batch``)."""
        k, n = m.index, ctx.n
        R, _ = ctx.sensor[k]
        so = prob.layout.sigma_of(blk, ctx.sigmas)  # the block's weight
        rows = r[blk.rows].reshape(n, 3)
        ET = np.transpose(R, (0, 2, 1)) @ m.rotation
        if J is None:
            np.multiply(log3_batch(ET), -1 / so, out=rows)
            return
        # (the same residuals with the kinematic Jacobian: one log3 for both)
        wT, JT = log3_jlog3(ET)  # -log3(E), Jlog3(E)^T
        np.multiply(wT, -1 / so, out=rows)
        ctx.put(J[blk.rows].reshape(n, 3, -1), k,
                1 / so if ctx.kinematic else JT.transpose(0, 2, 1) * (1 / so), "ang")

    def errors(self, m, pred_R):
        return orientation_residual(pred_R, m.rotation)
