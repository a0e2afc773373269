"""Joint compliance (elastostatic model): deflection = compliance x gravity torque."""

import numpy as np
import pinocchio as pin

import kincal_pin as kp

NOISE = (20e-6, np.deg2rad(0.005))


def test_deflection_is_compliance_times_pinocchio_gravity_torque():
    """Hand-built: the deflected configuration is q - c * tau(q), tau from Pinocchio's RNEA
    with zero velocity and acceleration (an independent call), and the predicted tool pose is
    plain forward kinematics there."""
    robot = kp.load_robot("ur10")
    sim = kp.simulate(robot, 5, {1: "tool0"}, params="compliant", seed=2, noise=(0, 0))
    prob = kp.build_problem(robot, sim.measurements, "compliant", base=sim.base,
                            markers=sim.markers)
    x = np.zeros(prob.n)
    c = {n: 3e-5 * (k + 1) for k, n in enumerate(robot.joint_names)}
    for n, v in c.items():
        x[prob.names.index(f"{n}.compliance")] = v
    pred = prob.predict(x)
    model, data = robot.model, robot.model.createData()
    fid = robot.frame_id("tool0")
    for i, q in enumerate(sim.measurements.q):
        tau = pin.rnea(model, data, q, np.zeros(model.nv), np.zeros(model.nv))
        qd = q - np.array([c[n] for n in robot.joint_names]) * tau  # the arm sags
        pin.framesForwardKinematics(model, data, qd)
        T = sim.base * data.oMf[fid] * sim.markers[1]
        assert np.allclose(pred.p[1][i], T.translation, atol=1e-12)
        assert np.allclose(pred.R[1][i], T.rotation, atol=1e-12)


def test_simulated_compliance_is_recovered_and_auto_chooses_it():
    robot = kp.load_robot("ur10")
    sim = kp.simulate(robot, 60, {1: "tool0"}, params="compliant", noise=NOISE, seed=0,
                      tolerance=(2e-4, np.deg2rad(0.01)))
    val = kp.simulate(robot, 100, {1: "tool0"}, params="compliant", noise=NOISE, errors=sim.truth,
                      base=sim.base, marker_placements=sim.markers, seed=1)
    full = kp.calibrate(robot, sim.measurements, params="full", validation=val.measurements)
    res = kp.calibrate(robot, sim.measurements, params="auto", validation=val.measurements)
    floor = NOISE[0] * np.sqrt(3)
    v = lambda r: r.metrics["calibrated"].validation["position_m"]["norm"]["rms"]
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
    print(f"\n{len(z)} compliances: {100 * np.mean(z < 2):.1f} % within 2 SE, {100 * np.mean(z < 1):.1f} % within 1")
    assert len(z) >= 40 and np.mean(z < 2) >= 0.9, np.round(z, 2)
    assert np.mean(z < 1) > 0.5  # and not covered by inflated errors alone
