"""The seed reproductions of scripts/reproduce/ (run here small, for their structure and the
verdicts they measure)."""

import importlib.util
from pathlib import Path

import numpy as np
import pinocchio as pin

import kincal_pin as kp

ROOT = Path(__file__).resolve().parents[1]


def _script(name):
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / "reproduce" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _mdh(alpha, a, theta, d):
    """Craig's modified DH transform Rx(alpha) Tx(a) Rz(theta) Tz(d), by hand."""
    ca, sa, ct, st = np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta)
    return np.array([[ct, -st, 0, a], [st * ca, ct * ca, -sa, -sa * d],
                     [st * sa, ct * sa, ca, ca * d], [0, 0, 0, 1]])


def test_seed003_truth_is_table_7_and_least_squares_wins_on_its_own_cost():
    s3 = _script("seed003")
    model = pin.buildModelFromXML(s3.truth_urdf())
    data = model.createData()
    q = np.array([0.3, -1.1, 0.7])
    pin.framesForwardKinematics(model, data, q)
    T = np.eye(4)
    for k, (alpha, a, d) in enumerate(s3.TRUTH):
        T = T @ _mdh(alpha * s3.DEG, a, q[k] if k < 3 else 0.0, d)
    assert np.allclose(data.oMf[model.getFrameId("tip")].homogeneous, T, atol=1e-12)
    out = s3.run(0, population=12, generations=8)
    for k in ("pso", "ga", "qpso", "sapso"):
        assert out["lm"]["cost"] <= out[k]["cost"] * (1 + 1e-9)
        assert out[k]["train"].sum() < out["nominal"]["train"].sum()
    text = s3.table([out], 12, 8)
    assert "does not hold in simulation" in text and "paper x / y / z" in text
    assert out["lm"]["rank"] < 12  # fewer than the paper's 12 are identifiable from positions


def test_seed004_separation_and_one_shot_both_calibrate():
    s4 = _script("seed004")
    r = s4.run(0)
    for k in ("separated", "one-shot"):
        improvement = 1 - r[k][:3] / r["before"][:3]
        assert np.all(improvement > 0.9), (k, improvement)
        assert np.all(r[k] < 3 * r["floor"])
    # Table IV: the commanded poses reached by the true robot under the calibrated IK
    assert np.abs(r["table_iv"]["separated"][:, :3]).max() < 0.25e-3
    assert np.abs(r["table_iv"]["before"][:, :3]).max() > 1e-3
    pos, par = s4.verdict_ratio([r])
    assert pos > 0 and par > 0


def test_seed002_main_arm_models_and_their_verdicts():
    s2 = _script("seed002")
    robot, train, val = s2.data(0)
    lm15, _, rank15 = s2.fit(robot, train, val, s2.MDH + s2.FOURBAR, "lm")
    lm13, _, rank13 = s2.fit(robot, train, val, s2.MDH, "lm")
    ga15, _, _ = s2.fit(robot, train, val, s2.MDH + s2.FOURBAR, "ga", population=8, generations=3)
    vp = kp.build_problem(robot, val.measurements, "physical")
    before = np.mean(np.linalg.norm(vp.errors(np.zeros(vp.n))[1][0], axis=1))
    assert lm15 < 0.2 * before and lm13 > lm15 and rank13 < rank15
    assert ga15 >= lm15  # a small GA budget: far from the least-squares optimum


def test_seed002_quick_study_writes_its_report_and_every_verdict_points_the_measured_way(tmp_path):
    """``seed002.py --quick``: main arm, stress test and wrist (joint space, eq. 39), small."""
    s2 = _script("seed002")
    r = s2.run(quick=True, log=lambda s: None)
    m, w = r["main"], r["wrist"]
    assert m["LM15"]["error"] < 0.2 * r["before"]          # calibration: an order of magnitude
    assert m["LM13"]["error"] > 1.1 * m["LM15"]["error"]   # the four-bar's two parameters matter
    assert m["LM13"]["identifiable"] < m["LM15"]["identifiable"]
    assert r["stress before"] > r["before"]                # the singularity amplifies the errors
    assert m["LM15"]["stress"][0] < 0.7 * r["stress before"]
    assert w["physics LM"]["error"] < 0.5 * w["before"]
    assert w["physics LM"]["error"] < 1.3 * w["floor"]     # down to the attitude sensor's noise
    for k in ("2nd-poly LM", "1st-poly LM", "zero-cal LM"):
        assert w["physics LM"]["error"] < w[k]["error"], k
    holds = {c: h for c, h, _ in s2.verdicts(r)}
    assert holds[next(c for c in holds if c.startswith("the four-bar"))] is True
    assert holds[next(c for c in holds if c.startswith("the physics-based"))] is True
    assert holds[next(c for c in holds if c.startswith("GA15 beats LM15"))] is False
    text, figs = s2.report(r)
    common = _script("common")
    path = common.write_report(tmp_path, "seed002", text, figs)
    assert path.read_text().count("| physics LM |") == 1
    assert (tmp_path / "seed002_main.png").stat().st_size > 1000
    assert (tmp_path / "seed002_wrist.png").stat().st_size > 1000
    assert not list(tmp_path.glob(".*partial*"))


def test_seed003_and_seed004_quick_runs_write_their_reports(tmp_path, capsys):
    for name in ("seed003", "seed004"):
        assert _script(name).main(["--quick", "--out", str(tmp_path)]) == 0
        text = (tmp_path / f"{name}.md").read_text()
        assert "## Verdicts" in text and (tmp_path / f"{name}.png").stat().st_size > 1000
        for line in text.splitlines():
            if line.startswith("- **"):  # every claim carries one of the three outcomes
                assert any(o in line for o in ("*holds in simulation*", "*does not hold in simulation*",
                                               "*cannot be tested without the real robot*")), line
    assert "separation converges better" in (tmp_path / "seed004.md").read_text()


def test_normal_equations_lm_stops_at_the_optimum_without_a_crawl_of_rejections():
    """Seed 002's zero-offset wrist fit (2 parameters, joint space): after the first step the
    optimum is reached to round-off, and further trial steps only change the cost at
    round-off. normal_lm stops there (MINPACK's ftol test on the predicted reduction), in 3
    evaluations, instead of rejecting steps with ever more damping until xtol (10), and
    agrees with MINPACK."""
    from kincal_pin.loops.joint_space import JointSpaceProblem
    from kincal_pin.solvers import lm
    s2 = _script("seed002")
    robot, _, _ = s2.data(0, 40, 40)
    truth = s2.truth_of(0)
    tp = JointSpaceProblem(robot, np.zeros((1, 5)), {"wrist_beta": [0.0], "wrist_gamma": [0.0]},
                           s2.MOTORS, s2.ATTITUDE)
    qc, mc = s2.wrist_data(robot, np.array([truth[n] for n in tp.names]), 60, 11)
    prob = JointSpaceProblem(robot, qc, mc, s2.MOTORS, s2.ATTITUDE, poly=0, source="wrist")
    free = prob.identifiable(lambda n: n.endswith(".c0"))
    ours = lm.solve(prob, np.zeros(prob.n), free)
    old, lm.PLAIN = lm.PLAIN, "minpack"
    try:
        ref = lm.solve(prob, np.zeros(prob.n), free)
    finally:
        lm.PLAIN = old
    assert ours.converged and ours.nfev <= 4, (ours.nfev, ours.message)
    assert abs(ours.cost - ref.cost) <= 1e-9 * ref.cost
    assert np.allclose(ours.x[free], ref.x[free], atol=1e-7)
