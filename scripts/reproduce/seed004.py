#!/usr/bin/env python3
"""Seed 004 reproduced in simulation: the 3-3-PUS docking simulator, its 60 geometric
parameters identified by the paper's parameter separation and, beside it, in one shot.

Separation (section 3): Group 1, the six rail directions k_i, from line fits of a target on
each slider moved along its rail (a 3-D tracker point per position); Group 2, m'_i, g_i and
L_i (7 per chain, 42), chain by chain by the paper's iteration (eqs. 20-26: Gauss-Newton on
f = |p + R m' - g - q k|^2 - L^2, unweighted, from nominal, k fixed at Group 1's values),
from 49 measured platform poses; its steps |Delta Theta_i| are Fig. 8, its time the "under
1 s" claim. Beside it, to compare separation with one-shot identification like with like:
Group 2 by LM on kincal's actuator residual and the one-shot fit (k too) on the same residual,
both unweighted and both weighted per leg (each leg's rows by its own propagated noise), and
the one-shot GLS fit (the full per-pose covariance) the previous report compared with. The
frames are known (the paper converts every measurement into O). The truth of each draw: the
declared parameters of robots/docking_pus uniform within Table I (m' +-3 mm, g +-6 mm, k
+-0.005, L +-3 mm; the rails' zeros exact, as the paper's model has none); the laser tracker
10 um / 0.008 deg, the linear encoders 5 um (section 4). "Large": 3x the errors and 5x the
noise, where the paper says separation converges better. Figures: Table III's index (mean
+- 3 std per axis of the pose errors on 100 held-out poses) and its "improved by" (the cut
of the 3-sigma index), beside the paper's numbers; Table IV's 13 commanded poses reached by
the true robot under the calibrated controller's IK (issue 22's).

    python scripts/reproduce/seed004.py [--quick] [--out docs/reproductions] [--seeds 10]
        [--scheduler serial|local|tcp://host:8786]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.optimize import least_squares

import kincal_pin as kp
from kincal_pin.loops.pus import PUSGeometry
from kincal_pin.solvers.lm import solve

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import FAILS, HOLDS, UNTESTABLE, judged, parser, publish, table, verdict  # noqa: E402

DEG = np.pi / 180
TRACKER = (10e-6, 0.008 * DEG)
ENCODER = 5e-6
#: Table IV: commanded poses [px, py, pz] mm, [alpha, beta, gamma] deg
TABLE_IV = [[10, 0, 130, 13, -14, 14], [10, 130, 0, -13, 14, -14], [10, -91, -91, 13, -14, 14],
            [-80, 0, 230, 6, -5, 5], [-80, 230, 0, -6, 5, -5], [-80, -162, -162, 6, -5, 5],
            [-80, 0, 130, 13, -14, 14], [-80, 130, 0, -13, 14, -14], [-80, -91, -91, 13, -14, 14],
            [-80, 0, 0, 30, 0, 0], [-160, 0, 90, 13, -6, 6], [-160, 90, 0, -13, 6, -6],
            [-160, 64, 64, 13, -6, 6]]
GROUP2 = ("m_x", "m_y", "m_z", "g_x", "g_y", "g_z", "L")


def simulate(robot, seed, scale=1.0, noise_scale=1.0):
    """Truth (declared parameters within scale x Table I, rail zeros exact), 49 training and
    100 held-out poses of the workspace with tracker and encoder noise."""
    rng = np.random.default_rng(seed)
    draw = kp.simulate(robot, 2, {1: "platform"}, params="physical", draw="uniform",
                       seed=seed).truth
    truth = {k: (0.0 if k.endswith(".q0") else scale * v) for k, v in draw.items()}
    noise = (TRACKER[0] * noise_scale, TRACKER[1] * noise_scale)
    kw = dict(params="physical", noise=noise, errors=truth, base=pin.SE3.Identity(),
              marker_placements={1: pin.SE3.Identity()})
    train = kp.simulate(robot, 49, {1: "platform"}, seed=seed + 1000, **kw)
    held = kp.simulate(robot, 100, {1: "platform"}, seed=seed + 2000, **kw)
    for s in (train, held):  # the encoders' noise on the readings
        m = s.measurements
        s.measurements = kp.Measurements(m.joint_names,
                                         m.q + rng.normal(0, ENCODER * noise_scale, m.q.shape),
                                         m.markers, source="simulation")
    return truth, train, held, rng, noise


def problem(robot, meas, noise, residual):
    return kp.build_problem(robot, meas, "physical", kp.Sigmas(*noise), base=pin.SE3.Identity(),
                            markers={1: pin.SE3.Identity()}, known={"base", "marker1"},
                            residual=residual)


def group1_line_fits(robot, truth_x, prob, rng, noise):
    """k_a, k_b of each rail from a tracker target on its slider at 11 positions (+-0.3 m)."""
    model, _ = prob.model_at(truth_x)
    data = model.createData()
    nominal = robot.model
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
        pts = np.array(pts)
        d = np.linalg.svd(pts - pts.mean(0))[2][0]
        R0 = nominal.jointPlacements[j].rotation
        d = d if (R0[:, 0] @ d) > 0 else -d
        # solved here, in this iteration: R0 and d bound as this rail's
        fitres = least_squares(
            lambda a, R0=R0, d=d: R0 @ pin.exp3(np.array([0.0, a[0], a[1]]))[:, 0] - d,
            [0.0, 0.0])
        out[f"leg_{i}.k_a"], out[f"leg_{i}.k_b"] = fitres.x
    return out


def leg_weights(prob) -> np.ndarray:
    """(N, 6, 6) diagonal weights of the actuator residuals: each leg's row divided by its
    own noise (the pose noise propagated through the IK, the diagonal of the covariance
    ``problem._ik_weights`` whitens by), so that a leg's rows still see no other leg."""
    W = prob._ik_weights()
    C = np.linalg.inv(np.transpose(W, (0, 2, 1)) @ W)
    return np.einsum("ni,ij->nij", 1 / np.sqrt(np.einsum("nii->ni", C)), np.eye(C.shape[1]))


