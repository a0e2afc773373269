"""The corrected URDF: plain Pinocchio reproduces the calibrated model; nothing is lost."""

import numpy as np
import pinocchio as pin
import pytest
from lxml import etree

import kincal_pin as kp
from kincal_pin.calibrate import calibrate
from kincal_pin.errors import KincalError
from kincal_pin.io.files import FileExists
from kincal_pin.simulate import simulate


def _link_poses(model, q, links):
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    return {n: data.oMf[model.getFrameId(n, pin.FrameType.BODY)] for n in links}


@pytest.mark.parametrize("kind", ["offsets", "full", "dh", "mdh"])
def test_roundtrip_link_poses(tmp_path, ur10, kind):
    sim = simulate(ur10, 50, {1: "tool0"}, params="mdh" if kind in ("dh", "mdh") else "full",
                   tolerance=(3e-3, np.deg2rad(0.5)), seed=2)
    res = calibrate(ur10, sim.measurements, params=kind)
    out = res.export_urdf(tmp_path / "cal.urdf")
    plain = pin.buildModelFromUrdf(str(out))
    model, dv = res.calibrated_model()
    links = [f.name for f in ur10.model.frames if f.type == pin.FrameType.BODY]
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(10):
        angles = rng.uniform(-3, 3, 6)
        q = ur10.configuration(angles)
        a = _link_poses(model, pin.integrate(model, q, dv), links)
        b = _link_poses(plain, q, links)
        for n in links:
            worst = max(worst, np.abs(a[n].homogeneous - b[n].homogeneous).max())
    assert worst < 1e-9
    # and it is a real correction: the exported model differs from the nominal one
    nom = _link_poses(ur10.model, ur10.configuration(np.ones(6)), ["tool0"])["tool0"]
    cal = _link_poses(plain, ur10.configuration(np.ones(6)), ["tool0"])["tool0"]
    assert np.linalg.norm(nom.translation - cal.translation) > 1e-4


def test_marker_and_sensor_frames_exported(tmp_path, ur10):
    sim = simulate(ur10, 40, {1: "tool0"}, seed=3)
    res = calibrate(ur10, sim.measurements, params="full")
    plain = pin.buildModelFromUrdf(str(res.export_urdf(tmp_path / "c.urdf")))
    data = plain.createData()
    q = sim.measurements.q[5]
    pin.framesForwardKinematics(plain, data, q)
    m = data.oMf[plain.getFrameId("kincal_marker1")]
    s = data.oMf[plain.getFrameId("kincal_sensor")]
    pred = s.inverse() * m  # marker pose in the sensor frame, from the exported file alone
    assert np.linalg.norm(pred.translation - sim.measurements.markers[0].position[5]) < 5e-4


def test_unknown_elements_comments_and_meshes_survive(tmp_path):
    src = tmp_path / "arm.urdf"
    src.write_text("""<?xml version="1.0"?>
<robot name="arm" xmlns:vendor="http://example.com/vendor">
  <!-- keep me -->
  <vendor:calibration_date value="2026-01-01"/>
  <link name="base"><inertial><mass value="2.5"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>
  <link name="l1"><visual><geometry><mesh filename="package://arm/l1.stl"/></geometry></visual></link>
  <link name="l2"/><link name="tip"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><origin xyz="0 0 0.3"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/><gazebo_custom foo="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.4" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j3" type="continuous"><parent link="l2"/><child link="tip"/><origin xyz="0.35 0 0"/>
    <axis xyz="0 0 -1"/></joint>
</robot>""")  # noqa: E501 (description text: one element a line)
    robot = kp.load_robot(src)
    sim = simulate(robot, 40, {1: "tip"}, orientation=True, seed=0)
    res = calibrate(robot, sim.measurements, params="full")
    out = res.export_urdf(tmp_path / "arm_cal.urdf").path
    text = out.read_text()
    root = etree.fromstring(text.encode())
    assert "keep me" in text
    assert root.find("{http://example.com/vendor}calibration_date").get("value") == "2026-01-01"
    assert root.find("joint/gazebo_custom").get("foo") == "1"
    assert root.find("link/inertial/mass").get("value") == "2.5"
    assert root.find("link/visual/geometry/mesh").get("filename") == "package://arm/l1.stl"
    # continuous joint with a negative axis: round trip holds too
    plain = pin.buildModelFromUrdf(str(out))
    model, dv = res.calibrated_model()
    q = robot.configuration(np.array([0.3, -0.7, 2.0]))
    a = _link_poses(model, pin.integrate(model, q, dv), ["tip"])["tip"]
    b = _link_poses(plain, q, ["tip"])["tip"]
    assert np.abs(a.homogeneous - b.homogeneous).max() < 1e-9


def test_never_overwrites_silently(tmp_path, cmm):
    sim = simulate(cmm, 30, {1: "tip"}, orientation=False, seed=0)
    res = calibrate(cmm, sim.measurements, params="offsets")
    p = tmp_path / "out.urdf"
    p.write_text("precious")
    with pytest.raises(FileExists, match="out.urdf: exists"):
        res.export_urdf(p)
    assert p.read_text() == "precious"
    res.export_urdf(p, overwrite=True)
    assert "<robot" in p.read_text()
    assert not list(tmp_path.glob(".out.urdf.*"))  # no temporary left behind


def test_refuses_to_overwrite_input(tmp_path):
    src = tmp_path / "in.urdf"
    robot0 = kp.load_robot("cmm3dof")
    src.write_text(robot0.urdf_xml)
    robot = kp.load_robot(src)
    sim = simulate(robot, 30, {1: "tip"}, orientation=False, seed=0)
    res = calibrate(robot, sim.measurements, params="offsets")
    with pytest.raises(KincalError, match="is an input of this run"):
        res.export_urdf(src, overwrite=True)


def test_export_to_another_folder_keeps_relative_meshes_found(tmp_path):
    """A relative mesh path of the input is rewritten relative to the exported file."""
    import os
    src = tmp_path / "robot"
    (src / "meshes").mkdir(parents=True)
    (src / "meshes" / "l1.stl").write_text("solid x\nendsolid x\n")
    text = kp.load_robot("cmm3dof").urdf_xml.replace(
        '<link name="link1"/>',
        '<link name="link1"><visual><geometry><mesh '
        'filename="meshes/l1.stl"/></geometry></visual></link>', 1)
    assert "meshes/l1.stl" in text
    (src / "r.urdf").write_text(text)
    robot = kp.load_robot(src / "r.urdf")
    sim = simulate(robot, 20, {1: "tip"}, orientation=False, seed=0)
    res = calibrate(robot, sim.measurements, params="offsets")
    out = res.export_urdf(tmp_path / "elsewhere" / "deep" / "r_cal.urdf").path
    from lxml import etree
    fn = etree.parse(str(out)).getroot().find(".//mesh").get("filename")
    assert fn != "meshes/l1.stl"
    assert os.path.samefile(out.parent / fn, src / "meshes" / "l1.stl")
    # our own loader reads meshes only inside the robot's folders: given the mesh folder, it
    # finds the file from there; without it, it says it refused the path (it never reads it)
    again = kp.load_robot(out, package_dirs=[src])
    assert not any("mesh" in n for n in again.notes), again.notes
    assert any("1 mesh file(s) refused" in n for n in kp.load_robot(out).notes)
