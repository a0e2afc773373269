"""The robots of robots/: every one loads and closes its loops; the seed robots' closed-form
inverse kinematics agree with the numeric loop model; the docking workspace is reachable."""

import numpy as np
import pinocchio as pin
import pytest

import kincal_pin as kp
from kincal_pin.errors import LoopNotClosed
from kincal_pin.loops.pus import PUSGeometry
from kincal_pin.loops.rus import RUSWrist
from kincal_pin.registry import REGISTRY


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_every_registry_robot_loads_and_closes(name):
    robot = kp.load_robot(name)
    for link in REGISTRY[name].markers:
        robot.frame_id(link)
    if robot.loops:
        cl = robot.closed_loop()  # closes at the reference and checks mobility
        assert max(cl.loop_residuals(cl.q).values()) < 1e-12
        assert len(cl.passive_v) == cl.n_rows  # exactly constrained
        assert cl.closeness_to_singularity(cl.q) > 1e-3


def test_example_robot_data_serial_robots_still_by_name():
    for name in ("ur10", "panda"):
        assert not kp.load_robot(name).loops


@pytest.fixture(scope="module")
def hybrid():
    robot = kp.load_robot("hybrid5dof")
    return robot, robot.closed_loop()


def _qidx(cl, name):
    m = cl.model
    return m.joints[m.getJointId(name)].idx_q


def test_hybrid_ideal_transmissions(hybrid):
    robot, cl = hybrid
    q = cl.solve(np.array([0.3, 0.2, 0.5, 0.4, 0.1]))
    # parallelograms carry absolute angles: theta3 = motor3 - theta2,
    # crank = theta2 + theta3 - motor
    assert abs(q[_qidx(cl, "theta3")] - 0.3) < 1e-12
    assert abs(q[_qidx(cl, "wrist_a_crank")] - 0.1) < 1e-12
    assert abs(q[_qidx(cl, "wrist_b_crank")] - 0.4) < 1e-12


def test_rus_closed_form_matches_loop_model(hybrid):
    robot, cl = hybrid
    wrist = RUSWrist.from_closed_loop(cl)
    assert np.allclose([wrist.r, wrist.s, wrist.u], [0.0425, 0.040, 0.049], atol=1e-12)
    rng = np.random.default_rng(0)
    worst_fk, worst_ik = 0.0, 0.0
    for _ in range(25):
        qa = np.concatenate([rng.uniform(-0.5, 0.5, 3), rng.uniform(-0.6, 0.6, 2)])
        q = cl.solve(qa)
        g, b = q[_qidx(cl, "wrist_gamma")], q[_qidx(cl, "wrist_beta")]
        q1, q2 = wrist.inverse(g, b)
        worst_fk = max(worst_fk, abs(q1 - q[_qidx(cl, "wrist_a_crank")]),
                       abs(q2 - q[_qidx(cl, "wrist_b_crank")]))
        # numeric IK on the loop model: platform angles fixed, motors and the rest free
        fixed = cl.joint_v(["wrist_gamma", "wrist_beta", "theta1", "theta2", "motor3"])
        free = np.setdiff1d(np.arange(cl.model.nv), fixed)
        guess = q.copy()
        guess[cl.actuated_q[3:]] += rng.normal(0, 0.05, 2)  # start away from the answer
        qi = cl.close(guess, free)
        worst_ik = max(worst_ik, np.abs(qi[cl.actuated_q] - qa).max())
    assert worst_fk < 1e-9 and worst_ik < 1e-9


def test_rus_branches_and_linear_case():
    w = RUSWrist()
    q1, q2 = w.inverse(0.0, 0.0)
    assert abs(q1) < 1e-15 and abs(q2) < 1e-15  # nominal assembly branch
    other = w.inverse(0.0, 0.0, branch="other")
    assert np.allclose(other, 2 * np.arctan(w.u / w.s))  # the second assembly
    assert np.allclose(w.inverse(0.0, 0.0, branch=(1.5, 1.5)), other)  # closest to given angles
    # eq. 34: K11 + K13 = 0 makes eq. 32 linear; the root is (K13 - K11) / (2 K12) and
    # satisfies eq. 27
    K1, K2, K3 = -1.0, -0.3, 1.0
    q = w._solve(np.array(K1), np.array(K2), np.array(K3))
    assert abs(np.tan(q / 2) - (K3 - K1) / (2 * K2)) < 1e-12
    assert abs(K1 * np.cos(q) + K2 * np.sin(q) - K3) < 1e-12
    with pytest.raises(LoopNotClosed):
        w.inverse(1.4, 1.4)


