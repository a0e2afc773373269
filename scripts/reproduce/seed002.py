#!/usr/bin/env python3
"""Seed 002 reproduced in simulation: hierarchical calibration of the 5-DOF hybrid arm.

Our model of the arm is robots/hybrid5dof with its declared Table 2 parameters (36); the
truth has errors uniform within Table 2 on all of them. Then, as the paper does:

1. Main arm (section 4.1, 6.1-6.3): the marker on the wrist base o4, measured by an optical
   tracker of 60 um (NDI Polaris Vega) and 0.01 deg (our assumption); 40 training poses (our
   choice: the paper's 80 make the 20-seed GA study twice as long) and 80 validation poses
   within the joint limits. The 15 parameters of the composite model (13 MDH: a, alpha, d,
   theta of rows 1-3 and beta3, plus the theta3 parallelogram's l_s and l_t) identified by
   GA ("GA15") and Levenberg-Marquardt ("LM15"), the MDH-only ablation ("GA13", "LM13");
   GA's repeatability over 20 seeds; the stress test: 30 poses with theta3 within 5 deg of
   the parallelogram's transmission singularity (crank and upper arm aligned, theta3 =
   +-90 deg; beyond our joint limits of 80 deg, which keep the robot out of it).
2. Wrist (section 4.2, 6.4), with the main arm at its LM15 estimate: an attitude sensor
   gives the platform's angles (beta, gamma) to 0.05 deg (the WIT sensor's +-0.1 deg read
   as two sigma), the encoders the motor angles; 60 calibration and 60 validation poses.
   Identified in joint space (eq. 39, ``kincal_pin.loops.joint_space``): the physics model
   (every wrist parameter: the stages' l_s, l_t, the RUS s, u, r, the zeros), the 2nd- and
   1st-order polynomial transmission fits (the RUS geometry plus c0 + c1 q + c2 q^2 per
   motor), the zero calibration (c0 only); by GA and by LM. Figure: mean orientation error
   of the platform on the validation poses against the sensor's reading [deg] (figure 9a).

    python scripts/reproduce/seed002.py [--quick] [--seeds 20] [--population 30]
        [--generations 40] [--scheduler serial|local|ADDRESS] [--out docs/reproductions]
"""

from __future__ import annotations

import sys
import time
from functools import partial
from pathlib import Path

import numpy as np
import pinocchio as pin

import kincal_pin as kp
from kincal_pin.fit import search_bounds
from kincal_pin.identifiability import analyze
from kincal_pin.loops.joint_space import JointSpaceProblem
from kincal_pin.measurements.dataset import Measurements
from kincal_pin.problem import Problem
from kincal_pin.simulate import sample_closed_configurations
from kincal_pin.solvers.global_opt import solve_global
from kincal_pin.solvers.lm import solve

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import FAILS, HOLDS, UNTESTABLE, bars, parser, publish, table, verdict  # noqa: E402

NOISE = (60e-6, np.deg2rad(0.01))
ATTITUDE = np.deg2rad(0.05)
MDH = ["main.a1", "main.alpha1", "main.d1", "main.theta1", "main.a2", "main.alpha2", "main.d2",
       "main.theta2", "main.a3", "main.alpha3", "main.d3", "main.theta3", "main.beta3"]
FOURBAR = ["arm.l_s", "arm.l_t"]
MOTORS = ["wrist_a_motor", "wrist_b_motor"]
RUS = ["wrist_a.s", "wrist_b.s", "wrist_a.u", "wrist_b.u", "wrist.r", "wrist.r_platform", "wrist.u"]
#: seed 002 figure 7a, 8 and 9a, section 6: mean validation errors [m] / [deg]
PAPER = {"before": 2.199e-3, "GA15": 0.658e-3, "LM15": 0.809e-3, "GA13": 0.885e-3,
         "GA15 over 20 seeds": (0.5722e-3, 0.0071e-3),
         "stress before": 4.495e-3, "stress GA15": 2.212e-3}
PAPER_WRIST = {"before": 0.8976, "physics GA": 0.1767, "physics LM": 0.1929, "2nd-poly GA": 0.2568,
               "1st-poly GA": 0.3843, "zero-cal GA": None}
WRIST_MODELS = {"physics": None, "2nd-poly": 2, "1st-poly": 1, "zero-cal": 0}


