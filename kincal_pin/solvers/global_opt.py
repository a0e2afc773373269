"""Global (population) optimizers for the same problem as Levenberg–Marquardt.

What they minimize is the problem's cost, half the sum of squared weighted residuals, over
its identifiable parameters, inside bounds: the geometric parameters within ``spread`` times
their tolerances (declared by the robot, or one default per unit), the frames within
``frame_bounds`` of their closed-form estimates. Every run is seeded and reproducible; a
population is evaluated in one call of ``population_costs``.

- ``"ga"``: pymoo's genetic algorithm (simulated binary crossover, polynomial mutation,
  tournament selection) — seed 002 and seed 003 §4.3.
- ``"pso"``: pymoo's particle swarm with seed 003 §4.2's settings: c1 = c2 = 2 and the inertia
  decreasing linearly from 1 to 0.5 over the run (eq. 9), not pymoo's adaptive one; without
  pymoo's extras that seed 003 does not have (the polynomial mutation of the best particle
  each generation, ``pertube_best``; the velocity clamped to 20 % of the range,
  ``max_velocity_rate``): the velocity is limited to the whole range, as in ``swarm``.
- GA and PSO start, like ``swarm``, with the starting point ``x0`` (the nominal model) as one
  individual of the first population (seed 003: "the nominal values of the parameters were
  also used as the initial value"), the others uniform within the bounds;
  ``include_start=False`` leaves pymoo's own sampling (Latin hypercube for PSO, uniform for
  GA). ``algorithm_options`` overrides the constructor's arguments (e.g. pymoo's defaults
  ``{"pertube_best": True, "max_velocity_rate": 0.2}``, to measure what they change).
- ``"de"``: SciPy's differential evolution (best1bin), a baseline.
- ``"qpso"`` and ``"sapso"``: seed 003 §4.4 and §4.5, which no library has, written here on
  one swarm core (eqs. 7–9): QPSO adds, each iteration, the offspring of the quadratic
  crossover of three particles (eq. 11), which replaces the worst particle; SA-PSO accepts a
  worse personal or global best with the Metropolis probability exp(-Δf/T) (eq. 12),
  T(k) = T0 α^(k^(1/N)) (eq. 13), w = w0 (1 - (T0 - T)/(β T0)) (eq. 14).

``refine=True`` (the default of ``fit``) polishes the best point by Levenberg–Marquardt.
"""

from __future__ import annotations

import time

import numpy as np

from ..progress import bar
from .lm import SolveResult

GLOBAL_SOLVERS = ("ga", "pso", "qpso", "sapso", "de")
#: local least-squares methods by name, as scipy names them (``solvers.lm.METHODS``)
LOCAL_SOLVERS = ("lm", "trf", "dogbox", "minpack")
SOLVERS = LOCAL_SOLVERS + GLOBAL_SOLVERS


def population_costs(problem, x0: np.ndarray, idx: np.ndarray, Z: np.ndarray) -> np.ndarray:
    """Costs (half the squared weighted residual norm) of the rows of ``Z`` (P, len(idx)),
    each the free parameters ``idx`` of a full vector otherwise equal to ``x0``. A failed
    evaluation (a pose whose loops do not close) costs infinity."""
    from ..errors import KincalError
    out = np.empty(len(Z))
    x = x0.copy()
    for i, z in enumerate(Z):
        x[idx] = z
        try:
            r, _ = problem.residuals(x, jacobian=False)
            out[i] = 0.5 * float(r @ r) if np.all(np.isfinite(r)) else np.inf
        except (KincalError, np.linalg.LinAlgError, FloatingPointError):
            out[i] = np.inf
    return out


