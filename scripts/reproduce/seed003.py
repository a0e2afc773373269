#!/usr/bin/env python3
"""Seed 003 reproduced in simulation: a 3-DOF arm used as a CMM, 12 measured points, its DH
parameters identified with the base known by least squares, PSO, GA, QPSO and SA-PSO
(Tables 2-6: RMS per axis with nominal and identified parameters, "improvement %").

The true robot is the paper's own estimate of its real arm (Table 7, LS column: a0 -51.62 cm,
a1 1.5, a2 31.14, a3 14.99 cm; alpha0 0.2521, alpha1 -88.9286, alpha2 -3.9534, alpha3 -9.683
deg; d1 10.1, d2 1.91, d3 -1.89, de 1.12 cm), written as a URDF with the modified-DH formula
of robots/cmm3dof and evaluated with plain Pinocchio. Our assumptions (the seed states
neither): the 12 configurations uniform within the joint limits; joint readings from 10-bit
absolute encoders, quantized to 0.351 deg (section 3); the graduated plate read to +-0.5 mm
(uniform). Held out: 100 more configurations, to say how the fits predict points they did
not see (the paper reports the 12 training points only).

    python scripts/reproduce/seed003.py [--quick] [--out docs/reproductions] [--seeds 5] [--generations 100] [--population 40]
                                        [--scheduler serial|local|tcp://host:8786]
"""

from __future__ import annotations

import sys
import time

from pathlib import Path

import numpy as np
import pinocchio as pin

import kincal_pin as kp

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import FAILS, HOLDS, UNTESTABLE, bars, parser, publish, verdict  # noqa: E402
from common import table as table_md  # noqa: E402

DEG = np.pi / 180
#: Table 7, LS column: (alpha_{i-1} [deg], a_{i-1} [m], d_i [m]) for joints 1-3 and the tip
TRUTH = [(0.2521, -0.5162, 0.101), (-88.9286, 0.015, 0.0191), (-3.9534, 0.3114, -0.0189),
         (-9.683, 0.1499, 0.0112)]
#: the paper's RMS (x, y, z) [m] with identified parameters, and its sum (Tables 2-6)
PAPER = {"nominal": ([2.14e-3, 10.6e-3, 7.7e-3], 0.0204), "lm": ([1.7e-3, 0.884e-3, 1.6e-3], 0.0041),
         "pso": ([1.1e-3, 0.673e-3, 1.1e-3], 0.0028), "ga": ([1.2e-3, 0.725e-3, 1.3e-3], 0.0033),
         "qpso": ([1.1e-3, 0.69e-3, 1.1e-3], 0.0029), "sapso": ([1.1e-3, 0.74e-3, 0.85e-3], 0.0027)}
NAMES = {"lm": "LS (LM)", "pso": "PSO", "ga": "GA", "qpso": "QPSO", "sapso": "SA-PSO"}
ENCODER = 0.351 * DEG
PLATE = 0.5e-3


def truth_urdf() -> str:
    """The true arm as URDF text (the modified-DH rows of Table 7)."""
    rows, parent = [], "base"
    for k, (alpha, a, d) in enumerate(TRUTH):
        al = alpha * DEG
        child = f"link{k + 1}" if k < 3 else "tip"
        kind = "revolute" if k < 3 else "fixed"
        axis = '<axis xyz="0 0 1"/><limit lower="-2.967" upper="2.967" effort="1" velocity="1"/>' if k < 3 else ""
        rows.append(f'<joint name="{"joint%d" % (k + 1) if k < 3 else "tip_joint"}" type="{kind}">'
                    f'<parent link="{parent}"/><child link="{child}"/>'
                    f'<origin xyz="{a!r} {float(-d * np.sin(al))!r} {float(d * np.cos(al))!r}" rpy="{al!r} 0 0"/>{axis}</joint>'
                    f'<link name="{child}"/>')
        parent = child
    return '<robot name="cmm3dof_true"><link name="base"/>' + "".join(rows) + "</robot>"