def truth_of(seed=0) -> dict:
    """Table 2 errors, uniform within the tolerances, on all 36 parameters."""
    robot = kp.load_robot("hybrid5dof")
    return kp.simulate(robot, 2, {1: "wrist_base"}, params="physical", draw="uniform",
                       seed=seed).truth


def data(seed=0, n_train=40, n_val=80):
    """The robot, main-arm training and validation data (marker on the wrist base)."""
    robot = kp.load_robot("hybrid5dof")
    kw = dict(params="physical", noise=NOISE, errors=truth_of(seed))
    train = kp.simulate(robot, n_train, {1: "wrist_base"}, seed=seed + 1, **kw)
    val = kp.simulate(robot, n_val, {1: "wrist_base"}, base=train.base,
                      marker_placements=train.markers, seed=seed + 2, **kw)
    return robot, train, val


def stress_configurations(robot, n, seed, **simulate_kw):
    """Measurements at n poses with theta3 within 5 deg of the theta3 parallelogram's
    singularity (85-88.5 deg either way; nearer, the true loops no longer close reliably), the
    wrist motors midway so that its stages stay clear; poses where the true robot's loops
    do not close are replaced."""
    rng = np.random.default_rng(seed)
    act = robot.reading_names
    i2, i3 = act.index("theta2"), act.index("motor3")
    good = []
    for k, q in enumerate(sample_closed_configurations(robot, 20 * n, rng)):
        if len(good) == n:
            break
        t3 = rng.choice([-1, 1]) * rng.uniform(np.deg2rad(85), np.deg2rad(88.5))
        q[i3] = q[i2] + t3
        for m in MOTORS:
            q[act.index(m)] = q[i2] + t3 / 2 + rng.uniform(-0.25, 0.25)
        try:
            kp.simulate(robot, 1, {1: "wrist_base"}, q=q[None], seed=k, **simulate_kw)
        except kp.KincalError:
            continue
        good.append(q)
    if len(good) < n:
        raise kp.KincalError(f"only {len(good)} of {n} stress poses close")
    return kp.simulate(robot, n, {1: "wrist_base"}, q=np.array(good), seed=seed + 1,
                       **simulate_kw).measurements


def _evaluate(robot, prob, x, meas):
    """Mean position error [m] of the main-arm model ``x`` (of ``prob``) on ``meas``."""
    vp = kp.build_problem(robot, meas, "physical", kp.Sigmas(*NOISE), base=prob.base.reference,
                          markers={k: b.reference for k, b in prob.markers.items()})
    return float(np.mean(np.linalg.norm(vp.errors(x)[1][0], axis=1)))


def _evaluate_each(robot, prob, x, meas):
    """(mean position error [m] over the poses where the model's loops close, the number of
    poses where they do not): near a singularity a wrong model may not reach a pose."""
    errs, lost = [], 0
    for i in range(len(meas.q)):
        try:
            errs.append(_evaluate(robot, prob, x, meas.subset([i])))
        except kp.KincalError:
            lost += 1
    return (float(np.mean(errs)) if errs else float("nan")), lost


def fit(robot, train, val, names, solver, seed=0, population=30, generations=40, stress=None,
        full=False):
    """Identify the parameters ``names`` (+ the frames) by ``solver``; mean validation
    position error [m], the time [s], the number of geometric parameters identifiable among
    ``names`` (and with ``full`` a dict with
    the evaluations, the estimate, the stress-set error)."""
    prob = kp.build_problem(robot, train.measurements, "physical", kp.Sigmas(*NOISE))
    want = np.array([n in names for n in prob.names[:prob.n_geometric]]
                    + [True] * (prob.n - prob.n_geometric))
    _, J = prob.residuals(np.zeros(prob.n), kinematic=True)
    idx = np.flatnonzero(want)
    ida = analyze(J[:, idx], [prob.names[i] for i in idx], [prob.parameters[i].group for i in idx])
    free = np.zeros(prob.n, bool)
    free[idx[ida.free]] = True
    ev, t = Problem.evaluations, time.perf_counter()
    if solver == "lm":
        x = solve(prob, np.zeros(prob.n), free).x
    else:  # the initial population within the tolerance domain (Table 2), section 4.1
        lo, hi = search_bounds(prob, spread=1.0)
        x = solve_global(prob, np.zeros(prob.n), free, "ga", lo, hi, population=population,
                         generations=generations, seed=seed).x
    dt, ev = time.perf_counter() - t, Problem.evaluations - ev
    err = _evaluate(robot, prob, x, val.measurements)
    rank = int(free[:prob.n_geometric].sum())  # the geometric ones (the frames aside)
    if not full:
        return err, dt, rank
    return err, dt, rank, {"evaluations": ev, "x": dict(zip(prob.names, x)),
                               "stress": None if stress is None else _evaluate_each(robot, prob, x, stress)}


