"""The kinematics protocol (``kincal_pin.kinematics``): one interface for trees and closed-loop
robots, and no "has loops" branch anywhere else in the package."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import kincal_pin as kp
from kincal_pin.errors import InvalidArgument, KincalError, ModelError
from kincal_pin.kinematics import Kinematics
from kincal_pin.kinematics.closed_loop import ClosedLoopKinematics
from kincal_pin.kinematics.serial import SerialKinematics
from kincal_pin.measurements.dataset import Measurements
from kincal_pin.problem import build_problem


@pytest.fixture(scope="module")
def hybrid():
    return kp.load_robot("hybrid5dof")


def _problem(robot, link, params, n, seed):
    q = robot.kinematics.sample(n, np.random.default_rng(seed))
    meas = Measurements.placeholder(robot.reading_names, q, {1: link}, source="test")
    return build_problem(robot, meas, params, base=pin.SE3.Identity(),
                         markers={1: pin.SE3.Identity()})


def _x(prob, seed, scale=1e-3):
    x = np.zeros(prob.n)
    x[:prob.n_geometric] = np.random.default_rng(seed).normal(0, scale, prob.n_geometric)
    return x


def test_the_loader_builds_one_kinematics_per_robot(ur10, hybrid):
    assert isinstance(ur10.kinematics, SerialKinematics) and not ur10.kinematics.closed
    assert isinstance(hybrid.kinematics, ClosedLoopKinematics) and hybrid.kinematics.closed
    for robot in (ur10, hybrid):
        assert isinstance(robot.kinematics, Kinematics)
        assert robot.kinematics.robot is robot
        assert robot.reading_names == list(robot.kinematics.actuated)
    assert ur10.reading_names == ur10.joint_names
    assert hybrid.reading_names == list(hybrid.loops.actuated)
    assert np.array_equal(ur10.reference_configuration(), pin.neutral(ur10.model))
    with pytest.raises(KincalError, match="has no loops"):
        ur10.closed_loop()
    assert hybrid.kinematics.describe() == f", {len(hybrid.loops.loops)} loops"
    assert ur10.kinematics.describe() == "" and ur10.kinematics.closures() == []
    assert len(hybrid.kinematics.closures()) == len(hybrid.loops.loops)


def test_sampling_within_limits_and_closing(ur10, hybrid):
    rng = np.random.default_rng(0)
    q = ur10.kinematics.sample(50, rng)
    lo, hi = ur10.joint_limits()
    assert q.shape == (50, 6) and np.all((q > lo) & (q < hi))
    Q, ok = ur10.kinematics.close(q)
    assert ok.all() and np.allclose(Q, q)
    assert ur10.kinematics.singularity(Q, 0.05) is None
    refused = {}
    a = hybrid.kinematics.sample(8, rng, refused=refused)
    assert a.shape == (8, len(hybrid.reading_names)) and "unreachable" in refused
    Q, ok = hybrid.kinematics.close(a)
    assert ok.all()
    cl = hybrid.closed_loop()
    assert max(max(cl.loop_residuals(q).values()) for q in Q) < 1e-9
    assert np.allclose(Q[:, cl.actuated_q], a)
    s = hybrid.kinematics.singularity(Q, 0.05)
    assert s["closest"] > 0.05 and s["threshold"] == 0.05


def test_serial_link_poses_and_jacobian_agree_with_pinocchio_and_finite_differences(ur10):
    prob = _problem(ur10, "tool0", "full", 6, 1)
    x = _x(prob, 2)
    R, p, J = ur10.kinematics.link_poses(prob, x, jacobian=True)
    f = prob.frame_ids[1]
    model, dv = prob.model_at(x)
    data = model.createData()
    for i, q in enumerate(prob.qs):
        pin.framesForwardKinematics(model, data, pin.integrate(model, q, dv))
        assert np.allclose(data.oMf[f].rotation, R[f][i], atol=1e-12)
        assert np.allclose(data.oMf[f].translation, p[f][i], atol=1e-12)
    _check_jacobian(ur10.kinematics, prob, x, f, R, p, J, h=1e-7, tol=1e-6)


def test_closed_loop_link_poses_and_jacobian_agree_with_pinocchio_and_finite_differences(hybrid):
    # (the declared physical parameters' Jacobian is the linearization at nominal: exact at
    # x = 0, first-order in x beyond: 7e-6 relative at 1e-5, 7e-5 at 1e-4)
    for params, scale in (("physical", 0.0), ("full", 1e-4)):
        prob = _problem(hybrid, "tool", params, 4, 3)
        x = _x(prob, 4, scale)
        R, p, J = hybrid.kinematics.link_poses(prob, x, jacobian=True)
        f = prob.frame_ids[1]
        Q = hybrid.kinematics.closed_configurations(prob, x)
        model, _ = prob.model_at(x)
        data = model.createData()
        for i, q in enumerate(Q):
            pin.framesForwardKinematics(model, data, q)
            assert np.allclose(data.oMf[f].rotation, R[f][i], atol=1e-12)
            assert np.allclose(data.oMf[f].translation, p[f][i], atol=1e-12)
        _check_jacobian(hybrid.kinematics, prob, x, f, R, p, J, h=1e-6, tol=1e-6)


def _check_jacobian(kin, prob, x, f, R, p, J, h, tol):
    """Column by column, central differences of the link pose (a LOCAL twist)."""
    assert J[f].shape == (len(prob.qs), 6, prob.n_geometric)
    worst = 0.0
    for c in range(prob.n_geometric):
        twists = []
        for s in (h, -h):
            xs = x.copy()
            xs[c] += s
            Rs, ps, _ = kin.link_poses(prob, xs)
            twists.append(np.array([pin.log6(pin.SE3(R[f][i], p[f][i]).inverse()
                                             * pin.SE3(Rs[f][i], ps[f][i])).vector
                                    for i in range(len(prob.qs))]))
        fd = (twists[0] - twists[1]) / (2 * h)
        scale = max(1.0, np.abs(J[f][:, :, c]).max())
        worst = max(worst, np.abs(fd - J[f][:, :, c]).max() / scale)
    assert worst < tol


def test_the_problem_asks_the_kinematics(ur10, hybrid):
    for robot, link, params in ((ur10, "tool0", "full"), (hybrid, "tool", "physical")):
        prob = _problem(robot, link, params, 3, 5)
        x = _x(prob, 6, 1e-4)
        a, b = prob.link_poses(x, jacobian=True), robot.kinematics.link_poses(prob, x,
                                                                             jacobian=True)
        for d1, d2 in zip(a, b, strict=True):
            assert all(np.allclose(d1[k], d2[k]) for k in d1)


def test_models_and_refusals_go_through_the_kinematics(ur10, hybrid):
    from kincal_pin.parameters import models
    meas = Measurements.placeholder(ur10.reading_names, np.zeros((2, 6)), {1: "tool0"},
                                    source="test")
    with pytest.raises(ModelError, match="no loops"):
        models.get("physical").blocks(ur10, meas)
    assert not models.get("physical").offered_for(ur10)
    assert models.get("physical").offered_for(hybrid) == hybrid.kinematics.declares_parameters
    from kincal_pin.simulate import simulate_contact
    with pytest.raises(InvalidArgument, match="serial robots"):
        simulate_contact(hybrid, "plane", 3)
    assert ur10.kinematics.ik_link() is None


# ------------------------------------------------------------------ no "has loops" branch
#: the places that may ask: the loader decides which kinematics to build (a sidecar's loops
#: only for a description without its own); the one-marker fast path is for trees
ALLOWED = {("robot.py", "load_robot"), ("fast_path.py", "for_problem")}


def _branches_on_loops(tree: ast.AST, rel: str) -> list[str]:
    """Conditions (if, while, conditional expressions, comprehension filters, and / or /
    not operands, asserts) that read ``.loops`` or ``kinematics.closed``."""
    found = []

    def asks(node) -> bool:
        for n in ast.walk(node):
            if isinstance(n, ast.Attribute) and n.attr == "loops":
                return True
            if (isinstance(n, ast.Attribute) and n.attr == "closed"
                    and isinstance(n.value, ast.Attribute) and n.value.attr == "kinematics"):
                return True
        return False

    def visit(node, func):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            func = node.name
        tests = []
        if isinstance(node, (ast.If, ast.While, ast.IfExp, ast.Assert)):
            tests.append(node.test)
        elif isinstance(node, ast.comprehension):
            tests.extend(node.ifs)
        elif isinstance(node, ast.BoolOp):
            tests.extend(node.values)
        elif isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Not):
            tests.append(node.operand)
        if any(asks(t) for t in tests) and (rel, func) not in ALLOWED:
            found.append(f"{rel}:{node.lineno} (in {func})")
        for child in ast.iter_child_nodes(node):
            visit(child, func)

    visit(tree, None)
    return found


def test_no_branch_on_loops_outside_the_kinematics_and_loop_packages():
    root = Path(kp.__file__).parent
    found = []
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root).as_posix()
        if rel.split("/")[0] in ("loops", "kinematics"):
            continue
        found += _branches_on_loops(ast.parse(path.read_text()), rel)
    assert not found, "branches on loops outside kinematics/ and loops/: " + ", ".join(found)


@pytest.mark.parametrize("code", [
    "def f(robot):\n    if robot.loops:\n        pass\n",
    "def f(robot):\n    return 1 if robot.loops else 2\n",
    "def f(robot):\n    return robot.loops and robot.loops.parameters\n",
    "def f(robot):\n    if not robot.kinematics.closed:\n        pass\n",
])
def test_the_scan_finds_a_branch_on_loops(code):
    assert _branches_on_loops(ast.parse(code), "x.py")
    assert not _branches_on_loops(ast.parse("def f(robot):\n    return robot.loops.actuated\n"),
                                  "x.py")
