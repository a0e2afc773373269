#!/usr/bin/env python3
"""Seed 004's confirmatory experiment reproduced in simulation: the 3-3-PUS docking
simulator calibrated on 49 poses, its 13 Table IV poses commanded with the calibrated model
(the PUS legs' closed form, seed 004 eq. 5, on the calibrated geometry) and reached five
times each by the true robot, the attained poses measured.

The truth: robots/docking_pus's 60 declared parameters uniform within Table I (m' +-3 mm,
g +-6 mm, k +-0.005, L +-3 mm; the rails' zeros exact, as the paper's model has none); the
laser tracker 10 um / 0.008 deg, the linear encoders 5 um, here each stroke's spread about
its command (section 4); the frames known (the paper converts every measurement into O).
The calibration: kincal's one-shot identification of the declared ("physical") parameters
(``kp.calibrate``); the commands: ``kp.compensate``; the figures: ``kp.verify`` (ISO 9283),
all through ``kincal_pin.verification.confirmatory_experiment``. The paper's separated
identification is seed004.py's; this report is the confirmatory experiment alone.

    python scripts/reproduce/seed004_confirm.py [--quick] [--out docs/reproductions] [--seeds 5]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

import kincal_pin as kp
from kincal_pin.compensation import Targets
from kincal_pin.verification import confirmatory_experiment

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import FAILS, HOLDS, bars, parser, publish, table, verdict  # noqa: E402

# the study's constants and Table IV's commanded poses: seed004.py's (one copy)
from seed004 import DEG, ENCODER, TABLE_IV, TRACKER  # noqa: E402

#: Table IV: the paper's mean pose error per pose [mm, mm, mm, deg, deg, deg]
PAPER_IV = [[0.0062, -0.0552, 0.0645, 0.0013, 0.0054, 0.0039],
            [0.0056, 0.2338, -0.0697, 0.0107, 0.0076, 0.0103],
            [0.0216, -0.0753, -0.0161, -0.0030, 0.0018, 0.0074],
            [0.0738, -0.0708, 0.1839, -0.0085, 0.0025, -0.0047],
            [0.0405, 0.2476, 0.0048, -0.0019, 0.0027, 0.0094],
            [0.0478, -0.1467, 0.0556, -0.0032, -0.0105, -0.0016],
            [0.0228, -0.0990, 0.0931, -0.0016, 0.0044, 0.0037],
            [0.0214, 0.2442, -0.0703, 0.0081, 0.0075, 0.0144],
            [0.0241, -0.1228, 0.0135, -0.0046, 0.0007, 0.0077],
            [-0.0283, -0.0780, -0.0355, -0.0124, 0.0090, -0.0055],
            [0.0286, -0.1073, 0.0865, -0.0052, 0.0060, -0.0022],
            [-0.0143, -0.0016, -0.0058, -0.0028, 0.0026, -0.0051],
            [0.0089, -0.1055, 0.1226, -0.0044, -0.0014, -0.0053]]
#: Table III: mean +- 3 std per axis before / after calibration and the improvement [%]
PAPER_III = {"x": ("-0.5492 ± 2.5218", "0.0336 ± 0.0859", 96.60),
             "y": ("-0.2489 ± 3.5589", "-0.0173 ± 0.3809", 89.30),
             "z": ("-0.2347 ± 6.2213", "0.0258 ± 0.3868", 93.78),
             "rx": ("-0.0108 ± 0.5010", "0.0081 ± 0.0229", 95.43),
             "ry": ("-0.0038 ± 0.2942", "-0.0046 ± 0.0211", 92.82),
             "rz": ("0.0295 ± 0.3071", "0.0054 ± 0.0298", 90.30)}
#: the paper's claim (section 4): every pose's mean error per axis below these
LIMIT = (0.25e-3, 0.02 * DEG)
AXES = ("x", "y", "z", "rx", "ry", "rz")


def targets() -> Targets:
    """Table IV's poses: the platform in O (mm, deg; R = Rz(gamma) Ry(beta) Rx(alpha))."""
    T = np.array(TABLE_IV, float)
    R = np.array([pin.rpy.rpyToMatrix(*(row[3:] * DEG)) for row in T])
    return Targets(T[:, :3] * 1e-3, R, ids=[str(i + 1) for i in range(len(T))])


def run(seed: int):
    """One truth (Table I errors drawn with ``seed``) and its confirmatory experiment."""
    robot = kp.load_robot("docking_pus")
    draw = kp.simulate(robot, 2, {1: "platform"}, params="physical", draw="uniform",
                       seed=seed).truth
    truth = {k: (0.0 if k.endswith(".q0") else v) for k, v in draw.items()}
    t = time.perf_counter()
    e = confirmatory_experiment(robot, 49, targets(), link="platform", params="physical",
                                errors=truth, noise=TRACKER, repeats=5,
                                repeatability=(0.0, ENCODER), frame="base",
                                base=pin.SE3.Identity(), marker_placement=pin.SE3.Identity(),
                                known_frames=True, seed=seed)
    return e, time.perf_counter() - t


def mean_errors(acc) -> np.ndarray:
    """(13, 6): per pose the mean error per axis [m, m, m, rad, rad, rad]."""
    return np.array([np.concatenate([p.mean_error, p.mean_error_rot]) for p in acc.poses])


def fmt_pose(v) -> str:
    return ("[" + ", ".join(f"{1e3 * a:+.4f}" for a in v[:3]) + " | "
            + ", ".join(f"{a / DEG:+.4f}" for a in v[3:]) + "]")


