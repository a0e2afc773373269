"""The row layout and the tool-point kinds (plane, fixed point, distance): analytic
Jacobians against finite differences, the CSV contract, planning, the report, and end to
end: calibrating simulated UR10 data to within 1.10x the noise floor on held-out poses, the
floor from a truth built apart from the fit (a perturbed Pinocchio model)."""

import numpy as np
import pinocchio as pin
import pytest

from kincal_pin.calibrate import calibrate
from kincal_pin.fit import estimate_sigmas
from kincal_pin.measurements import read_csv, write_csv
from kincal_pin.measurements.kinds import KINDS, MARKER_KINDS
from kincal_pin.problem import build_problem
from kincal_pin.simulate import simulate, simulate_contact

from oracle import finite_difference_jacobian

TOOL = ("plane", "point", "distance")


_fd = finite_difference_jacobian


def test_registry_one_entry_per_kind():
    assert set(KINDS) == {"position", "orientation", "ik", "joint_space", *TOOL}
    for kinds in MARKER_KINDS.values():
        assert all(k in KINDS for k in kinds)


def test_layout_of_two_pose_markers(ur10):
    sim = simulate(ur10, 5, {1: "tool0", 2: "forearm_link"}, seed=2)
    prob = build_problem(ur10, sim.measurements, "full")
    lay = prob.layout
    assert [(b.marker, b.kind, b.start, b.stop) for b in lay] == [
        (1, "position", 0, 15), (1, "orientation", 15, 30), (2, "position", 30, 45),
        (2, "orientation", 45, 60)]
    assert lay.rows_per_pose == prob.equations_per_pose == 12
    # the sigma estimates read the layout: the same as by hand
    r = prob.residuals(np.zeros(prob.n), jacobian=False)[0]
    s = estimate_sigmas(prob, None, 0, residuals=r)
    pos = np.concatenate([r[0:15], r[30:45]]) * prob.sigmas.position
    assert s.position == pytest.approx(np.sqrt(np.mean(pos ** 2)))
    rows = lay.pose_rows()
    assert rows.shape == (5, 12) and list(rows[1, :3]) == [3, 4, 5] and rows[1, 3] == 18


@pytest.mark.parametrize("kind", TOOL)
@pytest.mark.parametrize("params", ["full", "offsets", "mdh"])
def test_tool_kind_jacobian_matches_finite_differences(ur10, kind, params):
    sim = simulate_contact(ur10, kind, 8, "tool0", n_targets=2, seed=1)
    prob = build_problem(ur10, sim.measurements, params)
    assert [b.kind for b in prob.layout] == [kind]
    x = np.random.default_rng(7).normal(0, 2e-2, prob.n)
    _, J = prob.residuals(x)
    Jfd = _fd(prob, x)
    assert np.abs(J - Jfd).max() / max(1.0, np.abs(Jfd).max()) < 1e-6


def test_tool_kind_beside_a_pose_marker_jacobian(ur10):
    """A plane marker and a camera marker in one problem: the base frame is estimated (the
    camera), the plane's rows do not depend on it."""
    cam = simulate(ur10, 8, {1: "tool0"}, seed=4)
    pl = simulate_contact(ur10, "plane", 8, "wrist_2_link", marker=2, seed=4)
    from kincal_pin.measurements.dataset import Measurements
    meas = Measurements(cam.measurements.joint_names, pl.measurements.q,
                        [simulate(ur10, 8, {1: "tool0"}, q=pl.measurements.q, seed=4)
                         .measurements.markers[0], pl.measurements.markers[0]])
    prob = build_problem(ur10, meas, "full")
    assert [b.kind for b in prob.layout] == ["position", "orientation", "plane"]
    x = np.random.default_rng(1).normal(0, 1e-2, prob.n)
    _, J = prob.residuals(x)
    assert np.abs(J - _fd(prob, x)).max() / max(1.0, np.abs(J).max()) < 1e-6
    assert not prob.known_mask[prob.names.index("base.tx")]


@pytest.mark.parametrize("kind", TOOL)
def test_csv_round_trip(ur10, tmp_path, kind):
    sim = simulate_contact(ur10, kind, 6, "tool0", n_targets=2, seed=3)
    path = write_csv(sim.measurements, tmp_path / f"{kind}.csv")
    header = path.read_text().splitlines()[0].split(",")
    assert header[0] == {"plane": "plane1", "point": "point1", "distance": "dist1"}[kind]
    back = read_csv(path, {1: "tool0"}, ur10.joint_names)
    a, b = back.markers[0], sim.measurements.markers[0]
    assert a.kind == kind and np.array_equal(a.target, b.target)
    assert np.array_equal(back.q, sim.measurements.q)
    if kind == "distance":
        assert np.array_equal(a.distance, b.distance)


def test_csv_refuses_a_plane_number_that_is_not_an_integer(ur10, tmp_path):
    from kincal_pin.errors import MeasurementError
    p = tmp_path / "bad.csv"
    p.write_text("plane1," + ",".join(ur10.joint_names) + "\n0.5" + ",0.1" * 6 + "\n")
    with pytest.raises(MeasurementError, match="plane number"):
        read_csv(p, {1: "tool0"}, ur10.joint_names)


def test_planning_with_a_plane_marker(ur10):
    from kincal_pin.planning import plan
    pl = plan(ur10, 40, {1: "tool0"}, params="full", candidates=300, contacts={1: "plane"},
              collisions=False, workspace=100, exchange_passes=1)
    assert len(pl.q) == 40 and pl.predicted_rms["orientation_rad"] is None
    assert pl.predicted_rms["position_m"] > 50e-6  # above the noise of one row


