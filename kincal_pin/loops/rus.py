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
    def _solve(K1, K2, K3, branch="nominal"):
        """Roots of K1 cos q + K2 sin q = K3 (eqs. 29-35).

        Eq. 33's roots t = (K2 +- sqrt(K1^2 + K2^2 - K3^2)) / (K1 + K3): the nominal one is
        written in the equivalent form t = (K3 - K1) / (K2 - sqrt(...)), which stays finite
        when K1 + K3 = 0 and then is eq. 34, t = (K3 - K1) / (2 K2); the other goes to
        q = pi there. ``branch="nominal"`` is the root that is
        q = 0 in the home pose and follows it continuously; ``"other"`` the
        second assembly; a number picks the root closest to it.
        """
        disc = K1 ** 2 + K2 ** 2 - K3 ** 2
        if np.any(disc < -1e-15):
            raise LoopNotClosed(["wrist"], float(np.sqrt(-np.min(disc))),
                                "the orientation is out of the wrist's reach")
        sq = np.sqrt(np.clip(disc, 0, None))
        # the '+' root of eq. 33, (K2 + sq) / (K1 + K3) = (K3 - K1) / (K2 - sq), is q = 0 at home
        q_nom = 2 * np.arctan2(K3 - K1, K2 - sq)  # eq. 35 through 2 atan, any quadrant
        q_oth = 2 * np.arctan2(K2 - sq, K1 + K3)  # the '-' root: q = pi when K1 + K3 = 0

        def wrap(x):
            return (x + np.pi) % (2 * np.pi) - np.pi
        q_nom, q_oth = wrap(q_nom), wrap(q_oth)
        if isinstance(branch, str):
            return q_nom if branch == "nominal" else q_oth
        return np.where(np.abs(wrap(q_nom - branch)) <= np.abs(wrap(q_oth - branch)), q_nom, q_oth)

    def inverse(self, gamma, beta, branch="nominal"):
        """Crank angles (q1, q2) [rad] for platform angles gamma (about x4), beta (about y4).

        ``branch``: "nominal" (continuous with the home assembly), "other", or a pair of
        angles to stay closest to (continuity along a trajectory)."""
        K11, K12, K13, K21, K22, K23 = self.coefficients(np.asarray(gamma, float), np.asarray(beta,
                                                                                              float))
        b1, b2 = (branch, branch) if isinstance(branch, str) else branch
        return self._solve(K11, K12, K13, b1), self._solve(K21, K22, K23, b2)

    @classmethod
    def from_closed_loop(cls, closed) -> RUSWrist:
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
