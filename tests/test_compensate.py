"""Compensation (issue 22) against an independent oracle: the true robot is a perturbed URDF
(``oracle.perturbed_urdf``) moved by plain Pinocchio to the commands ``kincal compensate``
wrote; the training and target CSVs are written by hand (Python's csv, scipy's Euler
angles), the commands read back with Python's csv."""

import csv
import json

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

import kincal_pin as kp
from kincal_pin.cli import main

from oracle import finite_difference_jacobian, perturbed_urdf, write_pose_csv

NOISE = (50e-6, np.deg2rad(0.01))
B = pin.SE3(pin.exp3(np.array([0.2, -0.1, 0.4])), np.array([1.2, -0.4, 0.3]))
M = pin.SE3(pin.exp3(np.array([0.1, 0.3, -0.2])), np.array([0.03, -0.02, 0.05]))


class TrueArm:
    """The true UR10: a perturbed URDF, plain Pinocchio, the tool seen by the sensor."""

    def __init__(self, tmp_path, rng):
        self.nominal = kp.load_robot("ur10")
        self.path = tmp_path / "true.urdf"
        self.path.write_text(perturbed_urdf(self.nominal.urdf_xml, rng))
        self.model = pin.buildModelFromUrdf(str(self.path))
        self.data = self.model.createData()
        self.fid = self.model.getFrameId("tool0")

    def tool(self, q, rng=None):
        """Tool poses in the sensor frame at joints q (N, 6); with ``rng``, measured."""
        P, R = [], []
        for qi in q:
            pin.framesForwardKinematics(self.model, self.data, qi)
            T = B * self.data.oMf[self.fid] * M
            P.append(T.translation + (0 if rng is None else rng.normal(0, NOISE[0], 3)))
            R.append(T.rotation @ (np.eye(3) if rng is None else pin.exp3(rng.normal(0, NOISE[1],
                                                                                     3))))
        return np.array(P), np.array(R)


def _write_targets(path, P, R=None, seeds=None, joints=(), quaternion=False):
    """Targets by hand: x_m, y_m, z_m, roll/pitch/yaw [deg] by scipy (R = Rz Ry Rx) or a
    scalar-first quaternion, seed columns."""
    head = ["name", "x_m", "y_m", "z_m"]
    ori = None
    if R is not None:
        if quaternion:
            head += ["qw", "qx", "qy", "qz"]
            xyzw = Rotation.from_matrix(R).as_quat()
            ori = np.c_[xyzw[:, 3], xyzw[:, :3]]
        else:
            head += ["roll_deg", "pitch_deg", "yaw_deg"]
            ori = np.rad2deg(Rotation.from_matrix(R).as_euler("ZYX"))[:, ::-1]
    if seeds is not None:
        head += list(joints)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(head)
        for i, p in enumerate(P):
            row = [f"t{i}", *map(repr, map(float, p))]
            if ori is not None:
                row += [repr(float(v)) for v in ori[i]]
            if seeds is not None:
                row += [repr(float(v)) for v in seeds[i]]
            w.writerow(row)


def _read_commands(path, joints):
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return rows, np.array([[float(r[j]) for j in joints] for r in rows])


@pytest.fixture(scope="module")
def ur10_case(tmp_path_factory):
    """UR10 with 1 mm / 0.1 deg on every joint placement, 60 noisy poses, calibrated by the
    CLI (full model) into r.json; 100 new targets (poses of the true robot at random
    configurations) with seeds 0.05 rad from them."""
    tmp = tmp_path_factory.mktemp("ur10")
    rng = np.random.default_rng(22)
    arm = TrueArm(tmp, rng)
    lo, hi = arm.nominal.joint_limits()
    joints = arm.nominal.joint_names
    q = rng.uniform(lo + 0.05 * (hi - lo), hi - 0.05 * (hi - lo), (60, 6))
    write_pose_csv(tmp / "train.csv", joints, q, *arm.tool(q, rng))
    assert main(["calibrate", "ur10", str(tmp / "train.csv"), "--marker", "1=tool0",
                 "--params", "full", "--quiet", "--json", str(tmp / "r.json")]) == 0
    qt = rng.uniform(lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo), (100, 6))
    qt[:, 2] = rng.uniform(-2.8, 2.8, 100)  # the elbow within its +-pi limits
    Pt, Rt = arm.tool(qt)
    seeds = qt + rng.normal(0, 0.05, qt.shape)
    _write_targets(tmp / "targets.csv", Pt, Rt, seeds, joints)
    return {"tmp": tmp, "arm": arm, "Pt": Pt, "Rt": Rt, "qt": qt, "seeds": seeds,
            "joints": joints, "rng": rng}


