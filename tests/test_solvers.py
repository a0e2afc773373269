"""Global optimizers (solvers/global_opt.py): the paper-specific swarm variants on standard
functions, and every solver on a calibration, with and without the LM polish."""

import numpy as np
import pytest

import kincal_pin as kp
from kincal_pin.cli import main
from kincal_pin.solvers.global_opt import GLOBAL_SOLVERS, swarm


def sphere(Z):
    return np.sum((Z - 0.3) ** 2, axis=1)


def rosenbrock(Z):
    return np.sum(100 * (Z[:, 1:] - Z[:, :-1] ** 2) ** 2 + (1 - Z[:, :-1]) ** 2, axis=1)


def rastrigin(Z):
    return 10 * Z.shape[1] + np.sum(Z ** 2 - 10 * np.cos(2 * np.pi * Z), axis=1)


@pytest.mark.parametrize("variant", ["pso", "qpso", "sapso"])
def test_swarm_variants_find_the_minima_of_standard_functions(variant):
    kw = dict(crossover=variant == "qpso", annealing=variant == "sapso")
    best = swarm(sphere, np.full(5, -2.0), np.full(5, 2.0), 40, 300, np.random.default_rng(0), **kw)
    assert np.abs(best - 0.3).max() < 1e-4
    best = swarm(rastrigin, np.full(3, -5.12), np.full(3, 5.12), 40, 300, np.random.default_rng(0),
                 **kw)
    assert rastrigin(best[None])[0] < 1e-6  # the global minimum among its many local ones
    best = swarm(rosenbrock, np.full(2, -2.0), np.full(2, 2.0), 40, 300, np.random.default_rng(0),
                 **kw)
    assert np.abs(best - 1.0).max() < 1e-3
    # seeded: the same run twice, another with another seed
    a = swarm(sphere, np.full(3, -2.0), np.full(3, 2.0), 10, 5, np.random.default_rng(7), **kw)
    b = swarm(sphere, np.full(3, -2.0), np.full(3, 2.0), 10, 5, np.random.default_rng(7), **kw)
    c = swarm(sphere, np.full(3, -2.0), np.full(3, 2.0), 10, 5, np.random.default_rng(8), **kw)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


@pytest.fixture(scope="module")
def cmm():
    robot = kp.load_robot("cmm3dof")
    sim = kp.simulate(robot, 12, {1: "tip"}, params="dh", orientation=False,
                      noise=(2e-5, 1e-4), seed=0)
    lm = kp.calibrate(robot, sim.measurements, params="dh", sigmas=(2e-5, 1e-4))
    return robot, sim, lm


@pytest.mark.parametrize("solver", GLOBAL_SOLVERS)
def test_every_global_solver_calibrates_and_lm_polishes_it(cmm, solver):
    robot, sim, lm = cmm
    opts = {"population": 20, "generations": 25, "seed": 1}
    raw = kp.calibrate(robot, sim.measurements, params="dh", sigmas=(2e-5, 1e-4), solver=solver,
                       solver_options={**opts, "refine": False})
    nominal = raw.metrics["nominal"].train["position_m"]["norm"]["rms"]
    got = raw.metrics["calibrated"].train["position_m"]["norm"]["rms"]
    best = lm.metrics["calibrated"].train["position_m"]["norm"]["rms"]
    print(f"{solver}: {1e3 * got:.4f} mm alone, LM {1e3 * best:.4f} mm, nominal "
          f"{1e3 * nominal:.4f} mm")
    assert got < nominal and got >= best * (1 - 1e-9)
    # reproducible with its seed
    again = kp.calibrate(robot, sim.measurements, params="dh", sigmas=(2e-5, 1e-4), solver=solver,
                         solver_options={**opts, "refine": False})
    assert np.array_equal(raw.fit.x, again.fit.x)
    polished = kp.calibrate(robot, sim.measurements, params="dh", sigmas=(2e-5, 1e-4),
                            solver=solver, solver_options=opts)
    assert polished.fit.solution.cost == pytest.approx(lm.fit.solution.cost, rel=1e-8)
    assert "refined by LM" in polished.report()