def measure(q: np.ndarray, rng) -> tuple[np.ndarray, np.ndarray]:
    """Tip positions of the true arm (plain Pinocchio) read on the plate, and the encoder
    readings of the joints."""
    model = pin.buildModelFromXML(truth_urdf())
    data = model.createData()
    fid = model.getFrameId("tip")
    P = np.empty((len(q), 3))
    for i, qi in enumerate(q):
        pin.framesForwardKinematics(model, data, qi)
        P[i] = data.oMf[fid].translation
    readings = np.round(q / ENCODER) * ENCODER
    return P + rng.uniform(-PLATE, PLATE, P.shape), readings


def rms_xyz(res, split="train"):
    fig = getattr(res.metrics["calibrated"], split)["position_m"]
    return np.array([fig[a]["rms"] for a in "xyz"])


def run(seed: int, population: int, generations: int, verbose=False) -> dict:
    robot = kp.load_robot("cmm3dof")
    rng = np.random.default_rng(seed)
    from kincal_pin.simulate import sample_configurations
    q = sample_configurations(robot, 112, rng)
    P, readings = measure(q, rng)
    mk = lambda s: kp.from_arrays(robot.joint_names, readings[s], {1: {"frame": "tip", "position": P[s]}})
    train, held = mk(slice(0, 12)), mk(slice(12, None))
    out = {}
    for solver in ("lm", "pso", "ga", "qpso", "sapso"):
        t = time.perf_counter()
        res = kp.calibrate(robot, train, params="dh", validation=held, known_base=pin.SE3.Identity(),
                           solver=solver, sigmas=(PLATE / np.sqrt(3), 1.0),
                           solver_options=None if solver == "lm" else
                           {"population": population, "generations": generations, "seed": seed,
                            "refine": False, "spread": 30.0})
        out[solver] = {"train": rms_xyz(res), "held": rms_xyz(res, "validation"),
                       "cost": res.fit.solution.cost, "time": time.perf_counter() - t,
                       "evaluations": res.fit.solution.nfev,
                       "rank": res.identifiability.rank, "n": len(res.identifiability.names)}
        if solver == "lm":
            fig = res.metrics["nominal"].train["position_m"]
            out["nominal"] = {"train": np.array([fig[a]["rms"] for a in "xyz"]),
                              "held": np.array([res.metrics["nominal"].validation["position_m"][a]["rms"]
                                                for a in "xyz"])}
            out["dropped"] = [str(d) for d in res.identifiability.dropped]
    return out


