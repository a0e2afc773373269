"""Robot-shaped bad input (issue 19): each ends in one ``kincal: error:`` line naming the
cause, exit status 2, within 10 s and 1 GB, inputs unchanged; or, where the input is legal but
suspicious, a warning. Every file is written by the test.

Descriptions big enough to crash Pinocchio run in a child process: a regression would
segfault the child, not the suite."""

import hashlib
import os
import resource
import subprocess
import sys
import time

import numpy as np
import pinocchio as pin
import pytest

import kincal_pin as kp
from kincal_pin.cli import main
from kincal_pin.errors import LoopDefinitionError, RobotLoadError

LIMIT = ('<limit lower="-2" upper="2" effort="1" velocity="1"/>')
TWO = f"""<robot name="two">
  <link name="base"/><link name="l1"/><link name="tip"/>
  <joint name="joint1" type="revolute"><parent link="base"/><child link="l1"/>
    <axis xyz="0 0 1"/>{LIMIT}</joint>
  <joint name="joint2" type="revolute"><parent link="l1"/><child link="tip"/>
    <origin xyz="0.3 0 0"/><axis xyz="0 1 0"/>{LIMIT}</joint>
</robot>"""

#: a planar four-bar: crank (actuated) and rocker on the base, the coupler closes on the rocker
FOURBAR = f"""<robot name="fourbar" xmlns:kincal="https://kincal-pin.org/loops">
  <link name="base"/><link name="crank"/><link name="coupler"/><link name="rocker"/>
  <joint name="crank_j" type="revolute"><parent link="base"/><child link="crank"/>
    <axis xyz="0 0 1"/>{LIMIT}</joint>
  <joint name="coupler_j" type="revolute"><parent link="crank"/><child link="coupler"/>
    <origin xyz="0.1 0 0"/><axis xyz="0 0 1"/>{LIMIT}</joint>
  <joint name="rocker_j" type="revolute"><parent link="base"/><child link="rocker"/>
    <origin xyz="0.3 0 0"/><axis xyz="0 0 1"/>{LIMIT}</joint>
  <kincal:actuated joints="crank_j"/>
  <kincal:loop name="close" type="planar">
    <kincal:frame link="coupler" xyz="0.3 0 0"/>
    <kincal:frame link="rocker" xyz="0 0.1 0"/>
  </kincal:loop>
  REFERENCE
</robot>"""


def _chain(n_links: int, movable: int | None = None) -> str:
    """A serial chain of ``n_links`` links; its first ``movable`` joints revolute (all by
    default), the others fixed."""
    movable = n_links if movable is None else movable
    out = ['<robot name="chain">', '<link name="l0"/>']
    out += [f'<link name="l{i}"/><joint name="j{i}" '
            f'type="{"revolute" if i <= movable else "fixed"}">'
            f'<parent link="l{i - 1}"/><child link="l{i}"/><origin xyz="0.01 0 0"/>'
            f'<axis xyz="0 0 1"/>{LIMIT}</joint>' for i in range(1, n_links)]
    return "\n".join(out + ["</robot>"])


def _star(n_links: int, jtype: str = "fixed") -> str:
    out = ['<robot name="star">', '<link name="l0"/>']
    out += [f'<link name="l{i}"/><joint name="j{i}" type="{jtype}"><parent link="l0"/>'
            f'<child link="l{i}"/><origin xyz="0.01 0 0"/></joint>' for i in range(1, n_links)]
    return "\n".join(out + ["</robot>"])


def _hashes(root):
    return {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in root.rglob("*") if p.is_file()}


def _one_error(argv, capsys, tmp_path, culprit):
    """Run the command in this process: exit 2, one error line (the last), naming ``culprit``."""
    before = _hashes(tmp_path)
    t = time.perf_counter()
    rc = main([str(a) for a in argv])
    assert time.perf_counter() - t < 10
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("kincal: error:")]
    assert rc == 2, err
    assert len(errors) == 1 and lines[-1] == errors[0], err
    assert culprit in errors[0], errors[0]
    assert _hashes(tmp_path) == before
    return errors[0]


CHILD = """
import resource, sys
from kincal_pin.cli import main
rc = main(sys.argv[1:])
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
sys.exit(rc)
"""


