"""Batched Lie-group helpers on SO(3) and SE(3), over poses with numpy: skew matrices,
log3 and Jlog3, adjoints, a frame's pose read from a kinematic regressor block, and the
one-BLAS-call products of a stack of small matrices by one matrix.

A leaf module: it imports nothing of kincal_pin (Pinocchio and numpy only), so every layer
(the measurement kinds, the parameter blocks, the problem, the closed-loop code) may use it.
The formulas are Pinocchio's, batched (checked against Pinocchio in tests/test_jacobians.py);
near a half turn log3 / Jlog3 fall back to Pinocchio pose by pose.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin


def skew(w: np.ndarray) -> np.ndarray:
    """[w]x of one vector (3,) -> (3, 3), or batched (..., 3) -> (..., 3, 3)."""
    w = np.asarray(w, float)
    S = np.zeros(w.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2], S[..., 1, 2] = -w[..., 2], w[..., 1], -w[..., 0]
    S[..., 1, 0], S[..., 2, 0], S[..., 2, 1] = w[..., 2], -w[..., 1], w[..., 0]
    return S


#: [e_x]x, [e_y]x, [e_z]x stacked (9, 3): row 3a + i of [e_a]x
SKEW_BASIS = np.vstack([skew(e) for e in np.eye(3)])

#: the entries (2,1), (0,2), (1,0) of a flattened 3x3 matrix: the vector of a skew one
_VEE = np.array([7, 2, 3])
#: the entries (1,2), (2,0), (0,1): their mirror images
_VEE_T = np.array([5, 6, 1])
#: both: [w]x = w on _VEE, -w on _VEE_T
_SKEW_ENTRIES = np.concatenate([_VEE, _VEE_T])

#: below this many poses Pinocchio's own log3 / Jlog3, pose by pose, beat the batched numpy
#: (whose ~20 array operations cost ~40 us whatever the size; measured crossover ~45 poses)
SMALL = 40


def rmul(A: np.ndarray, C: np.ndarray) -> np.ndarray:
    """A[i] @ C for every i, as one BLAS product: (N, r, k) x (k, c) -> (N, r, c)."""
    n, r, k = A.shape
    return (A.reshape(n * r, k) @ C).reshape(n, r, C.shape[1])


def lmul(C: np.ndarray, A: np.ndarray) -> np.ndarray:
    """C @ A[i] for every i, as one BLAS product: (r, k) x (N, k, c) -> (N, r, c) (a
    transposed view)."""
    n, k, c = A.shape
    return (C @ A.transpose(1, 0, 2).reshape(k, n * c)).reshape(len(C), n, c).transpose(1, 0, 2)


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
        diag = 1.0 - a * th2
    else:  # k = th / (2 sin th), 1 - a th^2 = (1 + cos th) k, a = (1 - that) / th^2
        k = th / r2
        diag = (tr1 + 2) * (0.5 * k)
        a = (1 - diag) / th2
    w = k[:, None] * v
    # a w w^T, then the diagonal (1 - a th^2) and the skew part [w]x / 2 added in place
    J = (a[:, None] * w)[:, :, None] * w[:, None, :]
    J9 = J.reshape(n, 9)
    J9[:, ::4] += diag[:, None]
    h = 0.5 * w
    J9[:, _SKEW_ENTRIES] += np.concatenate([h, -h], axis=1)
    if hi > np.pi - 1e-3:
        for i in np.flatnonzero(th > np.pi - 1e-3):
            w[i] = pin.log3(E[i])
            J[i] = pin.Jlog3(E[i])
    return w, J


def log3_jlog3(E: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``log3_jlog3_batch``, or Pinocchio pose by pose below ``SMALL`` poses (faster there)."""
    if len(E) >= SMALL:
        return log3_jlog3_batch(E)
    w = np.empty((len(E), 3))
    J = np.empty((len(E), 3, 3))
    for i, Ei in enumerate(E):
        w[i] = pin.log3(Ei)
        J[i] = pin.Jlog3(Ei)
    return w, J


def ad_inv(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Batched action matrix of T^-1 for T = (R, p): (N, 6, 6),
    ``[[R^T, -R^T [p]x], [0, R^T]]``."""
    n = len(R)
    Rt = np.transpose(R, (0, 2, 1))
    A = np.zeros((n, 6, 6))
    A[:, :3, :3] = Rt
    A[:, 3:, 3:] = Rt
    A[:, :3, 3:] = -Rt @ skew(p)
    return A


def regressor_root(model: pin.Model, frame_id: int) -> int | None:
    """The first joint on the frame's chain when its parent is the universe (its placement
    error block in the frame's kinematic regressor then holds the frame's pose), or None."""
    sup = model.supports[model.frames[frame_id].parentJoint]
    if len(sup) < 2 or model.parents[sup[1]] != 0:
        return None
    return int(sup[1])


def pose_from_regressor(block: np.ndarray, M0: pin.SE3) -> tuple[np.ndarray, np.ndarray]:
    """World poses (R (N,3,3), p (N,3)) of a frame from the (N, 6, 6) LOCAL regressor block of
    the root joint's placement: the block is Ad(Y), Y = oMf^-1 M0 (M0 the root joint's
    placement, whose parent is the universe), so oMf = M0 Y^-1. Ad(Y) = [[Ry, [t]x Ry],
    [0, Ry]], so R = R0 Ry^T and p = t0 - R0 u with u = Ry^T t = vee(Ry^T [t]x Ry).
    R is returned as a transposed view (its transpose is contiguous)."""
    Ry, X = block[:, :3, :3], block[:, :3, 3:]
    # u = vee(Ry^T X): its entries (2,1), (0,2), (1,0), column-by-column dot products
    u = np.einsum("nak,nak->nk", Ry[:, :, [2, 0, 1]], X[:, :, [1, 2, 0]])
    # R = R0 Ry^T, as R^T = Ry R0^T: one BLAS product (a transposed view is returned)
    R0T = M0.rotation.T
    R = rmul(Ry, R0T).transpose(0, 2, 1)
    return R, M0.translation - u @ R0T
