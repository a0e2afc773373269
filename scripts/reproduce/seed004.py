#!/usr/bin/env python3
"""Seed 004 reproduced in simulation: the 3-3-PUS docking simulator, its 60 geometric
parameters identified by the paper's parameter separation and, beside it, in one shot.

Separation (section 3): Group 1, the six rail directions k_i, from line fits of a target on
each slider moved along its rail (a 3-D tracker point per position); Group 2, m'_i, g_i and
L_i (7 per chain, 42), chain by chain by iterative linearized least squares on the
inverse-kinematics error model (eqs. 20-26; ours: Gauss-Newton/LM on the actuator-space
residual of the closed-form IK, k_i fixed at Group 1's values), from 49 measured platform
poses. One shot: the 60 together from the same 49 poses. The frames are known (the paper
converts every measurement into O). The truth: the declared parameters of
robots/docking_pus drawn uniform within Table I (m' +-3 mm, g +-6 mm, k +-0.005, L +-3 mm; the
rails' zeros exact, as the paper's model has none); the laser tracker 10 um / 0.008 deg,
the linear encoders 5 um (section 4). "Large": 3x the errors and 5x the noise, where the
paper says separation converges better. Figures: per axis mean +- 3 std of the pose errors
on 100 held-out poses (Table III's indices), and Table IV's 13 commanded poses reached by
the true robot under the calibrated controller's IK (each measured 5 times).

    python scripts/reproduce/seed004.py [--quick] [--out docs/reproductions] [--seeds 5] [--scheduler serial|local|tcp://host:8786]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

import kincal_pin as kp
from kincal_pin.loops.pus import PUSGeometry
from kincal_pin.separation import Rails, separate
from kincal_pin.solvers.lm import solve

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import FAILS, HOLDS, UNTESTABLE, bars, parser, publish, table, verdict  # noqa: E402

DEG = np.pi / 180
TRACKER = (10e-6, 0.008 * DEG)
ENCODER = 5e-6
#: Table IV: commanded poses [px, py, pz] mm, [alpha, beta, gamma] deg
TABLE_IV = [[10, 0, 130, 13, -14, 14], [10, 130, 0, -13, 14, -14], [10, -91, -91, 13, -14, 14],
            [-80, 0, 230, 6, -5, 5], [-80, 230, 0, -6, 5, -5], [-80, -162, -162, 6, -5, 5],
            [-80, 0, 130, 13, -14, 14], [-80, 130, 0, -13, 14, -14], [-80, -91, -91, 13, -14, 14],
            [-80, 0, 0, 30, 0, 0], [-160, 0, 90, 13, -6, 6], [-160, 90, 0, -13, 6, -6],
            [-160, 64, 64, 13, -6, 6]]


def simulate(robot, seed, scale=1.0, noise_scale=1.0):
    """Truth (declared parameters within scale x Table I, rail zeros exact), 49 training and
    100 held-out poses of the workspace with tracker and encoder noise."""
    rng = np.random.default_rng(seed)
    draw = kp.simulate(robot, 2, {1: "platform"}, params="physical", draw="uniform", seed=seed).truth
    truth = {k: (0.0 if k.endswith(".q0") else scale * v) for k, v in draw.items()}
    noise = (TRACKER[0] * noise_scale, TRACKER[1] * noise_scale)
    kw = dict(params="physical", noise=noise, errors=truth, base=pin.SE3.Identity(),
              marker_placements={1: pin.SE3.Identity()})
    train = kp.simulate(robot, 49, {1: "platform"}, seed=seed + 1000, **kw)
    held = kp.simulate(robot, 100, {1: "platform"}, seed=seed + 2000, **kw)
    for s in (train, held):  # the encoders' noise on the readings
        m = s.measurements
        s.measurements = kp.Measurements(m.joint_names, m.q + rng.normal(0, ENCODER * noise_scale, m.q.shape),
                                         m.markers, source="simulation")
    return truth, train, held, rng, noise


def problem(robot, meas, noise, residual):
    return kp.build_problem(robot, meas, "physical", kp.Sigmas(*noise), base=pin.SE3.Identity(),
                            markers={1: pin.SE3.Identity()}, known={"base", "marker1"},
                            residual=residual)


def rail_points(robot, truth_x, prob, rng, noise):
    """A tracker target on each slider of the true robot at 11 positions (+-0.3 m) [m]."""
    model, _ = prob.model_at(truth_x)
    data = model.createData()
    out = {}
    for i in range(1, 7):
        fid = model.getFrameId(f"slider_{i}_link", pin.FrameType.BODY)
        j = model.getJointId(f"slider_{i}")
        pts = []
        for s in np.linspace(-0.3, 0.3, 11):
            q = pin.neutral(model)
            q[model.joints[j].idx_q] = s
            pin.framesForwardKinematics(model, data, q)
            pts.append(data.oMf[fid].translation + rng.normal(0, noise[0], 3))
        out[f"slider_{i}"] = np.array(pts)
    return Rails(out, source="simulation")


def separated(robot, train, truth_x, rng, noise):
    """The package's separation (``kincal_pin.separation.separate``, ``kincal separate``):
    Group 1 by line fits, Group 2 chain by chain, unweighted; the rails' zeros held."""
    prob = problem(robot, train.measurements, noise, "ik")
    sep = separate(robot, train.measurements, rail_points(robot, truth_x, prob, rng, noise),
                   weighting="unweighted", sigmas=noise, exclude="*.q0")
    return (sep.result.fit.x, sep.seconds["group1"] + sep.seconds["group2"],
            [c.nfev for c in sep.chains])