def _child(argv, env=None, stack=None):
    """Run ``kincal argv`` in a child process: (exit status, stderr, peak resident MB, s).
    Its address space is capped at 4 GB: a regression fails the test, not the machine."""
    def limit():
        if stack is not None:
            resource.setrlimit(resource.RLIMIT_STACK,
                               (stack, resource.getrlimit(resource.RLIMIT_STACK)[1]))
        resource.setrlimit(resource.RLIMIT_AS, (4 << 30, resource.getrlimit(resource.RLIMIT_AS)[1]))
    t = time.perf_counter()
    r = subprocess.run([sys.executable, "-c", CHILD, *map(str, argv)], capture_output=True,
                       text=True, env={**os.environ, **(env or {})}, preexec_fn=limit,
                       timeout=120)
    out = r.stdout.strip().splitlines()
    peak = int(out[-1]) / 1024 if out and out[-1].isdigit() else float("nan")
    return r.returncode, r.stderr, peak, time.perf_counter() - t


def _child_one_error(argv, culprit, **kw):
    rc, err, peak, dt = _child(argv, **kw)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2, (rc, err[-2000:])
    assert len(lines) == 1 and lines[0].startswith("kincal: error:"), err[-2000:]
    assert culprit in lines[0], lines[0]
    assert dt < 10 and peak < 1024, (dt, peak)
    return lines[0]


# ----------------------------------------------------------------------------- size
def test_a_10k_link_chain_is_refused_before_pinocchio_crashes(tmp_path):
    """It segfaulted inside pin.buildModelFromXML (chains of ~4000 links crash)."""
    (tmp_path / "chain.urdf").write_text(_chain(10_000))
    line = _child_one_error(["simulate", tmp_path / "chain.urdf", "--marker", "1=l5", "-o",
                             tmp_path / "o.csv"], "10000 links, more than the limit of 1000")
    assert "KINCAL_MAX_LINKS" in line and "3000" in line
    assert not (tmp_path / "o.csv").exists()


def test_1e5_fixed_links_are_refused_in_seconds(tmp_path):
    """10^5 fixed links took minutes to load."""
    (tmp_path / "star.urdf").write_text(_star(100_000))
    _child_one_error(["simulate", tmp_path / "star.urdf", "--marker", "1=l5", "-o",
                      tmp_path / "o.csv"], "100000 links, more than the limit of 1000")


def test_kincal_max_links_lifts_the_limit_up_to_its_cap(tmp_path):
    (tmp_path / "c.urdf").write_text(_chain(1500, movable=6))
    robot = None
    old = os.environ.get("KINCAL_MAX_LINKS")
    try:
        os.environ["KINCAL_MAX_LINKS"] = "1500"
        robot = kp.load_robot(tmp_path / "c.urdf")
        os.environ["KINCAL_MAX_LINKS"] = "5000"
        with pytest.raises(kp.KincalError, match="KINCAL_MAX_LINKS='5000': expected a whole "
                                                 "number from 1 to 3000"):
            kp.load_robot(tmp_path / "c.urdf")
    finally:
        if old is None:
            os.environ.pop("KINCAL_MAX_LINKS")
        else:
            os.environ.update(KINCAL_MAX_LINKS=old)
    assert len(robot.joint_names) == 6 and robot.model.nframes >= 3000
    with pytest.raises(RobotLoadError, match="1500 links, more than the limit of 1000.*"
                                             "KINCAL_MAX_LINKS=1500"):
        kp.load_robot(tmp_path / "c.urdf")


def test_a_chain_deeper_than_the_stack_allows_is_refused(tmp_path):
    """The crash is the chain's depth against the stack: with 4 MB, 2000 levels crashed
    Pinocchio (measured: 1800 load, 2000 crash); the link limit alone would let it through."""
    (tmp_path / "c.urdf").write_text(_chain(2500))
    _child_one_error(["simulate", tmp_path / "c.urdf", "--marker", "1=l5", "-o",
                      tmp_path / "o.csv"],
                     "a chain 2499 joints deep", env={"KINCAL_MAX_LINKS": "2500"},
                     stack=4 * 1024 * 1024)
    # a flat tree as big loads: the count is not what crashes
    star = _star(2500).replace('type="fixed"><parent link="l0"/><child link="l1"/><origin '
                               'xyz="0.01 0 0"/>',
                               f'type="revolute"><parent link="l0"/><child link="l1"/><axis '
                               f'xyz="0 0 1"/>{LIMIT}', 1)
    (tmp_path / "s.urdf").write_text(star)
    rc, err, peak, dt = _child(["simulate", tmp_path / "s.urdf", "--marker", "1=l1", "-n", "5",
                                "--params", "offsets", "-o", tmp_path / "o.csv"],
                               env={"KINCAL_MAX_LINKS": "2500"}, stack=4 * 1024 * 1024)
    assert rc == 0, err[-2000:]


