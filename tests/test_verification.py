"""Accuracy as commanded against attained (``kincal verify``, ISO 9283), and the simulated
confirmatory experiment (``kincal simulate --commands``).

The ISO figures are held to values computed by hand on tiny data; the end-to-end test's
truth is a perturbed URDF measured by plain Pinocchio (tests/oracle.py), its IK is the
test's own (damped least squares in plain Pinocchio), its CSVs are written with Python's csv
and scipy's Euler angles, and its expected figures come from numpy and scipy on the same
arrays, not from kincal_pin.
"""

import csv
import json
import math

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

import kincal_pin as kp
from kincal_pin.cli import main
from kincal_pin.verification import accuracy, improvement, pose_figures

from oracle import perturbed_urdf


def Rz(t):
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def Rx(t):
    c, s = math.cos(t), math.sin(t)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


# ---------------------------------------------------------------- the ISO 9283 formulas


def test_pose_figures_by_hand():
    """Three repeats of one pose, every figure computed by hand."""
    cmd = np.array([0.0, 0.0, 0.0])
    att = np.array([[1.0, 0, 0], [3.0, 0, 0], [2.0, 3.0, 0]])
    Rc = Rx(0.5)  # the errors are rotations about the frame's z, whatever the commanded R
    Ra = np.array([Rz(t) @ Rc for t in (0.01, 0.03, 0.02)])
    f = pose_figures("p", cmd, att, Rc, Ra)
    # barycentre (2, 1, 0): AP = (2, 1, 0), AP_p = sqrt(5)
    assert f.mean_error == pytest.approx([2.0, 1.0, 0.0], abs=1e-15)
    assert f.ap_p == pytest.approx(math.sqrt(5), rel=1e-15)
    # l_j = |(-1,-1,0)|, |(1,-1,0)|, |(0,2,0)| = sqrt2, sqrt2, 2
    ls = [math.sqrt(2), math.sqrt(2), 2.0]
    lbar = sum(ls) / 3
    S = math.sqrt(sum((v - lbar) ** 2 for v in ls) / 2)
    assert f.rp_l == pytest.approx(lbar + 3 * S, rel=1e-14)
    # per axis: S_x of (1, 3, 2) = 1, S_y of (0, 0, 3) = sqrt(3), S_z = 0
    assert f.three_sigma == pytest.approx([3.0, 3 * math.sqrt(3), 0.0], abs=1e-14)
    # orientation: rz = 0.01, 0.03, 0.02 -> AP_c = 0.02, S_c = 0.01, RP_c = 0.03
    assert f.mean_error_rot == pytest.approx([0, 0, 0.02], abs=1e-14)
    assert f.three_sigma_rot == pytest.approx([0, 0, 0.03], abs=1e-13)
    with pytest.raises(ValueError, match="RP needs"):
        pose_figures("q", cmd, att[:1])


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 7))
def test_figures_do_not_depend_on_the_frame(seed, n):
    """AP_p, RP_l and the orientation errors' sizes are the same in any frame: the pose and
    its repeats moved by one rigid transform G change none of them (the rotation errors turn
    with G: log3(G R_j (G R_c)^T) = G log3(R_j R_c^T))."""
    rng = np.random.default_rng(seed)
    cmd = rng.normal(size=3)
    att = cmd + rng.normal(0, 1e-3, (n, 3)) + rng.normal(0, 1e-3, 3)
    Rc = pin.exp3(rng.normal(size=3))
    Ra = np.array([pin.exp3(rng.normal(0, 1e-3, 3)) @ Rc for _ in range(n)])
    G = pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(size=3))
    f = pose_figures("p", cmd, att, Rc, Ra)
    g = pose_figures("p", G.act(cmd), att @ G.rotation.T + G.translation, G.rotation @ Rc,
                     G.rotation[None] @ Ra)
    assert g.ap_p == pytest.approx(f.ap_p, rel=1e-9, abs=1e-15)
    assert g.rp_l == pytest.approx(f.rp_l, rel=1e-9, abs=1e-15)
    assert g.mean_error_rot == pytest.approx(G.rotation @ f.mean_error_rot, abs=1e-12)


