"""Inject known errors, simulate noisy measurements, calibrate, and check the recovery.

Done-when of the core issue: ur10 and panda, placement errors ~1 mm / 0.1 deg, unknown base
and marker, noise 50 um (0.01 deg), 100 training poses. Statistics are pooled over three
independent simulations so that one unlucky draw neither hides nor fakes a defect.
"""

import numpy as np
import pytest

from kincal_pin.calibrate import calibrate
from kincal_pin.fit import fit
from kincal_pin.metrics import error_metrics
from kincal_pin.problem import build_problem
from kincal_pin.simulate import simulate

SEEDS = (0, 1, 2)


def _base_truth(robot, sim, res):
    """The values the base parameters take for the truth: fit the same base set to
    noise-free data of the true robot (exact, nonlinear definition of base parameters)."""
    clean = simulate(robot, len(sim.measurements),
                     {m.index: m.frame for m in sim.measurements.markers},
                     errors=sim.truth, base=sim.base, marker_placements=sim.markers,
                     q=sim.measurements.q, noise=(0.0, 0.0),
                     orientation=sim.measurements.markers[0].has_orientation)
    prob = res.fit.problem
    f = fit(robot, clean.measurements, res.params, res.sigmas, base=prob.base.reference,
            markers={k: b.reference for k, b in prob.markers.items()})
    assert np.array_equal(f.identifiability.free, res.fit.identifiability.free)
    return f.x


def _run(robot, link, orientation, seed):
    sim = simulate(robot, 100, {1: link}, orientation=orientation, seed=seed)
    val = simulate(robot, 100, {1: link}, orientation=orientation, seed=1000 + seed,
                   errors=sim.truth, base=sim.base, marker_placements=sim.markers)
    res = calibrate(robot, sim.measurements, params="full", validation=val.measurements)
    true_prob = build_problem(robot, val.measurements, "full", base=sim.base, markers=sim.markers)
    floor = error_metrics(true_prob.errors(sim.x_true))
    got = res.metrics["calibrated"].validation
    free = res.fit.identifiability.free
    z = (res.fit.x[free] - _base_truth(robot, sim, res)[free]) / res.fit.std[free]
    return res, floor, got, z


@pytest.mark.parametrize("name,link", [("ur10", "tool0"), ("panda", "panda_hand")])
def test_recovery_pose_measurements(request, name, link):
    robot = request.getfixturevalue(name)
    ratios_p, ratios_o, zs = [], [], []
    for seed in SEEDS:
        res, floor, got, z = _run(robot, link, True, seed)
        assert res.converged
        ratios_p.append(got["position_m"]["norm"]["rms"] / floor["position_m"]["norm"]["rms"])
        ratios_o.append(got["orientation_rad"]["norm"]["rms"]
                        / floor["orientation_rad"]["norm"]["rms"])
        zs.append(z)
        # the frames-only "before" is far from the floor: the test is not trivially met
        before = res.metrics["frames"].validation["position_m"]["norm"]["rms"]
        assert before > 5 * floor["position_m"]["norm"]["rms"]
    z = np.concatenate(zs)
    print(f"{name}: position RMS / floor {np.round(ratios_p, 4)}, orientation "
          f"{np.round(ratios_o, 4)}, "
          f"within 2 SE {np.mean(np.abs(z) < 2):.3f} of {z.size}")
    assert np.mean(ratios_p) <= 1.05 and np.mean(ratios_o) <= 1.05
    assert max(ratios_p + ratios_o) <= 1.10
    assert np.mean(np.abs(z) < 2) >= 0.90


def test_recovery_position_only(ur10):
    """Laser-tracker case: fewer equations per pose, so a larger statistical excess
    (about sqrt(1 + 27/300) = 1.044 expected) — checked against that, not against 5 %."""
    res, floor, got, z = _run(ur10, "tool0", False, 0)
    ratio = got["position_m"]["norm"]["rms"] / floor["position_m"]["norm"]["rms"]
    assert res.identifiability.rank == 27
    assert ratio < 1.10
    assert np.mean(np.abs(z) < 2) >= 0.85


def test_robust_loss_resists_outliers(ur10):
    """Five poses with 5 mm gross errors: Huber keeps the fit near the noise floor."""
    sim = simulate(ur10, 100, {1: "tool0"}, seed=7)
    bad = sim.measurements.markers[0].position
    bad[[3, 17, 40, 66, 90]] += np.array([5e-3, -4e-3, 3e-3])
    val = simulate(ur10, 100, {1: "tool0"}, seed=8, errors=sim.truth, base=sim.base,
                   marker_placements=sim.markers)
    lin = calibrate(ur10, sim.measurements, params="full", validation=val.measurements)
    hub = calibrate(ur10, sim.measurements, params="full", validation=val.measurements,
                    loss="huber")
    floor = error_metrics(build_problem(ur10, val.measurements, "full", base=sim.base,
                                        markers=sim.markers).errors(sim.x_true))["position_m"]["norm"]["rms"]
    r_lin = lin.metrics["calibrated"].validation["position_m"]["norm"]["rms"]
    r_hub = hub.metrics["calibrated"].validation["position_m"]["norm"]["rms"]
    assert r_hub < 1.2 * floor < 1.2 * 1.5 * floor < r_lin


@pytest.mark.parametrize("tolerance", [None, (1e-2, np.deg2rad(1.0))])
def test_normal_equations_solver_reaches_the_minpack_optimum(ur10, monkeypatch, tolerance):
    """normal_lm (plain least squares, well conditioned, and tall problems) finds MINPACK's
    optimum from the same start: errors of 1 mm / 0.1 deg, and of 10 mm / 1 deg (far from
    the nominal start, where the first steps must be damped)."""
    import kincal_pin.solvers.lm as lm
    from kincal_pin.problem import Sigmas
    sim = simulate(ur10, 150, {1: "tool0"}, seed=9, tolerance=tolerance)
    sig = Sigmas(50e-6, np.deg2rad(0.01), estimated=False)
    monkeypatch.setattr(lm, "PLAIN", "minpack")
    ref = fit(ur10, sim.measurements, "full", sig)
    assert "termination condition" in ref.solution.message  # MINPACK's words
    monkeypatch.setattr(lm, "PLAIN", "normal")
    tall = fit(ur10, sim.measurements, "full", sig, base=ref.problem.base.reference,
               markers={k: b.reference for k, b in ref.problem.markers.items()})
    assert tall.solution.message.startswith(("ftol", "xtol"))
    assert tall.solution.converged
    assert abs(tall.solution.cost - ref.solution.cost) <= 1e-9 * ref.solution.cost
    assert np.allclose(tall.x, ref.x, atol=1e-9)
