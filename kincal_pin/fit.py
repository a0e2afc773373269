"""One fit of one candidate model: identifiability, solve on the base set (and, where it fits
better, on the minimum-norm representation: ``parameters.representation``), covariance."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .errors import LoopNotClosed, NotEnoughData
from .identifiability import Identifiability, analyze
from .measurements.dataset import Measurements
from .parameters.representation import MIN_GAIN, Along, minimum_norm_map, tolerance_weights
from .problem import Problem, Sigmas, build_problem
from .robot import Robot
from .solvers.lm import SolveResult, cholesky_solve, gn_decrement, solve


@dataclass
class Fit:
    """A solved problem.

    Attributes:
        problem: the Problem (parameters, measurements, weights).
        identifiability: rank analysis at the starting point.
        solution: the solver's result (x, cost, convergence, history).
        covariance: (n, n) covariance of all parameters (zero rows/cols for fixed ones),
            in parameter units squared, scaled by the reduced chi-square.
        dof: residual degrees of freedom.
    """

    problem: Problem
    identifiability: Identifiability
    solution: SolveResult
    covariance: np.ndarray
    dof: int
    #: effective number of fitted parameters (trace of the hat matrix): the rank without a
    #: prior, less with one (``shrunk``)
    n_effective: float = 0.0
    #: the identifiability analysis' threshold
    rtol: float = 1e-6
    #: why the covariance cannot be trusted ("" when it passed ``check_covariance``): then
    #: no standard error or correlation is reported
    covariance_problem: str = ""
    #: how the parameters the data cannot identify are held (``parameters.representation``):
    #: "base" (at nominal, the kept ones carrying their effects) or "minimum-norm" (each its
    #: least-norm share; their values and standard errors are then nonzero)
    representation: str = "base"
    #: chi-square [noise sigmas^2] the minimum-norm representation gained on the training
    #: rows over the base one (0 when the base one was kept)
    representation_gain: float = 0.0

    @property
    def x(self) -> np.ndarray:
        return self.solution.x

    @property
    def moved(self) -> np.ndarray:
        """Mask of the parameters the fit moves: the base set, and with the minimum-norm
        representation every parameter holding a share (nonzero variance)."""
        return self.identifiability.free | (np.diag(self.covariance) > 0)

    @property
    def std(self) -> np.ndarray:
        """Standard errors [parameter units]; NaN when the covariance failed its check."""
        if self.covariance_problem:
            return np.full(len(self.covariance), np.nan)
        return np.sqrt(np.clip(np.diag(self.covariance), 0, None))

    def base_placement(self) -> pin.SE3:
        _, xb, _ = self.problem.split(self.x)
        return self.problem.base.placement(xb)

    def marker_placements(self) -> dict:
        _, _, xm = self.problem.split(self.x)
        return {k: self.problem.markers[k].placement(v) for k, v in xm.items()}

    def correlations(self, threshold: float = 0.95) -> list[tuple[str, str, float]]:
        """Pairs of free parameters whose estimates correlate beyond ``threshold`` (none when
        the covariance failed its check: its coefficients would mean nothing)."""
        if self.covariance_problem:
            return []
        idx = np.flatnonzero(self.identifiability.free)
        C = self.covariance[np.ix_(idx, idx)]
        s = np.sqrt(np.clip(np.diag(C), 1e-300, None))
        rho = C / np.outer(s, s)
        out = []
        for a in range(len(idx)):
            for b in range(a + 1, len(idx)):
                if abs(rho[a, b]) >= threshold:
                    out.append((self.problem.names[idx[a]], self.problem.names[idx[b]],
                                float(rho[a, b])))
        return sorted(out, key=lambda t: -abs(t[2]))


def check_covariance(C: np.ndarray) -> str:
    """"" when ``C`` (the free parameters' covariance) is finite, symmetric and positive
    semi-definite with positive variances, so that every correlation is within [-1, 1];
    otherwise the reason. Symmetry and positive semi-definiteness are judged on the
    correlation matrix (scale-free: lengths and angles alike), to round-off: element by
    element, an inverse's round-off on a covariance near zero is a large relative error (1.8 %
    on a shrunk fit of cmm3dof whose correlations are symmetric to 1.2e-15)."""
    if C.size == 0:
        return ""
    if not np.isfinite(C).all():
        return "it has non-finite entries"
    d = np.diag(C)
    if (d <= 0).any():
        return f"{int(np.sum(d <= 0))} variance(s) are not positive"
    s = np.sqrt(d)
    rho = C / np.outer(s, s)
    if float(np.max(np.abs(rho - rho.T))) > 1e-9:
        return "it is not symmetric"
    sym = 0.5 * (rho + rho.T)
    # the eigenvalue test below passes whenever rho + 1e-9 I factors by Cholesky (its
    # largest eigenvalue is at least 1: the diagonal is ones): 10 us against eigvalsh's 50
    # (LAPACK's potrf itself: numpy's and scipy's wrappers cost more than the factorization)
    from scipy.linalg.lapack import dpotrf
    w = None
    if dpotrf(sym + 1e-9 * np.eye(len(sym)), lower=1, clean=0)[1] != 0:
        w = np.linalg.eigvalsh(sym)
    if w is not None and w[0] < -1e-9 * max(w[-1], 1.0):
        return (f"it is not positive semi-definite (smallest eigenvalue of the correlation "
                f"matrix {w[0]:.3g}): the identification Jacobian is numerically singular at "
                "the solution")
    off = np.abs(rho)
    np.fill_diagonal(off, 0.0)  # (the off-diagonal coefficients)
    worst = float(off.max()) if len(rho) > 1 else 0.0
    if worst > 1 + 1e-9:
        return f"a correlation coefficient is {worst:.3g}, beyond 1"
    return ""


def estimate_sigmas(problem: Problem, x: np.ndarray | None, n_free: int, robust: bool = False,
                    residuals: np.ndarray | None = None) -> Sigmas:
    """Noise sigmas from the residuals of a fit (position [m], orientation [rad]).

    ``robust``: from the median absolute residual (1.4826 MAD), so that outliers do not
    inflate the scale that a robust loss measures them against. ``residuals``: the weighted
    residual vector to use instead of those at ``x``.
    """
    if residuals is None:
        assert x is not None  # (where to evaluate them, without residuals)
        residuals = problem.residuals(x, jacobian=False)[0]
    r = residuals
    m = problem.n_measurement_residuals
    share = max(1e-9, 1.0 - n_free / m)

    def scale(v):
        if robust:
            return float(1.4826 * np.median(np.abs(v)) / np.sqrt(share))
        return float(np.sqrt(np.mean(v ** 2) / share))

    s = problem.sigmas
    # the rows of each noise group, in their units, from the problem's row layout
    groups = problem.layout.by_group(r[:m], s)
    if "whitened" in groups:  # whitened actuator rows: one scale for both sigmas
        f = scale(groups["whitened"])
        return Sigmas(max(s.position * f, 1e-9), max(s.orientation * f, 1e-9), estimated=True)
    sp = scale(groups["position"]) if "position" in groups else s.position
    so = scale(groups["orientation"]) if "orientation" in groups else s.orientation
    return Sigmas(max(sp, 1e-9), max(so, 1e-9), estimated=True)


def weight_ratio_change(prob, old: Sigmas, new: Sigmas) -> float:
    """How much new weights would move the estimate of ``prob``: the change of the
    position-to-orientation weight ratio (log) when the problem has rows of both kinds and no
    prior; 0 when only a common scale changes (one kind of rows, or the whitened IK rows);
    inf with a prior (its weight against the data depends on the scale itself)."""
    if prob._prior_idx.size:
        return np.inf
    both = (any(m.has_position for m in prob.meas.markers)
            and any(m.has_orientation for m in prob.meas.markers))
    if prob.residual_kind == "ik" or not both:
        return 0.0
    return abs(np.log(new.position / new.orientation) - np.log(old.position / old.orientation))


def reweighted(refit, first: Fit, robust: bool = False, rounds: int = 6) -> tuple[Fit, Sigmas]:
    """Re-estimate the weights from a fit's residuals and re-fit until they settle.

    ``refit(sigmas, start)`` fits the same model and data with other weights. Without a
    prior only the ratio of the position and orientation weights moves the estimate (a common
    factor scales every residual alike; the covariance is scaled by the reduced chi-square):
    then the same solution is kept, with the new sigmas. With a prior (compliant, shrunk) the
    scale itself weighs the data against the prior, so the fit is repeated. The weights have
    settled when the re-estimated sigmas are within 5 % of those the fit used.
    Returns the last fit and the last sigmas (those the fit was weighted with, or the
    re-estimated ones when they would not move it)."""
    fit_ = first
    sig = first.problem.sigmas
    for _ in range(rounds):
        used = fit_.problem.sigmas
        new = estimate_sigmas(fit_.problem, fit_.x, fit_.identifiability.rank, robust=robust,
                              residuals=fit_.solution.residuals)
        change = max(abs(np.log(new.position / used.position)),
                     abs(np.log(new.orientation / used.orientation)))
        sig = new
        if change < 0.05 or weight_ratio_change(fit_.problem, used, new) < 0.05:
            break
        fit_ = refit(sig, fit_)
    return fit_, sig


def linearized_sigmas(prob: Problem, free: np.ndarray, r: np.ndarray, J: np.ndarray,
                      robust: bool = False) -> Sigmas:
    """Sigmas from the residuals of one Gauss-Newton step from the starting point (residuals
    ``r``, Jacobian ``J`` there; the kinematic one serves: at the nominal model's errors,
    Jlog3 is the identity within a percent): near the calibrated residuals' (UR10 camera:
    their position-to-orientation ratio within 5 %), where the frames-only residuals are
    several times larger and in another ratio; weighting the first solve with them usually
    saves the re-fit of ``reweighted``."""
    Jf = J[:, free]
    step = np.linalg.lstsq(Jf, -r, rcond=None)[0]
    return estimate_sigmas(prob, None, int(free.sum()), robust=robust, residuals=r + Jf @ step)


def noise_sigmas(robot: Robot, meas: Measurements, sigmas: Sigmas, base: pin.SE3,
                 markers: dict, known=frozenset(), kind: str = "full") -> Sigmas:
    """The data's noise level before any model is chosen: the residuals of one linearized
    step of the ``kind`` model (every geometric parameter) on all poses. It puts position
    and orientation errors in the same units for the model choice; the frames-only residuals
    would not (UR10 camera, per component: 6.6 mm / 0.31 deg against 1.94 mm / 0.216 deg, which
    weighs orientation 2.4x too much against position)."""
    prob = build_problem(robot, meas, kind, sigmas=sigmas, base=base, markers=markers,
                         known=known)
    cache: dict = {}
    free = _analysis(prob, cache, 1e-6).free
    return linearized_sigmas(prob, free, cache["r"], cache["J"])


#: search ranges of the frames for the global optimizers, about their closed-form estimates
FRAME_BOUNDS = (5e-3, np.deg2rad(0.5))


def search_bounds(prob: Problem, spread: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of a global search: each geometric parameter within ``spread`` times its
    tolerance (declared by the robot, else 1 mm / 0.1 deg), the frames within
    ``FRAME_BOUNDS`` (m, rad) of their closed-form estimates."""
    half = np.empty(prob.n)
    half[:prob.n_geometric] = spread * prob.tolerances()
    for i, p in enumerate(prob.parameters[prob.n_geometric:], prob.n_geometric):
        half[i] = FRAME_BOUNDS[p.unit != "m"]
    return -half, half