def solve_global(problem, x0: np.ndarray, free: np.ndarray, method: str, lower: np.ndarray,
                 upper: np.ndarray, population: int = 40, generations: int = 100, seed: int = 0,
                 progress=None, include_start: bool = True,
                 algorithm_options: dict | None = None) -> SolveResult:
    """Minimize the problem's cost over the ``free`` parameters within [lower, upper]
    (full-length vectors; only the free entries are used) by ``method``; ``include_start``
    and ``algorithm_options``: pymoo's GA and PSO (module docstring)."""
    if method not in GLOBAL_SOLVERS:
        from ..errors import InvalidArgument
        raise InvalidArgument(f"unknown solver {method!r}; choose one of {', '.join(SOLVERS)}")
    x0 = np.asarray(x0, float)
    idx = np.flatnonzero(free)
    lo, hi = np.asarray(lower, float)[idx], np.asarray(upper, float)[idx]
    history: list[float] = []
    n_eval = [0]
    t0 = time.perf_counter()

    def costs(Z):
        Z = np.atleast_2d(Z)
        n_eval[0] += len(Z)
        return population_costs(problem, x0, idx, Z)

    done = [0]  # generations shown on the bar

    def report(gen, best):
        history.append(float(best))
        shown.update(max(0, min(gen, generations) - done[0]))
        done[0] = max(done[0], min(gen, generations))
        shown.set_postfix_str(f"best cost {best:.4g}", refresh=False)
        if progress is not None and (gen % 10 == 0 or gen == generations):
            progress(f"{method}: generation {gen}/{generations}, best cost {best:.6g} "
                     f"({n_eval[0]} evaluations, {time.perf_counter() - t0:.1f} s)")

    rng = np.random.default_rng(seed)
    with bar(f"{method} generations", total=generations, unit="gen") as shown:
        if method in ("ga", "pso"):
            start = np.clip(x0[idx], lo, hi) if include_start else None
            z = _pymoo(method, costs, lo, hi, population, generations, seed, report, start,
                       dict(algorithm_options or {}))
        elif method == "de":
            z = _de(costs, lo, hi, population, generations, seed, report)
        else:
            z = swarm(costs, lo, hi, population, generations, rng, report,
                      crossover=method == "qpso", annealing=method == "sapso")
    x = x0.copy()
    x[idx] = z
    best = costs(z[None])[0]
    history.append(float(best))
    return SolveResult(x, float(best), bool(np.isfinite(best)), n_eval[0],
                       f"{method}: {generations} generations of {population}", history)


def _pymoo(method, costs, lo, hi, population, generations, seed, report, start=None,
           options=None):
    from pymoo.core.callback import Callback
    from pymoo.core.problem import Problem as MooProblem
    from pymoo.optimize import minimize

    class P(MooProblem):
        def __init__(self):
            super().__init__(n_var=len(lo), n_obj=1, xl=lo, xu=hi)

        def _evaluate(self, Z, out, *args, **kwargs):
            c = costs(Z)
            out["F"] = np.where(np.isfinite(c), c, 1e300)

    class Track(Callback):
        def notify(self, algorithm):
            gen = algorithm.n_gen
            if method == "pso":  # seed 003 eq. 9: w from 1 to 0.5, linear in the generation
                algorithm.w = 0.5 + 0.5 * (generations - gen) / generations
            report(gen, float(algorithm.opt.get("F").min()))

    kw = {}
    if start is not None:  # the start as the first individual, the rest uniform in the box
        X = np.random.default_rng(seed).uniform(lo, hi, (population, len(lo)))
        X[0] = start
        kw["sampling"] = X
    if method == "ga":
        from pymoo.algorithms.soo.nonconvex.ga import GA
        algo = GA(pop_size=population, eliminate_duplicates=True, **{**kw, **(options or {})})
    else:
        from pymoo.algorithms.soo.nonconvex.pso import PSO
        kw.update(pertube_best=False, max_velocity_rate=1.0)
        algo = PSO(pop_size=population, w=1.0, c1=2.0, c2=2.0, adaptive=False,
                   **{**kw, **(options or {})})
    res = minimize(P(), algo, ("n_gen", generations), seed=seed, callback=Track(), verbose=False)
    return np.asarray(res.X, float).reshape(-1)


