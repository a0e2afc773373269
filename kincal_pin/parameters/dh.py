"""Denavit–Hartenberg errors (4 per joint) and Hayati's modified form (5 per joint).

Link transform of joint i (seed 002 eq. 11; standard DH when beta = 0):

    T_i = Rot(z, q_i + theta_i) Trans(z, d_i) Trans(x, a_i) Rot(x, alpha_i) Rot(y, beta_i)

The nominal theta, d, a, alpha of each link are *converted from the URDF placements*: the DH
frame G_{i-1} has z along joint i's axis, x along the common normal to the next axis
(parallel axes: the normal through the previous origin, d = 0; intersecting axes: x = z_{i-1} x
z_i). The last link runs to the origin of the deepest measured frame. The URDF keeps its own
link frames: a change of link i's DH parameters becomes the constant transform

    X_i = Q_i^-1 D_i(p) D_i(p0)^-1 Q_i

applied after joint i, i.e. pushed into the placements of joint i's children and of the
frames fixed to its link (never into the link frame itself, which a URDF ties to the joint).
Q_i is the joint frame at q = 0 seen from G_{i-1}.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..errors import ModelError
from .base import ErrorModel, Parameter

# generators, [v; w] as Pinocchio's Motion vectors
_GEN = {
    "theta": np.array([0, 0, 0, 0, 0, 1.0]),
    "d": np.array([0, 0, 1.0, 0, 0, 0]),
    "a": np.array([1.0, 0, 0, 0, 0, 0]),
    "alpha": np.array([0, 0, 0, 1.0, 0, 0]),
    "beta": np.array([0, 0, 0, 0, 1.0, 0]),
}
_UNITS = {"theta": "rad", "d": "m", "a": "m", "alpha": "rad", "beta": "rad"}


def dh_transform(values: np.ndarray, names: tuple[str, ...]) -> pin.SE3:
    """Product of exp6 of the generators, in the order of ``names``."""
    M = pin.SE3.Identity()
    for v, n in zip(values, names, strict=False):
        M = M * pin.exp6(_GEN[n] * v)
    return M


def dh_body_derivatives(values: np.ndarray, names: tuple[str, ...]) -> np.ndarray:
    """(6, k): D^-1 dD/dp_k as twists, exact for the product of exponentials."""
    out = np.zeros((6, len(names)))
    tail = pin.SE3.Identity()
    for k in range(len(names) - 1, -1, -1):
        out[:, k] = tail.inverse().action @ _GEN[names[k]]
        tail = pin.exp6(_GEN[names[k]] * values[k]) * tail
    return out


def _unit(v):
    return v / np.linalg.norm(v)


def joint_axes(model: pin.Model, joint_ids: list[int]):
    """World axis line (point, direction) of each joint at the neutral configuration."""
    data = model.createData()
    q0 = pin.neutral(model)
    pin.computeJointJacobians(model, data, q0)
    out = []
    for j in joint_ids:
        J = pin.getJointJacobian(model, data, j, pin.LOCAL)[:, model.joints[j].idx_v]
        if np.linalg.norm(J[3:]) < 1e-9:
            raise ModelError(f"joint {model.names[j]!r} is prismatic; DH/MDH here supports "
                             "revolute joints only: use params='full' or 'offsets'")
        if np.linalg.norm(J[:3]) > 1e-9:
            raise ModelError(f"joint {model.names[j]!r}: its axis does not pass through its "
                             "frame origin")
        M = data.oMi[j]
        out.append((M.translation.copy(), M.rotation @ _unit(J[3:])))
    return out, data


def convert_to_dh(model: pin.Model, joint_ids: list[int], end_point: np.ndarray):
    """Nominal DH parameters (theta, d, a, alpha) per joint and the Q_i transforms.

    Returns (params (n, 4), Q list of SE3, G list of world DH frames G_0..G_n).
    """
    axes, data = joint_axes(model, joint_ids)
    o1, z1 = axes[0]
    ref = np.array([1.0, 0, 0]) if abs(z1[0]) < 0.9 else np.array([0, 1.0, 0])
    x1 = _unit(ref - (ref @ z1) * z1)
    G = [pin.SE3(np.column_stack([x1, np.cross(z1, x1), z1]), o1.copy())]
    params, Qs = [], []
    n = len(joint_ids)
    for i in range(n):
        Gp = G[-1]
        Og, X, Z = Gp.translation, Gp.rotation[:, 0], Gp.rotation[:, 2]
        if i + 1 < n:
            p, w = axes[i + 1]
        else:
            p, w = np.asarray(end_point, float), Z
        c = np.cross(Z, w)
        if np.linalg.norm(c) > 1e-9:  # skew or intersecting: closest points
            r = p - Og
            A = np.array([[Z @ Z, -(Z @ w)], [Z @ w, -(w @ w)]])
            t1, t2 = np.linalg.solve(A, np.array([r @ Z, r @ w]))
            F1, F2 = Og + t1 * Z, p + t2 * w
            gap = F2 - F1
            Xn = _unit(gap) if np.linalg.norm(gap) > 1e-9 else _unit(c)
        else:  # parallel: the normal through the origin Og (d = 0)
            r = p - Og
            v = r - (r @ Z) * Z
            F1, F2 = Og.copy(), Og + v
            Xn = _unit(v) if np.linalg.norm(v) > 1e-9 else X
        theta = np.arctan2(np.cross(X, Xn) @ Z, X @ Xn)
        d = (F1 - Og) @ Z
        a = (F2 - F1) @ Xn
        alpha = np.arctan2(np.cross(Z, w) @ Xn, Z @ w)
        vals = np.array([theta, d, a, alpha])
        Gn = Gp * dh_transform(vals, ("theta", "d", "a", "alpha"))
        if not (np.allclose(Gn.translation, F2, atol=1e-9) and np.allclose(Gn.rotation[:, 2], w,
                                                                           atol=1e-9)):
            raise ModelError(f"DH conversion failed at joint {model.names[joint_ids[i]]!r}")
        params.append(vals)
        Qs.append(Gp.inverse() * data.oMi[joint_ids[i]])
        G.append(Gn)
    return np.array(params), Qs, G


class DHErrors(ErrorModel):
    """DH (``beta=False``) or Hayati MDH (``beta=True``) errors along one serial chain."""

    def __init__(self, model: pin.Model, joint_ids: list[int], end_point: np.ndarray,
                 beta: bool = False):
        self.kind = "mdh" if beta else "dh"
        self.comp = ("theta", "d", "a", "alpha", "beta") if beta else ("theta", "d", "a", "alpha")
        self.joint_ids = list(joint_ids)
        nominal, self.Q, self.G = convert_to_dh(model, self.joint_ids, end_point)
        if beta:
            nominal = np.column_stack([nominal, np.zeros(len(nominal))])
        self.nominal = nominal  # (n, k) nominal theta, d, a, alpha(, beta) [rad, m]
        k = len(self.comp)
        super().__init__([Parameter(f"{model.names[j]}.dh_{c}", _UNITS[c], self.kind)
                          for j in self.joint_ids for c in self.comp])
        self.k = k
        self.D0 = [dh_transform(v, self.comp) for v in nominal]
        # what X_i moves: child joints and the frames fixed to link i (not the link frame)
        self._children = {j: [c for c in range(1, model.njoints) if model.parents[c] == j]
                          for j in self.joint_ids}
        self._frames = {j: [f for f in range(model.nframes) if model.frames[f].parentJoint == j
                            and not self._is_link_frame(model, f)] for j in self.joint_ids}
        self._child_nominal = {c: model.jointPlacements[c].copy()
                               for cs in self._children.values() for c in cs}
        self._frame_nominal = {f: model.frames[f].placement.copy()
                               for fs in self._frames.values() for f in fs}
        self._ancestors = {}
        for f in range(model.nframes):
            j, chain = model.frames[f].parentJoint, set()
            while j > 0:
                chain.add(j)
                j = model.parents[j]
            self._ancestors[f] = chain
        self.X = [pin.SE3.Identity() for _ in self.joint_ids]
        self.S = [np.zeros((6, k)) for _ in self.joint_ids]

    @staticmethod
    def _is_link_frame(model, f):
        fr = model.frames[f]
        if fr.type == pin.FrameType.JOINT:
            return True
        return (fr.type == pin.FrameType.BODY
                and model.frames[fr.parentFrame].type == pin.FrameType.JOINT)

    def table(self, x: np.ndarray | None = None) -> np.ndarray:
        """(n, k) DH table at values ``x`` (nominal + errors) [rad, m]."""
        x = np.zeros(len(self)) if x is None else x
        return self.nominal + x.reshape(-1, self.k)

    def _X(self, i, vals):
        D = dh_transform(vals, self.comp)
        return self.Q[i].inverse() * D * self.D0[i].inverse() * self.Q[i]

    def apply(self, model, x):
        tab = self.table(x)
        for i, j in enumerate(self.joint_ids):
            X = self._X(i, tab[i])
            for c in self._children[j]:
                model.jointPlacements[c] = X * self._child_nominal[c]
            for f in self._frames[j]:
                fr = model.frames[f]
                fr.placement = X * self._frame_nominal[f]
                model.frames[f] = fr

    def prepare(self, model, x):
        tab = self.table(x)
        for i in range(len(self.joint_ids)):
            self.X[i] = self._X(i, tab[i])
            s = dh_body_derivatives(tab[i], self.comp)
            self.S[i] = (self.Q[i].inverse() * self.D0[i]).action @ s

    def record(self, model, data, frame_id):
        out = np.zeros((6, len(self)))
        oMf = data.oMf[frame_id]
        anc = self._ancestors[frame_id]
        parent = model.frames[frame_id].parentJoint
        for i, j in enumerate(self.joint_ids):
            if j not in anc:
                continue
            if j == parent and frame_id not in self._frames[j]:
                continue  # the link frame itself does not move with X_i
            rest = (data.oMi[j] * self.X[i]).inverse() * oMf
            out[:, i * self.k:(i + 1) * self.k] = rest.inverse().action @ self.S[i]
        return out