def _solve_global(prob, x0, free, solver, loss, opts, condition=1.0):
    from .solvers.global_opt import solve_global
    refine = opts.pop("refine", True)
    lo, hi = search_bounds(prob, opts.pop("spread", 3.0))
    g = solve_global(prob, x0, free, solver, lo, hi, **opts)
    if not refine:
        r, J = prob.residuals(g.x, jacobian=True)
        g.residuals, g.jacobian = r, J
        return g
    sol = solve(prob, g.x, free, loss=loss, condition=condition)
    sol.history = g.history + sol.history
    sol.message = f"{g.message}, best cost {g.cost:.6g}; refined by LM: {sol.message}"
    sol.nfev += g.nfev
    return sol


def _inverse_normal(H: np.ndarray) -> np.ndarray:
    """Inverse of the normal matrix of the identifiable parameters: by Cholesky (positive
    definite by construction, 30 us at 30 parameters), the pseudo-inverse where it is not
    (116 us). LAPACK's potrf / potrs themselves (``lm.cholesky_solve``), as scipy's
    cho_factor / cho_solve call them (the same numbers without their wrappers' checks: 32 us
    against 55 at 42 parameters)."""
    if not len(H):  # nothing identifiable (every frame known): SciPy < 1.14 refuses 0 x 0
        return np.zeros((0, 0))
    if not np.isfinite(H).all():  # (the covariance check says so; no inverse of it)
        return np.full(H.shape, np.nan)
    inv = cholesky_solve(H, np.eye(len(H)))
    return np.linalg.pinv(H) if inv is None else inv


