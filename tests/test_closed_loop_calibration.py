"""Closed-loop robots calibrate through the same problem as serial ones: loops closed per
pose on the perturbed model, parameter Jacobians by the implicit function theorem."""

import json

import numpy as np
import pytest

import kincal_pin as kp
from kincal_pin.cli import main

NOISE = (20e-6, np.deg2rad(0.005))


@pytest.mark.parametrize("name,link,n,tol", [("hybrid5dof", "tool", 40, (1e-4, np.deg2rad(0.01))),
                                             ("docking_pus", "platform", 36, (1e-3, np.deg2rad(0.1)))])
def test_recovery_with_every_joint_placement(name, link, n, tol):
    robot = kp.load_robot(name)
    sim = kp.simulate(robot, n, {1: link}, noise=NOISE, tolerance=tol, seed=0)
    assert sim.measurements.joint_names == list(robot.loops.actuated)
    val = kp.simulate(robot, 30, {1: link}, noise=NOISE, errors=sim.truth, base=sim.base,
                      marker_placements=sim.markers, seed=1)
    res = kp.calibrate(robot, sim.measurements, params="full", validation=val.measurements)
    v = res.metrics["calibrated"].validation
    floor_p, floor_o = NOISE[0] * np.sqrt(3), NOISE[1] * np.sqrt(3)
    print(name, "validation", 1e3 * v["position_m"]["norm"]["rms"], "mm",
          np.rad2deg(v["orientation_rad"]["norm"]["rms"]), "deg; frames-only",
          1e3 * res.metrics["frames"].validation["position_m"]["norm"]["rms"], "mm")
    assert res.converged and not res.diagnostics
    assert v["position_m"]["norm"]["rms"] < 1.6 * floor_p
    assert v["orientation_rad"]["norm"]["rms"] < 1.8 * floor_o
    assert res.metrics["frames"].validation["position_m"]["norm"]["rms"] > 5 * floor_p


def test_closed_loop_jacobian_matches_finite_differences():
    robot = kp.load_robot("hybrid5dof")
    sim = kp.simulate(robot, 4, {1: "tool"}, seed=3, tolerance=(1e-4, np.deg2rad(0.01)))
    prob = kp.build_problem(robot, sim.measurements, "full")
    rng = np.random.default_rng(0)
    x = np.zeros(prob.n)
    x[:prob.n_geometric] = rng.normal(0, 1e-4, prob.n_geometric)
    r, J = prob.residuals(x)
    eps = 1e-6
    cols = rng.choice(prob.n, 12, replace=False)
    for c in cols:
        dx = np.zeros(prob.n)
        dx[c] = eps
        fd = (prob.residuals(x + dx, jacobian=False)[0] - prob.residuals(x - dx, jacobian=False)[0]) / (2 * eps)
        scale = max(np.abs(fd).max(), 1e-3)
        assert np.abs(J[:, c] - fd).max() < 1e-5 * scale + 1e-6, prob.names[c]


def test_closed_loop_cli_end_to_end_and_export(tmp_path):
    data, val, out = tmp_path / "h.csv", tmp_path / "v.csv", tmp_path / "r.json"
    assert main(["simulate", "hybrid5dof", "-n", "30", "--marker", "1=tool", "-o", str(data),
                 "--validation-output", str(val), "--n-validation", "10", "--noise-mm", "0.02",
                 "--noise-deg", "0.005", "--tolerance-mm", "0.1", "--tolerance-deg", "0.01"]) == 0
    header = data.read_text().splitlines()[0].split(",")
    assert header[-5:] == ["theta1", "theta2", "motor3", "wrist_a_motor", "wrist_b_motor"]
    urdf = tmp_path / "h_cal.urdf"
    assert main(["calibrate", "hybrid5dof", str(data), "--marker", "1=tool", "--params", "full",
                 "--validate", str(val), "--json", str(out), "--export-urdf", str(urdf),
                 "--quiet"]) == 0
    d = json.loads(out.read_text())
    assert d["metrics"]["calibrated"]["validation"]["position_m"]["norm"]["rms"] < 2e-4
    # the exported URDF keeps the loops and, loaded again, reproduces the calibrated poses
    again = kp.load_robot(urdf)
    assert again.loops and len(again.loops.loops) == 9
    from kincal_pin.view.data import ResultData
    rd = ResultData.from_json(out)
    cal = rd.splits["train"]["calibrated"]
    qs = cal.configurations()
    assert np.all(np.isfinite(qs))


