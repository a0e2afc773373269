"""The robot zoo: does calibration reach the noise floor on every robot, not only the tested ones?

For each robot (every fixed-base arm example-robot-data ships that loads, and the serial
robots of robots/), each error model and each sensor set-up:

- the truth is written with **plain Pinocchio**, independent of kincal_pin's error models:
  every joint placement M_j <- M_j exp6(xi_j), xi_j ~ N(0, 1 mm, 0.1 deg) per component, a
  random sensor-to-base transform and marker placements (~0.1 m from the link);
- measurements = the true marker poses (``framesForwardKinematics`` on the perturbed model)
  at configurations uniform within the joint limits, plus noise 50 um / 0.01 deg;
- kincal_pin calibrates the training set (100 poses) and predicts the validation set (100
  other poses); the **noise floor** is the true model on the same validation data (the RMS
  of the noise drawn), so the ratio held-out / floor is 1.00 for a perfect calibration.

Models: auto (the default: the cross-validated choice), full, dh, mdh, offsets, shrunk.
Set-ups: one pose marker (position + orientation), three position markers. Printed per case:
held-out position RMS [mm], its floor, the ratio (and the orientation ratio for pose markers),
the solver's verdict, whether a correction is beyond the plausible range, the calibrated
model's largest own uncertainty at a held-out pose in noise sigmas (``unc``; above 1 the
training poses leave that pose open: ``validation_extrapolates``), residual evaluations,
time. Models that cannot represent the truth (offsets, dh on a robot whose placements DH
cannot express) are expected above 1.10: the table says which model spans the truth.

    python benchmarks/bench_zoo.py               # the whole zoo (about 10-20 minutes)
    python benchmarks/bench_zoo.py --quick       # every robot, the default model, 80 poses
    python benchmarks/bench_zoo.py --robots xarm7 --models full mdh
    python benchmarks/bench_zoo.py --robots hybrid5dof --models full --design planned
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

import kincal_pin as kp
from kincal_pin.measurements.dataset import from_arrays

# the tests' independent oracle writes a closed-loop robot's truth (its description with every
# joint origin and loop frame perturbed): one implementation for both
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[1] / "tests"))
from oracle import perturbed_urdf  # noqa: E402

#: fixed-base arms of example-robot-data 5.0.0 (each loads; mobile, legged, floating and
#: multi-arm robots are left out: their "arm" is a choice of ours, not the description's;
#: "ur3" loads the UR5's description in 5.0.0, and the *_limited / *_gripper variants the
#: same chains)
ERD_ARMS = ["ur5", "ur10", "panda", "kinova", "xarm7", "z1", "talos_arm",
            "bravo7_no_ee", "so100", "so101", "finger_edu", "double_pendulum", "asr_twodof"]
OURS = ["cmm3dof", "hybrid5dof", "docking_pus"]
#: descriptions as people write them by hand: xarm7 with its 1.5708 angles written 1.57
#: (8e-4 rad off pi/2: near-duplicate parameters, conditions of 4e3-1.2e5)
ROUNDED = ["xarm7_rounded"]
MODELS = ["auto", "full", "dh", "mdh", "offsets", "shrunk"]
#: models that can represent the truth (every joint placement moved in all six directions);
#: dh cannot where consecutive axes are parallel, offsets never: their ratios are not held to
#: the floor, and the table says so
SPANS_TRUTH = {"auto", "full", "mdh", "shrunk"}
#: (robot, model) pairs that span the truth but are not held to the floor, and why:
#: hybrid5dof's full model is unregularized least squares on the base set chosen at nominal.
#: Its pose marker's bias (the kept parameters carried the dropped ones' effects far past the
#: truth's size, 1.14x in orientation) is gone with the minimum-norm representation (1.08x;
#: parameters/representation.py); with three markers a crank zero / leg length pair at
#: -0.988 correlation makes the figure a matter of the draw (1.31 in draw 0, 1.02-1.07 in
#: others): in draw 0 one held-out pose has an own uncertainty of 2.85 noise sigmas (the
#: training poses' at most 1.36, left out of the fit) and the result says so
#: (``validation_extrapolates``); planned training poses (``--design planned``) remove that
#: variance (1.02-1.04 in draws 0-3); README, "hybrid5dof"
NOT_HELD = {("hybrid5dof", "full")}
SETUPS = ["pose", "3pos"]
DESIGNS = ["random", "planned"]
#: candidates the planned design chooses from
PLAN_CANDIDATES = 2000
NOISE = (50e-6, np.deg2rad(0.01))
ERRORS = (1e-3, np.deg2rad(0.1))


@dataclass
class Case:
    robot: str
    model: str
    setup: str
    n_train: int = 100
    n_val: int = 100
    seed: int = 0
    #: the training poses: "random" (uniform within the limits, as the validation poses) or
    #: "planned" (kincal_pin's D-optimal plan for the full model, from PLAN_CANDIDATES
    #: random candidates, before anything is measured: identity sensor and marker frames);
    #: the truth, the validation poses and every noise draw are the same for both
    design: str = "random"


#: marker links where the last moving joint is not the arm's (a gripper's finger)
TIPS = {"panda": "panda_link8", "hybrid5dof": "tool", "docking_pus": "platform"}


def tip_link(robot) -> str:
    """The link the last moving joint carries (its child body), as a marker's link."""
    if TIPS.get(robot.name):
        return TIPS[robot.name]
    model = robot.model
    last = max(range(1, model.njoints), key=lambda j: (model.joints[j].nq > 0, j))
    for f in model.frames:
        if f.type == pin.FrameType.BODY and f.parentJoint == last:
            return f.name
    raise RuntimeError(f"{robot.name}: no body frame on joint {model.names[last]}")


