"""The CSV contract and the array API; every error names file, row and column."""

import numpy as np
import pytest

from kincal_pin.errors import MeasurementError, NotEnoughData, UnknownJoint
from kincal_pin.measurements import KincalWarning, from_arrays, read_csv, write_csv
from kincal_pin.simulate import simulate

JOINTS = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
          "wrist_2_joint", "wrist_3_joint"]


def _csv(tmp_path, header, rows, name="m.csv"):
    p = tmp_path / name
    p.write_text(",".join(header) + "\n"
                 + "\n".join(",".join(str(c) for c in r) for r in rows) + "\n")
    return p


def _good_rows(n=3):
    rng = np.random.default_rng(0)
    return [list(rng.uniform(-1, 1, 3)) + list(rng.uniform(-1, 1, 6)) + ["note"] for _ in range(n)]


HEADER = ["x1", "y1", "z1"] + JOINTS + ["comment"]


def test_roundtrip_figaroh_layout(tmp_path, ur10):
    sim = simulate(ur10, 5, {1: "tool0"}, seed=0)
    p = write_csv(sim.measurements, tmp_path / "s.csv")
    header = p.read_text().splitlines()[0].split(",")
    assert header[:6] == ["x1", "y1", "z1", "phix1", "phiy1", "phiz1"]
    m = read_csv(p, {1: "tool0"}, ur10.joint_names)
    assert np.allclose(m.q, sim.measurements.q)
    assert np.allclose(m.markers[0].rotation, sim.measurements.markers[0].rotation, atol=1e-12)


def test_real_data_reads(ur10):
    from conftest import REAL_DATA
    m = read_csv(REAL_DATA / "ur10_camera" / "calibration.csv", {1: "wrist_3_link"},
                 ur10.joint_names)
    assert len(m) == 23 and m.markers[0].has_orientation


def test_other_columns_ignored_with_note(tmp_path, ur10):
    m = read_csv(_csv(tmp_path, HEADER, _good_rows()), {1: "tool0"}, ur10.joint_names)
    assert any("comment" in n for n in m.notes)


def test_unknown_joint_column_lists_robot_joints(tmp_path, ur10):
    h = HEADER[:3] + ["elbow_jointt"] + HEADER[4:]
    with pytest.raises(UnknownJoint) as e:
        read_csv(_csv(tmp_path, h, _good_rows()), {1: "tool0"}, ur10.joint_names)
    assert all(s in str(e.value) for s in ("elbow_jointt", "m.csv", "wrist_3_joint"))


def test_missing_joint_column_listed(tmp_path, ur10):
    h = [c for c in HEADER if c != "wrist_2_joint"]
    rows = [r[:7] + r[8:] for r in _good_rows()]
    m = read_csv(_csv(tmp_path, h, rows), {1: "tool0"}, ur10.joint_names)
    with pytest.raises(MeasurementError,
                       match="missing joint column.*wrist_2_joint.*robot's joints"):
        m.bind(ur10)


def test_non_numeric_cell_names_row_and_column(tmp_path, ur10):
    rows = _good_rows()
    rows[1][4] = "1,2".replace(",", ";")
    with pytest.raises(MeasurementError,
                       match=r"m.csv, row 3, column 'shoulder_lift_joint': '1;2' is not a number"):
        read_csv(_csv(tmp_path, HEADER, rows), {1: "tool0"}, ur10.joint_names)


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf"])
def test_nan_inf_cell_names_row_and_column(tmp_path, ur10, bad):
    rows = _good_rows()
    rows[2][1] = bad
    with pytest.raises(MeasurementError,
                       match=rf"row 4, column 'y1': '{bad}' is not a finite number"):
        read_csv(_csv(tmp_path, HEADER, rows), {1: "tool0"}, ur10.joint_names)


def test_ragged_row(tmp_path, ur10):
    rows = _good_rows()
    rows[0] = rows[0][:-2]
    with pytest.raises(MeasurementError, match="row 2: 8 cells for 10 header columns"):
        read_csv(_csv(tmp_path, HEADER, rows), {1: "tool0"}, ur10.joint_names)


def test_marker_without_link_and_link_without_columns(tmp_path, ur10):
    p = _csv(tmp_path, HEADER, _good_rows())
    with pytest.raises(MeasurementError, match="marker 2 was given a link but the file has no x2"):
        read_csv(p, {1: "tool0", 2: "tool0"}, ur10.joint_names)
    with pytest.raises(MeasurementError, match="marker 1 has columns but no link"):
        read_csv(p, {}, ur10.joint_names)