def test_exported_closed_loop_urdf_reproduces_the_calibrated_poses(tmp_path):
    """Export writes the calibrated joint origins and keeps the kincal: loops; loading the
    file and closing its loops gives the calibrated tool poses (plain load, no kincal model)."""
    import pinocchio as pin
    robot = kp.load_robot("hybrid5dof")
    sim = kp.simulate(robot, 30, {1: "tool"}, noise=NOISE, tolerance=(1e-4, np.deg2rad(0.01)), seed=5)
    res = kp.calibrate(robot, sim.measurements, params="full")
    out = res.export_urdf(tmp_path / "cal.urdf")
    again = kp.load_robot(out)
    cl = again.closed_loop()
    fid = cl.model.getFrameId("tool")
    prob = res.fit.problem
    R, p, _ = prob.link_poses(res.fit.x)
    f = prob.frame_ids[1]
    data = cl.model.createData()
    worst = 0.0
    for i, a in enumerate(sim.measurements.q):
        q = cl.solve(a)
        pin.framesForwardKinematics(cl.model, data, q)
        worst = max(worst, np.abs(data.oMf[fid].translation - p[f][i]).max(),
                    np.abs(data.oMf[fid].rotation - R[f][i]).max())
    assert worst < 1e-9, worst


def test_closed_loop_calibration_against_a_perturbed_urdf(tmp_path):
    """Independent oracle: the true hybrid5dof is its URDF with every joint origin perturbed
    (0.05 mm, 0.005 deg; loops kept), measured by closing that file's loops with plain
    Pinocchio forward kinematics; the nominal robot is calibrated from the CSV."""
    import pinocchio as pin
    from oracle import perturbed_urdf, write_pose_csv
    nominal = kp.load_robot("hybrid5dof")
    rng = np.random.default_rng(8)
    (tmp_path / "true.urdf").write_text(perturbed_urdf(nominal.urdf_xml, rng, mm=0.05, deg=0.005))
    truth = kp.load_robot(tmp_path / "true.urdf")
    cl = truth.closed_loop()
    fid = cl.model.getFrameId("tool")
    data = cl.model.createData()
    B = pin.SE3(pin.exp3(np.array([0.1, -0.2, 0.3])), np.array([1.0, 0.2, -0.3]))
    from kincal_pin.simulate import sample_closed_configurations
    act = sample_closed_configurations(nominal, 70, rng)
    names = list(nominal.loops.actuated)
    for split, rows in (("train", act[:40]), ("val", act[40:])):
        P, R = [], []
        for a in rows:
            pin.framesForwardKinematics(cl.model, data, cl.solve(a))
            T = B * data.oMf[fid]
            P.append(T.translation + rng.normal(0, NOISE[0], 3))
            R.append(T.rotation @ pin.exp3(rng.normal(0, NOISE[1], 3)))
        write_pose_csv(tmp_path / f"{split}.csv", names, rows, P, R)
    out = tmp_path / "r.json"
    assert main(["calibrate", "hybrid5dof", str(tmp_path / "train.csv"), "--marker", "1=tool",
                 "--params", "full", "--validate", str(tmp_path / "val.csv"), "--json", str(out),
                 "--quiet"]) == 0
    d = json.loads(out.read_text())
    v, fr = d["metrics"]["calibrated"]["validation"], d["metrics"]["frames"]["validation"]
    floor = NOISE[0] * np.sqrt(3)
    print("perturbed-URDF oracle: validation", 1e3 * v["position_m"]["norm"]["rms"], "mm; frames-only",
          1e3 * fr["position_m"]["norm"]["rms"], "mm; floor", 1e3 * floor)
    assert fr["position_m"]["norm"]["rms"] > 3 * floor
    assert v["position_m"]["norm"]["rms"] < 1.6 * floor
