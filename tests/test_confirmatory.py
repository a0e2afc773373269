"""The confirmatory experiment end to end through the CLI (issue 22): kincal simulate
--truth -> calibrate -> compensate (compensated and nominal commands) -> simulate --commands
(the true robot moved to them, repeats measured) -> verify.

The chain's true robot is kincal's own truth file, so the test holds it to an independent
oracle first: the truth written as a URDF by hand (each joint origin composed with the
exponential of its twist, exp6 written out here; lxml, scipy's Euler angles) and moved by
plain Pinocchio; the targets are that oracle's tool poses, written with Python's csv. The
figures are read back from the report's JSON and the commands with Python's csv."""

import csv
import json

import numpy as np
import pinocchio as pin
import pytest
from lxml import etree
from scipy.spatial.transform import Rotation

import kincal_pin as kp
from kincal_pin.cli import main

NOISE = (50e-6, np.deg2rad(0.01))
REPEATS = 5


def _exp6(xi):
    """SE(3) exponential of the twist xi = (v, w) written out: R = exp([w]), t = V v."""
    v, w = np.asarray(xi[:3]), np.asarray(xi[3:])
    th = np.linalg.norm(w)
    W = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    if th < 1e-12:
        V = np.eye(3) + W / 2
    else:
        V = np.eye(3) + (1 - np.cos(th)) / th ** 2 * W + (th - np.sin(th)) / th ** 3 * W @ W
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(w).as_matrix()
    T[:3, 3] = V @ v
    return T


def truth_urdf(urdf_text: str, errors: dict) -> str:
    """The URDF with each joint's origin M0 replaced by M0 exp6(tx, ty, tz, rx, ry, rz)."""
    root = etree.fromstring(urdf_text.encode())
    for j in root.findall("joint"):
        name = j.get("name")
        if f"{name}.tx" not in errors:
            continue
        o = j.find("origin")
        xyz = np.array([float(v) for v in o.get("xyz", "0 0 0").split()])
        rpy = np.array([float(v) for v in o.get("rpy", "0 0 0").split()])
        T0 = np.eye(4)
        T0[:3, :3] = Rotation.from_euler("ZYX", rpy[::-1]).as_matrix()
        T0[:3, 3] = xyz
        T = T0 @ _exp6([errors[f"{name}.{a}"] for a in ("tx", "ty", "tz", "rx", "ry", "rz")])
        o.set("xyz", " ".join(repr(float(v)) for v in T[:3, 3]))
        o.set("rpy", " ".join(repr(float(v)) for v in
                              Rotation.from_matrix(T[:3, :3]).as_euler("ZYX")[::-1]))
    return etree.tostring(root).decode()


def _num(v):
    return repr(float(v))


def _matrix(v):
    H = np.array(v["matrix"], float)
    return pin.SE3(H[:3, :3], H[:3, 3])


def _rows(path):
    with open(path, newline="") as fh:
        lines = [ln for ln in fh if not ln.startswith("#")]
    return list(csv.DictReader(lines))


