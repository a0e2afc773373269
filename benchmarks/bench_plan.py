#!/usr/bin/env python3
"""Pose planning benchmark: 30 of 5000 candidates, full model, pose measurements (target for
UR10: <= 10 s on 2 cores), and the predicted held-out RMS of planned against random poses.

    python benchmarks/bench_plan.py
"""

from __future__ import annotations

import time

import kincal_pin as kp
from kincal_pin.planning import plan


def main():
    print(f"{'robot':8s} {'criterion':>9s} {'time [s]':>9s} {'predicted RMS planned / random, 30 poses [mm]':>48s}")
    for name, link in (("ur10", "tool0"), ("panda", "panda_hand")):
        robot = kp.load_robot(name)
        for crit in ("D", "I"):
            t = time.perf_counter()
            p = plan(robot, 30, {1: link}, candidates=5000, criterion=crit)
            dt = time.perf_counter() - t
            row = next(r for r in p.curve if r["n"] == 30)
            print(f"{name:8s} {crit:>9s} {dt:9.2f} {1e3 * row['planned_position_rms_m']:>30.4f} / "
                  f"{1e3 * row['random_position_rms_m']:.4f}")


if __name__ == "__main__":
    main()
