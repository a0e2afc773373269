"""Joint compliance (elastostatic model): deflection = compliance x gravity torque."""

import json

import numpy as np
import pinocchio as pin
import pytest

import kincal_pin as kp
from kincal_pin.errors import MeasurementError

NOISE = (20e-6, np.deg2rad(0.005))


def _compliant_prediction(robot, sim, scale):
    """The compliant problem on ``sim`` with compliance scale x (k + 1) for the k-th joint
    and zero geometric errors: (its predicted poses, the compliances in joint order)."""
    prob = kp.build_problem(robot, sim.measurements, "compliant", base=sim.base,
                            markers=sim.markers)
    x = np.zeros(prob.n)
    c = np.array([scale * (k + 1) for k in range(len(robot.joint_names))])
    for n, v in zip(robot.joint_names, c, strict=False):
        x[prob.names.index(f"{n}.compliance")] = v
    return prob.predict(x), c


def test_deflection_is_compliance_times_pinocchio_gravity_torque():
    """Hand-built: the deflected configuration is q - c * tau(q), tau from Pinocchio's RNEA
    with zero velocity and acceleration (an independent call), and the predicted tool pose is
    plain forward kinematics there."""
    robot = kp.load_robot("ur10")
    sim = kp.simulate(robot, 5, {1: "tool0"}, params="compliant", seed=2, noise=(0, 0))
    pred, c = _compliant_prediction(robot, sim, 3e-5)
    model, data = robot.model, robot.model.createData()
    fid = robot.frame_id("tool0")
    for i, q in enumerate(sim.measurements.q):
        tau = pin.rnea(model, data, q, np.zeros(model.nv), np.zeros(model.nv))
        qd = q - c * tau  # the arm sags
        pin.framesForwardKinematics(model, data, qd)
        T = sim.base * data.oMf[fid] * sim.markers[1]
        assert np.allclose(pred.p[1][i], T.translation, atol=1e-12)
        assert np.allclose(pred.R[1][i], T.rotation, atol=1e-12)


def test_a_payload_adds_its_weight_to_the_gravity_torques():
    """With ``payload_kg`` the deflection is c x (the arm's gravity torque + the point mass's
    at the marker link's origin), the latter by hand: m g times the z row of that origin's
    world-aligned Jacobian (the derivative of its potential energy); zero, negative or NaN
    masses are refused at construction, and subsets keep the payload."""
    robot = kp.load_robot("ur10")
    sim = kp.simulate(robot, 4, {1: "tool0"}, params="compliant", seed=3, noise=(0, 0))
    meas = sim.measurements
    meas.payload_kg = 2.5
    assert meas.subset([0, 1]).payload_kg == 2.5
    pred, cvec = _compliant_prediction(robot, sim, 2e-5)
    model, data = robot.model, robot.model.createData()
    link = robot.frame_id("tool0")
    for i, q in enumerate(meas.q):
        tau = pin.rnea(model, data, q, np.zeros(model.nv), np.zeros(model.nv))
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        # the mass sits at the marker link frame's origin (tool0's): that frame's Jacobian
        Jz = pin.getFrameJacobian(model, data, link, pin.LOCAL_WORLD_ALIGNED)[2]
        tau = tau + 2.5 * 9.81 * Jz
        pin.framesForwardKinematics(model, data, q - cvec * tau)
        T = sim.base * data.oMf[link] * sim.markers[1]
        assert np.allclose(pred.p[1][i], T.translation, atol=1e-12)
    for bad in (-1.0, float("nan")):
        with pytest.raises(MeasurementError, match="payload"):
            kp.Measurements(meas.joint_names, meas.q, meas.markers, payload_kg=bad)