def test_too_many_movable_joints_are_refused_before_pinocchio_allocates(tmp_path):
    """Pinocchio's work data grow as nv^3: a `simulate` of 1000 revolute joints (1001 links,
    under the link limit) filled 24 GB; 500 took 8 GB and 26 s."""
    (tmp_path / "c.urdf").write_text(_chain(1000))
    line = _child_one_error(["simulate", tmp_path / "c.urdf", "--marker", "1=l999", "-o",
                             tmp_path / "o.csv"],
                            "999 movable degrees of freedom, more than the limit of 100")
    assert "KINCAL_MAX_DOF lifts the limit to 200 at most" in line
    (tmp_path / "c150.urdf").write_text(_chain(151))
    with pytest.raises(RobotLoadError, match="150 movable degrees of freedom.*KINCAL_MAX_DOF=150"):
        kp.load_robot(tmp_path / "c150.urdf")
    old = os.environ.get("KINCAL_MAX_DOF")
    try:
        os.environ["KINCAL_MAX_DOF"] = "150"
        assert kp.load_robot(tmp_path / "c150.urdf").model.nv == 150
    finally:
        os.environ.pop("KINCAL_MAX_DOF") if old is None else os.environ.update(KINCAL_MAX_DOF=old)


# ----------------------------------------------------------------------------- urdfdom's stderr
def test_urdfdom_complaints_are_inside_our_error_line(tmp_path, capfd):
    """urdfdom printed 'Error: ... at line 274 in .../model.cpp' on fd 2 before our line."""
    two_roots = TWO.replace('<link name="tip"/>', '<link name="tip"/><link name="other"/>')
    (tmp_path / "r.urdf").write_text(two_roots)
    rc = main(["simulate", str(tmp_path / "r.urdf"), "--marker", "1=tip", "-o",
               str(tmp_path / "o.csv")])
    err = capfd.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2
    assert len(lines) == 1 and lines[0].startswith("kincal: error:"), err
    assert "Pinocchio could not build the model" in lines[0]
    assert "urdfdom: Failed to find root link: Two root links found: [base] and [other]" in lines[0]
    assert "model.cpp" not in lines[0]


def test_urdfdom_complaints_on_a_load_that_works_become_a_note(tmp_path, capfd):
    bad_mass = TWO.replace('<link name="l1"/>', '<link name="l1"><inertial><mass value="abc"/>'
                           '<inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/>'
                           '</inertial></link>')
    (tmp_path / "m.urdf").write_text(bad_mass)
    robot = kp.load_robot(tmp_path / "m.urdf")
    assert capfd.readouterr().err == ""
    assert any("urdfdom: Inertial: mass [abc] is not a float" in n for n in robot.notes)
    robot = kp.load_robot("cmm3dof")  # a clean load: no note
    assert not any("urdfdom" in n for n in robot.notes)


# ----------------------------------------------------------------------------- nothing moves
@pytest.mark.parametrize("name,text,culprit", [
    ("nojoint", '<robot name="n"><link name="base"/></robot>',
     "the robot has no movable joint (it declares no joint): nothing to calibrate"),
    ("fixedonly", '<robot name="f"><link name="base"/><link name="tip"/><joint name="j" '
     'type="fixed"><parent link="base"/><child link="tip"/><origin xyz="0.1 0 0"/></joint></robot>',
     "the robot has no movable joint (its 1 joint(s) are fixed): nothing to calibrate"),
])
def test_a_robot_without_movable_joints_is_refused_at_load(tmp_path, capsys, name, text, culprit):
    """It gave 'unexpected ValueError: need at least one array to concatenate'."""
    (tmp_path / f"{name}.urdf").write_text(text)
    _one_error(["simulate", tmp_path / f"{name}.urdf", "--marker", "1=tip", "-o",
                tmp_path / "o.csv"], capsys, tmp_path, f"{name}.urdf: {culprit}")


