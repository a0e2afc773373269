"""Levenberg–Marquardt / trust-region solve of a Problem with analytic Jacobians.

Plain least squares uses Levenberg–Marquardt on the normal equations (``normal_lm``:
Marquardt's scaling, Nielsen's damping update, the p x p system ``JᵀJ + mu diag(JᵀJ)``
solved by Cholesky), or MINPACK's LM through scipy (``PLAIN = "minpack"``): the same
iteration, and at this project's sizes scipy's wrapper and MINPACK's unblocked QR of the
whole m x n Jacobian cost more than the p x p solve (~1 ms of a 9 ms calibration on 22
poses; most of the time at 10⁵ poses). The normal equations are safe up to
``DOGLEG_CONDITION`` (the identifiability analysis has already removed the parameters that
would make ``JᵀJ`` singular) and reach MINPACK's optimum (a test); beyond it the dogleg
(scipy's dogbox) is used. A robust loss (Huber, soft-L1) uses scipy's trust-region
reflective method, which supports it. The Jacobian always comes from
``Problem.residuals`` (Pinocchio), never from finite differences.

A trial step at which a closed-loop robot's loops do not close at some pose (``LoopNotClosed``
from the residuals) is a rejected step, like one that raises the cost (an open step):
``normal_lm`` damps and tries a shorter one; scipy's trf and dogbox get non-finite residuals
and shrink their trust region. Only at the starting point, and with MINPACK (which cannot
take non-finite residuals), is it an error.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg.lapack import dpotrf, dpotrs
from scipy.optimize import least_squares

from ..errors import LoopNotClosed

LOSSES = ("linear", "huber", "soft_l1")
#: a fit has settled when the cost (half the weighted chi-square) fell by less than
#: ``SETTLED_COST`` over the last ``SETTLED_STEPS`` Jacobian evaluations: far below the
#: statistical resolution (a change of 0.5 is one standard deviation of a parameter
#: combination), so further steps along a flat curved valley of nearly redundant parameters
#: (closed chains with every joint and loop frame) move nothing the data can see. In units
#: of the residuals' own scale (the reduced chi-square 2 cost / dof, 1 with the right
#: weights), so that weights off by a common factor do not stop the fit earlier or later
SETTLED_COST = 1e-2
SETTLED_STEPS = 10


def _settled(history: list, dof: int, J: np.ndarray | None = None,
             r: np.ndarray | None = None) -> bool:
    """The settle rule on a list of costs, one per Jacobian evaluation (``SETTLED_COST``),
    and, given the free columns ``J`` and residuals ``r`` at the last one, the decrease the
    Gauss-Newton model still predicts below ``SETTLED_COST`` too (``gn_decrement``): a crawl
    far from the optimum (the dogleg inching along a valley of near-duplicate parameters, as
    "1.57"-rounded URDF angles make) is not settled. ``solve`` asks it past
    ``DOGLEG_CONDITION`` only: below it (every zoo case) the crawl that remains moves nothing
    held out (hybrid5dof, three markers: 33 evaluations and 1.21x the floor with the cost
    alone, 444 and 1.21x with the model's decrement too)."""
    if not (len(history) > SETTLED_STEPS and history[-SETTLED_STEPS - 1] - history[-1]
            < SETTLED_COST * max(2 * history[-1] / dof, 1e-12)):
        return False
    return J is None or r is None or gn_decrement(J, r) < SETTLED_COST * max(2 * history[-1] / dof,
                                                                             1e-12)


def gn_decrement(J: np.ndarray, r: np.ndarray) -> float:
    """The cost reduction the undamped Gauss-Newton step predicts, 0.5 |J J^+ r|^2 (the
    projection of the residuals on the Jacobian's columns, by least squares): what is left
    to gain on the linearized problem. (Measured: xarm7 with its 1.5708 angles written
    1.57, mdh, three position markers, condition 1.2e5: the cost-only rule stopped the
    dogleg after 251 Jacobians at a reduced chi-square of 6.5 with 2.4e3 of cost still
    predicted, 2.89x the noise floor held out; on to the optimum, 540 evaluations: 1.04x.)"""
    h, *_ = np.linalg.lstsq(J, r, rcond=None)
    v = J @ h
    return 0.5 * float(v @ v)


def _settled_message() -> str:
    return (f"the cost settled: it fell by less than {SETTLED_COST:g} x the reduced "
            f"chi-square over the last {SETTLED_STEPS} iterations")


#: condition number from which plain least squares uses the dogleg trust region (scipy's
#: dogbox, unbounded) rather than Levenberg-Marquardt (normal_lm, or MINPACK's). On TALOS's
#: arm (full model, condition 9e4) LM's damped steps crawl along a curved valley of nearly
#: redundant parameters, ~1000 iterations to the optimum, and the settle rule stops them
#: wherever the crawl is (held-out figures then differ by 0.05 mm between models of the same
#: span); the dogleg's Gauss-Newton steps reach the optimum in ~100. On well-conditioned
#: problems (UR10: 7-220) LM is faster per iteration (one QR against dogbox's SVD).
DOGLEG_CONDITION = 1e4


class _Settled(Exception):
    pass


#: plain least squares with a condition number up to DOGLEG_CONDITION: "normal"
#: (``normal_lm``) or "minpack" (MINPACK's LM through scipy). The same iteration; on the
#: 22-pose UR10 camera fits scipy's wrapper and MINPACK cost ~1 ms of each 8-9 ms
#: calibration beyond the residual evaluations (6 in both)
PLAIN = "normal"
#: residual count from which plain least squares uses ``normal_lm`` whatever PLAIN says
TALL_ROWS = 200_000
#: ... and residuals per free parameter
TALL_RATIO = 50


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


#: the local methods by name. "lm" (the default, the one the robot zoo runs on): Levenberg-
#: Marquardt on the normal equations, scipy's dogleg past ``DOGLEG_CONDITION`` (where LM
#: crawls), scipy's trust region reflective with a robust loss; "minpack": MINPACK's LM
#: through scipy; "trf", "dogbox": scipy's least_squares with that method (any loss)
METHODS = ("lm", "minpack", "trf", "dogbox")


def solve(problem, x0: np.ndarray, free: np.ndarray, loss: str = "linear",
          f_scale: float = 3.0, max_nfev: int | None = None,
          condition: float = 1.0, method: str = "lm") -> SolveResult:
    """Minimize the weighted residuals over the parameters where ``free`` is True.

    Args:
        method: one of ``METHODS``, by name as scipy's ``least_squares`` takes it.
        loss: "linear", "huber" or "soft_l1"; ``f_scale`` is the robust threshold in
            weighted-residual units (sigmas).
        condition: condition number of the free parameters' column-normalized Jacobian
            (``Identifiability.condition_number``); up to ``DOGLEG_CONDITION`` plain least
            squares uses ``normal_lm`` (or MINPACK's LM, ``PLAIN``), beyond it the dogleg.
    """
    from ..errors import InvalidArgument
    if loss not in LOSSES:
        raise InvalidArgument(f"unknown loss {loss!r}; choose one of {', '.join(LOSSES)}")
    if method not in METHODS:
        raise InvalidArgument(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    if method == "minpack" and loss != "linear":
        raise InvalidArgument(f"method 'minpack' takes no robust loss ({loss!r}): use trf or "
                              "dogbox")
    x0 = np.asarray(x0, float).copy()
    free = np.asarray(free, bool)
    idx = np.flatnonzero(free)
    history: list[float] = []
    cache: dict[bytes, tuple] = {}
    settled: dict[str, np.ndarray] = {}
    accepted: dict[str, tuple] = {}  # the last accepted point's (key, r, J)
    # past DOGLEG_CONDITION the settle rule asks the Gauss-Newton model too (``_settled``)
    ill = condition > DOGLEG_CONDITION

    def full(z):
        x = x0.copy()
        x[idx] = z
        return x

    def evaluate(z):
        key = z.tobytes()
        if key not in cache:  # fun and jac at the same point share one evaluation
            first = not history and not cache
            cache.clear()
            try:
                cache[key] = problem.residuals(full(z), jacobian=True)
            except LoopNotClosed:
                # a trial step where the loops do not close: non-finite residuals, which
                # scipy's trf and dogbox answer with a shorter step (an open step)
                if first or method == "lm":  # (MINPACK would take them in)
                    raise
                cache[key] = (np.full(problem.n_residuals, np.inf), None)
        return cache[key]

    def fun(z):
        return evaluate(z)[0]

    def jac(z):  # (scipy asks it at the start and at every accepted point only)
        r, J = evaluate(z)
        accepted["at"] = (z.tobytes(), r, J)
        history.append(0.5 * float(r @ r))
        if _settled(history, dof, J[:, idx] if ill else None, r):
            settled["z"] = np.array(z, float)
            raise _Settled
        return J[:, idx]

    if idx.size == 0:
        r, _ = problem.residuals(x0, jacobian=False)
        return SolveResult(x0, 0.5 * float(r @ r), True, 1, "no free parameter", [])
    n_res = problem.n_residuals
    dof = max(n_res - idx.size, 1)
    tall = n_res >= TALL_ROWS and n_res >= TALL_RATIO * idx.size
    if method == "lm" and loss == "linear" and (tall or (PLAIN == "normal" and n_res >= idx.size
                                                         and condition <= DOGLEG_CONDITION)):
        # (MINPACK's default budget; the settle rule ends a crawl long before it)
        return normal_lm(problem, x0, idx, max_iter=max_nfev or 100 * (idx.size + 1))
    if method == "lm":  # the adaptive default (METHODS)
        method = "lm" if (loss == "linear" and n_res >= idx.size) else "trf"
        if method == "lm" and condition > DOGLEG_CONDITION:
            method = "dogbox"
    elif method == "minpack":
        method = "lm"
    kw = dict(jac=jac, method=method, x_scale="jac", xtol=1e-8, ftol=1e-8, gtol=1e-8)
    if method in ("trf", "dogbox") and loss != "linear":
        kw.update(loss=loss, f_scale=f_scale)
    kw["max_nfev"] = max_nfev or (100 * (idx.size + 1) if method != "trf" else 200)
    try:
        sol = least_squares(fun, x0[idx], **kw)
        z, ok, nfev, msg = np.asarray(sol.x,
                                      float), bool(sol.success), int(sol.nfev), str(sol.message)
    except _Settled:
        z, ok, nfev = settled["z"], True, len(history)
        msg = _settled_message()
    x = full(z)
    key, r, J = accepted.get("at", (None, None, None))
    if key != z.tobytes():  # (usually the last point accepted: no new work)
        r, J = problem.residuals(x, jacobian=True)  # (an open step here is an error)
    cost = 0.5 * float(r @ r)
    history.append(cost)
    return SolveResult(x, cost, ok, nfev, msg, history, r, J)


def cholesky_solve(M: np.ndarray, g: np.ndarray) -> np.ndarray | None:
    """``M^-1 g`` by Cholesky, or None where ``M`` (or ``g``) is not finite or ``M`` not
    positive definite: scipy's ``cho_solve(cho_factor(M), g)`` (the same LAPACK potrf and
    potrs, the same refusals) without its wrappers, ~20 us per LM step."""
    if not (np.isfinite(M).all() and np.isfinite(g).all()):
        return None
    c, info = dpotrf(M, lower=0, clean=0)
    if info != 0:
        return None
    h, info = dpotrs(c, g, lower=0)
    return h if info == 0 else None


def normal_lm(problem, x0: np.ndarray, idx: np.ndarray, max_iter: int = 100,
              ftol: float = 1e-8, xtol: float = 1e-8, gtol: float = 1e-8) -> SolveResult:
    """Levenberg–Marquardt on the normal equations (Marquardt's diagonal scaling, Nielsen's
    damping update): one residual-and-Jacobian evaluation per trial step, the p x p system
    ``JᵀJ + mu diag(JᵀJ)`` solved by Cholesky.

    Stops when a step reduces the cost by less than ``ftol`` relative, changes the free
    parameters by less than ``xtol`` relative, the residuals are orthogonal to every
    Jacobian column to ``gtol`` (MINPACK's test: at the optimum no step lowers the cost, and
    without it the damping would grow through rejected steps until xtol), or the cost has
    settled (``SETTLED_COST``).
    """
    x = np.asarray(x0, float).copy()
    r, J = problem.residuals(x, jacobian=True)
    nfev = 1
    cost = 0.5 * float(r @ r)
    history = [cost]
    dof = max(problem.n_residuals - idx.size, 1)

    every = idx.size == len(x)

    def normal(J, r):
        Jf = J if every else J[:, idx]
        return Jf.T @ Jf, Jf.T @ r

    def orthogonal(A, g, cost):
        # max_j |J_j . r| / (|J_j| |r|)
        scale = np.sqrt(np.maximum(np.diag(A), 1e-300) * max(2 * cost, 1e-300))
        return float(np.max(np.abs(g) / scale)) <= gtol if g.size else True

    A, g = normal(J, r)
    mu, nu = 1e-7, 2.0  # from near Gauss-Newton: the starts are close (frames fit first)
    converged, message = False, "maximum number of iterations reached"
    for _ in range(max_iter):
        if orthogonal(A, g, cost):
            converged, message = True, "gtol: the residuals are orthogonal to the Jacobian"
            break
        d = np.maximum(np.diag(A), 1e-300)
        h = cholesky_solve(A + mu * np.diag(d), g)
        if h is None:
            mu, nu = mu * nu, nu * 2
            continue
        h = -h
        if np.linalg.norm(h) <= xtol * (np.linalg.norm(x[idx]) + xtol):
            converged, message = True, "xtol: the step is below the tolerance"
            break
        trial = x.copy()
        trial[idx] += h
        # the Jacobian with the residuals: most steps are taken, and one evaluation of both
        # costs less than two (the link poses are shared)
        nfev += 1
        try:
            r_new, J_new = problem.residuals(trial, jacobian=True)
        except LoopNotClosed:  # an open step (the module): rejected
            mu, nu = mu * nu, nu * 2
            if mu > 1e16:
                message = ("no step keeps the loops closed: every shorter step leaves a pose "
                           "where they do not close")
                break
            continue
        cost_new = 0.5 * float(r_new @ r_new)
        predicted = 0.5 * float(h @ (mu * d * h - g))
        rho = (cost - cost_new) / predicted if predicted > 0 else -1.0
        if rho > 0:
            drop = cost - cost_new
            x, cost, r, J = trial, cost_new, r_new, J_new
            A, g = normal(J, r)
            history.append(cost)
            mu *= max(1 / 3, 1 - (2 * rho - 1) ** 3)
            nu = 2.0
            if drop <= ftol * cost:
                converged, message = True, "ftol: the cost reduction is below the tolerance"
                break
            if _settled(history, dof):
                converged, message = True, _settled_message()
                break
        else:
            if predicted <= ftol * cost and abs(cost - cost_new) <= ftol * cost:
                # MINPACK's ftol test: even the model's own step would lower the cost by
                # less than ftol (relative), and the trial did not change it more than
                # that either: round-off, not a step too long; more damping cannot help
                converged, message = True, "ftol: the predicted reduction is below the tolerance"
                break
            mu, nu = mu * nu, nu * 2
            if mu > 1e16:
                converged, message = True, "no step reduces the cost further"
                break
    return SolveResult(x, cost, converged, nfev, message, history, r, J)
