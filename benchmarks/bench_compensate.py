#!/usr/bin/env python3
"""Compensation benchmark (issue 22): inverse-kinematics targets per second on UR10.

A calibration of a simulated UR10 (full model, 1 mm / 0.1 deg, 60 poses, 50 um / 0.01 deg),
then N pose targets (the calibrated tool at random configurations within the limits):

- ``compensate`` of N independent targets, each seeded 0.05 rad from its solution (nominal
  solve from the seed, then the calibrated one; the predicted accuracy off, and on);
- the calibrated solve alone (``solve_ik`` from the nominal solutions: warm starts);
- a path of 500 targets (``path=True``: blocks of 16 from the previous block's last solution,
  target by target where the commands would jump).

Target: >= 1000 targets per second on a 6-axis arm. Each figure is the best of ``REPEATS``
runs (the machine is shared).

    python benchmarks/bench_compensate.py [N]     # default N = 2000
"""

from __future__ import annotations

import sys
import time

import numpy as np

import kincal_pin as kp
from kincal_pin.compensation.compensate import _in_base
from kincal_pin.compensation.ik import solve_ik
from kincal_pin.compensation.model import CalibratedTool, ToolChain

REPEATS = 3


def best(f):
    times = []
    for _ in range(REPEATS):
        t = time.perf_counter()
        out = f()
        times.append(time.perf_counter() - t)
    return min(times), out


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    n = int(argv[0]) if argv else 2000
    robot = kp.load_robot("ur10")
    sim = kp.simulate(robot, 60, {1: "tool0"}, params="full", seed=0)
    res = kp.calibrate(robot, sim.measurements, params="full")
    tool = CalibratedTool.of(res)
    rng = np.random.default_rng(1)
    lo, hi = robot.joint_limits()
    q = rng.uniform(lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo), (n, 6))
    q[:, 2] = rng.uniform(-2.8, 2.8, n)
    chain = ToolChain.of(tool.calibrated)
    H, _, _ = chain.poses(q)
    Bh = tool.calibrated.B.homogeneous
    S = Bh @ H  # the targets in the sensor frame
    targets = kp.Targets(S[:, :3, 3], S[:, :3, :3], q + rng.normal(0, 0.05, q.shape))
    print(f"UR10, {n} pose targets, seeds 0.05 rad from the solutions "
          f"(best of {REPEATS} runs)")
    t, c = best(lambda: kp.compensate(tool, targets, predicted=False))
    print(f"  compensate (nominal solve from the seeds + calibrated solve): {n / t:8.0f} "
          f"targets/s ({1e6 * t / n:.1f} us each); iterations nominal mean "
          f"{c.nominal_iterations.mean():.2f}, calibrated mean {c.iterations.mean():.2f}; "
          f"residual max {c.position_error.max():.2g} m")
    t2, _ = best(lambda: kp.compensate(tool, targets, predicted=True))
    print(f"  compensate with the predicted accuracy:                       {n / t2:8.0f} "
          f"targets/s")
    p, R = _in_base(tool.calibrated, targets, "sensor")
    t3, s = best(lambda: solve_ik(chain, p, R, c.nominal_q))
    print(f"  calibrated solve from the nominal solutions (warm start):     {n / t3:8.0f} "
          f"targets/s (iterations mean {s.iterations.mean():.2f})")
    m = min(n, 500)
    step = np.linspace(0, 1, m)[:, None]
    qpath = q[0] + step * np.array([0.8, -0.5, 0.6, 0.7, -0.9, 1.0])
    Hp = Bh @ chain.poses(qpath)[0]
    path = kp.Targets(Hp[:, :3, 3], Hp[:, :3, :3])
    t4, cp = best(lambda: kp.compensate(tool, path, seed=qpath[0], path=True, predicted=False))
    print(f"  a path of {m} targets, each from the previous solution:       {m / t4:8.0f} "
          f"targets/s (iterations nominal mean {cp.nominal_iterations.mean():.2f})")
    ok = min(n / t, m / t4) >= 1000
    print(f"target >= 1000 targets/s: {'met' if ok else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