def test_ur10_commands_reach_the_floor(ur10_case, capsys):
    """Done when (issue 22): attained vs commanded RMS within 1.2x of the floor predicted
    from the calibration's covariance and the noise, >= 10x that with nominal commands."""
    c = ur10_case
    tmp, arm, joints = c["tmp"], c["arm"], c["joints"]
    assert main(["compensate", str(tmp / "r.json"), str(tmp / "targets.csv"),
                 "-o", str(tmp / "cmd.csv")]) == 0
    out = capsys.readouterr().out
    assert "tolerance 1e-10 m" in out and "iterations" in out
    rows, q = _read_commands(tmp / "cmd.csv", joints)
    assert [int(r["row"]) for r in rows] == list(range(2, 102))
    assert max(float(r["residual_position_m"]) for r in rows) < 1e-9
    se_p = np.array([float(r["predicted_position_se_m"]) for r in rows])
    se_o = np.deg2rad([float(r["predicted_angle_se_deg"]) for r in rows])
    # the true robot moved to the commands, measured with the calibration's noise
    Pa, Ra = arm.tool(q, c["rng"])
    e_p = np.linalg.norm(Pa - c["Pt"], axis=1)
    e_o = np.array([np.linalg.norm(pin.log3(a.T @ b)) for a, b in zip(c["Rt"], Ra, strict=True)])
    floor_p = np.sqrt(np.mean(se_p ** 2) + 3 * NOISE[0] ** 2)
    floor_o = np.sqrt(np.mean(se_o ** 2) + 3 * NOISE[1] ** 2)
    after_p, after_o = np.sqrt(np.mean(e_p ** 2)), np.sqrt(np.mean(e_o ** 2))
    # before: the nominal model's commands (nominal geometry, frames-only frames)
    comp = kp.compensate(str(tmp / "r.json"), str(tmp / "targets.csv"))
    np.testing.assert_allclose(comp.q, q, atol=1e-12)
    Pn, _ = arm.tool(comp.nominal_q, c["rng"])
    before_p = np.sqrt(np.mean(np.sum((Pn - c["Pt"]) ** 2, axis=1)))
    print(f"UR10: after {after_p * 1e3:.4f} mm / {np.rad2deg(after_o):.4f} deg, floor "
          f"{floor_p * 1e3:.4f} mm / {np.rad2deg(floor_o):.4f} deg, before {before_p * 1e3:.3f} mm")
    assert after_p <= 1.2 * floor_p and after_o <= 1.2 * floor_o
    assert before_p >= 10 * floor_p
    assert np.all(se_p > 0) and np.mean(se_p) > 0.2 * NOISE[0]  # the model's share counted


