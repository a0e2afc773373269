"""Joint-space identification (seed 002 eq. 39): the measured joints imposed, the loops
predict the other actuated readings. The oracle of the inverse kinematics is seed 002's closed
form (``loops.rus``); the truth of the recovery a perturbed xacro (coupler lengths, wrist
radius and height) and zero offsets on the readings, loaded as a robot of its own."""

import numpy as np
import pinocchio as pin
import pytest

import kincal_pin as kp
from kincal_pin.errors import InvalidArgument
from kincal_pin.loops.joint_space import JointSpaceProblem
from kincal_pin.loops.rus import RUSWrist
from kincal_pin.simulate import sample_closed_configurations
from kincal_pin.solvers.lm import solve

PLATFORM = ("wrist_beta", "wrist_gamma")
MOTORS = ["wrist_a_motor", "wrist_b_motor"]
ZERO = np.deg2rad([0.0, 0.0, 0.0, 0.1, -0.15])  # true zero offsets of the five readings


@pytest.fixture(scope="module")
def nominal():
    return kp.load_robot("hybrid5dof")


def _closed(robot, q):
    cl = robot.closed_loop()
    out = []
    for qi in q:
        cl.q = cl.q_reference.copy()
        out.append(cl.solve(qi))
    return cl.model, np.array(out)


def _joints(model, Q, names):
    return {n: Q[:, model.joints[model.getJointId(n)].idx_q] for n in names}


def test_imposed_platform_joints_give_the_closed_form_crank_angles(nominal):
    q = sample_closed_configurations(nominal, 12, np.random.default_rng(3))
    model, Q = _closed(nominal, q)
    meas = _joints(model, Q, PLATFORM)
    p = JointSpaceProblem(nominal, q, meas, MOTORS, np.deg2rad(0.01))
    r, _ = p.residuals(np.zeros(p.n), jacobian=False)
    assert np.abs(r).max() < 1e-6  # nominal data, nominal model: the readings come back
    Qi = p.closed_configurations(np.zeros(p.n))[0]
    w = RUSWrist.from_closed_loop(nominal.closed_loop())
    q1, q2 = w.inverse(meas["wrist_gamma"], meas["wrist_beta"])
    crank = _joints(model, Qi, ["wrist_a_crank", "wrist_b_crank"])
    assert np.allclose(crank["wrist_a_crank"], q1, atol=1e-9)
    assert np.allclose(crank["wrist_b_crank"], q2, atol=1e-9)
    assert np.ptp(q1) > 0.5 and np.ptp(q2) > 0.5  # poses spread over the wrist's range


@pytest.mark.parametrize("poly", [None, 2])
def test_joint_space_jacobian_matches_finite_differences(nominal, poly):
    q = sample_closed_configurations(nominal, 6, np.random.default_rng(4))
    model, Q = _closed(nominal, q)
    p = JointSpaceProblem(nominal, q, _joints(model, Q, PLATFORM), MOTORS, np.deg2rad(0.01),
                          poly=poly)
    rng = np.random.default_rng(5)
    x = rng.uniform(-1, 1, p.n) * p.tolerances()
    _, J = p.residuals(x)
    h = 1e-7
    fd = np.empty_like(J)
    for i in range(p.n):
        e = np.zeros(p.n)
        e[i] = h
        fd[:, i] = (p.residuals(x + e, False)[0] - p.residuals(x - e, False)[0]) / (2 * h)
    assert np.abs(J - fd).max() <= 1e-5 * np.abs(fd).max()
    if poly is not None:  # c_k's column is -q^k / sigma
        k = p.names.index("wrist_b_motor.c2")
        assert np.allclose(J[1::2, k], -q[:, 4] ** 2 / p.sigma)


def test_joint_space_calibration_recovers_a_perturbed_wrist(nominal):
    truth = kp.load_robot("hybrid5dof", dl_a1="0.0001", dl_b2="-0.00012", dl_a3="0.00008",
                          r="0.04255", u="0.04896")
    noise = np.deg2rad(0.01)

    def data(n, seed):
        rng = np.random.default_rng(seed)
        q = sample_closed_configurations(nominal, n, rng)
        model, Q = _closed(truth, q + ZERO)  # the readings miss the true zero offsets
        clean = _joints(model, Q, PLATFORM)
        return q, clean, {k: v + rng.normal(0, noise, n) for k, v in clean.items()}

    q, _, meas = data(60, 0)
    p = JointSpaceProblem(nominal, q, meas, MOTORS, noise)
    free = p.identifiable(lambda n: n.startswith("wrist"))
    before = np.sqrt(np.mean(p.residuals(np.zeros(p.n), False)[0] ** 2))
    sol = solve(p, np.zeros(p.n), free)
    after = np.sqrt(np.mean(p.residuals(sol.x, False)[0] ** 2))
    assert before > 8 and 0.7 < after < 1.5, (before, after)  # down to the noise
    # the couplers the data separate come back (the third stage merges with the second)
    x = dict(zip(p.names, sol.x, strict=True))
    assert abs(x["wrist_a_stage1.l_t"] - 1e-4) < 1e-5
    assert abs(x["wrist_b_stage2.l_t"] + 1.2e-4) < 1e-5
    # held out: the calibrated model predicts other poses' readings from noise-free
    # platform angles below the noise (0.66 sigma; 0.008 from noise-free data), the nominal
    # one at 12 sigma
    qv, clean_v, _ = data(40, 1)
    pv = JointSpaceProblem(nominal, qv, clean_v, MOTORS, noise)
    held_before = np.sqrt(np.mean(pv.residuals(np.zeros(pv.n), False)[0] ** 2))
    held_after = np.sqrt(np.mean(pv.residuals(sol.x, False)[0] ** 2))
    assert held_after < 1.0 and held_after < 0.08 * held_before, (held_before, held_after)


def test_joint_space_refuses_bad_input_by_name(nominal):
    q = np.zeros((3, 5))
    meas = {n: np.zeros(3) for n in PLATFORM}
    with pytest.raises(InvalidArgument, match="wrist_c_motor"):
        JointSpaceProblem(nominal, q, meas, ["wrist_a_motor", "wrist_c_motor"], 1e-4)
    with pytest.raises(InvalidArgument, match="wrist_delta"):
        JointSpaceProblem(nominal, q, {"wrist_delta": np.zeros(3), "wrist_gamma": np.zeros(3)},
                          MOTORS, 1e-4)
    with pytest.raises(InvalidArgument, match="as many"):
        JointSpaceProblem(nominal, q, meas, ["wrist_a_motor"], 1e-4)
    with pytest.raises(InvalidArgument, match=r"\(N, 5\)"):
        JointSpaceProblem(nominal, q[:, :4], meas, MOTORS, 1e-4)
    with pytest.raises(InvalidArgument, match="'wrist_gamma': non-finite value at pose 1"):
        JointSpaceProblem(nominal, q, {"wrist_beta": np.zeros(3), "wrist_gamma": [0, np.nan, 0]},
                          MOTORS, 1e-4)
    with pytest.raises(InvalidArgument, match="'theta2' at pose 2"):
        JointSpaceProblem(nominal, np.where(np.arange(15).reshape(3, 5) == 11, np.inf, 0.0),
                          meas, MOTORS, 1e-4)
    with pytest.raises(InvalidArgument, match="no loops"):
        JointSpaceProblem(kp.load_robot("cmm3dof"), q[:, :3], meas, MOTORS, 1e-4)
    assert pin is not None
