"""Success is not claimed where the data say otherwise: the plausibility diagnostics."""

import numpy as np
import pytest

import kincal_pin as kp
from kincal_pin.measurements import from_arrays


def _codes(res):
    return {d.code for d in res.diagnostics}


def test_clean_data_have_no_diagnostics(ur10):
    sim = kp.simulate(ur10, 60, {1: "tool0"}, seed=4)
    res = kp.calibrate(ur10, sim.measurements, params="full")
    assert res.diagnostics == []
    assert "DIAGNOSTICS" not in res.report()


def test_outlier_rows_are_named_and_a_robust_loss_is_advised(ur10):
    sim = kp.simulate(ur10, 80, {1: "tool0"}, seed=5)
    val = kp.simulate(ur10, 60, {1: "tool0"}, seed=6, errors=sim.truth, base=sim.base,
                      marker_placements=sim.markers)
    bad = np.arange(0, 80, 10)  # 10 % of the rows, 10 cm off
    sim.measurements.markers[0].position[bad] += np.array([0.1, -0.05, 0.05])
    res = kp.calibrate(ur10, sim.measurements, params="full", validation=val.measurements)
    codes = _codes(res)
    assert {"heavy_tails", "outlier_poses"} <= codes
    text = res.report()
    assert "--loss huber" in text
    rows = next(d.message for d in res.diagnostics if d.code == "outlier_poses")
    assert all(f" {r}" in rows or f"({r}" in rows for r in ("2", "12",
                                                            "22"))  # CSV rows of poses 0, 10, 20
    hub = kp.calibrate(ur10, sim.measurements, params="full", validation=val.measurements,
                       loss="huber")
    v = lambda r: r.metrics["calibrated"].validation["position_m"]["norm"]["rms"]  # noqa: E731
    assert v(hub) < 0.5 * v(res)
    # the model choice scores held-out poses with the same robust loss: outliers among them
    # do not pick the model, and the result reaches the noise floor (50 um per axis)
    auto = kp.calibrate(ur10, sim.measurements, validation=val.measurements, loss="huber")
    assert v(auto) < 0.1 * v(res), (auto.params, v(auto), v(res))


def test_pure_noise_is_flagged_implausible(ur10):
    rng = np.random.default_rng(0)
    lo, hi = ur10.joint_limits()
    q = rng.uniform(lo, hi, (60, 6))
    meas = from_arrays(ur10.joint_names, q,
                       {1: {"frame": "tool0", "position": rng.uniform(-1, 1, (60, 3))}})
    res = kp.calibrate(ur10, meas, params="full")
    assert "implausible_correction" in _codes(res)
    assert "check the robot model" in res.report()


def test_data_of_another_robot_are_flagged(ur10):
    ur5 = kp.load_robot("ur5")
    sim = kp.simulate(ur10, 60, {1: "tool0"}, seed=2)
    res = kp.calibrate(ur5, sim.measurements, params="full")
    assert "implausible_correction" in _codes(res)
    # the solver is happy, the verdict is not (issue 20: corrections beyond the plausible
    # range are not "converged")
    assert not res.converged and "not_converged" in _codes(res)
    assert res.fit.solution.message.startswith("not converged: ")


def test_given_noise_far_below_the_residuals_is_flagged(ur10):
    sim = kp.simulate(ur10, 60, {1: "tool0"}, seed=3)
    res = kp.calibrate(ur10, sim.measurements, params="full", sigmas=(1e-6, 1e-6))
    assert "residuals_above_noise" in _codes(res)


def test_calibrated_worse_than_frames_on_validation_is_flagged(ur10):
    sim = kp.simulate(ur10, 20, {1: "tool0"}, errors={}, noise=(1e-3, np.deg2rad(0.1)), seed=1)
    val = kp.simulate(ur10, 100, {1: "tool0"}, errors={}, base=sim.base,
                      marker_placements=sim.markers,
                      noise=(1e-3, np.deg2rad(0.1)), seed=2)
    res = kp.calibrate(ur10, sim.measurements, params="full", validation=val.measurements)
    assert "worse_than_frames" in _codes(res)
    d = res.to_dict()
    assert any(x["code"] == "worse_than_frames" for x in d["diagnostics"])
    from kincal_pin.view.report import render_html
    assert "worse_than_frames" in render_html(d)


def test_plausible_range_is_settable(ur10):
    sim = kp.simulate(ur10, 60, {1: "tool0"}, seed=4, tolerance=(3e-3, np.deg2rad(0.3)))
    assert "implausible_correction" not in _codes(kp.calibrate(ur10, sim.measurements,
                                                               params="full"))
    tight = kp.calibrate(ur10, sim.measurements, params="full", plausible=(1e-4, 1e-4))
    assert "implausible_correction" in _codes(tight)