def one_shot(robot, train, noise, residual="ik"):
    prob = problem(robot, train.measurements, noise, residual)
    free = np.array([not n.endswith(".q0") for n in prob.names[:prob.n_geometric]]
                    + [False] * (prob.n - prob.n_geometric))
    t = time.perf_counter()
    sol = solve(prob, np.zeros(prob.n), free)
    return sol.x, time.perf_counter() - t, sol.nfev, sol.converged


def pose_errors(robot, meas, x, noise):
    """(N, 6): position [m] and orientation (rotation vector, rad) errors, predicted - measured."""
    dp, do = problem(robot, meas, noise, "pose").errors(x)[1]
    return np.hstack([dp, do])


def table_iv(robot, prob, truth_x, x, noise, rng):
    """Per commanded pose: the mean pose error of the reached pose (5 measurements); ``prob``
    an "ik" problem of the robot (its models at ``truth_x`` and ``x``, its legs)."""
    from kincal_pin.loops.closure import ClosedLoop
    legs = prob._ik["legs"]
    true_model, _ = prob.model_at(truth_x)
    cl = ClosedLoop(true_model, robot.loops, robot.reference_configuration())
    cl.q_reference = cl.solve(cl.q[cl.actuated_q])
    fid = true_model.getFrameId("platform", pin.FrameType.BODY)
    data = cl.model.createData()
    ctrl_model, dv = prob.model_at(x)
    geo = PUSGeometry.from_model(ctrl_model, legs)
    order = [robot.loops.actuated.index(n) for n in geo.legs]
    out = []
    for row in TABLE_IV:
        p = np.array(row[:3]) * 1e-3
        R = pin.rpy.rpyToMatrix(*(np.array(row[3:]) * DEG))
        strokes = np.empty(6)
        strokes[order] = geo.inverse(p, R[None])[0]
        reading = strokes - dv[cl.actuated_v]  # the controller commands readings
        cl.q = cl.q_reference.copy()
        q = cl.solve(reading + 0.0)
        pin.framesForwardKinematics(cl.model, data, q)
        M = data.oMf[fid]
        errs = []
        for _ in range(5):
            pm = M.translation + rng.normal(0, noise[0], 3)
            Rm = M.rotation @ pin.exp3(rng.normal(0, noise[1], 3))
            errs.append(np.concatenate([pm - p, pin.rpy.matrixToRpy(Rm) - np.array(row[3:]) * DEG]))
        out.append(np.mean(errs, axis=0))
    return np.array(out)