def ga_run(seed, population, generations):
    robot, train, val = data(0)
    return fit(robot, train, val, MDH + FOURBAR, "ga", seed, population, generations)[0]


# ---------------------------------------------------------------------------- the wrist
def closed(robot, q, x_geo) -> tuple[np.ndarray, pin.Model]:
    """Configurations of the robot with physical errors ``x_geo`` closed at readings ``q``."""
    meas = Measurements.placeholder(robot.reading_names, q, {1: "wrist_platform"},
                                    position=False, source="simulation")
    prob = kp.build_problem(robot, meas, "physical", base=pin.SE3.Identity(),
                            markers={1: pin.SE3.Identity()})
    x = np.zeros(prob.n)
    x[:prob.n_geometric] = x_geo
    return prob.closed_configurations(x), robot.model


def _platform(model, Q):
    idx = [model.joints[model.getJointId(n)].idx_q for n in ("wrist_beta", "wrist_gamma")]
    return Q[:, idx[0]], Q[:, idx[1]]


def wrist_data(robot, truth_vec, n, seed):
    """Readings and the attitude sensor's (beta, gamma) [rad] of n wrist poses."""
    rng = np.random.default_rng(seed)
    q = sample_closed_configurations(robot, n, rng)
    Q, model = closed(robot, q, truth_vec)
    beta, gamma = _platform(model, Q)
    return q, {"wrist_beta": beta + rng.normal(0, ATTITUDE, n),
               "wrist_gamma": gamma + rng.normal(0, ATTITUDE, n)}


def _orientation(beta, gamma):
    return np.array([pin.utils.rotate("y", b) @ pin.utils.rotate("x", g) for b, g in zip(beta, gamma)])


def wrist_error(robot, p, x, q, meas) -> float:
    """Mean platform orientation error [deg] of the fitted model on (q, meas), forward: the
    loops closed at the (polynomial-corrected) readings, against the sensor's angles."""
    nb = len(p.blocks[0])
    Q, model = closed(robot, p.corrected_readings(x, q), x[:nb])
    Rp = _orientation(*_platform(model, Q))
    Rm = _orientation(meas["wrist_beta"], meas["wrist_gamma"])
    ang = [np.linalg.norm(pin.log3(a.T @ b)) for a, b in zip(Rp, Rm)]
    return float(np.rad2deg(np.mean(ang)))


def wrist_fit(robot, x_main, q, meas, model, solver, seed=0, population=30, generations=40):
    """Joint-space identification of wrist ``model`` (WRIST_MODELS) with the main arm at
    ``x_main`` {name: value}: the problem, the estimate, the number identified, evaluations,
    seconds."""
    p = JointSpaceProblem(robot, q, meas, MOTORS, ATTITUDE, poly=WRIST_MODELS[model],
                          source="wrist calibration poses")
    x0 = np.array([x_main.get(n, 0.0) for n in p.names])
    if model == "physics":
        free = p.identifiable(lambda n: n.startswith("wrist"))
    elif model == "zero-cal":
        free = p.identifiable(lambda n: n.endswith(".c0"))
    else:
        free = p.identifiable(lambda n: n in RUS or ".c" in n)
    ev, t = Problem.evaluations, time.perf_counter()
    if solver == "lm":
        x = solve(p, x0, free).x
    else:
        half = p.tolerances() * np.where([".c" in n for n in p.names], 3.0, 1.0)
        x = solve_global(p, x0, free, "ga", x0 - half, x0 + half, population=population,
                         generations=generations, seed=seed).x
    return p, x, int(free.sum()), Problem.evaluations - ev, time.perf_counter() - t


