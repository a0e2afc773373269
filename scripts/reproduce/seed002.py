#!/usr/bin/env python3
"""Seed 002 reproduced in simulation, its 3-DOF serial main arm (section 6.1): the 15
parameters of the composite model (13 MDH: a, alpha, d, theta of rows 1-3 and beta3, plus
the theta3 parallelogram's crank l_s and coupler l_t) identified by GA ("GA15") and by
Levenberg-Marquardt ("LM15"), and the MDH-only ablation without the four-bar's two ("GA13",
"LM13"); GA's repeatability over 20 seeds.

Our model of the arm is robots/hybrid5dof with its declared Table 2 parameters; the truth has
errors uniform within Table 2 on the 15 (the wrist at nominal: the main arm is calibrated
first, seed 002 section 4). The marker is at the wrist base o4 (what the main arm moves),
measured by an optical tracker: 60 um (NDI Polaris Vega, section 4.1) and 0.01 deg (our
assumption); 40 training poses and 80 validation poses within the joint limits (our choice;
the paper's training count is not used here). Figures: mean position error on the
validation poses (the paper's figure 7a).

    python scripts/reproduce/seed002.py [--seeds 20] [--population 30] [--generations 40]
                                        [--scheduler serial|local|ADDRESS]
"""

from __future__ import annotations

import argparse
import sys
import time
from functools import partial

import numpy as np

import kincal_pin as kp
from kincal_pin.fit import search_bounds
from kincal_pin.identifiability import analyze
from kincal_pin.solvers.global_opt import solve_global
from kincal_pin.solvers.lm import solve

NOISE = (60e-6, np.deg2rad(0.01))
MDH = ["main.a1", "main.alpha1", "main.d1", "main.theta1", "main.a2", "main.alpha2", "main.d2",
       "main.theta2", "main.a3", "main.alpha3", "main.d3", "main.theta3", "main.beta3"]
FOURBAR = ["arm.l_s", "arm.l_t"]
#: seed 002 figure 7a and section 6.1: mean validation position error [m]
PAPER = {"before": 2.199e-3, "GA15": 0.658e-3, "LM15": 0.809e-3, "GA13": 0.885e-3,
         "GA15 over 20 seeds": (0.5722e-3, 0.0071e-3)}


def data(seed=0):
    robot = kp.load_robot("hybrid5dof")
    draw = kp.simulate(robot, 2, {1: "wrist_base"}, params="physical", draw="uniform", seed=seed).truth
    truth = {k: (v if k in MDH + FOURBAR else 0.0) for k, v in draw.items()}
    kw = dict(params="physical", noise=NOISE, errors=truth)
    train = kp.simulate(robot, 40, {1: "wrist_base"}, seed=seed + 1, **kw)
    val = kp.simulate(robot, 80, {1: "wrist_base"}, base=train.base,
                      marker_placements=train.markers, seed=seed + 2, **kw)
    return robot, train, val


def fit(robot, train, val, names, solver, seed=0, population=30, generations=40):
    """Identify the parameters ``names`` (+ the frames) by ``solver``; mean validation
    position error [m], the identified values, the time."""
    prob = kp.build_problem(robot, train.measurements, "physical", kp.Sigmas(*NOISE))
    want = np.array([n in names for n in prob.names[:prob.n_geometric]]
                    + [True] * (prob.n - prob.n_geometric))
    _, J = prob.residuals(np.zeros(prob.n), kinematic=True)
    idx = np.flatnonzero(want)
    ida = analyze(J[:, idx], [prob.names[i] for i in idx], [prob.parameters[i].group for i in idx])
    free = np.zeros(prob.n, bool)
    free[idx[ida.free]] = True
    t = time.perf_counter()
    if solver == "lm":
        x = solve(prob, np.zeros(prob.n), free).x
    else:  # the initial population within the tolerance domain (Table 2), section 4.1
        lo, hi = search_bounds(prob, spread=1.0)
        x = solve_global(prob, np.zeros(prob.n), free, "ga", lo, hi, population=population,
                         generations=generations, seed=seed).x
    dt = time.perf_counter() - t
    vp = kp.build_problem(robot, val.measurements, "physical", kp.Sigmas(*NOISE),
                          base=prob.base.reference,
                          markers={k: b.reference for k, b in prob.markers.items()})
    dp = vp.errors(x)[1][0]
    return float(np.mean(np.linalg.norm(dp, axis=1))), dt, ida.rank