def _nominal_jacobian(prob: Problem, cache: dict) -> np.ndarray:
    """The identification Jacobian at the starting point (orientation rows without Jlog3);
    the residuals there in ``cache["r"]``."""
    if "J" not in cache:
        cache["r"], cache["J"] = prob.residuals(np.zeros(prob.n), jacobian=True, kinematic=True)
    return cache["J"]


def _analysis(prob: Problem, cache: dict, rtol: float) -> Identifiability:
    """Identifiability at the starting point; with known frames, of the other parameters
    only (they keep what the frames absorbed), the known frames' columns zero in K."""
    J = _nominal_jacobian(prob, cache)
    fixed = prob.fixed_mask
    if not fixed.any():
        return analyze(J, prob.names, [p.group for p in prob.parameters], rtol=rtol)
    keep = np.flatnonzero(~fixed)
    sub = analyze(J[:, keep], [prob.names[i] for i in keep],
                  [prob.parameters[i].group for i in keep], rtol=rtol)
    free = np.zeros(prob.n, bool)
    free[keep[sub.free]] = True
    # base-parameter map over every non-free parameter (known frames: zero columns)
    dep_full = np.flatnonzero(~free)
    K = np.zeros((sub.rank, dep_full.size))
    K[:, np.searchsorted(dep_full, keep[~sub.free])] = sub.K
    return Identifiability(list(prob.names), free, sub.rank, sub.condition_number,
                           sub.dropped, K, sub.singular_values)