def test_partial_orientation_columns(tmp_path, ur10):
    h = HEADER[:3] + ["phix1"] + HEADER[3:]
    rows = [r[:3] + [0.1] + r[3:] for r in _good_rows()]
    with pytest.raises(MeasurementError, match="orientation needs phix1, phiy1, phiz1"):
        read_csv(_csv(tmp_path, h, rows), {1: "tool0"}, ur10.joint_names)


def test_degrees_and_millimetres_warn(tmp_path, ur10):
    rows = _good_rows()
    for r in rows:
        r[4] = 90.0  # shoulder_lift_joint in degrees
        r[0] = 850.0  # x1 in millimetres
    with pytest.warns(KincalWarning) as w:
        m = read_csv(_csv(tmp_path, HEADER, rows), {1: "tool0"}, ur10.joint_names)
        m.bind(ur10)
    text = " ".join(str(x.message) for x in w)
    assert "millimetres" in text and "degrees" in text and "shoulder_lift_joint" in text


def test_fewer_rows_than_parameters_gives_both_counts(ur10):
    from kincal_pin.calibrate import calibrate
    sim = simulate(ur10, 6, {1: "tool0"}, orientation=False, seed=0)
    with pytest.raises(NotEnoughData) as e:
        calibrate(ur10, sim.measurements, params="full")
    assert "6 measurement rows give 18 equations" in str(e.value)
    assert e.value.n_params >= 18 and "45 requested" in str(e.value)


def test_arrays_api_checks_in_constructor():
    q = np.zeros((4, 6))
    with pytest.raises(MeasurementError, match="row 3, column 'z1'"):
        pos = np.zeros((4, 3))
        pos[1, 2] = np.nan
        from_arrays(JOINTS, q, {1: {"frame": "tool0", "position": pos}})
    with pytest.raises(MeasurementError, match="marker 1: 3 positions for 4 joint rows"):
        from_arrays(JOINTS, q, {1: {"frame": "tool0", "position": np.zeros((3, 3))}})


def test_arrays_unknown_frame_at_bind(ur10):
    m = from_arrays(JOINTS, np.zeros((4, 6)),
                    {1: {"frame": "flange9", "position": np.zeros((4, 3))}})
    with pytest.raises(Exception, match="flange9"):
        m.bind(ur10)


# ----------------------------------------------------------------- CSV surprises (issue 7, item 10)
def test_duplicated_column_is_an_error(tmp_path, ur10):
    h = HEADER[:-1] + ["elbow_joint"]
    rows = [r[:-1] + [0.3] for r in _good_rows()]
    with pytest.raises(MeasurementError, match=r"m.csv, row 1: column 'elbow_joint' appears twice "
                       r"\(columns 6 and 10\)"):
        read_csv(_csv(tmp_path, h, rows), {1: "tool0"}, ur10.joint_names)
    h = HEADER[:-1] + ["x1"]
    with pytest.raises(MeasurementError, match="column 'x1' appears twice"):
        read_csv(_csv(tmp_path, h, rows), {1: "tool0"}, ur10.joint_names)


def test_marker_number_with_leading_zero_is_an_error(tmp_path, ur10):
    h = HEADER[:-1] + ["x01"]
    rows = [r[:-1] + [0.3] for r in _good_rows()]
    with pytest.raises(MeasurementError, match=r"column 'x01'.*without leading zeros \(x1\)"):
        read_csv(_csv(tmp_path, h, rows), {1: "tool0"}, ur10.joint_names)


@pytest.mark.parametrize("cell", ["1_0", "\u0661", "0x10", "1,5", "", "1.2.3", "--1"])
def test_cells_must_be_plain_ascii_numbers(tmp_path, ur10, cell):
    rows = _good_rows()
    p = tmp_path / "m.csv"
    lines = [",".join(HEADER)] + [",".join(str(c) for c in r) for r in rows]
    cells = lines[2].split(",")
    cells[5] = f'"{cell}"' if "," in cell else cell
    lines[2] = ",".join(cells)
    p.write_text("\n".join(lines) + "\n", encoding="utf-8")
    with pytest.raises(MeasurementError,
                       match=r"m.csv, row 3, column 'elbow_joint': .*not a number"):
        read_csv(p, {1: "tool0"}, ur10.joint_names)


def test_utf8_bom_is_accepted(tmp_path, ur10):
    p = _csv(tmp_path, HEADER, _good_rows())
    p.write_bytes(b"\xef\xbb\xbf" + p.read_bytes())
    m = read_csv(p, {1: "tool0"}, ur10.joint_names)
    assert len(m) == 3