def test_ur10_corrected_targets_and_taught_program(ur10_case):
    """Corrected targets: the nominal model's own IK of them lands on the compensated
    joints. A program taught on the nominal model: the true robot at the mapped waypoints
    puts the tool where the nominal URDF (plain Pinocchio, the frames-only frames of the
    result file) says the taught waypoints put it."""
    c = ur10_case
    tmp, arm, joints = c["tmp"], c["arm"], c["joints"]
    comp = kp.compensate(str(tmp / "r.json"), str(tmp / "targets.csv"))
    assert main(["compensate", str(tmp / "r.json"), str(tmp / "targets.csv"), "-o",
                 str(tmp / "ct.csv"), "--output-kind", "corrected-targets"]) == 0
    with open(tmp / "ct.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    P = np.array([[float(r[k]) for k in ("x_m", "y_m", "z_m")] for r in rows])
    rpy = np.deg2rad([[float(r[k]) for k in ("roll_deg", "pitch_deg", "yaw_deg")] for r in rows])
    R = Rotation.from_euler("ZYX", rpy[:, ::-1]).as_matrix()
    # the nominal robot (plain Pinocchio on the nominal URDF, frames-only frames) at the
    # compensated joints is at the corrected targets
    d = json.loads((tmp / "r.json").read_text())
    fo = d["frames_only"]
    Bn = pin.SE3(np.array(fo["base_in_sensor"]["matrix"]))
    Mn = pin.SE3(np.array(fo["marker_on_link"]["1"]["matrix"]))
    nom = pin.buildModelFromXML(arm.nominal.urdf_xml)
    nd = nom.createData()
    fid = nom.getFrameId("tool0")
    for i in range(0, 100, 9):
        pin.framesForwardKinematics(nom, nd, comp.q[i])
        T = Bn * nd.oMf[fid] * Mn
        assert np.linalg.norm(T.translation - P[i]) < 1e-9
        assert np.linalg.norm(pin.log3(T.rotation.T @ R[i])) < 1e-8
    # taught program: 12 waypoints; believed poses from the nominal URDF
    W = c["qt"][:12]
    with open(tmp / "taught.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t", *joints])
        for i, qi in enumerate(W):
            w.writerow([i, *map(repr, map(float, qi))])
    assert main(["compensate", str(tmp / "r.json"), "--program", str(tmp / "taught.csv"),
                 "-o", str(tmp / "mapped.csv")]) == 0
    rows, q = _read_commands(tmp / "mapped.csv", joints)
    believed = []
    for qi in W:
        pin.framesForwardKinematics(nom, nd, qi)
        believed.append((Bn * nd.oMf[fid] * Mn).translation)
    Pa, _ = arm.tool(q)
    Pw, _ = arm.tool(W)
    after = np.sqrt(np.mean(np.sum((Pa - np.array(believed)) ** 2, axis=1)))
    before = np.sqrt(np.mean(np.sum((Pw - np.array(believed)) ** 2, axis=1)))
    assert after < 0.15e-3 and before > 10 * after, (after, before)


def test_path_and_position_targets(ur10_case):
    """Along a path each target starts from the previous solution: the commands move
    continuously; position-only targets (3 rows for 6 joints) are reached too."""
    c = ur10_case
    tmp, arm = c["tmp"], c["arm"]
    s = np.linspace(0, 1, 40)[:, None]
    qa, qb = c["qt"][0], c["qt"][0] + np.array([0.3, -0.2, 0.25, 0.2, -0.3, 0.4])
    qpath = qa + s * (qb - qa)
    P, R = arm.tool(qpath)
    comp = kp.compensate(str(tmp / "r.json"), kp.Targets(P, R), seed=qa, path=True)
    assert np.abs(np.diff(comp.q, axis=0)).max() < 0.05
    assert comp.position_error.max() < 1e-9
    cp = kp.compensate(str(tmp / "r.json"), kp.Targets(P), seed=qa, path=True)
    assert cp.position_error.max() < 1e-9
    # the same targets written in the robot base frame (through the calibrated base frame of
    # the result file, read by json) give the same commands
    d = json.loads((tmp / "r.json").read_text())
    Bi = pin.SE3(np.array(d["base_in_sensor"]["matrix"])).inverse()
    cb = kp.compensate(str(tmp / "r.json"), kp.Targets(P @ Bi.rotation.T + Bi.translation,
                                                       Bi.rotation @ R), seed=qa, path=True,
                       frame="base")
    np.testing.assert_allclose(cb.q, comp.q, atol=1e-8)
    # the CLI: --path from --seed-config
    _write_targets(tmp / "path.csv", P, R)
    assert main(["compensate", str(tmp / "r.json"), str(tmp / "path.csv"), "-o",
                 str(tmp / "path_cmd.csv"), "--path",
                 "--seed-config=" + ",".join(map(repr, map(float, qa)))]) == 0
    _, qc = _read_commands(tmp / "path_cmd.csv", c["joints"])
    np.testing.assert_allclose(qc, comp.q, atol=1e-8)


def _run_err(args, capsys):
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("kincal: error:"), err
    return err[0]