@pytest.fixture(scope="module")
def docking():
    robot = kp.load_robot("docking_pus")
    cl = robot.closed_loop()
    return robot, cl, PUSGeometry.from_closed_loop(cl)


def _platform(cl, q):
    d = cl.model.createData()
    pin.framesForwardKinematics(cl.model, d, q)
    return d.oMf[cl.model.getFrameId("platform", pin.FrameType.BODY)]


def test_pus_geometry_is_seed004(docking):
    _, cl, G = docking
    assert np.allclose(G.L, 1.2) and np.allclose(np.linalg.norm(G.m, axis=1), 0.45)
    ang = np.round(np.degrees(np.arctan2(G.m[:, 2], G.m[:, 1]))) % 360
    assert np.allclose(np.sort(ang), [0, 90, 120, 210, 240, 330])
    assert np.allclose(np.abs(G.k[:3, 0]), 0) and np.allclose(G.k[3:],
                                                              [1, 0, 0])  # 3 horizontal, 3 vertical


def test_pus_closed_form_matches_loop_model(docking):
    robot, cl, G = docking
    rng = np.random.default_rng(1)
    free_ik = np.setdiff1d(np.arange(cl.model.nv), cl.joint_v(["platform_joint"]))
    worst = 0.0
    for _ in range(25):
        qa = rng.uniform(-0.15, 0.15, 6)
        q = cl.solve(qa)
        M = _platform(cl, q)
        worst = max(worst, np.abs(G.inverse(M.translation, M.rotation)[0] - qa).max())
        # numeric IK on the loop model: platform pose fixed, rails and U joints free
        guess = q.copy()
        guess[cl.actuated_q] += rng.normal(0, 0.01, 6)
        qi = cl.close(guess, free_ik)
        worst = max(worst, np.abs(qi[cl.actuated_q] - qa).max())
    assert worst < 1e-9


TABLE_IV = [[10, 0, 130, 13, -14, 14], [10, 130, 0, -13, 14, -14], [10, -91, -91, 13, -14, 14],
            [-80, 0, 230, 6, -5, 5], [-80, 230, 0, -6, 5, -5], [-80, -162, -162, 6, -5, 5],
            [-80, 0, 130, 13, -14, 14], [-80, 130, 0, -13, 14, -14], [-80, -91, -91, 13, -14, 14],
            [-80, 0, 0, 30, 0, 0], [-160, 0, 90, 13, -6, 6], [-160, 90, 0, -13, 6, -6],
            [-160, 64, 64, 13, -6, 6]]


def test_table_iv_command_poses_reachable(docking):
    robot, cl, G = docking
    for row in TABLE_IV:
        p = np.array(row[:3]) * 1e-3
        R = pin.rpy.rpyToMatrix(*np.deg2rad(row[3:]))
        qa = G.inverse(p, R)[0]
        q = cl.solve(qa, q_guess=robot.reference_configuration())
        M = _platform(cl, q)
        assert np.abs(M.translation - p).max() < 1e-9 and np.abs(M.rotation - R).max() < 1e-9
        assert cl.closeness_to_singularity(q) > 0.05


def test_workspace_cylinder_singularity_free(docking):
    """Cylinder of diameter 500 mm (y-z) and height 400 mm (x, centred): no singularity."""
    robot, cl, G = docking
    ref = cl.closeness_to_singularity(robot.reference_configuration())
    lowest = np.inf
    for x in (-0.2, 0.0, 0.2):
        for rho in (0.0, 0.125, 0.25):
            for th in np.linspace(0, 2 * np.pi, 8, endpoint=False):
                p = np.array([x, rho * np.cos(th), rho * np.sin(th)])
                q = cl.solve(G.inverse(p, np.eye(3))[0], q_guess=robot.reference_configuration())
                lowest = min(lowest, cl.closeness_to_singularity(q))
    assert lowest > 0.2 * ref


def test_docking_frame_jacobian_against_finite_differences(docking):
    robot, cl, G = docking
    fid = cl.model.getFrameId("platform", pin.FrameType.BODY)
    qa = np.array([0.03, -0.02, 0.05, 0.01, -0.04, 0.02])
    q = cl.solve(qa)
    J = cl.frame_jacobian(fid, q)
    M0 = _platform(cl, q)
    eps = 1e-7
    for i in range(6):
        dq = qa.copy()
        dq[i] += eps
        Jfd = pin.log6(M0.inverse() * _platform(cl, cl.solve(dq, q_guess=q))).vector / eps
        assert np.abs(J[:, i] - Jfd).max() < 1e-5
    cl.solve(qa)


