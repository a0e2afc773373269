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
    assert all(f" {r}" in rows or f"({r}" in rows for r in ("2", "12", "22"))  # CSV rows of poses 0, 10, 20
    hub = kp.calibrate(ur10, sim.measurements, params="full", validation=val.measurements, loss="huber")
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
    meas = from_arrays(ur10.joint_names, q, {1: {"frame": "tool0", "position": rng.uniform(-1, 1, (60, 3))}})
    res = kp.calibrate(ur10, meas, params="full")
    assert "implausible_correction" in _codes(res)
    assert "check the robot model" in res.report()


def test_data_of_another_robot_are_flagged(ur10):
    ur5 = kp.load_robot("ur5")
    sim = kp.simulate(ur10, 60, {1: "tool0"}, seed=2)
    res = kp.calibrate(ur5, sim.measurements, params="full")
    assert res.converged  # the solver is happy ...
    assert "implausible_correction" in _codes(res)  # ... the diagnostics are not


def test_given_noise_far_below_the_residuals_is_flagged(ur10):
    sim = kp.simulate(ur10, 60, {1: "tool0"}, seed=3)
    res = kp.calibrate(ur10, sim.measurements, params="full", sigmas=(1e-6, 1e-6))
    assert "residuals_above_noise" in _codes(res)


def test_calibrated_worse_than_frames_on_validation_is_flagged(ur10):
    sim = kp.simulate(ur10, 20, {1: "tool0"}, errors={}, noise=(1e-3, np.deg2rad(0.1)), seed=1)
    val = kp.simulate(ur10, 100, {1: "tool0"}, errors={}, base=sim.base, marker_placements=sim.markers,
                      noise=(1e-3, np.deg2rad(0.1)), seed=2)
    res = kp.calibrate(ur10, sim.measurements, params="full", validation=val.measurements)
    assert "worse_than_frames" in _codes(res)
    d = res.to_dict()
    assert any(x["code"] == "worse_than_frames" for x in d["diagnostics"])
    from kincal_pin.view.report import render_html
    assert "worse_than_frames" in render_html(d)


def test_plausible_range_is_settable(ur10):
    sim = kp.simulate(ur10, 60, {1: "tool0"}, seed=4, tolerance=(3e-3, np.deg2rad(0.3)))
    assert "implausible_correction" not in _codes(kp.calibrate(ur10, sim.measurements, params="full"))
    tight = kp.calibrate(ur10, sim.measurements, params="full", plausible=(1e-4, 1e-4))
    assert "implausible_correction" in _codes(tight)


def test_ur3_alias_warns_naming_the_model_loaded():
    with pytest.warns(kp.robot.RobotWarning, match=r"'ur3' to ur5_robot.urdf \(robot 'ur5'\)"):
        r = kp.load_robot("ur3")
    assert any("ur5" in n for n in r.notes)