def test_simulated_compliance_is_recovered_and_auto_chooses_it():
    robot = kp.load_robot("ur10")
    sim = kp.simulate(robot, 60, {1: "tool0"}, params="compliant", noise=NOISE, seed=0,
                      tolerance=(2e-4, np.deg2rad(0.01)))
    val = kp.simulate(robot, 100, {1: "tool0"}, params="compliant", noise=NOISE, errors=sim.truth,
                      base=sim.base, marker_placements=sim.markers, seed=1)
    full = kp.calibrate(robot, sim.measurements, params="full", validation=val.measurements)
    res = kp.calibrate(robot, sim.measurements, params="auto", validation=val.measurements)
    floor = NOISE[0] * np.sqrt(3)

    def v(r):
        return r.metrics["calibrated"].validation["position_m"]["norm"]["rms"]
    print(f"compliant truth: full {1e3 * v(full):.4f} mm, {res.params} {1e3 * v(res):.4f} mm")
    assert res.params == "compliant"
    assert v(res) < 1.3 * floor < 0.2 * v(full)
    # the identifiable compliances within 3 standard errors of the truth
    for p in res.parameters():
        if p["group"] == "compliance" and p["identifiable"] and "wrist" not in p["name"]:
            assert abs(p["value"] - sim.truth[p["name"]]) < 3 * p["std"] + 1e-7, p
    assert "urad/(N m)" in res.report()
    # a vertical first axis carries no gravity torque: the data say nothing, the prior all
    from kincal_pin.problem import COMPLIANCE_PRIOR
    pan = next(p for p in res.parameters() if p["name"] == "shoulder_pan_joint.compliance")
    assert abs(pan["value"]) < 1e-12 and pan["std"] > 0.9 * COMPLIANCE_PRIOR


def test_compliances_are_recovered_within_two_standard_errors():
    """Coverage over simulated data sets: at least 90 % of the identifiable compliances lie
    within two standard errors of the simulated truth (Gaussian: 95 %; measured: 60 over 10
    sets, 100 % within 2, 85 % within 1 standard error)."""
    robot = kp.load_robot("ur10")
    z = []
    for seed in range(10):
        sim = kp.simulate(robot, 60, {1: "tool0"}, params="compliant", noise=NOISE,
                          seed=100 + seed, tolerance=(2e-4, np.deg2rad(0.01)))
        res = kp.calibrate(robot, sim.measurements, params="compliant")
        z += [(p["value"] - sim.truth[p["name"]]) / p["std"] for p in res.parameters()
              if p["group"] == "compliance" and p["identifiable"]]
    z = np.abs(np.array(z))
    print(f"\n{len(z)} compliances: {100 * np.mean(z < 2):.1f} % within 2 SE, "
          f"{100 * np.mean(z < 1):.1f} % within 1")
    assert len(z) >= 40 and np.mean(z < 2) >= 0.9, np.round(z, 2)
    assert np.mean(z < 1) > 0.5  # and not covered by inflated errors alone


def test_cli_compliant_with_a_payload_end_to_end(tmp_path, capsys):
    """``kincal calibrate --params compliant --payload-kg``: the report states the payload,
    the result file carries it, and the viewer's problem rebuilt from the file predicts with
    it (without it the sag, hence the prediction, would differ)."""
    from kincal_pin.cli import main
    from kincal_pin.view.data import ResultData
    robot = kp.load_robot("ur10")
    sim = kp.simulate(robot, 40, {1: "tool0"}, params="compliant", seed=6, noise=NOISE)
    kp.write_csv(sim.measurements, tmp_path / "d.csv")
    out = tmp_path / "r.json"
    assert main(["calibrate", "ur10", str(tmp_path / "d.csv"), "--marker", "1=tool0",
                 "--params", "compliant", "--payload-kg", "3", "--json", str(out)]) == 0
    assert "payload 3 kg at the tool0 origin" in capsys.readouterr().out
    d = json.loads(out.read_text())
    assert d["params"] == "compliant" and d["data"]["train"]["payload_kg"] == 3.0
    st = ResultData.from_json(out).splits["train"]["calibrated"]
    assert st.problem.meas.payload_kg == 3.0
    meas0 = st.problem.meas.subset(np.arange(len(st.problem.meas)))
    meas0.payload_kg = 0.0
    without = kp.build_problem(robot, meas0, "compliant", base=st.problem.base.reference,
                               markers={k: b.reference for k, b in st.problem.markers.items()})
    gap = np.abs(st.problem.predict(st.x).p[1] - without.predict(st.x).p[1]).max()
    assert gap > 1e-5  # [m]: the payload's sag is in the rebuilt prediction