def _de(costs, lo, hi, population, generations, seed, report):
    from scipy.optimize import differential_evolution
    gen = [0]

    def f(Z):  # vectorized: Z is (n, P)
        return costs(np.asarray(Z).T)

    def cb(intermediate_result):
        gen[0] += 1
        report(gen[0], float(intermediate_result.fun))

    res = differential_evolution(f, list(zip(lo, hi, strict=True)),
                                 popsize=max(1, population // len(lo)), maxiter=generations,
                                 seed=seed, vectorized=True, updating="deferred", polish=False,
                                 tol=0.0, callback=cb)
    return np.asarray(res.x, float)


def swarm(costs, lo, hi, population, generations, rng, report=None, c1=2.0, c2=2.0,
          w_start=1.0, w_end=0.5, crossover=False, annealing=False, T0=None, alpha=0.95,
          beta=2.0, N=1.0, T_min=1e-3):
    """Particle swarm of seed 003 (eqs. 7–9), with its QPSO (``crossover``, eq. 11) and
    SA-PSO (``annealing``, eqs. 12–14) variants. Returns the best position.

    SA-PSO: T0 (default: a tenth of the best first cost: a point 10 % worse than the best is
    accepted with probability 1/e at the start), alpha and N of eq. 13 (the seed does
    not give N; N = 1 is geometric cooling), beta of eq. 14 (2: w from w0 down to w0 / 2).
    Below the temperature's lower limit (seed 003 section 4.5 names one without its value;
    ours ``T_min`` times T0) no worse point is accepted: the swarm is the basic PSO. Without
    it, and with T0 the spread of the first costs (far from the optimum), the Metropolis
    rule kept accepting worse points for hundreds of generations: on cmm3dof the swarm never
    left the nominal model's cost (3400x the least-squares cost after 500 generations)."""
    n = len(lo)
    span = hi - lo
    X = rng.uniform(lo, hi, (population, n))
    X[0] = np.clip(0.0, lo, hi)  # seed 003: the nominal values are one starting particle
    V = rng.uniform(-span, span, (population, n)) * 0.1
    f = costs(X)
    P, fP = X.copy(), f.copy()
    g = int(np.argmin(fP))
    G, fG = P[g].copy(), fP[g]
    best, fbest = G.copy(), fG
    if annealing and T0 is None:
        T0 = 0.1 * float(fG) if np.isfinite(fG) and fG > 0 else 1.0
    for k in range(1, generations + 1):
        if annealing:
            T = T0 * alpha ** (k ** (1.0 / N))                       # eq. 13
            w = w_start * (1 - (T0 - T) / (beta * T0))               # eq. 14
        else:
            T = None
            w = (w_start - w_end) * (generations - k) / generations + w_end  # eq. 9
        r1, r2 = rng.uniform(size=(2, population, n))
        V = w * V + c1 * r1 * (P - X) + c2 * r2 * (G - X)            # eq. 8
        V = np.clip(V, -span, span)
        X = np.clip(X + V, lo, hi)                                   # eq. 7
        f = costs(X)
        better = f < fP
        if annealing and T < T_min * T0:
            T = None  # the lower limit: from here on the basic PSO
        if T is not None:  # Metropolis: a worse point may become the personal best (eq. 12)
            d = np.where(np.isfinite(f) & np.isfinite(fP), f - fP, np.inf)
            accept = ~better & (rng.uniform(size=population) < np.exp(-np.clip(d, 0, None) / T))
            better |= accept & np.isfinite(f)
        P[better], fP[better] = X[better], f[better]
        g = int(np.argmin(fP))
        if fP[g] < fG or (T is not None and np.isfinite(fP[g])
                          and rng.uniform() < np.exp(-max(fP[g] - fG, 0.0) / T)):
            G, fG = P[g].copy(), fP[g]
        if crossover:  # eq. 11: the minimum of the parabola through three particles
            a, b, c = rng.choice(population, 3, replace=False)
            xa, xb, xc, fa, fb, fc = P[a], P[b], P[c], fP[a], fP[b], fP[c]
            if np.all(np.isfinite([fa, fb, fc])):
                num = (xb ** 2 - xc ** 2) * fa + (xc ** 2 - xa ** 2) * fb + (xa ** 2 - xb ** 2) * fc
                den = (xb - xc) * fa + (xc - xa) * fb + (xa - xb) * fc
                ok = np.abs(den) > 1e-300
                child = np.where(ok, 0.5 * num / np.where(ok, den, 1.0), G)
                child = np.clip(child, lo, hi)
                fc_ = costs(child[None])[0]
                worst = int(np.argmax(fP))
                if fc_ < fP[worst]:
                    X[worst], P[worst], fP[worst] = child, child, fc_
                    if fc_ < fG:
                        G, fG = child.copy(), fc_
        if fG < fbest:
            best, fbest = G.copy(), fG
        if report is not None:
            report(k, fbest)
    return best
