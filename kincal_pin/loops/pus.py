"""Closed-form inverse kinematics of PUS legs (seed 004 eq. 5).

For leg i with U-joint centre g_i at the initial pose, unit rail direction k_i, S-joint
position m'_i in the platform frame and link length L_i, the rail displacement for platform
pose (p, R) is

    q_i = |GM . k| - sqrt(L^2 - |GM x k|^2),   GM = p + R m'_i - g_i.

``PUSGeometry.from_closed_loop`` reads g, k, m', L from a robot's point loops, so the closed
form and the numeric loop model share one description. Vectorized over poses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..errors import KincalError, LoopNotClosed


@dataclass
class PUSGeometry:
    """Per leg (6 rows): g (U centres, base frame) [m], k (rail unit vectors), m (S joints,
    platform frame) [m], L (link lengths) [m]; ``legs`` the actuated joint names."""

    g: np.ndarray
    k: np.ndarray
    m: np.ndarray
    L: np.ndarray
    legs: list

    @classmethod
    def from_closed_loop(cls, cl, platform: str = "platform") -> "PUSGeometry":
        model = cl.model
        data = model.createData()
        q0 = pin.neutral(model)
        pin.computeJointJacobians(model, data, q0)
        pin.updateFramePlacements(model, data)
        pf = model.getFrameId(platform, pin.FrameType.BODY)
        oMp = data.oMf[pf]
        g, k, m, L, legs = [], [], [], [], []
        for (lp, _, _), (fa, fb) in zip(cl.constraints, cl.loop_frames):
            if lp.kind != "point":
                continue
            j = model.frames[fa].parentJoint
            chain = []
            while j > 0:
                chain.append(j)
                j = model.parents[j]
            prism = [j for j in chain if j in cl.actuated_joints]
            if len(prism) != 1:
                raise KincalError(f"loop {lp.name!r}: expected one actuated rail in its chain")
            jp = prism[0]
            col = pin.getJointJacobian(model, data, jp, pin.WORLD)[:, model.joints[jp].idx_v]
            u_center = data.oMi[chain[chain.index(jp) - 1]].translation  # first joint after the rail
            k.append(col[:3] / np.linalg.norm(col[:3]))
            g.append(u_center.copy())
            L.append(np.linalg.norm(data.oMf[fa].translation - u_center))
            m.append((oMp.inverse() * data.oMf[fb]).translation.copy())
            legs.append(model.names[jp])
        return cls(np.array(g), np.array(k), np.array(m), np.array(L), legs)

    def inverse(self, p: np.ndarray, R: np.ndarray) -> np.ndarray:
        """Rail displacements (N, 6) [m] for platform positions p (N, 3) [m] and rotations
        R (N, 3, 3) in the base frame. Raises LoopNotClosed where a leg cannot reach."""
        p = np.atleast_2d(p)
        R = np.asarray(R).reshape(-1, 3, 3)
        GM = p[:, None, :] + np.einsum("nij,lj->nli", R, self.m) - self.g[None]
        along = np.einsum("nli,li->nl", GM, self.k)
        across2 = np.sum(np.cross(GM, self.k[None]) ** 2, axis=2)
        disc = self.L[None] ** 2 - across2
        if np.any(disc < 0):
            bad = np.argwhere(disc < 0)[0]
            raise LoopNotClosed([f"leg of {self.legs[bad[1]]}"], float(np.sqrt(-disc[tuple(bad)])),
                                f"pose {bad[0]}: the link cannot reach its rail")
        return np.abs(along) - np.sqrt(disc)