def _same_references(a: Problem, b: Problem) -> bool:
    """Whether two problems are the same model on the same poses about the same frames."""
    return (a.meas is b.meas and a.kind == b.kind and a.residual_kind == b.residual_kind
            and np.array_equal(a.fixed_mask, b.fixed_mask)
            and a.base.reference.isApprox(b.base.reference, 0.0)
            and a.markers.keys() == b.markers.keys()
            and all(a.markers[k].reference.isApprox(b.markers[k].reference, 0.0)
                    for k in a.markers))


def fit(robot: Robot, meas: Measurements, kind: str, sigmas: Sigmas,
        base: pin.SE3 | None = None, markers: dict | None = None, loss: str = "linear",
        rtol: float = 1e-6, start: Fit | None = None, prior=None,
        known: frozenset | set = frozenset(), residual: str = "pose", solver: str = "lm",
        solver_options: dict | None = None, first_weights: bool = False,
        subset=None) -> Fit:
    """Build, analyze and solve one candidate model on ``meas``.

    ``start``: a previous fit of the same model and data (e.g. with other weights) whose
    solution is the starting point. ``prior``: (length [m], angle [rad]) standard deviations
    of the ``shrunk`` model's prior (default ``problem.PRIOR``). ``solver``: "lm" or a global
    optimizer (``solvers.global_opt``: ga, pso, qpso, sapso, de) with ``solver_options``
    (population, generations, seed, spread, refine, progress). ``first_weights``: with
    estimated sigmas and no ``start``, weight the solve by ``linearized_sigmas`` instead.
    ``subset``: a ``parameters.subset.ParameterSubset`` (the others held at nominal).
    """
    kw = {} if prior is None else {"prior": prior}
    prob = build_problem(robot, meas, kind, sigmas=sigmas, base=base, markers=markers,
                         known=known, residual=residual, subset=subset, **kw)
    x0 = np.zeros(prob.n)
    # a start of the same model (its parameters' names), or None
    same = start if start is not None and start.problem.names == prob.names else None
    at0: dict = {}
    if same is not None and _same_references(same.problem, prob) and same.rtol == rtol:
        # the same model, poses and frames with other weights: scaling the position and
        # orientation rows by positive factors changes no linear relation between the
        # Jacobian's columns, so the base parameter set is the start's (only a margin at
        # the rtol threshold could move, and the conditioning by the ratio's change)
        ida = same.identifiability
    else:
        ida = _analysis(prob, at0, rtol)
    if prob.n_residuals <= ida.rank:
        raise NotEnoughData(len(meas), ida.rank, prob.equations_per_pose, source=meas.source,
                            n_requested=prob.n)
    if same is not None:  # (a minimum-norm start's base values are not a base solution's)
        x0 = (np.where(ida.free, same.x, 0.0) if same.representation == "base"
              else np.zeros(prob.n))
    elif first_weights and sigmas.estimated and prob.residual_kind == "pose":
        J0 = _nominal_jacobian(prob, at0)
        prob.sigmas = linearized_sigmas(prob, ida.free, at0["r"], J0, robust=loss != "linear")
    from .solvers.global_opt import LOCAL_SOLVERS
    if solver in LOCAL_SOLVERS:  # by name, as scipy's least_squares takes its method
        if (same is not None and same.representation == "minimum-norm"
                and ida is same.identifiability):
            # the start's representation with the start's base set (other weights): its
            # family solved again from its theta (its base representative is a different
            # point beyond first order, where the loops may not close)
            B = minimum_norm_map(ida, tolerance_weights(prob))
            assert B is not None  # (a minimum-norm start has dropped parameters)
            theta = np.linalg.lstsq(B, same.x, rcond=None)[0]
            again = _solve_along(prob, ida, B, theta, loss, solver, rtol, budget=None,
                                 gain=same.representation_gain)
            if again is not None:
                return again
        sol = solve(prob, x0, ida.free, loss=loss, condition=ida.condition_number, method=solver)
        least = _minimum_norm(prob, ida, sol, loss, solver, rtol)
        if least is not None:
            return least
    else:
        sol = _solve_global(prob, x0, ida.free, solver, loss, dict(solver_options or {}),
                            condition=ida.condition_number)
    return finished(prob, ida, sol, rtol)


