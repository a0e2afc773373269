"""Loop layer: definitions, closure on Pinocchio constraint models, derivatives, errors."""

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import kincal_pin as kp
from kincal_pin.errors import LoopDefinitionError, LoopNotClosed, RobotLoadError
from kincal_pin.loops.fourbar import first_order_error, output_angle

CHAIN = Path(__file__).parent / "data" / "fourbar_chain.urdf.xacro"
NOMINAL = dict(l1_1=0.100, l2_1=0.050, l3_1=0.100, l4_1=0.050, l1_2=0.074, l2_2=0.040,
               l3_2=0.074, l4_2=0.040, l1_3=0.024, l2_3=0.030, l3_3=0.024, l4_3=0.030)


def _chain(stages=1, **lengths):
    args = {**NOMINAL, **lengths}
    return kp.load_robot(CHAIN, stages=stages, **{k: repr(float(v)) for k, v in args.items()})


def _joint(robot, cl, q, name):
    return q[robot.model.joints[robot.model.getJointId(name)].idx_q]


def test_ideal_parallelogram_transmits_exactly():
    robot = _chain(3)
    cl = robot.closed_loop()
    for phi in np.linspace(0.3, 2.8, 12):
        q = cl.solve([phi])
        for k in (1, 2, 3):
            assert abs(_joint(robot, cl, q, f"output_{k}") - phi) < 1e-12


def test_perturbed_fourbar_matches_freudenstein():
    d = dict(l1_1=0.1004, l2_1=0.0497, l3_1=0.0995, l4_1=0.0503)
    robot = _chain(1, **d)
    cl = robot.closed_loop()
    worst = 0.0
    for phi in np.linspace(0.4, 2.7, 15):
        q = cl.solve([phi])
        exact = output_angle(phi, d["l1_1"], d["l2_1"], d["l3_1"], d["l4_1"])
        worst = max(worst, abs(_joint(robot, cl, q, "output_1") - exact))
    assert worst < 1e-10


def test_seed002_eq7_is_first_order():
    """The gap between the closed loop and eq. 7 shrinks as the square of the length error."""
    phi = 1.1
    gaps = []
    for scale in (1.0, 0.5, 0.25):
        dl = scale * np.array([4e-4, -3e-4, -5e-4, 3e-4])
        lengths = np.array([0.1, 0.05, 0.1, 0.05]) + dl
        robot = _chain(1, l1_1=lengths[0], l2_1=lengths[1], l3_1=lengths[2], l4_1=lengths[3])
        q = robot.closed_loop().solve([phi])
        actual = _joint(robot, None, q, "output_1") - phi
        predicted = first_order_error(phi, 0.05, *dl)
        assert abs(predicted) > 1e-4 * scale  # a real effect, not zero
        gaps.append(abs(actual - predicted))
    assert 3.0 < gaps[0] / gaps[1] < 5.0 and 3.0 < gaps[1] / gaps[2] < 5.0


def test_multistage_chain_composes_as_eqs_8_9():
    """The closed loops equal the exact composition of the stages (eq. 9) to 1e-10, and the
    first-order composition (eqs. 7-8) to second order in the length errors."""
    d = dict(l1_1=0.1003, l2_1=0.0498, l3_1=0.0996, l4_1=0.0501,
             l1_2=0.0742, l2_2=0.0399, l3_2=0.0737, l4_2=0.0402,
             l1_3=0.0241, l2_3=0.0302, l3_3=0.0238, l4_3=0.0299)
    gaps = []
    for scale in (1.0, 0.5):
        lengths = {k: NOMINAL[k] + scale * (v - NOMINAL[k]) for k, v in d.items()}
        robot = _chain(3, **lengths)
        cl = robot.closed_loop()
        gap = 0.0
        for phi in (0.6, 1.0, 1.5, 2.2):
            q = cl.solve([phi])
            exact, first = phi, phi
            for k in (1, 2, 3):
                L = [lengths[f"l{i}_{k}"] for i in (1, 2, 3, 4)]
                exact = output_angle(exact, *L)  # eq. 9: each stage's input is the previous output
                n = [NOMINAL[f"l{i}_{k}"] for i in (1, 2, 3, 4)]
                first = first + first_order_error(first, n[1], *(np.array(L) - n))  # eq. 8
                assert abs(_joint(robot, cl, q, f"output_{k}") - exact) < 1e-10
            gap = max(gap, abs(exact - first))
        gaps.append(gap)
    assert 3.0 < gaps[0] / gaps[1] < 5.0


