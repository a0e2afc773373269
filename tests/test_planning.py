"""Pose planning: optimal designs beat random ones on their criterion, and the predicted
held-out accuracy is what calibrating on the planned poses then measures."""

import json
from pathlib import Path

import numpy as np
import pytest

import kincal_pin as kp
from kincal_pin.cli import main
from kincal_pin.planning import CRITERIA, plan

DATA = Path(__file__).parent / "data"


def test_prediction_matches_the_measured_held_out_rms(ur10):
    """Plan 30 poses, simulate measuring them on a robot with errors, calibrate, and compare
    with the prediction made before measuring (within 20 %, each of 5 seeds)."""
    ratios = []
    for seed in range(5):
        sim = kp.simulate(ur10, 10, {1: "tool0"}, seed=seed)  # the truth only
        val = kp.simulate(ur10, 200, {1: "tool0"}, seed=500 + seed, errors=sim.truth,
                          base=sim.base, marker_placements=sim.markers)
        p = plan(ur10, 30, {1: "tool0"}, candidates=1500, seed=seed)
        meas = kp.simulate(ur10, 30, {1: "tool0"}, q=p.q, seed=900 + seed, errors=sim.truth,
                           base=sim.base, marker_placements=sim.markers)
        res = kp.calibrate(ur10, meas.measurements, params="full", validation=val.measurements)
        got = res.metrics["calibrated"].validation["position_m"]["norm"]["rms"]
        ratios.append(p.predicted_rms["position_m"] / got)
    print("predicted / measured held-out RMS:", np.round(ratios, 3))
    assert all(0.8 < r < 1.2 for r in ratios)


def test_planned_poses_beat_random_ones_on_every_criterion(ur10):
    n = 30
    rng = np.random.default_rng(3)
    from kincal_pin.simulate import sample_configurations
    cand = sample_configurations(ur10, 1200, rng)
    for crit in CRITERIA:
        p = plan(ur10, n, {1: "tool0"}, candidate_q=cand, criterion=crit, seed=1)
        assert set(p.indices) <= set(range(len(cand))) and len(set(p.indices)) == n
        assert np.array_equal(p.q, cand[p.indices])
        randoms = [plan_value(ur10, cand, rng.choice(len(cand), n, replace=False), crit)
                   for _ in range(10)]
        assert p.value > max(randoms), (crit, p.value, max(randoms))
    d = plan(ur10, n, {1: "tool0"}, candidate_q=cand, criterion="D", seed=1)
    i = plan(ur10, n, {1: "tool0"}, candidate_q=cand, criterion="I", seed=1)
    assert i.predicted_rms["position_m"] <= d.predicted_rms["position_m"] * 1.01
    row = next(r for r in d.curve if r["n"] == n)
    assert row["planned_position_rms_m"] < row["random_position_rms_m"]


def plan_value(robot, cand, idx, crit):
    """The criterion of a given subset of the same candidates, as plan() computes its own."""
    return plan(robot, len(idx), {1: "tool0"}, candidate_q=cand, criterion=crit, seed=1,
                evaluate=idx).value


def test_min_distance_and_bad_arguments(ur10):
    p = plan(ur10, 10, {1: "tool0"}, candidates=400, min_distance=2.0)
    assert p.closest >= 2.0
    with pytest.raises(kp.KincalError, match="unknown criterion"):
        plan(ur10, 10, {1: "tool0"}, candidates=100, criterion="Z")
    with pytest.raises(kp.KincalError, match=r"cannot plan 50 poses from \d+ candidates"):
        plan(ur10, 50, {1: "tool0"}, candidates=20)
    with pytest.raises(kp.KincalError, match=r"5 poses give 30 equations for the \d+ parameters"):
        plan(kp.load_robot("hybrid5dof"), 5, {1: "tool"}, candidates=50)


