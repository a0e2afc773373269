"""Position measurement of a marker (laser tracker, optical tracker, camera) [m].

Residual: predicted minus measured position, in the sensor frame [m]. Jacobian: the
translation moves by ``R_m v`` for a local twist ``[v, w]`` of the marker frame: the rows are
``R_pred Ml_lin / sigma`` (``fast_path``: ``Ml`` the marker frame's local twist per parameter).
"""

from __future__ import annotations

import numpy as np

from .kind import ResidualKind


def position_residual(p_m: np.ndarray, p_meas: np.ndarray) -> np.ndarray:
    """Residual: predicted minus measured positions (N, 3) [m]."""
    return p_m - p_meas


class Position(ResidualKind):
    """A marker's position in a sensor's frame: predicted minus measured [m], 3 rows."""

    name = "position"
    rows_per_pose = 3
    unit = "m"
    sigma = "position"
    columns = ("x{k}", "y{k}", "z{k}")
    description = "marker position in the sensor frame [m]"
    blind_spot = ("a position cannot see the marker's orientation on its link (3 "
                  "parameters, not requested for a position-only marker)")

    def fill(self, prob, ctx, m, blk, r, J) -> None:
        """The rows of ``blk`` (docs/DESIGN.md, "residual Jacobians"): with the predicted
        marker pose (R, p) in the sensor frame and the marker frame's local twist per
        parameter ``Ml`` (``fast_path.MarkerRows``): residual p - p_meas, Jacobian R Ml_lin,
        both over sigma."""
        k, n = m.index, ctx.n
        R, p = ctx.sensor[k]
        sp = prob.layout.sigma_of(blk, ctx.sigmas)  # the block's weight
        np.divide(position_residual(p, m.position), sp, out=r[blk.rows].reshape(n, 3))
        if J is not None:
            ctx.put(J[blk.rows].reshape(n, 3, -1), k, 1 / sp, "point")

    def errors(self, m, pred_p):
        return pred_p - m.position