def test_derivatives_against_finite_differences():
    d = dict(l1_1=0.1004, l2_1=0.0497, l3_1=0.0995, l4_1=0.0503)
    robot = _chain(2, **d)
    cl = robot.closed_loop()
    fid = cl.model.getFrameId("output_2_link")
    phi, eps = 1.1, 1e-7
    q = cl.solve([phi])

    def fk(model_cl, a):
        qq = model_cl.solve([a])
        data = model_cl.model.createData()
        pin.framesForwardKinematics(model_cl.model, data, qq)
        return data.oMf[fid].copy()

    M0 = fk(cl, phi)
    J = cl.frame_jacobian(fid, q)
    Jfd = pin.log6(M0.inverse() * fk(cl, phi + eps)).vector / eps
    assert np.abs(J[:, 0] - Jfd).max() < 1e-6
    # geometric parameters: joint placement twists, loop frame twists, reading offsets; the
    # loops re-closed on a perturbed copy of the model
    Jp = cl.frame_parameter_jacobian(fid, q)
    lay = cl.layout
    assert Jp.shape == (6, lay.n)
    rng = np.random.default_rng(0)
    cols = list(rng.choice(lay.n_joint_columns, 6, replace=False))
    cols += list(range(lay.loop_frame_columns(0, "a").start, lay.loop_frame_columns(0, "b").stop))
    cols += list(lay.offset_columns)
    for col in cols:
        pert = []
        for s in (+1, -1):
            m2 = cl.model.copy()
            xi = np.zeros(6)
            a = phi
            if col < lay.n_joint_columns:
                j, k = int(col // 6 + 1), int(col % 6)
                xi[k] = s * eps
                m2.jointPlacements[j] = m2.jointPlacements[j] * pin.exp6(xi)
            elif col in lay.offset_columns:
                a = phi + s * eps
            else:
                side = "a" if col < lay.loop_frame_columns(0, "b").start else "b"
                xi[(col - lay.loop_frame_columns(0, side).start)] = s * eps
                f = m2.frames[cl.loop_frames[0][0 if side == "a" else 1]]
                f.placement = f.placement * pin.exp6(xi)
                m2.frames[cl.loop_frames[0][0 if side == "a" else 1]] = f
            pert.append(fk(type(cl)(m2, cl.spec, q), a))
        fd = pin.log6(pert[1].inverse() * pert[0]).vector / (2 * eps)
        assert np.abs(Jp[:, col] - fd).max() < 1e-5, col


def test_unreachable_raises_loop_not_closed():
    robot = _chain(1, l3_1=0.055)  # coupler far too short: closes only near the fold
    with pytest.raises(LoopNotClosed) as e:
        cl = robot.closed_loop()
        cl.solve([2.5])
    assert e.value.loops == ["stage1"] and e.value.residual > 1e-3


def test_singularity_measure():
    cl = _chain(1).closed_loop()
    near_fold = cl.closeness_to_singularity(cl.solve([0.02]))
    good = cl.closeness_to_singularity(cl.solve([1.5]))
    assert near_fold < 0.05 * good


BASE = """<?xml version="1.0"?>
<robot name="fb" xmlns:kincal="https://kincal-pin.org/loops">
  <link name="ground"/><link name="crank"/><link name="coupler"/><link name="out"/>
  <joint name="motor" type="revolute"><parent link="ground"/><child link="crank"/>
    <axis xyz="0 0 1"/><limit lower="-6" upper="6" effort="1" velocity="1"/></joint>
  <joint name="cj" type="revolute"><parent link="crank"/><child link="coupler"/><origin xyz="0.05 0 0"/>
    <axis xyz="0 0 1"/><limit lower="-6" upper="6" effort="1" velocity="1"/></joint>
  <joint name="oj" type="revolute"><parent link="ground"/><child link="out"/><origin xyz="0.1 0 0"/>
    <axis xyz="0 0 1"/><limit lower="-6" upper="6" effort="1" velocity="1"/></joint>
  LOOPS
</robot>"""  # noqa: E501 (description text: one element a line)
GOOD = """<kincal:actuated joints="motor"/>
  <kincal:reference joint="motor" value="1"/><kincal:reference joint="cj" value="-1"/>
  <kincal:reference joint="oj" value="1"/>
  <kincal:loop name="L" type="planar">
    <kincal:frame link="coupler" xyz="0.1 0 0"/>
    <kincal:frame link="out" xyz="0.05 0 0"/>
  </kincal:loop>"""


def _load(tmp_path, loops):
    p = tmp_path / "fb.urdf"
    p.write_text(BASE.replace("LOOPS", loops))
    return kp.load_robot(p)


def test_good_definition_closes(tmp_path):
    cl = _load(tmp_path, GOOD).closed_loop()
    assert np.allclose(cl.solve([0.7]), [0.7, -0.7, 0.7], atol=1e-12)


@pytest.mark.parametrize("edit,pattern", [
    (('link="out" xyz', 'link="outt" xyz'),
     r"fb.urdf:\d+: <kincal:loop name='L'>: frame link 'outt' is not a link"),
    (('type="planar"', 'type="hinge"'),
     r"fb.urdf:\d+: <kincal:loop name='L'>: type 'hinge' is not one of planar, point, rigid"),
    (('<kincal:actuated joints="motor"/>', ''),
     r"fb.urdf:\d+: the robot has loops but no <kincal:actuated"),
    (('joints="motor"', 'joints="motr"'),
     r"fb.urdf:\d+: <kincal:actuated>: joint 'motr' is not a joint"),
    (('<kincal:frame link="out" xyz="0.05 0 0"/>', ''),
     r"needs exactly two <kincal:frame>, found 1"),
    (('xyz="0.1 0 0"/>\n', 'xyz="0.1 0"/>\n'), r"xyz='0.1 0': needs 3 finite numbers"),
    (('<kincal:actuated', '<kincal:actuatd'), r"unknown element <kincal:actuatd>"),
])
def test_malformed_definitions_name_element_and_line(tmp_path, edit, pattern):
    text = GOOD.replace(*edit)
    assert text != GOOD
    with pytest.raises(LoopDefinitionError, match=pattern) as e:
        _load(tmp_path, text)
    assert e.value.line is not None


PARAM = ('<kincal:parameter name="L.l_t" loop="L" side="a" component="tx" tolerance="0.1" '
         'unit="mm"/>')


@pytest.mark.parametrize("param,pattern", [
    ('<kincal:parameter name="p" joint="motr" component="tx"/>', r"joint 'motr' is not a joint"),
    ('<kincal:parameter name="p" loop="LL" side="a" component="tx"/>', r"loop 'LL' is not a loop"),
    ('<kincal:parameter name="p" loop="L" side="c" component="tx"/>', r"side='c' is not a or b"),
    ('<kincal:parameter name="p" joint="motor" component="tw"/>', r"component 'tw' is not one of"),
    ('<kincal:parameter name="p" joint="motor" component="tx" tolerance="1" unit="deg"/>',
     r"unit 'deg' is not a unit of length"),
    ('<kincal:parameter name="p" joint="motor" component="tx" tolerance="-1" unit="mm"/>',
     r"tolerance must be positive"),
    ('<kincal:parameter name="p" joint="oj" component="offset"/>', r"'oj' is not actuated"),
    (PARAM + PARAM, r"<kincal:parameter name='L.l_t'> declared twice"),
    ('<kincal:parameter name="p"><kincal:term joint="motor" component="tx"/>'
     '<kincal:term joint="motor" component="rx"/></kincal:parameter>', r"mix lengths and angles"),
])
def test_malformed_parameter_declarations_name_element_and_line(tmp_path, param, pattern):
    with pytest.raises(LoopDefinitionError, match=pattern) as e:
        _load(tmp_path, GOOD + "\n" + param)
    assert e.value.line is not None


def test_declared_parameters_move_what_they_say(tmp_path):
    """Hand-built expectations: a coupler-length parameter of +1 mm moves its loop frame
    1 mm along the frame's x; a parent-frame term moves the joint origin along the parent's
    axes; an offset term shifts the reading."""
    from kincal_pin.parameters import LoopGeometryErrors
    robot = _load(tmp_path, GOOD + PARAM + (
        '<kincal:parameter name="m.z" joint="oj" component="tz" in="parent" tolerance="1" '
        'unit="mm"/>'
        '<kincal:parameter name="m.q0" joint="motor" component="offset" tolerance="0.5" '
        'unit="deg"/>'))
    blk = LoopGeometryErrors.for_physical(robot.model, robot.loops)
    assert [p.name for p in blk.parameters] == ["L.l_t", "m.z", "m.q0"]
    assert np.allclose(blk.tolerances, [1e-4, 1e-3, np.deg2rad(0.5)])
    m = robot.model.copy()
    blk.apply(m, np.array([1e-3, 2e-3, 0.0]))
    fa = m.getFrameId("kincal_loop_L_a")
    d = m.frames[fa].placement.translation - robot.model.frames[fa].placement.translation
    assert np.allclose(d, robot.model.frames[fa].placement.rotation @ [1e-3, 0, 0], atol=1e-15)
    j = m.getJointId("oj")
    M0, M1 = robot.model.jointPlacements[j], m.jointPlacements[j]
    assert np.allclose(M1.translation - M0.translation, [0, 0, 2e-3], atol=1e-15)
    assert np.allclose(M1.rotation, M0.rotation)
    dv = blk.offsets(np.array([0.0, 0.0, 0.01]), m.nv)
    assert dv[m.joints[m.getJointId("motor")].idx_v] == pytest.approx(0.01)


def test_overconstraining_loop_is_refused(tmp_path):
    """A 6-D weld on a planar four-bar closes at the reference (the frames are aligned there)
    but gives 6 equations for 2 passive joints: refused, naming the loop and its line."""
    text = GOOD.replace('type="planar"', 'type="rigid"').replace(
        '<kincal:frame link="coupler" xyz="0.1 0 0"/>', '<kincal:frame link="coupler" xyz="0.1 0 '
                                                        '0" rpy="0 0 1"/>')
    robot = _load(tmp_path, text)
    with pytest.raises(LoopDefinitionError,
                       match=r"fb.urdf:\d+: loops \(L\) over-constrain the tree: 6 closure "
                             r"equations"):
        robot.closed_loop()


@pytest.mark.parametrize("kind", ["planar", "point", "rigid"])
def test_closure_residual_jacobian_against_finite_differences(tmp_path, kind):
    """Jacobians of the closure residuals built on Pinocchio's constraint models (the
    rigid one through Jlog6) at an open configuration, every kind."""
    text = GOOD.replace('type="planar"', f'type="{kind}"').replace(
        '<kincal:frame link="coupler" xyz="0.1 0 0"/>', '<kincal:frame link="coupler" xyz="0.1 '
                                                        '0.01 0.02" rpy="0.3 -0.2 1"/>')
    robot = _load(tmp_path, text)
    from kincal_pin.loops.closure import ClosedLoop
    cl = ClosedLoop(robot.model, robot.loops)
    q = np.array([0.7, -0.4, 1.3])
    r, J = cl.residual(q)
    eps = 1e-7
    Jfd = np.column_stack([(cl.residual(q + eps * e, False)[0] - cl.residual(q - eps * e,
                                                                             False)[0]) / (2 * eps)
                           for e in np.eye(3)])
    assert np.abs(r).max() > 1e-3  # open: a real test of the derivative, not of zero
    assert np.abs(J - Jfd).max() < 1e-7


@settings(max_examples=150, deadline=2000,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.sampled_from([
    "<kincal:loop", " name=\"L\"", " type=\"point\"", " type=\"planar\"", " type=\"x\"", ">",
    "</kincal:loop>", "<kincal:frame link=\"out\"", " link=\"crank\"", " xyz=\"1 2 3\"",
    " xyz=\"nan 0 0\"", " rpy=\"0 0\"", "/>", "<kincal:actuated joints=\"motor\"/>",
    "<kincal:actuated joints=\"\"/>", "<kincal:reference joint=\"cj\" value=\"q\"/>", "<", "&",
    "\"",
]), max_size=14))
def test_loop_parser_fuzz_never_crashes(tmp_path, pieces):
    try:
        _load(tmp_path, "".join(pieces))
    except RobotLoadError:  # LoopDefinitionError is one; malformed XML is another
        pass