def truth_model(model: pin.Model, rng) -> pin.Model:
    """The true robot: every joint placement moved by exp6 of a random twist (plain
    Pinocchio; no kincal_pin code involved)."""
    true = pin.Model(model)
    for j in range(1, model.njoints):
        xi = np.concatenate([rng.normal(0, ERRORS[0], 3), rng.normal(0, ERRORS[1], 3)])
        true.jointPlacements[j] = model.jointPlacements[j] * pin.exp6(xi)
    return true


#: hybrid5dof's loops are planar parallelograms: turned out of their plane by 0.1 deg a 4R loop
#: is a spatial one, rigid unless Bennett's conditions hold, and the truth does not close
#: (residuals 7e-6 to 3e-4 on the path from the reference); its truth is 1/20 of the others'
#: (0.05 mm / 0.005 deg, as tests/test_closed_loop_calibration.py's oracle)
ERROR_SCALE = {"hybrid5dof": 0.05}


def closed_truth(robot, rng, tmp):
    """(true robot, its closed-loop model) from the perturbed description."""
    import os
    path = os.path.join(tmp, f"{robot.name}_true.urdf")
    with open(path, "w") as fh:
        scale = ERROR_SCALE.get(robot.name, 1.0)
        fh.write(perturbed_urdf(robot.urdf_xml, rng, mm=scale * ERRORS[0] * 1e3,
                                deg=scale * np.rad2deg(ERRORS[1]), loop_frames=True))
    true = kp.load_robot(path)
    return true, true.closed_loop()


def configurations(robot, n, rng) -> np.ndarray:
    if robot.loops:  # actuated values at which the loops close, clear of singularities
        from kincal_pin.simulate import sample_closed_configurations
        return sample_closed_configurations(robot, n, rng)
    lo, hi = robot.joint_limits()
    span = hi - lo
    return rng.uniform(lo + 0.05 * span, hi - 0.05 * span, size=(n, len(lo)))


def planned_configurations(robot, n, markers, orientation, seed) -> np.ndarray:
    """n training readings chosen by kincal_pin's planner (D-optimal for the full model,
    nominal geometry, identity sensor and marker frames: what is known before measuring)."""
    from kincal_pin.planning import plan
    return plan(robot, n, markers, params="full", candidates=PLAN_CANDIDATES,
                orientation=orientation, seed=seed, collisions=False).q


def measure(robot, true_model, q_read, link, base, placements, orientation, rng, closure=None):
    """Marker poses of the true robot at the readings, with noise; and the noise drawn.
    ``closure``: the true robot's closed loop (readings are then actuated values)."""
    data = true_model.createData()
    fid = true_model.getFrameId(link)
    out, noise = {}, {}
    for k, M in placements.items():
        P, R, dP, dR = [], [], [], []
        for qr in q_read:
            q = closure.solve(qr) if closure is not None else robot.configuration(qr)
            pin.framesForwardKinematics(true_model, data, q)
            T = base * data.oMf[fid] * M
            e = rng.normal(0, NOISE[0], 3)
            P.append(T.translation + e)
            dP.append(e)
            if orientation:
                w = rng.normal(0, NOISE[1], 3)
                R.append(T.rotation @ pin.exp3(w))
                dR.append(w)
        spec = {"frame": link, "position": np.array(P)}
        if orientation:
            spec["rotation"] = np.array(R)
        out[k] = spec
        noise[k] = (np.array(dP), np.array(dR) if orientation else None)
    return out, noise