def test_unreachable_pose_raises(docking):
    robot, cl, G = docking
    with pytest.raises(LoopNotClosed):
        G.inverse(np.array([0.0, 1.5, 0.0]), np.eye(3))
    with pytest.raises(LoopNotClosed) as e:
        cl.solve(np.array([2.5, 2.5, 2.5, 0.0, 0.0, 0.0]), q_guess=robot.reference_configuration())
    assert e.value.loops and e.value.residual > 0


def test_hybrid_link_length_error_changes_transmitted_angle():
    """A 0.155 mm coupler error (seed 002 Table 2, l_t) in stage 3 of wrist drive a: the
    wrist crank turns as the exact four-bar says, not as the ideal parallelogram."""
    from kincal_pin.loops.fourbar import output_angle
    dl = 0.155e-3
    robot = kp.load_robot("hybrid5dof", dl_a3=repr(dl))
    cl = robot.closed_loop()
    q = cl.solve(np.array([0.3, 0.2, 0.5, 0.4, 0.1]))
    idler2 = q[_qidx(cl, "wrist_a_idler2")]
    # stage 3: input crank on idler 2 at 90 deg + idler2, output crank at 90 deg - q1
    psi = output_angle(np.pi / 2 + idler2, 0.024, 0.074, 0.024 + dl, 0.074)
    assert abs(q[_qidx(cl, "wrist_a_crank")] - (np.pi / 2 - psi)) < 1e-10
    assert abs(q[_qidx(cl, "wrist_a_crank")] + idler2) > 1e-3  # a real transmission error
    assert abs(q[_qidx(cl, "wrist_b_crank")] - 0.4) < 1e-12  # drive b stays ideal


def test_serial_only_models_refused_on_loop_robots_and_physical_on_trees(hybrid):
    robot, cl = hybrid
    act = list(robot.loops.actuated)
    meas = kp.from_arrays(act, np.zeros((5, len(act))),
                          {1: {"frame": "tool", "position": np.zeros((5, 3))}})
    for kind in ("dh", "mdh"):
        with pytest.raises(kp.ModelError, match=f"the '{kind}' model is for serial chains"):
            kp.build_problem(robot, meas, kind)
    # offsets of a loop robot: its actuated joints' zeros
    prob = kp.build_problem(robot, meas, "offsets")
    assert prob.names[:prob.n_geometric] == [f"{a}.offset" for a in act]
    ur = kp.load_robot("ur10")
    m2 = kp.from_arrays(ur.joint_names, np.zeros((5, 6)),
                        {1: {"frame": "tool0", "position": np.zeros((5, 3))}})
    with pytest.raises(kp.ModelError, match="declared <kincal:parameter> elements"):
        kp.build_problem(ur, m2, "physical")


def test_assembly_branch_kept_over_1000_random_configurations(hybrid):
    """1000 random configurations within the joints' limits, solved in sequence with the warm
    start (big jumps between them) and from the reference: every one on the reference
    branch. Oracle: the ideal parallelograms transmit exactly (Freudenstein's parallelogram
    branch: theta3 = motor3 - theta2, crank = theta2 + theta3 - motor), and the RUS closed
    form on its nominal branch gives back the cranks from the platform angles."""
    from kincal_pin.errors import LoopNotClosed
    robot, cl = hybrid
    wrist = RUSWrist.from_closed_loop(cl)
    rng = np.random.default_rng(42)
    n = 1000
    t1, t2 = rng.uniform(-2.9, 2.9, n), rng.uniform(-1.55, 1.55, n)
    t3, qa, qb = rng.uniform(-1.35, 1.35, n), rng.uniform(-0.7, 0.7, n), rng.uniform(-0.7, 0.7, n)
    act = np.stack([t1, t2, t3 + t2, t2 + t3 - qa, t2 + t3 - qb], 1)
    wrap = lambda x: (x + np.pi) % (2 * np.pi) - np.pi  # noqa: E731
    wrong = failed = 0
    for mode in ("warm", "reference"):
        for i in range(n):
            if mode == "reference":
                cl.q = cl.q_reference.copy()
            try:
                q = cl.solve(act[i])
            except LoopNotClosed:
                failed += 1
                continue
            got = np.array([q[_qidx(cl, j)] for j in ("theta3", "wrist_a_crank", "wrist_b_crank")])
            q1, q2 = wrist.inverse(q[_qidx(cl, "wrist_gamma")], q[_qidx(cl, "wrist_beta")])
            err = max(np.abs(wrap(got - [t3[i], qa[i], qb[i]])).max(),
                      abs(wrap(q1 - qa[i])), abs(wrap(q2 - qb[i])))
            wrong += err > 1e-8
    assert wrong == 0 and failed == 0, (wrong, failed)