def test_bad_targets_are_refused_by_row(ur10_case, capsys, tmp_path):
    c = ur10_case
    tmp, joints = c["tmp"], c["joints"]
    r = str(tmp / "r.json")
    out = tmp_path / "cmd.csv"
    P, R = c["Pt"][:5].copy(), c["Rt"][:5]
    # unreachable: row 4 (the third target) 5 m away
    far = P.copy()
    far[2] = [6.0, 0.0, 0.0]
    _write_targets(tmp_path / "far.csv", far, R, c["seeds"][:5], joints)
    msg = _run_err(["compensate", r, str(tmp_path / "far.csv"), "-o", str(out)], capsys)
    assert "row 4" in msg and "unreachable" in msg and not out.exists()
    # bad rows: a word, a missing cell, a quaternion off unit norm
    _write_targets(tmp_path / "bad.csv", P, R, c["seeds"][:5], joints)
    lines = (tmp_path / "bad.csv").read_text().splitlines()
    for k, (edit, want) in enumerate([
            (lambda s: s.replace(s.split(",")[2], "abc", 1), "row 3, column 'y_m'"),
            (lambda s: ",".join(s.split(",")[:-1]), "row 5"),
    ]):
        ln = list(lines)
        row = 2 if k == 0 else 4
        ln[row] = edit(ln[row])
        f = tmp_path / f"bad{k}.csv"
        f.write_text("\n".join(ln) + "\n")
        msg = _run_err(["compensate", r, str(f), "-o", str(out)], capsys)
        assert want in msg and not out.exists(), msg
    _write_targets(tmp_path / "q.csv", P, R, quaternion=True)
    ln = (tmp_path / "q.csv").read_text().splitlines()
    cells = ln[3].split(",")
    cells[4] = repr(float(cells[4]) + 0.1)
    ln[3] = ",".join(cells)
    (tmp_path / "q.csv").write_text("\n".join(ln) + "\n")
    msg = _run_err(["compensate", r, str(tmp_path / "q.csv"), "-o", str(out)], capsys)
    assert "row 4" in msg and "quaternion" in msg and not out.exists()
    # a seed column of another robot's joint
    _write_targets(tmp_path / "other.csv", P, R, c["seeds"][:5],
                   [*joints[:5], "panda_joint7"])
    msg = _run_err(["compensate", r, str(tmp_path / "other.csv"), "-o", str(out)], capsys)
    assert "panda_joint7" in msg and not out.exists()
    # a program and targets at once
    msg = _run_err(["compensate", r, str(tmp_path / "q.csv"), "--program",
                    str(tmp_path / "q.csv"), "-o", str(out)], capsys)
    assert "one of them" in msg


def test_beyond_the_limits_is_refused(tmp_path, capsys):
    """A robot with a prismatic joint (0.05-0.45 m): a target whose solution nearest its
    seed needs the slide at 0.5 m is refused by its row (revolute joints are wrapped by
    whole turns first: a UR10 reaches every pose within its limits)."""
    from test_oracle import RPRR
    (tmp_path / "rprr.urdf").write_text(RPRR)
    robot = kp.load_robot(tmp_path / "rprr.urdf")
    rng = np.random.default_rng(1)
    true = pin.buildModelFromXML(perturbed_urdf(RPRR, rng))
    td, fid = true.createData(), true.getFrameId("tool")
    lo, hi = robot.joint_limits()
    q = rng.uniform(lo + 0.05 * (hi - lo), hi - 0.05 * (hi - lo), (40, 4))
    P = []
    for qi in q:
        pin.framesForwardKinematics(true, td, qi)
        P.append((B * td.oMf[fid] * M).translation + rng.normal(0, NOISE[0], 3))
    meas = kp.from_arrays(robot.joint_names, q, {1: {"frame": "tool", "position": np.array(P)}})
    kp.calibrate(robot, meas, params="full").to_json(tmp_path / "r.json")
    qt = np.array([[0.3, 0.2, 0.4, -0.5], [0.1, 0.5, 0.2, 0.3], [0.2, 0.3, -0.4, 0.6]])
    Pt = []
    for qi in qt:
        pin.framesForwardKinematics(true, td, qi)
        Pt.append((B * td.oMf[fid] * M).translation)
    _write_targets(tmp_path / "t.csv", np.array(Pt), None, qt, robot.joint_names)
    out = tmp_path / "cmd.csv"
    msg = _run_err(["compensate", str(tmp_path / "r.json"), str(tmp_path / "t.csv"), "-o",
                    str(out)], capsys)
    assert "row 3" in msg and "slide" in msg and "limits" in msg and not out.exists(), msg
    # orientation targets for a position marker
    _write_targets(tmp_path / "o.csv", np.array(Pt), np.tile(np.eye(3), (3, 1, 1)))
    msg = _run_err(["compensate", str(tmp_path / "r.json"), str(tmp_path / "o.csv"), "-o",
                    str(out)], capsys)
    assert "positions only" in msg and not out.exists()


