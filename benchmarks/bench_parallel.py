#!/usr/bin/env python3
"""Scale-out benchmark: the Monte Carlo one-at-a-time sensitivity of hybrid5dof (36
declared parameters, M draws each, loops closed; method "uniform-levels", the one these
figures were measured with) serially in this process and in the local
pool of processes (one per core, ``run_tasks``' default), side by side; the results must be
identical. ``--trivial``: the overhead alone (this file imports kincal_pin only inside the
functions, so a spawned worker that imports it as its main module stays light), 40 trivial
tasks in the local pool against a Dask LocalCluster of processes (one single-threaded worker
per core, as run_tasks' default was before issue 23), start and shutdown included.

    python benchmarks/bench_parallel.py [M]      # default M = 1000 (seed 002)
    python benchmarks/bench_parallel.py --trivial [TASKS]   # 40 tasks; needs kincal_pin[dask]
"""

from __future__ import annotations

import os
import sys
import time


def square(v):
    return v * v


def trivial(tasks: int) -> None:
    from kincal_pin.parallel import run_tasks
    items = list(range(tasks))
    t = time.perf_counter()
    pool = run_tasks(square, items, scheduler="local")
    tp = time.perf_counter() - t
    from dask.distributed import Client, LocalCluster
    t = time.perf_counter()
    with LocalCluster(n_workers=os.cpu_count() or 1, threads_per_worker=1, processes=True,
                      host="127.0.0.1", dashboard_address="127.0.0.1:0") as cluster, \
            Client(cluster) as client:
        dask = client.gather(client.map(square, items, pure=False))
    td = time.perf_counter() - t
    print(f"{tasks} trivial tasks ({os.cpu_count()} cores), start and shutdown included")
    print(f"  local process pool:  {tp:7.2f} s")
    print(f"  Dask LocalCluster:   {td:7.2f} s ({td / tp:.1f}x the pool)")
    print(f"  identical results:   {pool == dask == [v * v for v in items]}")


def main(samples: int) -> None:
    import numpy as np

    import kincal_pin as kp
    from kincal_pin.sensitivity import sensitivity
    robot = kp.load_robot("hybrid5dof")
    t = time.perf_counter()
    serial = sensitivity(robot, "tool", samples=samples, method="uniform-levels")
    ts = time.perf_counter() - t
    t = time.perf_counter()
    pooled = sensitivity(robot, "tool", samples=samples, method="uniform-levels", scheduler="local")
    td = time.perf_counter() - t
    same = (np.array_equal(serial.position, pooled.position)
            and np.array_equal(serial.orientation, pooled.orientation))
    print(f"hybrid5dof sensitivity, 36 parameters x {samples} draws ({os.cpu_count()} cores)")
    print(f"  serial:             {ts:7.2f} s")
    print(f"  local process pool: {td:7.2f} s (pool start included): speed-up {ts / td:.2f}x")
    print(f"  identical results:  {same}")


if __name__ == "__main__":
    if sys.argv[1:2] == ["--trivial"]:
        trivial(int(sys.argv[2]) if len(sys.argv) > 2 else 40)
    else:
        main(int(sys.argv[1]) if len(sys.argv) > 1 else 1000)
