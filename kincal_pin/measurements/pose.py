"""Orientation part of a pose measurement (camera, optical tracker, attitude sensor) [rad].

Residual: ``log3(R_meas^T R_pred)`` [rad]; Jacobian: ``Jlog3`` times the angular part of the
marker frame's local twist. ``log3``/``Jlog3`` are Pinocchio's, batched here over poses with
numpy (same formulas; checked against Pinocchio in the tests), falling back to Pinocchio
itself near a half turn.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .kind import ResidualKind, _rmul


def skew(w: np.ndarray) -> np.ndarray:
    """[w]x of one vector (3,) -> (3, 3), or batched (..., 3) -> (..., 3, 3)."""
    w = np.asarray(w, float)
    S = np.zeros(w.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2], S[..., 1, 2] = -w[..., 2], w[..., 1], -w[..., 0]
    S[..., 1, 0], S[..., 2, 0], S[..., 2, 1] = w[..., 2], -w[..., 1], w[..., 0]
    return S


def log3_batch(E: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations -> (N, 3) rotation vectors [rad]."""
    c = np.clip((np.trace(E, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)
    th = np.arccos(c)
    v = np.stack([E[:, 2, 1] - E[:, 1, 2], E[:, 0, 2] - E[:, 2, 0], E[:, 1, 0] - E[:, 0, 1]], 1)
    small = th < 1e-4
    s = np.sin(th)
    k = np.where(small, 0.5 + th ** 2 / 12, th / (2 * np.where(small, 1.0, s)))
    w = k[:, None] * v
    for i in np.flatnonzero(th > np.pi - 1e-3):
        w[i] = pin.log3(E[i])
    return w


#: below this many poses Pinocchio's own log3 / Jlog3, pose by pose, beat the batched numpy
#: (whose ~20 array operations cost ~40 us whatever the size; measured crossover ~45 poses)
SMALL = 40


#: the entries (2,1), (0,2), (1,0) of a flattened 3x3 matrix: the vector of a skew one
_VEE = np.array([7, 2, 3])
#: the entries (1,2), (2,0), (0,1): their mirror images
_VEE_T = np.array([5, 6, 1])


def log3_jlog3_batch(E: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3, 3) rotations -> their rotation vectors w (N, 3) [rad] and Jlog3 (N, 3, 3), in
    one pass: with A = E - E^T = [v]x (v = 2 sin(th) u), w = k v, k = th / (2 sin th), and
    Jlog3 = I + [w]x / 2 + a [w]x^2 = (1 - a th^2) I + [w]x / 2 + a w w^T,
    a = 1/th^2 - (1 + cos th) / (2 th sin th) (Pinocchio's formulas; th = atan2(|v| / 2,
    (tr E - 1) / 2), accurate at small angles). Near a half turn (th > pi - 1e-3, where v
    vanishes) each pose goes to Pinocchio. log3(E^T) = -log3(E) and Jlog3(E^T) = Jlog3(E)^T
    hold exactly here (v and [w]x change sign, the rest is even)."""
    n = len(E)
    E9 = E.reshape(n, 9)
    v = E9[:, _VEE] - E9[:, _VEE_T]
    r2 = np.sqrt(np.einsum("ni,ni->n", v, v))  # 2 sin th
    tr1 = E9[:, ::4].sum(1) - 1.0  # 2 cos th
    th = np.arctan2(r2, tr1)
    th2 = th * th
    lo, hi = th.min(), th.max()
    if lo < 1e-4:  # second-order series there (0 / 0 at the identity)
        small = th < 1e-4
        r2, th2_ = np.where(small, 1.0, r2), np.where(small, 1.0, th2)
        k = th / r2
        a = (1 - (tr1 + 2) * (0.5 * k)) / th2_
        k[small] = 0.5 + th2[small] / 12
        a[small] = 1 / 12 + th2[small] / 720
    else:  # k = th / (2 sin th), a = (1 - (1 + cos th) k) / th^2
        k = th / r2
        a = (1 - (tr1 + 2) * (0.5 * k)) / th2
    w = k[:, None] * v
    # a w w^T, then the diagonal (1 - a th^2) and the skew part [w]x / 2 added in place
    J = (a[:, None] * w)[:, :, None] * w[:, None, :]
    J9 = J.reshape(n, 9)
    J9[:, ::4] += (1.0 - a * th2)[:, None]
    h = 0.5 * w
    J9[:, _VEE] += h
    J9[:, _VEE_T] -= h
    if hi > np.pi - 1e-3:
        for i in np.flatnonzero(th > np.pi - 1e-3):
            w[i] = pin.log3(E[i])
            J[i] = pin.Jlog3(E[i])
    return w, J


def orientation_residual_and_jlog3(R_m: np.ndarray, R_meas: np.ndarray):
    """Residual log3(R_meas^T R_m) (N, 3) [rad] and its Jlog3 (N, 3, 3)."""
    E = np.transpose(R_meas, (0, 2, 1)) @ R_m
    if len(E) >= SMALL:
        return log3_jlog3_batch(E)
    r = np.empty((len(E), 3))
    J = np.empty((len(E), 3, 3))
    for i, Ei in enumerate(E):
        r[i] = pin.log3(Ei)
        J[i] = pin.Jlog3(Ei)
    return r, J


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
        """Rows: geometry L Rk^T Jg_ang; base L R^T W; marker L Jk_ang (L = Jlog3 of the
        residual, or the identity for the kinematic Jacobian)."""
        k, f, n = m.index, prob.frame_ids[m.index], ctx.n
        pred, so = ctx.pred, prob.layout.sigma_of(blk, ctx.sigmas)  # the block's weight
        rows = blk.rows
        if J is not None and not ctx.kinematic:
            ro, L = orientation_residual_and_jlog3(pred.R[k], m.rotation)
        else:
            ro, L = orientation_residual(pred.R[k], m.rotation), None
        r[rows] = ro.ravel() / so
        if J is None:
            return
        Mk = ctx.Ms[k]
        Jk = ctx.Jk[k]
        Jr = J[rows].reshape(n, 3, prob.n)
        Rt = np.transpose(pred.R[k], (0, 2, 1))
        if ctx.ng:
            LRk = (Mk.rotation.T / so) if L is None else L @ (Mk.rotation.T / so)
            np.matmul(LRk, ctx.Jg[f][:, 3:], out=Jr[:, :, :ctx.ng])
        RtW = _rmul(Rt, ctx.W / so)
        Jr[:, :, ctx.base_cols] = RtW if L is None else L @ RtW
        Jr[:, :, ctx.marker_cols[k]] = (np.broadcast_to(Jk[3:] / so, (n, 3, Jk.shape[1]))
                                        if L is None else _rmul(L, Jk[3:] / so))

    def errors(self, m, pred_R):
        return orientation_residual(pred_R, m.rotation)
