"""The parameters the data cannot identify: held at nominal (base) or at their minimum-norm
share (parameters/representation.py). The null directions, the projector and the solver's
reparametrized Jacobian are checked by their definitions and finite differences; which one a
fit takes, and what it buys, on the robot zoo's independent truth (test_zoo.py)."""

import numpy as np
import pytest

import kincal_pin as kp
from kincal_pin.fit import fit
from kincal_pin.parameters import representation as rep
from kincal_pin.problem import Sigmas


@pytest.fixture(scope="module")
def ur10_fit():
    robot = kp.load_robot("ur10")
    sim = kp.simulate(robot, 30, {1: "tool0"}, seed=3)
    f = fit(robot, sim.measurements, "full", Sigmas(50e-6, np.deg2rad(0.01), estimated=False),
            base=sim.base, markers=sim.markers)
    return f


def test_the_null_directions_change_no_residual_to_first_order(ur10_fit):
    f = ur10_fit
    ida, prob = f.identifiability, f.problem
    N = rep.null_directions(ida)
    assert N.shape == (prob.n, int((~ida.free).sum()))
    _, J = prob.residuals(np.zeros(prob.n), jacobian=True, kinematic=True)
    norms = np.linalg.norm(J, axis=0)
    Js = J / np.where(norms > 0, norms, 1.0)
    Ns = N * norms[:, None]  # the same moves in normalized columns
    # each move's effect: at most the share a dropped parameter may keep (identifiability)
    moved = np.linalg.norm(Js @ Ns, axis=0) / np.linalg.norm(Ns, axis=0)
    assert moved.max() < 1e-4, moved.max()


def test_the_minimum_norm_map_is_the_least_norm_member_of_the_class(ur10_fit):
    ida, prob = ur10_fit.identifiability, ur10_fit.problem
    w = rep.tolerance_weights(prob)
    B = rep.minimum_norm_map(ida, w)
    N = rep.null_directions(ida)
    theta = np.random.default_rng(0).normal(size=ida.rank) * 1e-3
    x = B @ theta
    base = np.zeros(prob.n)
    base[ida.free] = theta
    # the same class: a null move away from the base representative ...
    z = np.linalg.lstsq(N, x - base, rcond=None)[0]
    assert np.allclose(base + N @ z, x, atol=1e-15)
    # ... and orthogonal to every null move in the weighted norm (its least-norm member)
    assert np.abs(N.T @ (w * x)).max() < 1e-9 * np.abs(w * x).max()
    # the base representative of it is the one it came from
    assert np.allclose(ida.project(x), base, atol=1e-15)


def test_the_reparametrized_jacobian_matches_finite_differences(ur10_fit):
    ida, prob = ur10_fit.identifiability, ur10_fit.problem
    B = rep.minimum_norm_map(ida, rep.tolerance_weights(prob))
    along = rep.Along(prob, B)
    theta = ur10_fit.x[ida.free] + np.random.default_rng(1).normal(size=ida.rank) * 1e-4
    _, J = along.residuals(theta)
    h = 1e-7
    fd = np.empty_like(J)
    for i in range(len(theta)):
        e = np.zeros_like(theta)
        e[i] = h
        fd[:, i] = (along.residuals(theta + e, jacobian=False)[0]
                    - along.residuals(theta - e, jacobian=False)[0]) / (2 * h)
    assert np.abs(J - fd).max() <= 1e-5 * np.abs(J).max()


def test_a_serial_arm_keeps_its_base_values(ur10_fit):
    """UR10's dependencies hold beyond first order: the minimum-norm representative fits no
    better, so the dropped parameters stay at nominal and the report is the base set's."""
    f = ur10_fit
    assert f.representation == "base" and f.representation_gain == 0.0
    assert np.all(f.x[~f.identifiability.free] == 0.0)