@pytest.mark.parametrize("command", ["simulate", "calibrate", "plan"])
def test_a_marker_on_the_base_is_refused_where_the_problem_is_built(tmp_path, capsys, command):
    (tmp_path / "two.urdf").write_text(TWO)
    robot = kp.load_robot(tmp_path / "two.urdf")
    kp.write_csv(kp.simulate(robot, 12, {1: "tip"}, seed=0).measurements, tmp_path / "d.csv")
    argv = {"simulate": ["simulate", tmp_path / "two.urdf", "-o", tmp_path / "o.csv"],
            "calibrate": ["calibrate", tmp_path / "two.urdf", tmp_path / "d.csv", "--quiet"],
            "plan": ["plan", tmp_path / "two.urdf", "-o", tmp_path / "o.csv", "-n", "10",
                     "--candidates", "50"]}[command]
    _one_error(argv + ["--marker", "1=base"], capsys, tmp_path,
               "marker 1's link base is not moved by any joint: nothing to calibrate")
    # with another marker that the joints move, a marker on the base is legal
    sim = kp.simulate(robot, 12, {1: "tip", 2: "base"}, seed=0)
    assert len(sim.measurements) == 12


# ----------------------------------------------------------------------------- absurd numbers
@pytest.mark.parametrize("old,new,culprit", [
    ('<origin xyz="0.3 0 0"/>', '<origin xyz="1e308 0 0"/>',
     "joint 'joint2': <origin xyz='1e+308 0 0'> is not finite or beyond 1000 m"),
    ('<origin xyz="0.3 0 0"/>', '<origin xyz="0.3 nan 0"/>',
     "joint 'joint2': <origin xyz='0.3 nan 0'>"),
    ('<origin xyz="0.3 0 0"/>', '<origin xyz="0.3 0 0" rpy="0 0 1e9"/>',
     "joint 'joint2': <origin rpy='0 0 1e+09'> is not finite or beyond 100 rad"),
    ('<axis xyz="0 1 0"/>', '<axis xyz="0 1e308 1e308"/>',
     "joint 'joint2': <axis xyz='0 1e308 1e308'>"),
])
def test_absurd_joint_geometry_is_refused_at_load(tmp_path, capsys, old, new, culprit):
    """An origin of 1e308 loaded, then calibrate blamed the sigmas."""
    assert old in TWO
    (tmp_path / "r.urdf").write_text(TWO.replace(old, new))
    _one_error(["simulate", tmp_path / "r.urdf", "--marker", "1=tip", "-o", tmp_path / "o.csv"],
               capsys, tmp_path, "r.urdf:")
    with pytest.raises(RobotLoadError) as exc:
        kp.load_robot(tmp_path / "r.urdf")
    assert culprit in str(exc.value)


def test_large_finite_limits_stay_the_unbounded_convention(tmp_path):
    """example-robot-data's iris.urdf writes +-1e16 for an unbounded revolute joint."""
    (tmp_path / "r.urdf").write_text(TWO.replace('lower="-2" upper="2"',
                                                 'lower="-1e16" upper="1e16"'))
    lo, hi = kp.load_robot(tmp_path / "r.urdf").joint_limits()
    assert np.allclose(hi, np.pi)


@pytest.mark.parametrize("reference,culprit", [
    ("", None),
    ('<kincal:reference joint="crank_j" value="0.5"/>', None),
    ('<kincal:reference joint="crank_j" value="1e308"/>',
     "<kincal:reference joint='crank_j'>: value='1e308': beyond 100"),
    ('<kincal:reference joint="crank_j" value="3"/>',
     "<kincal:reference joint='crank_j'>: value 3 is outside the joint's limits [-2, 2]"),
])
def test_loop_reference_values_are_checked(tmp_path, reference, culprit):
    """A reference of 1e308 gave 'do not close ... at actuated [0.0]'."""
    (tmp_path / "f.urdf").write_text(FOURBAR.replace("REFERENCE", reference))
    if culprit is None:
        assert kp.load_robot(tmp_path / "f.urdf").loops
        return
    with pytest.raises(LoopDefinitionError) as exc:
        kp.load_robot(tmp_path / "f.urdf")
    assert culprit in str(exc.value) and "f.urdf:" in str(exc.value)


@pytest.mark.parametrize("old,new,culprit", [
    ('<kincal:frame link="coupler" xyz="0.3 0 0"/>',
     '<kincal:frame link="coupler" xyz="1e308 0 0"/>',
     "<kincal:loop name='close'> frame on 'coupler': xyz='1e308 0 0': beyond 1000"),
    ('<kincal:frame link="rocker" xyz="0 0.1 0"/>',
     '<kincal:frame link="rocker" xyz="0 0.1 0" rpy="1e300 0 0"/>',
     "<kincal:loop name='close'> frame on 'rocker': rpy='1e300 0 0': beyond 100"),
    ("REFERENCE", '<kincal:parameter name="p" loop="close" side="a" component="tx" scale="1e300"/>',
     "<kincal:parameter name='p'>: scale='1e300': beyond 1000"),
    ("REFERENCE", '<kincal:parameter name="p" loop="close" side="a" component="tx" '
     'tolerance="1e308" unit="mm"/>', "<kincal:parameter name='p'>: tolerance 1e308 mm is beyond"),
])
def test_loop_definition_numbers_are_bounded(tmp_path, capsys, old, new, culprit):
    assert old in FOURBAR
    (tmp_path / "f.urdf").write_text(FOURBAR.replace(old, new).replace("REFERENCE", ""))
    line = _one_error(["view", tmp_path / "f.urdf", "--static", tmp_path / "v.html"], capsys,
                      tmp_path, culprit)
    assert "f.urdf:" in line


