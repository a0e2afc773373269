"""The seed reproductions of scripts/reproduce/ (run here small, for their structure and the
verdicts they measure)."""

import importlib.util
from pathlib import Path

import numpy as np
import pinocchio as pin

import kincal_pin as kp

ROOT = Path(__file__).resolve().parents[1]


def _script(name):
    spec = importlib.util.spec_from_file_location(name,
                                                  ROOT / "scripts" / "reproduce" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _mdh(alpha, a, theta, d):
    """Craig's modified DH transform Rx(alpha) Tx(a) Rz(theta) Tz(d), by hand."""
    ca, sa, ct, st = np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta)
    return np.array([[ct, -st, 0, a], [st * ca, ct * ca, -sa, -sa * d],
                     [st * sa, ct * sa, ca, ca * d], [0, 0, 0, 1]])


def test_seed003_the_papers_12_parameter_model_its_jacobian_and_its_rank():
    """PaperArm against hand-built modified-DH products and central differences; the rank of
    its 36 x 12 Jacobian on 12 points, from the differences alone: 9 at nominal."""
    from oracle import finite_difference_jacobian
    s3 = _script("seed003")
    rng = np.random.default_rng(4)
    q = rng.uniform(-2.5, 2.5, (12, 3))
    x = s3.truth_of(0) - s3.NOMINAL
    prob = s3.PaperArm(q, np.zeros((12, 3)))
    p = s3.NOMINAL + x
    for i in (0, 7):
        T = np.eye(4)
        for k in range(4):  # rows (alpha_{k}, a_{k}, theta_{k+1}, d_{k+1}) by hand
            T = T @ _mdh(p[4 + k], p[k], q[i, k] if k < 3 else 0.0, p[8 + k])
        assert np.allclose(prob.positions(x)[i], T[:3, 3], atol=1e-12)
    for at in (x, rng.normal(0, 0.02, 12)):
        J = prob.residuals(at)[1]
        assert np.allclose(J, finite_difference_jacobian(prob, at), atol=1e-7)
    assert np.linalg.matrix_rank(finite_difference_jacobian(prob, np.zeros(12)), tol=1e-6) == 9
    assert s3.rank_of(prob.residuals(np.zeros(12))[1])[0] == 9
    assert s3.rank_of(prob.residuals(x)[1])[0] == 11  # d3, alpha3, de: two tip coordinates


def test_seed003_run_least_squares_reaches_the_floor_and_the_verdicts_follow_the_figures(tmp_path):
    s3 = _script("seed003")
    out = s3.run(0, population=10, budget=0.03)
    assert out["lm"]["train"].sum() <= out["floor"]["train"].sum() * (1 + 1e-6)
    assert out["lm"]["train"].sum() < 0.1 * out["nominal"]["train"].sum()
    assert out["kincal_dh_base_known"][0] > 3 * out["lm"]["train"].sum()  # no a0, alpha0
    assert out["rank_nominal"] == 9 and len(out["pso"]["history"]) == 12
    f = s3.summary([out, out])
    holds = {c: h for c, h, _, _ in s3.verdicts(f)}
    ls = next(c for c in holds if c.startswith("with the base row"))
    beat = next(c for c in holds if c.startswith("the four intelligent"))
    sapso = next(c for c in holds if c.startswith("SA-PSO"))
    rank = next(c for c in holds if c.startswith("12 parameters"))
    assert holds[ls] and not holds[beat] and not holds[sapso] and not holds[rank]
    # figures that violate each verdict flip it
    g = {**f, "sum": {**f["sum"], "lm": (9e-3, 0.0), "pso": (3e-3, 0), "ga": (3e-3, 0),
                      "qpso": (3e-3, 0), "sapso": (2e-3, 0)}, "rank_nominal": [12, 12]}
    flipped = {c: h for c, h, _, _ in s3.verdicts(g)}
    assert not flipped[ls] and flipped[beat] and flipped[sapso] and flipped[rank]
    text, figs = s3.report([out, out], 10, 0.03, True)
    path = _script("common").write_report(tmp_path, "seed003", text, figs)
    body = path.read_text()
    assert "### Table 9 (QPSO, SA-PSO)" in body and "| a0 (cm) | -51 |" in body
    assert (tmp_path / "seed003_fitness.png").stat().st_size > 1000
    for line in body.splitlines():
        if line.startswith("- **"):
            assert "criterion:" in line and "measured:" in line, line


