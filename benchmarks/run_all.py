#!/usr/bin/env python3
"""Every benchmark of issue 11's targets in one run, one after the other on this machine:
calibrate at 100 / 1000 poses and the Jacobian-to-floor ratio (bench_core), 1000 / 10^4
poses idle and under two busy processes (bench_threads), closed-loop FK per pose
(bench_loops), auto on TALOS, and kincal_pin beside FIGAROH 1.0.2 (peers/bench_figaroh,
``--large`` for 10^4 poses; ``--no-peers`` to leave it out); then bench_core, the closed-loop
FK and auto on TALOS again under a synthetic load (two busy processes on the 2 cores;
``--no-load`` to leave it out).

    python benchmarks/run_all.py [--large] [--no-peers] [--no-load]
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def talos_auto():
    import kincal_pin as kp
    real = ROOT / "tests" / "data" / "real" / "talos_left_arm"
    robot = kp.load_robot(str(real / "talos_full_v2.urdf"))
    joints = ["torso_1_joint", "torso_2_joint"] + [f"arm_left_{k}_joint" for k in range(1, 8)]
    meas = kp.read_csv(real / "talos_left_arm_02_10_contact.csv", {1: "gripper_left_base_link"},
                       joints)
    t = time.perf_counter()
    res = kp.calibrate(robot, meas, params="auto")
    print(f"auto on TALOS ({len(meas)} poses): {time.perf_counter() - t:.2f} s (target <= 5 s), "
          f"chose {res.params}, {res.totals['residual_evaluations']} residual evaluations")


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    runs = [["bench_core.py"], ["bench_threads.py"], ["bench_loops.py", "3000"]]
    if "--no-peers" not in argv:
        runs.append(["peers/bench_figaroh.py"] + (["--large"] if "--large" in argv else []))
    for args in runs:
        print(f"\n=== {' '.join(args)}", flush=True)
        subprocess.run([sys.executable, str(HERE / args[0]), *args[1:]], check=True)
    print("\n=== auto on TALOS", flush=True)
    talos_auto()
    if "--no-load" in argv:
        return 0
    import multiprocessing as mp
    busy = [mp.Process(target=_busy, daemon=True) for _ in range(2)]
    for p in busy:
        p.start()
    try:
        for args in (["bench_core.py"], ["bench_loops.py", "3000", "--fk-only"]):
            print(f"\n=== under load (two busy processes): {' '.join(args)}", flush=True)
            subprocess.run([sys.executable, str(HERE / args[0]), *args[1:]], check=True)
        print("\n=== under load (two busy processes): auto on TALOS", flush=True)
        talos_auto()
    finally:
        for p in busy:
            p.terminate()
    return 0


def _busy():
    while True:
        pass


if __name__ == "__main__":
    sys.exit(main())