def _rms_norm(v):
    return float(np.sqrt(np.mean(np.sum(np.square(v), axis=1))))


def load(name: str):
    """A zoo robot by name: a registry or example-robot-data name, or one of ``ROUNDED``."""
    if name not in ROUNDED:
        return kp.load_robot(name)
    import os
    import re
    import tempfile
    xml = kp.load_robot(name.removesuffix("_rounded")).urdf_xml
    xml = xml.decode() if isinstance(xml, bytes) else xml
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, f"{name}.urdf")
        with open(path, "w") as fh:
            fh.write(re.sub(r"1\.5708\d*", "1.57", xml))
        return kp.load_robot(path)


def run(case: Case, robots: dict) -> dict:
    robot = robots.get(case.robot) or robots.setdefault(case.robot, load(case.robot))
    rng = np.random.default_rng(case.seed)
    link = tip_link(robot)
    closure = None
    if robot.loops:
        import tempfile
        with tempfile.TemporaryDirectory() as tmp:
            _, closure = closed_truth(robot, rng, tmp)
        true = closure.model
    else:
        true = truth_model(robot.model, rng)
    base = pin.SE3(pin.exp3(rng.normal(size=3)), rng.uniform(-1.5, 1.5, 3))
    orientation = case.setup == "pose"
    ks = [1] if orientation else [1, 2, 3]
    placements = {k: pin.SE3(pin.exp3(rng.normal(size=3)) if orientation else np.eye(3),
                             rng.uniform(-0.1, 0.1, 3)) for k in ks}
    q_tr = configurations(robot, case.n_train, rng)  # (drawn in both designs: the same rng after)
    q_va = configurations(robot, case.n_val, rng)
    if case.design == "planned":
        q_tr = planned_configurations(robot, case.n_train, {k: link for k in ks}, orientation,
                                      case.seed)
    elif case.design != "random":
        raise ValueError(f"design {case.design!r}: choose one of {', '.join(DESIGNS)}")
    m_tr, _ = measure(robot, true, q_tr, link, base, placements, orientation, rng, closure)
    m_va, noise_va = measure(robot, true, q_va, link, base, placements, orientation, rng, closure)
    train = from_arrays(robot.reading_names, q_tr, m_tr)
    val = from_arrays(robot.reading_names, q_va, m_va)
    t0 = time.perf_counter()
    # the shrunk model's prior is the tolerance the errors were drawn with (the default,
    # 1 mm / 0.1 deg, = ERRORS, but for hybrid5dof's twentieth); auto keeps its default base
    # and chooses the width by its folds
    scale = ERROR_SCALE.get(case.robot, 1.0)
    kw = {"prior": (scale * ERRORS[0], scale * ERRORS[1])} if case.model == "shrunk" else {}
    res = kp.calibrate(robot, train, params=case.model, validation=val, **kw)
    wall = time.perf_counter() - t0
    cal = res.metrics["calibrated"].validation
    held = cal["position_m"]["norm"]["rms"]
    floor = _rms_norm(np.vstack([noise_va[k][0] for k in ks]))
    row = {"robot": case.robot, "model": case.model, "chosen": res.params, "setup": case.setup,
           "design": case.design,
           "dof": len(robot.reading_names), "held_mm": held * 1e3, "floor_mm": floor * 1e3,
           "ratio": held / floor, "ratio_o": None,
           "converged": res.fit.solution.converged, "message": res.fit.solution.message,
           "implausible": any(d.code == "implausible_correction" for d in res.diagnostics),
           "evaluations": res.totals.get("residual_evaluations"),
           "final_nfev": res.fit.solution.nfev,
           "wall_s": wall, "condition": res.fit.identifiability.condition_number,
           "rank": res.fit.identifiability.rank,
           # a correctly specified least-squares fit of p parameters to m residuals predicts
           # new data with mean square sigma^2 (1 + p / m): the ratio a perfect solver expects
           "expected": float(np.sqrt(1 + res.fit.identifiability.rank
                                     / res.fit.problem.n_residuals))}
    # the calibrated model's own uncertainty at the held-out poses [noise sigmas]: above 1
    # where the training poses do not determine it (diagnostic validation_extrapolates)
    u = res.metrics["calibrated"].validation_uncertainty
    row["u_max"] = max(u) if u else float("nan")
    if orientation and cal.get("orientation_rad"):
        floor_o = _rms_norm(noise_va[1][1])
        row["ratio_o"] = cal["orientation_rad"]["norm"]["rms"] / floor_o
    return row