def test_plan_cli_writes_joint_csv_and_prediction(tmp_path, capsys):
    out = tmp_path / "poses.csv"
    assert main(["plan", "ur10", "-n", "12", "--marker", "1=tool0", "-o", str(out),
                 "--candidates", "600", "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "predicted held-out RMS" in text and "planned" in text
    header = out.read_text().splitlines()[0].split(",")
    assert header == kp.load_robot("ur10").joint_names
    d = json.loads((tmp_path / "poses.json").read_text())
    assert len(d["q_rad"]) == 12 and d["predicted_rms"]["position_m"] > 0
    # the planned file is a candidate list too
    out2 = tmp_path / "again.csv"
    assert main(["plan", "ur10", "-n", "5", "--marker", "1=tool0", "-o", str(out2),
                 "--candidates-csv", str(out), "--quiet"]) == 0
    again = np.loadtxt(out2, delimiter=",", skiprows=1)
    cands = np.loadtxt(out, delimiter=",", skiprows=1)
    assert all(any(np.allclose(a, c) for c in cands) for a in again)
    assert main(["plan", "ur10", "-n", "5", "--marker", "1=tool0", "-o", str(out)]) == 2


def test_self_collisions_and_sensor_volume_are_respected(ur10, tmp_path):
    import pinocchio as pin

    from kincal_pin.planning import collision_checker, inside_volume
    from kincal_pin.simulate import sample_configurations
    cand = sample_configurations(ur10, 800, np.random.default_rng(0))
    check = collision_checker(ur10)
    hit = check(cand)
    assert 0 < hit.sum() < len(cand)  # some candidates collide, most do not
    # an obviously folded configuration collides (elbow folded onto the upper arm)
    folded = np.array([[0, -1.57, 3.1, 0, 0, 0]])
    assert check(folded)[0]
    p = plan(ur10, 20, {1: "tool0"}, candidate_q=cand)
    assert p.rejected["self-collision"] == int(hit.sum())
    assert not check(p.q).any()
    # a box in front of the robot: every planned tool position inside it
    box = ((0.2, -0.8, -0.3), (1.2, 0.8, 1.2))
    p = plan(ur10, 10, {1: "tool0"}, candidate_q=cand, box=box)
    d = ur10.model.createData()
    fid = ur10.frame_id("tool0")
    pts = []
    for q in p.q:
        pin.framesForwardKinematics(ur10.model, d, q)
        pts.append(d.oMf[fid].translation.copy())
    assert inside_volume(np.array(pts),
                         box=box).all() and p.rejected["outside the sensor's volume"] > 0
    cone = ((2.5, 0, 0.5), (-1, 0, 0), np.deg2rad(25), 3.5)
    p = plan(ur10, 10, {1: "tool0"}, candidate_q=cand, cone=cone)
    assert p.rejected["outside the sensor's volume"] > 0
    assert p.plot_curve(tmp_path / "curve.png").endswith("curve.png")
    assert (tmp_path / "curve.png").read_bytes()[:4] == b"\x89PNG"


def test_planning_a_closed_loop_robot_avoids_its_singularities(tmp_path):
    """hybrid5dof (seed 002): candidates closing on the reference branch, clear of the
    parallelogram stages' flat (transmission-singular) configurations all along their path;
    the plan says how close its closest pose comes, its CSV carries the five motors, and the
    predicted held-out error matches a simulated calibration on the planned poses."""
    from kincal_pin.cli import main
    robot = kp.load_robot("hybrid5dof")
    noise = (20e-6, np.deg2rad(0.005))
    p = plan(robot, 30, {1: "tool"}, params="physical", candidates=300, noise=noise, seed=2)
    assert p.joint_names == list(robot.loops.actuated)
    assert p.singularity["closest"] >= p.singularity["threshold"] > 0
    assert "closest to a loop singularity" in p.summary()
    cl = robot.closed_loop()
    s_ref = cl.closeness_to_singularity(cl.q_reference)
    worst = min(cl.closeness_to_singularity(cl.solve(a)) for a in p.q) / s_ref
    assert worst == pytest.approx(p.singularity["closest"], rel=1e-6)
    sim = kp.simulate(robot, 30, {1: "tool"}, params="physical", noise=noise, q=p.q,
                      draw="uniform", seed=3)
    val = kp.simulate(robot, 100, {1: "tool"}, params="physical", noise=noise, errors=sim.truth,
                      base=sim.base, marker_placements=sim.markers, seed=4)
    res = kp.calibrate(robot, sim.measurements, params="physical", validation=val.measurements,
                       sigmas=noise)
    measured = res.metrics["calibrated"].validation["position_m"]["norm"]["rms"]
    print(f"hybrid5dof plan: predicted {1e3 * p.predicted_rms['position_m']:.4f} mm, measured "
          f"{1e3 * measured:.4f} mm")
    assert 0.8 <= measured / p.predicted_rms["position_m"] <= 1.2
    out = tmp_path / "poses.csv"
    assert main(["plan", "hybrid5dof", "-n", "12", "--marker", "1=tool", "--params", "physical",
                 "--candidates", "80", "-o", str(out)]) == 0
    header = out.read_text().splitlines()[0].split(",")
    assert header == list(robot.loops.actuated)


def test_design_bound_is_below_every_exact_design_by_brute_force():
    """The certified bound of ``design_bound`` against all designs of 3 poses (repeats
    allowed) from 9 random candidates, enumerated."""
    import itertools

    from kincal_pin.planning import design_bound
    rng = np.random.default_rng(0)
    Jc = rng.normal(size=(9, 2, 4)) * rng.uniform(0.2, 3, (9, 1, 1))
    A = rng.normal(size=(4, 4))
    W = A @ A.T
    n = 3
    exact = min(np.trace(W @ np.linalg.inv(sum(Jc[i].T @ Jc[i] for i in c)))
                for c in itertools.combinations_with_replacement(range(9), n)
                if np.linalg.matrix_rank(sum(Jc[i].T @ Jc[i] for i in c)) == 4)
    lb, best = design_bound(Jc, W, n, iterations=2000, rtol=1e-6)
    assert lb <= best <= exact * (1 + 1e-9)
    assert lb > 0.9 * best  # converged: the gap is small


def test_the_plan_states_the_best_any_plan_of_its_size_can_do(ur10):
    p = plan(ur10, 12, {1: "tool0"}, candidates=400, seed=1)
    assert 0 < p.bound["position_m"] <= p.predicted_rms["position_m"]
    row = next(r for r in p.curve if r["n"] == 12)
    assert p.bound["position_m"] <= row["random_position_rms_m"]
    assert "no plan of 12 poses" in p.summary()
    assert p.to_dict()["bound"] == p.bound


def test_closed_loop_planning_rejects_self_collision_with_the_loops_closed():
    """A parallelogram whose coupler hits a box on the ground for sin(motor) > 0.8 (by
    construction, tests/data/fourbar_collide.urdf): the check runs on the closed
    configurations (the coupler is a passive body) and no planned pose is in the band."""
    from kincal_pin.planning import collision_checker
    robot = kp.load_robot(str(DATA / "fourbar_collide.urdf"))
    check = collision_checker(robot)
    cl = robot.closed_loop()
    Q = []
    for m in (0.0, np.pi / 2, -np.pi / 2, 1.2):
        cl.q = cl.q_reference.copy()
        Q.append(cl.solve(np.array([m])))
    assert check(np.array(Q), configurations=True).tolist() == [False, True, False, True]
    p = plan(robot, 4, {1: "tip"}, params="full", candidates=120, orientation=False, seed=0)
    assert p.rejected["self-collision"] > 10
    assert np.all(np.sin(p.q[:, 0]) < 0.8)


def test_an_unknown_marker_link_is_named_before_any_sampling(ur10, monkeypatch):
    from kincal_pin.errors import KincalError

    def never(*a, **k):
        raise AssertionError("sampled before checking the marker link")
    monkeypatch.setattr(type(ur10.kinematics), "sample", never)
    with pytest.raises(KincalError, match="unknown link or frame 'nolink'"):
        plan(ur10, 3, {1: "nolink"})