def _minimum_norm(prob: Problem, ida: Identifiability, sol: SolveResult, loss: str,
                  method: str, rtol: float = 1e-6) -> Fit | None:
    """The fit on the minimum-norm representation (``parameters.representation``) when it
    fits the training rows better than the base one ``sol`` by ``MIN_GAIN``; else None.

    The family is linearized first at its representative of ``sol``'s class (one
    evaluation with the Jacobian): where one Gauss-Newton step from there predicts less than
    ``MIN_GAIN``, the base values stand without a solve."""
    if not sol.converged or not (~ida.free).any():
        return None
    B = minimum_norm_map(ida, tolerance_weights(prob))
    if B is None:
        return None
    theta0 = sol.x[ida.free]
    try:
        r, J = prob.residuals(B @ theta0, jacobian=True)
        rb = sol.residuals if sol.residuals is not None else prob.residuals(sol.x,
                                                                            jacobian=False)[0]
    except LoopNotClosed:
        return None
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(J))):
        return None
    # the gain one Gauss-Newton step of the family predicts from there, against what one step
    # of the base set still predicts from its solution (a solve that settled early leaves
    # some: not a gain of the representation): below MIN_GAIN the base values stand without
    # a solve (the dependencies hold beyond first order, or the family fits no better)
    Jb = sol.jacobian if sol.jacobian is not None else prob.residuals(sol.x, jacobian=True)[1]
    left = gn_decrement(Jb[:, ida.free], rb)
    Jt = J @ B
    step = np.linalg.lstsq(Jt, -r, rcond=None)[0]
    if float(rb @ rb) - 2.0 * left - float(np.sum((r + Jt @ step) ** 2)) < MIN_GAIN:
        return None
    return _solve_along(prob, ida, B, theta0, loss, method, rtol, budget=max(sol.nfev, 10),
                        base=sol, base_left=left)