def test_table_iii_pooled_and_improvement_by_hand():
    """Seed 004's Table III: per axis mean ± 3σ over every measurement of every pose, and
    the improvement 1 - 3σ_after / 3σ_before."""
    cmd = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    before = np.array([[0.1, 0, 0], [-0.1, 0, 0], [1.3, 0, 0], [1.1, 0, 0]])
    after = np.array([[0.01, 0, 0], [-0.01, 0, 0], [1.03, 0, 0], [1.01, 0, 0]])
    groups = [np.array([0, 1]), np.array([2, 3])]
    b = accuracy(["a", "b"], cmd, None, groups, before, None)
    a = accuracy(["a", "b"], cmd, None, groups, after, None)
    # x errors before: 0.1, -0.1, 0.3, 0.1: mean 0.1, S = sqrt((0 + .04 + .04 + 0) / 3)
    assert b.axes["x"].mean == pytest.approx(0.1, abs=1e-15)
    assert b.axes["x"].three_sigma == pytest.approx(3 * math.sqrt(0.08 / 3), rel=1e-12)
    assert a.axes["x"].three_sigma == pytest.approx(3 * math.sqrt(0.0008 / 3), rel=1e-12)
    assert improvement(b, a)["x"] == pytest.approx(0.9, rel=1e-12)  # 1 - 0.01/0.1
    assert [p.ap_p for p in b.poses] == pytest.approx([0.0, 0.2], abs=1e-15)
    assert "rx" not in a.axes and b.n_measurements == 4


# ---------------------------------------------------------------- the CSV files and the CLI


def _write(path, header, rows, comment=None):
    with open(path, "w", newline="") as fh:
        if comment:
            fh.write(comment + "\n")
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)
    return str(path)


@pytest.fixture(scope="module")
def ur10_result(tmp_path_factory):
    """A UR10 result file (a small frames-only calibration: only its robot and base are read)."""
    tmp = tmp_path_factory.mktemp("verify")
    robot = kp.load_robot("ur10")
    sim = kp.simulate(robot, 12, {1: "tool0"}, seed=3)
    res = kp.calibrate(robot, sim.measurements, params="frames")
    path = tmp / "r.json"
    res.to_json(path)
    return path


def _small_files(tmp, mm_targets=False):
    """Two targets, each attained three times, in millimetres and degrees."""
    t = _write(tmp / "t.csv", ["pose", "x_mm", "y_mm", "z_mm", "roll_deg", "pitch_deg",
                               "yaw_deg"],
               [["A", 100, 0, 0, 0, 0, 0], ["B", 0, 200, 0, 0, 0, 90]])
    rows = [["A", "compensated", 100.1, 0, 0, 0, 0, 0.01],
            ["A", "compensated", 99.9, 0, 0, 0, 0, 0.03],
            ["A", "compensated", 100.0, 0.3, 0, 0, 0, 0.02],
            ["B", "compensated", 0, 200, 0.2, 0, 0, 90],
            ["B", "compensated", 0, 200, 0.4, 0, 0, 90],
            ["A", "nominal", 101, 0, 0, 0, 0, 0], ["A", "nominal", 103, 0, 0, 0, 0, 0],
            ["B", "nominal", 0, 198, 0, 0, 0, 90], ["B", "nominal", 0, 196, 0, 0, 0, 90]]
    a = _write(tmp / "a.csv", ["pose", "commands", "x_mm", "y_mm", "z_mm", "roll_deg",
                               "pitch_deg", "yaw_deg"], rows)
    return t, a