def test_mjcf_equality_connect_loops():
    path = Path(__file__).parent / "data" / "fourbar.mjcf.xml"
    robot = kp.load_robot(path)
    assert robot.loops.actuated == ["motor"] and [lp.kind for lp in robot.loops.loops] == ["point"]
    robot.loops.reference.update({"motor": 1.0, "cj": -1.0, "oj": 1.0})
    cl = robot.closed_loop()
    assert np.allclose(cl.solve([0.7]), [0.7, -0.7, 0.7], atol=1e-12)
    assert any("redundant" in n for n in robot.notes)  # 3D connect on a planar four-bar


def test_mjcf_with_several_root_bodies_is_refused(tmp_path):
    p = tmp_path / "two.xml"
    p.write_text('<mujoco><worldbody><body name="a"/><body name="b"/></worldbody></mujoco>')
    with pytest.raises(RobotLoadError,
                       match=r"only the first <body> under <worldbody>; this file has 2 \(a, b\)"):
        kp.load_robot(p)


def test_gepetto_yaml_sidecar(tmp_path):
    urdf = BASE.replace("LOOPS", "").replace('<link name="out"/>',
                                             '<link name="out"/><link name="pa"/><link name="pb"/>')
    urdf = urdf.replace("</robot>",
                        """<joint name="fa" type="fixed"><parent link="coupler"/><child link="pa"/><origin xyz="0.1 0 0"/></joint>
  <joint name="fb" type="fixed"><parent link="out"/><child link="pb"/><origin xyz="0.05 0 0"/></joint></robot>""")  # noqa: E501 (description text)
    (tmp_path / "fb.urdf").write_text(urdf)
    (tmp_path / "robot.yaml").write_text("closed_loop: [['pa', 'pb']]\ntype: ['3d']\nname_mot: "
                                         "['mot']\n")
    robot = kp.load_robot(tmp_path / "fb.urdf")
    assert robot.loops.actuated == ["motor"] and robot.loops.loops[0].kind == "point"
    assert any("robot.yaml" in n for n in robot.notes)
    (tmp_path / "robot.yaml").write_text("closed_loop: [['pa', 'pz']]\ntype: ['3d']\nname_mot: "
                                         "['mot']\n")
    with pytest.raises(LoopDefinitionError, match="robot.yaml.*'pz' is not a link"):
        kp.load_robot(tmp_path / "fb.urdf")


