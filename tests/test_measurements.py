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
    p.write_text(",".join(header) + "\n" + "\n".join(",".join(str(c) for c in r) for r in rows) + "\n")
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
    m = read_csv(REAL_DATA / "ur10_camera" / "calibration.csv", {1: "wrist_3_link"}, ur10.joint_names)
    assert len(m) == 23 and m.markers[0].has_orientation


def test_other_columns_ignored_with_note(tmp_path, ur10):
    m = read_csv(_csv(tmp_path, HEADER, _good_rows()), {1: "tool0"}, ur10.joint_names)
    assert any("comment" in n for n in m.notes)


def test_unknown_joint_column_lists_robot_joints(tmp_path, ur10):
    h = HEADER[:3] + ["elbow_jointt"] + HEADER[4:]
    with pytest.raises(UnknownJoint) as e:
        read_csv(_csv(tmp_path, h, _good_rows()), {1: "tool0"}, ur10.joint_names)
    assert "elbow_jointt" in str(e.value) and "m.csv" in str(e.value) and "wrist_3_joint" in str(e.value)


def test_missing_joint_column_listed(tmp_path, ur10):
    h = [c for c in HEADER if c != "wrist_2_joint"]
    rows = [r[:7] + r[8:] for r in _good_rows()]
    m = read_csv(_csv(tmp_path, h, rows), {1: "tool0"}, ur10.joint_names)
    with pytest.raises(MeasurementError, match="missing joint column.*wrist_2_joint.*robot's joints"):
        m.bind(ur10)


def test_non_numeric_cell_names_row_and_column(tmp_path, ur10):
    rows = _good_rows()
    rows[1][4] = "1,2".replace(",", ";")
    with pytest.raises(MeasurementError, match=r"m.csv, row 3, column 'shoulder_lift_joint': '1;2' is not a number"):
        read_csv(_csv(tmp_path, HEADER, rows), {1: "tool0"}, ur10.joint_names)


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf"])
def test_nan_inf_cell_names_row_and_column(tmp_path, ur10, bad):
    rows = _good_rows()
    rows[2][1] = bad
    with pytest.raises(MeasurementError, match=rf"row 4, column 'y1': '{bad}' is not a finite number"):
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
    m = from_arrays(JOINTS, np.zeros((4, 6)), {1: {"frame": "flange9", "position": np.zeros((4, 3))}})
    with pytest.raises(Exception, match="flange9"):
        m.bind(ur10)