def test_ur3_alias_warns_naming_the_model_loaded():
    with pytest.warns(kp.robot.RobotWarning, match=r"'ur3' to ur5_robot.urdf \(robot 'ur5'\)"):
        r = kp.load_robot("ur3")
    assert any("ur5" in n for n in r.notes)


# --- silent nonsense (issue 19): legal input the tool must not pass over in silence

def test_pure_noise_the_model_does_not_explain(ur10):
    """Noise positions: params='auto' chose the frames alone (no correction to call
    implausible) and said nothing; the residuals are of the order of the data's own spread."""
    rng = np.random.default_rng(0)
    lo, hi = ur10.joint_limits()
    meas = from_arrays(ur10.joint_names, rng.uniform(lo, hi, (30, 6)),
                       {1: {"frame": "tool0", "position": rng.uniform(-1, 1, (30, 3))}})
    res = kp.calibrate(ur10, meas, params="frames")
    assert res.diagnostics[0].code == "measurements_unexplained"
    msg = res.diagnostics[0].message
    assert "the model does not explain the measurements" in msg and "% of the measured" in msg
    assert "measurements_unexplained" in res.report()


def test_marker_on_the_wrong_link_the_model_does_not_explain(ur10):
    """wrist_1_link for tool0: 100 mm / 120 deg of residuals, no diagnostic before."""
    m = kp.simulate(ur10, 30, {1: "tool0"}, seed=4).measurements
    for ori in (True, False):
        spec = {"frame": "wrist_1_link", "position": m.markers[0].position}
        if ori:
            spec["rotation"] = m.markers[0].rotation
        res = kp.calibrate(ur10, from_arrays(m.joint_names, m.q, {1: spec}), params="frames")
        d = [x for x in res.diagnostics if x.code == "measurements_unexplained"]
        assert d, (ori, res.diagnostics)
        assert "marker 1 (wrist_1_link)" in d[0].message
        assert "Check the marker's link and the joint columns" in d[0].message
        assert ("orientation residuals" in d[0].message) == ori


def test_identical_poses_are_said_plainly_without_the_robust_loss_advice(ur10):
    m = kp.simulate(ur10, 30, {1: "tool0"}, seed=4).measurements
    same = m.subset(np.zeros(30, int))  # one configuration, 30 times
    res = kp.calibrate(ur10, same, params="full")
    assert [d.code for d in res.diagnostics][:1] == ["identical_poses"]
    assert "all 30 poses have the same joint readings" in res.diagnostics[0].message
    assert "--loss huber" not in res.report()
    # near-identical (readings 10 urad apart, noisy measurements): the same
    q = np.tile(m.q[:1], (30, 1)) + np.random.default_rng(1).normal(0, 1e-5, (30, 6))
    near = kp.simulate(ur10, 30, {1: "tool0"}, q=q, seed=4).measurements
    assert "identical_poses" in _codes(kp.calibrate(ur10, near, params="full"))
    # a few configurations repeated: 6 x 5 poses give 36 equations for 30 parameters
    few = kp.calibrate(ur10, m.subset(np.repeat(np.arange(6), 5)), params="full")
    d = next(d for d in few.diagnostics if d.code == "identical_poses")
    assert "only 6 distinct joint configurations among the 30 poses" in d.message
    assert "--loss huber" not in few.report()


def test_few_degrees_of_freedom_make_the_noise_estimate_unreliable(ur10):
    """7 poses, full model: 42 residuals, 30 parameters; the position sigma came out
    1.3e-5 mm against the true 0.05 mm, silently."""
    sim = kp.simulate(ur10, 7, {1: "tool0"}, seed=4)
    res = kp.calibrate(ur10, sim.measurements, params="full")
    d = next(d for d in res.diagnostics if d.code == "unreliable_noise_estimate")
    assert "12 degree(s) of freedom beyond the 30 identified parameters" in d.message
    assert "--sigma-position" in d.message
    # the sensor's noise given: nothing estimated, nothing to say
    given = kp.calibrate(ur10, sim.measurements, params="full", sigmas=(50e-6, np.deg2rad(0.01)))
    assert "unreliable_noise_estimate" not in _codes(given)


