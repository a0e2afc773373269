"""Every analytic Jacobian against central finite differences, at random parameters."""

import numpy as np
import pytest

import kincal_pin as kp
from kincal_pin.errors import ModelError
from kincal_pin.problem import CANDIDATES, build_problem
from kincal_pin.simulate import simulate

from oracle import finite_difference_jacobian

CASES = [("ur10", "tool0"), ("panda", "panda_hand"), ("cmm3dof", "tip")]


_fd = finite_difference_jacobian


@pytest.mark.parametrize("robot_name,link", CASES)
@pytest.mark.parametrize("orientation", [True, False], ids=["pose", "position"])
# physical: the declared parameters of closed-loop robots (test_closed_loop_calibration)
@pytest.mark.parametrize("kind", [c for c in CANDIDATES if c != "physical"])
def test_residual_jacobian_matches_finite_differences(request, robot_name, link, orientation, kind):
    robot = request.getfixturevalue({"ur10": "ur10", "panda": "panda",
                                     "cmm3dof": "cmm"}[robot_name])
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

    from kincal_pin.lie import log3_batch, log3_jlog3_batch

    rng = np.random.default_rng(0)
    axes = rng.normal(size=(40, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([[0.0, 1e-9, 1e-5, 1e-3], rng.uniform(0, np.pi, 32),
                             [np.pi - 1e-4, np.pi - 1e-2, 3.0, 1.0]])
    R = np.array([pin.exp3(a * w) for a, w in zip(angles, axes, strict=True)])
    w = log3_batch(R)
    assert np.allclose(w, [pin.log3(r) for r in R], atol=1e-9)
    assert np.allclose(log3_jlog3_batch(R)[1], [pin.Jlog3(r) for r in R], atol=1e-7)


def test_one_pass_log3_jlog3_matches_pinocchio_at_every_angle():
    """log3_jlog3_batch (the Jacobian path's: both from one set of intermediates) against
    Pinocchio's log3 / Jlog3, at the identity, around the small-angle switch (1e-4 rad), and
    near and at a half turn (handed to Pinocchio)."""
    import pinocchio as pin

    from kincal_pin.lie import log3_jlog3_batch

    rng = np.random.default_rng(1)
    angles = np.concatenate([[0.0, 1e-12, 1e-9, 1e-6, 0.99e-4, 1e-4, 1.01e-4, 1e-3],
                             rng.uniform(0, np.pi, 40),
                             [np.pi - 2e-3, np.pi - 1e-3, np.pi - 1e-6, np.pi]])
    axes = rng.normal(size=(len(angles), 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    R = np.array([pin.exp3(a * w) for a, w in zip(angles, axes, strict=True)])
    w, J = log3_jlog3_batch(R)
    # (at a half turn the axis' sign is arbitrary: compare the rotations there)
    assert np.allclose([pin.exp3(v) for v in w], R, atol=1e-9)
    ok = angles < np.pi - 1e-6
    assert np.abs(w[ok] - np.array([pin.log3(r) for r in R[ok]])).max() < 1e-10
    assert np.abs(J[ok] - np.array([pin.Jlog3(r) for r in R[ok]])).max() < 1e-8


def test_evaluations_reperturb_the_work_model_from_the_nominal_one():
    """Every evaluation perturbs one model kept by the problem in place: x1, x2, then x1
    again must give x1's residuals exactly, for each error model, and the nominal robot
    model is never changed."""
    from kincal_pin.problem import Sigmas
    ur10 = kp.load_robot("ur10")
    before = [ur10.model.jointPlacements[j].homogeneous.copy() for j in range(ur10.model.njoints)]
    sim = simulate(ur10, 30, {1: "tool0"}, seed=5)
    for kind in ("full", "dh", "mdh", "offsets", "compliant"):
        prob = build_problem(ur10, sim.measurements, kind, Sigmas(1e-4, 1e-3, estimated=False),
                             base=sim.base, markers=sim.markers)
        rng = np.random.default_rng(0)
        x1, x2 = rng.normal(0, 1e-3, (2, prob.n))
        r1, J1 = prob.residuals(x1)
        prob.residuals(x2)
        r1b, J1b = prob.residuals(x1)
        assert np.array_equal(r1, r1b) and np.array_equal(J1, J1b), kind
        # and equal to a fresh problem's first evaluation (a fresh copy of the model)
        fresh = build_problem(ur10, sim.measurements, kind, Sigmas(1e-4, 1e-3, estimated=False),
                              base=sim.base, markers=sim.markers)
        assert np.array_equal(fresh.residuals(x1)[0], r1), kind
    after = [ur10.model.jointPlacements[j].homogeneous for j in range(ur10.model.njoints)]
    assert all(np.array_equal(a, b) for a, b in zip(before, after, strict=True))


def test_errors_read_from_the_last_residuals_equal_a_fresh_prediction():
    """errors() at the x of the last evaluation is read from its residuals (weights
    undone): the same as predicting again, with two markers, position-only and pose."""
    from kincal_pin.problem import Sigmas
    ur10 = kp.load_robot("ur10")
    sim = simulate(ur10, 25, {1: "tool0", 2: "wrist_2_link"}, seed=2)
    sim2 = simulate(ur10, 25, {1: "tool0"}, orientation=False, seed=3)
    for meas, base, mk in ((sim.measurements, sim.base, sim.markers),
                           (sim2.measurements, sim2.base, sim2.markers)):
        prob = build_problem(ur10, meas, "full", Sigmas(2e-4, 3e-3, estimated=False),
                             base=base, markers=mk)
        x = np.random.default_rng(1).normal(0, 1e-3, prob.n)
        prob.residuals(x, jacobian=False)
        read = prob.errors(x)
        assert prob._last_residuals is not None
        prob._errors = prob._last_residuals = None
        again = prob.errors(x)  # by predict()
        for k in read:
            for a, b in zip(read[k], again[k], strict=True):
                assert (a is None) == (b is None)
                if a is not None:
                    assert np.abs(a - b).max() < 1e-15


@pytest.mark.parametrize("robot_name,link", [("ur10", "tool0"), ("panda", "panda_hand")])
def test_link_poses_read_from_the_regressor_equal_pinocchios_placements(request, robot_name, link):
    """With the full model the Jacobian path reads each frame's pose out of its kinematic
    regressor (the root joint's block is Ad(oMf^-1 M0)) instead of copying oMf per pose: the
    residuals must be those of the plain path, which copies Pinocchio's oMf."""
    robot = request.getfixturevalue(robot_name)
    sim = simulate(robot, 80, {1: link}, seed=3)  # (with the Jacobian: poses from the regressor)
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


@pytest.mark.parametrize("robot_name,link", CASES)
@pytest.mark.parametrize("sensor", ["pose", "position", "orientation"])
@pytest.mark.parametrize("kind", ["full", "shrunk"])
def test_marker_frames_equal_the_link_poses_way_and_plain_pinocchio(request, robot_name, link,
                                                                    sensor, kind):
    """The pose rows with the marker as a Pinocchio frame (fast_path.MarkerFrames: the full
    model) equal those from the link poses (the way of every other model), kinematic ones
    too, and the residuals are the measured poses minus plain Pinocchio's frame placements
    of the perturbed model composed by hand with the base and marker placements."""
    import pinocchio as pin

    from kincal_pin.fast_path import MarkerFrames, PoseRows

    robot = request.getfixturevalue({"ur10": "ur10", "panda": "panda",
                                     "cmm3dof": "cmm"}[robot_name])
    sim = simulate(robot, 7, {1: link}, orientation=sensor != "position",
                   position=sensor != "orientation", seed=4)
    prob = build_problem(robot, sim.measurements, kind)
    x = np.random.default_rng(8).normal(0, 2e-2, prob.n)
    r, J = prob.residuals(x)
    assert isinstance(prob._rows.frames, MarkerFrames)
    rk, Jk = prob.residuals(x, kinematic=True)
    prob._rows = PoseRows(prob, marker_frames=False)  # from the link poses
    r0, J0 = prob.residuals(x)
    _, Jk0 = prob.residuals(x, kinematic=True)
    scale = np.abs(J0).max()
    assert np.abs(r - r0).max() < 1e-9 and np.array_equal(rk, r)
    assert np.abs(J - J0).max() / scale < 1e-12 and np.abs(Jk - Jk0).max() / scale < 1e-12
    # plain Pinocchio on the perturbed model
    model, _ = prob.model_at(x)
    data = model.createData()
    _, xb, xm = prob.split(x)
    B, Mk = prob.base.placement(xb), prob.markers[1].placement(xm[1])
    m, fid = sim.measurements.markers[0], robot.frame_id(link)
    sp, so = prob.sigmas.position, prob.sigmas.orientation
    rows = []
    for i, q in enumerate(prob.qs):
        pin.framesForwardKinematics(model, data, q)
        T = B * data.oMf[fid] * Mk
        pos = (T.translation - m.position[i]) / sp if m.has_position else None
        ori = pin.log3(m.rotation[i].T @ T.rotation) / so if m.has_orientation else None
        rows.append((pos, ori))
    want = np.concatenate([np.concatenate([row[j] for row in rows]) for j in (0, 1)
                           if rows[0][j] is not None])
    assert np.abs(r[:len(want)] - want).max() < 1e-9


def _both_ways(prob, x):
    """The Jacobian at x through the marker frames, checked equal (rows and residuals) to
    the link poses' way."""
    from kincal_pin.fast_path import MarkerFrames, PoseRows
    r, J = prob.residuals(x)
    assert isinstance(prob._rows.frames, MarkerFrames)
    prob._rows = PoseRows(prob, marker_frames=False)
    r0, J0 = prob.residuals(x)
    assert np.abs(r - r0).max() < 1e-9 and np.abs(J - J0).max() / np.abs(J0).max() < 1e-12
    return J


@pytest.mark.parametrize("links", [("tool0", "forearm_link"),
                                   ("tool0", "wrist_1_link", "wrist_2_link")],
                         ids=["two links", "three markers"])
def test_marker_frames_of_several_markers_equal_the_link_poses_way_and_differences(ur10, links):
    """Several markers (a pose marker and position markers) through the marker frames: the
    rows of the link poses' way, and finite differences."""
    sim = simulate(ur10, 50, {k + 1: f for k, f in enumerate(links)}, seed=6)
    meas = sim.measurements
    for m in meas.markers[1:]:  # position markers after the first
        m.rotation = None
    prob = build_problem(ur10, meas, "full")
    x = np.random.default_rng(2).normal(0, 2e-2, prob.n)
    J = _both_ways(prob, x)
    assert np.abs(J - _fd(prob, x)).max() / np.abs(J).max() < 1e-6


def test_marker_frames_are_taken_by_the_full_model_only(ur10):
    """The full model (one marker or several, each on a link of its own) takes the marker
    frames with the Jacobian; DH, compliant and offset geometry, markers sharing a link, and
    every evaluation without a Jacobian, the link poses' way."""
    two = simulate(ur10, 5, {1: "tool0", 2: "forearm_link"}, seed=2).measurements
    one = simulate(ur10, 5, {1: "tool0"}, seed=2).measurements
    same = simulate(ur10, 5, {1: "tool0", 2: "tool0"}, seed=2).measurements  # one link
    for meas, kind, taken in ((two, "full", True), (one, "shrunk", True), (one, "dh", False),
                              (one, "compliant", False), (one, "offsets", False),
                              (same, "full", False)):
        prob = build_problem(ur10, meas, kind)
        prob.residuals(np.zeros(prob.n))
        assert (prob._rows.frames is not None) is taken, kind
    # without a Jacobian the link poses' way, and no marker frames made
    prob = build_problem(ur10, one, "full")
    prob.residuals(np.zeros(prob.n), jacobian=False)
    assert prob._rows._frames is None and prob._rows._use_frames


@pytest.mark.parametrize("kind", ["plane", "point", "distance", "beside a camera"])
def test_tool_kinds_through_marker_frames_equal_the_link_poses_way(ur10, kind):
    """Tool-point markers (no sensor frame columns) through the marker frames: the rows of
    the link poses' way, alone and beside a pose marker."""
    from kincal_pin.measurements.dataset import Measurements
    from kincal_pin.simulate import simulate_contact

    if kind == "beside a camera":
        pl = simulate_contact(ur10, "plane", 60, "wrist_2_link", marker=2, seed=4)
        cam = simulate(ur10, 60, {1: "tool0"}, q=pl.measurements.q, seed=4).measurements
        meas = Measurements(cam.joint_names, pl.measurements.q,
                            [cam.markers[0], pl.measurements.markers[0]])
    else:
        meas = simulate_contact(ur10, kind, 60, "tool0", n_targets=2, seed=1).measurements
    prob = build_problem(ur10, meas, "full")
    _both_ways(prob, np.random.default_rng(5).normal(0, 2e-2, prob.n))


def test_lie_helpers_match_pinocchio():
    """The leaf module's batched helpers against Pinocchio's own, pose by pose."""
    import pinocchio as pin

    from kincal_pin import lie
    rng = np.random.default_rng(3)
    T = [pin.SE3.Random() for _ in range(50)]
    R = np.array([t.rotation for t in T])
    p = np.array([t.translation for t in T])
    assert np.allclose(lie.skew(p), [pin.skew(v) for v in p], atol=0)
    assert np.allclose(lie.ad_inv(R, p), [t.inverse().action for t in T], atol=1e-14)
    C = rng.normal(size=(3, 4))
    assert np.allclose(lie.rmul(R, C), R @ C) and np.allclose(lie.lmul(C.T, R), C.T @ R)
    # a frame's pose from its regressor's root block Ad(oMf^-1 M0)
    M0 = pin.SE3.Random()
    block = np.array([(t.inverse() * M0).action for t in T])
    Rf, pf = lie.pose_from_regressor(block, M0)
    assert np.abs(Rf - R).max() < 1e-13 and np.abs(pf - p).max() < 1e-13
    assert (lie.SKEW_BASIS @ np.array([1.0, 2, 3])).reshape(3, 3).shape == (3, 3)
    assert np.array_equal(lie.SKEW_BASIS[3:6], pin.skew(np.array([0.0, 1, 0])))


def test_lie_is_a_leaf_and_the_pose_rows_do_not_import_the_problem():
    """``lie`` imports nothing of kincal_pin; ``fast_path`` (the pose rows) never imports
    ``problem`` (the problem imports it: no circle)."""
    import ast
    import importlib
    from pathlib import Path

    def imports(module):
        tree = ast.parse(Path(importlib.import_module(module).__file__).read_text())
        out = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                out.add(("." * node.level) + (node.module or ""))
            elif isinstance(node, ast.Import):
                out.update(a.name for a in node.names)
        return out

    assert not {m for m in imports("kincal_pin.lie") if m.startswith(".") or "kincal" in m}
    assert not {m for m in imports("kincal_pin.fast_path") if "problem" in m}


def test_joint_placement_finish_writes_into_a_view_and_refuses_one_it_cannot(ur10):
    from kincal_pin.parameters import JointPlacementErrors
    b = JointPlacementErrors(ur10.model, [1, 2, 3, 4, 5, 6])
    x = np.random.default_rng(0).normal(0, 1e-2, len(b))
    b.prepare(ur10.model, x)
    raw = np.random.default_rng(1).normal(size=(4, 6, 36))
    want = b.finish(raw)
    big = np.zeros((4, 6, 40))
    assert b.finish(raw, out=big[:, :, :36]) is not None and np.array_equal(big[:, :, :36], want)
    assert not big[:, :, 36:].any()
    with pytest.raises(ValueError, match="merge"):
        b.finish(raw, out=np.zeros((6, 4, 36)).transpose(1, 0, 2))