# ---------------------------------------------------------------------------- the study
def run(quick=False, seeds=20, population=30, generations=40, scheduler="serial", log=print):
    """Every figure of the study, in a dict."""
    if quick:
        seeds, population, generations = 2, 8, 3
    n_train, n_val, n_stress, n_wrist = (40, 40, 10, 30) if quick else (40, 80, 30, 60)
    out = {"settings": dict(quick=quick, seeds=seeds, population=population, generations=generations,
                            n_train=n_train, n_val=n_val, n_stress=n_stress, n_wrist=n_wrist)}
    robot, train, val = data(0, n_train, n_val)
    kw = dict(params="physical", noise=NOISE, errors=truth_of(0), base=train.base,
              marker_placements=train.markers)
    stress = stress_configurations(robot, n_stress, 7, **kw)
    vp = kp.build_problem(robot, val.measurements, "physical", kp.Sigmas(*NOISE))
    x0 = np.zeros(vp.n)
    out["before"] = float(np.mean(np.linalg.norm(vp.errors(x0)[1][0], axis=1)))
    sp = kp.build_problem(robot, stress, "physical", kp.Sigmas(*NOISE))
    out["stress before"] = float(np.mean(np.linalg.norm(sp.errors(np.zeros(sp.n))[1][0], axis=1)))
    main = {}
    for label, names, solver in (("LM15", MDH + FOURBAR, "lm"), ("GA15", MDH + FOURBAR, "ga"),
                                 ("LM13", MDH, "lm"), ("GA13", MDH, "ga")):
        err, dt, rank, info = fit(robot, train, val, names, solver, 0, population, generations,
                                  stress=stress, full=True)
        main[label] = dict(error=err, seconds=dt, identifiable=rank, **info)
        log(f"[seed002] main arm {label}: {1e3 * err:.3f} mm, {info['evaluations']} evaluations, {dt:.1f} s")
    out["main"] = main
    from kincal_pin.parallel import run_tasks
    t = time.perf_counter()
    out["ga_seeds"] = run_tasks(partial(ga_run, population=population, generations=generations),
                                range(seeds), scheduler=None if scheduler == "local" else scheduler,
                                progress=lambda m: log(f"[seed002] GA15 seeds: {m}"))
    out["ga_seeds_seconds"] = time.perf_counter() - t
    log(f"[seed002] GA15 over {seeds} seeds: {out['ga_seeds_seconds']:.0f} s")

    # stage 2: the wrist, the main arm at its LM15 estimate
    truth = truth_of(0)
    tp = JointSpaceProblem(robot, np.zeros((1, 5)), {"wrist_beta": [0.0], "wrist_gamma": [0.0]},
                           MOTORS, ATTITUDE)
    truth_vec = np.array([truth[n] for n in tp.names])
    qc, mc = wrist_data(robot, truth_vec, n_wrist, 11)
    qv, mv = wrist_data(robot, truth_vec, n_wrist, 12)
    x_main = {k: v for k, v in main["LM15"]["x"].items() if k.startswith(("main.", "arm."))}
    wrist = {"before": wrist_error(robot, tp, np.zeros(tp.n), qv, mv),
             "floor": wrist_error(robot, tp, truth_vec, qv, mv)}
    for model in WRIST_MODELS:
        for solver in ("ga", "lm"):
            p, x, nfree, ev, dt = wrist_fit(robot, x_main, qc, mc, model, solver, 0, population,
                                            generations)
            cost = float(np.sum(p.residuals(x, False)[0] ** 2))
            key = f"{model} {solver.upper()}"
            wrist[key] = dict(error=wrist_error(robot, p, x, qv, mv), parameters=nfree,
                              evaluations=ev, seconds=dt, cost=cost)
            log(f"[seed002] wrist {key}: {wrist[key]['error']:.4f} deg, {nfree} parameters, "
                f"{ev} evaluations, {dt:.1f} s")
    out["wrist"] = wrist
    return out


def _lost(fit) -> str:
    n = fit["stress"][1]
    return f" ({n} poses beyond the model's reach)" if n else ""