@pytest.fixture(scope="module")
def chain(tmp_path_factory):
    """The CLI chain on a UR10 (1 mm / 0.1 deg on every joint placement, 60 poses, 50 um /
    0.01 deg noise), 100 new targets, each commanded 5 times."""
    tmp = tmp_path_factory.mktemp("confirm")
    f = {k: str(tmp / k) for k in ("train.csv", "truth.json", "result.json", "targets.csv",
                                   "commands.csv", "nominal.csv", "after.csv", "before.csv",
                                   "exact.csv", "q.csv", "report.html", "report.json")}
    assert main(["simulate", "ur10", "-n", "60", "--marker", "1=tool0", "--seed", "11",
                 "-o", f["train.csv"], "--truth", f["truth.json"]]) == 0
    truth = json.loads((tmp / "truth.json").read_text())
    robot = kp.load_robot("ur10")
    joints = robot.reading_names
    # the oracle: the truth as a URDF, plain Pinocchio, the sensor's base and the marker
    model = pin.buildModelFromXML(truth_urdf(robot.urdf_xml, truth["errors"]))
    data = model.createData()
    fid = model.getFrameId("tool0")
    B, M = _matrix(truth["base_in_sensor"]), _matrix(truth["marker_on_link"]["1"])

    def tool(q):
        pin.framesForwardKinematics(model, data, q)
        return B * data.oMf[fid] * M

    rng = np.random.default_rng(5)
    lo, hi = robot.joint_limits()
    qt = rng.uniform(lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo), (100, 6))
    qt[:, 2] = rng.uniform(-2.8, 2.8, 100)  # the elbow within its +-pi limits
    T = [tool(q) for q in qt]
    seeds = qt + rng.normal(0, 0.05, qt.shape)
    with open(f["targets.csv"], "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["pose", "x_m", "y_m", "z_m", "roll_deg", "pitch_deg", "yaw_deg", *joints])
        for i, (t, s) in enumerate(zip(T, seeds, strict=True)):
            rpy = np.rad2deg(Rotation.from_matrix(t.rotation).as_euler("ZYX"))[::-1]
            w.writerow([f"T{i}", *map(_num, t.translation), *map(_num, rpy), *map(_num, s)])
    with open(f["q.csv"], "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["pose", *joints])
        w.writerows([[f"T{i}", *map(_num, q)] for i, q in enumerate(qt)])
    zero = ["--noise-mm", "0", "--noise-deg", "0", "--repeatability-deg", "0",
            "--repeatability-mm", "0"]
    assert main(["simulate", "ur10", "--commands", f["q.csv"], "--from-truth", f["truth.json"],
                 "--repeats", "1", "-o", f["exact.csv"], *zero]) == 0
    assert main(["calibrate", "ur10", f["train.csv"], "--marker", "1=tool0", "--params",
                 "full", "--quiet", "--json", f["result.json"]]) == 0
    assert main(["compensate", f["result.json"], f["targets.csv"], "-o", f["commands.csv"],
                 "--nominal-output", f["nominal.csv"]]) == 0
    still = ["--repeatability-deg", "0", "--repeatability-mm", "0"]
    for cmd, out, seed in (("commands.csv", "after.csv", "1"), ("nominal.csv", "before.csv", "2")):
        assert main(["simulate", "ur10", "--commands", f[cmd], "--from-truth", f["truth.json"],
                     "--repeats", str(REPEATS), "--seed", seed, "-o", f[out], *still]) == 0
    assert main(["verify", f["result.json"], f["after.csv"], "--before", f["before.csv"],
                 "--targets", f["targets.csv"], "-o", f["report.html"], "-o",
                 f["report.json"]]) == 0
    return {"f": f, "T": T, "truth": truth}


def test_the_truth_file_is_the_oracle_robot(chain):
    """kincal simulate --commands at zero noise puts the tool where plain Pinocchio on the
    hand-written truth URDF does (the truth's convention, M0 exp6(xi), checked)."""
    rows = _rows(chain["f"]["exact.csv"])
    assert [r["pose"] for r in rows] == [f"T{i}" for i in range(100)]
    for r, t in zip(rows, chain["T"], strict=True):
        p = np.array([float(r[k]) for k in ("x_m", "y_m", "z_m")])
        R = Rotation.from_euler("ZYX", [float(r[k]) for k in ("yaw_rad", "pitch_rad",
                                                              "roll_rad")]).as_matrix()
        assert np.linalg.norm(p - t.translation) < 1e-9
        assert np.linalg.norm(pin.log3(R.T @ t.rotation)) < 1e-9


def test_compensated_commands_reach_the_predicted_floor(chain, capsys):
    """Done when (issue 22): AP before >= 10x after; after within 1.2x of the floor set by
    compensate's predicted standard errors and the noise of the mean of 5 measurements."""
    f = chain["f"]
    cmds = _rows(f["commands.csv"])
    nominal = _rows(f["nominal.csv"])
    ids = [f"T{i}" for i in range(100)]
    assert [r["pose"] for r in cmds] == [r["pose"] for r in nominal] == ids
    assert [int(r["row"]) for r in cmds] == list(range(2, 102))
    se_p = np.array([float(r["predicted_position_se_m"]) for r in cmds])
    se_o = np.deg2rad([float(r["predicted_angle_se_deg"]) for r in cmds])
    rep = json.loads(open(f["report.json"]).read())
    html = open(f["report.html"]).read()
    assert "Table III" in html and "data:image/png;base64" in html
    ap = {k: np.array([p["AP_p_m"] for p in rep[k]["poses"]]) for k in ("before", "after")}
    ao = {k: np.array([np.linalg.norm([p["AP_rad"][a] for a in ("rx", "ry", "rz")])
                       for p in rep[k]["poses"]]) for k in ("before", "after")}
    rms = {k: np.sqrt(np.mean(v ** 2)) for k, v in ap.items()}
    rms_o = {k: np.sqrt(np.mean(v ** 2)) for k, v in ao.items()}
    floor_p = np.sqrt(np.mean(se_p ** 2) + 3 * NOISE[0] ** 2 / REPEATS)
    floor_o = np.sqrt(np.mean(se_o ** 2) + 3 * NOISE[1] ** 2 / REPEATS)
    with capsys.disabled():
        print(f"\nUR10 chain: AP_p RMS before {1e3 * rms['before']:.4f} mm, after "
              f"{1e3 * rms['after']:.4f} mm, floor {1e3 * floor_p:.4f} mm; orientation "
              f"before {np.rad2deg(rms_o['before']):.4f} deg, after "
              f"{np.rad2deg(rms_o['after']):.4f} deg, floor {np.rad2deg(floor_o):.4f} deg")
    assert rep["before"]["AP_p_mean_m"] >= 10 * rep["after"]["AP_p_mean_m"]
    assert rms["before"] >= 10 * rms["after"]
    assert floor_p / 1.2 <= rms["after"] <= 1.2 * floor_p
    assert floor_o / 1.2 <= rms_o["after"] <= 1.2 * floor_o
    # the attained poses are the oracle's targets' neighbours: ids paired, nothing dropped
    assert len(rep["after"]["poses"]) == len(rep["before"]["poses"]) == 100


def test_experiment_function_agrees(chain):
    """The library's confirmatory_experiment on the same settings lands in the same place:
    before >= 10x after, after within 1.2x of its floor."""
    from kincal_pin.verification import confirmatory_experiment
    e = confirmatory_experiment(kp.load_robot("ur10"), 60, 100, link="tool0",
                                repeatability=(0.0, 0.0), seed=4)
    (bp, _), (ap, aa) = e.ap_rms("before"), e.ap_rms("after")
    print(e.summary())
    assert bp >= 10 * ap
    assert e.floor["position_m"] / 1.2 <= ap <= 1.2 * e.floor["position_m"]
    assert e.floor["angle_rad"] / 1.2 <= aa <= 1.2 * e.floor["angle_rad"]


def test_seed004_confirmatory_reproduction_quick(tmp_path):
    """scripts/reproduce/seed004_confirm.py --quick: Tables III and IV beside the paper's,
    the Table IV verdict computed from the measured errors against its criterion."""
    import importlib.util
    from pathlib import Path
    path = Path(__file__).resolve().parents[1] / "scripts" / "reproduce" / "seed004_confirm.py"
    spec = importlib.util.spec_from_file_location("seed004_confirm", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main(["--quick", "--out", str(tmp_path)]) == 0
    text = (tmp_path / "seed004_confirm.md").read_text()
    assert "+0.2338" in text and "96.60 %" in text  # the paper's Table IV and III beside ours
    line = next(ln for ln in text.splitlines() if ln.startswith("- **Table IV"))
    worst = [float(v) for v in line.split("1 seed(s): [")[1].split("]")[0]
             .replace("|", ",").split(",")]
    holds = max(worst[:3]) < 0.25 and max(worst[3:]) < 0.02
    assert ("*holds in simulation*" if holds else "*does not hold in simulation*") in line
    assert max(worst[:3]) < 0.25  # the positions, far inside the paper's bound


def _one_error(capsys, *needles):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("kincal: error: "), err
    for n in needles:
        assert n in err[0], err
    return err[0]


def test_bad_inputs_along_the_chain(chain, tmp_path, capsys):
    """Each ends in one error line naming the file and row; neither output is written."""
    f = chain["f"]
    out, nom = tmp_path / "c.csv", tmp_path / "n.csv"
    lines = open(f["targets.csv"]).read().splitlines()
    cases = {
        # a target id twice: compensate's commands could not be paired with the attained rows
        "dup.csv": [lines[0], lines[1], lines[2].replace("T1,", "T0,", 1)],
        "empty_id.csv": [lines[0], lines[1], "," + lines[2].split(",", 1)[1]],
        "bad_cell.csv": [lines[0], lines[1], lines[2].replace(",", ",abc,", 1).replace(
            "T1,abc,", "T1,abc", 1)],
        # 3 m away: unreachable on either model
        "far.csv": [lines[0], lines[1], "T9," + ",".join(
            ["3.0", "3.0", "3.0"] + lines[2].split(",")[4:])],
    }
    rows = {"dup.csv": "row 3", "empty_id.csv": "row 3", "bad_cell.csv": "row 3",
            "far.csv": "row 3"}
    for name, text in cases.items():
        (tmp_path / name).write_text("\n".join(text) + "\n")
        assert main(["compensate", f["result.json"], str(tmp_path / name), "-o", str(out),
                     "--nominal-output", str(nom)]) == 2, name
        e = _one_error(capsys, f"{tmp_path / name}, {rows[name]}")
        if name == "far.csv":
            assert "unreachable" in e and "(target 'T9')" in e, e
        assert not out.exists() and not nom.exists(), name
    # the nominal output over an input: refused before any work
    assert main(["compensate", f["result.json"], f["targets.csv"], "-o", str(out),
                 "--nominal-output", f["targets.csv"]]) == 2
    _one_error(capsys, "--nominal-output")
    assert not out.exists()
    # commands of another robot (hybrid5dof's motors) for the UR10's true robot
    (tmp_path / "other.csv").write_text("pose,motor_1_joint,x\nA,0.1,0\n")
    att = tmp_path / "att.csv"
    assert main(["simulate", "ur10", "--commands", str(tmp_path / "other.csv"), "--from-truth",
                 f["truth.json"], "-o", str(att)]) == 2
    _one_error(capsys, "other.csv", "'motor_1_joint'")
    # attained rows of targets that are not these (line 8: the robot comment, the header,
    # T0's five repeats, then T1's first): verify names the row
    assert main(["verify", f["result.json"], f["after.csv"], "--targets",
                 str(tmp_path / "far.csv"), "-o", str(tmp_path / "r.json")]) == 2
    _one_error(capsys, "after.csv, row 8", "pose 'T1' is not a target")
    assert not att.exists() and not (tmp_path / "r.json").exists()
    # kincal experiment: a report of an unknown format, refused before any work
    assert main(["experiment", "ur10", "-n", "12", "--targets", "2", "-o",
                 str(tmp_path / "r.docx")]) == 2
    _one_error(capsys, "r.docx")


def test_attained_poses_measured_with_the_truth_files_noise(chain, tmp_path):
    """simulate --commands measures with the truth file's noise unless told: a noiseless
    truth gives identical repeats (joints exact), --noise-mm brings the spread back."""
    f = chain["f"]
    assert main(["simulate", "ur10", "-n", "3", "--marker", "1=tool0", "--noise-mm", "0",
                 "--noise-deg", "0", "-o", str(tmp_path / "m.csv"), "--truth",
                 str(tmp_path / "t.json")]) == 0
    spread = {}
    for extra in ([], ["--noise-mm", "0.05"]):
        out = tmp_path / f"a{len(extra)}.csv"
        assert main(["simulate", "ur10", "--commands", f["q.csv"], "--from-truth",
                     str(tmp_path / "t.json"), "--repeats", "2", "--repeatability-deg", "0",
                     "-o", str(out), *extra]) == 0
        P = np.array([[float(r[k]) for k in ("x_m", "y_m", "z_m")] for r in _rows(out)])
        spread[len(extra)] = np.abs(P[::2] - P[1::2]).max()
    assert spread[0] == 0.0 and spread[2] > 1e-5
