"""Corrections in the forms descriptions consume: the origins YAML and the corrected xacro.

Oracles: the corrected URDF read by plain Pinocchio (tests/test_export.py checks it against
the calibrated model), the files reloaded through the loader like any description, and
the joint origins as the test's own xacro text states them."""

import dataclasses
import hashlib

import numpy as np
import pinocchio as pin
import pytest
import yaml

import kincal_pin as kp
from kincal_pin.calibrate import calibrate
from kincal_pin.cli import main
from kincal_pin.errors import KincalError
from kincal_pin.measurements import write_csv
from kincal_pin.simulate import simulate

#: a 5-joint arm whose origins are literal numbers, a property used once (d1), a joint with
#: no <origin> (j4), and, when ``shared``, a property used twice (a2) and an expression
ARM = """<?xml version="1.0"?>
<robot name="arm" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <!-- a comment that stays -->
  <xacro:property name="d1" value="0.05"/>
  <xacro:property name="a2" value="0.4"/>
  <link name="base"/><link name="l1"/><link name="l2"/><link name="l3"/><link name="l4"/>
  <link name="l5"/><link name="tip"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.3"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0 ${d1} 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/>
    <origin xyz="J3X 0 0"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j4" type="revolute"><parent link="l3"/><child link="l4"/>
    <axis xyz="1 0 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j5" type="revolute"><parent link="l4"/><child link="l5"/>
    <origin xyz="0.3 0 0.02" rpy="0 J5P 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="tip_joint" type="fixed"><parent link="l5"/><child link="tip"/>
    <origin xyz="TIPX 0 0.05"/></joint>
</robot>
"""  # noqa: E501 (description text: one element a line)


def _arm(folder, shared: bool):
    text = (ARM.replace("J3X", "${a2}" if shared else "0.4")
            .replace("J5P", "${pi/2 - 1.4}" if shared else "0.1707963267948966")
            .replace("TIPX", "${a2 / 4}" if shared else "0.1"))
    folder.mkdir(exist_ok=True)
    path = folder / "arm.urdf.xacro"
    path.write_text(text)
    return path


def _calibrated(path):
    robot = kp.load_robot(path)
    sim = simulate(robot, 40, {1: "tip"}, params="full", tolerance=(2e-3, np.deg2rad(0.3)),
                   seed=3)
    return robot, calibrate(robot, sim.measurements, params="full")


def _origins(urdf_xml: str) -> dict:
    """{joint: SE3 of its <origin>} as a URDF text states it (Pinocchio's URDF parser)."""
    from lxml import etree
    root = etree.fromstring(urdf_xml.encode())
    out = {}
    for j in root.findall("joint"):
        o = j.find("origin")
        xyz = [0.0] * 3 if o is None else [float(v) for v in o.get("xyz", "0 0 0").split()]
        rpy = [0.0] * 3 if o is None else [float(v) for v in o.get("rpy", "0 0 0").split()]
        out[j.get("name")] = pin.SE3(pin.rpy.rpyToMatrix(*rpy), np.array(xyz))
    return out


def _link_poses_agree(a: pin.Model, b: pin.Model, q_of_b, rng, n=10) -> float:
    """Largest difference [m, -] of every common link's pose over ``n`` random configurations."""
    links = [f.name for f in a.frames if f.type == pin.FrameType.BODY and b.existFrame(f.name)]
    da, db = a.createData(), b.createData()
    worst = 0.0
    for _ in range(n):
        q = rng.uniform(-2.5, 2.5, a.nq)
        pin.framesForwardKinematics(a, da, q)
        pin.framesForwardKinematics(b, db, q_of_b(q))
        for name in links:
            Ma = da.oMf[a.getFrameId(name, pin.FrameType.BODY)]
            Mb = db.oMf[b.getFrameId(name, pin.FrameType.BODY)]
            worst = max(worst, np.abs(Ma.homogeneous - Mb.homogeneous).max())
    return worst