def test_row_numbers_count_blank_lines(tmp_path, ur10):
    rows = _good_rows(4)
    rows[3][2] = "oops"
    p = tmp_path / "m.csv"
    body = [",".join(str(c) for c in r) for r in rows]
    p.write_text("\n" + ",".join(HEADER) + "\n\n" + body[0] + "\n" + body[1] + "\n\n\n" + body[2]
                 + "\n" + body[3] + "\n")
    # lines: 1 blank, 2 header, 3 blank, 4, 5, 6-7 blank, 8, 9
    with pytest.raises(MeasurementError, match=r"row 9, column 'z1': 'oops' is not a number"):
        read_csv(p, {1: "tool0"}, ur10.joint_names)
    rows[3][2] = 0.5
    p.write_text("\n" + ",".join(HEADER) + "\n\n" + body[0] + "\n" + body[1] + "\n\n\n" + body[2]
                 + "\n" + ",".join(str(c) for c in rows[3]) + "\n")
    m = read_csv(p, {1: "tool0"}, ur10.joint_names)
    assert list(m.rows) == [4, 5, 8, 9]


def test_orientation_in_degrees_warns(tmp_path, ur10):
    h = HEADER[:3] + ["phix1", "phiy1", "phiz1"] + HEADER[3:]
    rows = [r[:3] + [120.0, -30.0, 170.0] + r[3:] for r in _good_rows()]
    with pytest.warns(KincalWarning, match=r"marker 1: orientation columns reach 170.0.*degrees"):
        read_csv(_csv(tmp_path, h, rows), {1: "tool0"}, ur10.joint_names)


def test_write_csv_quotes_names_that_need_it_and_reads_back(tmp_path):
    names = ["joint, one", 'joint "two"']
    q = np.array([[0.1, -0.2], [0.3, 0.4], [0.5, 0.6]])
    m = from_arrays(names, q,
                    {1: {"frame": "tool0", "position": np.arange(9.0).reshape(3, 3) / 10}})
    p = write_csv(m, tmp_path / "w.csv")
    assert p.read_text().splitlines()[0] == 'x1,y1,z1,"joint, one","joint ""two"""'
    back = read_csv(p, {1: "tool0"}, names)
    assert np.array_equal(back.q, q) and np.array_equal(back.markers[0].position,
                                                        m.markers[0].position)


def test_rpy_convention_against_hand_built_matrices(tmp_path, ur10):
    """phix, phiy, phiz [rad] mean R = Rz(phiz) Ry(phiy) Rx(phix), built by hand."""
    from oracle import rx, ry, rz
    rpy = np.array([[0.3, -0.7, 2.1], [-2.5, 0.2, -0.4], [1.0, 1.2, 3.0]])
    h = ["x1", "y1", "z1", "phix1", "phiy1", "phiz1"] + JOINTS
    rows = [[0.1, 0.2, 0.3, *r, *([0.1] * 6)] for r in rpy]
    m = read_csv(_csv(tmp_path, h, rows), {1: "tool0"}, ur10.joint_names)
    for R, (a, b, c) in zip(m.markers[0].rotation, rpy, strict=True):
        assert np.allclose(R, rz(c) @ ry(b) @ rx(a), atol=1e-14)
    # and the writer writes the same convention back
    back = read_csv(write_csv(m, tmp_path / "back.csv"), {1: "tool0"}, ur10.joint_names)
    assert np.allclose(back.markers[0].rotation, m.markers[0].rotation, atol=1e-14)


def test_arrays_api_refuses_matrices_that_are_not_rotations():
    """Rotations scaled by 2 were accepted (issue 19): refused, naming the marker and row."""
    from kincal_pin.rotations import rpy_to_matrix
    q = np.zeros((5, 6))
    R = rpy_to_matrix(np.random.default_rng(0).uniform(-1, 1, (5, 3)))
    ok = from_arrays(JOINTS, q,
                     {2: {"frame": "tool0", "position": np.zeros((5, 3)), "rotation": R}})
    assert np.allclose(ok.markers[0].rotation, R)
    for bad, what in ((2 * R, "det 8"), (R @ np.diag([1, 1, -1]), "det -1"),
                      (R + 1e-3, "|R^T R - I|")):
        B = R.copy()
        B[3] = bad[3]
        with pytest.raises(MeasurementError, match=r"marker 2 rotation: the matrix at row index 3 "
                                                   r"is not a rotation") as e:
            from_arrays(JOINTS, q,
                        {2: {"frame": "tool0", "position": np.zeros((5, 3)), "rotation": B}})
        assert what in str(e.value)
    # 6 printed decimals pass
    from_arrays(JOINTS, q, {2: {"frame": "tool0", "rotation": np.round(R, 6)}})


