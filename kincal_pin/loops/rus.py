"""Closed-form inverse kinematics of the 2-DOF RUS parallel wrist (seed 002 eqs. 16-35).

Frames (eqs. 16-19): o4 at the middle of R1-R2, the crank axis along y4; cranks of length s
at y = -r/2 and +r/2, q = 0 with the cranks along x4; the platform o5 at distance u above o4
on a central universal joint, R45 = Ry(beta) Rx(gamma) (eq. 20); S joints at (s, -+r/2, 0) in
o5; links of length u. For a platform orientation (gamma, beta) each crank solves
K1 cos q + K2 sin q = K3 (eqs. 27-28); the half-angle substitution gives a quadratic (eqs.
32-33) with two branches, or a linear equation when K1 + K3 = 0 (eq. 34). The branch is
chosen by continuity with the nominal assembly (q = 0 at gamma = beta = 0) or with
previous values given by the caller.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import LoopNotClosed


@dataclass
class RUSWrist:
    """Wrist dimensions [m] (seed 002 Table 1: r = 42.5 mm, s = 40 mm, u = 49 mm)."""

    r: float = 0.0425
    s: float = 0.040
    u: float = 0.049

    def coefficients(self, gamma, beta):
        """(K11, K12, K13, K21, K22, K23) of eq. 28, broadcast over the angles [rad]."""
        r, s, u = self.r, self.s, self.u
        cb, sb, cg, sg = np.cos(beta), np.sin(beta), np.cos(gamma), np.sin(gamma)
        K11 = r * s * sb * sg - 2 * s ** 2 * cb - 2 * u * s * sb * cg
        K12 = r * s * cb * sg + 2 * s ** 2 * sb - 2 * u * s * cb * cg
        K13 = r ** 2 * cg / 2 - r ** 2 / 2 + r * u * sg - 2 * s ** 2
        K21 = -r * s * sb * sg - 2 * s ** 2 * cb - 2 * u * s * sb * cg
        K22 = -r * s * cb * sg + 2 * s ** 2 * sb - 2 * u * s * cb * cg
        K23 = r ** 2 * cg / 2 - r ** 2 / 2 - r * u * sg - 2 * s ** 2
        return K11, K12, K13, K21, K22, K23

    @staticmethod
    def _solve(K1, K2, K3, near, eps=1e-12):
        """Both roots of K1 cos q + K2 sin q = K3 (eqs. 29-35), the one closest to ``near``."""
        a = K1 + K3
        disc = K1 ** 2 + K2 ** 2 - K3 ** 2
        if np.any(disc < -1e-15):
            raise LoopNotClosed(["wrist"], float(np.sqrt(-disc.min())),
                                "the orientation is out of the wrist's reach")
        sq = np.sqrt(np.clip(disc, 0, None))
        linear = np.abs(a) < eps * np.maximum(1.0, np.abs(K3))
        a_safe = np.where(linear, 1.0, a)
        t1 = np.where(linear, (K3 - K1) / (2 * np.where(K2 == 0, 1e-300, K2)), (K2 + sq) / a_safe)
        t2 = np.where(linear, t1, (K2 - sq) / a_safe)
        q1, q2 = 2 * np.arctan(t1), 2 * np.arctan(t2)  # eq. 35, four-quadrant through 2 atan
        if np.any(linear):  # eq. 34 gives one root; the other is q = pi (u -> infinity)
            q2 = np.where(linear, np.pi, q2)
        return np.where(np.abs(q1 - near) <= np.abs(q2 - near), q1, q2)

    def inverse(self, gamma, beta, near=(0.0, 0.0)):
        """Crank angles (q1, q2) [rad] for platform angles gamma (about x4), beta (about y4)."""
        K11, K12, K13, K21, K22, K23 = self.coefficients(np.asarray(gamma, float), np.asarray(beta, float))
        return self._solve(K11, K12, K13, near[0]), self._solve(K21, K22, K23, near[1])

    @classmethod
    def from_closed_loop(cls, closed) -> "RUSWrist":
        """Dimensions read from a loop model with joints wrist_{a,b}_crank / _u1 and the
        central universal joint wrist_beta (the hybrid5dof naming)."""
        import pinocchio as pin
        m = closed.model
        d = m.createData()
        pin.framesForwardKinematics(m, d, pin.neutral(m))
        R1 = d.oMi[m.getJointId("wrist_a_crank")].translation
        R2 = d.oMi[m.getJointId("wrist_b_crank")].translation
        U2 = d.oMi[m.getJointId("wrist_a_u1")].translation
        o4 = d.oMi[m.getJointId("wrist_beta")].translation
        o5 = d.oMf[m.getFrameId("wrist_platform", pin.FrameType.BODY)].translation
        return cls(float(np.linalg.norm(R2 - R1)), float(np.linalg.norm(U2 - R1)),
                  float(np.linalg.norm(o5 - o4)))