def ga_run(seed, population, generations):
    robot, train, val = data(0)
    return fit(robot, train, val, MDH + FOURBAR, "ga", seed, population, generations)[0]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--population", type=int, default=30)
    ap.add_argument("--generations", type=int, default=40)
    ap.add_argument("--scheduler", default="serial")
    a = ap.parse_args(argv)
    robot, train, val = data(0)
    vp = kp.build_problem(robot, val.measurements, "physical", kp.Sigmas(*NOISE))
    before = float(np.mean(np.linalg.norm(vp.errors(np.zeros(vp.n))[1][0], axis=1)))
    rows = {"before": (before, 0.0, 0)}
    for label, names, solver in (("LM15", MDH + FOURBAR, "lm"), ("GA15", MDH + FOURBAR, "ga"),
                                 ("LM13", MDH, "lm"), ("GA13", MDH, "ga")):
        rows[label] = fit(robot, train, val, names, solver, 0, a.population, a.generations)
        print(f"[seed002] {label} done", file=sys.stderr)
    from kincal_pin.parallel import run_tasks
    t = time.perf_counter()
    runs = run_tasks(partial(ga_run, population=a.population, generations=a.generations),
                     range(a.seeds), scheduler=None if a.scheduler == "local" else a.scheduler)
    t_runs = time.perf_counter() - t
    L = ["seed 002, main arm: mean position error on 80 validation poses [mm] (paper: figure 7a)",
         f"  {'model':8s} {'ours':>8s} {'paper':>8s} {'identifiable':>13s} {'time':>8s}"]
    for k, (v, dt, rank) in rows.items():
        paper = PAPER.get(k)
        L.append(f"  {k:8s} {1e3 * v:8.3f} {'' if paper is None else f'{1e3 * paper:8.3f}':>8s} "
                 f"{rank if rank else '':>13} {dt:7.2f}s")
    m, s = np.mean(runs), np.std(runs)
    L.append(f"  GA15 over {a.seeds} seeds: {1e3 * m:.4f} +- {1e3 * s:.4f} mm (paper 0.5722 +- "
             f"0.0071 mm), {t_runs:.1f} s")
    lm15, ga15 = rows["LM15"][0], rows["GA15"][0]
    L += ["verdicts:",
          "- paper: GA15 beats LM15 (0.658 against 0.809 mm) because LM is trapped in local "
          "optima: " + ("not reproduced: LM from nominal reaches "
                        f"{1e3 * lm15:.3f} mm, GA {1e3 * ga15:.3f} mm ({ga15 / lm15:.2f}x)"
                        if lm15 <= ga15 else f"reproduced ({1e3 * ga15:.3f} vs {1e3 * lm15:.3f} mm)"),
          "- paper: the four-bar's two parameters matter (GA13 0.885 mm against GA15 0.658): "
          + (f"reproduced: LM13 {1e3 * rows['LM13'][0]:.3f} against LM15 {1e3 * lm15:.3f} mm"
             if rows["LM13"][0] > 1.1 * lm15 else
             f"not reproduced: LM13 {1e3 * rows['LM13'][0]:.3f} against LM15 {1e3 * lm15:.3f} mm"),
          f"- paper: GA is repeatable (std 0.0071 mm over 20 seeds): ours std {1e3 * s:.4f} mm "
          f"over {a.seeds} seeds, mean {m / lm15:.2f}x LM15's error"]
    print("\n".join(L))
    return 0


if __name__ == "__main__":
    sys.exit(main())