def test_seed004_the_papers_group_2_iteration_and_the_verdicts_follow_the_figures(tmp_path):
    s4 = _script("seed004")
    r = s4.run(0)
    for k in s4.FITS:
        improvement = 1 - r[k][1, :3] / r["before"][1, :3]
        assert np.all(improvement > 0.9), (k, improvement)
        assert np.all(r[k][1] < 3 * r["floor"][1])
    # eqs. 20-26 and LM on the actuator residual: the same estimator to a few per cent
    assert abs(r["paper"][1, :3].mean() / r["sep_none"][1, :3].mean() - 1) < 0.1
    assert all(len(v) <= 5 and v[-1] < 1e-9 and v[0] > 1e-4 for v in r["steps"].values())
    allruns = {s4.SETTINGS[0][0]: [r, r], s4.SETTINGS[1][0]: [r, r]}
    f = s4.summary(allruns)
    sep, imp, imp_rot, band, steps = [c for c, _, _, _ in s4.verdicts(f)]
    holds = {c: h for c, h, _, _ in s4.verdicts(f)}
    assert holds[steps] and holds[band]
    # figures that violate each verdict flip it
    worse = {k: {n: np.full(2, 1.2) for n in v} for k, v in f["ratio"].items()}
    better = {k: {n: np.full(2, 0.8) for n in v} for k, v in f["ratio"].items()}

    def flip(**kw):
        return {c: h for c, h, _, _ in s4.verdicts({**f, **kw})}
    assert flip(ratio=worse)[sep] is False and flip(ratio=better)[sep] is True
    assert flip(time=np.array([0.5, 1.5]))[steps] is False
    assert flip(steps_at_5=2e-6)[steps] is False
    assert flip(improved=np.full((2, 6), 95.0))[imp] is True
    assert flip(improved=np.full((2, 6), 80.0))[imp] is False
    assert flip(improved=np.full((2, 6), 95.0))[imp_rot] is True
    assert flip(improved=np.array([[95.0] * 5 + [85.0]] * 2))[imp_rot] is False
    assert flip(after_max=np.full((2, 6), 4e-4))[band] is False
    text, figs = s4.report(allruns)
    path = _script("common").write_report(tmp_path, "seed004", text, figs)
    body = path.read_text()
    assert "-0.5492 ± 2.5218 mm" in body and "96.60%" in body  # Table III, the paper's values
    assert (tmp_path / "seed004_fig8.png").stat().st_size > 1000


def test_seed002_main_arm_models_registered_frames_and_the_registration():
    """LM on the main arm: the frames registered first (the paper's AOP) make more of the 15
    identifiable than the frames searched; the four-bar's two parameters matter; a small GA
    budget stays far from the least-squares optimum. The registration (Kabsch on four
    noisy markers) recovers a known base placement to the noise."""
    s2 = _script("seed002")
    truth = pin.SE3(pin.exp3(np.array([0.3, -0.2, 1.1])), np.array([1.2, -0.4, 0.3]))
    est = s2.register_base(truth, 3, noise=0.0)
    assert np.allclose(est.homogeneous, truth.homogeneous, atol=1e-12)
    est = s2.register_base(truth, 3)
    assert np.linalg.norm(est.translation - truth.translation) < 0.5e-3
    robot, train, val = s2.data(0)
    reg = s2.register_base(train.base, 77)
    lm15, _, rank15 = s2.fit(robot, train, val, s2.MDH + s2.FOURBAR, "lm", registered=reg)
    lm13, _, rank13 = s2.fit(robot, train, val, s2.MDH, "lm", registered=reg)
    _, _, rank_searched = s2.fit(robot, train, val, s2.MDH + s2.FOURBAR, "lm")
    ga15, _, _ = s2.fit(robot, train, val, s2.MDH + s2.FOURBAR, "ga", population=8,
                        generations=3, registered=reg)
    vp = kp.build_problem(robot, val.measurements, "physical")
    before = np.mean(np.linalg.norm(vp.errors(np.zeros(vp.n))[1][0], axis=1))
    assert lm15 < 0.2 * before and lm13 > lm15 and rank13 < rank15
    assert rank15 > rank_searched  # the registered base makes d1 and theta1 identifiable
    assert ga15 >= lm15  # a small GA budget: far from the least-squares optimum