def main(argv=None) -> int:
    ap = parser(__doc__, 5, "one seed")
    a = ap.parse_args(argv)
    if a.quick:
        a.seeds = 1
    runs = [run(s) for s in range(a.seeds)]
    for e, t in runs:
        print(f"[seed004_confirm] {e.summary()} ({t:.1f} s)", file=sys.stderr)
    after = np.array([mean_errors(e.verification.after) for e, _ in runs])  # (seeds, 13, 6)
    before = np.array([mean_errors(e.verification.before) for e, _ in runs])
    worst = np.abs(after).max(axis=(0, 1))
    worst_before = np.abs(before).max(axis=(0, 1))
    paper = np.array(PAPER_IV)
    paper_worst = np.abs(paper).max(axis=0)
    holds = bool(worst[:3].max() < LIMIT[0] and worst[3:].max() < LIMIT[1])
    per_seed = [bool(np.abs(x[:, :3]).max() < LIMIT[0] and np.abs(x[:, 3:]).max() < LIMIT[1])
                for x in after]
    paper_holds = bool(paper_worst[:3].max() < 0.25 and paper_worst[3:].max() < 0.02)
    e0 = runs[0][0]
    rows = []
    for i, (cmd, ours, theirs) in enumerate(zip(TABLE_IV, after[0], paper, strict=True)):
        rows.append([i + 1, str(cmd), fmt_pose(ours),
                     "[" + ", ".join(f"{v:+.4f}" for v in theirs[:3]) + " | "
                     + ", ".join(f"{v:+.4f}" for v in theirs[3:]) + "]"])
    tab_iv = table(["No.", "command [mm, mm, mm, deg, deg, deg]",
                    "ours, seed 0: mean error [mm | deg]", "paper: mean error [mm | deg]"],
                   rows)
    rows = []
    for ax in AXES:
        s, u = (1e3, "mm") if ax in ("x", "y", "z") else (1 / DEG, "deg")
        b, f = e0.verification.before.axes[ax], e0.verification.after.axes[ax]
        imp = e0.verification.improvement[ax]
        rows.append([f"Δ{ax} [{u}]", f"{s * b.mean:+.4f} ± {s * b.three_sigma:.4f}",
                     f"{s * f.mean:+.4f} ± {s * f.three_sigma:.4f}", f"{100 * imp:.2f} %",
                     PAPER_III[ax][0], PAPER_III[ax][1], f"{PAPER_III[ax][2]:.2f} %"])
    tab_iii = table(["axis", "ours before", "ours after", "ours improved by",
                     "paper before", "paper after", "paper improved by"], rows)
    crit = (f"every pose's mean error per axis below {LIMIT[0] * 1e3:g} mm and "
            f"{LIMIT[1] / DEG:g} deg")
    V = [verdict("Table IV: the 13 docking poses within 0.25 mm and 0.02 deg per axis after "
                 "calibration", HOLDS if holds else FAILS,
                 f"criterion: {crit}, in every seed; within it in {sum(per_seed)} of "
                 f"{len(per_seed)} seed(s); largest |mean error| over the 13 poses and "
                 f"{a.seeds} seed(s): " + fmt_pose(worst).replace("+", "")
                 + f" [mm | deg] (before: {fmt_pose(worst_before).replace('+', '')}); the "
                 f"paper's own largest: [" + ", ".join(f"{v:.4f}" for v in paper_worst) + "]"
                 + (" (within the criterion)" if paper_holds else " (beyond the criterion)")),
         verdict("calibration improves the accuracy index by up to 90 %",
                 HOLDS if min(e0.verification.improvement.values()) > 0.85 else FAILS,
                 "improvement 1 - 3σ_after / 3σ_before per axis on the 13 x 5 confirmatory "
                 "measurements (seed 0): " + ", ".join(
                     f"{ax} {100 * e0.verification.improvement[ax]:.1f} %" for ax in AXES))]
    s0 = e0.settings
    text = "\n\n".join([
        "# Seed 004's confirmatory experiment reproduced in simulation (Tables III and IV)",
        "Generated by `python scripts/reproduce/seed004_confirm.py`"
        + (" --quick" if a.quick else "") + f" ({a.seeds} seed(s)). The truth: "
        "robots/docking_pus's 60 declared parameters uniform within Table I (rail zeros "
        "exact); laser tracker 10 um / 0.008 deg; each stroke reached within 5 um (the linear "
        "encoders); the frames known. Calibration: kincal's one-shot identification of the "
        f"declared parameters on {s0['n_calibration']} poses; commands: `kp.compensate` (the "
        "PUS legs' closed form on the calibrated geometry); each of the 13 poses commanded "
        f"{s0['repeats']} times, the attained poses measured; figures: `kp.verify` (ISO "
        "9283; orientation errors as the rotation vector of R_attained R_commanded^T). The "
        "paper's values are of the real robot.",
        "## Table IV: mean pose error of the 13 commanded poses", tab_iv,
        "## Table III: mean error ± 3σ per axis, before (nominal commands) and after "
        "(compensated), on the confirmatory measurements",
        "The paper's Table III is over its calibration measurements; ours over the 13 x 5 "
        "confirmatory ones (seed 0).", tab_iii,
        "Run time per seed (simulation, calibration, compensation, verification): "
        + ", ".join(f"{t:.1f} s" for _, t in runs) + ".",
        "![seed 004 confirmatory](seed004_confirm.png)", "## Verdicts", "\n".join(V)]) + "\n"
    fig = bars("seed 004 Table IV: largest |mean error| per axis", list(AXES),
               [1e3 * v for v in worst[:3]] + [v / DEG for v in worst[3:]],
               list(paper_worst), "mm (x, y, z) | deg (rx, ry, rz)")
    publish(a.out, "seed004_confirm", text, {"seed004_confirm.png": fig})
    return 0


if __name__ == "__main__":
    sys.exit(main())
