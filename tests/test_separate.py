"""kincal separate: seed 004's two-group identification of a platform on PUS legs, end to end.

The truth is robots/docking_pus written as a perturbed URDF (every rail mount moved 2 mm and
turned 0.2 deg, every loop frame moved: links, S joints), its loops closed at sampled
readings; the data are written by hand (tests/oracle.py), through a registered base B; the
rails' line-fit points are the truth's slider origins from plain Pinocchio forward
kinematics, and the true rail directions come from the same plain Pinocchio model."""

import csv
import json

import numpy as np
import pinocchio as pin
import pytest

import kincal_pin as kp
from kincal_pin.cli import main

NOISE = (10e-6, np.deg2rad(0.008))  # seed 004's laser tracker
ENCODER = 5e-6  # its linear encoders [m]
B = pin.SE3(pin.rpy.rpyToMatrix(0.05, -0.1, 0.2), np.array([0.3, -0.1, 0.2]))


@pytest.fixture(scope="module")
def dock(tmp_path_factory):
    from kincal_pin.simulate import sample_closed_configurations

    from oracle import perturbed_urdf, write_pose_csv
    d = tmp_path_factory.mktemp("dock")
    nominal = kp.load_robot("docking_pus")
    rng = np.random.default_rng(4)
    (d / "true.urdf").write_text(perturbed_urdf(nominal.urdf_xml, rng, mm=2.0, deg=0.2,
                                                loop_frames=True,
                                                joints=lambda n: n.endswith("_mount")))
    truth = kp.load_robot(d / "true.urdf")
    cl = truth.closed_loop()
    fid = cl.model.getFrameId("platform")
    data = cl.model.createData()
    act = sample_closed_configurations(nominal, 109, rng)
    names = list(nominal.loops.actuated)
    for split, rows in (("train", act[:49]), ("val", act[49:])):
        P, R = [], []
        for a in rows:
            cl.q = cl.q_reference.copy()
            pin.framesForwardKinematics(cl.model, data, cl.solve(a))
            T = B * data.oMf[fid]
            P.append(T.translation + rng.normal(0, NOISE[0], 3))
            R.append(T.rotation @ pin.exp3(rng.normal(0, NOISE[1], 3)))
        write_pose_csv(d / f"{split}.csv", names, rows + rng.normal(0, ENCODER, rows.shape), P, R)
    # the rails: a target on each slider at 11 positions over +-0.3 m, plain Pinocchio
    model = pin.buildModelFromXML((d / "true.urdf").read_text())
    md = model.createData()
    rows = []
    for s in np.linspace(-0.3, 0.3, 11):
        row = []
        for j in names:
            q = pin.neutral(model)
            q[model.joints[model.getJointId(j)].idx_q] = s
            pin.framesForwardKinematics(model, md, q)
            p = B * md.oMf[model.getFrameId(f"{j}_link")].translation
            row += [repr(float(v)) for v in p + rng.normal(0, NOISE[0], 3)]
        rows.append(row)
    with open(d / "rails.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([f"{j}.{c}_m" for j in names for c in "xyz"])
        w.writerows(rows)
    pin.forwardKinematics(model, md, pin.neutral(model))
    true_k = np.array([md.oMi[model.getJointId(j)].rotation[:, 0] for j in names])
    xyz, rpy = B.translation, np.rad2deg(pin.rpy.matrixToRpy(B.rotation))
    (d / "frames.yaml").write_text(f"base: {{xyz_m: {xyz.tolist()}, rpy_deg: {rpy.tolist()}}}\n")
    return d, true_k


def _separate(d, *extra, out="r.json"):
    argv = ["separate", "docking_pus", str(d / "train.csv"), "--rails", str(d / "rails.csv"),
            "--validate", str(d / "val.csv"), "--known-frames", str(d / "frames.yaml"),
            "--exclude", "*.q0", "--json", str(d / out), "--overwrite", *extra]
    return main(argv), (json.loads((d / out).read_text()) if (d / out).exists() else None)


def _index(r, model):
    return np.array(r["metrics"][model]["validation"]["index"])


def test_separate_identifies_the_docking_simulator_in_two_groups(dock, capsys):
    d, true_k = dock
    code, r = _separate(d, "--compare")
    assert code == 0
    text = capsys.readouterr().out
    assert "unweighted" in text and "separated / one-shot" in text
    s = r["separation"]
    assert s["weighting"] == "unweighted"
    assert sorted(s["group1"]["parameters"]) == sorted(f"leg_{i}.k_{c}" for i in range(1, 7)
                                                        for c in "ab")
    # Group 2: one independent problem per chain (m', g, L: 7 parameters each)
    assert [len(c["parameters"]) for c in s["group2"]] == [7] * 6
    assert [c["legs"] for c in s["group2"]] == [[f"slider_{i}"] for i in range(1, 7)]
    assert all(c["converged"] and c["nfev"] <= 6 for c in s["group2"])
    assert all(f["straightness_rms_m"] < 3 * NOISE[0] for f in s["group1"]["line_fits"])
    # the identified rails point where the truth's do (plain Pinocchio): the line fits'
    # noise over 0.6 m, 10 um / 0.3 m ~ 3e-5 rad
    from kincal_pin.separation import rail_directions
    robot = kp.load_robot("docking_pus")
    meas = kp.read_csv(d / "train.csv", {1: "platform"}, robot.joint_names)
    prob = kp.build_problem(robot, meas, "physical", residual="ik", base=B,
                            markers={1: pin.SE3.Identity()}, known={"base", "marker1"})
    x = np.array([r["parameters"][i]["value"] for i in range(prob.n)])
    assert [p["name"] for p in r["parameters"]] == prob.names
    k, _, _ = rail_directions(prob, x, jacobian=False)
    k_nominal, _, _ = rail_directions(prob, np.zeros(prob.n), jacobian=False)
    err, before = (np.arccos(np.clip(np.sum(a * true_k, 1), -1, 1)) for a in (k, k_nominal))
    assert err.max() < 1.5e-4 and before.max() > 20 * err.max(), (err, before)
    # held-out accuracy: the nominal index mm-sized, the separated one at the noise
    nom, sep, one = _index(r, "nominal"), _index(r, "calibrated"), _index(r, "one-shot")
    assert nom[:3].mean() > 1e-3 and sep[:3].mean() < 0.1e-3
    assert sep[:3].mean() < 0.05 * nom[:3].mean()
    assert sep[3:].mean() < np.deg2rad(0.04)
    # like with like (both unweighted): the two figures are close (measured 0.86 here)
    ratio = sep[:3].mean() / one[:3].mean()
    assert 0.6 < ratio < 1.4, ratio
    assert s["one_shot"]["converged"] and s["one_shot"]["n_free"] == 54
    assert np.abs(np.array(r["base_in_sensor"]["matrix"]) - B.homogeneous).max() < 1e-12


def test_separate_weighted_is_one_problem_and_needs_the_noise(dock, capsys):
    d, _ = dock
    code, _ = _separate(d, "--weighting", "weighted", out="never.json")
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("kincal: error:"), err
    assert "--sigma-position" in err[0] and not (d / "never.json").exists()
    code, r = _separate(d, "--weighting", "weighted", "--sigma-position", "1e-5",
                        "--sigma-orientation", "0.008", out="w.json")
    assert code == 0
    group2 = r["separation"]["group2"]
    assert len(group2) == 1 and len(group2[0]["parameters"]) == 42
    assert _index(r, "calibrated")[:3].mean() < 0.1e-3
    assert "whitened by the stated pose noise" in capsys.readouterr().out


def test_separate_refuses_a_robot_without_pus_legs_and_bad_rails(dock, tmp_path, capsys):
    d, _ = dock
    for argv, culprit in (
            (["separate", "ur10", str(d / "train.csv"), "--rails", str(d / "rails.csv")],
             "'ur10' is not one"),
            (["separate", "hybrid5dof", str(d / "train.csv"), "--rails", str(d / "rails.csv")],
             "PUS legs")):
        assert main(argv + ["--json", str(tmp_path / "never.json")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("kincal: error:") and culprit in err[0], err
    text = (d / "rails.csv").read_text().splitlines()
    (tmp_path / "rails.csv").write_text("\n".join(
        [text[0].replace("slider_4.y_m", "slider_4.q_m")] + text[1:]) + "\n")
    (tmp_path / "flat.csv").write_text(text[0] + "\n" + "\n".join([text[1]] * 5) + "\n")
    for rails, culprit in ((tmp_path / "rails.csv", "slider_4.y_m"),
                           (tmp_path / "flat.csv", "do not spread along a line")):
        assert main(["separate", "docking_pus", str(d / "train.csv"), "--rails", str(rails),
                     "--json", str(tmp_path / "never.json")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and culprit in err[0] and str(rails) in err[0], err
    assert not (tmp_path / "never.json").exists()


def test_rail_direction_jacobian_matches_finite_differences():
    from kincal_pin.loops.pus import PUSLegs
    from kincal_pin.separation import rail_directions
    robot = kp.load_robot("docking_pus")
    legs = PUSLegs.of(robot.closed_loop(), "platform")
    sim = kp.simulate(robot, 3, {1: "platform"}, params="physical", seed=1)
    for params in ("physical", "full"):  # the declared k_a, k_b; every joint placement
        prob = kp.build_problem(robot, sim.measurements, params)
        x = np.random.default_rng(2).normal(0, 1e-3, prob.n)
        _, D, _ = rail_directions(prob, x, legs=legs)
        fd = np.zeros_like(D)
        for i in range(prob.n):
            e = np.zeros(prob.n)
            e[i] = 1e-7
            fd[..., i] = (rail_directions(prob, x + e, False, legs)[0]
                          - rail_directions(prob, x - e, False, legs)[0]) / 2e-7
        assert np.abs(D - fd).max() <= 1e-6 * max(np.abs(fd).max(), 1.0), params
        assert np.abs(fd).max() > 0.5  # the rails do turn with some parameters