def test_trajectory_fk_reusing_the_last_closure_equals_a_fresh_walk():
    """Forward kinematics along a trajectory takes each walk's first predictor from the last
    closure's Jacobian; the closed configurations equal those of walks that evaluate it."""
    robot = kp.load_robot("docking_pus")
    cl = robot.closed_loop()
    q0 = cl.q.copy()
    t = np.linspace(0, 1, 40)
    qa = cl.q[cl.actuated_q][None] + 0.02 * np.column_stack(
        [np.sin(2 * np.pi * (t + k / 6)) for k in range(len(cl.actuated_q))])
    calls = []
    real = cl.residual
    cl.residual = lambda q, jacobian=True: calls.append(1) or real(q, jacobian)
    cl.q = q0.copy()
    warm = np.array([cl.solve(a) for a in qa])
    n_warm = len(calls)
    cl.q, cl._last_closed = q0.copy(), None
    fresh = []
    for a in qa:
        cl._last_closed = None  # every walk evaluates its start's closure
        fresh.append(cl.solve(a))
    assert np.abs(warm - np.array(fresh)).max() < 1e-9
    assert n_warm <= len(calls) - n_warm - (len(qa) - 1)  # one closure evaluation fewer per pose
    assert max(cl.loop_residuals(warm[-1]).values()) < 1e-9