def _solve_along(prob: Problem, ida: Identifiability, B: np.ndarray, theta0: np.ndarray,
                 loss: str, method: str, rtol: float, budget: int | None,
                 base: SolveResult | None = None, gain: float = 0.0,
                 base_left: float = 0.0) -> Fit | None:
    """The fit on the minimum-norm family x = B theta from ``theta0``: None when it does not
    converge within ``budget`` evaluations, or (against the ``base`` solution) gains less
    than ``MIN_GAIN`` (``base_left``: the cost one more Gauss-Newton step of the base set
    predicts to remove, not counted as gain). Without ``base`` (a start's family solved
    again), ``gain`` is the start's."""
    along = Along(prob, B)
    try:
        t = solve(along, theta0, np.ones(B.shape[1], bool), loss=loss, max_nfev=budget,
                  condition=ida.condition_number, method=method)
    except LoopNotClosed:  # (at its start: the loops do not close there)
        return None
    gain = gain if base is None else 2.0 * (base.cost - base_left - t.cost)
    if not t.converged or (base is not None and not gain >= MIN_GAIN):
        return None
    # the solution in the problem's parameters (its Jacobian there is not J B: evaluated again
    # by whoever needs the full one)
    nfev = t.nfev + (0 if base is None else base.nfev + 1)
    history = t.history if base is None else base.history + t.history
    sol_x = SolveResult(B @ t.x, t.cost, t.converged, nfev, t.message, history, t.residuals,
                        None)
    JB = t.jacobian if t.jacobian is not None else along.residuals(t.x, jacobian=True)[1]
    return finished(prob, ida, sol_x, rtol, B=B, JB=JB, gain=gain)


def finished(prob: Problem, ida: Identifiability, sol: SolveResult, rtol: float = 1e-6,
             B: np.ndarray | None = None, JB: np.ndarray | None = None,
             gain: float = 0.0) -> Fit:
    """The Fit of a solution ``sol`` of ``prob`` over the free parameters of ``ida``: the
    covariance of those (scaled by the reduced chi-square), the degrees of freedom and the
    effective parameter count (any solver's answer: ``fit``, ``separation``). With ``B``, a
    solution on the minimum-norm family x = B theta (``parameters.representation``; ``JB``
    its Jacobian J B at ``sol.x`` when at hand, ``gain`` its chi-square gain): the covariance
    s^2 B (B^T J^T J B)^-1 B^T over every parameter."""
    idx = np.flatnonzero(ida.free)
    if JB is not None:
        Jc = JB
    else:
        J = sol.jacobian
        if J is None:
            _, J = prob.residuals(sol.x, jacobian=True)
        Jc = J[:, idx] if B is None else J @ B
    dof = prob.n_residuals - Jc.shape[1]
    s2 = 2 * sol.cost / dof
    H_inv = _inverse_normal(Jc.T @ Jc)
    if B is None:
        cov = np.zeros((prob.n, prob.n))
        cov[np.ix_(idx, idx)] = s2 * H_inv
    else:
        cov = s2 * (B @ H_inv @ B.T)
    Jm = Jc[:prob.n_measurement_residuals]
    n_eff = (float(np.trace(H_inv @ (Jm.T @ Jm))) if prob.n_residuals > len(Jm)
             else float(Jc.shape[1]))
    return Fit(prob, ida, sol, cov, dof, n_eff, rtol,
               covariance_problem=check_covariance(s2 * H_inv),
               representation="base" if B is None else "minimum-norm",
               representation_gain=0.0 if B is None else float(gain))


def identifiability(prob: Problem, rtol: float = 1e-6) -> Identifiability:
    """The base set of ``prob``'s parameters that are not fixed (``Problem.fixed_mask``: known
    frames, a subset's held parameters), at the starting point."""
    return _analysis(prob, {}, rtol)