def table(rows) -> str:
    head = (f"{'robot':14s} {'dof':>3s} {'model':14s} {'setup':5s} {'held mm':>8s} {'floor':>7s} "
            f"{'ratio':>6s} {'rat.o':>6s} {'expect':>6s} {'rank':>4s} {'cond':>8s} {'conv':>4s} "
            f"{'impl':>4s} {'unc':>5s} {'evals':>6s} "
            f"{'final':>5s} {'time s':>7s}")
    out = [head, "-" * len(head)]
    for r in rows:
        ro = "" if r["ratio_o"] is None else f"{r['ratio_o']:.2f}"
        model = r["model"] if r["model"] == r["chosen"] else f"{r['model']}->{r['chosen']}"
        model += "" if r["model"] in SPANS_TRUTH else "*"
        out.append(f"{r['robot']:14s} {r['dof']:3d} {model:14s} {r['setup']:5s} "
                   f"{r['held_mm']:8.4f} {r['floor_mm']:7.4f} {r['ratio']:6.2f} {ro:>6s} "
                   f"{r['expected']:6.2f} {r['rank']:4d} "
                   f"{r['condition']:8.2g} {'yes' if r['converged'] else 'NO':>4s} "
                   f"{'YES' if r['implausible'] else '':>4s} {r['u_max']:5.2f} "
                   f"{r['evaluations']:6d} "
                   f"{r['final_nfev']:5d} {r['wall_s']:7.2f}")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", nargs="+", default=ERD_ARMS + ROUNDED + OURS)
    ap.add_argument("--models", nargs="+", default=MODELS)
    ap.add_argument("--setups", nargs="+", default=SETUPS)
    ap.add_argument("-n", type=int, default=100, help="training and validation poses")
    ap.add_argument("--quick", action="store_true", help="the default model, 80 poses")
    ap.add_argument("--seed", type=int, default=0,
                    help="the draw (truth, frames, poses, noise); the zoo's is 0")
    ap.add_argument("--design", choices=DESIGNS, default="random",
                    help="training poses: random (the zoo's) or planned by kincal_pin.planning "
                         "(D-optimal for the full model; validation poses, truth and noise "
                         "the same)")
    args = ap.parse_args(argv)
    if args.quick:
        args.models, args.n = ["auto"], 80
    robots: dict = {}
    rows, errors = [], []
    for name in args.robots:
        for model in args.models:
            for setup in args.setups:
                try:
                    row = run(Case(name, model, setup, args.n, args.n,
                                   seed=args.seed, design=args.design), robots)
                except Exception as exc:  # noqa: BLE001 - a model the robot cannot take
                    errors.append(f"{name} {model} {setup}: {type(exc).__name__}: "
                                  f"{' '.join(str(exc).split())[:150]}")
                    print(f"[zoo] {errors[-1]}", file=sys.stderr, flush=True)
                    continue
                rows.append(row)
                print(f"[zoo] {name} {model} {setup}: ratio {row['ratio']:.2f} "
                      f"({row['evaluations']} evaluations, {row['wall_s']:.1f} s)",
                      file=sys.stderr, flush=True)
    print(f"training poses: {args.design}"
          + (f" (D-optimal plan of {args.n} from {PLAN_CANDIDATES} candidates, full model)"
             if args.design == "planned" else " (uniform within the joint limits)"))
    print(table(rows))
    print("\n* the model cannot represent the truth (dh with parallel consecutive axes, offsets): "
          "not held to the floor")
    held = [r for r in rows if r["model"] in SPANS_TRUTH
            and (r["robot"], r["model"]) not in NOT_HELD]
    for r in rows:
        if (r["robot"], r["model"]) in NOT_HELD:
            print(f"not held (NOT_HELD): {r['robot']} {r['model']} {r['setup']}: ratio "
                  f"{r['ratio']:.3f}" + ("" if r["ratio_o"] is None else
                                         f", orientation {r['ratio_o']:.3f}"))
    if held:
        worst = max(held, key=lambda r: max(r["ratio"], r["ratio_o"] or 0))
        print(f"models that span the truth: {len(held)} cases, worst ratio "
              f"{max(worst['ratio'], worst['ratio_o'] or 0):.3f} ({worst['robot']} "
              f"{worst['model']} "
              f"{worst['setup']}); {sum(r['converged'] for r in held)} converged, "
              f"{sum(r['implausible'] for r in held)} with implausible corrections")
    if errors:
        print("\nnot run (the model does not apply):")
        print("\n".join(f"  {e}" for e in errors))
    return 0


if __name__ == "__main__":
    sys.exit(main())