def weighted(prob, weighting: str):
    """``prob`` with its actuator residuals unweighted ("none"), divided per leg by their
    noise ("leg") or whitened by the full per-pose covariance ("gls", kincal's default)."""
    if weighting == "none":
        prob.ik_whiten = False
    elif weighting == "leg":
        prob._ik_w = (leg_weights(prob),)
    return prob


def separated(robot, train, k, noise, weighting="none"):
    """Group 2 chain by chain by LM on the actuator residual with ``weighting``, the rails
    ``k`` ({name: value}) fixed (Group 1): the parameters, the time of Group 2 [s], the
    evaluations per chain."""
    prob = weighted(problem(robot, train.measurements, noise, "ik"), weighting)
    names = prob.names
    x = np.zeros(prob.n)
    for n, v in k.items():
        x[names.index(n)] = v
    t = time.perf_counter()

    def chain(i):  # 7 unknowns; its rows (one leg's actuator) see no other chain's
        free = np.zeros(prob.n, bool)
        cols = [names.index(f"leg_{i}.{p}") for p in GROUP2]
        free[cols] = True
        sol = solve(prob, x, free)
        return cols, sol.x[cols], sol.nfev

    # the six chains are independent problems, solved from the same Group 1 estimate
    out = list(map(chain, range(1, 7)))
    x = x.copy()
    for cols, v, _ in out:
        x[cols] = v
    return x, time.perf_counter() - t, [nfev for _, _, nfev in out]


def theta_of(prob, x, i):
    """Chain i's Theta = (m' [platform frame], g [base frame], L) [m] and its k at ``x``
    (the geometry kincal's model gives: ``PUSGeometry``)."""
    geo = PUSGeometry.from_model(prob.model_at(x)[0], prob._ik["legs"])
    li = geo.legs.index(f"slider_{i}")
    return np.concatenate([geo.m[li], geo.g[li], [geo.L[li]]]), geo.k[li], li


