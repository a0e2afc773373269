"""Position measurement of a marker (laser tracker, optical tracker, camera) [m].

Residual: predicted minus measured position, in the sensor frame [m]. Jacobian: the
translation moves by ``R_m v`` for a local twist ``[v, w]`` of the marker frame.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .kind import ResidualKind, _rmul

#: [e_x]x, [e_y]x, [e_z]x stacked (9, 3): row 3a + i of [e_a]x
_SKEW_BASIS = np.vstack([pin.skew(e) for e in np.eye(3)])


def position_residual(p_m: np.ndarray, p_meas: np.ndarray) -> np.ndarray:
    """Residual: predicted minus measured positions (N, 3) [m] (the Jacobian rows are
    assembled in ``Problem.residuals``)."""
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
        """The rows of ``blk`` (docs/DESIGN.md, "residual Jacobians"): with the link frame's
        local twist Jg, the marker Mk = (Rk, tk), the sensor B and the predicted marker pose
        (R, p) in the sensor frame: geometry R_B R_f [I, -[tk]x] Jg; base R_B V_lin -
        [p - t_B]x W; marker R Jk_lin."""
        k, f, n = m.index, prob.frame_ids[m.index], ctx.n
        pred, sp = ctx.pred, prob.layout.sigma_of(blk, ctx.sigmas)  # the block's weight
        rows = blk.rows
        r[rows] = position_residual(pred.p[k], m.position).ravel() / sp
        if J is None:
            return
        Mk = ctx.Ms[k]
        Jk = ctx.Jk[k]
        Jr = J[rows].reshape(n, 3, prob.n)
        if ctx.ng:  # (R_B R_f [I, -[tk]x]) per pose, then one batched product
            # R_B R_f = R R_k^T (R the predicted marker rotation)
            C = np.empty((3, 6))
            C[:, :3], C[:, 3:] = Mk.rotation.T, Mk.rotation.T @ -pin.skew(Mk.translation)
            np.matmul(_rmul(pred.R[k], C / sp), ctx.Jg[f], out=Jr[:, :, :ctx.ng])
        # [q]x W = sum_a q_a [e_a]x W: one product with the three [e_a]x W stacked
        q = pred.p[k] - ctx.B.translation
        G = (_SKEW_BASIS @ (ctx.W / sp)).reshape(3, -1)
        Jr[:, :, ctx.base_cols] = ctx.BV / sp - (q @ G).reshape(n, 3, -1)
        Jr[:, :, ctx.marker_cols[k]] = _rmul(pred.R[k], Jk[:3] / sp)

    def errors(self, m, pred_p):
        return pred_p - m.position