def _paper_like_figures():
    """Figures (as seed002.figures returns them) that agree with every claim of the paper:
    each verdict holds; each test below changes one figure to contradict one claim."""
    s2 = _script("seed002")
    a = lambda *v: np.array(v, float)  # noqa: E731
    f = {"draws": 2, "before": a(2.2e-3, 2.1e-3), "stress before": a(4.5e-3, 4.4e-3),
         "GA15": a(0.66e-3, 0.65e-3), "LM15": a(0.81e-3, 0.80e-3), "GA13": a(0.89e-3, 0.88e-3),
         "LM13": a(0.9e-3, 0.9e-3), "GA15 frames searched": a(1e-3, 1e-3),
         "LM15 frames searched": a(1e-3, 1e-3), "stress GA15": a(2.2e-3, 2.2e-3),
         "stress LM15": a(2e-3, 2e-3), "stress GA13": a(3e-3, 3e-3), "stress LM13": a(3e-3, 3e-3),
         "stress lost GA15": a(0, 0), "wrist before": a(0.9, 0.9), "wrist floor": a(0.05, 0.05),
         "wrist physics GA": a(0.177, 0.176), "wrist physics LM": a(0.193, 0.192),
         "wrist 2nd-poly GA": a(0.257, 0.256), "wrist 1st-poly GA": a(0.384, 0.383),
         "wrist 2nd-poly LM": a(0.3, 0.3), "wrist 1st-poly LM": a(0.4, 0.4),
         "ga seeds": a(0.5722e-3, 0.5793e-3, 0.5651e-3), "ga seeds searched": a(1e-3, 2e-3),
         "sens main top": ["arm.l_t", "arm.l_s"] + s2.MDH, "sens main old top": s2.MDH + s2.FOURBAR,
         "sens rank l_t": 1, "sens rank l_s": 2, "sens old rank l_t": 14,
         "sens smallest five": sorted(s2.PAPER_EXCLUDED), "sens chain top": "wrist_a_stage3.l_t",
         "sens K wrist": {"wrist_a_stage3.l_t": 0.0167}}
    return s2, f


def test_seed002_verdicts_hold_on_the_papers_figures_and_each_flips_on_a_contrary_figure():
    """Every verdict is computed from the figures by its stated criterion: on figures that
    agree with the paper they all hold; changing the one figure a criterion reads makes that
    verdict (and only that one) fail."""
    s2, f = _paper_like_figures()
    base = {c: h for c, h, _ in s2.verdicts(f)}
    assert [h for h in base.values()] == [True] * (len(base) - 1) + [None]
    assert all("criterion:" in why for c, h, why in s2.verdicts(f) if h is not None)
    flips = {"GA15 beats LM15": {"LM15": f["GA15"] * 0.99},
             "the four-bar transmission": {"GA13": f["GA15"] * 1.05},
             "GA is repeatable": {"ga seeds": np.array([0.4e-3, 0.6e-3, 0.8e-3])},
             "GA15 still improves": {"stress GA15": f["stress before"] * 0.8},
             "the physics-based": {"wrist 2nd-poly GA": f["wrist physics GA"] * 0.99},
             "GA beats LM on the wrist": {"wrist physics GA": f["wrist physics LM"] * 1.01},
             "the main arm's transmission": {"sens main top": ["main.theta1", "arm.l_t"] + s2.MDH},
             "the reduced set": {"sens smallest five": ["main.alpha3", "main.beta3", "main.d3",
                                                       "wrist_a_stage1.l_s", "wrist_a.u"]},
             "the third stage's": {"sens chain top": "wrist_a_stage1.l_t",
                                   "sens K wrist": {"wrist_a_stage3.l_t": 0.01,
                                                    "wrist_a_stage1.l_t": 0.02}}}
    for start, change in flips.items():
        out = {c: h for c, h, _ in s2.verdicts({**f, **change})}
        flipped = [c for c in out if out[c] != base[c]]
        assert len(flipped) == 1 and flipped[0].startswith(start), (start, flipped)
    # the stress verdict is about GA15 as the paper's: LM15's success does not rescue it
    out = {c: h for c, h, _ in s2.verdicts({**f, "stress GA15": f["stress before"] * 1.5,
                                            "stress LM15": f["stress before"] * 0.05})}
    assert out[next(c for c in out if c.startswith("GA15 still improves"))] is False
    # the four-bar verdict reads the GA pair: the LM pair agreeing does not rescue it
    out = {c: h for c, h, _ in s2.verdicts({**f, "GA13": f["GA15"], "LM13": 3 * f["LM15"]})}
    assert out[next(c for c in out if c.startswith("the four-bar"))] is False
    # geometry or method: both methods fail on the geometry -> it is the geometry
    g = {**f, "sens main top": s2.MDH + s2.FOURBAR}
    assert "it is our geometry" in s2.geometry_or_method(g)
    assert "reproduces" in s2.geometry_or_method(f)