def paper_group2(robot, train, x1, noise, tol=1e-9, max_steps=20):
    """Group 2 as the paper solves it (eqs. 20-26): per chain, from the nominal values (k
    fixed at Group 1's), Theta += (Phi^T Phi)^-1 Phi^T f/2 with f = |chi|^2 - L^2 and the
    rows eta = [-R^T chi, chi, L], until |Delta Theta| < ``tol`` [m]. Returns the kincal
    parameters it implies, the time of the six solves [s] and per chain |Delta Theta| per
    step. Theta -> kincal's parameters: Theta is affine in them (translations of the loop
    frames and of the rail's placement), so a few Newton steps on the central-difference
    map reach it to round-off (not timed: the paper's solve ends at Theta)."""
    prob = problem(robot, train.measurements, noise, "ik")
    names = prob.names
    R, p, _ = prob._ik_platform_poses(x1)
    model, dv = prob.model_at(x1)
    act_q, act_v = prob._ik["actuated_q"], prob._ik["actuated_v"]
    geo = PUSGeometry.from_model(model, prob._ik["legs"])
    order = [robot.loops.actuated.index(n) for n in geo.legs]
    read = (prob.qs[:, act_q] + dv[act_v])[:, order]
    starts = {i: theta_of(prob, x1, i) for i in range(1, 7)}
    steps, solved = {}, {}
    t = time.perf_counter()
    for i in range(1, 7):
        th, k, li = starts[i]
        th, q, norms = th.copy(), read[:, li], []
        for _ in range(max_steps):
            m, g, L = th[:3], th[3:6], th[6]
            chi0 = p + np.einsum("nij,j->ni", R, m) - g
            sgn = np.sign(np.mean(chi0 @ k))  # the rail's sense in the IK's |GM . k|
            chi = chi0 - (sgn * q)[:, None] * k
            f = np.sum(chi ** 2, axis=1) - L ** 2
            Phi = np.hstack([-np.einsum("nij,ni->nj", R, chi), chi, np.full((len(q), 1), L)])
            d = np.linalg.solve(Phi.T @ Phi, Phi.T @ (f / 2))   # eq. 26
            th = th + d
            norms.append(float(np.linalg.norm(d)))
            if norms[-1] < tol:
                break
        steps[i], solved[i] = norms, th
    dt = time.perf_counter() - t
    x = x1.copy()
    for i in range(1, 7):
        cols = [names.index(f"leg_{i}.{c}") for c in GROUP2]
        for _ in range(4):
            base = theta_of(prob, x, i)[0]
            A = np.empty((7, 7))
            for j, c in enumerate(cols):
                xp, xm = x.copy(), x.copy()
                xp[c] += 1e-6
                xm[c] -= 1e-6
                A[:, j] = (theta_of(prob, xp, i)[0] - theta_of(prob, xm, i)[0]) / 2e-6
            x[cols] += np.linalg.solve(A, solved[i] - base)
        miss = np.abs(theta_of(prob, x, i)[0] - solved[i]).max()
        if miss > 1e-9:
            raise RuntimeError(f"chain {i}: Theta -> parameters missed by {miss:.2g} m")
    return x, dt, steps


def one_shot(robot, train, noise, weighting="gls"):
    prob = weighted(problem(robot, train.measurements, noise, "ik"), weighting)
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
    """Table III's accuracy index per axis (N, 6) -> (2, 6): the mean error and three
    standard deviations ("mean error with three times of standard deviation")."""
    return np.stack([e.mean(0), 3 * e.std(0)])


#: the identifications compared: (label, how), "how" a key of ``run``'s fits
FITS = {"paper": "separated, eqs. 20-26 (the paper's; unweighted)",
        "sep_none": "separated, LM on the actuator residual, unweighted",
        "one_none": "one-shot, LM on the actuator residual, unweighted",
        "sep_leg": "separated, weighted per leg",
        "one_leg": "one-shot, weighted per leg",
        "one_gls": "one-shot, GLS (full per-pose covariance; the previous report's)",
        "sep_ktrue": "separated, k at the truth, unweighted"}