def _reader_xacro(urdf_xml: str) -> str:
    """The description with every joint's <origin> read from a YAML file (xacro argument
    ``kinematics``), as UR's descriptions read default_kinematics.yaml."""
    from lxml import etree
    root = etree.fromstring(urdf_xml.split("?>", 1)[-1].encode())
    for j in root.findall("joint"):
        for o in j.findall("origin"):
            j.remove(o)
        n = j.get("name")
        etree.SubElement(j, "origin", xyz=" ".join(f"${{k['{n}']['{c}']}}" for c in "xyz"),
                         rpy=" ".join(f"${{k['{n}']['{c}']}}" for c in ("roll", "pitch", "yaw")))
    body = etree.tostring(root).decode()
    head = ('<robot xmlns:xacro="http://www.ros.org/wiki/xacro"'
            + body[len("<robot"):body.index(">") + 1]
            + '\n  <xacro:arg name="kinematics" default="nominal.yaml"/>'
            + "\n  <xacro:property name=\"k\" value=\"${xacro.load_yaml('$(arg kinematics)')"
            + "['kinematics']}\"/>")
    return head + body[body.index(">") + 1:]


@pytest.fixture(scope="module")
def literal(tmp_path_factory):
    folder = tmp_path_factory.mktemp("literal")
    return (folder, *_calibrated(_arm(folder / "robot", shared=False)))


def test_corrected_xacro_has_the_corrected_urdfs_kinematics(literal):
    folder, robot, res = literal
    source = robot.input_files[0]
    before = hashlib.sha256(source.read_bytes()).hexdigest()
    urdf = res.export_urdf(folder / "arm_cal.urdf")
    out = res.export_xacro(folder / "robot" / "arm_cal.urdf.xacro")
    assert hashlib.sha256(source.read_bytes()).hexdigest() == before  # the input untouched
    # (j1's errors are the base frame's: unchanged, nothing to write)
    assert out.not_written == {} and set(out.written) == {"j2", "j3", "j4", "j5"}
    text = out.path.read_text()
    assert "a comment that stays" in text and "${d1}" in text  # the property, written back
    assert '<xacro:property name="d1" value="0.05"/>' not in text
    reloaded = kp.load_robot(out.path)
    plain = pin.buildModelFromUrdf(str(urdf))
    rng = np.random.default_rng(0)
    assert _link_poses_agree(plain, reloaded.model, lambda q: q, rng) < 1e-9
    model, dv = res.calibrated_model()
    assert _link_poses_agree(reloaded.model, model, lambda q: pin.integrate(model, q, dv),
                             rng) < 1e-9
    # a real correction: the nominal arm differs
    assert _link_poses_agree(robot.model, reloaded.model, lambda q: q, rng) > 1e-4
    # the markers and the sensor frame are in it too
    assert reloaded.model.existFrame("kincal_marker1")
    assert reloaded.model.existFrame("kincal_sensor")


def test_origins_yaml_read_by_a_xacro_gives_the_corrected_kinematics(literal):
    """A xacro that reads every origin from the YAML (as UR's default_kinematics.yaml),
    given the exported file, has the kinematics of the corrected URDF."""
    folder, robot, res = literal
    reader = folder / "robot" / "reader.urdf.xacro"
    reader.write_text(_reader_xacro(robot.urdf_xml))
    names = list(_origins(robot.urdf_xml))
    written = res.export_origins_yaml(folder / "robot" / "calibrated.yaml")
    d = yaml.safe_load(written.read_text())
    assert list(d["kinematics"]) == names and set(d["delta"]) == set(names)
    assert set(d["frames"]) == {"kincal_marker1", "kincal_sensor"}
    assert d["frames"]["kincal_marker1"]["parent"] == "tip"
    # nominal.yaml: the description's own origins, written by the test from its text
    nominal = {"kinematics": {}}
    for n, M in _origins(robot.urdf_xml).items():
        v = [*M.translation, *pin.rpy.matrixToRpy(M.rotation)]
        nominal["kinematics"][n] = dict(zip(("x", "y", "z", "roll", "pitch", "yaw"), map(float, v),
                                            strict=True))
    (folder / "robot" / "nominal.yaml").write_text(yaml.safe_dump(nominal))
    rng = np.random.default_rng(1)
    assert _link_poses_agree(kp.load_robot(reader).model, robot.model, lambda q: q, rng) < 1e-12
    calibrated = kp.load_robot(reader, kinematics="calibrated.yaml")
    plain = pin.buildModelFromUrdf(str(res.export_urdf(folder / "reader_check.urdf")))
    assert _link_poses_agree(plain, calibrated.model, lambda q: q, rng) < 1e-9
    # delta = corrected - nominal, component by component
    for n in names:
        for c in ("x", "y", "z", "roll", "pitch", "yaw"):
            assert abs(d["kinematics"][n][c] - d["delta"][n][c]
                       - nominal["kinematics"][n][c]) < 1e-12