def test_verify_cli_units_and_outputs(ur10_result, tmp_path, capsys):
    t, a = _small_files(tmp_path)
    outs = [tmp_path / f"rep.{s}" for s in ("txt", "html", "md", "json")]
    argv = ["verify", str(ur10_result), a, "--targets", t]
    for o in outs:
        argv += ["-o", str(o)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "Table III" in text and "Table IV (compensated commands)" in text
    d = json.loads(outs[3].read_text())
    A = d["after"]["poses"][0]
    # pose A after: x 100.1, 99.9, 100.0 mm -> mean 100.0, AP_x 0; y 0, 0, 0.3 -> AP_y 0.1 mm
    assert A["AP_m"]["x"] == pytest.approx(0.0, abs=1e-12)
    assert A["AP_m"]["y"] == pytest.approx(1e-4, rel=1e-9)
    assert A["AP_rad"]["rz"] == pytest.approx(np.deg2rad(0.02), rel=1e-9)
    assert A["RP_rad"]["rz"] == pytest.approx(3 * np.deg2rad(0.01), rel=1e-9)
    Bb = d["before"]["poses"][1]
    assert Bb["AP_p_m"] == pytest.approx(3e-3, rel=1e-9) and Bb["n"] == 2
    # the improvement of x: 1 - 3σ_after / 3σ_before, the x errors of every row
    ex_b = np.array([1, 3, 0, 0]) * 1e-3
    ex_a = np.array([0.1, -0.1, 0, 0, 0]) * 1e-3
    assert d["improvement"]["x"] == pytest.approx(1 - np.std(ex_a, ddof=1) / np.std(ex_b, ddof=1))
    assert (tmp_path / "rep_plots" / "verify_axes.png").stat().st_size > 1000
    assert "<table>" in outs[1].read_text() and "data:image/png;base64" in outs[1].read_text()
    assert "| pose |" in outs[2].read_text() and "Table III" in outs[0].read_text()


BAD = {
    "unknown pose": (lambda a: a.replace("B,compensated,0,200,0.2", "Z,compensated,0,200,0.2"),
                     "a.csv, row 5, column 'pose': pose 'Z' is not a target"),
    "one repeat": (lambda a: a.replace("B,compensated,0,200,0.4,0,0,90\n", ""),
                   "a.csv, row 5, column 'pose': pose 'B' was attained once"),
    "no attained rows": (lambda a: "\n".join(ln for ln in a.splitlines()
                                             if not ln.startswith("B,compensated")) + "\n",
                         "t.csv, row 3, column 'pose': pose 'B' has no attained row"),
    "bad cell": (lambda a: a.replace("99.9", "9x9"), "a.csv, row 3, column 'x_mm': '9x9' is not"),
    "underscore": (lambda a: a.replace("99.9", "9_9.9"),
                   "a.csv, row 3, column 'x_mm': '9_9.9' is not a number"),
    "too big": (lambda a: a.replace("99.9", "1e12"),
                "a.csv, row 3, column 'x_mm': 1e+09 is beyond any physical value"),
    "short row": (lambda a: a.replace("99.9,0,0,0,0,0.03", "99.9,0,0,0,0"),
                  "a.csv, row 3: 7 cells for 8 header columns"),
    "no unit": (lambda a: a.replace("x_mm", "x"), "a.csv, row 1, column 'x': a pose column needs"),
    "bad commands": (lambda a: a.replace("A,nominal,103", "A,nominel,103"),
                     "a.csv, row 8, column 'commands': 'nominel'"),
    "another robot": (lambda a: "# robot: docking_pus\n" + a,
                      "a.csv, row 1: '# robot: docking_pus': these poses are of another robot "
                      "than ur10"),
    "another robot's joints": (lambda a: a.replace("pose,commands", "pose,slider_joint_1,commands")
                               .replace("compensated,", "1,compensated,").replace("nominal,",
                                                                                  "1,nominal,"),
                               "'slider_joint_1'"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_verify_bad_inputs_one_error_nothing_written(ur10_result, tmp_path, capsys, case):
    t, a = _small_files(tmp_path)
    edit, expected = BAD[case]
    (tmp_path / "a.csv").write_text(edit((tmp_path / "a.csv").read_text()))
    out = tmp_path / "rep.json"
    md = tmp_path / "rep.md"
    assert main(["verify", str(ur10_result), a, "--targets", t, "-o", str(out),
                 "-o", str(md)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("kincal: error: "), err
    assert expected in err[0], err[0]
    assert not out.exists() and not md.exists() and not (tmp_path / "rep_plots").exists()


def test_verify_refuses_duplicate_target_and_output_over_input(ur10_result, tmp_path, capsys):
    t, a = _small_files(tmp_path)
    assert main(["verify", str(ur10_result), a, "--targets", t, "-o", str(ur10_result)]) == 2
    assert "is an input" in capsys.readouterr().err
    (tmp_path / "t.csv").write_text((tmp_path / "t.csv").read_text() + "A,1,2,3,0,0,0\n")
    assert main(["verify", str(ur10_result), a, "--targets", t]) == 2
    err = capsys.readouterr().err
    assert "t.csv, row 4, column 'pose': pose 'A' appears twice" in err


# ---------------------------------------------------------------- the simulated experiment


@pytest.mark.parametrize("name,link", [("docking_pus", "platform"), ("hybrid5dof", "tool")])
def test_simulate_attained_closed_loops(name, link):
    """Commands on a closed-loop robot (actuator strokes for docking_pus): without noise
    the repeats coincide with the true robot's poses, and the nominal commands miss their
    nominal targets by the size of the injected errors."""
    from kincal_pin.simulate import simulate_attained
    robot = kp.load_robot(name)
    sim = kp.simulate(robot, 4, {1: link}, seed=0)
    q = sim.measurements.q
    exact = simulate_attained(robot, q, sim, repeats=2, repeatability=(0, 0), noise=(0, 0))
    p_true = sim.measurements.markers[0].position  # (noisy by 50 µm: the truth's noise)
    assert np.abs(exact.position[::2] - exact.position[1::2]).max() < 1e-12  # (loops: round-off)
    assert np.abs(exact.position[::2] - p_true).max() < 6 * 50e-6
    assert exact.robot == name and exact.q.shape == (8, len(robot.reading_names))
    noisy = simulate_attained(robot, q, sim, repeats=5, seed=1)
    spread = np.linalg.norm(noisy.position - np.repeat(exact.position[::2], 5, axis=0), axis=1)
    assert 20e-6 < np.median(spread) < 400e-6  # noise 50 µm per axis + the joints' spread
    nominal = kp.simulate(robot, 4, {1: link}, q=q, errors={}, base=sim.base,
                          marker_placements=sim.markers, noise=(0, 0))
    miss = np.linalg.norm(exact.position[::2] - nominal.measurements.markers[0].position, axis=1)
    print(name, "nominal commands miss by [mm]", np.round(1e3 * miss, 3))
    assert np.all(miss > 2e-4) and np.all(miss < 0.1)


def _tool_ik(model, fid, T_target, q0, iters=200):
    """Damped least squares on plain Pinocchio: q with oMf[fid] = T_target (world frame)."""
    data = model.createData()
    q = q0.copy()
    for _ in range(iters):
        pin.framesForwardKinematics(model, data, q)
        dM = T_target.actInv(data.oMf[fid])
        e = pin.log6(dM).vector
        if np.linalg.norm(e) < 1e-12:
            break
        J = pin.Jlog6(dM) @ pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL)
        q = q - J.T @ np.linalg.solve(J @ J.T + 1e-12 * np.eye(6), e)
    assert np.linalg.norm(e) < 1e-10
    return q


def test_end_to_end_against_plain_pinocchio(tmp_path, capsys):
    """UR10 truth as a perturbed URDF: calibrate on 60 poses measured by plain Pinocchio;
    command 8 new targets with the nominal model's IK (before) and with the calibrated
    URDF's (after, the test's own IK), the true robot reaching each 5 times (joint
    repeatability + measurement noise); kincal verify's figures equal numpy's on the same
    arrays, the nominal commands miss by the size of the injected errors, the compensated
    ones by the noise."""
    rng = np.random.default_rng(22)
    nominal = kp.load_robot("ur10")
    joints = nominal.joint_names
    (tmp_path / "true.urdf").write_text(perturbed_urdf(nominal.urdf_xml, rng))
    true = pin.buildModelFromUrdf(str(tmp_path / "true.urdf"))
    tdata = true.createData()
    B = pin.SE3(pin.exp3(np.array([0.2, -0.1, 0.4])), np.array([1.2, -0.4, 0.3]))
    M = pin.SE3(pin.exp3(np.array([0.1, 0.3, -0.2])), np.array([0.03, -0.02, 0.05]))
    noise, sq = (50e-6, np.deg2rad(0.01)), np.deg2rad(0.002)
    lo, hi = nominal.joint_limits()
    fid = true.getFrameId("tool0")

    def measure(q):
        pin.framesForwardKinematics(true, tdata, q)
        T = B * tdata.oMf[fid] * M
        return (T.translation + rng.normal(0, noise[0], 3),
                T.rotation @ pin.exp3(rng.normal(0, noise[1], 3)))

    def zyx(R):  # roll, pitch, yaw [rad] of R = Rz(yaw) Ry(pitch) Rx(roll)
        y, p, r = Rotation.from_matrix(R).as_euler("ZYX")
        return [r, p, y]

    qs = rng.uniform(lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo), (60, 6))
    rows = [[*P, *zyx(R), *q] for q in qs for P, R in [measure(q)]]
    _write(tmp_path / "train.csv", ["x1", "y1", "z1", "phix1", "phiy1", "phiz1", *joints], rows)
    assert main(["calibrate", "ur10", str(tmp_path / "train.csv"), "--marker", "1=tool0",
                 "--params", "full", "--quiet", "--json", str(tmp_path / "r.json"),
                 "--export-urdf", str(tmp_path / "cal.urdf")]) == 0
    d = json.loads((tmp_path / "r.json").read_text())
    capsys.readouterr()

    # targets: tool poses in the sensor frame, where random configurations clear of the
    # singularities (stretched elbow, aligned wrist) put them
    qt = []
    while len(qt) < 8:
        q = rng.uniform(lo + 0.2 * (hi - lo), hi - 0.2 * (hi - lo))
        J = pin.computeFrameJacobian(true, tdata, q, fid, pin.LOCAL)
        if np.linalg.svd(J, compute_uv=False)[-1] > 0.1:
            qt.append(q)
    targets = []
    for q in qt:
        pin.framesForwardKinematics(true, tdata, q)
        targets.append(B * tdata.oMf[fid] * M)
    # nominal commands: the nominal model with the frames-only fit's base and marker
    def se3(v):
        H = np.array(v["matrix"])
        return pin.SE3(H[:3, :3], H[:3, 3])
    nom = nominal.model.copy()
    Bn, Mn = se3(d["frames_only"]["base_in_sensor"]), se3(d["frames_only"]["marker_on_link"]["1"])
    f0 = nom.getFrameId("tool0")
    ft = nom.addFrame(pin.Frame("tool", nom.frames[f0].parentJoint, f0,
                                nom.frames[f0].placement * Mn, pin.FrameType.OP_FRAME))
    q_before = [_tool_ik(nom, ft, Bn.inverse() * T, q) for T, q in zip(targets, qt, strict=False)]
    # compensated commands: the calibrated URDF's sensor and marker frames
    cal = pin.buildModelFromUrdf(str(tmp_path / "cal.urdf"))
    cdata = cal.createData()
    pin.framesForwardKinematics(cal, cdata, pin.neutral(cal))
    S = cdata.oMf[cal.getFrameId("kincal_sensor")]
    q_after = [_tool_ik(cal, cal.getFrameId("kincal_marker1"), S * T, q)
               for T, q in zip(targets, q_before, strict=False)]

    _write(tmp_path / "targets.csv", ["pose", "x_m", "y_m", "z_m", "roll_rad", "pitch_rad",
                                      "yaw_rad"],
           [[f"T{i}", *T.translation, *zyx(T.rotation)] for i, T in enumerate(targets)])
    arrays = {}
    for which, cmds in (("before", q_before), ("after", q_after)):
        P, R, rows = [], [], []
        for i, q in enumerate(cmds):
            for _ in range(5):
                p, r = measure(q + rng.normal(0, sq, 6))
                P.append(p)
                R.append(r)
                rows.append([f"T{i}", *(1e3 * p), *np.rad2deg(zyx(r)), *q])
        arrays[which] = (np.array(P).reshape(8, 5, 3), np.array(R).reshape(8, 5, 3, 3))
        _write(tmp_path / f"{which}.csv", ["pose", "x_mm", "y_mm", "z_mm", "roll_deg",
                                           "pitch_deg", "yaw_deg", *joints], rows,
               comment="# robot: ur10")
    out = tmp_path / "rep.json"
    assert main(["verify", str(tmp_path / "r.json"), str(tmp_path / "after.csv"),
                 "--targets", str(tmp_path / "targets.csv"), "--before",
                 str(tmp_path / "before.csv"), "-o", str(out)]) == 0
    print(capsys.readouterr().out)
    rep = json.loads(out.read_text())

    Pc = np.array([T.translation for T in targets])
    Rc = np.array([T.rotation for T in targets])
    for which in ("before", "after"):
        P, R = arrays[which]
        bary = P.mean(axis=1)
        ap = bary - Pc
        dist = np.linalg.norm(P - bary[:, None], axis=2)
        rp = dist.mean(axis=1) + 3 * dist.std(axis=1, ddof=1)
        rv = np.array([[Rotation.from_matrix(R[i, j] @ Rc[i].T).as_rotvec() for j in range(5)]
                       for i in range(8)])
        got = rep[which]["poses"]
        for i in range(8):
            assert [got[i]["AP_m"][a] for a in "xyz"] == pytest.approx(ap[i], abs=1e-9)
            assert got[i]["AP_p_m"] == pytest.approx(np.linalg.norm(ap[i]), abs=1e-9)
            assert got[i]["RP_l_m"] == pytest.approx(rp[i], abs=1e-9)
            assert [got[i]["AP_rad"][a] for a in ("rx", "ry", "rz")] == pytest.approx(
                rv[i].mean(axis=0), abs=1e-9)
            assert [got[i]["RP_rad"][a] for a in ("rx", "ry", "rz")] == pytest.approx(
                3 * rv[i].std(axis=0, ddof=1), abs=1e-9)
        e = (P - Pc[:, None]).reshape(-1, 3)
        for j, a in enumerate("xyz"):
            assert rep[which]["axes"][a]["mean_m"] == pytest.approx(e[:, j].mean(), abs=1e-9)
            assert rep[which]["axes"][a]["three_sigma_m"] == pytest.approx(
                3 * e[:, j].std(ddof=1), abs=1e-9)
    before, after = rep["before"], rep["after"]
    print("AP_p mean before", before["AP_p_mean_m"], "after", after["AP_p_mean_m"],
          "RP_l max after", after["RP_l_max_m"], "improvement", rep["improvement"])
    # the nominal commands miss by the injected errors' size (1 mm, 0.1 deg per joint
    # origin component: a few mm at the tool), the compensated ones by the noise
    assert 1e-3 < before["AP_p_mean_m"] < 20e-3
    assert after["AP_p_mean_m"] < 0.1e-3 and after["AP_p_max_m"] < 0.2e-3
    assert before["AP_p_mean_m"] > 10 * after["AP_p_mean_m"]
    assert all(v > 0.8 for v in rep["improvement"].values())


def test_simulate_commands_cli_docking_pus(tmp_path, capsys):
    """kincal simulate --commands on docking_pus (actuator strokes as commands): the repeats,
    the robot comment and the commands written; a truth of another robot, or commands of
    another robot, end in one error line and write nothing."""
    from kincal_pin.verification import read_pose_table
    assert main(["simulate", "docking_pus", "-n", "3", "-o", str(tmp_path / "m.csv"),
                 "--truth", str(tmp_path / "truth.json")]) == 0
    robot = kp.load_robot("docking_pus")
    q = robot.kinematics.sample(4, np.random.default_rng(2))
    _write(tmp_path / "c.csv", ["pose", *robot.reading_names],
           [[f"P{i}", *qi] for i, qi in enumerate(q)])
    out = tmp_path / "att.csv"
    assert main(["simulate", "docking_pus", "--commands", str(tmp_path / "c.csv"),
                 "--from-truth", str(tmp_path / "truth.json"), "--repeats", "3",
                 "-o", str(out)]) == 0
    capsys.readouterr()
    t = read_pose_table(out, "attained", robot.reading_names, "docking_pus")
    assert t.robot == "docking_pus" and len(t) == 12 and list(t.repeat[:3]) == [1, 2, 3]
    assert t.pose[:4] == ["P0", "P0", "P0", "P1"] and np.allclose(t.q[::3], q, atol=1e-15)
    # the truth of docking_pus on the UR10: its errors are not the UR10's parameters
    bad = tmp_path / "bad.csv"
    ur = kp.load_robot("ur10")
    _write(tmp_path / "cu.csv", ["pose", *ur.reading_names], [["A", *np.zeros(6)]])
    assert main(["simulate", "ur10", "--commands", str(tmp_path / "cu.csv"), "--from-truth",
                 str(tmp_path / "truth.json"), "--marker", "1=tool0", "-o", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is not a parameter of the 'full' model of ur10" in err[0], err
    # commands of the UR10 for docking_pus
    assert main(["simulate", "docking_pus", "--commands", str(tmp_path / "cu.csv"),
                 "--from-truth", str(tmp_path / "truth.json"), "-o", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'shoulder_pan_joint'" in err[0] and "cu.csv" in err[0], err
    # a truth file with a bad entry
    d = json.loads((tmp_path / "truth.json").read_text())
    d["base_in_sensor"]["matrix"][0][0] = "1"
    (tmp_path / "bad_truth.json").write_text(json.dumps(d))
    assert main(["simulate", "docking_pus", "--commands", str(tmp_path / "c.csv"),
                 "--from-truth", str(tmp_path / "bad_truth.json"), "-o", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"kincal: error: {tmp_path / 'bad_truth.json'}: key 'base_in_sensor.matrix':"
                   " not a finite number"], err
    # strokes the legs cannot reach: refused by the pose's id
    _write(tmp_path / "far.csv", ["pose", *robot.reading_names],
           [["near", *q[0]], ["far", 5, 5, 5, 0, 0, 0]])
    assert main(["simulate", "docking_pus", "--commands", str(tmp_path / "far.csv"),
                 "--from-truth", str(tmp_path / "truth.json"), "-o", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("kincal: error: ") and "pose 'far'" in err[-1], err
    assert not bad.exists()


def test_targets_in_the_base_frame():
    """frame="base": the attained poses (sensor frame) are mapped by the result's base."""
    from kincal_pin.result import se3_dict
    from kincal_pin.verification import PoseTable, verify
    B = pin.SE3(pin.exp3(np.array([0.3, -0.2, 0.1])), np.array([1.0, 2.0, 0.5]))
    T = [pin.SE3(pin.exp3(np.array([0.1 * i, 0.2, -0.1])), np.array([0.5, 0.1 * i, 0.3]))
         for i in range(2)]
    rpy = lambda R: Rotation.from_matrix(R).as_euler("ZYX")[::-1]  # noqa: E731
    targets = PoseTable("t", ["a", "b"], np.array([t.translation for t in T]),
                        np.array([rpy(t.rotation) for t in T]))
    # attained, in the sensor frame: 1 mm along the base's x from the target, twice
    att_T = [B * pin.SE3(np.eye(3), np.array([1e-3, s, 0])) * t for t in T for s in (0, 2e-4)]
    att = PoseTable("a", ["a", "a", "b", "b"], np.array([x.translation for x in att_T]),
                    np.array([rpy(x.rotation) for x in att_T]))
    d = {"robot": {"name": "r"}, "data": {"train": {"joint_names": []}},
         "base_in_sensor": se3_dict(B)}
    v = verify(d, targets, att, frame="base")
    for p in v.after.poses:
        assert p.mean_error == pytest.approx([1e-3, 1e-4, 0], abs=1e-12)
        assert p.mean_error_rot == pytest.approx([0, 0, 0], abs=1e-12)
    w = verify(d, targets, att, frame="sensor")  # the same poses taken as sensor-frame ones
    assert w.after.poses[0].ap_p > 0.1


def test_targets_as_kincal_compensate_reads_them(tmp_path):
    """A targets file without a pose column names its targets by their rows (as
    compensate's commands do, in their ``row`` column); a quaternion is an orientation."""
    from kincal_pin.verification import read_commands, read_pose_table, verify
    robot = kp.load_robot("ur10")
    R = Rotation.from_euler("ZYX", [0.3, -0.2, 0.1])  # yaw, pitch, roll
    x, y, z, w = R.as_quat()
    t = _write(tmp_path / "t.csv", ["name", "x_m", "y_m", "z_m", "qw", "qx", "qy", "qz"],
               [["a", 0.5, 0, 0.2, w, x, y, z], ["b", 0.4, 0.1, 0.3, 1, 0, 0, 0]])
    targets = read_pose_table(t, "targets")
    assert targets.pose == ["2", "3"]
    assert targets.rpy[0] == pytest.approx([0.1, -0.2, 0.3], abs=1e-12)
    c = _write(tmp_path / "c.csv", ["row", *robot.reading_names, "residual_position_m"],
               [[2, *np.zeros(6), 0], [3, *np.ones(6), 0]])
    assert read_commands(c, robot.reading_names, "ur10")[0] == ["2", "3"]
    a = _write(tmp_path / "a.csv", ["pose", "x_mm", "y_mm", "z_mm", "roll_rad", "pitch_rad",
                                    "yaw_rad"],
               [[2, 500.2, 0, 200, 0.1, -0.2, 0.3], [2, 500.4, 0, 200, 0.1, -0.2, 0.3],
                [3, 400, 100, 300, 0, 0, 0], [3, 400, 100, 300, 0, 0, 0]])
    d = {"robot": {"name": "ur10"}, "data": {"train": {"joint_names": robot.reading_names}}}
    v = verify(d, targets, a)
    assert v.after.poses[0].mean_error == pytest.approx([3e-4, 0, 0], abs=1e-12)
    assert v.after.poses[0].mean_error_rot == pytest.approx([0, 0, 0], abs=1e-9)
    (tmp_path / "t2.csv").write_text("x_m,y_m,z_m,qw,qx,qy,qz\n0,0,0,1,0,0,0.1\n")
    with pytest.raises(kp.MeasurementError, match="row 2, column 'qw': the quaternion's norm"):
        read_pose_table(tmp_path / "t2.csv", "targets")