def run(seed, scale=1.0, noise_scale=1.0):
    robot = kp.load_robot("docking_pus")
    truth, train, held, rng, noise = simulate(robot, seed, scale, noise_scale)
    prob = problem(robot, train.measurements, noise, "ik")
    truth_x = np.zeros(prob.n)
    for k, v in truth.items():
        truth_x[prob.names.index(k)] = v
    xs = {}
    t = time.perf_counter()
    k = group1_line_fits(robot, truth_x, prob, rng, noise)
    t1 = time.perf_counter() - t
    x1 = np.zeros(prob.n)
    for n, v in k.items():
        x1[prob.names.index(n)] = v
    xs["paper"], t2, steps = paper_group2(robot, train, x1, noise)
    times, evals = {"paper": t1 + t2}, {"paper": max(len(v) for v in steps.values())}
    k_true = {n: truth_x[prob.names.index(n)] for n in k}
    for key, kk, w in (("sep_none", k, "none"), ("sep_leg", k, "leg"),
                       ("sep_ktrue", k_true, "none")):
        xs[key], times[key], ev = separated(robot, train, kk, noise, w)
        evals[key] = max(ev)
    for w in ("none", "leg", "gls"):
        xs[f"one_{w}"], times[f"one_{w}"], evals[f"one_{w}"], _ = one_shot(robot, train, noise, w)

    def pe(x):
        return index(pose_errors(robot, held.measurements, x, noise))

    res = {"before": pe(np.zeros(prob.n)), "floor": pe(truth_x), "time": times, "evals": evals,
           "steps": steps, "group1_time": t1, "group2_time": t2,
           "maxabs": {k: np.abs(pose_errors(robot, held.measurements, x, noise)).max(0)
                      for k, x in (("before", np.zeros(prob.n)), ("paper", xs["paper"]))}}
    ng = prob.n_geometric
    for key, x in xs.items():
        res[key] = pe(x)
        res.setdefault("param_error", {})[key] = np.abs(x - truth_x)[:ng].max()
    try:
        res["table_iv"] = {"before": table_iv(robot, prob, truth_x, np.zeros(prob.n), noise, rng),
                           "separated": table_iv(robot, prob, truth_x, xs["paper"], noise, rng)}
    except kp.KincalError as exc:
        res["table_iv_error"] = str(exc)
    return res


def ratios(runs, a, b):
    """Per draw, ``a`` / ``b``: the held-out 3-sigma position index (mean over x, y, z) and
    the largest parameter error."""
    pos = np.array([r[a][1, :3].mean() / r[b][1, :3].mean() for r in runs])
    par = np.array([r["param_error"][a] / r["param_error"][b] for r in runs])
    return pos, par


def ci(v) -> str:
    """mean and its 95 % interval over the draws (t quantile; one draw: the mean alone)."""
    from scipy.stats import t
    v = np.asarray(v, float)
    if len(v) < 2:
        return f"{v.mean():.3f}"
    h = t.ppf(0.975, len(v) - 1) * v.std(ddof=1) / np.sqrt(len(v))
    return f"{v.mean():.3f} [{v.mean() - h:.3f}, {v.mean() + h:.3f}]"


def fmt(v):
    return (" ".join(f"{1e3 * a:.4f}" for a in v[:3]) + " mm | "
            + " ".join(f"{np.rad2deg(a):.4f}" for a in v[3:]) + " deg")


