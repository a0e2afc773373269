"""kincal calibrate --joint-space: seed 002 eq. 39 from a CSV of measured joint angles, end to
end on hybrid5dof. The truth is the xacro with other coupler lengths, wrist radius and
height (a robot of its own, loaded from its arguments) and zero offsets on the readings;
the sensed wrist angles come from closing that robot's loops; the CSV is written by hand."""

import csv
import json

import numpy as np
import pytest

import kincal_pin as kp
from kincal_pin.cli import main

SENSED = ("wrist_beta", "wrist_gamma")
ZERO = np.deg2rad([0.0, 0.0, 0.0, 0.1, -0.15])  # the readings miss these true zero offsets
NOISE = np.deg2rad(0.01)  # the attitude sensor [rad]


@pytest.fixture(scope="module")
def wrist(tmp_path_factory):
    from kincal_pin.simulate import sample_closed_configurations
    d = tmp_path_factory.mktemp("wrist")
    nominal = kp.load_robot("hybrid5dof")
    truth = kp.load_robot("hybrid5dof", dl_a1="0.0001", dl_b2="-0.00012", dl_a3="0.00008",
                          r="0.04255", u="0.04896")
    cl = truth.closed_loop()
    names = list(nominal.loops.actuated)
    # (held out: noise-free angles, so that the figure is the model's, not the sensor's
    # noise amplified by the wrist's gain near its singular poses)
    for split, n, seed, noise in (("train", 60, 0, NOISE), ("val", 40, 1, 0.0)):
        rng = np.random.default_rng(seed)
        q = sample_closed_configurations(nominal, n, rng)
        rows = []
        for qi in q:
            cl.q = cl.q_reference.copy()
            Q = cl.solve(qi + ZERO)
            angles = [Q[cl.model.joints[cl.model.getJointId(j)].idx_q] for j in SENSED]
            rows.append([*qi, *(np.array(angles) + rng.normal(0, noise, 2))])
        with open(d / f"{split}.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow([*names, *SENSED, "t"])
            w.writerows([[repr(float(v)) for v in r] + [str(i)] for i, r in enumerate(rows)])
    return d


def test_joint_space_identification_from_the_command_line(wrist, capsys):
    d = wrist
    out = d / "r.json"
    assert main(["calibrate", "hybrid5dof", str(d / "train.csv"), "--joint-space",
                 "wrist_a_motor,wrist_b_motor", "--params", "physical", "--only", "wrist*",
                 "--validate", str(d / "val.csv"), "--sigma-reading", str(NOISE),
                 "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "joint-space identification" in text and "wrist_beta, wrist_gamma" in text
    r = json.loads(out.read_text())
    assert r["kind"] == "joint_space" and r["sensed"] == list(SENSED)
    assert r["predicted"] == ["wrist_a_motor", "wrist_b_motor"]
    assert any("column(s) t ignored" in n for n in r["notes"])
    x = {p["name"]: p for p in r["parameters"]}
    assert not any(p["identifiable"] for n, p in x.items() if not n.startswith("wrist"))
    # the couplers the data separate come back (as the API test: the third stage merges)
    assert abs(x["wrist_a_stage1.l_t"]["value"] - 1e-4) < 1e-5
    assert abs(x["wrist_b_stage2.l_t"]["value"] + 1.2e-4) < 1e-5
    # held out: the predicted readings at the sensor's noise (measured 0.55 and 1.21 sigma;
    # the API test's draw 0.66 sigma over both), 0.035 and 0.19 of the nominal ones
    v = r["metrics"]["validation"]
    for j in ("wrist_a_motor", "wrist_b_motor"):
        assert v["calibrated"][j]["rms"] < 1.5 * NOISE, (j, v)
        assert v["calibrated"][j]["rms"] < 0.25 * v["nominal"][j]["rms"], (j, v)
    print("joint-space held-out RMS [deg]:", {j: (np.rad2deg(v["nominal"][j]["rms"]),
                                                  np.rad2deg(v["calibrated"][j]["rms"]))
                                              for j in v["calibrated"]})
    assert r["solver"]["converged"]


def test_joint_space_refusals_are_one_line(wrist, tmp_path, capsys):
    d = wrist
    text = (d / "train.csv").read_text().splitlines()
    (tmp_path / "nosensor.csv").write_text(
        "\n".join(",".join(c for c in line.split(",")[:5]) for line in text) + "\n")
    for argv, culprit in (
            ([str(d / "train.csv"), "--joint-space", "wrist_a_motor"], "predict as many readings"),
            ([str(d / "train.csv"), "--joint-space", "wrist_a_motor,wrist_z"], "wrist_z"),
            ([str(tmp_path / "nosensor.csv"), "--joint-space", "wrist_a_motor,wrist_b_motor"],
             "no sensed joint column"),
            ([str(d / "train.csv"), "--joint-space", "wrist_a_motor,wrist_b_motor",
              "--marker", "1=tool"], "--marker"),
            ([str(d / "train.csv"), "--joint-space", "wrist_a_motor,wrist_b_motor",
              "--params", "dh"], "'dh'"),
            ([str(d / "train.csv"), "--joint-space", "wrist_a_motor,wrist_b_motor",
              "--only", "wrist_q*"], "'wrist_q*'")):
        assert main(["calibrate", "hybrid5dof", *argv, "--json", str(tmp_path / "n.json")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("kincal: error:") and culprit in err[0], err
    assert not (tmp_path / "n.json").exists()
