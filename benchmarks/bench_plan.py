#!/usr/bin/env python3
"""Pose planning benchmark: 30 of 5000 candidates, full model, pose measurements (target for
UR10: <= 10 s on 2 cores); the predicted held-out position RMS of 30 planned, 30 random and
60 random poses, and the certified bound no plan of 30 can beat; with ``--simulate``, the
held-out RMS measured after calibrating on each (noise 50 um / 0.01 deg, median over 10
seeds: issue 10's "30 planned <= 60 random").

    python benchmarks/bench_plan.py [--simulate] [--seeds 10]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import kincal_pin as kp
from kincal_pin.planning import plan
from kincal_pin.simulate import sample_configurations

NOISE = (50e-6, np.deg2rad(0.01))
ROBOTS = (("ur10", "tool0"), ("panda", "panda_hand"))


def predicted():
    print("predicted held-out position RMS [mm]")
    print(f"{'robot':6s} {'crit':>4s} {'time [s]':>8s} {'planned 30':>10s} {'random 30':>10s} "
          f"{'random 60':>10s} {'bound 30':>9s}")
    for name, link in ROBOTS:
        robot = kp.load_robot(name)
        for crit in ("D", "I"):
            t = time.perf_counter()
            p = plan(robot, 30, {1: link}, candidates=5000, criterion=crit, noise=NOISE)
            dt = time.perf_counter() - t
            r30 = next(r for r in p.curve if r["n"] == 30)
            r60 = next(r for r in p.curve if r["n"] == 60)
            print(f"{name:6s} {crit:>4s} {dt:8.2f} {1e3 * r30['planned_position_rms_m']:10.4f} "
                  f"{1e3 * r30['random_position_rms_m']:10.4f} "
                  f"{1e3 * r60['random_position_rms_m']:10.4f} "
                  f"{1e3 * p.bound['position_m']:9.4f}")


def simulated(seeds):
    print(f"measured held-out position RMS after calibration [mm], median of {seeds} seeds "
          "(200 validation poses each)")
    print(f"{'robot':6s} {'planned 30 (D)':>14s} {'random 30':>10s} {'random 60':>10s} "
          f"{'predicted':>10s} {'floor':>8s}")
    for name, link in ROBOTS:
        robot = kp.load_robot(name)
        out = {"planned": [], "r30": [], "r60": [], "pred": []}
        for s in range(seeds):
            p = plan(robot, 30, {1: link}, candidates=5000, noise=NOISE, seed=s)
            truth = kp.simulate(robot, 2, {1: link}, noise=NOISE, seed=100 + s)
            kw = dict(errors=truth.truth, base=truth.base, marker_placements=truth.markers,
                      noise=NOISE)
            val = kp.simulate(robot, 200, {1: link}, seed=200 + s, **kw)
            rng = np.random.default_rng(300 + s)
            for key, q in (("planned", p.q), ("r30", sample_configurations(robot, 30, rng)),
                           ("r60", sample_configurations(robot, 60, rng))):
                sim = kp.simulate(robot, len(q), {1: link}, q=q, seed=400 + s, **kw)
                res = kp.calibrate(robot, sim.measurements, params="full",
                                   validation=val.measurements, sigmas=NOISE)
                out[key].append(res.metrics["calibrated"].validation["position_m"]["norm"]["rms"])
            out["pred"].append(p.predicted_rms["position_m"])
        med = {k: 1e3 * np.median(v) for k, v in out.items()}
        print(f"{name:6s} {med['planned']:14.4f} {med['r30']:10.4f} {med['r60']:10.4f} "
              f"{med['pred']:10.4f} {1e3 * NOISE[0] * np.sqrt(3):8.4f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--simulate", action="store_true")
    ap.add_argument("--seeds", type=int, default=10)
    a = ap.parse_args(argv)
    predicted()
    if a.simulate:
        simulated(a.seeds)


if __name__ == "__main__":
    main()
