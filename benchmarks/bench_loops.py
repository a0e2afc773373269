#!/usr/bin/env python3
"""Loop-closure benchmark: docking_pus (seed 004), closed-loop forward kinematics per pose
(warm-started along a trajectory through the workspace) and closed-form inverse kinematics
(eq. 5) per pose and vectorized, over N poses; also the RUS wrist closed form (seed 002).

Targets (issue 3): FK <= 200 us per pose, closed-form IK <= 20 us per pose (vectorized).

Calibration of the closed-loop robots (issue 8), side by side in one run: wall time of
``calibrate`` (declared physical parameters, pose data 20 um / 0.005 deg) for hybrid5dof and
docking_pus at 100 poses, both residual kinds for docking_pus; one residual + Jacobian
evaluation per pose for the closure residual (loops closed per pose, implicit-function
Jacobian) against the actuator-space residual (closed-form IK, no loop solve). Target: IK at
least 10x faster per evaluation.

    python benchmarks/bench_loops.py [N] [--fk-only]     # default N = 10000
"""

from __future__ import annotations

import sys
import time
from functools import partial

import numpy as np
import pinocchio as pin

import kincal_pin as kp
from kincal_pin.loops.pus import PUSGeometry
from kincal_pin.loops.rus import RUSWrist


def trajectory(n):
    """A smooth closed path through the workspace cylinder (x +-0.15 m, radius 0.2 m,
    +-0.1 rad), so that each pose starts from the previous one's solution."""
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    p = np.column_stack([0.15 * np.sin(t), 0.2 * np.cos(7 * t), 0.2 * np.sin(11 * t)])
    rpy = np.column_stack([0.1 * np.sin(3 * t), 0.1 * np.cos(5 * t), 0.05 * np.sin(2 * t)])
    R = np.array([pin.rpy.rpyToMatrix(*a) for a in rpy])
    return p, R


def main(n):
    robot = kp.load_robot("docking_pus")
    cl = robot.closed_loop()
    geo = PUSGeometry.from_closed_loop(cl)
    p, R = trajectory(n)
    t = time.perf_counter()
    qa = geo.inverse(p, R)
    t_ik_vec = time.perf_counter() - t
    t = time.perf_counter()
    for i in range(min(n, 2000)):
        geo.inverse(p[i], R[i])
    t_ik_one = (time.perf_counter() - t) / min(n, 2000)
    pf = cl.model.getFrameId("platform", pin.FrameType.BODY)
    data = cl.model.createData()
    worst = 0.0
    t = time.perf_counter()
    for i in range(n):
        cl.solve(qa[i])
    t_fk = time.perf_counter() - t
    for i in range(0, n, max(1, n // 200)):  # check a sample: FK(IK(pose)) = pose
        q = cl.solve(qa[i])
        pin.framesForwardKinematics(cl.model, data, q)
        worst = max(worst, np.abs(data.oMf[pf].translation - p[i]).max())
    wrist = RUSWrist()
    g, b = np.random.default_rng(0).uniform(-0.5, 0.5, (2, n))
    t = time.perf_counter()
    wrist.inverse(g, b)
    t_rus = time.perf_counter() - t
    print(f"docking_pus, {n} poses")
    print(f"  closed-loop FK (warm-started):        {1e6 * t_fk / n:8.1f} us/pose   ({t_fk:.2f} s "
          f"in all)")
    print(f"  closed-form IK, one pose per call:    {1e6 * t_ik_one:8.2f} us/pose")
    print(f"  closed-form IK, vectorized:           {1e6 * t_ik_vec / n:8.3f} us/pose   "
          f"({1e3 * t_ik_vec:.1f} ms in all)")
    print(f"  FK(IK(pose)) position error (sample): {worst:.2e} m")
    print(f"RUS wrist closed-form IK, vectorized:   {1e6 * t_rus / n:8.3f} us/pose")


def _median_time(fn, repeat):
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))


def calibration(n_poses=100, repeat=3):
    noise = (20e-6, np.deg2rad(0.005))
    print(f"\ncalibrate(params='physical'), {n_poses} poses, median of {repeat}")
    rows = []
    for name, link, residuals in (("hybrid5dof", "tool", ("pose",)),
                                  ("docking_pus", "platform", ("pose", "ik"))):
        robot = kp.load_robot(name)
        sim = kp.simulate(robot, n_poses, {1: link}, params="physical", noise=noise,
                          draw="uniform", seed=0)
        for res in residuals:
            out = {}

            def run(out=out, robot=robot, sim=sim, res=res):  # (called in this iteration)
                out["r"] = kp.calibrate(robot, sim.measurements, params="physical", residual=res)
            t = _median_time(run, repeat)
            r = out["r"]
            print(f"  {name:12s} {res:5s} residuals: {t:7.3f} s  "
                  f"({r.totals['residual_evaluations']} "
                  f"evaluations, train RMS "
                  f"{1e3 * r.metrics['calibrated'].train['position_m']['norm']['rms']:.4f} mm)")
        if name == "docking_pus":
            per = {}
            for res in ("pose", "ik"):
                prob = kp.build_problem(robot, sim.measurements, "physical", residual=res)
                x = np.zeros(prob.n)
                prob.residuals(x)  # warm (ik: its weights)
                per[res] = _median_time(partial(prob.residuals, x), 5 * repeat) / n_poses
            rows.append(per)
    per = rows[0]
    print(f"  docking_pus residual + Jacobian per pose: closure {1e6 * per['pose']:.1f} us, "
          f"IK {1e6 * per['ik']:.1f} us: IK {per['pose'] / per['ik']:.1f}x faster (target >= 10x)")


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    main(int(args[0]) if args else 10000)
    if "--fk-only" not in sys.argv:
        calibration()