def test_seed002_small_study_writes_its_tables_figures_and_verdicts(tmp_path):
    """One truth draw of the study, small (main arm with frames registered and searched,
    stress set, wrist in joint space, the sensitivity at M = 20 / N = 2): the report holds
    Tables 3-5 with the paper's values beside ours, the redrawn figures, and verdicts."""
    s2 = _script("seed002")
    d = s2.run_draw(0, quick=True, population=6, generations=2, log=lambda s: None)
    m, w = d["main"], d["wrist"]
    assert m["LM15"]["error"] < 0.2 * d["before"]          # calibration: an order of magnitude
    assert m["LM13"]["error"] > m["LM15"]["error"]   # without the four-bar: worse (8 % on draw 0)
    assert d["stress before"] > d["before"]                # the singularity amplifies the errors
    assert m["LM15"]["rmse"] >= m["LM15"]["error"]         # RMSE >= mean error
    assert w["physics LM"]["error"] < 0.5 * w["before"]
    assert w["physics LM"]["error"] < 1.3 * w["floor"]     # down to the attitude sensor's noise
    r = {"settings": dict(quick=True, draws=1, seeds=2, population=6, generations=2, samples=20,
                          poses=2, n_train=40, n_val=40, n_stress=6, n_wrist=30),
         "sensitivity": s2.sensitivity_study(20, 2, log=lambda s: None), "draws": [d],
         "ga_seeds": [m["GA15"]["rmse"], 1.01 * m["GA15"]["rmse"]],
         "ga_seeds searched": [m["GA15 frames searched"]["rmse"]] * 2}
    text, figs = s2.report(r)
    common = _script("common")
    path = common.write_report(tmp_path, "seed002", text, figs)
    body = path.read_text()
    for head in ("## Table 3", "## Table 4", "## Table 5", "## Sensitivity", "## Verdicts"):
        assert head in body, head
    assert "| serial arm | main.a1 | **" in body and "(0.209; " in body
    assert "| physics GA |" in body and "0.5722" in body
    for name in ("main", "wrist", "fig4", "fig7", "fig9"):
        assert (tmp_path / f"seed002_{name}.png").stat().st_size > 1000, name
    assert not list(tmp_path.glob(".*partial*"))


def test_normal_equations_lm_stops_at_the_optimum_without_a_crawl_of_rejections():
    """Seed 002's zero-offset wrist fit (2 parameters, joint space): after the first step the
    optimum is reached to round-off, and further trial steps only change the cost at
    round-off. normal_lm stops there (MINPACK's ftol test on the predicted reduction), in 3
    evaluations, instead of rejecting steps with ever more damping until xtol (10), and
    agrees with MINPACK."""
    from kincal_pin.loops.joint_space import JointSpaceProblem
    from kincal_pin.solvers import lm
    s2 = _script("seed002")
    robot = kp.load_robot("hybrid5dof")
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