def test_a_result_of_another_robot_is_refused(ur10_case, capsys, tmp_path):
    c = ur10_case
    r = c["tmp"] / "r.json"
    out = tmp_path / "cmd.csv"
    msg = _run_err(["compensate", str(r), str(c["tmp"] / "targets.csv"), "-o", str(out),
                    "--robot", "panda"], capsys)
    assert "'ur10', not of 'panda'" in msg and not out.exists()
    # the same name, another description: the recorded sha256 differs
    d = json.loads(r.read_text())
    d["robot"]["description_sha256"] = "0" * 64
    (tmp_path / "r2.json").write_text(json.dumps(d))
    msg = _run_err(["compensate", str(tmp_path / "r2.json"), str(c["tmp"] / "targets.csv"),
                    "-o", str(out)], capsys)
    assert "another description" in msg and not out.exists()
    # the output may not replace an input
    msg = _run_err(["compensate", str(r), str(c["tmp"] / "targets.csv"), "-o",
                    str(c["tmp"] / "targets.csv"), "--overwrite"], capsys)
    assert "targets.csv" in msg


def test_chain_jacobians_match_finite_differences():
    """The readings' Jacobians of both kinematics (a tree, a closed loop) and of the tool
    frame against central differences of their poses (log6 of the change)."""
    from kincal_pin.compensation.model import ToolChain
    rng = np.random.default_rng(3)
    for name, frame in (("ur10", "tool0"), ("docking_pus", "platform")):
        robot = kp.load_robot(name)
        model = robot.model.copy()
        dv = rng.normal(0, 1e-3, model.nv)
        chain = ToolChain(robot.kinematics.chain(model, dv, robot.frame_id(frame)), M)
        a = robot.kinematics.sample(2, rng)
        H, J, ok = chain.poses(a)
        assert ok.all()
        eps = 1e-6
        for i in range(len(a)):
            T0 = pin.SE3(H[i])
            fd = np.zeros((6, chain.n))
            for j in range(chain.n):
                ap, am = a[i].copy(), a[i].copy()
                ap[j] += eps
                am[j] -= eps
                Tp, Tm = (pin.SE3(chain.poses(x[None])[0][0]) for x in (ap, am))
                fd[:, j] = (pin.log6(T0.inverse() * Tp).vector
                            - pin.log6(T0.inverse() * Tm).vector) / (2 * eps)
            assert np.abs(J[i] - fd).max() < 1e-6 * max(1.0, np.abs(fd).max()), name


def test_covariance_from_the_file_is_the_fits(ur10_case):
    """The covariance recomputed from a result file's data equals the fit's (the standard
    errors within 3 %), and the predicted accuracy propagates it through the identification
    Jacobian, checked against central differences of the problem's residuals."""
    from kincal_pin.compensation.model import CalibratedTool
    c = ur10_case
    d = json.loads((c["tmp"] / "r.json").read_text())
    tool = CalibratedTool.of(str(c["tmp"] / "r.json"))
    std = np.sqrt(np.diag(tool.covariance))
    stored = {p["name"]: p["std"] for p in d["parameters"]}
    for n, s in zip(tool.problem.names, std, strict=False):
        if stored[n] is not None:
            assert abs(s - stored[n]) <= 0.03 * stored[n], n
    S = tool.sensitivity(c["qt"][:3])
    prob = kp.build_problem(tool.robot, kp.Measurements.placeholder(
        tool.robot.reading_names, c["qt"][:3], {1: "tool0"}), tool.params,
        tool.problem.sigmas, base=tool.problem.base.reference,
        markers={1: tool.problem.markers[1].reference})
    fd = finite_difference_jacobian(prob, tool.x)
    pos = fd[:9].reshape(3, 3, -1) * tool.problem.sigmas.position
    assert np.abs(S[:, :3] - pos).max() < 1e-6