def table(runs: list, population: int, generations: int) -> str:
    """The Markdown report: Tables 2-6 beside ours, and the verdicts."""
    med = lambda key, s: np.median([r[key][s] for r in runs], axis=0)
    nom = med("nominal", "train")
    rows = []
    for key in ("nominal", "lm", "pso", "ga", "qpso", "sapso"):
        ours, held = med(key, "train"), med(key, "held")
        pp, ps = PAPER[key]
        imp = 100 * (nom.sum() - ours.sum()) / nom.sum()
        pimp = 100 * (PAPER["nominal"][1] - ps) / PAPER["nominal"][1]
        t = ev = ""
        if key != "nominal":
            t = f"{np.median([r[key]['time'] for r in runs]):.2f}"
            ev = f"{int(np.median([r[key]['evaluations'] for r in runs]))}"
        rows.append([NAMES.get(key, key), " / ".join(f"{1e3 * v:.3f}" for v in ours),
                     f"{1e3 * ours.sum():.3f}", f"{imp:.1f}",
                     " / ".join(f"{1e3 * v:.3f}" for v in pp), f"{1e3 * ps:.1f}", f"{pimp:.1f}",
                     f"{1e3 * held.sum():.3f}", ev, t])
    lm = med("lm", "train").sum()
    worse = {k: med(k, "train").sum() / lm for k in ("pso", "ga", "qpso", "sapso")}
    costs = {k: np.median([r[k]["cost"] / r["lm"]["cost"] for r in runs]) for k in worse}
    beat = min(worse.values()) < 1 - 1e-9
    sapso_best = min(worse, key=worse.get) == "sapso"
    V = [verdict("the four intelligent algorithms beat least squares (sum RMS 2.7-3.3 mm against "
                 "4.1 mm)", HOLDS if beat else FAILS,
                 f"on the same cost, least squares (Levenberg-Marquardt from nominal) reaches the "
                 f"minimum, sum RMS {1e3 * lm:.3f} mm; the others stop at "
                 + ", ".join(f"{NAMES[k]} {v:.2f}x" for k, v in worse.items())
                 + " of it (costs " + ", ".join(f"{costs[k]:.3f}x" for k in costs) + "). A global "
                 "optimizer cannot beat the least-squares optimum of its own cost; the paper's LS "
                 "figure must be a local or unconverged solution"),
         verdict("SA-PSO is the best of the five (2.7 mm)", HOLDS if sapso_best else FAILS,
                 "sum RMS relative to LS: " + ", ".join(f"{NAMES[k]} {v:.2f}x" for k, v in worse.items())),
         verdict("12 parameters identified from 12 points", FAILS,
                 f"{runs[0]['lm']['rank']} of {runs[0]['lm']['n']} are identifiable with the base "
                 "known; not identifiable: " + "; ".join(runs[0]["dropped"][:4]) + " (the paper's "
                 "alpha3 = -9.683 deg cannot move a point at the tip frame's origin)"),
         verdict("calibration improves the arm (nominal 20.4 mm sum RMS to 2.7-4.1)", HOLDS
                 if lm < 0.5 * nom.sum() else FAILS,
                 f"sum RMS {1e3 * nom.sum():.3f} mm nominal, {1e3 * lm:.3f} mm by LS; held out "
                 f"(100 unseen points) {1e3 * med('nominal', 'held').sum():.3f} to "
                 f"{1e3 * med('lm', 'held').sum():.3f} mm"),
         verdict("the real arm's figures", UNTESTABLE, "our truth is the paper's own LS estimate "
                 "(Table 7); the plate and encoder errors are our assumptions")]
    return "\n\n".join([
        "# Seed 003 reproduced in simulation: a 3-DOF arm as a CMM, five identification methods",
        f"Generated by `python scripts/reproduce/seed003.py`. 12 training points, the base known, "
        f"the DH parameters; median over {len(runs)} seeds; global optimizers {population} "
        f"particles x {generations} generations without LM polish. Plate +-0.5 mm (uniform), "
        "encoders quantized to 0.351 deg (our reading of section 3).",
        "## RMS position error on the 12 training points (Tables 2-6) [mm]",
        table_md(["method", "ours x / y / z", "ours sum", "ours impr. %", "paper x / y / z",
                  "paper sum", "paper impr. %", "held-out sum", "evaluations", "time [s]"], rows),
        "![seed 003](seed003.png)", "## Verdicts", "\n".join(V)]) + "\n"


def figure(runs):
    med = lambda key: np.median([r[key]["train"] for r in runs], axis=0).sum()
    keys = ["nominal", "lm", "pso", "ga", "qpso", "sapso"]
    return bars("seed 003: sum of the axis RMS on the 12 points", [NAMES.get(k, k) for k in keys],
                [1e3 * med(k) for k in keys], [1e3 * PAPER[k][1] for k in keys], "mm")


def main(argv=None) -> int:
    ap = parser(__doc__, 5, "1 seed, small swarms", swarm=(40, 100))
    a = ap.parse_args(argv)
    if a.quick:
        a.seeds, a.population, a.generations = 1, 12, 20
    from functools import partial

    from kincal_pin.parallel import run_tasks
    runs = run_tasks(partial(run, population=a.population, generations=a.generations),
                     range(a.seeds), scheduler=None if a.scheduler == "local" else a.scheduler,
                     progress=lambda m: print(f"[seed003] {m}", file=sys.stderr))
    text = table(runs, a.population, a.generations)
    publish(a.out, "seed003", text, {"seed003.png": figure(runs)})
    return 0


if __name__ == "__main__":
    sys.exit(main())