def test_closure_finishes_by_a_simplified_newton_step_at_round_off():
    """Along a trajectory the closure's last step keeps its Jacobian (FINISH_RESIDUAL): two
    closure Jacobians per pose at most, and every pose closed below the solver's tolerance,
    as tightly as the full Newton iteration closes it."""
    from kincal_pin.loops import closure
    robot = kp.load_robot("docking_pus")
    cl = robot.closed_loop()
    t = np.linspace(0, 1, 30)
    qa = cl.q[cl.actuated_q][None] + 0.02 * np.column_stack(
        [np.sin(2 * np.pi * (t + k / 6)) for k in range(len(cl.actuated_q))])
    with_j = []
    real = cl.residual
    first = cl.solve(qa[0])  # from the reference: the walk's own closure first
    cl.residual = lambda q, jacobian=True: with_j.append(jacobian) or real(q, jacobian)
    qs = np.array([first] + [cl.solve(a) for a in qa[1:]])
    cl.residual = real
    assert sum(with_j) <= 2 * (len(qa) - 1)
    assert max(max(cl.loop_residuals(q).values()) for q in qs) < cl.tol
    # the same poses closed with the finishing step only at the tolerance itself
    old, closure.FINISH_RESIDUAL = closure.FINISH_RESIDUAL, cl.tol
    try:
        ref = robot.closed_loop()
        qr = np.array([ref.solve(a) for a in qa])
    finally:
        closure.FINISH_RESIDUAL = old
    assert np.abs(qs - qr).max() < 1e-10