#: Table III of the paper: per axis (mean, 3 sigma) before and after [mm, deg], improved by [%]
PAPER_III = {"before": [(-0.5492, 2.5218), (-0.2489, 3.5589), (-0.2347, 6.2213),
                        (-0.0108, 0.5010), (-0.0038, 0.2942), (0.0295, 0.3071)],
             "after": [(0.0336, 0.0859), (-0.0173, 0.3809), (0.0258, 0.3868),
                       (0.0081, 0.0229), (-0.0046, 0.0211), (0.0054, 0.0298)],
             "improved": [96.60, 89.30, 93.78, 95.43, 92.82, 90.30]}
AXES = ["Δp_x", "Δp_y", "Δp_z", "Δα", "Δβ", "Δγ"]
SETTINGS = (("Table I errors, paper's noise", 1.0, 1.0), ("3x errors, 5x noise", 3.0, 5.0))
#: like-with-like pairs of the separation verdict, and the reference ones
PAIRS = {"unweighted": ("sep_none", "one_none"), "weighted per leg": ("sep_leg", "one_leg")}
REFERENCE = {"the paper's eqs. 20-26 / one-shot unweighted": ("paper", "one_none"),
             "separated unweighted / one-shot GLS (the previous report's pair)":
                 ("sep_none", "one_gls"),
             "separated, k at the truth / k from the line fits (both unweighted)":
                 ("sep_ktrue", "sep_none")}


def unit(i, v):
    """An axis value in the table's unit: mm for positions, deg for orientations."""
    return 1e3 * v if i < 3 else np.rad2deg(v)


def summary(allruns: dict) -> dict:
    """The figures the verdicts read, from the runs of each setting."""
    f = {"n": {k: len(v) for k, v in allruns.items()}, "ratio": {}, "settings": list(allruns)}
    for label, runs in allruns.items():
        f["ratio"][label] = {name: ratios(runs, a, b)[0]
                             for name, (a, b) in {**PAIRS, **REFERENCE}.items()}
    runs = allruns[SETTINGS[0][0]]
    f["improved"] = np.array([[100 * (1 - r["paper"][1, i] / r["before"][1, i])
                               for i in range(6)] for r in runs])
    f["improved_floor"] = np.array([[100 * (1 - r["floor"][1, i] / r["before"][1, i])
                                     for i in range(6)] for r in runs])
    f["after_max"] = np.array([r["maxabs"]["paper"] for r in runs])
    f["steps_at_5"] = max((v[4] if len(v) > 4 else 0.0) for r in runs for v in r["steps"].values())
    f["max_steps"] = max(len(v) for r in runs for v in r["steps"].values())
    f["time"] = np.array([r["time"]["paper"] for r in runs])
    return f