def verdicts(r) -> list[tuple[str, bool | None, str]]:
    """(claim, holds?, measured reason) per claim of the paper; None: not testable here."""
    m, w = r["main"], r["wrist"]
    mm = lambda v: f"{1e3 * v:.3f} mm"
    lm15, ga15, lm13 = m["LM15"]["error"], m["GA15"]["error"], m["LM13"]["error"]
    s = np.array(r["ga_seeds"])
    out = [
        ("GA15 beats LM15 because LM is trapped in local optima (0.658 against 0.809 mm)",
         ga15 < lm15, f"LM from the nominal model reaches {mm(lm15)} in {m['LM15']['evaluations']} "
         f"evaluations, GA {mm(ga15)} in {m['GA15']['evaluations']} ({ga15 / lm15:.2f}x LM's "
         "error): LM is not trapped; GA's budget is what limits it"),
        ("the four-bar transmission error matters (GA13 0.885 against GA15 0.658 mm)",
         lm13 > 1.1 * lm15, f"LM13 {mm(lm13)} against LM15 {mm(lm15)} ({lm13 / lm15:.2f}x); "
         f"GA13 {mm(m['GA13']['error'])} against GA15 {mm(ga15)}"),
        ("GA is repeatable: 0.5722 +- 0.0071 mm over 20 seeds",
         bool(s.std() < 0.1 * s.mean()), f"ours {mm(s.mean())} +- {mm(s.std())} over {len(s)} "
         f"seeds at {r['settings']['population']} x {r['settings']['generations']} (the paper's "
         "budget is not stated); LM gives one answer"),
        ("calibration still improves the arm near the transmission singularity (4.495 to 2.212 mm, "
         "50.8 %), and errors there are larger than on the validation set",
         min(m["GA15"]["stress"][0], m["LM15"]["stress"][0]) < 0.7 * r["stress before"]
         and r["stress before"] > r["before"],
         f"before {mm(r['stress before'])} (validation set {mm(r['before'])}), after GA15 "
         f"{mm(m['GA15']['stress'][0])}" + _lost(m["GA15"]) + f", LM15 "
         f"{mm(m['LM15']['stress'][0])}" + _lost(m["LM15"])
         + f" ({100 * (1 - m['LM15']['stress'][0] / r['stress before']):.1f} % better)"),
        ("the physics-based transmission model beats the polynomial fits (0.1767 against "
         "0.2568 and 0.3843 deg)",
         w["physics LM"]["error"] < min(w["2nd-poly LM"]["error"], w["1st-poly LM"]["error"]),
         f"LM: physics {w['physics LM']['error']:.4f}, 2nd-poly {w['2nd-poly LM']['error']:.4f}, "
         f"1st-poly {w['1st-poly LM']['error']:.4f}, zero-cal {w['zero-cal LM']['error']:.4f} deg "
         f"(floor {w['floor']:.4f} deg: the true model against the sensor)"),
        ("GA beats LM on the wrist (0.1767 against 0.1929 deg)",
         w["physics GA"]["error"] < w["physics LM"]["error"],
         f"GA {w['physics GA']['error']:.4f} deg ({w['physics GA']['evaluations']} evaluations), "
         f"LM {w['physics LM']['error']:.4f} deg ({w['physics LM']['evaluations']} evaluations)"),
        ("the prototype's own figures (2.199 mm, 0.8976 deg before calibration)", None,
         "our truth is drawn within Table 2's tolerances, so the starting errors are ours "
         f"({mm(r['before'])}, {w['before']:.4f} deg), not the prototype's; the paper does not "
         "give its identified wrist values"),
    ]
    return out


