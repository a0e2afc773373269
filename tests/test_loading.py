"""load_robot: every kind of source, and errors that name the culprit."""

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import kincal_pin as kp
from kincal_pin.errors import RobotLoadError, UnknownRobot
from kincal_pin.registry import REGISTRY

URDF = """<?xml version="1.0"?>
<robot name="two">
  <link name="base"/>
  <link name="l1"><visual><geometry><mesh filename="package://mypkg/meshes/l1.stl"/></geometry></visual></link>
  <link name="l2"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.5 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
</robot>
"""


def test_example_robot_data_name(ur10):
    assert ur10.joint_names[0] == "shoulder_pan_joint"
    assert len(ur10.joint_names) == 6
    assert ur10.urdf_path.exists()
    assert ur10.notes == []  # its meshes resolve through package://example-robot-data


def test_registry_robots_load_from_robots_folder():
    for name in REGISTRY:
        r = kp.load_robot(name)
        assert r.model.njoints > 1, name


def test_cmm3dof_matches_seed_table(cmm):
    """Tip position at q = 0 from seed 003 Table 1 (modified DH) by hand."""
    data = cmm.model.createData()
    pin.framesForwardKinematics(cmm.model, data, np.zeros(3))
    tip = data.oMf[cmm.frame_id("tip")].translation
    T = np.eye(4)
    for alpha, a, d in [(0, -0.51, 0.10), (-np.pi / 2, 0, 0.02), (0, 0.31, -0.02), (0, 0.15, 0)]:
        Rx = pin.SE3(pin.exp3(np.array([alpha, 0, 0])), np.zeros(3)).homogeneous
        Tx = pin.SE3(np.eye(3), np.array([a, 0, 0])).homogeneous
        Tz = pin.SE3(np.eye(3), np.array([0, 0, d])).homogeneous
        T = T @ Rx @ Tx @ Tz
    assert np.allclose(tip, T[:3, 3], atol=1e-12)


def test_xacro_args_change_the_model():
    a = kp.load_robot("cmm3dof")
    b = kp.load_robot("cmm3dof", a3="0.14")
    fa = a.model.frames[a.frame_id("tip")].placement.translation
    fb = b.model.frames[b.frame_id("tip")].placement.translation
    assert np.isclose(fa[0] - fb[0], 0.01)


def test_plain_urdf_with_missing_mesh_loads_with_note(tmp_path):
    p = tmp_path / "two.urdf"
    p.write_text(URDF)
    r = kp.load_robot(p)
    assert r.joint_names == ["j1", "j2"]
    assert any("mesh" in n and "mypkg" in n for n in r.notes)


def test_xacro_find_and_package_resolve_against_given_dirs(tmp_path):
    pkg = tmp_path / "ws" / "mypkg"
    (pkg / "urdf").mkdir(parents=True)
    (pkg / "meshes").mkdir()
    (pkg / "meshes" / "l1.stl").write_text("solid x\nendsolid x\n")
    (pkg / "urdf" / "parts.xacro").write_text(
        '<robot xmlns:xacro="http://www.ros.org/wiki/xacro">'
        '<xacro:property name="len" value="0.5"/></robot>')
    main = tmp_path / "elsewhere" / "robot.urdf.xacro"
    main.parent.mkdir()
    main.write_text(URDF.replace('<robot name="two">',
                                 '<robot name="two" xmlns:xacro="http://www.ros.org/wiki/xacro">'
                                 '<xacro:include filename="$(find mypkg)/urdf/parts.xacro"/>')
                    .replace('xyz="0.5 0 0"', 'xyz="${len} 0 0"'))
    r = kp.load_robot(main, package_dirs=[tmp_path / "ws"])
    assert np.isclose(r.model.jointPlacements[2].translation[0], 0.5)
    assert r.notes == []  # package://mypkg/meshes/l1.stl found through the package dir


def test_missing_file_names_it(tmp_path):
    with pytest.raises(RobotLoadError, match="nope.urdf: file not found"):
        kp.load_robot(tmp_path / "nope.urdf")


def test_malformed_xml_names_file_and_line(tmp_path):
    p = tmp_path / "bad.urdf"
    p.write_text(URDF.replace("</joint>\n  <joint", "</joint>\n  <joint <", 1))
    with pytest.raises(RobotLoadError) as e:
        kp.load_robot(p)
    assert "bad.urdf:" in str(e.value) and e.value.line == 9


def test_joint_with_unknown_link_names_joint_and_line(tmp_path):
    p = tmp_path / "badlink.urdf"
    p.write_text(URDF.replace('<child link="l2"/>', '<child link="l3"/>'))
    with pytest.raises(RobotLoadError, match=r"badlink.urdf:9: joint 'j2': <child> link 'l3'"):
        kp.load_robot(p)


XACRO_HEAD = '<robot name="x" xmlns:xacro="http://www.ros.org/wiki/xacro">'


@pytest.mark.parametrize("body,pattern", [
    ('<link name="${undefined_property}"/>', r"r.urdf.xacro.*xacro failed.*undefined_property"),
    ('<xacro:include filename="$(find nopkg)/a.xacro"/>', r"nopkg.*no folder named 'nopkg'"),
])
def test_xacro_errors_name_file_and_culprit(tmp_path, body, pattern):
    p = tmp_path / "r.urdf.xacro"
    p.write_text(XACRO_HEAD + body + "</robot>")
    with pytest.raises(RobotLoadError, match=pattern):
        kp.load_robot(p)


@pytest.mark.parametrize("edit,pattern", [
    (('<limit lower="-3" upper="3" effort="1" velocity="1"/></joint>\n  <joint name="j2"',
      '</joint>\n  <joint name="j2"'),
     r"bad.urdf:6: revolute joint 'j1' needs <limit lower upper>"),
    (('type="revolute"><parent link="l1"', 'type="hinge"><parent link="l1"'),
     r"bad.urdf:9: joint 'j2' has unknown type 'hinge'"),
    (('xyz="0.5 0 0"', 'xyz="0.5 0"'),
     r"bad.urdf:10: joint 'j2': <origin xyz='0.5 0'> needs three numbers"),
    (('<robot name="two">', '<robt name="two">'), r"bad.urdf:\d+: malformed XML"),
])
def test_urdf_errors_name_file_line_and_joint(tmp_path, edit, pattern):
    p = tmp_path / "bad.urdf"
    text = URDF.replace(*edit)
    assert text != URDF
    p.write_text(text)
    with pytest.raises(RobotLoadError, match=pattern):
        kp.load_robot(p)


def test_unknown_name_lists_valid_ones():
    with pytest.raises(UnknownRobot) as e:
        kp.load_robot("ur11")
    msg = str(e.value)
    assert "ur11" in msg and "ur10" in msg and "cmm3dof" in msg and "panda" in msg


def test_unknown_frame_lists_links(ur10):
    with pytest.raises(kp.KincalError, match="unknown link or frame 'tool9'.*tool0"):
        ur10.frame_id("tool9")


def test_robots_data_is_installed_package():
    from kincal_pin.registry import robots_root
    root = robots_root()
    assert (root / "cmm3dof" / "cmm3dof.urdf.xacro").exists()
    assert Path(root).name in ("robots", "robots_data")
