#!/usr/bin/env python3
"""Dask scale-out benchmark: the Monte Carlo one-at-a-time sensitivity of hybrid5dof (36
declared parameters, M draws each, loops closed; method "uniform-levels", the one these
figures were measured with) serially in this process and on a local Dask cluster of
processes (one per core), side by side; the results must be identical.

    python benchmarks/bench_parallel.py [M]      # default M = 1000 (seed 002)
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np

import kincal_pin as kp
from kincal_pin.sensitivity import sensitivity


def main(samples: int) -> None:
    robot = kp.load_robot("hybrid5dof")
    t = time.perf_counter()
    serial = sensitivity(robot, "tool", samples=samples, method="uniform-levels")
    ts = time.perf_counter() - t
    t = time.perf_counter()
    dask = sensitivity(robot, "tool", samples=samples, method="uniform-levels", scheduler=None)
    td = time.perf_counter() - t
    same = np.array_equal(serial.position, dask.position) and np.array_equal(serial.orientation, dask.orientation)
    print(f"hybrid5dof sensitivity, 36 parameters x {samples} draws ({os.cpu_count()} cores)")
    print(f"  serial:             {ts:7.2f} s")
    print(f"  local Dask cluster: {td:7.2f} s (cluster start included): speed-up {ts / td:.2f}x")
    print(f"  identical results:  {same}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 1000)