def report(r) -> tuple[str, dict]:
    """The Markdown text and its figures."""
    st, m, w = r["settings"], r["main"], r["wrist"]
    f3 = lambda v: f"{1e3 * v:.3f}"
    rows = [["before", f3(r["before"]), f3(PAPER["before"]), "", "", ""]]
    for k in ("LM15", "GA15", "LM13", "GA13"):
        p = PAPER.get(k)
        rows.append([k, f3(m[k]["error"]), "" if p is None else f3(p), m[k]["identifiable"],
                     m[k]["evaluations"], f"{m[k]['seconds']:.1f}"])
    s = np.array(r["ga_seeds"])
    wrows = [["before", f"{w['before']:.4f}", f"{PAPER_WRIST['before']:.4f}", "", "", ""],
             ["floor (true model)", f"{w['floor']:.4f}", "", "", "", ""]]
    for model in WRIST_MODELS:
        for solver in ("GA", "LM"):
            k = f"{model} {solver}"
            p = PAPER_WRIST.get(k)
            wrows.append([k, f"{w[k]['error']:.4f}", "" if p is None else f"{p:.4f}",
                          w[k]["parameters"], w[k]["evaluations"], f"{w[k]['seconds']:.1f}"])
    marks = {True: HOLDS, False: FAILS, None: UNTESTABLE}
    text = "\n\n".join([
        "# Seed 002 reproduced in simulation: hierarchical calibration of the hybrid arm",
        "Generated by `python scripts/reproduce/seed002.py`" + (" --quick (a smaller run)" if st["quick"] else "")
        + ". The robot is our model `robots/hybrid5dof` of the paper's prototype (Table 1); the "
        "truth has every Table 2 parameter (36) wrong, uniform within its tolerance. Main arm: "
        f"optical tracker 60 um / 0.01 deg, {st['n_train']} training and {st['n_val']} "
        "validation poses (the paper: 80 + 80), the marker on the wrist base. Wrist: attitude "
        f"sensor 0.05 deg (WIT +-0.1 deg as 2 sigma), {st['n_wrist']} calibration and "
        f"{st['n_wrist']} validation poses (the paper: 60 + 60), identified in joint space "
        "(eq. 39) with the main arm at its LM15 estimate. GA: pymoo, population "
        f"{st['population']}, {st['generations']} generations, initial population within Table 2 "
        "(polynomial coefficients within 0.6 deg per unit of their power).",
        "## Main arm: mean position error on the validation poses [mm] (figure 7a)",
        table(["model", "ours", "paper", "identifiable (of 15 / 13; frames unknown)", "evaluations",
               "time [s]"], rows),
        f"GA15 over {len(s)} seeds: {1e3 * s.mean():.4f} +- {1e3 * s.std():.4f} mm (paper 0.5722 +- "
        f"0.0071 mm), {r['ga_seeds_seconds']:.0f} s.",
        "## Stress test: mean position error near the transmission singularity [mm] (figure 8)",
        table(["", "ours", "paper"], [["before", f3(r["stress before"]), f3(PAPER["stress before"])],
                                      ["GA15", f3(m["GA15"]["stress"][0]) + _lost(m["GA15"]),
                                       f3(PAPER["stress GA15"])],
                                      ["LM15", f3(m["LM15"]["stress"][0]) + _lost(m["LM15"]), ""]]),
        f"{st['n_stress']} poses with theta3 within 5 deg of +-90 deg (our joint limits stop at "
        "80 deg), the models fitted on the ordinary training poses.",
        "## Wrist: mean orientation error on the validation poses [deg] (figure 9a)",
        table(["model", "ours", "paper", "parameters", "evaluations", "time [s]"], wrows),
        "![main arm](seed002_main.png)\n\n![wrist](seed002_wrist.png)",
        "## Verdicts",
        "\n".join(verdict(c, marks[h], why) for c, h, why in verdicts(r)),
    ]) + "\n"
    figs = {"seed002_main.png": bars("seed 002 main arm", ["before", "LM15", "GA15", "LM13", "GA13"],
                                     [1e3 * r["before"]] + [1e3 * m[k]["error"] for k in ("LM15", "GA15", "LM13", "GA13")],
                                     [1e3 * PAPER[k] if k in PAPER else None for k in ("before", "LM15", "GA15", "LM13", "GA13")],
                                     "mean position error [mm]")}
    keys = ["before", "physics GA", "physics LM", "2nd-poly GA", "1st-poly GA", "zero-cal GA"]
    figs["seed002_wrist.png"] = bars("seed 002 wrist", keys,
                                     [w[k] if k == "before" else w[k]["error"] for k in keys],
                                     [PAPER_WRIST[k] for k in keys], "mean orientation error [deg]")
    return text, figs


def main(argv=None) -> int:
    ap = parser(__doc__, 20, "fewer poses, tiny GA", swarm=(30, 40))
    a = ap.parse_args(argv)
    r = run(a.quick, a.seeds, a.population, a.generations, a.scheduler,
            log=lambda s: print(s, file=sys.stderr))
    text, figs = report(r)
    publish(a.out, "seed002", text, figs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