def test_solver_from_the_command_line_and_bad_names(tmp_path, capsys):
    data = tmp_path / "d.csv"
    assert main(["simulate", "cmm3dof", "-n", "12", "--marker", "1=tip", "-o", str(data),
                 "--params", "dh", "--position-only"]) == 0
    assert main(["calibrate", "cmm3dof", str(data), "--marker", "1=tip", "--params", "dh",
                 "--solver", "qpso", "--population", "10", "--generations", "5", "--quiet"]) == 0
    assert "qpso: 5 generations of 10" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["calibrate", "cmm3dof", str(data), "--marker", "1=tip", "--solver", "annealing"])
    with pytest.raises(kp.KincalError, match="unknown solver 'bfgs'"):
        kp.calibrate("cmm3dof", kp.read_csv(data, {1: "tip"}, ["joint1", "joint2", "joint3"]),
                     solver="bfgs")


@pytest.mark.parametrize("solver", GLOBAL_SOLVERS)
def test_every_global_solver_alone_reaches_the_lm_optimum_within_one_percent(solver):
    """Seed 003's protocol in simulation: cmm3dof, 12 points, DH parameters, the base known;
    each optimizer alone (no LM polish), 60 particles x 500 generations."""
    robot = kp.load_robot("cmm3dof")
    sim = kp.simulate(robot, 12, {1: "tip"}, params="dh", orientation=False,
                      noise=(2e-5, 1e-4), seed=0)
    kw = dict(params="dh", sigmas=(2e-5, 1e-4), known_base=sim.base)
    lm = kp.calibrate(robot, sim.measurements, **kw)
    res = kp.calibrate(robot, sim.measurements, solver=solver, **kw,
                       solver_options={"population": 60, "generations": 500, "seed": 2,
                                       "refine": False})
    ratio = res.fit.solution.cost / lm.fit.solution.cost
    print(f"{solver}: cost {ratio:.6f} x LM's, {res.fit.solution.nfev} evaluations")
    assert 1 - 1e-9 <= ratio <= 1.01


def test_local_methods_by_name_reach_the_same_optimum(ur10):
    """solver= takes scipy's local method names: lm (the default), minpack, trf, dogbox; on
    the same data each reaches the same optimum (the default to 1e-6 of the cost), and a
    robust loss is refused by minpack, which has none."""
    from kincal_pin.errors import InvalidArgument
    sim = kp.simulate(ur10, 40, {1: "tool0"}, seed=5)
    costs, x = {}, {}
    for method in ("lm", "minpack", "trf", "dogbox"):
        res = kp.calibrate(ur10, sim.measurements, params="full", solver=method,
                           sigmas=(50e-6, np.deg2rad(0.01)))
        assert res.converged, (method, res.fit.solution.message)
        costs[method], x[method] = res.fit.solution.cost, res.fit.x
    for method in ("minpack", "trf", "dogbox"):
        assert abs(costs[method] - costs["lm"]) <= 1e-6 * costs["lm"] + 1e-9, costs
        assert np.allclose(x[method], x["lm"], atol=1e-6), method
    with pytest.raises(InvalidArgument, match="no robust loss"):
        kp.calibrate(ur10, sim.measurements, params="full", solver="minpack", loss="huber")
    with pytest.raises(InvalidArgument, match="dogbox"):
        kp.calibrate(ur10, sim.measurements, params="full", solver="newton")


class _Cubes:
    """residuals x_0^3 - 8 - x_1 / 100, x_1^3 - 8, x_0 - x_1 (a stand-in closed-loop problem):
    the optimum near x = 2, and "loops that do not close" (LoopNotClosed) beyond |x_i| = 2.1,
    where the undamped Gauss-Newton step from 1.2 lands (2.65)."""

    n_residuals = n_measurement_residuals = 3

    def __init__(self):
        self.open_steps = 0

    def residuals(self, x, jacobian=True):
        from kincal_pin.errors import LoopNotClosed
        if np.any(np.abs(x) > 2.1):
            self.open_steps += 1
            raise LoopNotClosed(["stand-in"], float(np.max(np.abs(x)) - 2.1))
        x = np.asarray(x, float)
        r = np.array([x[0] ** 3 - 8 - 0.01 * x[1], x[1] ** 3 - 8, x[0] - x[1]])
        J = np.array([[3 * x[0] ** 2, -0.01], [0, 3 * x[1] ** 2], [1, -1]])
        return r, J