# ----------------------------------------------------------------------------- loop sidecar
@pytest.mark.parametrize("yaml_text,culprit", [
    ("closed_loop: 0.0\ntype: [3d]\nname_mot: [joint1]\n",
     "closed_loop: expected a list, got float 0.0"),
    ("closed_loop: ''\ntype: [3d]\nname_mot: [joint1]\n", "closed_loop: expected a list, got str"),
    ("closed_loop: [[base, tip]]\ntype: 0\nname_mot: [joint1]\n",
     "type: expected a list, got int 0"),
    ("closed_loop: [[base, tip]]\ntype: [3d]\nname_mot: false\n",
     "name_mot: expected a list, got bool"),
    ("closed_loop: []\ntype: []\nname_mot: []\njoint_name: 0\n", "joint_name: expected a list"),
])
def test_a_sidecar_of_wrong_types_is_refused_naming_the_key(tmp_path, capsys, yaml_text, culprit):
    """``closed_loop: 0.0`` silently gave a robot without loops."""
    (tmp_path / "two.urdf").write_text(TWO)
    (tmp_path / "robot.yaml").write_text(yaml_text)
    line = _one_error(["simulate", tmp_path / "two.urdf", "--marker", "1=tip", "-o",
                       tmp_path / "o.csv"], capsys, tmp_path, culprit)
    assert f"{tmp_path / 'robot.yaml'}:" in line


# ----------------------------------------------------------------------------- marker on a joint
def test_a_marker_on_a_joint_frame_is_exported_on_its_child_link(tmp_path, ur10, capsys):
    """--marker 1=wrist_3_joint: the exported URDF lacked the marker frame, and the note
    saying so was never printed."""
    sim = kp.simulate(ur10, 40, {1: "wrist_3_joint"}, seed=3)
    kp.write_csv(sim.measurements, tmp_path / "d.csv")
    out = tmp_path / "c.urdf"
    assert main(["calibrate", "ur10", str(tmp_path / "d.csv"), "--marker", "1=wrist_3_joint",
                 "--params", "full", "--quiet", "--export-urdf", str(out)]) == 0
    err = capsys.readouterr().err
    assert ("note: marker 1: 'wrist_3_joint' is not a link; exported on the link that carries "
            "it, 'wrist_3_link'") in err
    plain = pin.buildModelFromUrdf(str(out))
    f = plain.frames[plain.getFrameId("kincal_marker1")]
    assert plain.frames[f.parentFrame].name == "kincal_marker1_joint"
    data = plain.createData()
    q = sim.measurements.q[5]
    pin.framesForwardKinematics(plain, data, q)
    pred = (data.oMf[plain.getFrameId("kincal_sensor")].inverse()
            * data.oMf[plain.getFrameId("kincal_marker1")])
    assert np.linalg.norm(pred.translation - sim.measurements.markers[0].position[5]) < 5e-4


# ----------------------------------------------------------------------------- view --actuated
def test_view_warns_of_actuated_values_beyond_the_limits(tmp_path, capsys):
    """view hybrid5dof --actuated 100,... drew a pose far beyond the limits, silently."""
    assert main(["view", "hybrid5dof", "--actuated", "100,0,0,0,0", "--static",
                 str(tmp_path / "v.html")]) == 0
    err = capsys.readouterr().err
    warns = [ln for ln in err.splitlines() if ln.startswith("warning: --actuated")]
    assert warns == ["warning: --actuated: theta1 = 100 beyond its limits [-2.9, 2.9] rad: the "
                     "pose drawn is not one the robot can reach"], err
    assert main(["view", "hybrid5dof", "--actuated", "0.1,0,0,0,0", "--static",
                 str(tmp_path / "w.html")]) == 0
    assert "warning: --actuated" not in capsys.readouterr().err
