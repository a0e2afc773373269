"""Inverse kinematics of one frame by damped least squares (Levenberg-Marquardt), batched
over targets.

Every target is solved from its own start (a seed, or the previous target's solution along a
path), all of them at once: per iteration one Pinocchio frame Jacobian per active target
(``Chain.poses``: ``pin.computeFrameJacobian``, LOCAL, or a loop closure and the implicit
function theorem) and one batched 6x6 solve for all of them. The step of target i is

    (J^T J + lambda_i I) dq = -J^T r,   r = [p - p* ; w log3(R*^T R)],
                                        J = [R J_v ; w Jlog3(R*^T R) J_w]

(position [m], orientation as the rotation vector in the frame's own axes [rad] times
``w = IKOptions.length`` [m/rad]; position-only targets keep the first three rows), the step
shortened to ``max_step`` [rad or m] in its largest component (so the iterate stays on the
seed's branch), kept where it lowers |e|^2 (lambda_i / 10) and refused where it does not
(lambda_i x 4): Gauss-Newton near the solution (quadratic convergence), gradient steps
far from it.

Stops when every target is within ``tolerance`` (position [m], angle [rad]) or after
``max_iterations``; a target left beyond ``reach`` is not reached (``IKSolution.reached``).
Joint limits are not imposed during the iteration: the solution nearest the seed is found,
then checked against the limits (``compensate``), so that a target beyond the limits is
refused as such instead of being replaced by another branch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import lie
from ..errors import InvalidArgument


@dataclass(frozen=True)
class IKOptions:
    """Tolerances and limits of the inverse kinematics.

    Attributes:
        tolerance: stop when position error <= tolerance[0] [m] and angle error <=
            tolerance[1] [rad] (default 1e-10 m, 1e-10 rad).
        reach: a target whose final error exceeds reach[0] [m] or reach[1] [rad] is not
            reached (default 1e-6 m, 1e-6 rad).
        max_iterations: iterations per solve (default 100; from a seed within ~0.3 rad
            of the solution, 4-8 are used on UR10, 2-3 from the nominal model's solution).
        max_step: largest change of one reading per iteration [rad or m] (default 0.3).
        length: weight of the orientation error against the position error [m/rad]
            (default 0.5 m/rad: 1 mrad counts as 0.5 mm).
        damping: initial lambda relative to the mean diagonal of J^T J (default 1e-6).
    """

    tolerance: tuple = (1e-10, 1e-10)
    reach: tuple = (1e-6, 1e-6)
    max_iterations: int = 100
    max_step: float = 0.3
    length: float = 0.5
    damping: float = 1e-6

    def __post_init__(self):
        vals = (*self.tolerance, *self.reach, self.max_step, self.length, self.damping)
        if len(self.tolerance) != 2 or len(self.reach) != 2 or not all(
                np.isfinite(v) and v > 0 for v in vals):
            raise InvalidArgument(f"IKOptions: tolerances, reach, max_step, length and damping "
                                  f"must be positive and finite ({self})")
        if int(self.max_iterations) != self.max_iterations or self.max_iterations < 1:
            raise InvalidArgument(f"IKOptions: max_iterations={self.max_iterations!r}: a "
                                  "positive integer")

    def describe(self) -> str:
        return (f"damped least squares: tolerance {self.tolerance[0]:.0e} m / "
                f"{self.tolerance[1]:.0e} rad, at most {self.max_iterations} iterations, "
                f"refused beyond {self.reach[0]:.0e} m / {self.reach[1]:.0e} rad")


@dataclass
class IKSolution:
    """Per target: readings q (N, n) [rad, m], position error (N,) [m], angle error (N,)
    [rad] (0 for position-only targets), iterations (N,), reached (N,) bool (within
    ``IKOptions.reach``), closed (N,) bool (False where a closed-loop robot's loops did not
    close at the last iterate)."""

    q: np.ndarray
    position_error: np.ndarray
    angle_error: np.ndarray
    iterations: np.ndarray
    reached: np.ndarray
    closed: np.ndarray


def _errors(H, J, p_t, R_t, w):
    """Residual rows r (N, k), their Jacobian (N, k, n), position and angle errors (N,) of
    poses H against targets: r = [p - p* ; w log3(R*^T R)], dr = [R J_v ; w Jlog3 J_w]
    (the orientation residual's exact derivative, as the pose residual kind's)."""
    R, p = H[:, :3, :3], H[:, :3, 3]
    rp = p - p_t
    Jp = R @ J[:, :3]
    if R_t is None:
        return rp, Jp, np.linalg.norm(rp, axis=1), np.zeros(len(rp))
    ro, Jl = lie.log3_jlog3_batch(np.einsum("nji,njk->nik", R_t, R))
    return (np.concatenate([rp, w * ro], axis=1),
            np.concatenate([Jp, w * (Jl @ J[:, 3:])], axis=1),
            np.linalg.norm(rp, axis=1), np.linalg.norm(ro, axis=1))


def solve_ik(chain, p_target: np.ndarray, R_target: np.ndarray | None, seeds: np.ndarray,
             options: IKOptions = IKOptions()) -> IKSolution:
    """Solve every target from its seed (see the module docstring).

    Args:
        chain: the frame's kinematics (``Kinematics.chain``) on the model to invert.
        p_target: (N, 3) positions [m] in the robot base frame; R_target (N, 3, 3) or None
            (position only).
        seeds: (N, n) starting readings [rad, m].
    """
    o = options
    q = np.array(seeds, float, copy=True)
    n = len(q)
    w = o.length
    H, J, ok = chain.poses(q)
    e, Je, dp, da = _errors(H, J, p_target, R_target, w)
    cost = np.where(ok, np.einsum("nk,nk->n", e, e), np.inf)
    scale = np.einsum("nkj,nkj->n", Je, Je) / max(q.shape[1], 1)
    lam = o.damping * np.maximum(scale, 1e-12)
    its = np.zeros(n, int)
    done = ok & (dp <= o.tolerance[0]) & (da <= o.tolerance[1])
    eye = np.eye(q.shape[1])
    for _ in range(o.max_iterations):
        act = np.flatnonzero(~done & ok)
        if not act.size:
            break
        Ja, ea = Je[act], e[act]
        JtJ = np.einsum("nki,nkj->nij", Ja, Ja) + lam[act, None, None] * eye
        step = -np.linalg.solve(JtJ, np.einsum("nki,nk->ni", Ja, ea)[..., None])[..., 0]
        big = np.abs(step).max(axis=1)
        step *= np.minimum(1.0, o.max_step / np.maximum(big, 1e-300))[:, None]
        trial = q[act] + step
        Ht, Jt, okt = chain.poses(trial)
        et, Jet, dpt, dat = _errors(Ht, Jt, p_target[act],
                                    None if R_target is None else R_target[act], w)
        ct = np.where(okt, np.einsum("nk,nk->n", et, et), np.inf)
        its[act] += 1
        better = ct < cost[act]
        good, bad = act[better], act[~better]
        q[good], e[good], Je[good], cost[good] = trial[better], et[better], Jet[better], ct[better]
        dp[good], da[good] = dpt[better], dat[better]
        # (never below 1e-12 of the scale: a redundant target's J^T J is singular)
        lam[good] = np.maximum(lam[good] / 10.0, 1e-12 * np.maximum(scale[good], 1e-12))
        lam[bad] *= 4.0
        # a target whose damping has grown past any use is stuck (a local minimum)
        stuck = bad[lam[bad] > 1e8 * np.maximum(scale[bad], 1e-12)]
        done[stuck] = True
        done[good] = (dp[good] <= o.tolerance[0]) & (da[good] <= o.tolerance[1])
    reached = ok & (dp <= o.reach[0]) & (da <= o.reach[1])
    return IKSolution(q, dp, da, its, reached, ok)