def test_plan_for_targets(ur10_case, tmp_path, capsys):
    """kincal plan --targets: the I-optimal plan over the targets' nominal solutions
    predicts a lower error there than the D-optimal plan of the whole workspace."""
    from kincal_pin.planning import plan
    robot = kp.load_robot("ur10")
    rng = np.random.default_rng(5)
    lo, hi = robot.joint_limits()
    at = rng.uniform(lo + 0.4 * (hi - lo), hi - 0.4 * (hi - lo), (15, 6))  # a small region
    kw = dict(candidates=250, seed=1, collisions=False, predict_at=at, exchange_passes=1)
    pi = plan(robot, 12, {1: "tool0"}, criterion="I", **kw)
    pd = plan(robot, 12, {1: "tool0"}, criterion="D", **kw)
    print("plan at the targets: I", pi.predicted_rms["position_m"], "D",
          pd.predicted_rms["position_m"])
    assert pi.predicted_rms["position_m"] < pd.predicted_rms["position_m"]
    # the CLI: targets of the tool0 frame in the base frame, seeded at the configurations
    data = robot.model.createData()
    fid = robot.frame_id("tool0")
    P, R = [], []
    for q in at:
        pin.framesForwardKinematics(robot.model, data, q)
        P.append(data.oMf[fid].translation.copy())
        R.append(data.oMf[fid].rotation.copy())
    _write_targets(tmp_path / "t.csv", np.array(P), np.array(R), at + 0.02, robot.joint_names)
    assert main(["plan", "ur10", "-n", "12", "--marker", "1=tool0", "--targets",
                 str(tmp_path / "t.csv"), "--candidates", "250", "--no-collisions", "--quiet",
                 "-o", str(tmp_path / "plan.csv")]) == 0
    out = capsys.readouterr().out
    assert "criterion I" in out and "15 given configurations" in out


def _dock_truth(tmp_path, rng):
    robot = kp.load_robot("docking_pus")
    path = tmp_path / "dock_true.urdf"
    path.write_text(perturbed_urdf(robot.urdf_xml, rng, loop_frames=True))
    true = kp.load_robot(path)
    return robot, true.closed_loop()


def test_docking_pus_compensation(tmp_path):
    """docking_pus, every joint origin and loop frame moved (1 mm / 0.1 deg; the truth a
    perturbed description, its loops closed at the strokes), 49 poses (20 um, 0.005 deg),
    full model: the 13 targets within seed 004's 0.25 mm / 0.02 deg per axis."""
    rng = np.random.default_rng(4)
    robot, tcl = _dock_truth(tmp_path, rng)
    fid = tcl.model.getFrameId("platform")
    td = tcl.model.createData()
    Bd = pin.SE3(pin.exp3(np.array([0.1, -0.2, 0.3])), np.array([0.8, -0.3, 0.5]))
    noise = (20e-6, np.deg2rad(0.005))

    def tool(a, noisy):
        P, R = [], []
        for ai in a:
            tcl.q = tcl.q_reference.copy()
            pin.framesForwardKinematics(tcl.model, td, tcl.solve(ai))
            T = Bd * td.oMf[fid] * M
            P.append(T.translation + (rng.normal(0, noise[0], 3) if noisy else 0))
            R.append(T.rotation @ (pin.exp3(rng.normal(0, noise[1], 3)) if noisy else np.eye(3)))
        return np.array(P), np.array(R)

    a = robot.kinematics.sample(49, rng)
    P, R = tool(a, True)
    meas = kp.from_arrays(robot.reading_names, a, {1: {"frame": "platform", "position": P,
                                                      "rotation": R}})
    res = kp.calibrate(robot, meas, params="full")
    at = robot.kinematics.sample(13, np.random.default_rng(40))
    Pt, Rt = tool(at, False)
    comp = kp.compensate(res, kp.Targets(Pt, Rt))
    Pa, Ra = tool(comp.q, False)
    e_p = np.abs(Pa - Pt).max()
    e_o = max(np.abs(pin.log3(x.T @ y)).max() for x, y in zip(Rt, Ra, strict=True))
    Pn, _ = tool(comp.nominal_q, False)
    print(f"docking_pus full: max per axis {e_p * 1e3:.4f} mm, {np.rad2deg(e_o):.4f} deg; "
          f"nominal {np.abs(Pn - Pt).max() * 1e3:.3f} mm")
    assert e_p < 0.25e-3 and e_o < np.deg2rad(0.02)
    assert np.abs(Pn - Pt).max() > 4 * e_p