def verdicts(f: dict) -> list:
    """(claim, holds, criterion, measured) from ``summary``'s figures."""
    large = SETTINGS[1][0]
    rat = f["ratio"][large]
    imp = f["improved"].mean(0)
    amax = f["after_max"].mean(0)
    return [
        ("separation converges better than identifying all parameters at once, under large "
         "errors and noise", bool(all(rat[k].mean() < 1 for k in PAIRS)),
         "in the 3x errors / 5x noise setting, the mean over the draws of separated / one-shot "
         "(held-out 3-sigma position index) below 1 with like weighting, both unweighted and "
         "both weighted per leg",
         "; ".join(f"{k}: {ci(rat[k])}" for k in PAIRS) + "; one-shot GLS (not like with like): "
         + ci(rat[list(REFERENCE)[1]])),
        ("calibration improves the positioning accuracy by up to 90 % (Table III: 89.30-96.60 % "
         "on x, y, z)", bool(np.all(imp[:3] >= min(PAPER_III["improved"][:3]))),
         "our mean cut of the 3-sigma index (Table III's 'improved by') at least the paper's "
         "smallest, 89.30 %, on each position axis (Table I errors, the paper's eqs. 20-26)",
         " / ".join(f"{v:.1f}" for v in imp[:3]) + " %"),
        ("Table III's orientation improvements, 90.30-95.43 %",
         bool(np.all(imp[3:] >= min(PAPER_III["improved"][3:]))),
         "our mean cut of the 3-sigma index at least the paper's smallest, 90.30 %, on each "
         "orientation axis",
         " / ".join(f"{v:.1f}" for v in imp[3:]) + " %; with the truth itself, the tracker's "
         "0.008 deg alone: " + " / ".join(f"{v:.1f}" for v in f["improved_floor"].mean(0)[3:])
         + " %: after calibration the orientation index is the tracker's noise, and our errors "
         "before are smaller than the paper's (Table III)"),
        ("after calibration the pose errors are within ±0.3 mm and ±0.035 deg (Figs. 6-7)",
         bool(np.all(amax[:3] <= 0.3e-3) and np.all(amax[3:] <= np.deg2rad(0.035))),
         "the largest |error| over the 100 held-out poses, mean over the draws, within 0.3 mm "
         "per position axis and 0.035 deg per orientation axis",
         " / ".join(f"{1e3 * v:.3f}" for v in amax[:3]) + " mm, "
         + " / ".join(f"{np.rad2deg(v):.4f}" for v in amax[3:]) + " deg"),
        ("|ΔΘ_i| approaches zero within five steps, the whole solving process under 1 s (Fig. 8)",
         bool(f["steps_at_5"] < 1e-6 and f["time"].mean() < 1.0),
         "every chain's |ΔΘ| at step 5 (or its last step, if it stopped before) below 1 um in "
         "every draw, and the mean time of Group 1's line fits plus Group 2's six solves "
         "(eqs. 20-26, numpy on this shared 2-core machine) below 1 s",
         f"largest |ΔΘ| at step 5 {f['steps_at_5']:.2g} m, at most {f['max_steps']} steps "
         f"(the last one below 1e-9 m); time {1e3 * f['time'].mean():.1f} ms mean, "
         f"{1e3 * f['time'].max():.1f} ms largest"),
    ]


def table_iii(runs) -> str:
    """Table III in the paper's format: mean ± 3 sigma per axis, before and after, improved
    by; the paper's beside ours (means over the draws)."""
    rows = []
    for i, ax in enumerate(AXES):
        u = "mm" if i < 3 else "°"
        b = np.array([r["before"][:, i] for r in runs])
        a = np.array([r["paper"][:, i] for r in runs])
        imp = 100 * (1 - a[:, 1] / b[:, 1])
        pb, pa = PAPER_III["before"][i], PAPER_III["after"][i]
        rows.append([ax, f"{pb[0]:.4f} ± {pb[1]:.4f} {u}", f"{pa[0]:.4f} ± {pa[1]:.4f} {u}",
                     f"{PAPER_III['improved'][i]:.2f}%",
                     f"{unit(i, b[:, 0].mean()):.4f} ± {unit(i, b[:, 1].mean()):.4f} {u}",
                     f"{unit(i, a[:, 0].mean()):.4f} ± {unit(i, a[:, 1].mean()):.4f} {u}",
                     f"{ci(imp)} %"])
    return table(["coordinates", "paper before", "paper after", "paper improved by",
                  "ours before", "ours after", "ours improved by [95 % interval]"], rows)


def comparison(runs, label) -> str:
    """Every identification of one setting: 3-sigma indices, parameter error, steps, time."""
    rows = []
    for k in ("before", *FITS, "floor"):
        v = np.mean([r[k][1] for r in runs], axis=0)
        pos = [r[k][1, :3].mean() * 1e3 for r in runs]
        ev = t = perr = ""
        if k in FITS:
            perr = f"{1e3 * np.mean([r['param_error'][k] for r in runs]):.3f}"
            ev = f"{max(r['evals'][k] for r in runs)}"
            t = f"{np.mean([r['time'][k] for r in runs]):.3f}"
        name = FITS[k] if k in FITS else {"before": "before calibration",
                                          "floor": "the truth (noise floor)"}[k]
        rows.append([name,
                     " / ".join(f"{1e3 * a:.4f}" for a in v[:3]),
                     " / ".join(f"{np.rad2deg(a):.4f}" for a in v[3:]), ci(pos), perr, ev, t])
    return (f"### {label}\n\n3-sigma index per axis on 100 held-out poses, mean over "
            f"{len(runs)} truth draws.\n\n"
            + table(["identification", "3σ x / y / z [mm]", "3σ rx / ry / rz [deg]",
                     "mean 3σ position [mm], 95 % interval",
                     "largest parameter error, mean [mm or mrad]",
                     "steps / evaluations, largest (per chain when separated)", "time [s], mean"],
                    rows))