def index(e):
    """Table III's accuracy index per axis: |mean| + 3 std."""
    return np.abs(e.mean(0)) + 3 * e.std(0)


def run(seed, scale=1.0, noise_scale=1.0):
    robot = kp.load_robot("docking_pus")
    truth, train, held, rng, noise = simulate(robot, seed, scale, noise_scale)
    prob = problem(robot, train.measurements, noise, "ik")
    truth_x = np.zeros(prob.n)
    for k, v in truth.items():
        truth_x[prob.names.index(k)] = v
    xs, ts, its = separated(robot, train, truth_x, rng, noise)
    xo, to, no, ok = one_shot(robot, train, noise)
    res = {"before": index(pose_errors(robot, held.measurements, np.zeros(prob.n), noise)),
           "separated": index(pose_errors(robot, held.measurements, xs, noise)),
           "one-shot": index(pose_errors(robot, held.measurements, xo, noise)),
           "floor": index(pose_errors(robot, held.measurements, truth_x, noise)),
           "time": {"separated": ts, "one-shot": to}, "evals": {"separated": int(max(its)), "one-shot": no},
           "param_error": {"separated": np.abs(xs - truth_x)[:prob.n_geometric].max(),
                           "one-shot": np.abs(xo - truth_x)[:prob.n_geometric].max()}}
    try:
        res["table_iv"] = {"before": table_iv(robot, prob, truth_x, np.zeros(prob.n), noise, rng),
                           "separated": table_iv(robot, prob, truth_x, xs, noise, rng)}
    except kp.KincalError as exc:
        res["table_iv_error"] = str(exc)
    return res


def verdict_ratio(runs):
    """(separated / one-shot) medians: mean position index, largest parameter error."""
    pos = np.median([r["separated"][:3].mean() / r["one-shot"][:3].mean() for r in runs])
    par = np.median([r["param_error"]["separated"] / r["param_error"]["one-shot"] for r in runs])
    return float(pos), float(par)


def fmt(v):
    return " ".join(f"{1e3 * a:.4f}" for a in v[:3]) + " mm | " + " ".join(f"{np.rad2deg(a):.4f}" for a in v[3:]) + " deg"


def section(runs, label) -> str:
    """Table III's indices for one setting, ours (no paper values: Table III is an image)."""
    med = lambda k: np.median([r[k] for r in runs], axis=0)
    b = med("before")
    rows = []
    for k in ("before", "separated", "one-shot", "floor"):
        v = med(k)
        imp = "" if k in ("before", "floor") else " / ".join(f"{100 * (1 - a / c):.1f}" for a, c in zip(v, b))
        t = ev = perr = ""
        if k in ("separated", "one-shot"):
            t = f"{np.median([r['time'][k] for r in runs]):.3f}"
            ev = f"{int(np.median([r['evals'][k] for r in runs]))}"
            perr = f"{1e3 * np.median([r['param_error'][k] for r in runs]):.3f}"
        rows.append([k, " / ".join(f"{1e3 * a:.4f}" for a in v[:3]),
                     " / ".join(f"{np.rad2deg(a):.4f}" for a in v[3:]), imp, perr, ev, t])
    return (f"### {label}\n\nAccuracy index |mean| + 3 std per axis on 100 held-out poses, "
            f"median of {len(runs)} seeds.\n\n"
            + table(["", "x / y / z [mm]", "rx / ry / rz [deg]", "improvement % (per axis)",
                     "largest parameter error [mm or mrad]",
                     "evaluations (separated: per chain, largest)",
                     "time [s]"], rows))


