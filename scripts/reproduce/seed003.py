#!/usr/bin/env python3
"""Seed 003 reproduced in simulation: a 3-DOF arm used as a CMM, 12 measured points, the
paper's 12 kinematic parameters identified by least squares, PSO, GA, QPSO and SA-PSO
(Tables 2-6: RMS per axis with nominal and identified parameters, "improvement %"; Tables
7-9: the identified parameters, iterations, fitness, time; Figs. 8 and 11: the fitness per
iteration of PSO and GA).

The model is the paper's (section 4): Craig's modified DH, a = [a0 a1 a2 a3],
alpha = [alpha0 alpha1 alpha2 alpha3], d = [d1 d2 d3 de], the base -> joint 1 row (a0,
alpha0, d1) included, no joint offsets; the cost eq. 3, E = sum_k |P_r - P_n|^2 [m^2],
unweighted; every method starts from the nominal values (Table 1). Its kinematics are
Pinocchio's (the arm's URDF with the joint and tip placements set from the 12 values), its
Jacobian analytic (checked against central differences in tests/test_reproduce.py).

The truth of draw i: the paper's i mod 5-th estimate of its arm (Tables 7-9: LS, PSO, GA,
QPSO, SA-PSO); the draws differ in the configurations and the noise. The data, our
assumptions (the seed states neither): 12 configurations uniform within the joint limits;
joint readings from 10-bit absolute encoders, quantized to 0.351 deg (section 3); the
graduated plate read to +-0.5 mm (uniform). Held out: 100 more configurations. The search
box of the global optimizers (the paper gives none): nominal +-100 mm, +-10 deg, which holds
every estimate of Tables 7-9. Budgets: the paper's iteration counts (Tables 8-9: PSO 400, GA
800, QPSO 400, SA-PSO 108), 40 individuals (the paper does not say).

    python scripts/reproduce/seed003.py [--quick] [--out docs/reproductions] [--seeds 10]
                                        [--population 40]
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

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import judged, parser, publish  # noqa: E402
from common import table as table_md  # noqa: E402

DEG = np.pi / 180
#: the paper's parameters in its order (Tables 7-9) and their display units
NAMES = ["a0", "a1", "a2", "a3", "alpha0", "alpha1", "alpha2", "alpha3", "d1", "d2", "d3", "de"]
IS_ANGLE = np.array([n.startswith("alpha") for n in NAMES])
#: nominal values (Table 1, a3 = 0.15 m as Table 1 gives; Table 7 prints 14 cm) [m, rad]
NOMINAL = np.array([-0.51, 0.0, 0.31, 0.15, 0, -90 * DEG, 0, 0, 0.10, 0.02, -0.02, 0.0])
#: Tables 7-9 in the paper's units (cm, deg)
PAPER_PARAMS = {
    "lm": [-51.62, 1.5, 31.14, 14.99, 0.2521, -88.9286, -3.9534, -9.683, 10.1, 1.91, -1.89, 1.12],
    "pso": [-52.12, 0.38, 30.91, 15.37, 0.8422, -89.9885, -4.1138, 0.1604, 10.20, 2.37, 1.3, 0.25],
    "ga": [-52.10, 7.03, 30.53, 14.34, 0.8422, -87.3578, -4.1769, 2.6643, 10.25, 3.11, -2.10,
           -0.21],
    "qpso": [-52.16, 1.43, 30, 15.19, 0.8537, -91.2605, -4.068, -0.636, 10.18, 1.94, -1.09, 0.4],
    "sapso": [-52.20, 8.8, 30.53, 15.21, 0.7678, -89.6963, -4.0795, 2.6643, 10.14, 2.37, -1.62,
              0.61]}
#: Tables 7-9's last rows: iterations, final fitness (eq. 3, its units), elapsed time [s]
PAPER_RUN = {"lm": (5, 3.4e-5, 1.039), "pso": (400, 0.68e-6, 3.65), "ga": (800, 5.11e-6, 3.21),
             "qpso": (400, 1.68e-6, 3.87), "sapso": (108, 8.11e-6, 5.43)}
#: the paper's RMS (x, y, z) [m] and its sum (Tables 2-6)
PAPER = {"nominal": ([2.14e-3, 10.6e-3, 7.7e-3], 0.0204),
         "lm": ([1.7e-3, 0.884e-3, 1.6e-3], 0.0041),
         "pso": ([1.1e-3, 0.673e-3, 1.1e-3], 0.0028), "ga": ([1.2e-3, 0.725e-3, 1.3e-3], 0.0033),
         "qpso": ([1.1e-3, 0.69e-3, 1.1e-3], 0.0029), "sapso": ([1.1e-3, 0.74e-3, 0.85e-3], 0.0027)}
LABEL = {"nominal": "nominal", "lm": "LS (TRF)", "lm_minpack": "LS, MINPACK LM",
         "floor": "LS from the truth (floor)", "nominal_a3_14": "nominal, a3 = 14 cm (Table 7)",
         "lm_a3_14": "LS (TRF) from a3 = 14 cm", "pso": "PSO", "ga": "GA", "qpso": "QPSO",
         "sapso": "SA-PSO", "pso_pymoo": "PSO, pymoo defaults", "ga_random": "GA, random start"}
GLOBAL = ("pso", "ga", "qpso", "sapso")
ENCODER = 0.351 * DEG
PLATE = 0.5e-3
#: search box of the global optimizers around nominal [m, rad]
BOX = np.where(IS_ANGLE, 10 * DEG, 0.1)


def to_si(values_cm_deg) -> np.ndarray:
    v = np.asarray(values_cm_deg, float)
    return np.where(IS_ANGLE, v * DEG, v * 1e-2)


def to_cm_deg(values_si) -> np.ndarray:
    """[cm, deg], the angles wrapped into (-180, 180]."""
    v = np.asarray(values_si, float)
    return np.where(IS_ANGLE, -((180 - v / DEG) % 360 - 180), v * 1e2)


def mdh_placement(alpha: float, a: float, d: float) -> pin.SE3:
    """Rx(alpha) Tx(a) Tz(d) (the joint's Rz(theta) commutes with Tz(d))."""
    return pin.SE3(pin.utils.rotate("x", alpha),
                   np.array([a, -d * np.sin(alpha), d * np.cos(alpha)]))


def urdf(params: np.ndarray) -> str:
    """The arm with the 12 values ``params`` [m, rad] as URDF text (the truth's description)."""
    a, al, d = ([float(v) for v in params[s]] for s in (slice(0, 4), slice(4, 8), slice(8, 12)))
    rows, parent = [], "base"
    for k in range(4):
        child = f"link{k + 1}" if k < 3 else "tip"
        kind = "revolute" if k < 3 else "fixed"
        axis = ('<axis xyz="0 0 1"/><limit lower="-2.967" upper="2.967" effort="1" '
                'velocity="1"/>' if k < 3 else "")
        name = f"joint{k + 1}" if k < 3 else "tip_joint"
        rows.append(f'<joint name="{name}" type="{kind}">'
                    f'<parent link="{parent}"/><child link="{child}"/>'
                    f'<origin xyz="{a[k]!r} {float(-d[k] * np.sin(al[k]))!r} '
                    f'{float(d[k] * np.cos(al[k]))!r}" '
                    f'rpy="{al[k]!r} 0 0"/>{axis}</joint><link name="{child}"/>')
        parent = child
    return '<robot name="cmm3dof_true"><link name="base"/>' + "".join(rows) + "</robot>"


class PaperArm:
    """The paper's identification problem: 12 parameter errors x [m, rad] from nominal, the
    residuals P_n(x) - P_r (N x 3, stacked) [m]; cost 0.5 |r|^2 (= E / 2, eq. 3)."""

    def __init__(self, readings: np.ndarray, measured: np.ndarray):
        self.q, self.P = np.asarray(readings, float), np.asarray(measured, float)
        self.model = pin.buildModelFromXML(urdf(NOMINAL))
        self.data = self.model.createData()
        self.tip = self.model.getFrameId("tip", pin.FrameType.BODY)
        self.n, self.n_residuals = 12, 3 * len(self.q)

    def set(self, x: np.ndarray) -> np.ndarray:
        p = NOMINAL + x
        for k in range(3):
            self.model.jointPlacements[k + 1] = mdh_placement(p[4 + k], p[k], p[8 + k])
        fr = self.model.frames[self.tip]
        fr.placement = mdh_placement(p[7], p[3], p[11])
        self.model.frames[self.tip] = fr
        return p

    def positions(self, x: np.ndarray) -> np.ndarray:
        self.set(x)
        out = np.empty((len(self.q), 3))
        for i, qi in enumerate(self.q):
            pin.forwardKinematics(self.model, self.data, qi)
            out[i] = pin.updateFramePlacement(self.model, self.data, self.tip).translation
        return out

    def residuals(self, x: np.ndarray, jacobian: bool = True):
        """(r, J): r = predicted - measured tip positions (3N,) [m]; J (3N, 12) analytic:
        a_k moves the tip along x of joint k's parent frame, d_k along z of joint k (of
        the tip frame), alpha_k turns it about the x axis of the parent frame."""
        p = self.set(x)
        m, d = self.model, self.data
        r = np.empty(self.n_residuals)
        J = np.zeros((self.n_residuals, 12)) if jacobian else None
        for i, qi in enumerate(self.q):
            pin.forwardKinematics(m, d, qi)
            tip = pin.updateFramePlacement(m, d, self.tip).translation
            r[3 * i:3 * i + 3] = tip - self.P[i]
            if jacobian:
                for k in range(4):
                    F = d.oMi[k]  # the parent frame of row k (universe, joint1..3)
                    ex = F.rotation[:, 0]
                    J[3 * i:3 * i + 3, k] = ex
                    J[3 * i:3 * i + 3, 4 + k] = np.cross(ex, tip - F.translation)
                    J[3 * i:3 * i + 3, 8 + k] = F.rotation @ pin.utils.rotate("x", p[4 + k])[:, 2]
        return r, J

    def cost(self, x) -> float:
        r, _ = self.residuals(x, False)
        return 0.5 * float(r @ r)


def measure(truth: np.ndarray, q: np.ndarray, rng) -> tuple[np.ndarray, np.ndarray]:
    """Tip positions of the true arm (plain Pinocchio on its URDF) read on the plate, and the
    encoder readings of the joints."""
    model = pin.buildModelFromXML(urdf(truth))
    data = model.createData()
    fid = model.getFrameId("tip")
    P = np.empty((len(q), 3))
    for i, qi in enumerate(q):
        pin.framesForwardKinematics(model, data, qi)
        P[i] = data.oMf[fid].translation
    readings = np.round(q / ENCODER) * ENCODER
    return P + rng.uniform(-PLATE, PLATE, P.shape), readings


def truth_of(seed: int) -> np.ndarray:
    """The true arm of draw ``seed``: the paper's estimate number ``seed`` mod 5 (Tables 7-9:
    LS, PSO, GA, QPSO, SA-PSO), each the paper's own statement of its real arm [m, rad]."""
    return to_si(list(PAPER_PARAMS.values())[seed % 5])


def rms_xyz(prob: PaperArm, x) -> np.ndarray:
    r, _ = prob.residuals(x, False)
    return np.sqrt(np.mean(r.reshape(-1, 3) ** 2, axis=0))


def rank_of(J: np.ndarray) -> tuple[int, float]:
    """Numerical rank (numpy's default tolerance, max(shape) eps sigma_max) and the
    condition number of the column-scaled Jacobian."""
    s = np.linalg.svd(J / np.linalg.norm(J, axis=0).clip(1e-300), compute_uv=False)
    return int(np.linalg.matrix_rank(J)), float(s[0] / s[-1]) if s[-1] > 0 else np.inf


def kincal_ls(robot, train, held, known_base: bool):
    """kincal's own DH model fitted by LM: the base known (the previous set-up, which has
    no a0 / alpha0) or estimated (6 more parameters): the sum of the axis RMS [m]."""
    res = kp.calibrate(robot, train, params="dh", validation=held, solver="lm",
                       known_base=pin.SE3.Identity() if known_base else None,
                       sigmas=(PLATE / np.sqrt(3), 1.0))
    fig = res.metrics["calibrated"]
    return (sum(fig.train["position_m"][a]["rms"] for a in "xyz"),
            sum(fig.validation["position_m"][a]["rms"] for a in "xyz"))


def run(seed: int, population: int = 40, budget: float = 1.0) -> dict:
    """One truth draw: the five methods (and two pymoo variants) on 12 points; ``budget``
    scales the paper's iteration counts."""
    from kincal_pin.simulate import sample_configurations
    from kincal_pin.solvers.global_opt import solve_global
    robot = kp.load_robot("cmm3dof")
    rng = np.random.default_rng(seed)
    truth = truth_of(seed)
    q = sample_configurations(robot, 112, rng)
    P, readings = measure(truth, q, rng)
    train, held = PaperArm(readings[:12], P[:12]), PaperArm(readings[12:], P[12:])
    x0 = np.zeros(12)
    out = {"truth": truth, "nominal": {"train": rms_xyz(train, x0), "held": rms_xyz(held, x0)}}
    out["rank_nominal"], out["cond_nominal"] = rank_of(train.residuals(x0)[1])
    out["rank_truth"], out["cond_truth"] = rank_of(train.residuals(truth - NOMINAL)[1])
    fun, jac = (lambda x: train.residuals(x, False)[0]), (lambda x: train.residuals(x)[1])
    runs = {}
    a3_14 = np.where(np.array(NAMES) == "a3", -0.01, 0.0)  # Table 7's nominal a3, 14 cm
    out["nominal_a3_14"] = {"train": rms_xyz(train, a3_14), "held": rms_xyz(held, a3_14)}
    for key, method, start in (("lm", "trf", x0), ("lm_minpack", "lm", x0),
                               ("floor", "trf", truth - NOMINAL), ("lm_a3_14", "trf", a3_14)):
        t = time.perf_counter()
        ls = least_squares(fun, start, jac=jac, method=method)
        runs[key] = (ls.x, time.perf_counter() - t, int(ls.njev), None)
    variants = {k: (k, {}) for k in GLOBAL}
    variants["pso_pymoo"] = ("pso", {"include_start": False,
                                     "algorithm_options": {"pertube_best": True,
                                                           "max_velocity_rate": 0.2}})
    variants["ga_random"] = ("ga", {"include_start": False})
    for key, (method, extra) in variants.items():
        gens = max(2, int(round(budget * PAPER_RUN[method][0])))
        t = time.perf_counter()
        sol = solve_global(train, x0, np.ones(12, bool), method, -BOX, BOX, population=population,
                           generations=gens, seed=seed, **extra)
        runs[key] = (sol.x, time.perf_counter() - t, gens, 2 * np.array(sol.history[:gens]))
    for key, (x, dt, iters, hist) in runs.items():
        out[key] = {"train": rms_xyz(train, x), "held": rms_xyz(held, x), "E": 2 * train.cost(x),
                    "time": dt, "iterations": iters, "params": NOMINAL + x, "history": hist}
    tr = kp.from_arrays(robot.joint_names, readings[:12], {1: {"frame": "tip", "position": P[:12]}})
    he = kp.from_arrays(robot.joint_names, readings[12:], {1: {"frame": "tip", "position": P[12:]}})
    out["kincal_dh_base_known"] = kincal_ls(robot, tr, he, True)
    out["kincal_dh_base_estimated"] = kincal_ls(robot, tr, he, False)
    return out


# ------------------------------------------------------------------------------ figures
def summary(runs: list) -> dict:
    """The figures the verdicts read: per method mean / std of the sum of the axis RMS on the
    12 points [m], the improvement (eq. 6, on the sums) [%], the ranks."""
    keys = ["nominal", "lm", *GLOBAL, "pso_pymoo", "ga_random", "lm_minpack", "floor",
            "nominal_a3_14", "lm_a3_14"]
    s = {k: np.array([r[k]["train"].sum() for r in runs]) for k in keys}
    return {"sum": {k: (float(v.mean()), float(v.std(ddof=1)) if len(v) > 1 else 0.0)
                    for k, v in s.items()},
            "improvement": {k: float(np.mean(100 * (1 - s[k] / s["nominal"]))) for k in keys},
            "rank_nominal": [r["rank_nominal"] for r in runs],
            "rank_truth": [r["rank_truth"] for r in runs],
            "cond_truth": [r["cond_truth"] for r in runs], "n": len(runs)}


def verdicts(f: dict) -> list[tuple[str, bool | None, str, str]]:
    """(claim, holds, criterion, measured) from the figures ``summary`` makes."""
    m = {k: v[0] for k, v in f["sum"].items()}

    def mm(k):
        return f"{1e3 * f['sum'][k][0]:.2f} +- {1e3 * f['sum'][k][1]:.2f} mm"

    ratio = m["lm"] / PAPER["lm"][1]
    best = min(("lm", *GLOBAL), key=m.get)
    return [
        ("with the base row in the model, LS is no longer model-limited: within 2x of the "
         "paper's 4.1 mm", bool(ratio <= 2.0), "our mean LS sum RMS at most 2 x 4.1 mm (the set-up "
         "without a0, alpha0 gave 8.3 mm)",
         f"LS {mm('lm')} ({ratio:.2f}x the paper's), LS started at the truth {mm('floor')}: our "
         "noise floor, below the paper's figure"),
        ("the four intelligent algorithms beat least squares (2.7-3.3 mm against 4.1 mm)",
         bool(all(m[k] < m["lm"] for k in GLOBAL)),
         "each of PSO, GA, QPSO, SA-PSO has a lower mean sum RMS than LS",
         ", ".join(f"{LABEL[k]} {mm(k)}" for k in ("lm", *GLOBAL))),
        ("SA-PSO is the best of the five (2.7 mm)", best == "sapso",
         "SA-PSO's mean sum RMS the lowest of the five", f"lowest: {LABEL[best]}"),
        ("12 parameters identified from 12 points (at least 4 are needed)",
         bool(min(f["rank_nominal"]) == 12),
         "the 36 x 12 Jacobian of the 12 points at the nominal model (where every method "
         "starts) has rank 12 in every draw (numpy's rank tolerance)",
         f"rank at nominal {sorted(set(f['rank_nominal']))}, at the truth "
         f"{sorted(set(f['rank_truth']))} (column-scaled condition number at the truth, median "
         f"{np.median(f['cond_truth']):.2g})"),
        ("calibration improves the arm by 79.9 % (LS) to 86.9 % (SA-PSO)",
         bool(f["improvement"]["lm"] >= 79.9),
         "our mean LS improvement (eq. 6, on the sums) at least the paper's 79.9 %",
         ", ".join(f"{LABEL[k]} {f['improvement'][k]:.1f} %" for k in ("lm", *GLOBAL))),
    ]


def fmt_pm(v: np.ndarray, angle: bool) -> str:
    d = 2 if not angle else 3
    return f"{v.mean():.{d}f} ± {v.std(ddof=1) if len(v) > 1 else 0:.{d}f}"


def param_table(runs, keys) -> str:
    """Tables 7-9: per parameter the nominal, the truth (ours), and per method the paper's
    value beside ours (mean +- std over the draws)."""
    P = {k: np.array([to_cm_deg(r[k]["params"]) for r in runs]) for k in keys}
    T = np.array([to_cm_deg(r["truth"]) for r in runs])
    nom = to_cm_deg(NOMINAL)
    header = ["identified par.", "nominal", "truth (ours)"]
    for k in keys:
        header += [f"{LABEL[k]} paper", f"{LABEL[k]} ours"]
    rows = []
    for i, n in enumerate(NAMES):
        unit = "deg" if IS_ANGLE[i] else "cm"
        row = [f"{n} ({unit})", f"{nom[i] + 0.0:g}", fmt_pm(T[:, i], IS_ANGLE[i])]
        for k in keys:
            row += [f"{PAPER_PARAMS[k][i]:g}", fmt_pm(P[k][:, i], IS_ANGLE[i])]
        rows.append(row)
    for label, j, form in (("iteration", 0, "{:.0f}"),
                           ("final value of the fitness function E [m^2]", 1, "{:.3g}"),
                           ("elapsed time [s]", 2, "{:.3f}")):
        row = [label, "", ""]
        for k in keys:
            field = ("iterations", "E", "time")[j]
            v = np.array([r[k][field] for r in runs], float)
            row += [f"{PAPER_RUN[k][j]:g}", (form.format(np.median(v)) + " (median)")]
        rows.append(row)
    err = ["parameter error, RMS of (ours - truth) over the lengths [cm] / angles [deg]", "", ""]
    for k in keys:
        e = P[k] - T
        err += ["", f"{np.sqrt(np.mean(e[:, ~IS_ANGLE] ** 2)):.2f} / "
                    f"{np.sqrt(np.mean(e[:, IS_ANGLE] ** 2)):.2f}"]
    rows.append(err)
    return table_md(header, rows)


def report(runs, population, budget, quick) -> tuple[str, dict]:
    f = summary(runs)
    rows = []
    for key in ("nominal", "lm", *GLOBAL, "floor", "lm_minpack", "pso_pymoo", "ga_random",
                "nominal_a3_14", "lm_a3_14"):
        xyz = np.mean([r[key]["train"] for r in runs], axis=0)
        held = np.array([r[key]["held"].sum() for r in runs])
        pp, ps = PAPER.get(key, (None, None))
        pimp = "" if ps is None else f"{100 * (PAPER['nominal'][1] - ps) / PAPER['nominal'][1]:.1f}"
        rows.append([LABEL[key], " / ".join(f"{1e3 * v:.3f}" for v in xyz),
                     f"{1e3 * f['sum'][key][0]:.3f} ± {1e3 * f['sum'][key][1]:.3f}",
                     f"{f['improvement'][key]:.1f}",
                     "" if pp is None else " / ".join(f"{1e3 * v:.3f}" for v in pp),
                     "" if ps is None else f"{1e3 * ps:.1f}", pimp,
                     f"{1e3 * held.mean():.3f} ± "
                     f"{1e3 * held.std(ddof=1) if len(held) > 1 else 0:.3f}"])
    kin = {k: np.array([r[k] for r in runs])
           for k in ("kincal_dh_base_known", "kincal_dh_base_estimated")}
    dev_rows = [["the paper's 12 parameters (a0, alpha0 in)", f"{1e3 * f['sum']['lm'][0]:.3f}",
                 f"{1e3 * np.mean([r['lm']['held'].sum() for r in runs]):.3f}"],
                ["kincal dh, base known (no a0, alpha0: the previous report)",
                 f"{1e3 * kin['kincal_dh_base_known'][:, 0].mean():.3f}",
                 f"{1e3 * kin['kincal_dh_base_known'][:, 1].mean():.3f}"],
                ["kincal dh, base estimated (6 base parameters)",
                 f"{1e3 * kin['kincal_dh_base_estimated'][:, 0].mean():.3f}",
                 f"{1e3 * kin['kincal_dh_base_estimated'][:, 1].mean():.3f}"]]
    by_truth = []
    for j, k in enumerate(PAPER_PARAMS):
        rs = [r for i, r in enumerate(runs) if i % 5 == j]
        if rs:
            by_truth.append([f"the paper's {LABEL[k]} estimate", len(rs),
                             f"{1e3 * np.mean([r['nominal']['train'].sum() for r in rs]):.1f}",
                             f"{1e3 * np.mean([r['lm']['train'].sum() for r in rs]):.2f}"])
    V = verdicts(f)
    ranks = sorted(set(f["rank_nominal"]))
    text = "\n\n".join([
        "# Seed 003 reproduced in simulation: a 3-DOF arm as a CMM, five identification methods",
        "Generated by `python scripts/reproduce/seed003.py" + (" --quick" if quick else "") + "`. "
        f"{f['n']} draws (mean ± std over them): the truth of draw i the paper's (i mod 5)-th "
        "estimate of its arm (Tables 7-9: LS, PSO, GA, QPSO, SA-PSO), the configurations and "
        "the noise drawn anew; "
        "12 training points uniform in the joint limits, 100 held out; plate ±0.5 mm (uniform), "
        "encoders quantized to 0.351 deg (our reading of section 3). The model is the paper's: "
        "12 modified-DH parameters with the base row (a0, alpha0, d1), no joint offsets, the "
        "cost E = sum |P_r - P_n|^2 unweighted (eq. 3), every method from nominal. LS: "
        "scipy's trust-region reflective method, the 'interior-reflective Newton' the paper "
        "names (MINPACK's Levenberg-Marquardt, the paper's other option, is a row below). "
        "Global optimizers: the paper's iteration counts"
        + (f" x {budget:g}" if budget != 1 else "") + f", {population} individuals, search box "
        "nominal ±100 mm / ±10 deg, no LM polish.",
        "## RMS position error on the 12 training points (Tables 2-6) [mm]",
        table_md(["method", "ours x / y / z", "ours sum", "ours impr. %", "paper x / y / z",
                  "paper sum", "paper impr. %", "held-out sum"], rows),
        "![seed 003 sums](seed003.png)",
        "Our nominal error is larger than the paper's 20.4 mm because the truths are the paper's "
        "own estimates, some of which put the arm centimetres from nominal (a1 = 7.03 cm by GA, "
        "8.8 cm by SA-PSO) where the paper measured 20.4 mm with the nominal values. By truth "
        "(mean over its draws, sum RMS [mm]):",
        table_md(["truth", "draws", "nominal", "LS"], by_truth),
        "## Tables 7-9: identified parameters, iterations, fitness",
        "Ours: mean ± std over the draws (the truth differs per draw: its column gives it). "
        "The paper's 'final value of the fitness function' does not follow from its own RMS "
        "figures through eq. 3 (E = 12 x sum of the squared axis RMS: LS 7.5e-5, PSO 3.4e-5 m^2, "
        "where Tables 7-8 print 3.4e-5 and 0.68e-6); ours is E of eq. 3 in m^2.",
        "### Table 7 (LS)", param_table(runs, ["lm"]),
        "### Table 8 (PSO, GA)", param_table(runs, ["pso", "ga"]),
        "### Table 9 (QPSO, SA-PSO)", param_table(runs, ["qpso", "sapso"]),
        "## Figs. 8 and 11: fitness of the best individual per iteration (PSO) and generation (GA)",
        "Median over the draws with the 10-90 % band; the paper's final values (Tables 8: PSO "
        "0.68e-6 at 400, GA 5.11e-6 at 800) marked. ![figs 8 and 11](seed003_fitness.png)",
        "## Rank of the paper's 12-parameter Jacobian on 12 points",
        f"At the nominal model the 36 x 12 Jacobian has rank {', '.join(map(str, ranks))} in "
        "every draw: with alpha2 = alpha3 = 0 the axes of joint 2, joint 3 and the tip's z are "
        "parallel, so d2, d3 and de move the tip the same way (2 lost), and with de = 0 alpha3 "
        "turns the tip about a line through it (1 lost). At the truth (alpha2, alpha3, de not "
        f"zero) the rank is {', '.join(map(str, sorted(set(f['rank_truth']))))} (column-scaled "
        f"condition number, median {np.median(f['cond_truth']):.2g}): one dependency holds "
        "everywhere, d3, alpha3 and de place the tip by two coordinates of link 3's y-z plane "
        "(y = -de sin alpha3, z = d3 + de cos alpha3). 12 points give 36 equations, but at most "
        "11 of the 12 parameters are identifiable: the paper's five estimates of alpha3, d3 and "
        "de (Tables 7-9) disagree accordingly.",
        "## Deviations from the paper's set-up and their measured effect",
        "LS by MINPACK's Levenberg-Marquardt (row 'LS, MINPACK LM' above) stops after two "
        "Jacobians (scipy status 3, xtol): at nominal the alpha3 column is zero (de = 0) and the "
        "first step sends alpha3 far away; the trust-region method does not.",
        "Model (LS only, mean sum RMS over the draws [mm]):",
        table_md(["model", "train sum", "held-out sum"], dev_rows),
        "The nominal a3: Table 1's 0.15 m, which we start from, or Table 7's 14 cm: the rows "
        "'nominal, a3 = 14 cm' and 'LS (TRF) from a3 = 14 cm' of the RMS table.",
        "pymoo's PSO with its own defaults (the best particle mutated each generation, velocity "
        "clamped to 20 % of the range, Latin-hypercube start without the nominal particle) and "
        "the GA without the nominal individual are the last two rows of the RMS table; ours "
        "(`kincal_pin.solvers.global_opt`) have neither and start from nominal as the paper does.",
        "## Verdicts", "\n".join(judged(c, h, crit, meas) for c, h, crit, meas in V)]) + "\n"
    return text, figures(runs, f)


def figures(runs, f) -> dict:
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.figure import Figure
    keys = ["nominal", "lm", *GLOBAL]
    fig = Figure(figsize=(7, 3.2))
    ax = fig.subplots()
    x = np.arange(len(keys))
    ax.bar(x - 0.2, [1e3 * f["sum"][k][0] for k in keys], 0.4,
           yerr=[1e3 * f["sum"][k][1] for k in keys],
           label=f"ours (simulation, {f['n']} draws, ± std)", color="#3b7dd8")
    ax.bar(x + 0.2, [1e3 * PAPER[k][1] for k in keys], 0.4, label="paper (real arm)",
           color="#d8893b")
    ax.set_xticks(x, [LABEL[k] for k in keys], rotation=20)
    ax.set_ylabel("sum of the axis RMS [mm]")
    ax.set_title("seed 003, Tables 2-6: 12 training points")
    ax.legend()
    fit = Figure(figsize=(9, 3.4))
    axs = fit.subplots(1, 2)
    for ax, key, name in ((axs[0], "pso", "Fig. 8: PSO"), (axs[1], "ga", "Fig. 11: GA")):
        H = np.array([r[key]["history"] for r in runs])
        it = np.arange(1, H.shape[1] + 1)
        ax.semilogy(it, np.median(H, 0), color="#3b7dd8", label="ours, median")
        ax.fill_between(it, np.percentile(H, 10, 0), np.percentile(H, 90, 0), color="#3b7dd8",
                        alpha=0.25, label="ours, 10-90 %")
        n_p, e_p, _ = PAPER_RUN[key]
        ax.semilogy([n_p], [e_p], "o", color="#d8893b", label="paper's final value")
        ax.axhline(np.median([r["lm"]["E"] for r in runs]), color="k", ls="--", lw=0.8,
                   label="ours, LS optimum (median)")
        ax.set_xlabel("iteration" if key == "pso" else "generation")
        ax.set_ylabel("best fitness E [m^2]")
        ax.set_title(name)
        ax.legend(fontsize=8)
    return {"seed003.png": fig, "seed003_fitness.png": fit}


def main(argv=None) -> int:
    ap = parser(__doc__, 10, "3 draws, a quarter of the paper's iterations")
    ap.add_argument("--population", type=int, default=40)
    a = ap.parse_args(argv)
    budget = 1.0
    if a.quick:
        a.seeds, budget = 3, 0.25
    from functools import partial

    from kincal_pin.parallel import run_tasks
    runs = run_tasks(partial(run, population=a.population, budget=budget), range(a.seeds),
                     scheduler=None if a.scheduler == "local" else a.scheduler,
                     progress=lambda m: print(f"[seed003] {m}", file=sys.stderr))
    text, figs = report(runs, a.population, budget, a.quick)
    publish(a.out, "seed003", text, figs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
