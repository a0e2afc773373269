"""Closed-form inverse kinematics of PUS legs (seed 004 eq. 5).

For leg i with U-joint centre g_i at the initial pose, unit rail direction k_i, S-joint
position m'_i in the platform frame and link length L_i, the rail displacement for platform
pose (p, R) is

    q_i = |GM . k| - sqrt(L^2 - |GM x k|^2),   GM = p + R m'_i - g_i.

``PUSGeometry.from_closed_loop`` reads g, k, m', L from a robot's point loops, so the closed
form and the numeric loop model share one description; ``from_model`` reads them from a
perturbed copy of the model (with their derivatives, for actuator-space calibration).
Vectorized over poses.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from ..errors import KincalError, LoopNotClosed
from ..measurements.pose import skew

if TYPE_CHECKING:
    from .closure import GeometryLayout


@dataclass
class PUSLegs:
    """The structure of a platform on PUS legs, found once: per point loop, (loop index,
    rail joint, U joint, loop frame a, loop frame b, rail and U joint frames, rail axis)."""

    legs: list
    names: list
    platform: int
    layout: GeometryLayout

    @classmethod
    def of(cls, cl, platform: str = "platform") -> PUSLegs:
        model = cl.model
        pf = model.getFrameId(platform, pin.FrameType.BODY)
        legs, names = [], []
        data = model.createData()
        pin.computeJointJacobians(model, data, pin.neutral(model))
        for kk, ((lp, _, _), (fa, fb)) in enumerate(zip(cl.constraints, cl.loop_frames,
                                                        strict=True)):
            if lp.kind != "point":
                continue
            j = model.frames[fa].parentJoint
            chain = []
            while j > 0:
                chain.append(j)
                j = model.parents[j]
            prism = [j for j in chain if j in cl.actuated_joints]
            if len(prism) != 1 or chain.index(prism[0]) == 0:
                raise KincalError(f"loop {lp.name!r}: expected one actuated rail in its chain")
            jp = prism[0]
            ju = chain[chain.index(prism[0]) - 1]  # the first joint after the rail: the U joint
            if model.frames[fb].parentJoint != model.frames[pf].parentJoint:
                raise KincalError(f"loop {lp.name!r}: its S joint is not on {platform!r}")
            col = pin.getJointJacobian(model, data, jp, pin.LOCAL)[:3, model.joints[jp].idx_v]
            if np.linalg.norm(col) < 1e-12:
                raise KincalError(f"loop {lp.name!r}: joint {model.names[jp]!r} is not a rail")
            legs.append((kk, jp, ju, fa, fb, model.getFrameId(model.names[jp], pin.FrameType.JOINT),
                         model.getFrameId(model.names[ju], pin.FrameType.JOINT),
                         col / np.linalg.norm(col)))
            names.append(model.names[jp])
        if not legs:
            raise KincalError(f"{cl.spec.source}: no point loops (PUS legs) to invert")
        return cls(legs, names, pf, cl.layout)


@dataclass
class PUSGeometry:
    """Per leg (6 rows): g (U centres, base frame) [m], k (rail unit vectors), m (S joints,
    platform frame) [m], L (link lengths) [m]; ``legs`` the actuated joint names."""

    g: np.ndarray
    k: np.ndarray
    m: np.ndarray
    L: np.ndarray
    legs: list
    #: derivatives of g, k, m (6, 3, n_theta) and L (6, n_theta) w.r.t. the elementary
    #: geometric errors of the closed loop's layout (``from_closed_loop(..., derivatives=True)``)
    dg: np.ndarray | None = None
    dk: np.ndarray | None = None
    dm: np.ndarray | None = None
    dL: np.ndarray | None = None

    @functools.cached_property
    def _dgmk(self) -> np.ndarray:
        """dg, dm, dk, dL stacked per leg (6, 10, n_theta), made once."""
        assert self.dg is not None and self.dm is not None and self.dk is not None \
            and self.dL is not None, "made by from_model(..., derivatives=True)"
        return np.concatenate([self.dg, self.dm, self.dk, self.dL[:, None, :]], axis=1)

    @classmethod
    def from_closed_loop(cls, cl, platform: str = "platform",
                         derivatives: bool = False) -> PUSGeometry:
        """g, k, m, L of every point loop of ``cl`` (one actuated rail each) at the model's
        initial configuration, and with ``derivatives`` their first-order change per
        elementary geometric error (joint placements, loop frames: ``cl.layout``), from the
        frame kinematic regressors of the U joint, the rail and the two loop frames."""
        return cls.from_model(cl.model, PUSLegs.of(cl, platform), derivatives)

    @classmethod
    def from_model(cls, model: pin.Model, legs: PUSLegs, derivatives: bool = False,
                   data: pin.Data | None = None) -> PUSGeometry:
        """The same from any model with the legs' structure (e.g. a perturbed copy);
        ``data``: a Data of a model of that structure to work in (made when None)."""
        data = model.createData() if data is None else data
        pin.forwardKinematics(model, data, pin.neutral(model))
        pin.updateFramePlacements(model, data)
        oMp = data.oMf[legs.platform]
        lay = legs.layout
        nj = lay.n_joint_columns

        def regressor(fid, own=None):
            """(6, n_theta) local twist of frame fid per elementary error (own: its columns
            as a loop frame)."""
            out = np.zeros((6, lay.n))
            out[:, :nj] = pin.computeFrameKinematicRegressor(model, data, fid, pin.LOCAL)
            if own is not None:
                out[:, own] = np.eye(6)
            return out

        g, k, m, L, dg, dk, dm, dL = [], [], [], [], [], [], [], []
        if derivatives:
            Rp = oMp.rotation
            Xp = regressor(legs.platform)
        for leg in legs.legs:
            kk, jp, ju, fa, fb, fs, fu, axis = leg
            Rs = data.oMi[jp].rotation
            kv = Rs @ axis
            u_center = data.oMi[ju].translation
            k.append(kv)
            g.append(u_center.copy())
            pa = data.oMf[fa].translation
            L.append(np.linalg.norm(pa - u_center))
            m.append((oMp.inverse() * data.oMf[fb]).translation.copy())
            if derivatives:
                Xu, Xs = regressor(fu), regressor(fs)
                Xa = regressor(fa, lay.loop_frame_columns(kk, "a"))
                Xb = regressor(fb, lay.loop_frame_columns(kk, "b"))
                dgu = data.oMi[ju].rotation @ Xu[:3]
                dg.append(dgu)
                # the rail turns with its joint frame: dk = omega x k (world)
                dk.append(-pin.skew(kv) @ (Rs @ Xs[3:]))
                e = (pa - u_center) / L[-1]
                dL.append(e @ (data.oMf[fa].rotation @ Xa[:3] - dgu))
                pb = data.oMf[fb].translation
                d_pb = data.oMf[fb].rotation @ Xb[:3]
                d_pp, w_p = Rp @ Xp[:3], Rp @ Xp[3:]
                dm.append(Rp.T @ (d_pb - d_pp + pin.skew(pb - oMp.translation) @ w_p))
        out = cls(np.array(g), np.array(k), np.array(m), np.array(L), list(legs.names))
        if derivatives:
            out.dg, out.dk, out.dm, out.dL = np.array(dg), np.array(dk), np.array(dm), np.array(dL)
        return out

    def inverse(self, p: np.ndarray, R: np.ndarray) -> np.ndarray:
        """Rail displacements (N, 6) [m] for platform positions p (N, 3) [m] and rotations
        R (N, 3, 3) in the base frame. Raises LoopNotClosed where a leg cannot reach."""
        _, _, _, along, _, D = self._legs(p, R)
        return np.abs(along) - D

    def _legs(self, p, R):
        """Per pose and leg: GM = platform S joint minus U centre (N, 6, 3), its component
        along the rail, c = GM x k and D = sqrt(L^2 - |c|^2). Raises LoopNotClosed where a
        link cannot reach its rail."""
        p = np.atleast_2d(p)
        R = np.asarray(R).reshape(-1, 3, 3)
        GM = p[:, None, :] + np.einsum("nij,lj->nli", R, self.m) - self.g[None]
        along = np.einsum("nli,li->nl", GM, self.k)
        c = np.cross(GM, self.k[None])
        disc = self.L[None] ** 2 - np.sum(c ** 2, axis=2)
        if np.any(disc < 0):
            bad = np.argwhere(disc < 0)[0]
            raise LoopNotClosed([f"leg of {self.legs[bad[1]]}"], float(np.sqrt(-disc[tuple(bad)])),
                                f"pose {bad[0]}: the link cannot reach its rail")
        return p, R, GM, along, c, np.sqrt(disc)

    def inverse_with_derivatives(self, p: np.ndarray, R: np.ndarray):
        """Rail displacements q (N, 6) [m], their derivatives w.r.t. a platform twist in the
        platform frame (N, 6, 6) [m per m or rad] and, when the geometry carries them, w.r.t.
        the elementary geometric errors (N, 6, n_theta).

        dq/dGM = s k + (k x c)/D, dq/dk = s GM + (c x GM)/D, dq/dL = -L/D, with
        c = GM x k, D = sqrt(L^2 - |c|^2), s = sign(GM . k)."""
        p, R, GM, along, c, D = self._legs(p, R)
        q = np.abs(along) - D
        kk = np.broadcast_to(self.k[None], GM.shape)
        sgn = np.sign(along)[..., None]
        dGM = sgn * kk + np.cross(kk, c) / D[..., None]          # (N, 6, 3)
        # platform twist (v, w) in its frame: dGM = R v - R [m]x w
        Jv = np.einsum("nli,nij->nlj", dGM, R)                   # dGM^T R
        Jw = -np.einsum("nlj,ljk->nlk", Jv, skew(self.m))
        Jpose = np.concatenate([Jv, Jw], axis=2)
        Jgeo = None
        if self.dg is not None:
            dk = sgn * GM + np.cross(c, GM) / D[..., None]
            # g, m (platform frame), k and L per leg in one batched product over the legs
            # (three einsums and a broadcast took 10x longer)
            A = np.concatenate([-dGM, Jv, dk, -(self.L[None] / D)[..., None]], axis=2)
            Jgeo = np.empty((len(A), A.shape[1], self._dgmk.shape[2]))  # (N, 6, n_theta)
            np.matmul(A.transpose(1, 0, 2), self._dgmk, out=Jgeo.transpose(1, 0, 2))
        return q, Jpose, Jgeo
