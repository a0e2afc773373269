"""Closed-form initial frames, so that Levenberg–Marquardt starts near the answer.

- Pose markers: robot-world / hand-eye ``A_i X = Z C_i`` solved by the Kronecker method
  (Shah 2013): rotations from the null space of a linear system, then translations by
  least squares. ``A_i`` = link pose from nominal kinematics, ``C_i`` = measured marker
  pose, ``X`` = marker on link, ``Z`` = inverse of the sensor-to-base transform.
- Position-only markers: the bilinear ``s_i = R_B (R_i p + t_i) + t_B`` linearized in
  (vec R_B, p (x) R_B, t_B), projected onto SO(3); then alternating absolute-orientation
  (Horn/Umeyama) and linear least squares steps, which only lower the error.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..kinematics.base import link_placements
from ..measurements.dataset import Measurements
from ..robot import Robot


def project_so3(M: np.ndarray) -> np.ndarray:
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def umeyama(src: np.ndarray, dst: np.ndarray) -> pin.SE3:
    """Rigid transform T minimizing sum |T src_i - dst_i|^2 (absolute orientation)."""
    ms, md = src.mean(0), dst.mean(0)
    H = (src - ms).T @ (dst - md)
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1, 1, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return pin.SE3(R, md - R @ ms)


def hand_eye(RA, tA, RC, tC):
    """Solve A_i X = Z C_i for X, Z (rotation by Kronecker null space, then translation)."""
    n = len(RA)
    I3 = np.eye(3)
    K = np.zeros((n, 9, 18))
    for a in range(3):  # kron(I3, RA_i): RA_i on the diagonal blocks
        K[:, 3 * a:3 * a + 3, 3 * a:3 * a + 3] = RA
    # -kron(RC_i^T, I3): block (a, b) is RC_i[b, a] * I3, i.e. entry (3a + r, 3b + r)
    Kc = K[:, :, 9:].reshape(n, 3, 3, 3, 3)  # (pose, a, r, b, c)
    for r in range(3):
        Kc[:, :, r, :, r] = -RC.transpose(0, 2, 1)
    K = K.reshape(9 * n, 18)
    # the null vector from the 18 x 18 triangular factor (the same right singular vectors,
    # a fraction of the SVD of 9 N rows: 1.4 against 2.8 ms at 1000 poses)
    _, _, Vt = np.linalg.svd(np.linalg.qr(K, mode="r") if len(K) > 18 else K,
                             full_matrices=False)
    v = Vt[-1]
    RX = v[:9].reshape(3, 3, order="F")
    RZ = v[9:].reshape(3, 3, order="F")
    s = np.sign(np.linalg.det(RX)) / abs(np.linalg.det(RX)) ** (1 / 3)
    RX, RZ = project_so3(RX * s), project_so3(RZ * s)
    # translations: RA_i tX - tZ = RZ tC_i - tA_i, all poses stacked
    A = np.concatenate([RA, np.broadcast_to(-I3, (n, 3, 3))], axis=2).reshape(3 * n, 6)
    b = (tC @ RZ.T - tA).ravel()
    t = np.linalg.lstsq(A, b, rcond=None)[0]
    return pin.SE3(RX, t[:3]), pin.SE3(RZ, t[3:])


def _position_cost(B: pin.SE3, p, R, t, s):
    pred = (np.einsum("nij,j->ni", R, p) + t) @ B.rotation.T + B.translation
    return float(np.sum((pred - s) ** 2))


def _alternate(B: pin.SE3, p, R, t, s, iters=200):
    last = np.inf
    for _ in range(iters):
        # marker position given B:  R_i p = B^-1 s_i - t_i
        local = (s - B.translation) @ B.rotation - t
        p = np.linalg.lstsq(R.reshape(-1, 3), local.ravel(), rcond=None)[0]
        B = umeyama(np.einsum("nij,j->ni", R, p) + t, s)
        c = _position_cost(B, p, R, t, s)
        if last - c <= 1e-14 * max(1.0, last):
            break
        last = c
    return B, p


def position_frames(R, t, s, base: pin.SE3 | None = None):
    """Base and marker position for position-only data (R, t: link poses; s: measured)."""
    if base is not None:
        local = (s - base.translation) @ base.rotation - t
        p = np.linalg.lstsq(R.reshape(-1, 3), local.ravel(), rcond=None)[0]
        return base, p
    n = len(R)
    A = np.zeros((3 * n, 39))
    for i in range(n):
        for j in range(3):
            for k in range(3):
                A[3 * i:3 * i + 3, 3 * (3 * j + k):3 * (3 * j + k) + 3] = R[i, j, k] * np.eye(3)
            A[3 * i:3 * i + 3, 27 + 3 * j:30 + 3 * j] = t[i, j] * np.eye(3)
        A[3 * i:3 * i + 3, 36:] = np.eye(3)
    sol = np.linalg.lstsq(A, s.ravel(), rcond=None)[0]
    Rb = project_so3(sol[27:36].reshape(3, 3, order="F"))
    W = sol[:27].reshape(3, 3, 3)  # W[j, k] = p_k * R_B[:, j]
    p_lin = np.array([sum(Rb[:, j] @ W[j, k] for j in range(3)) / 3 for k in range(3)])
    starts = [(umeyama(np.einsum("nij,j->ni", R, p_lin) + t, s), p_lin),
              (umeyama(t, s), np.zeros(3))]
    best: tuple[float, pin.SE3, np.ndarray] | None = None
    for B0, p0 in starts:
        B, p = _alternate(B0, p0, R, t, s)
        c = _position_cost(B, p, R, t, s)
        if best is None or c < best[0]:
            best = (c, B, p)
    assert best is not None  # two starts
    return best[1], best[2]


#: poses used by the closed forms at most (evenly spread over the data)
INIT_POSES = 5000


def initial_frames(robot: Robot, meas: Measurements, model: pin.Model | None = None):
    """Closed-form sensor-to-base transform and marker placements from nominal kinematics
    (from at most ``INIT_POSES`` poses, evenly spread: it is the fit's starting point).

    Returns (B: SE3, {k: SE3}).
    """
    if len(meas) > INIT_POSES:
        # a starting point for the fit: an evenly spread subset determines it as well
        meas = meas.subset(np.linspace(0, len(meas) - 1, INIT_POSES).round().astype(int))
    # a closed-loop robot's readings are its actuated joints: its kinematics closes the loops
    # (nominal model)
    fids = sorted({robot.frame_id(m.frame) for m in meas.markers})
    if model is None:  # the nominal model's (shared with the nominal-geometry problems)
        Rs, ts = robot.kinematics.nominal_link_poses(meas, fids)
    else:
        model, qs = robot.kinematics.nominal_configurations(meas.bind(robot), model, meas)
        Rs, ts = link_placements(model, qs, fids)
    link = {f: (Rs[f], ts[f]) for f in fids}
    B = None
    markers = {}
    order = {"pose": 0, "position": 1, "orientation": 2}
    tools = tool_starts(robot, meas, link)
    for m in sorted(meas.markers, key=lambda m: order.get(m.kind, 3)):
        R, t = link[robot.frame_id(m.frame)]
        if m.index in tools:  # a tool point against a target: no sensor frame
            markers[m.index] = pin.SE3(np.eye(3), tools[m.index][0])
            continue
        if m.kind == "orientation":  # rotations only: R_meas = B_R R_link M_R
            assert m.rotation is not None  # an orientation marker
            if B is None:
                X, Z = hand_eye(R, t, m.rotation, np.zeros((len(R), 3)))
                B = pin.SE3(Z.rotation.T, np.zeros(3))
                markers[m.index] = pin.SE3(X.rotation, np.zeros(3))
            else:
                Rm = project_so3(sum((Ri.T @ B.rotation.T @ Rc for Ri, Rc in zip(R, m.rotation,
                                                                                 strict=True)),
                                     np.zeros((3, 3))))
                markers[m.index] = pin.SE3(Rm, np.zeros(3))
        elif m.has_orientation:
            assert m.rotation is not None and m.position is not None  # a pose marker
            if B is None:
                X, Z = hand_eye(R, t, m.rotation, m.position)
                B = Z.inverse()
                markers[m.index] = X
            else:  # base known: X_i = A_i^-1 B^-1 C_i, averaged
                Binv = B.inverse()
                Xs = [pin.SE3(Ri, ti).inverse() * Binv * pin.SE3(Rc, tc)
                      for Ri, ti, Rc, tc in zip(R, t, m.rotation, m.position, strict=True)]
                Rm = project_so3(sum((x.rotation for x in Xs), np.zeros((3, 3))))
                markers[m.index] = pin.SE3(Rm, np.mean([x.translation for x in Xs], 0))
        else:
            B, p = position_frames(R, t, m.position, B)
            markers[m.index] = pin.SE3(np.eye(3), p)
    return (pin.SE3.Identity() if B is None else B), markers


def tool_starts(robot: Robot, meas: Measurements, link: dict | None = None) -> dict:
    """{k: (tool point on the link (3,) [m], {target number: reference})} of the tool-point
    markers (plane, point, distance: ``ToolPointKind.initial``) from nominal kinematics; made
    once per measurements and robot. ``link``: {frame id: nominal (R, t)} when known."""
    from ..measurements.kinds import tool_kind
    tools = [m for m in meas.markers if tool_kind(m) is not None]
    if not tools:
        return {}

    def make():
        out = {}
        for m in tools:
            f = robot.frame_id(m.frame)
            if link is None or f not in link or len(link[f][0]) != len(meas):
                R, t = _nominal_link_poses(robot, meas, f)
            else:
                R, t = link[f]
            kind = tool_kind(m)
            assert kind is not None  # one of tools
            out[m.index] = kind.initial(m, R, t)
        return out
    return meas.cached("tool_starts", make, robot.model)


def _nominal_link_poses(robot: Robot, meas: Measurements, f: int):
    R, t = robot.kinematics.nominal_link_poses(meas, [f])
    return R[f], t[f]
