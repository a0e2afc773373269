#!/usr/bin/env python3
"""Seed 002 reproduced in simulation: hierarchical calibration of the 5-DOF hybrid arm.

Our model of the arm is robots/hybrid5dof with its declared Table 2 parameters (36); each
truth draw has errors uniform within Table 2 on all of them (``--draws`` of them; the figures
are the mean +- std over the draws). Then, as the paper does:

0. Sensitivity (section 3, Fig. 4): ``kincal_pin.sensitivity`` with the paper's method (normal
   errors sigma = tolerance / 6, M draws over N poses, eq. 37's E_pose = E_p [mm] + E_o [deg]
   of the wrist base o4) on the main arm's 15, the joint-space variant (platform angles
   imposed, wrist motors predicted) on the wrist and its drive chains; the earlier reading
   (uniform within the tolerance, position only) beside it on the main arm.
1. Main arm (section 4.1, 6.1-6.2): the marker on the wrist base o4, measured by an optical
   tracker of 60 um (NDI Polaris Vega) and 0.01 deg (our assumption); 40 training poses (our
   choice: the paper's 80 make the study twice as long) and 80 validation poses. The frames
   are registered first, as the paper does (section 5): the base by the absolute orientation
   problem (Kabsch) on four markers at design positions near the base, measured with the
   tracker's noise; the marker plate's placement on o4 known from the design (exact here).
   The GA (section 4.1: eq. 38's cost, our problem's weighted squared residuals; initial
   population within Table 2) then searches only the geometric errors: 15 of the composite
   model ("GA15": 13 MDH + the theta3 parallelogram's l_s, l_t) or 13 ("GA13"); LM the same
   ("LM15", "LM13", from the nominal model). Beside it, our earlier set-up (frames searched
   too, within 5 mm / 0.5 deg of their closed-form estimates): its effect measured. GA's
   repeatability: 20 seeds on draw 0 (RMSE, as the paper's 0.5722 +- 0.0071 mm). Stress test:
   30 poses with theta3 within 5 deg of the parallelogram's transmission singularity.
2. Wrist (section 4.2, 6.3), the main arm at its LM15 estimate: an attitude sensor gives the
   platform's angles to 0.05 deg (WIT +-0.1 deg read as 2 sigma), the encoders the motor
   angles; 60 calibration and 60 validation poses; joint-space identification (eq. 39) of the
   physics model, 2nd/1st-order polynomial fits and the zero calibration, by GA and by LM.

    python scripts/reproduce/seed002.py [--quick] [--draws 10] [--seeds 20] [--population 30]
        [--generations 40] [--poses 20] [--scheduler serial|local|ADDRESS]
        [--out docs/reproductions]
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
MAIN_MODELS = {"GA15": (MDH + FOURBAR, "ga"), "LM15": (MDH + FOURBAR, "lm"),
               "GA13": (MDH, "ga"), "LM13": (MDH, "lm")}
#: seed 002 figure 7a, 8 and 9a, section 6: mean validation errors [m] / [deg]
PAPER = {"before": 2.199e-3, "GA15": 0.658e-3, "LM15": 0.809e-3, "GA13": 0.885e-3,
         "GA15 over 20 seeds": (0.5722e-3, 0.0071e-3),
         "stress before": 4.495e-3, "stress GA15": 2.212e-3}
PAPER_WRIST = {"before": 0.8976, "physics GA": 0.1767, "physics LM": 0.1929, "2nd-poly GA": 0.2568,
               "1st-poly GA": 0.3843, "zero-cal GA": None}
WRIST_MODELS = {"physics": None, "2nd-poly": 2, "1st-poly": 1, "zero-cal": 0}
#: seed 002 Table 3 (identified values, mm or deg; None: "-", not identified) by our names
PAPER_TABLE3 = {
    "main.a1": 0.209, "main.alpha1": 0.498, "main.d1": 0.037, "main.theta1": 0.394,
    "main.a2": -0.179, "main.alpha2": 0.420, "main.d2": 0.739, "main.theta2": 0.420,
    "main.a3": 0.844, "main.alpha3": None, "main.d3": 0.074, "main.theta3": 0.397,
    "main.beta3": None, "arm.l_s": 0.0122, "arm.l_t": -0.119,
    "wrist_a_stage1.l_s": None, "wrist_a_stage1.l_t": 0.025, "wrist_a_stage2.l_s": None,
    "wrist_a_stage2.l_t": -0.003, "wrist_a_stage3.l_s": 0.124, "wrist_a_stage3.l_t": 0.472,
    "wrist_b_stage1.l_s": -0.128, "wrist_b_stage1.l_t": 0.003, "wrist_b_stage2.l_s": -0.308,
    "wrist_b_stage2.l_t": 0.166, "wrist_b_stage3.l_s": 0.309, "wrist_b_stage3.l_t": -0.315,
    "wrist_a.s": -0.08, "wrist.r": 0.349, "wrist_a.u": None}
#: seed 002 section 3 / Fig. 4: the sensitivity indices the text gives, and the five of the
#: 24 it leaves out of the reduced set
PAPER_SENS = {"arm.l_t": 0.2402, "arm.l_s": 0.1736, "wrist_a_stage3.l_t": 0.0167,
              "wrist.r": 0.0007, "wrist_a.s": 0.0008, "wrist_a.u": 0.0001}
PAPER_EXCLUDED = {"main.alpha3", "main.beta3", "wrist_a_stage2.l_s", "wrist_a_stage1.l_s",
                  "wrist_a.u"}
#: the paper's 24 (Table 2) by our names: the main arm, one drive chain (A), the RUS s, r, u
PAPER_24 = MDH + FOURBAR + ["wrist_a.s", "wrist.r", "wrist_a.u"] + [
    f"wrist_a_stage{k}.{p}" for k in (1, 2, 3) for p in ("l_s", "l_t")]
WRIST_JS = {"measured": ["wrist_beta", "wrist_gamma"], "predicted": MOTORS}


def truth_of(draw=0) -> dict:
    """Table 2 errors, uniform within the tolerances, on all 36 parameters (drawn at the
    reference readings, so that no pose sampling can refuse a draw)."""
    robot = kp.load_robot("hybrid5dof")
    q0 = np.zeros((1, len(robot.reading_names)))
    return kp.simulate(robot, 1, {1: "wrist_base"}, params="physical", draw="uniform",
                       q=q0, seed=draw).truth


def data(draw=0, n_train=40, n_val=80):
    """The robot, main-arm training and validation data (marker on the wrist base)."""
    robot = kp.load_robot("hybrid5dof")
    kw = dict(params="physical", noise=NOISE, errors=truth_of(draw))
    train = kp.simulate(robot, n_train, {1: "wrist_base"}, seed=1000 * draw + 1, **kw)
    val = kp.simulate(robot, n_val, {1: "wrist_base"}, base=train.base,
                      marker_placements=train.markers, seed=1000 * draw + 2, **kw)
    return robot, train, val


def register_base(true_base: pin.SE3, seed: int, noise: float = NOISE[0]) -> pin.SE3:
    """Section 5's registration: four non-collinear markers at design positions in the base
    frame [m], measured by the tracker (the true base placement, plus noise [m]); the base
    placement that fits them best (absolute orientation problem, Kabsch / Horn)."""
    P_B = np.array([[0.3, 0.0, 0.0], [0.0, 0.3, 0.0], [-0.3, 0.0, 0.05], [0.0, -0.3, 0.1]])
    rng = np.random.default_rng(seed)
    P_C = (true_base.rotation @ P_B.T).T + true_base.translation + rng.normal(0, noise, P_B.shape)
    cb, cc = P_B.mean(0), P_C.mean(0)
    U, _, Vt = np.linalg.svd((P_C - cc).T @ (P_B - cb))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    return pin.SE3(R, cc - R @ cb)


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


def point_errors(robot, prob, x, meas) -> np.ndarray:
    """(N,) position errors [m] of the main-arm model ``x`` (of ``prob``) on ``meas``."""
    vp = kp.build_problem(robot, meas, "physical", kp.Sigmas(*NOISE), base=prob.base.reference,
                          markers={k: b.reference for k, b in prob.markers.items()})
    return np.linalg.norm(vp.errors(x)[1][0], axis=1)


def _evaluate_each(robot, prob, x, meas):
    """(mean position error [m] over the poses where the model's loops close, the number of
    poses where they do not): near a singularity a wrong model may not reach a pose."""
    errs, lost = [], 0
    for i in range(len(meas.q)):
        try:
            errs.append(point_errors(robot, prob, x, meas.subset([i]))[0])
        except kp.KincalError:
            lost += 1
    return (float(np.mean(errs)) if errs else float("nan")), lost


def main_problem(robot, train, registered: pin.SE3 | None):
    """The main arm's problem: frames at the registered base and the design marker placement
    (``registered``: the base placement), or estimated in closed form (None)."""
    if registered is None:
        return kp.build_problem(robot, train.measurements, "physical", kp.Sigmas(*NOISE))
    return kp.build_problem(robot, train.measurements, "physical", kp.Sigmas(*NOISE),
                            base=registered, markers=train.markers)


def fit(robot, train, val, names, solver, seed=0, population=30, generations=40, stress=None,
        full=False, registered: pin.SE3 | None = None):
    """Identify the parameters ``names`` by ``solver``, the frames fixed at ``registered``
    (the base placement; the marker's from the design) or searched too (None); validation
    position errors: (mean [m], time [s], the number of geometric parameters identifiable
    among ``names``), with ``full`` a dict with the per-point errors, RMSE, evaluations, the
    estimate and the stress-set error."""
    prob = main_problem(robot, train, registered)
    frames = registered is None
    want = np.array([n in names for n in prob.names[:prob.n_geometric]]
                    + [frames] * (prob.n - prob.n_geometric))
    _, J = prob.residuals(np.zeros(prob.n), kinematic=True)
    idx = np.flatnonzero(want)
    ida = analyze(J[:, idx], [prob.names[i] for i in idx], [prob.parameters[i].group for i in idx])
    free = np.zeros(prob.n, bool)
    free[idx[ida.free]] = True
    ev, t = Problem.evaluations, time.perf_counter()
    if solver == "lm":
        x = solve(prob, np.zeros(prob.n), free).x
    else:  # the initial population within the tolerance domain (Table 2), section 4.1; with
        # the frames registered the GA searches all the named errors, as the paper's does
        lo, hi = search_bounds(prob, spread=1.0)
        x = solve_global(prob, np.zeros(prob.n), want if not frames else free, "ga", lo, hi,
                         population=population, generations=generations, seed=seed).x
    dt, ev = time.perf_counter() - t, Problem.evaluations - ev
    e = point_errors(robot, prob, x, val.measurements)
    rank = int(free[:prob.n_geometric].sum())  # the geometric ones (the frames aside)
    if not full:
        return float(e.mean()), dt, rank
    return float(e.mean()), dt, rank, {
        "evaluations": ev, "x": dict(zip(prob.names, x, strict=True)), "points": e,
        "rmse": float(np.sqrt(np.mean(e ** 2))),
        "identified": [prob.names[i] for i in np.flatnonzero(free[:prob.n_geometric])],
        "stress": None if stress is None else _evaluate_each(robot, prob, x, stress)}


def ga_run(seed, population, generations, registered=True):
    """GA15 on draw 0 with its own seed: the validation RMSE [m] (the paper's repeatability
    figure)."""
    robot, train, val = data(0)
    reg = register_base(train.base, 77) if registered else None
    return fit(robot, train, val, MDH + FOURBAR, "ga", seed, population, generations,
               full=True, registered=reg)[3]["rmse"]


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
    return np.array([pin.utils.rotate("y", b) @ pin.utils.rotate("x", g)
                     for b, g in zip(beta, gamma, strict=True)])


def wrist_errors(robot, p, x, q, meas) -> np.ndarray:
    """(N,) platform orientation errors [deg] of the fitted model on (q, meas), forward: the
    loops closed at the (polynomial-corrected) readings, against the sensor's angles."""
    nb = len(p.blocks[0])
    Q, model = closed(robot, p.corrected_readings(x, q), x[:nb])
    Rp = _orientation(*_platform(model, Q))
    Rm = _orientation(meas["wrist_beta"], meas["wrist_gamma"])
    return np.rad2deg([np.linalg.norm(pin.log3(a.T @ b)) for a, b in zip(Rp, Rm, strict=True)])


def wrist_error(robot, p, x, q, meas) -> float:
    """Mean platform orientation error [deg] (``wrist_errors``)."""
    return float(np.mean(wrist_errors(robot, p, x, q, meas)))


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
    p.identified = [p.names[i] for i in np.flatnonzero(free)]
    return p, x, int(free.sum()), Problem.evaluations - ev, time.perf_counter() - t


# ---------------------------------------------------------------------------- sensitivity
def sensitivity_study(samples=1000, poses=20, scheduler="serial", log=print) -> dict:
    """Fig. 4 on our geometry: the paper's method on the main arm (o4, eq. 37) and in joint
    space on the wrist and its drive chains; the earlier reading on the main arm."""
    from kincal_pin.sensitivity import sensitivity
    robot = kp.load_robot("hybrid5dof")
    sch = None if scheduler == "local" else scheduler
    out, t = {}, time.perf_counter()
    out["main"] = sensitivity(robot, "wrist_base", samples=samples, poses=poses,
                              select=MDH + FOURBAR, scheduler=sch)
    out["main uniform-levels"] = sensitivity(robot, "wrist_base", samples=samples,
                                             method="uniform-levels", select=MDH + FOURBAR,
                                             scheduler=sch)
    out["wrist"] = sensitivity(robot, joint_space=WRIST_JS, samples=samples, poses=poses,
                               select=["wrist*"], scheduler=sch)
    out["seconds"] = time.perf_counter() - t
    # where the theta3 parallelogram works at those poses: its crank angle phi2 = 90 deg +
    # theta3 (robots/hybrid5dof: cranks at 90 deg at theta3 = 0), eq. 7's gain 1 / |sin phi2|
    q = robot.kinematics.sample(poses, np.random.default_rng(0))  # the study's poses (seed 0)
    cl = robot.closed_loop()
    i3 = robot.model.joints[robot.model.getJointId("theta3")].idx_q
    phi2 = 90.0 + np.rad2deg([cl.solve(qi)[i3] for qi in q])
    out["phi2"] = (float(phi2.min()), float(phi2.max()),
                   float(1 / np.abs(np.sin(np.deg2rad(phi2))).min()))
    log(f"[seed002] sensitivity: M = {samples}, N = {poses}, {out['seconds']:.0f} s")
    return out


def sensitivity_figures(sens) -> dict:
    """The figures the sensitivity verdicts use: rankings, the five smallest of the paper's
    24 relative to their subsystem's largest index, and the paper's method against the
    earlier reading on the main arm."""
    m, w, old = sens["main"], sens["wrist"], sens["main uniform-levels"]
    K = {n: float(v) for n, v in zip(m.names, m.index, strict=True)}
    Kw = {n: float(v) for n, v in zip(w.names, w.index, strict=True)}
    rel = {n: K[n] / max(K.values()) for n in K}
    chain = [n for n in PAPER_24 if n.startswith("wrist_a_stage")]
    rus = ["wrist_a.s", "wrist.r", "wrist_a.u"]
    rel.update({n: Kw[n] / max(Kw[c] for c in chain) for n in chain})
    rel.update({n: Kw[n] / max(Kw[c] for c in rus) for n in rus})
    smallest = sorted(PAPER_24, key=lambda n: rel[n])[:5]
    top = [m.names[i] for i in m.order]
    return {"main top": top, "main old top": [old.names[i] for i in old.order],
            "K": K, "K wrist": Kw, "relative": rel, "smallest five": smallest,
            "chain top": max(chain, key=lambda n: Kw[n]),
            "rank l_t": top.index("arm.l_t") + 1, "rank l_s": top.index("arm.l_s") + 1,
            "old rank l_t": [old.names[i] for i in old.order].index("arm.l_t") + 1}


# ---------------------------------------------------------------------------- one truth draw
def run_draw(draw, quick=False, population=30, generations=40, log=print) -> dict:
    """Every figure of one truth draw: main arm (registered frames, and the earlier set-up
    with the frames searched), stress set, wrist."""
    n_train, n_val, n_stress, n_wrist = (40, 40, 6, 30) if quick else (40, 80, 30, 60)
    robot, train, val = data(draw, n_train, n_val)
    truth = truth_of(draw)
    reg = register_base(train.base, 77 + draw)
    kw = dict(params="physical", noise=NOISE, errors=truth, base=train.base,
              marker_placements=train.markers)
    stress = stress_configurations(robot, n_stress, 7 + 1000 * draw, **kw)
    vp = main_problem(robot, train, reg)
    before = point_errors(robot, vp, np.zeros(vp.n), val.measurements)
    out = {"draw": draw, "before": float(before.mean()),
           "before rmse": float(np.sqrt(np.mean(before ** 2))),
           "before points": before,
           "val positions": (val.measurements.markers[0].position - train.base.translation)
           @ train.base.rotation,  # [m] in the base frame
           "registration mm": 1e3 * float(np.linalg.norm(reg.translation - train.base.translation)),
           "truth": truth}
    sp = kp.build_problem(robot, stress, "physical", kp.Sigmas(*NOISE), base=reg,
                          markers=train.markers)
    out["stress before"] = float(np.mean(point_errors(robot, sp, np.zeros(sp.n), stress)))
    main = {}
    for label, (names, solver) in MAIN_MODELS.items():
        for setup, r in (("registered", reg), ("searched", None)):
            if setup == "searched" and label not in ("GA15", "LM15"):
                continue
            err, dt, rank, info = fit(robot, train, val, names, solver, draw, population,
                                      generations, stress=stress, full=True, registered=r)
            key = label if setup == "registered" else f"{label} frames searched"
            main[key] = dict(error=err, seconds=dt, identifiable=rank, **info)
            log(f"[seed002] draw {draw} main arm {key}: {1e3 * err:.3f} mm (RMSE "
                f"{1e3 * info['rmse']:.3f}), {info['evaluations']} evaluations, {dt:.1f} s")
    out["main"] = main
    # stage 2: the wrist, the main arm at its LM15 estimate
    tp = JointSpaceProblem(robot, np.zeros((1, 5)), {"wrist_beta": [0.0], "wrist_gamma": [0.0]},
                           MOTORS, ATTITUDE)
    truth_vec = np.array([truth[n] for n in tp.names])
    qc, mc = wrist_data(robot, truth_vec, n_wrist, 11 + 1000 * draw)
    qv, mv = wrist_data(robot, truth_vec, n_wrist, 12 + 1000 * draw)
    x_main = {k: v for k, v in main["LM15"]["x"].items() if k.startswith(("main.", "arm."))}
    wb = wrist_errors(robot, tp, np.zeros(tp.n), qv, mv)
    wrist = {"before": float(wb.mean()), "before points": wb,
             "floor": wrist_error(robot, tp, truth_vec, qv, mv),
             "angles": np.rad2deg(np.column_stack([mv["wrist_beta"], mv["wrist_gamma"]]))}
    for model in WRIST_MODELS:
        for solver in ("ga", "lm"):
            p, x, nfree, ev, dt = wrist_fit(robot, x_main, qc, mc, model, solver, draw,
                                            population, generations)
            e = wrist_errors(robot, p, x, qv, mv)
            key = f"{model} {solver.upper()}"
            wrist[key] = dict(error=float(e.mean()), points=e, parameters=nfree, evaluations=ev,
                              seconds=dt, x=dict(zip(p.names, x, strict=True)),
                              identified=p.identified)
            log(f"[seed002] draw {draw} wrist {key}: {wrist[key]['error']:.4f} deg, {nfree} "
                f"parameters, {ev} evaluations, {dt:.1f} s")
    out["wrist"] = wrist
    return out


# ---------------------------------------------------------------------------- the study
def run(quick=False, draws=10, seeds=20, population=30, generations=40, scheduler="serial",
        log=print, poses=20):
    """Every figure of the study, in a dict (``poses``: the sensitivity's N)."""
    if quick:
        draws, seeds, population, generations = 2, 2, 8, 3
    M, N = (30, 5) if quick else (1000, poses)
    out = {"settings": dict(quick=quick, draws=draws, seeds=seeds, population=population,
                            generations=generations, samples=M, poses=N,
                            n_train=40, n_val=40 if quick else 80, n_stress=6 if quick else 30,
                            n_wrist=30 if quick else 60)}
    out["sensitivity"] = sensitivity_study(M, N, scheduler, log)
    from kincal_pin.parallel import run_tasks
    sch = None if scheduler == "local" else scheduler
    t = time.perf_counter()
    out["draws"] = run_tasks(partial(run_draw, quick=quick, population=population,
                                     generations=generations, log=log), range(draws),
                             scheduler=sch)
    out["draws_seconds"] = time.perf_counter() - t
    for registered, key, n in ((True, "ga_seeds", seeds),
                               (False, "ga_seeds searched", max(2, seeds // 4))):
        t = time.perf_counter()
        out[key] = run_tasks(partial(ga_run, population=population, generations=generations,
                                     registered=registered), range(n), scheduler=sch,
                             progress=lambda m, key=key: log(f"[seed002] {key}: {m}"))
        out[key + " seconds"] = time.perf_counter() - t
        log(f"[seed002] GA15 over {n} seeds ({key}): {out[key + ' seconds']:.0f} s")
    return out


def figures(r) -> dict:
    """The figures the verdicts read, from a run: {name: value} (means over the truth draws
    [m] / [deg], per-draw arrays, the GA's repeatability, the sensitivity's)."""
    D = r["draws"]
    f = {"draws": len(D)}
    arr = lambda get: np.array([get(d) for d in D], float)  # noqa: E731
    f["before"] = arr(lambda d: d["before"])
    f["stress before"] = arr(lambda d: d["stress before"])
    for k in D[0]["main"]:
        f[k] = arr(lambda d, k=k: d["main"][k]["error"])
        f[k + " rmse"] = arr(lambda d, k=k: d["main"][k]["rmse"])
        f["stress " + k] = arr(lambda d, k=k: d["main"][k]["stress"][0])
        f["stress lost " + k] = arr(lambda d, k=k: d["main"][k]["stress"][1])
    f["wrist before"] = arr(lambda d: d["wrist"]["before"])
    f["wrist floor"] = arr(lambda d: d["wrist"]["floor"])
    for k in D[0]["wrist"]:
        if isinstance(D[0]["wrist"][k], dict):
            f["wrist " + k] = arr(lambda d, k=k: d["wrist"][k]["error"])
    f["ga seeds"] = np.array(r["ga_seeds"])
    f["ga seeds searched"] = np.array(r["ga_seeds searched"])
    f.update({"sens " + k: v for k, v in sensitivity_figures(r["sensitivity"]).items()})
    return f


def verdicts(f) -> list[tuple[str, bool | None, str]]:
    """(claim, holds?, the criterion and the measured figures) per claim of the paper, from
    ``figures``; None: not testable here. Means over the truth draws."""
    pm = lambda v: f"{1e3 * np.mean(v):.3f} +- {1e3 * np.std(v):.3f} mm"  # noqa: E731
    n = f["draws"]
    wins = lambda a, b: int(np.sum(np.asarray(a) < np.asarray(b)))  # noqa: E731
    s, ss = f["ga seeds"], f["ga seeds searched"]
    out = [
        ("GA15 beats LM15 (0.658 against 0.809 mm), frames registered",
         bool(np.mean(f["GA15"]) < np.mean(f["LM15"])),
         f"criterion: mean validation error of GA15 < LM15's, over {n} truth draws. GA15 "
         f"{pm(f['GA15'])}, LM15 {pm(f['LM15'])}; GA15 lower in {wins(f['GA15'], f['LM15'])} of "
         f"{n} draws. Frames searched too (our earlier set-up): GA15 "
         f"{pm(f['GA15 frames searched'])}, "
         f"LM15 {pm(f['LM15 frames searched'])}"),
        ("the four-bar transmission error matters: GA13 0.885 against GA15 0.658 mm (1.34x)",
         bool(np.mean(f["GA13"]) > 1.1 * np.mean(f["GA15"])),
         f"criterion: GA13's mean validation error > 1.1 x GA15's (the paper's pair). GA13 "
         f"{pm(f['GA13'])}, GA15 {pm(f['GA15'])} ({np.mean(f['GA13']) / np.mean(f['GA15']):.2f}x); "
         f"LM13 {pm(f['LM13'])}, LM15 {pm(f['LM15'])} "
         f"({np.mean(f['LM13']) / np.mean(f['LM15']):.2f}x)"),
        ("GA is repeatable: validation RMSE 0.5722 +- 0.0071 mm over 20 seeds",
         bool(s.std() < 0.1 * s.mean()),
         f"criterion: std < 10 % of the mean over the seeds (the paper's: 1.2 %). Frames "
         f"registered: {pm(s)} over {len(s)} seeds ({100 * s.std() / s.mean():.1f} %); frames "
         f"searched too (our earlier set-up): {pm(ss)} over {len(ss)} seeds "
         f"({100 * ss.std() / ss.mean():.1f} %)"),
        ("GA15 still improves the arm near the transmission singularity (4.495 to 2.212 mm, "
         "50.8 %), where errors are larger than on the validation set",
         bool(np.mean(f["stress GA15"]) < 0.7 * np.mean(f["stress before"])
              and np.mean(f["stress before"]) > np.mean(f["before"])),
         f"criterion: GA15's mean stress-set error < 0.7 x before (at least 30 % better) and "
         f"before > the validation set's before. Before {pm(f['stress before'])} (validation "
         f"{pm(f['before'])}), GA15 {pm(f['stress GA15'])} ({np.mean(f['stress lost GA15']):.1f} "
         f"poses per draw beyond the model's reach); LM15 {pm(f['stress LM15'])}, LM13 "
         f"{pm(f['stress LM13'])}, GA13 {pm(f['stress GA13'])}"),
        ("the physics-based transmission model beats the polynomial fits (GA: 0.1767 against "
         "0.2568 and 0.3843 deg)",
         bool(np.mean(f["wrist physics GA"]) < min(np.mean(f["wrist 2nd-poly GA"]),
                                                   np.mean(f["wrist 1st-poly GA"]))),
         f"criterion: physics GA's mean orientation error < both polynomial GA fits'. GA: "
         f"physics {np.mean(f['wrist physics GA']):.4f}, "
         f"2nd-poly {np.mean(f['wrist 2nd-poly GA']):.4f}, "
         f"1st-poly {np.mean(f['wrist 1st-poly GA']):.4f}; LM: physics "
         f"{np.mean(f['wrist physics LM']):.4f}, 2nd-poly {np.mean(f['wrist 2nd-poly LM']):.4f}, "
         f"1st-poly {np.mean(f['wrist 1st-poly LM']):.4f} deg (floor "
         f"{np.mean(f['wrist floor']):.4f} deg: the true model against the sensor)"),
        ("GA beats LM on the wrist (0.1767 against 0.1929 deg)",
         bool(np.mean(f["wrist physics GA"]) < np.mean(f["wrist physics LM"])),
         f"criterion: physics GA's mean orientation error < physics LM's. GA "
         f"{np.mean(f['wrist physics GA']):.4f} +- {np.std(f['wrist physics GA']):.4f} deg, LM "
         f"{np.mean(f['wrist physics LM']):.4f} +- {np.std(f['wrist physics LM']):.4f} deg; GA "
         f"lower in {wins(f['wrist physics GA'], f['wrist physics LM'])} of {n} draws"),
        ("the main arm's transmission errors dominate (l_t 0.2402, l_s 0.1736 above every MDH "
         "parameter)",
         bool(set(f["sens main top"][:2]) == set(FOURBAR)),
         f"criterion: arm.l_t and arm.l_s are the two largest of the main arm's 15 indices "
         f"(the paper's method, o4). Ours: l_t ranks {f['sens rank l_t']}, l_s "
         f"{f['sens rank l_s']}; top three {', '.join(f['sens main top'][:3])}; the earlier "
         f"reading ranks l_t {f['sens old rank l_t']} (top three "
         f"{', '.join(f['sens main old top'][:3])})"),
        ("the reduced set: 19 of the 24, without alpha3, beta3, l_sA2, l_sA1, u",
         bool(set(f["sens smallest five"]) == PAPER_EXCLUDED),
         f"criterion: the five smallest indices (relative to their subsystem's largest: main "
         f"arm, drive chain A, RUS s/r/u) are the paper's five. Ours: "
         f"{', '.join(f['sens smallest five'])} "
         f"({len(set(f['sens smallest five']) & PAPER_EXCLUDED)} "
         "of the paper's five)"),
        ("the third stage's l_tA3 is the wrist chain's most sensitive parameter (0.0167)",
         bool(f["sens chain top"] == "wrist_a_stage3.l_t"),
         f"criterion: the largest joint-space index of chain A's six. Ours: "
         f"{f['sens chain top']} ({f['sens K wrist'][f['sens chain top']]:.5f} rad; l_tA3 "
         f"{f['sens K wrist']['wrist_a_stage3.l_t']:.5f} rad)"),
        ("the prototype's own figures (2.199 mm, 0.8976 deg before calibration)", None,
         "our truth is drawn within Table 2's tolerances, so the starting errors are ours "
         f"({pm(f['before'])}, {np.mean(f['wrist before']):.4f} deg), not the prototype's"),
    ]
    return out


def geometry_or_method(f) -> str:
    """Whether a sensitivity verdict that fails is our geometry's or the method's: the
    paper's method and the earlier reading on the same geometry."""
    new_ok = set(f["sens main top"][:2]) == set(FOURBAR)
    old_ok = set(f["sens main old top"][:2]) == set(FOURBAR)
    if new_ok:
        return "the paper's method on our geometry reproduces the dominance" + (
            "; the earlier reading did not: it was the method" if not old_ok else "")
    return ("neither the paper's method nor the earlier reading ranks l_t and l_s first on our "
            "geometry: it is our geometry (where its transmission angles are), not the method"
            if not old_ok else "the earlier reading does, the paper's method does not")


# ---------------------------------------------------------------------------- the report
def _val(name, v) -> float:
    """A parameter value in the paper's unit: mm for lengths, deg for angles."""
    return np.rad2deg(v) if (".alpha" in name or ".theta" in name or ".beta" in name
                             or name.endswith(".q0")) else 1e3 * v


def _pm(a, scale=1e3, fmt="{:.3f}"):
    a = np.asarray(a, float)
    return f"{fmt.format(scale * a.mean())} ± {fmt.format(scale * a.std())}"


def plot_fig4(sens):
    """Fig. 4 redrawn: (a) the main arm's indices (eq. 37), (b) drive chain A's and (c) the
    RUS wrist's (joint space), ours beside the paper's where its text gives them."""
    from kincal_pin.view.plots import figure
    fig = figure(figsize=(12, 4.2))
    axs = fig.subplots(1, 3, gridspec_kw={"width_ratios": [15, 6, 3]})
    m, w = sens["main"], sens["wrist"]
    Kw = dict(zip(w.names, w.index, strict=True))
    groups = [("(a) main arm: E_pose [mm + deg]", list(m.names),
               dict(zip(m.names, m.index, strict=True))),
              ("(b) drive chain A: ||dq|| [mrad]",
               [f"wrist_a_stage{k}.{p}" for k in (1, 2, 3) for p in ("l_s", "l_t")], Kw),
              ("(c) RUS wrist: ||dq|| [mrad]", ["wrist_a.s", "wrist.r", "wrist_a.u"], Kw)]
    for ax, (title, names, K) in zip(axs, groups, strict=True):
        sc = 1.0 if ax is axs[0] else 1e3
        x = np.arange(len(names))
        ax.bar(x - 0.2, [sc * K[n] for n in names], 0.4, label="ours (simulation)", color="#3b7dd8")
        ax2 = ax.twinx()
        ax2.bar(x + 0.2, [PAPER_SENS.get(n, np.nan) for n in names], 0.4, color="#d8893b",
                label="paper (its text's values, its unit)")
        ax.set_xticks(x, [n.split(".", 1)[1] if n.startswith("main.")
                          else n.replace("wrist_a_stage", "A") for n in names],
                      rotation=60, fontsize=7)
        ax.set_title(title, fontsize=9)
    axs[0].legend(loc="upper left", fontsize=7)
    ax2.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    return fig


def plot_points(title, keys, points, paper_means, positions, before_key, after_key, unit, scale):
    """Figs. 7b-d / 9b-d redrawn from draw 0: (b) box plots, (c) each validation point with
    the mean dashed, (d) the error map before and after calibration; the paper's means
    (its Figs. 7a / 9a) as crosses in (b)."""
    from kincal_pin.view.plots import figure
    fig = figure(figsize=(14, 4.2))
    ax_b, ax_c, ax_d0, ax_d1 = fig.subplots(1, 4, gridspec_kw={"width_ratios": [3, 4, 2, 2]})
    data = [scale * np.asarray(points[k]) for k in keys]
    ax_b.boxplot(data)
    ax_b.set_xticks(range(1, len(keys) + 1), keys, rotation=30, fontsize=7)
    for i, k in enumerate(keys, 1):
        if paper_means.get(k) is not None:
            ax_b.plot(i, scale * paper_means[k], "x", color="#d8893b", ms=9,
                      label="paper's mean"
                      if i == 1 or not ax_b.get_legend_handles_labels()[0] else None)
    ax_b.set_ylabel(unit)
    ax_b.set_title("(b) distribution, ours; x: the paper's mean", fontsize=9)
    ax_b.legend(fontsize=7)
    for k, d in zip(keys, data, strict=True):
        line, = ax_c.plot(np.arange(1, len(d) + 1), d, ".-", lw=0.7, ms=3, label=k)
        ax_c.axhline(d.mean(), ls="--", lw=0.8, color=line.get_color())
    ax_c.set_xlabel("validation point")
    ax_c.set_title("(c) per point, dashed: means", fontsize=9)
    ax_c.legend(fontsize=6, ncol=2)
    vmax = max(data[keys.index(before_key)].max(), 1e-12)
    for ax, k in ((ax_d0, before_key), (ax_d1, after_key)):
        sc = ax.scatter(positions[:, 0], positions[:, 1], c=scale * np.asarray(points[k]),
                        cmap="viridis", vmin=0, vmax=vmax, s=14)
        ax.set_title(f"(d) {k}", fontsize=9)
    fig.colorbar(sc, ax=[ax_d0, ax_d1], label=unit, shrink=0.8)
    fig.suptitle(title, fontsize=10)
    return fig


def report(r) -> tuple[str, dict]:
    """The Markdown text and its figures."""
    st, D = r["settings"], r["draws"]
    f = figures(r)
    d0 = D[0]
    n = len(D)
    marks = {True: HOLDS, False: FAILS, None: UNTESTABLE}
    sens = r["sensitivity"]
    sf = sensitivity_figures(sens)
    # Fig. 4 as a table
    m = sens["main"]
    srows = [[name, f"{K:.4f}", "" if PAPER_SENS.get(name) is None else PAPER_SENS[name],
              m.order.tolist().index(i) + 1]
             for i, (name, K) in enumerate(zip(m.names, m.index, strict=True))]
    srows.sort(key=lambda row: row[3])
    old = sens["main uniform-levels"]
    orow = ", ".join(f"{old.names[i]} {1e3 * old.index[i]:.3f} mm" for i in old.order[:5])
    wnames = [n_ for n_ in PAPER_24 if n_.startswith("wrist")]
    wrows = [[name, f"{1e3 * sf['K wrist'][name]:.4f}", PAPER_SENS.get(name, ""),
              f"{sf['relative'][name]:.3f}"] for name in wnames]
    # Table 3, in the paper's layout: four parameters per row, each cell ours (paper; truth)
    x_ga, x_w = d0["main"]["GA15"]["x"], d0["wrist"]["physics GA"]["x"]
    ident = set(d0["main"]["GA15"]["identified"]) | set(d0["wrist"]["physics GA"]["identified"])

    def cell(name):
        pv = PAPER_TABLE3[name]
        ours = x_w[name] if name.startswith("wrist") else x_ga[name]
        unit = "deg" if _val(name, 1.0) != 1e3 else "mm"
        mark = "" if name in ident else "†"
        return (f"**{_val(name, ours):.3f}**{mark} ({'-' if pv is None else pv}; "
                f"{_val(name, d0['truth'][name]):.3f}) {unit}")
    layout = [["main.a1", "main.alpha1", "main.d1", "main.theta1"],
              ["main.a2", "main.alpha2", "main.d2", "main.theta2"],
              ["main.a3", "main.alpha3", "main.d3", "main.theta3"],
              ["main.beta3", "arm.l_s", "arm.l_t"],
              ["wrist_a_stage1.l_s", "wrist_a_stage1.l_t",
               "wrist_a_stage2.l_s", "wrist_a_stage2.l_t"],
              ["wrist_a_stage3.l_s", "wrist_a_stage3.l_t",
               "wrist_b_stage1.l_s", "wrist_b_stage1.l_t"],
              ["wrist_b_stage2.l_s", "wrist_b_stage2.l_t",
               "wrist_b_stage3.l_s", "wrist_b_stage3.l_t"],
              ["wrist_a.s", "wrist.r", "wrist_a.u"]]
    t3 = []
    for k, row in enumerate(layout):
        cells = []
        for name in row + [None] * (4 - len(row)):
            cells += ["", ""] if name is None else [name, cell(name)]
        t3.append(["serial arm" if k == 0 else "parallel wrist" if k == 4 else ""] + cells)
    # Table 4 (main arm) and 5 (wrist)
    t4 = [["before", _pm(f["before"]), f"{1e3 * PAPER['before']:.3f}", "", "", ""]]
    for k in ("GA15", "LM15", "GA13", "LM13", "GA15 frames searched", "LM15 frames searched"):
        p = PAPER.get(k)
        t4.append([k, _pm(f[k]), "" if p is None else f"{1e3 * p:.3f}", _pm(f[k + " rmse"]),
                   d0["main"][k]["identifiable"], d0["main"][k]["evaluations"]])
    t5 = [["before", _pm(f["wrist before"], 1, "{:.4f}"), f"{PAPER_WRIST['before']:.4f}", "", ""],
          ["floor (true model)", _pm(f["wrist floor"], 1, "{:.4f}"), "", "", ""]]
    for model in WRIST_MODELS:
        for solver in ("GA", "LM"):
            k = f"{model} {solver}"
            p = PAPER_WRIST.get(k)
            t5.append([k, _pm(f["wrist " + k], 1, "{:.4f}"), "" if p is None else f"{p:.4f}",
                       d0["wrist"][k]["parameters"], d0["wrist"][k]["evaluations"]])
    stress = [["before", _pm(f["stress before"]), f"{1e3 * PAPER['stress before']:.3f}", ""]]
    for k in ("GA15", "LM15", "GA13", "LM13"):
        p = PAPER.get("stress " + k)
        stress.append([k, _pm(f["stress " + k]), "" if p is None else f"{1e3 * p:.3f}",
                       f"{np.mean(f['stress lost ' + k]):.1f}"])
    s, ss = f["ga seeds"], f["ga seeds searched"]
    text = "\n\n".join([
        "# Seed 002 reproduced in simulation: hierarchical calibration of the hybrid arm",
        "Generated by `python scripts/reproduce/seed002.py`"
        + (" --quick (a smaller run)" if st["quick"] else "")
        + f". The robot is our model `robots/hybrid5dof` of the paper's prototype (Table 1); {n} "
        "truth draws, each with every Table 2 parameter (36) wrong, uniform within its tolerance; "
        "figures are mean ± std over the draws. Main arm: optical tracker 60 um / 0.01 deg, "
        f"{st['n_train']} training and {st['n_val']} validation poses (the paper: 80 + 80), the "
        "marker on the wrist base o4. **Frames registered first, as the paper's section 5**: the "
        "base by the absolute orientation problem on four markers near the base (tracker noise; "
        f"registration error {np.mean([d['registration mm'] for d in D]):.3f} mm on average), the "
        "marker plate's placement from the design; the GA (pymoo, population "
        f"{st['population']}, {st['generations']} generations, initial population within Table 2, "
        "eq. 38's cost as our weighted squared residuals) and LM then identify the geometric "
        "errors only. Our earlier set-up (frames searched too, ±5 mm / 0.5 deg) is run beside it. "
        f"Wrist: attitude sensor 0.05 deg, {st['n_wrist']} + {st['n_wrist']} poses (the paper: "
        "60 + 60), joint space (eq. 39), the main arm at its LM15 estimate.",
        "Deviations from the paper, stated: 40 training poses, not 80; the GA's budget is ours "
        "(the paper does not state it); our truth is drawn, not the prototype's; in our model "
        "a3, d3, alpha3, beta3 place the wrist's joints at o4, so the o4 marker does not see "
        "them (their Table 3 values are the GA's unconstrained search, their sensitivity on o4 "
        "is 0).",
        "## Sensitivity (section 3, Fig. 4)",
        f"The paper's method (`kincal_pin.sensitivity`, method normal): M = {st['samples']} "
        f"normal draws, sigma = tolerance / 6, over N = {st['poses']} poses; main arm: eq. 37 on "
        "o4 with w_p = 1/mm, w_o = 1/deg (the paper does not give its weights or its index's "
        "unit); wrist: joint-space error of the wrist motors [mrad] with the platform angles "
        f"imposed. {sens['seconds']:.0f} s.",
        table(["main-arm parameter", "ours E_pose [mm + deg]", "paper", "our rank"], srows),
        f"The earlier reading (uniform within ± tolerance, position only) ranks: {orow}.",
        table(["wrist parameter (chain A, RUS)", "ours ‖dq‖ [mrad]", "paper",
               "relative to its subsystem's largest"], wrows),
        f"Transmission errors dominate? {geometry_or_method(f)}. At the study's poses the "
        f"theta3 parallelogram's crank angle phi2 spans {sens['phi2'][0]:.1f} to "
        f"{sens['phi2'][1]:.1f} deg (eq. 7's gain 1 / |sin phi2| at most {sens['phi2'][2]:.2f}); "
        "the main arm's joint zeros and alpha1 act on the full reach (a2 + a3 = 0.93 m) while "
        "l_t and l_s act through a3 (0.43 m) alone. The ratio l_s / l_t of the indices: ours "
        f"{sf['K']['arm.l_s'] / sf['K']['arm.l_t']:.2f}, the paper's {0.1736 / 0.2402:.2f}; "
        "l_t against the largest MDH index: ours "
        f"{sf['K']['arm.l_t'] / max(v for k, v in sf['K'].items() if k.startswith('main.')):.2f}.",
        "## Table 3: the kinematic parameter calibration results (draw 0)",
        "Each cell: **ours** (the paper's value; our truth), GA15 with the frames registered "
        "for the serial arm, the physics GA for the wrist. †: not identifiable from our data "
        "(the main arm's a3, d3, alpha3, beta3 do not move o4 in our model; in the wrist, "
        "stage 3 merges with stage 2 and r with the cranks' s), the GA's unconstrained value "
        "or 0. The paper's '-': not identified (its reduced set).",
        table(["", "parameter", "identified", "parameter", "identified", "parameter",
               "identified", "parameter", "identified"], t3),
        "## Table 4: main arm on the validation poses [mm] (section 6.1, figure 7a)",
        "Our copy of the paper gives these figures in its text and Figs. 7a / 9a, not as "
        "numbered tables; Tables 4 and 5 here collect them in one place.",
        table(["model", "ours: mean error", "paper: mean error", "ours: RMSE",
               "identifiable (draw 0)", "evaluations"], t4),
        f"GA15's repeatability on draw 0, validation RMSE: frames registered {_pm(s)} mm over "
        f"{len(s)} seeds; frames searched {_pm(ss)} mm over {len(ss)} seeds (paper 0.5722 ± "
        f"0.0071 mm over 20). The paper's 0.5722 is an RMSE, its 0.658 a mean error.",
        "## Stress test: near the transmission singularity [mm] (figure 8)",
        table(["", "ours: mean error", "paper", "poses beyond the model's reach (per draw)"],
              stress),
        f"{st['n_stress']} poses per draw with theta3 within 5 deg of ±90 deg, the models "
        "fitted on the ordinary training poses (frames registered).",
        "## Table 5: wrist on the validation poses, mean orientation error [deg] (section 6.3, "
        "figure 9a)",
        table(["model", "ours", "paper", "parameters", "evaluations"], t5),
        "## Figures (draw 0)",
        "![Fig. 4](seed002_fig4.png)\n\n![Fig. 7a](seed002_main.png)\n\n"
        "![Fig. 7b-d](seed002_fig7.png)\n\n![Fig. 9a](seed002_wrist.png)\n\n"
        "![Fig. 9b-d](seed002_fig9.png)",
        "## Verdicts",
        "\n".join(verdict(c, marks[h], why) for c, h, why in verdicts(f)),
    ]) + "\n"
    keys = ["before", "GA15", "LM15", "GA13", "LM13"]
    figs = {"seed002_main.png": bars("seed 002 main arm (Fig. 7a), mean over draws", keys,
                                     [1e3 * np.mean(f[k]) for k in keys],
                                     [1e3 * PAPER[k] if k in PAPER else None for k in keys],
                                     "mean position error [mm]")}
    wk = ["before", "physics GA", "physics LM", "2nd-poly GA", "1st-poly GA", "zero-cal GA"]
    figs["seed002_wrist.png"] = bars("seed 002 wrist (Fig. 9a), mean over draws", wk,
                                     [np.mean(f["wrist " + k]) for k in wk],
                                     [PAPER_WRIST[k] for k in wk], "mean orientation error [deg]")
    figs["seed002_fig4.png"] = plot_fig4(sens)
    pts = {"before": d0["before points"], **{k: d0["main"][k]["points"] for k in keys[1:]}}
    pos = d0["val positions"][:, [0, 2]]
    figs["seed002_fig7.png"] = plot_points(
        "seed 002 Fig. 7b-d, main arm, draw 0 (d: validation points, x and z of the base "
        "frame [m])",
        keys, pts, PAPER, pos, "before", "GA15", "position error [mm]", 1e3)
    wpts = {"before": d0["wrist"]["before points"], **{k: d0["wrist"][k]["points"] for k in wk[1:]}}
    figs["seed002_fig9.png"] = plot_points(
        "seed 002 Fig. 9b-d, wrist, draw 0 (d: validation poses, beta and gamma [deg])",
        wk, wpts, PAPER_WRIST, d0["wrist"]["angles"], "before", "physics GA",
        "orientation error [deg]", 1.0)
    return text, figs


def main(argv=None) -> int:
    ap = parser(__doc__, 20, "2 truth draws, fewer poses, tiny GA, M = 30 / N = 5", swarm=(30, 40))
    ap.add_argument("--draws", type=int, default=10, help="truth draws (default 10)")
    ap.add_argument("--poses", type=int, default=20, help="the sensitivity's N (default 20)")
    a = ap.parse_args(argv)
    r = run(a.quick, a.draws, a.seeds, a.population, a.generations, a.scheduler,
            log=lambda s: print(s, file=sys.stderr), poses=a.poses)
    text, figs = report(r)
    publish(a.out, "seed002", text, figs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