def test_validation_identical_to_training_is_flagged(ur10):
    sim = kp.simulate(ur10, 40, {1: "tool0"}, seed=4)
    m = sim.measurements
    res = kp.calibrate(ur10, m, params="full", validation=m)
    d = res.diagnostics[0]
    assert d.code == "validation_is_training" and "are the training data" in d.message
    part = kp.calibrate(ur10, m.subset(np.arange(30)), params="full",
                        validation=m.subset(np.arange(25, 40)))
    d = next(d for d in part.diagnostics if d.code == "validation_is_training")
    assert "5 of the 15 validation poses" in d.message
    val = kp.simulate(ur10, 20, {1: "tool0"}, seed=5, errors=sim.truth, base=sim.base,
                      marker_placements=sim.markers)
    assert kp.calibrate(ur10, m, params="full", validation=val.measurements).diagnostics == []


def test_cli_validate_with_the_training_file_warns(tmp_path, capsys):
    from kincal_pin.cli import main
    train = tmp_path / "t.csv"
    assert main(["simulate", "ur10", "-n", "40", "--marker", "1=tool0", "-o", str(train)]) == 0
    copy = tmp_path / "copy.csv"
    copy.write_bytes(train.read_bytes())
    for val in (train, copy):
        assert main(["calibrate", "ur10", str(train), "--marker", "1=tool0", "--validate",
                     str(val), "--params", "frames", "--quiet"]) == 0
        out = capsys.readouterr().out
        assert "[validation_is_training]" in out and "are the training data" in out


# --------------------------------------------------- held-out poses the training leaves open
#: UR10 training poses in a box of +-0.35 rad about one configuration
BOX_CENTER = np.array([0.3, -1.2, 1.3, -1.0, 1.2, 0.4])


def _box_and_far(ur10, seed, n_box, n_far):
    rng = np.random.default_rng(seed)
    lo, hi = ur10.joint_limits()
    qt = BOX_CENTER + rng.uniform(-0.35, 0.35, (60, 6))
    qv = np.vstack([BOX_CENTER + rng.uniform(-0.35, 0.35, (n_box, 6)),
                    rng.uniform(np.maximum(lo, -3), np.minimum(hi, 3), (n_far, 6))])
    return qt, qv


def test_pose_uncertainty_at_training_poses_is_the_hat_matrix(ur10):
    """Oracle: the hat matrix's diagonal from an orthonormal basis of the weighted free
    columns (numpy's QR), not the covariance the code reads; left out, the refit's normal
    equations without the pose."""
    from kincal_pin.metrics import pose_uncertainty
    sim = kp.simulate(ur10, 40, {1: "tool0"}, seed=3)
    for params in ("full", "shrunk"):
        fit = kp.calibrate(ur10, sim.measurements, params=params).fit
        prob = fit.problem
        _, J = prob.residuals(fit.x, jacobian=True)
        Q, _ = np.linalg.qr(J[:, fit.identifiability.free])
        hat = np.sum(Q[:prob.n_measurement_residuals] ** 2, axis=1)
        rows = prob.layout.pose_rows()
        want = np.sqrt(np.max([hat[rows[:, c]].mean(axis=1)
                               for _, c in prob.layout.pose_row_blocks()], axis=0))
        got = pose_uncertainty(fit)
        np.testing.assert_allclose(got, want, rtol=1e-6)
        assert got.max() <= 1.0
        # left out: the fit without the pose, J_i (J^T J - J_i^T J_i)^-1 J_i^T, by its own
        # normal equations (the prior's rows kept)
        Jf = J[:, fit.identifiability.free]
        N = Jf.T @ Jf
        loo = pose_uncertainty(fit, left_out=True)
        for i in (0, 7, 23):
            Ji = Jf[rows[i]]
            Pi = Ji @ np.linalg.inv(N - Ji.T @ Ji) @ Ji.T
            w = max(np.diag(Pi)[c].mean() for _, c in prob.layout.pose_row_blocks())
            assert loo[i] == pytest.approx(np.sqrt(w), rel=1e-6)
        assert np.all(loo >= got)


def test_pose_uncertainty_predicts_the_held_out_model_error(ur10):
    """Oracle: the simulated truth. Training poses in a box, 40 validation poses anywhere,
    measured without noise (their error is the model's alone); over 20 noise draws of the
    training data the mean squared error per component, in noise variances, is the predicted
    mean u^2 (measured: 121 against 134; a draw's own ranges 33-299)."""
    qt, qv = _box_and_far(ur10, 3, 0, 40)
    truth = kp.simulate(ur10, q=qt, markers={1: "tool0"}, seed=0, orientation=False)
    frames = dict(errors=truth.truth, base=truth.base, marker_placements=truth.markers,
                  orientation=False)
    val = kp.simulate(ur10, q=qv, markers={1: "tool0"}, seed=1, noise=(0.0, 0.0), **frames)
    realized, predicted = [], []
    for s in range(20):
        sim = kp.simulate(ur10, q=qt, markers={1: "tool0"}, seed=100 + s, **frames)
        m = kp.calibrate(ur10, sim.measurements, params="full",
                         validation=val.measurements).metrics["calibrated"]
        e = np.array(m.validation_per_pose["position_m"])
        realized.append(np.mean(e ** 2) / (3 * 50e-6 ** 2))
        predicted.append(np.mean(np.square(m.validation_uncertainty)))
    assert np.mean(predicted) > 10  # far poses: the model's uncertainty, not the noise
    assert abs(np.mean(realized) / np.mean(predicted) - 1) < 0.25