def figures(allruns) -> dict:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.ticker
    from matplotlib.figure import Figure
    runs = allruns[SETTINGS[0][0]]
    fig = Figure(figsize=(9, 3.3))
    axs = fig.subplots(1, 2)
    for ax, sl, unit_label in ((axs[0], slice(0, 3), "mm"), (axs[1], slice(3, 6), "deg")):
        idx = range(sl.start, sl.stop)
        x = np.arange(3)
        for off, key, col, lab in ((-0.3, "before", "#999999", "ours before"),
                                   (-0.1, "paper", "#3b7dd8", "ours after"),
                                   (0.1, None, "#bbbbbb", "paper before"),
                                   (0.3, None, "#d8893b", "paper after")):
            if key is not None:
                vals = np.array([[unit(i, r[key][1, i]) for i in idx] for r in runs])
                ax.bar(x + off, vals.mean(0), 0.2,
                       yerr=vals.std(0, ddof=1) if len(runs) > 1 else None, color=col, label=lab)
            else:
                which = "before" if "before" in lab else "after"
                ax.bar(x + off, [PAPER_III[which][i][1] for i in idx], 0.2, color=col, label=lab)
        ax.set_yscale("log")
        ax.set_xticks(x, AXES[sl])
        ax.set_ylabel(f"3σ index [{unit_label}]")
    handles, labels = axs[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=8, bbox_to_anchor=(0.5, -0.06))
    fig.suptitle("seed 004, Table III: 3σ index before / after calibration "
                 "(ours: ± std over draws)")
    f8 = Figure(figsize=(5.5, 3.5))
    ax = f8.subplots()
    for r in runs[1:]:
        for v in r["steps"].values():
            ax.semilogy(np.arange(1, len(v) + 1), v, color="#cccccc", lw=0.6)
    for i, v in runs[0]["steps"].items():
        ax.semilogy(np.arange(1, len(v) + 1), v, marker="o", label=f"chain {i}")
    ax.axhline(1e-6, color="k", ls=":", lw=0.8)
    ax.set_xlabel("iteration step")
    ax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
    ax.set_ylabel("|ΔΘ_i| [m]")
    ax.set_title("seed 004, Fig. 8: convergence of eqs. 20-26 (draw 0; grey: the others)")
    ax.legend(fontsize=7)
    return {"seed004.png": fig, "seed004_fig8.png": f8}