def _true_rows(robot, sim, meas):
    """The true rows on ``meas`` from an independently perturbed Pinocchio model: each
    joint placement M0 exp6(xi) from the truth's named errors."""
    model = robot.model.copy()
    for j in range(1, model.njoints):
        nm = model.names[j]
        xi = np.array([sim.truth.get(f"{nm}.{a}", 0.0)
                       for a in ("tx", "ty", "tz", "rx", "ry", "rz")])
        model.jointPlacements[j] = model.jointPlacements[j] * pin.exp6(xi)
    data = model.createData()
    fid = robot.frame_id(meas.markers[0].frame)
    tool = sim.markers[1].translation
    m = meas.markers[0]
    out = []
    for i, q in enumerate(meas.bind(robot)):
        pin.framesForwardKinematics(model, data, q)
        p = data.oMf[fid] * tool
        prefix = {"plane": "plane", "point": "point", "distance": "pivot"}[m.kind]
        t = sim.targets[f"{prefix}1_{m.target[i]}"]
        if m.kind == "plane":
            out.append(abs(t[:3] @ p - t[3]))
        elif m.kind == "point":
            out.append(np.linalg.norm(p - t))
        else:
            out.append(abs(np.linalg.norm(p - t) - m.distance[i]))
    return np.array(out)


@pytest.mark.parametrize("kind,targets", [("plane", 3), ("point", 2), ("distance", 2)])
def test_tool_kind_calibrates_ur10_to_the_noise_floor(ur10, kind, targets):
    """1 mm / 0.1 deg errors on every joint placement (full model), 30 um noise, 200
    validation poses; training poses: 300 with three rows each (point), 600 with one (plane,
    distance: the held-out excess is about sqrt(1 + p / rows), p ~ 28 identifiable
    parameters). A plane or a point sees no length scale (the arm scaled about the target,
    with the targets' offsets, changes no row): their tool point is given (a probe's known
    stylus); a distance measures lengths, so its tool point is estimated."""
    n = 300 if kind == "point" else 600
    sim = simulate_contact(ur10, kind, n + 200, "tool0", n_targets=targets, seed=11,
                           tolerance=(1e-3, np.deg2rad(0.1)), noise=30e-6)
    train = sim.measurements.subset(np.arange(n))
    val = sim.measurements.subset(np.arange(n, n + 200))
    known = None if kind == "distance" else {1: sim.markers[1]}
    res = calibrate(ur10, train, params="full", validation=val, known_markers=known)
    held = res.metrics["calibrated"].validation["position_m"]["norm"]["rms"]
    floor = float(np.sqrt(np.mean(_true_rows(ur10, sim, val) ** 2)))
    nominal = res.metrics["frames"].validation["position_m"]["norm"]["rms"]
    print(f"{kind}: held-out {held * 1e6:.2f} um, floor {floor * 1e6:.2f} um, ratio "
          f"{held / floor:.3f}, frames only {nominal * 1e6:.1f} um")
    assert nominal > 5 * floor  # the errors matter
    assert held < 1.10 * floor
    rep = res.report()
    assert f"({kind} rows" in rep and KINDS[kind].blind_spot[:20] in rep


@pytest.mark.parametrize("kind", TOOL)
def test_result_file_viewer_and_report(ur10, tmp_path, kind):
    """A tool-point calibration's result file reads back (its targets included), the viewer's
    rebuilt problems reproduce the stored figures, and the report and scene are written."""
    from kincal_pin.view.data import ResultData
    from kincal_pin.view.report import write_report
    from kincal_pin.view.scene import static_html
    sim = simulate_contact(ur10, kind, 90, "tool0", n_targets=2, seed=5)
    train, val = sim.measurements.subset(np.arange(60)), sim.measurements.subset(np.arange(60, 90))
    known = None if kind == "distance" else {1: sim.markers[1]}
    res = calibrate(ur10, train, params="full", validation=val, known_markers=known)
    path = res.to_json(tmp_path / "result.json")
    data = ResultData.from_json(path)
    for split in ("train", "validation"):
        for model, key in (("calibrated", "calibrated"), ("nominal", "frames")):
            dp = np.vstack([v[0] for v in data.errors(split, model).values()])
            rms = np.sqrt(np.mean(np.sum(dp ** 2, axis=1)))
            assert np.isclose(rms, data.d["metrics"][key][split]["position_m"]["norm"]["rms"],
                              rtol=1e-6)
    assert "<" in static_html(data, residuals=True)
    assert list(data.d["identifiability"]["blind_spots"]) == [kind]
    write_report(data.d, tmp_path / "report.html")
    assert (tmp_path / "report.html").stat().st_size > 1000


def test_plane_with_the_tool_point_estimated_is_flagged(ur10):
    """Planes measure no length: with the tool point estimated too, the fit shrinks the arm
    (residuals far below the noise) and the diagnostics say why."""
    sim = simulate_contact(ur10, "plane", 200, "tool0", n_targets=3, seed=11,
                           tolerance=(1e-3, np.deg2rad(0.1)), noise=30e-6)
    res = calibrate(ur10, sim.measurements, params="full")
    assert "no_length_scale" in [d.code for d in res.diagnostics]
    known = calibrate(ur10, sim.measurements, params="full", known_markers={1: sim.markers[1]})
    assert "no_length_scale" not in [d.code for d in known.diagnostics]