def test_validation_poses_the_training_leaves_open_are_named(ur10, tmp_path, capsys):
    """Training in a box, validation: 20 poses in it, 5 anywhere (CSV rows 22-26): the five
    are named, and their held-out errors are the largest."""
    qt, qv = _box_and_far(ur10, 3, 20, 5)
    sim = kp.simulate(ur10, q=qt, markers={1: "tool0"}, seed=1)
    val = kp.simulate(ur10, q=qv, markers={1: "tool0"}, seed=2, errors=sim.truth,
                      base=sim.base, marker_placements=sim.markers)
    res = kp.calibrate(ur10, sim.measurements, params="full", validation=val.measurements)
    d = next(d for d in res.diagnostics if d.code == "validation_extrapolates")
    assert d.message.startswith("5 of the 25 validation poses lie where")
    m = res.metrics["calibrated"]
    u = np.array(m.validation_uncertainty)
    assert set(np.flatnonzero(u > 1.0)) == set(range(20, 25))
    assert max(m.train_uncertainty) <= 1.0  # (left out)
    for row in range(22, 27):
        assert f" {row} (" in d.message
    e = np.array(m.validation_per_pose["position_m"])
    assert np.median(e[20:]) > 1.5 * np.median(e[:20])
    # through the command line: the same finding, in the CSV's rows
    from kincal_pin.cli import main
    from kincal_pin.measurements import write_csv
    train, held = tmp_path / "train.csv", tmp_path / "held.csv"
    write_csv(sim.measurements, train)
    write_csv(val.measurements, held)
    assert main(["calibrate", "ur10", str(train), "--marker", "1=tool0", "--validate",
                 str(held), "--params", "full", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "[validation_extrapolates]" in out and f"{held} row(s) 26 (" in out


def test_held_out_poses_like_the_training_ones_are_not_flagged(ur10, panda, cmm):
    """Validation poses drawn as the training ones are: nothing said (the robot zoo: at most
    0.58 noise sigmas on any held-out pose, ``diagnostics.EXTRAPOLATED``), also with few
    poses for the parameters, where held-out poses pass the noise (UR10 full, 12 and 16
    poses: 69 and 4 of 100 above 1) and so do training poses left out."""
    for n in (12, 16):
        sim = kp.simulate(ur10, n, {1: "tool0"}, seed=1)
        val = kp.simulate(ur10, 100, {1: "tool0"}, seed=2, errors=sim.truth, base=sim.base,
                          marker_placements=sim.markers)
        res = kp.calibrate(ur10, sim.measurements, params="full", validation=val.measurements)
        m = res.metrics["calibrated"]
        assert max(m.validation_uncertainty) > 1.0 and max(m.train_uncertainty) > 1.0
        assert "validation_extrapolates" not in _codes(res), res.diagnostics
    for robot, mk in ((ur10, {1: "tool0"}), (panda, None), (cmm, None)):
        sim = kp.simulate(robot, 40, mk, seed=7)
        val = kp.simulate(robot, 40, mk, seed=8, errors=sim.truth, base=sim.base,
                          marker_placements=sim.markers)
        res = kp.calibrate(robot, sim.measurements, params="full", validation=val.measurements)
        assert "validation_extrapolates" not in _codes(res), res.diagnostics
        assert max(res.metrics["calibrated"].validation_uncertainty) < 1.0


def test_new_checks_are_silent_on_good_data_of_several_robots(ur10, panda, cmm):
    """None of the checks above fires on simulated good data (the measured ratios: residuals
    1e-4 of the spread; 30 poses leave 60-150 degrees of freedom)."""
    new = {"measurements_unexplained", "identical_poses", "validation_is_training",
           "unreliable_noise_estimate"}
    for robot, mk in ((ur10, {1: "tool0"}), (panda, None), (cmm, None)):
        for ori in (True, False):
            sim = kp.simulate(robot, 30, mk, seed=7, orientation=ori)
            res = kp.calibrate(robot, sim.measurements, params="full")
            assert not new & _codes(res), (robot.name, ori, res.diagnostics)


# --------------------------------------------------------------- plausibility by effect
def _axis_problem(robot, known):
    from kincal_pin.problem import Sigmas, build_problem
    sim = kp.simulate(robot, 12, {1: "tool0"}, seed=1)
    return build_problem(robot, sim.measurements, "full", Sigmas(5e-5, 1e-4, estimated=False),
                         base=sim.base, markers=sim.markers, known=known)


def _effects(prob, **values):
    from types import SimpleNamespace

    from kincal_pin.diagnostics import axis_effects
    x = np.zeros(prob.n)
    names = [p.name for p in prob.parameters]
    for k, v in values.items():
        x[names.index(k.replace("__", "."))] = v
    return {n: (a, d) for n, a, d in axis_effects(SimpleNamespace(problem=prob, x=x))}


def test_axis_effects_are_the_geometric_move_of_each_axis(ur10):
    """Hand-made oracle: ``M_j <- M_j exp6(xi)``, and the elbow turns about one local axis
    (its joint type says which). A 30 mm translation across that axis moves its line by
    30 mm and leaves it parallel; a 3 deg turn about a perpendicular axis tilts it by 3 deg;
    a translation along it moves its line not at all (the next axes do move); the joints
    before it do not move. With the base known there is no alignment."""
    prob = _axis_problem(ur10, {"base"})
    along = ur10.model.joints[ur10.model.getJointId("elbow_joint")].shortname()[-1].lower()
    across = next(c for c in "xyz" if c != along)
    eff = _effects(prob, **{f"elbow_joint__t{across}": 0.03})
    assert eff["elbow_joint"][1] == pytest.approx(0.03, abs=1e-12)
    assert eff["elbow_joint"][0] == pytest.approx(0.0, abs=1e-12)
    assert eff["shoulder_lift_joint"] == pytest.approx((0.0, 0.0), abs=1e-12)
    eff = _effects(prob, **{f"elbow_joint__r{across}": np.deg2rad(3.0)})
    assert np.rad2deg(eff["elbow_joint"][0]) == pytest.approx(3.0, abs=1e-9)
    eff = _effects(prob, **{f"elbow_joint__t{along}": 0.05})
    assert eff["elbow_joint"] == pytest.approx((0.0, 0.0), abs=1e-12)
    assert eff["wrist_2_joint"][1] > 0.04


def test_axis_effects_leave_the_robots_placement_to_the_base(ur10):
    """With the base estimated, a rigid move of the whole arm (the first joint's placement,
    which every axis follows) is the base frame's part: no axis is judged moved, while the
    same correction with the base known moves every axis by the same rigid transform."""
    move = dict(shoulder_pan_joint__tx=0.05, shoulder_pan_joint__ty=-0.04,
                shoulder_pan_joint__rx=np.deg2rad(4.0), shoulder_pan_joint__ry=np.deg2rad(-3.0))
    free = _effects(_axis_problem(ur10, set()), **move)
    assert max(max(a, d) for a, d in free.values()) < 1e-9, free
    known = _effects(_axis_problem(ur10, {"base"}), **move)
    assert max(d for _, d in known.values()) > 0.04
    # one joint's error is no rigid move: alignment cannot hide it
    one = _effects(_axis_problem(ur10, set()), elbow_joint__tx=0.03)
    assert max(d for _, d in one.values()) > 0.01, one


def test_a_compensating_mdh_pair_is_converged_and_said(talos_arm_zoo_row=None):
    """TALOS's arm, MDH, the zoo's truth (1 mm / 0.1 deg on every joint): Hayati's theta and
    beta of the fourth joint end near -2.6 / -2.5 deg, compensating, while every joint axis
    lies within 0.4 deg / 4 mm of the nominal one (the full model's fit of the same data
    moves them the same): converged, predicting at the floor, and the diagnostics say the
    values are not physical."""
    import sys
    import warnings

    from conftest import ROOT
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import bench_zoo as zoo
    holder = {}
    calibrate = kp.calibrate

    def keep(*a, **k):
        holder["res"] = calibrate(*a, **k)
        return holder["res"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        kp.calibrate = keep
        try:
            row = zoo.run(zoo.Case("talos_arm", "mdh", "pose"), {})
        finally:
            kp.calibrate = calibrate
    res = holder["res"]
    assert row["ratio"] <= 1.10 and row["converged"] and not row["implausible"], row
    codes = _codes(res)
    assert "compensating_corrections" in codes and "implausible_correction" not in codes
    msg = next(d.message for d in res.diagnostics if d.code == "compensating_corrections")
    assert "dh_theta" in msg and "dh_beta" in msg