def report(allruns, quick=False) -> tuple[str, dict]:
    f = summary(allruns)
    runs = allruns[SETTINGS[0][0]]
    tiv = [r["table_iv"] for r in runs if "table_iv" in r]
    worst = np.max([np.abs(t["separated"]).max(0) for t in tiv], axis=0) if tiv else None
    before = np.max([np.abs(t["before"]).max(0) for t in tiv], axis=0) if tiv else None
    V = [judged(*v) for v in verdicts(f)]
    V.insert(4, verdict("Table IV: the 13 docking poses within 0.25 mm and 0.02 deg",
                        UNTESTABLE if worst is None
                        else HOLDS if worst[:3].max() < 0.25e-3
                        and worst[3:].max() < np.deg2rad(0.02) else FAILS,
                        "no Table IV run" if worst is None else
                        f"largest |error| over seeds, before {fmt(before)}; after {fmt(worst)}"))
    rat_rows = []
    for name in {**PAIRS, **REFERENCE}:
        rat_rows.append([name] + [ci(f["ratio"][s][name]) for s in f["settings"]])
    text = "\n\n".join([
        "# Seed 004 reproduced in simulation: the 3-3-PUS docking simulator, parameter separation",
        "Generated by `python scripts/reproduce/seed004.py" + (" --quick" if quick else "") + "`. "
        "The truth of each draw: robots/docking_pus's declared parameters uniform within Table I "
        "(m' ±3 mm, g ±6 mm, k ±0.005, L ±3 mm; the rails' zeros exact, as the paper's model has "
        "none); laser tracker 10 um / 0.008 deg, linear encoders 5 um (section 4); 49 training "
        "poses in the workspace, 100 held out; the frames known (the paper converts every "
        "measurement into O). Separation: Group 1, the rail directions k, by line fits of a "
        "tracker target at 11 slider positions; Group 2 (m', g, L: 7 per chain) by the paper's "
        "eqs. 20-26 from nominal, unweighted, until |ΔΘ| < 1e-9 m. The same Group 2 by LM on "
        "kincal's actuator residual, and the one-shot fits (k too, the other parameters from the "
        "same 49 poses), with the weighting stated in each row. '3x errors, 5x noise': the "
        "setting where the paper says separation converges better.",
        "## Table III: accuracy indices (mean ± 3σ per axis), Table I errors",
        "The paper's index and its 'improved by' (the cut of the 3σ index: 1 - 3σ_after / "
        "3σ_before; the paper's 96.60 % = 1 - 0.0859 / 2.5218). Ours: the paper's eqs. 20-26 "
        f"on 100 held-out poses, means over {f['n'][SETTINGS[0][0]]} truth draws.",
        table_iii(runs), "![Table III](seed004.png)",
        "## Separation against one-shot, like with like",
        "Separated / one-shot, per draw, of the held-out 3σ position index (mean over x, y, z): "
        "mean [95 % interval]. In the actuator residual with the poses measured each leg's rows "
        "depend on its own parameters only, so unweighted or weighted per leg the one-shot fit is "
        "six chain fits with k free; GLS whitens each pose's six rows together by the pose "
        "noise they share, which no chain-by-chain fit can do.",
        table(["pair", *f["settings"]], rat_rows),
        *[comparison(allruns[s], s) for s in f["settings"]],
        "## Fig. 8: |ΔΘ_i| per iteration step", "![Fig. 8](seed004_fig8.png)",
        "The paper: 'converges quickly in the first three iteration steps and eventually "
        "approaches zero within five steps', 'less than 1 s' in MATLAB on an Intel Core i3 M350.",
        "## Table IV: the 13 commanded docking poses, reached by the true robot under the "
        "calibrated IK",
        "Here with the paper's own pipeline: the separated estimate (eqs. 20-26) commanded "
        "through the PUS closed form, each pose measured 5 times. The whole confirmatory "
        "experiment with kincal's calibration, `kp.compensate` and the ISO 9283 figures of "
        "`kp.verify` (Tables III and IV beside the paper's, per pose) is "
        "[seed004_confirm.md](seed004_confirm.md) (`scripts/reproduce/seed004_confirm.py`).",
        ("largest |error| over seeds: before " + fmt(before) + "; after " + fmt(worst)
         + " (paper: < 0.25 mm, < 0.02 deg)") if worst is not None else "not run",
        "## Verdicts", "\n".join(V)]) + "\n"
    return text, figures(allruns)


def main(argv=None) -> int:
    ap = parser(__doc__, 10, "two truth draws per setting")
    a = ap.parse_args(argv)
    if a.quick:
        a.seeds = 2
    from functools import partial

    from kincal_pin.parallel import run_tasks
    allruns = {}
    for label, sc, ns in SETTINGS:
        allruns[label] = run_tasks(partial(run, scale=sc, noise_scale=ns), range(a.seeds),
                                   scheduler=None if a.scheduler == "local" else a.scheduler)
        print(f"[seed004] {label} done", file=sys.stderr)
    text, figs = report(allruns, a.quick)
    publish(a.out, "seed004", text, figs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
