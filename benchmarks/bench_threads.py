#!/usr/bin/env python3
"""BLAS threads under machine load: calibrate(params="full") on simulated UR10 poses, idle and
with two busy processes competing for the 2 cores, with OpenBLAS's own thread pool
(``blas_threads=None``) and with kincal's default, one thread (``blas_threads=1``, through
threadpoolctl), side by side [s, median of 3].

    python benchmarks/bench_threads.py [N ...]      # default 1000 10000
"""

from __future__ import annotations

import multiprocessing as mp
import statistics
import sys
import time
from functools import partial

from threadpoolctl import threadpool_info

import kincal_pin as kp


def _busy():
    while True:
        pass


def median_s(fn, repeat=3):
    out = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return statistics.median(out)


def main(sizes):
    robot = kp.load_robot("ur10")
    blas = [(i["internal_api"],
             i["num_threads"]) for i in threadpool_info() if i["user_api"] == "blas"]
    print(f"BLAS: {blas}")
    print(f"{'poses':>7s} {'idle, pool':>10s} {'idle, 1 thread':>15s} {'loaded, pool':>13s} "
          f"{'loaded, 1 thread':>17s}")
    for n in sizes:
        sim = kp.simulate(robot, n, {1: "tool0"}, seed=0)
        job = partial(kp.calibrate, robot, sim.measurements, params="full", blas_threads=None)
        one_thread = partial(kp.calibrate, robot, sim.measurements, params="full")  # 1 thread
        row = [median_s(job), median_s(one_thread)]
        busy = [mp.Process(target=_busy, daemon=True) for _ in range(2)]
        for p in busy:
            p.start()
        try:
            row += [median_s(job), median_s(one_thread)]
        finally:
            for p in busy:
                p.terminate()
        print(f"{n:7d} {row[0]:10.3f} {row[1]:15.3f} {row[2]:13.3f} {row[3]:17.3f}")


if __name__ == "__main__":
    main([int(a) for a in sys.argv[1:]] or [1000, 10000])