@pytest.mark.parametrize("kw, match", [
    ({"q": np.zeros((5, 5))}, r"q \(joint readings\): shape \(5, 5\), expected \(N, 6\)"),
    ({"q": [["a"] * 6] * 5}, "q \\(joint readings\\): not an array of numbers"),
    ({"position": np.zeros(15)}, r"marker 1 position: shape \(15,\), expected \(N, 3\)"),
    ({"rotation": np.tile(np.eye(3), (5, 1, 1))[:, :2]}, r"marker 1 rotation: shape \(5, 2, 3\)"),
    ({"rotation": np.full((5, 3, 3), np.nan)}, "marker 1 rotation: row index 0 holds a value that "
                                               "is not a finite number"),
    ({"rpy": np.array([[0, 0, 0]] * 4 + [[0, np.inf, 0]])}, "marker 1 rpy: row index 4"),
    ({"rpy": np.zeros((5, 3)), "rotation": np.tile(np.eye(3), (5, 1, 1))}, "not both"),
    ({"positions": np.zeros((5, 3))}, "marker 1: unknown key\\(s\\) positions"),
    ({"frame": None}, "marker 1: 'frame' must name a link"),
    ({"names": "shoulder_pan_joint"}, "a list of names is expected"),
    ({"names": JOINTS[:5] + JOINTS[:1]}, "shoulder_pan_joint given twice"),
    ({"key": "one"}, "marker key 'one'"),
])
def test_arrays_api_checks_every_input(kw, match):
    spec = {"frame": "tool0", "position": np.zeros((5, 3))}
    spec.update({k: v for k, v in kw.items() if k in ("position", "rotation", "rpy", "positions",
                                                      "frame")})
    if "positions" in kw:
        del spec["position"]
    with pytest.raises(MeasurementError, match=match):
        from_arrays(kw.get("names", JOINTS), kw.get("q", np.zeros((5, 6))),
                    {kw.get("key", 1): spec})


def test_arrays_api_one_joint_and_subset_indices():
    m = from_arrays(["j"], np.linspace(0, 1, 5),
                    {1: {"frame": "tip", "position": np.zeros((5, 3))}})
    assert m.q.shape == (5, 1)
    assert len(m.subset([0, -1])) == 2 and len(m.subset(np.arange(5) > 2)) == 2
    assert len(m.subset([])) == 0
    with pytest.raises(MeasurementError, match="subset: index 5 out of range for 5 poses"):
        m.subset([0, 5])
    with pytest.raises(MeasurementError, match="subset: indices must be integers"):
        m.subset([0.5])
    with pytest.raises(MeasurementError, match="boolean mask"):
        m.subset([True, False])


MIMIC_URDF = """<robot name="mim">
  <link name="base"/><link name="l1"/><link name="l2"/><link name="tip"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><origin xyz="0 0 0.3"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0.4 0 0"/>
    <axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j3" type="revolute"><parent link="l2"/><child link="tip"/><origin xyz="0.3 0 0"/>
    <axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/>
    <mimic joint="j2" multiplier="-1" offset="0.1"/></joint>
</robot>"""


def test_missing_column_of_a_mimic_joint_says_mimic(tmp_path):
    """A URDF <mimic> joint is a joint of its own here: the missing column's message says
    which joint mimics which (it said only 'missing joint column(s) j3')."""
    import kincal_pin as kp
    p = tmp_path / "mim.urdf"
    p.write_text(MIMIC_URDF)
    robot = kp.load_robot(p)
    for given, text in ((["j1", "j2"], "joint j3 mimics j2 in the URDF (multiplier -1, offset 0.1)"
                                       ", but kincal_pin reads every joint from its own column"),
                        (["j1", "j3"], "joint j2 is mimicked by j3 in the URDF")):
        m = from_arrays(given, np.zeros((4, 2)),
                        {1: {"frame": "tip", "position": np.zeros((4, 3))}})
        with pytest.raises(MeasurementError, match="missing joint column") as e:
            m.bind(robot)
        assert text in str(e.value)
    # a robot without mimic joints: the message as before
    m = from_arrays(["j1"], np.zeros(4), {1: {"frame": "tip", "position": np.zeros((4, 3))}})
    p.write_text(MIMIC_URDF.replace('<mimic joint="j2" multiplier="-1" offset="0.1"/>', ""))
    with pytest.raises(MeasurementError) as e:
        m.bind(kp.load_robot(p))
    assert "mimic" not in str(e.value)
