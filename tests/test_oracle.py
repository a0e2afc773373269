"""Calibration against an independent oracle: the true robot is a perturbed URDF file, the
measurements come from plain Pinocchio on that file and are written to CSV by hand (scipy's
Euler angles, Python's csv), so a convention error shared by our simulator, reader and
writer cannot cancel out. One robot is the UR10, one has a prismatic joint (read in metres).
"""

import numpy as np
import pinocchio as pin
import pytest

import kincal_pin as kp
from kincal_pin.cli import main

from oracle import perturbed_urdf, write_pose_csv

RPRR = """<robot name="rprr">
  <link name="base"/><link name="l1"/><link name="l2"/><link name="l3"/><link name="tool"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><origin xyz="0 0 0.3"/>
    <axis xyz="0 0 1"/><limit lower="-2.5" upper="2.5" effort="1" velocity="1"/></joint>
  <joint name="slide" type="prismatic"><parent link="l1"/><child link="l2"/><origin xyz="0.1 0 0.05" rpy="0 1.5707963 0"/>
    <axis xyz="0 0 1"/><limit lower="0.05" upper="0.45" effort="1" velocity="1"/></joint>
  <joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/><origin xyz="0 0.02 0.1" rpy="1.5707963 0 0"/>
    <axis xyz="0 0 1"/><limit lower="-2.5" upper="2.5" effort="1" velocity="1"/></joint>
  <joint name="j4" type="revolute"><parent link="l3"/><child link="tool"/><origin xyz="0.15 0 0" rpy="0 -1.5707963 0"/>
    <axis xyz="0 0 1"/><limit lower="-2.5" upper="2.5" effort="1" velocity="1"/></joint>
</robot>"""  # noqa: E501 (description text: one element a line)


def _measure(urdf_path, joints, link, q, B, M, noise, rng):
    """Marker poses in the sensor frame, by plain Pinocchio on the true URDF."""
    model = pin.buildModelFromUrdf(str(urdf_path))
    data = model.createData()
    fid = model.getFrameId(link)
    P, R = [], []
    for qi in q:
        pin.framesForwardKinematics(model, data, qi)
        T = B * data.oMf[fid] * M
        P.append(T.translation + rng.normal(0, noise[0], 3))
        R.append(T.rotation @ pin.exp3(rng.normal(0, noise[1], 3)))
    return np.array(P), np.array(R)


@pytest.mark.parametrize("name", ["ur10", "rprr"])
def test_calibration_against_a_perturbed_urdf(tmp_path, name, capsys):
    rng = np.random.default_rng(11)
    if name == "ur10":
        nominal = kp.load_robot("ur10")
        link = "tool0"
    else:
        (tmp_path / "rprr.urdf").write_text(RPRR)
        nominal = kp.load_robot(tmp_path / "rprr.urdf")
        link = "tool"
    truth = tmp_path / "true.urdf"
    truth.write_text(perturbed_urdf(nominal.urdf_xml, rng))
    joints = nominal.joint_names
    lo, hi = nominal.joint_limits()
    B = pin.SE3(pin.exp3(np.array([0.2, -0.1, 0.4])), np.array([1.2, -0.4, 0.3]))
    M = pin.SE3(pin.exp3(np.array([0.1, 0.3, -0.2])), np.array([0.03, -0.02, 0.05]))
    noise = (50e-6, np.deg2rad(0.01))
    q = {s: rng.uniform(lo + 0.05 * (hi - lo), hi - 0.05 * (hi - lo), (n, len(lo)))
         for s, n in (("train", 80), ("val", 60))}
    for s in q:
        P, R = _measure(truth, joints, link, q[s], B, M, noise, rng)
        write_pose_csv(tmp_path / f"{s}.csv", joints, q[s], P, R)
    out = tmp_path / "cal.urdf"
    src = "ur10" if name == "ur10" else str(tmp_path / "rprr.urdf")
    assert main(["calibrate", src, str(tmp_path / "train.csv"), "--marker", f"1={link}",
                 "--validate", str(tmp_path / "val.csv"), "--params", "full", "--quiet",
                 "--json", str(tmp_path / "r.json"), "--export-urdf", str(out)]) == 0
    import json
    d = json.loads((tmp_path / "r.json").read_text())
    val = d["metrics"]["calibrated"]["validation"]
    frames = d["metrics"]["frames"]["validation"]
    floor_p = noise[0] * np.sqrt(3)  # RMS of the norm of 3-D Gaussian noise
    print(name, "validation RMS", val["position_m"]["norm"]["rms"], "floor", floor_p,
          "frames-only", frames["position_m"]["norm"]["rms"])
    assert frames["position_m"]["norm"]["rms"] > 5 * floor_p  # there was something to find
    assert val["position_m"]["norm"]["rms"] < 1.15 * floor_p
    assert val["orientation_rad"]["norm"]["rms"] < 1.15 * noise[1] * np.sqrt(3)
    assert not d["diagnostics"], d["diagnostics"]
    # the exported URDF, read by plain Pinocchio, puts the marker where the true robot does
    cal = pin.buildModelFromUrdf(str(out))
    true = pin.buildModelFromUrdf(str(truth))
    dc, dt = cal.createData(), true.createData()
    sens, mk = cal.getFrameId("kincal_sensor"), cal.getFrameId("kincal_marker1")
    err = []
    for qi in q["val"]:
        pin.framesForwardKinematics(cal, dc, qi)
        pin.framesForwardKinematics(true, dt, qi)
        got = (dc.oMf[sens].inverse() * dc.oMf[mk]).translation
        want = (B * dt.oMf[true.getFrameId(link)] * M).translation
        err.append(np.linalg.norm(got - want))
    assert np.sqrt(np.mean(np.square(err))) < 0.5 * floor_p


def test_the_second_parser_check_sees_a_tenth_of_a_millimetre(tmp_path, ur10):
    """The export check's comparator (yourdfpy against Pinocchio): the same file agrees to
    rounding; Pinocchio on a copy with the joint origins moved ~0.1 mm disagrees."""
    from oracle import second_parser_mismatch
    nominal, moved = tmp_path / "ur10.urdf", tmp_path / "moved.urdf"
    nominal.write_text(ur10.urdf_xml)
    moved.write_text(perturbed_urdf(ur10.urdf_xml, np.random.default_rng(4), mm=0.1, deg=0.0))
    assert second_parser_mismatch(nominal) < 1e-12
    assert second_parser_mismatch(nominal, pinocchio_path=moved) > 5e-5
