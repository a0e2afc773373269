"""Levenberg–Marquardt / trust-region solve of a Problem with analytic Jacobians.

Plain least squares uses MINPACK's Levenberg–Marquardt; a robust loss (Huber, soft-L1)
uses SciPy's trust-region reflective method, which supports it. The Jacobian always comes
from ``Problem.residuals`` (Pinocchio), never from finite differences.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

LOSSES = ("linear", "huber", "soft_l1")


@dataclass
class SolveResult:
    """x: full parameter vector; cost: 0.5 * sum of squared weighted residuals;
    history: cost per Jacobian evaluation (convergence trace)."""

    x: np.ndarray
    cost: float
    converged: bool
    nfev: int
    message: str
    history: list = field(default_factory=list)
    #: weighted residuals and full Jacobian at x (kept from the last evaluation when it was x)
    residuals: np.ndarray | None = None
    jacobian: np.ndarray | None = None


def solve(problem, x0: np.ndarray, free: np.ndarray, loss: str = "linear",
          f_scale: float = 3.0, max_nfev: int | None = None) -> SolveResult:
    """Minimize the weighted residuals over the parameters where ``free`` is True.

    Args:
        loss: "linear", "huber" or "soft_l1"; ``f_scale`` is the robust threshold in
            weighted-residual units (sigmas).
    """
    if loss not in LOSSES:
        raise ValueError(f"unknown loss {loss!r}; choose one of {', '.join(LOSSES)}")
    x0 = np.asarray(x0, float).copy()
    free = np.asarray(free, bool)
    idx = np.flatnonzero(free)
    history: list[float] = []
    cache = {}

    def full(z):
        x = x0.copy()
        x[idx] = z
        return x

    def evaluate(z):
        key = z.tobytes()
        if key not in cache:  # fun and jac at the same point share one evaluation
            cache.clear()
            cache[key] = problem.residuals(full(z), jacobian=True)
        return cache[key]

    def fun(z):
        return evaluate(z)[0]

    def jac(z):
        r, J = evaluate(z)
        history.append(0.5 * float(r @ r))
        return J[:, idx]

    if idx.size == 0:
        r, _ = problem.residuals(x0, jacobian=False)
        return SolveResult(x0, 0.5 * float(r @ r), True, 1, "no free parameter", [])
    n_res = problem.n_residuals
    method = "lm" if (loss == "linear" and n_res >= idx.size) else "trf"
    kw = dict(jac=jac, method=method, x_scale="jac", xtol=1e-12, ftol=1e-12, gtol=1e-12)
    if method == "trf":
        kw.update(loss=loss, f_scale=f_scale)
    kw["max_nfev"] = max_nfev or (100 * (idx.size + 1) if method == "lm" else 200)
    sol = least_squares(fun, x0[idx], **kw)
    x = full(sol.x)
    r, J = evaluate(np.asarray(sol.x, float))  # usually the last point evaluated: no new work
    cost = 0.5 * float(r @ r)
    history.append(cost)
    return SolveResult(x, cost, bool(sol.success), int(sol.nfev), str(sol.message), history, r, J)