@pytest.mark.parametrize("method, condition, loss", [
    ("lm", 1.0, "linear"), ("lm", 1e6, "linear"), ("trf", 1.0, "huber"), ("dogbox", 1, "linear")])
def test_a_step_where_the_loops_do_not_close_is_a_rejected_step(method, condition, loss):
    """normal_lm (lm, well conditioned), the dogleg (lm past DOGLEG_CONDITION; dogbox) and
    trf (a robust loss) step back from a trial where the loops do not close instead of
    ending in LoopNotClosed, and reach the optimum the open-free fit reaches from nearby."""
    from kincal_pin.errors import LoopNotClosed
    from kincal_pin.solvers.lm import solve
    free = np.ones(2, bool)
    prob = _Cubes()
    got = solve(prob, np.array([1.2, 1.2]), free, loss=loss, condition=condition, method=method)
    assert prob.open_steps >= 1  # (the case is the one described)
    near = solve(_Cubes(), np.array([1.99, 1.99]), free, loss=loss, condition=condition,
                 method=method)
    assert got.converged and np.allclose(got.x, near.x, atol=1e-6), (got, near)
    assert abs(got.x[1] - 2.0) < 1e-3
    with pytest.raises(LoopNotClosed):  # the starting point itself: an error, as before
        solve(_Cubes(), np.array([2.5, 1.2]), free, loss=loss, condition=condition,
              method=method)
    if method == "lm" and loss == "linear":  # MINPACK cannot take an open step: an error
        with pytest.raises(LoopNotClosed):
            solve(_Cubes(), np.array([1.2, 1.2]), free, method="minpack")


class _Offset:
    """residuals x - c: the optimum c, cost 0.5 |x - c|^2 (a stand-in problem)."""

    def __init__(self, c):
        self.c = np.asarray(c, float)

    def residuals(self, x, jacobian=False):
        return np.asarray(x, float) - self.c, None


@pytest.mark.parametrize("method", ["ga", "pso"])
def test_pymoo_ga_and_pso_start_from_the_starting_point_like_seed_003(method):
    """Seed 003 starts every method from the nominal values: the start is one individual of
    the first population, so one generation from a start at the optimum keeps cost 0; with
    pymoo's own sampling (include_start=False) it does not."""
    from kincal_pin.solvers.global_opt import solve_global
    c = np.array([0.3, -0.2, 0.1, 0.05])
    free = np.ones(4, bool)
    lo, hi = -np.ones(4), np.ones(4)
    kept = solve_global(_Offset(c), c.copy(), free, method, lo, hi, population=6, generations=1,
                        seed=3)
    lost = solve_global(_Offset(c), c.copy(), free, method, lo, hi, population=6, generations=1,
                        seed=3,
                        include_start=False)
    assert kept.cost == 0.0 and np.array_equal(kept.x, c)
    assert lost.cost > 1e-4


def test_pymoo_pso_has_seed_003s_settings_and_takes_pymoos_back(monkeypatch):
    """No mutation of the best particle, velocity limited to the whole range (pymoo's 20 %
    clamp off); algorithm_options restores pymoo's defaults."""
    import pymoo.algorithms.soo.nonconvex.pso as mod

    from kincal_pin.solvers.global_opt import solve_global
    made = []
    orig = mod.PSO.__init__

    def spy(self, *a, **kw):
        made.append(kw)
        orig(self, *a, **kw)

    monkeypatch.setattr(mod.PSO, "__init__", spy)
    for opts in (None, {"pertube_best": True, "max_velocity_rate": 0.2}):
        solve_global(_Offset(np.zeros(2)), np.zeros(2), np.ones(2, bool), "pso", -np.ones(2),
                     np.ones(2), population=4, generations=2, algorithm_options=opts)
    assert made[0]["pertube_best"] is False and made[0]["max_velocity_rate"] == 1.0
    assert made[0]["adaptive"] is False and made[0]["c1"] == made[0]["c2"] == 2.0
    assert made[1]["pertube_best"] is True and made[1]["max_velocity_rate"] == 0.2