def test_what_cannot_be_written_back_is_named_and_left_whole(tmp_path):
    """a2 feeds two joints, j5's pitch and the tip's x are expressions: those joints stay
    nominal (never half corrected), the others are corrected."""
    robot, res = _calibrated(_arm(tmp_path / "robot", shared=True))
    out = res.export_xacro(tmp_path / "robot" / "cal.urdf.xacro")
    assert "property 'a2' is used 2 times" in out.not_written["j3"]
    assert "pitch is '${pi/2 - 1.4}': an expression" in out.not_written["j5"]
    note = next(n for n in out.notes if "could not be written back" in n)
    assert "j3 (xyz x is '${a2}'" in note and "j5 (rpy pitch" in note
    assert {"j2", "j4"} <= set(out.written)
    got = _origins(kp.load_robot(out.path).urdf_xml)
    corrected = _origins(open(res.export_urdf(tmp_path / "cal.urdf")).read())
    nominal = _origins(robot.urdf_xml)
    for n in nominal:
        want = nominal[n] if n in out.not_written else corrected[n]
        assert np.abs(got[n].homogeneous - want.homogeneous).max() < 1e-9, n
    assert any(np.abs(corrected[n].homogeneous - nominal[n].homogeneous).max() > 1e-5
               for n in out.not_written)  # they were corrected in the URDF


def test_bundled_cmm3dof_joints_come_from_a_macro(cmm, tmp_path):
    sim = simulate(cmm, 25, {1: "tip"}, orientation=False, seed=1)
    res = calibrate(cmm, sim.measurements, params="full")
    out = res.export_xacro(tmp_path / "cmm.urdf.xacro")
    assert out.written == () and set(out.not_written) == {"joint1", "joint2", "joint3", "tip_joint"}
    assert all("made by a macro" in r for r in out.not_written.values())
    reloaded = kp.load_robot(out.path)  # the nominal arm, with the marker and sensor frames
    assert _link_poses_agree(cmm.model, reloaded.model, lambda q: q,
                             np.random.default_rng(2)) < 1e-12
    assert reloaded.model.existFrame("kincal_sensor")


def test_cli_exports_and_refuses_a_robot_without_xacro(literal, tmp_path, capsys):
    folder, robot, res = literal
    data = tmp_path / "data.csv"
    write_csv(simulate(robot, 30, {1: "tip"}, seed=5).measurements, data)
    src = robot.input_files[0]
    argv = ["calibrate", str(src), str(data), "--marker", "1=tip", "--params", "full", "--quiet",
            "--export-yaml", str(tmp_path / "o.yaml"), "--export-xacro",
            str(tmp_path / "o.urdf.xacro")]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert f"wrote {tmp_path / 'o.yaml'}" in out
    assert "joint origin(s) written back, 0 could not be" in out
    assert yaml.safe_load((tmp_path / "o.yaml").read_text())["model"] == "full"
    assert main(argv[:-4] + ["--export-xacro", str(src), "--overwrite"]) == 2
    assert "is an input" in capsys.readouterr().err
    urdf = tmp_path / "plain.urdf"
    urdf.write_text(robot.urdf_xml)
    with pytest.raises(KincalError, match="not loaded from a xacro file"):
        dataclasses.replace(res, robot=kp.load_robot(urdf)).export_xacro(tmp_path / "x.urdf.xacro")
    assert main(["calibrate", str(urdf), str(data), "--marker", "1=tip", "--quiet",
                 "--export-xacro", str(tmp_path / "y.urdf.xacro"), "--json",
                 str(tmp_path / "r.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not loaded from a xacro file" in err[0]
    assert not (tmp_path / "r.json").exists()  # refused before any work


def test_the_corrected_xacro_expands_no_entity(tmp_path):
    """The source is read as text: an entity naming a file outside the robot's folders is
    not expanded into the corrected xacro (nor is the description refused for it)."""
    secret = tmp_path / "secret.txt"
    secret.write_text("TOP-SECRET-42")
    path = _arm(tmp_path / "robot", shared=False)
    text = path.read_text().replace(
        '<?xml version="1.0"?>',
        f'<?xml version="1.0"?>\n<!DOCTYPE robot [<!ENTITY s SYSTEM "file://{secret}">]>')
    path.write_text(text.replace("<!-- a comment that stays -->", "<vendor_note>&s;</vendor_note>"))
    robot, res = _calibrated(path)
    out = res.export_xacro(tmp_path / "robot" / "cal.urdf.xacro")
    assert "TOP-SECRET-42" not in out.path.read_text()
