#!/usr/bin/env python3
"""Core benchmark: UR10, full joint-placement model, simulated full-pose measurements.

Prints, for 100 and 1000 poses, side by side in one run:
- wall time of ``calibrate(params="full")`` (closed-form frames, frames-only fit, full fit,
  sigma re-estimation and refit: the whole job) and of one ``fit()`` (one solve);
- time of one identification-Jacobian evaluation (``Problem.residuals``);
- the floor: N plain calls of Pinocchio's frame kinematic regressor (with the forward
  kinematics it needs), and the ratio of the Jacobian to it (the median of the ratios of
  Jacobian and floor timed in alternation), by wall time and by the process's CPU time
  (which, under load, leaves out the waits for a CPU: a 3 ms Jacobian is preempted mid-way
  by the busy processes far more often than a 1 ms floor).
Times are the median of repeated runs [ms], with one BLAS thread as calibrate() uses.
Targets (issue 2): <= 50 ms for 100 poses, <= 0.5 s for 1000, Jacobian within 3x of the floor.
The allocator setting is on, as the ``kincal`` command has it (``allocator.keep_freed_memory``;
a library user opts in): ``KINCAL_MALLOPT=0`` times the library's default instead.

    python benchmarks/bench_core.py
"""

from __future__ import annotations

import statistics
import time
from functools import partial

import numpy as np
import pinocchio as pin
from threadpoolctl import threadpool_limits

import kincal_pin as kp
from kincal_pin.calibrate import calibrate
from kincal_pin.fit import fit
from kincal_pin.problem import Sigmas, build_problem
from kincal_pin.simulate import simulate

#: seconds of untimed Jacobian and floor calls before each size is timed
WARM_UP_S = 2.0


def median_ms(fn, repeat):
    out = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return 1e3 * statistics.median(out)


def main():
    from kincal_pin.allocator import keep_freed_memory
    print(f"glibc keeps freed memory (as the kincal command): {keep_freed_memory()}")
    # one fit and one Jacobian with the BLAS pool calibrate() uses by default (one thread);
    # calibrate itself sets it
    with threadpool_limits(limits=1, user_api="blas"):
        _main()


def _main():
    robot = kp.load_robot("ur10")
    model, data = robot.model, robot.model.createData()
    fid = robot.frame_id("tool0")
    print(f"{'poses':>6s} {'calibrate':>10s} {'one fit':>9s} {'jacobian':>9s} {'floor':>8s} "
          f"{'(reg only)':>10s} {'jac/floor':>9s} {'(CPU)':>9s}   [ms]")
    reg, fk, L = pin.computeFrameKinematicRegressor, pin.forwardKinematics, pin.LOCAL
    for n in (100, 1000):
        sim = simulate(robot, n, {1: "tool0"}, seed=0)
        rep = 15 if n == 100 else 5
        calibrate(robot, sim.measurements, params="full")  # warm-up
        t_cal = median_ms(partial(calibrate, robot, sim.measurements, params="full"), rep)
        sig = Sigmas(50e-6, np.deg2rad(0.01), estimated=False)
        t_fit = median_ms(partial(fit, robot, sim.measurements, "full", sig), rep)
        prob = build_problem(robot, sim.measurements, "full", sig, base=sim.base,
                             markers=sim.markers)
        x = np.random.default_rng(0).normal(0, 1e-4, prob.n)
        qs = prob.qs
        # (the timed functions are called within this iteration: the defaults only bind
        # this iteration's values explicitly)
        jacobian = partial(prob.residuals, x, jacobian=True)

        def floor(qs=qs):
            for q in qs:
                fk(model, data, q)
                reg(model, data, fid, L)

        def reg_only(qs=qs):
            for _ in qs:
                reg(model, data, fid, L)

        # the Jacobian and its floor timed in alternation, pair by pair: this VM's speed
        # drifts by up to 2x within minutes, and a ratio of two series timed one after the
        # other carries that drift; each pair's ratio does not
        # a warm-up of the timed calls (caches, the allocator, and this VM, whose speed after
        # an idle spell can lag)
        t_end = time.perf_counter() + WARM_UP_S
        while time.perf_counter() < t_end:
            jacobian()
            floor()
        # (wall and CPU time of each run: under load a run longer than the scheduler's
        # slice waits for the CPU mid-way, which the CPU time leaves out)
        pairs = [(_timed(jacobian), _timed(floor)) for _ in range(8 * rep)]
        t_jac = 1e3 * statistics.median(a[0] for a, _ in pairs)
        t_floor = 1e3 * statistics.median(b[0] for _, b in pairs)
        ratio = statistics.median(a[0] / b[0] for a, b in pairs)
        ratio_cpu = statistics.median(a[1] / b[1] for a, b in pairs)
        t_reg = median_ms(reg_only, 4 * rep)
        print(f"{n:6d} {t_cal:10.1f} {t_fit:9.1f} {t_jac:9.2f} {t_floor:8.2f} {t_reg:10.2f} "
              f"{ratio:9.2f} {ratio_cpu:9.2f}")


def _timed(fn):
    """(wall, process CPU) time of one call [s]."""
    w, c = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - w, time.process_time() - c


if __name__ == "__main__":
    main()