def test_docking_pus_closed_form_strokes():
    """The physical model (seed 004's 60 parameters, +-1 mm / +-0.1 deg uniform, 49 poses):
    strokes from the PUS closed form on the calibrated geometry; the true robot's loops
    closed at them (Pinocchio's constraint models) put the platform on the targets."""
    robot = kp.load_robot("docking_pus")
    noise = (20e-6, np.deg2rad(0.005))
    sim = kp.simulate(robot, 49, {1: "platform"}, params="physical", noise=noise,
                      tolerance=(1e-3, np.deg2rad(0.1)), draw="uniform", seed=0)
    res = kp.calibrate(robot, sim.measurements, params="physical")
    # the truth's targets: platform poses in the workspace at sampled strokes
    at = robot.kinematics.sample(13, np.random.default_rng(7))
    tgt = kp.simulate(robot, 13, {1: "platform"}, params="physical", errors=sim.truth,
                      base=sim.base, marker_placements=sim.markers, noise=(1e-15, 1e-15), q=at)
    m = tgt.measurements.markers[0]
    comp = kp.compensate(res, kp.Targets(m.position, m.rotation))
    assert "closed form" in comp.method and comp.iterations.max() == 0
    att = kp.simulate(robot, 13, {1: "platform"}, params="physical", errors=sim.truth,
                      base=sim.base, marker_placements=sim.markers, noise=(1e-15, 1e-15),
                      q=comp.q).measurements.markers[0]
    e_p = np.abs(att.position - m.position).max()
    e_o = max(np.abs(pin.log3(x.T @ y)).max() for x,
              y in zip(m.rotation, att.rotation, strict=True))
    print(f"docking_pus physical, closed form: max per axis {e_p * 1e3:.4f} mm, "
          f"{np.rad2deg(e_o):.4f} deg")
    assert e_p < 0.25e-3 and e_o < np.deg2rad(0.02)


def test_hybrid5dof_through_its_loops():
    """hybrid5dof (5 readings, loops closed numerically; seed 002's physical parameters
    perturbed by their tolerances, 40 poses): position targets reached through its loops;
    a 6-D pose it cannot reach with 5 readings is refused by its row, with the reason."""
    robot = kp.load_robot("hybrid5dof")
    noise = (20e-6, np.deg2rad(0.005))
    sim = kp.simulate(robot, 40, {1: "tool"}, params="physical", noise=noise, seed=0)
    res = kp.calibrate(robot, sim.measurements, params="physical")
    at = robot.kinematics.sample(4, np.random.default_rng(3))

    def tool(q):
        return kp.simulate(robot, len(q), {1: "tool"}, params="physical", errors=sim.truth,
                           base=sim.base, marker_placements=sim.markers, noise=(1e-15, 1e-15),
                           q=q).measurements.markers[0]
    tg = tool(at)
    comp = kp.compensate(res, kp.Targets(tg.position, None, at + 0.05))
    e = np.abs(tool(comp.q).position - tg.position).max()
    before = np.abs(tool(comp.nominal_q).position - tg.position).max()
    print(f"hybrid5dof: max per axis {e * 1e3:.4f} mm, nominal {before * 1e3:.3f} mm")
    assert e < 0.05e-3 and before > 10 * e
    with pytest.raises(kp.KincalError, match="row 1: unreachable.*5 readings do not reach"):
        kp.compensate(res, kp.Targets(tg.position[:1], tg.rotation[:1], at[:1] + 0.05))