def main(argv=None) -> int:
    ap = parser(__doc__, 5, "one seed per setting")
    a = ap.parse_args(argv)
    if a.quick:
        a.seeds = 1
    from functools import partial

    from kincal_pin.parallel import run_tasks
    parts, ratios, allruns = [], {}, {}
    for label, sc, ns in (("Table I errors, paper's noise", 1.0, 1.0), ("3x errors, 5x noise", 3.0, 5.0)):
        runs = run_tasks(partial(run, scale=sc, noise_scale=ns), range(a.seeds),
                         scheduler=None if a.scheduler == "local" else a.scheduler)
        ratios[label], allruns[label] = verdict_ratio(runs), runs
        print(f"[seed004] {label} done", file=sys.stderr)
        parts.append(section(runs, label))
    runs = allruns["Table I errors, paper's noise"]
    tiv = [r["table_iv"] for r in runs if "table_iv" in r]
    worst = np.max([np.abs(t["separated"]).max(0) for t in tiv], axis=0) if tiv else None
    before = np.max([np.abs(t["before"]).max(0) for t in tiv], axis=0) if tiv else None
    med = lambda k: np.median([r[k] for r in runs], axis=0)
    imp = 1 - med("separated")[:3].mean() / med("before")[:3].mean()
    pos, par = ratios["3x errors, 5x noise"]
    V = [verdict("separation converges better than the identification of all 60 parameters at "
                 "once, under large errors and noise", HOLDS if pos < 1 and par < 1 else FAILS,
                 "separated / one-shot: held-out position index "
                 + ", ".join(f"{ratios[k][0]:.2f}" for k in ratios) + " (Table I errors; 3x errors "
                 "and 5x noise), largest parameter error " + ", ".join(f"{ratios[k][1]:.2f}" for k in ratios)
                 + ". With the frames known, one-shot Gauss-Newton on the 60 parameters converges "
                 "from nominal as well; the line fits' error in k propagates into Group 2"),
         verdict("calibration improves positioning accuracy by up to 90 %", HOLDS if imp > 0.85 else FAILS,
                 f"separated: {100 * imp:.1f} % on the mean position index, "
                 f"{100 * (1 - med('separated')[3:].mean() / med('before')[3:].mean()):.1f} % in orientation"),
         verdict("Table IV: the 13 docking poses within 0.25 mm and 0.02 deg", UNTESTABLE if worst is None
                 else HOLDS if worst[:3].max() < 0.25e-3 and worst[3:].max() < np.deg2rad(0.02) else FAILS,
                 "no Table IV run" if worst is None else
                 f"largest |error| over seeds, before {fmt(before)}; after {fmt(worst)}"),
         verdict("the iteration converges within five steps, in under 1 s", HOLDS
                 if max(r["evals"]["separated"] for r in runs) <= 6 else FAILS,
                 f"separated: at most {max(r['evals']['separated'] for r in runs)} evaluations "
                 f"(Gauss-Newton/LM steps + 1) per chain over the seeds, median "
                 f"{np.median([r['time']['separated'] for r in runs]):.3f} s in all")]
    text = "\n\n".join([
        "# Seed 004 reproduced in simulation: the 3-3-PUS docking simulator, parameter separation",
        "Generated by `python scripts/reproduce/seed004.py`" + (" --quick" if a.quick else "")
        + ". The truth: robots/docking_pus's 60 declared parameters uniform within Table I; laser "
        "tracker 10 um / 0.008 deg, linear encoders 5 um (section 4); 49 training poses in the "
        "workspace; the frames known. Separation: Group 1 (the rail directions k) by line fits, "
        "Group 2 (m', g, L per chain) by per-chain iterative linearized least squares on the IK "
        "residual. One shot: the 60 at once from the same poses. Table III of the paper is an "
        "image without its numbers in our copy; its text gives 'up to 90 %' and errors within "
        "+-0.3 mm / +-0.035 deg after calibration.",
        "## Table III: accuracy indices", *parts,
        "## Table IV: the 13 commanded docking poses, reached by the true robot under the calibrated IK",
        ("largest |error| over seeds: before " + fmt(before) + "; after " + fmt(worst)
         + " (paper: < 0.25 mm, < 0.02 deg)") if worst is not None else "not run",
        "![seed 004](seed004.png)", "## Verdicts", "\n".join(V)]) + "\n"
    keys = ["before", "separated", "one-shot", "floor"]
    fig = bars("seed 004: mean position index, Table I errors", keys,
               [1e3 * med(k)[:3].mean() for k in keys], [None] * 4, "mm")
    publish(a.out, "seed004", text, {"seed004.png": fig})
    return 0


if __name__ == "__main__":
    sys.exit(main())
