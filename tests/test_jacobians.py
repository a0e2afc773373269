"""Every analytic Jacobian against central finite differences, at random parameters."""

import numpy as np
import pytest

from kincal_pin.errors import ModelError
from kincal_pin.problem import CANDIDATES, build_problem
from kincal_pin.simulate import simulate

CASES = [("ur10", "tool0"), ("panda", "panda_hand"), ("cmm3dof", "tip")]


def _fd(prob, x, eps=1e-7):
    J = np.zeros((prob.n_residuals, prob.n))
    for i in range(prob.n):
        xp, xm = x.copy(), x.copy()
        xp[i] += eps
        xm[i] -= eps
        J[:, i] = (prob.residuals(xp, False)[0] - prob.residuals(xm, False)[0]) / (2 * eps)
    return J


@pytest.mark.parametrize("robot_name,link", CASES)
@pytest.mark.parametrize("orientation", [True, False], ids=["pose", "position"])
# physical: the declared parameters of closed-loop robots (test_closed_loop_calibration)
@pytest.mark.parametrize("kind", [c for c in CANDIDATES if c != "physical"])
def test_residual_jacobian_matches_finite_differences(request, robot_name, link, orientation, kind):
    robot = request.getfixturevalue({"ur10": "ur10", "panda": "panda", "cmm3dof": "cmm"}[robot_name])
    sim = simulate(robot, 6, {1: link}, orientation=orientation, seed=1)
    if kind == "compliant" and robot_name == "cmm3dof":  # its URDF has no inertias
        with pytest.raises(ModelError, match="needs link inertias"):
            build_problem(robot, sim.measurements, kind)
        return
    prob = build_problem(robot, sim.measurements, kind)
    x = np.random.default_rng(7).normal(0, 2e-2, prob.n)  # away from zero: exp6 Jacobians matter
    _, J = prob.residuals(x)
    Jfd = _fd(prob, x)
    scale = max(1.0, np.abs(Jfd).max())
    assert np.abs(J - Jfd).max() / scale < 1e-6


def test_two_markers_on_different_links(ur10):
    sim = simulate(ur10, 6, {1: "tool0", 2: "forearm_link"}, seed=2)
    prob = build_problem(ur10, sim.measurements, "full")
    x = np.random.default_rng(3).normal(0, 1e-2, prob.n)
    _, J = prob.residuals(x)
    assert np.abs(J - _fd(prob, x)).max() / max(1, np.abs(J).max()) < 1e-6


def test_batched_log3_jlog3_match_pinocchio():
    import pinocchio as pin
    from kincal_pin.measurements.pose import jlog3_batch, log3_batch

    rng = np.random.default_rng(0)
    axes = rng.normal(size=(40, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([[0.0, 1e-9, 1e-5, 1e-3], rng.uniform(0, np.pi, 32), [np.pi - 1e-4, np.pi - 1e-2, 3.0, 1.0]])
    R = np.array([pin.exp3(a * w) for a, w in zip(angles, axes)])
    w = log3_batch(R)
    assert np.allclose(w, [pin.log3(r) for r in R], atol=1e-9)
    assert np.allclose(jlog3_batch(w), [pin.Jlog3(r) for r in R], atol=1e-7)


@pytest.mark.parametrize("robot_name,link", [("ur10", "tool0"), ("panda", "panda_hand")])
def test_link_poses_read_from_the_regressor_equal_pinocchios_placements(request, robot_name, link):
    """With the full model the Jacobian path reads each frame's pose out of its kinematic
    regressor (the root joint's block is Ad(oMf^-1 M0)) instead of copying oMf per pose: the
    residuals must be those of the plain path, which copies Pinocchio's oMf."""
    robot = request.getfixturevalue(robot_name)
    sim = simulate(robot, 80, {1: link}, seed=3)  # the regressor path is taken from 64 poses
    prob = build_problem(robot, sim.measurements, "full")
    x = np.random.default_rng(0).normal(0, 1e-3, prob.n)
    r_jac, _ = prob.residuals(x, jacobian=True)
    r_plain, _ = prob.residuals(x, jacobian=False)
    assert np.abs(r_jac - r_plain).max() < 1e-9


def test_keeping_freed_memory_is_once_per_process_and_can_be_refused():
    import subprocess
    import sys
    code = ("from kincal_pin.allocator import keep_freed_memory as k, _done; "
            "a = k(); b = k(); print(a, b, len(_done))")
    on = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    off = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**__import__("os").environ, "KINCAL_KEEP_MEMORY": "0"})
    assert on.stdout.split() == ["True", "True", "1"]  # glibc (this project's Linux targets)
    assert off.stdout.split() == ["False", "False", "1"]


def test_small_sets_take_pinocchios_log3_per_pose_with_the_batched_figures():
    import pinocchio as pin

    from kincal_pin.measurements.pose import SMALL, orientation_residual_and_jlog3
    rng = np.random.default_rng(4)
    n = SMALL + 10
    Rm = np.array([pin.exp3(rng.normal(size=3)) for _ in range(n)])
    Rs = np.array([pin.exp3(rng.normal(size=3)) for _ in range(n)])
    r_all, J_all = orientation_residual_and_jlog3(Rm, Rs)       # batched numpy
    r_few, J_few = orientation_residual_and_jlog3(Rm[:10], Rs[:10])  # Pinocchio per pose
    assert np.allclose(r_all[:10], r_few, atol=1e-12) and np.allclose(J_all[:10], J_few, atol=1e-10)
