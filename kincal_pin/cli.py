"""The ``kincal`` command: thin over the Python API."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from .errors import KincalError
from .parameters import models
from .solvers.global_opt import SOLVERS

DESCRIPTION = """Model-based kinematic calibration on Pinocchio and URDF.

ROBOT is a .urdf / .xacro file, a robot of robots/ (kincal robots), or an
example-robot-data name such as ur10 or panda. Units: joints [rad], positions [m],
orientations roll-pitch-yaw [rad]."""


class _Parser(argparse.ArgumentParser):
    """argparse whose usage errors end, like every other error, in one ``kincal: error:`` line."""

    def error(self, message):
        # one line, not argparse's usage block before it: the options are one --help away
        print(f"kincal: error: {self.prog}: {message} (see {self.prog} --help)",
              file=sys.stderr)
        sys.exit(2)


#: Upper limits of the command line's counts, far above any real use: they turn a typo
#: (``-n 1000000000``) into an error at once instead of hours of work or gigabytes of memory.
#: ``KINCAL_LIMITS=off`` in the environment lifts them all, deliberately.
LIMITS = {"poses": 10**6, "samples": 10**6, "candidates": 10**6, "population": 10**4,
          "generations": 10**5, "folds": 1000, "workers": 4 * (os.cpu_count() or 1)}
LIMITS_ENV = "KINCAL_LIMITS"
LIMITS_HELP = (f"Counts are bounded (poses and -n {LIMITS['poses']:.0e}, --samples "
               f"{LIMITS['samples']:.0e}, --candidates {LIMITS['candidates']:.0e}, --population "
               f"{LIMITS['population']:.0e}, --generations {LIMITS['generations']:.0e}, --folds "
               f"{LIMITS['folds']}, --workers 4 x cores = {LIMITS['workers']}); "
               f"{LIMITS_ENV}=off lifts these limits.").replace("e+0", "e")
SEED_MAX = 2**32 - 1


def _limits_on() -> bool:
    return os.environ.get(LIMITS_ENV, "").strip().lower() != "off"


def _number(kind, low=None, strict=True, what="a number", limit=None):
    def parse(text):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {what}") from None
        if not np.isfinite(v):
            raise argparse.ArgumentTypeError(f"{text!r} is not finite")
        if low is not None and (v <= low if strict else v < low):
            raise argparse.ArgumentTypeError(f"{text!r}: must be {'>' if strict else '>='} {low}")
        if limit is not None and v > LIMITS[limit] and _limits_on():
            raise argparse.ArgumentTypeError(
                f"{text!r}: at most {LIMITS[limit]} (kincal's limit on {limit}, against typos; "
                f"{LIMITS_ENV}=off in the environment lifts it)")
        return v
    return parse


def _seed(text):
    """A random seed: a whole number 0 <= seed < 2**32 (what every generator we use takes)."""
    try:
        v = int(text)
    except ValueError:
        v = None
    if v is None or not 0 <= v <= SEED_MAX:
        raise argparse.ArgumentTypeError(f"{text!r}: a seed is a whole number from 0 to "
                                         f"{SEED_MAX} (2**32 - 1)")
    return v


def _scheduler(text):
    """serial, local or tcp://HOST:PORT, checked before any work (see parallel.check_address)."""
    from .parallel import check_address
    try:
        return check_address(text)
    except KincalError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _loopback_host(text):
    """The live viewer's address: a loopback one, by the project's policy (see view.server)."""
    from .view.server import check_host
    try:
        return check_host(text, what="address")
    except KincalError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


POSITIVE_INT = _number(int, 0, what="a whole number")
POSITIVE = _number(float, 0.0)
NONNEGATIVE = _number(float, 0.0, strict=False)


def _whole(text):
    """int of ``text``, also written as a float of a whole value (1e6, 2000.0)."""
    try:
        return int(text)
    except ValueError:
        v = float(text)  # ValueError: not a number at all
        if not (np.isfinite(v) and v == int(v)):
            raise ValueError(text) from None
        return int(v)


def _count(limit):
    return _number(_whole, 0, what="a whole number", limit=limit)


def _markers(items) -> dict[int, str]:
    out = {}
    for it in items or []:
        k, sep, link = it.partition("=")
        k, link = k.strip(), link.strip()
        if not sep or not (k.isascii() and k.isdigit()) or not link:
            raise KincalError(f"--marker {it!r}: expected K=LINK, e.g. --marker 1=tool0")
        if int(k) in out:
            raise KincalError(f"--marker {it!r}: marker {int(k)} was already given as "
                              f"{out[int(k)]!r}; give each marker once")
        out[int(k)] = link
    return out


def _xacro_args(items) -> dict:
    out = {}
    for it in items or []:
        k, sep, v = it.partition("=")
        if not sep or not k.strip():
            raise KincalError(f"--xacro-arg {it!r}: expected NAME=VALUE")
        if k.strip() in out:
            raise KincalError(f"--xacro-arg {it!r}: {k.strip()!r} given twice")
        out[k.strip()] = v
    return out


def _load(args):
    from .robot import load_robot
    return load_robot(args.robot, package_dirs=args.package_dir or (), **_xacro_args(args.xacro_arg))


def _regular_inputs(*items) -> None:
    """Refuse, before any work, an input file that is not a regular file (a pipe or a device
    would block or never end, a folder or a typo would be found only after the robot loads).
    ``items``: (option or "", path or None, what it is)."""
    from .io.files import InputFileError, require_regular_file
    for option, path, what in items:
        if path:
            try:
                require_regular_file(path, what)
            except InputFileError as exc:
                raise InputFileError(exc.path, exc.reason, option) from None


def _add_robot_args(p):
    p.add_argument("robot", metavar="ROBOT", help="URDF/xacro file, robots/ name or example-robot-data name")
    p.add_argument("--package-dir", action="append", metavar="DIR",
                   help="folder to resolve $(find pkg) and package:// against (repeatable)")
    p.add_argument("--xacro-arg", action="append", metavar="NAME=VALUE", help="xacro argument (repeatable)")


def cmd_calibrate(args) -> int:
    from .calibrate import calibrate
    from .measurements import read_csv
    from .problem import Sigmas

    from .io.files import check_outputs

    markers = _markers(args.marker)
    if not markers:
        raise KincalError("give the link of each marker: --marker 1=LINK")
    _regular_inputs(("", args.data, "CSV file"), ("--validate", args.validate, "CSV file"))
    robot = _load(args)
    for link in markers.values():
        robot.check_chain(link)
    inputs = [*robot.input_files, args.data, args.validate]
    check_outputs({"--export-urdf": args.export_urdf, "--json": args.json}, inputs, args.overwrite)
    meas = read_csv(args.data, markers, robot.joint_names)
    val = read_csv(args.validate, markers, robot.joint_names) if args.validate else None
    for m in (meas, val):
        if m is not None:
            m.payload_kg = args.payload_kg
    sig = None
    if args.sigma_position is not None or args.sigma_orientation is not None:
        sig = Sigmas(1e-3 if args.sigma_position is None else args.sigma_position,
                     1e-2 if args.sigma_orientation is None else np.deg2rad(args.sigma_orientation),
                     estimated=False)
        if args.sigma_position is None or args.sigma_orientation is None:
            print("note: only one sigma given; the other is its default (1 mm / 0.573 deg)",
                  file=sys.stderr)
    known_base = known_markers = None
    if args.base:
        known_base = _se3(_floats(args.base, 6, "--base"))
    for item in args.marker_pose or []:
        k, sep, rest = item.partition("=")
        if not sep or not (k.strip().isascii() and k.strip().isdigit()) or int(k) not in markers:
            raise KincalError(f"--marker-pose {item!r}: expected K=x,y,z[,roll,pitch,yaw] for a "
                              f"marker K given with --marker ({sorted(markers)})")
        v = _floats(rest, (3, 6), "--marker-pose")
        known_markers = {**(known_markers or {}), int(k): _se3(v + [0.0] * (6 - len(v)))}
    res = calibrate(robot, meas, params=args.params, validation=val, sigmas=sig, loss=args.loss,
                    known_base=known_base, known_markers=known_markers, cv_order=args.cv_order,
                    residual=args.residual, solver=args.solver, rule=args.rule,
                    solver_options={"population": args.population, "generations": args.generations,
                                    "seed": args.seed, "refine": not args.no_refine},
                    folds=args.folds, verbose=not args.quiet,
                    plausible=(args.plausible_mm * 1e-3, np.deg2rad(args.plausible_deg)),
                    prior=(args.prior_mm * 1e-3, np.deg2rad(args.prior_deg)))
    print(res.report())
    if args.json:
        print(f"\nwrote {res.to_json(args.json, overwrite=args.overwrite)}")
    if args.export_urdf:
        exported = res.export_urdf(args.export_urdf, overwrite=args.overwrite)
        print(f"wrote {exported.path}")
        for note in exported.notes:  # the export's own (a marker moved to its link)
            print(f"note: {note}", file=sys.stderr)
    return 0


def _simulate(robot, args, markers, seed, n, sim_truth=None):
    from .simulate import simulate
    kw = {}
    if sim_truth is not None:
        kw = dict(errors=sim_truth.truth, base=sim_truth.base, marker_placements=sim_truth.markers)
    from .parameters.base import DEFAULT_TOLERANCE
    tol = None
    if args.tolerance_mm is not None or args.tolerance_deg is not None:
        tol = (DEFAULT_TOLERANCE[0] if args.tolerance_mm is None else args.tolerance_mm * 1e-3,
               DEFAULT_TOLERANCE[1] if args.tolerance_deg is None else np.deg2rad(args.tolerance_deg))
    return simulate(robot, n, markers, params=args.params, orientation=not args.position_only,
                    tolerance=tol, draw=args.draw,
                    noise=(args.noise_mm * 1e-3, np.deg2rad(args.noise_deg)), seed=seed, **kw)


def _truth_json(sim) -> dict:
    from .result import se3_dict
    return {"params": sim.params, "errors": sim.truth, "base_in_sensor": se3_dict(sim.base),
            "marker_on_link": {str(k): se3_dict(v) for k, v in sim.markers.items()},
            "noise": {"position_m": sim.noise[0], "orientation_rad": sim.noise[1]}}


def cmd_simulate(args) -> int:
    from .io.files import atomic_write_text
    from .measurements import write_csv
    from .registry import REGISTRY

    from .io.files import check_outputs

    markers = _markers(args.marker)
    robot = _load(args)
    inputs = robot.input_files
    check_outputs({"-o": args.output, "--validation-output": args.validation_output,
                   "--truth": args.truth}, inputs, args.overwrite)
    if not markers:
        entry = REGISTRY.get(args.robot)
        markers = {1: entry.markers[0] if entry and entry.markers else robot.model.frames[-1].name}
    sim = _simulate(robot, args, markers, args.seed, args.n)
    w = dict(overwrite=args.overwrite, protect=inputs)
    print(f"wrote {write_csv(sim.measurements, args.output, **w)} "
          f"({args.n} poses, markers {markers})")
    if args.validation_output:
        val = _simulate(robot, args, markers, args.seed + 1000, args.n_validation, sim)
        print(f"wrote {write_csv(val.measurements, args.validation_output, **w)}"
              f" ({args.n_validation} poses, same truth)")
    if args.truth:
        atomic_write_text(args.truth, json.dumps(_truth_json(sim), indent=1), **w)
        print(f"wrote {args.truth}")
    return 0


def cmd_demo(args) -> int:
    """Simulate a UR10 with errors, calibrate it, report and export."""
    from .calibrate import calibrate
    from .io.files import atomic_write_text
    from .measurements import write_csv
    from .robot import load_robot
    from .simulate import simulate

    out = Path(args.out) / time.strftime("%Y%m%d-%H%M%S")
    while out.exists():
        out = out.with_name(out.name + "+")
    out.mkdir(parents=True)
    robot = load_robot(args.robot)
    markers = {1: args.link}
    print(f"[demo] robot {robot.name}: simulating {args.n} training and {args.n} validation poses "
          "(errors ~1 mm / 0.1 deg, noise 50 um / 0.01 deg)", file=sys.stderr)
    sim = simulate(robot, args.n, markers, seed=args.seed)
    val = simulate(robot, args.n, markers, seed=args.seed + 1, errors=sim.truth, base=sim.base,
                   marker_placements=sim.markers)
    write_csv(sim.measurements, out / "train.csv")
    write_csv(val.measurements, out / "validation.csv")
    atomic_write_text(out / "truth.json", json.dumps(_truth_json(sim), indent=1))
    res = calibrate(robot, sim.measurements, params="auto", validation=val.measurements,
                    verbose=True)
    print(res.report())
    res.to_json(out / "result.json")
    exported = res.export_urdf(out / f"{robot.name}_calibrated.urdf")
    for note in exported.notes:  # (the export's own: a marker moved to its link, ...)
        print(f"note: {note}", file=sys.stderr)
    (out / "report.txt").write_text(res.report() + "\n")
    from .view.report import write_report
    print("[demo] rendering the HTML report", file=sys.stderr)
    write_report(res.to_dict(), out / "report.html")
    print(f"\n[demo] wrote {out}/: train.csv validation.csv truth.json result.json report.txt "
          f"report.html {robot.name}_calibrated.urdf\n[demo] look at it: kincal view "
          f"{out}/result.json (live) or --png view.png")
    return 0


def _actuated_values(robot, text: str | None):
    """``--actuated V1,V2,...`` as numbers, one per actuated joint of the robot."""
    if text is None:
        return None
    names = robot.reading_names
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise KincalError(f"--actuated {text!r}: expected numbers separated by commas "
                          f"[rad, m], one per joint: {', '.join(names)}") from None
    if len(vals) != len(names) or not np.all(np.isfinite(vals)):
        raise KincalError(f"--actuated {text!r}: {len(vals)} value(s) for the {len(names)} "
                          f"{robot.kinematics.reading_label} {', '.join(names)}")
    for what in robot.beyond_limits(names, vals):
        print(f"warning: --actuated: {what}: the pose drawn is not one the robot can reach",
              file=sys.stderr)
    return vals


def cmd_view(args) -> int:
    """Live meshcat viewer of a result file, or a static page / PNG screenshot of it."""
    import contextlib
    import io

    from .io.files import atomic_write_bytes, atomic_write_text, check_outputs
    from .view.scene import SceneBuilder, new_visualizer, static_html, stop

    outputs = {"--static": args.static, "--png": args.png}
    check_outputs(outputs, [args.result], args.overwrite)  # before loading anything
    print(f"[view] loading {args.result}", file=sys.stderr)
    robot_only = Path(args.result).suffix.lower() != ".json"
    if robot_only:  # a robot, not a result: draw it with its loops
        from .robot import load_robot
        robot = load_robot(args.result, package_dirs=args.package_dir or ())
        inputs = robot.input_files
        q_act = _actuated_values(robot, args.actuated)
    else:
        from .view.data import ResultData
        # the result's robot reads only its own folders and the --package-dir ones: the
        # package folders a result file records are data, never trusted
        data = ResultData.from_json(args.result, package_dirs=args.package_dir or ())
        if data.ignored_package_dirs:
            print(f"note: {args.result} names the package folder(s) "
                  f"{', '.join(data.ignored_package_dirs)}; a result file cannot grant them: "
                  "pass the ones you trust with --package-dir", file=sys.stderr)
        inputs = [args.result, *data.robot.input_files]
        if args.split not in data.splits:
            raise KincalError(f"{args.result}: no {args.split!r} data in this result (it has: "
                              f"{', '.join(data.splits)})")
        n = len(data.splits[args.split]["calibrated"].problem.meas)
        if not 0 <= args.pose < n:
            raise KincalError(f"--pose {args.pose}: the {args.split} data have {n} poses "
                              f"(0 to {n - 1})")
    check_outputs(outputs, inputs, args.overwrite)
    if args.static or args.png:
        print("[view] building the scene (meshcat server on 127.0.0.1, stopped afterwards)",
              file=sys.stderr)
        with contextlib.redirect_stdout(io.StringIO()):
            if robot_only:
                from .view.scene import robot_static_html
                page = robot_static_html(robot, q_act, loops=not args.no_residuals)
            else:
                page = static_html(data, residuals=not args.no_residuals, split=args.split, pose=args.pose)
        w = dict(overwrite=args.overwrite, protect=inputs)
        if args.static:
            print(f"wrote {atomic_write_text(args.static, page, **w)}")
        if args.png:
            import tempfile

            from .view.browser import screenshot
            print("[view] rendering with headless Chromium", file=sys.stderr)
            with tempfile.TemporaryDirectory() as tmp:
                page_path = Path(tmp) / "scene.html"
                page_path.write_text(page)
                shot = screenshot(page_path, Path(tmp) / "scene.png", size=(args.width, args.height))
                atomic_write_bytes(args.png, Path(shot).read_bytes(), **w)
            print(f"wrote {args.png}")
        return 0
    import signal

    def _stop_on_signal(signum, frame):
        raise KeyboardInterrupt  # so that the finally below stops the meshcat server

    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, _stop_on_signal)
    with contextlib.redirect_stdout(io.StringIO()):
        vis = new_visualizer(args.host)
    try:
        if robot_only:
            from .view.scene import draw_robot
            print("\n".join(draw_robot(vis, robot, q_act)))
        else:
            legend = SceneBuilder(data, args.split).draw(vis, residuals=not args.no_residuals, pose=args.pose)
            print("\n".join(legend.lines()))
        print(f"meshcat viewer: {vis.url()}  (Ctrl-C to stop)", flush=True)
        try:
            while True:
                time.sleep(1)
        except KeyboardInterrupt:
            pass
    finally:
        stop(vis)
    return 0


def cmd_report(args) -> int:
    from .result_schema import load_result
    from .view.report import write_report

    d = load_result(args.result)
    print("[report] rendering plots and tables", file=sys.stderr)
    for p in write_report(d, args.output, markdown=args.markdown, overwrite=args.overwrite,
                          protect=[args.result]):
        print(f"wrote {p}")
    return 0


def cmd_sensitivity(args) -> int:
    """One-at-a-time Monte Carlo sensitivity of a marker (or, in joint space, of predicted
    actuated joints) to each parameter (seed 002 section 3, eq. 37)."""
    import json

    from .io.files import atomic_write_text, check_outputs
    from .sensitivity import sensitivity
    robot = _load(args)
    check_outputs({"--png": args.png, "--json": args.json}, list(robot.input_files),
                  args.overwrite)
    joint_space = None
    if args.measured or args.predicted:
        split = lambda v: [t.strip() for t in (v or "").split(",") if t.strip()]  # noqa: E731
        joint_space = {"measured": split(args.measured), "predicted": split(args.predicted)}
        if not joint_space["measured"] or not joint_space["predicted"] or args.marker:
            raise KincalError("the joint-space variant takes --measured J1,J2 and --predicted "
                              "A1,A2 (joints), instead of --marker")
    elif not args.marker:
        raise KincalError("sensitivity: give --marker LINK (pose variant) or --measured and "
                          "--predicted (joint-space variant)")
    say = None if args.quiet else (lambda m: print(f"[sensitivity] {m}", file=sys.stderr))
    select = [t.strip() for v in (args.select or []) for t in v.split(",") if t.strip()]
    s = sensitivity(robot, args.marker, params=args.params, samples=args.samples,
                    poses=args.poses, method=args.method, weights=tuple(args.weights),
                    select=select or None, joint_space=joint_space,
                    keep=args.keep, seed=args.seed, progress=say,
                    scheduler=None if args.scheduler == "local" else args.scheduler,
                    workers=args.workers)
    print(s.table())
    if args.json:
        print(f"wrote {atomic_write_text(args.json, json.dumps(s.to_dict(), indent=1), overwrite=args.overwrite)}")
    if args.png:
        print(f"wrote {s.plot(args.png, overwrite=args.overwrite)}")
    return 0


def cmd_plan(args) -> int:
    """Choose the poses to measure, and predict the accuracy they will give."""
    from .io.files import check_outputs
    from .planning import plan

    markers = _markers(args.marker)
    if not markers:
        raise KincalError("give the link of each marker: --marker 1=LINK")
    _regular_inputs(("--candidates-csv", args.candidates_csv, "CSV file"),
                    ("--srdf", args.srdf, "SRDF file"))
    robot = _load(args)
    cand = None
    inputs = list(robot.input_files)
    if args.candidates_csv:
        from .measurements.csv_io import read_joint_csv
        cand = read_joint_csv(args.candidates_csv, robot.reading_names)
        inputs.append(args.candidates_csv)
    json_out = str(Path(args.output).with_suffix(".json"))
    check_outputs({"-o": args.output, "companion JSON": json_out, "--curve": args.curve},
                  inputs + ([args.srdf] if args.srdf else []), args.overwrite)
    box = cone = None
    if args.box:
        v = _floats(args.box, 6, "--box")
        box = (v[:3], v[3:])
    if args.cone:
        v = _floats(args.cone, (7, 8), "--cone")
        cone = (v[:3], v[3:6], np.deg2rad(v[6]), v[7] if len(v) > 7 else None)
    from .planning import check_volume
    check_volume(box, cone, names=(f"--box {args.box!r}", f"--cone {args.cone!r}"))
    p = plan(robot, args.n, markers, params=args.params, candidates=args.candidates,
             criterion=args.criterion, noise=(args.noise_mm * 1e-3, np.deg2rad(args.noise_deg)),
             orientation=not args.position_only, candidate_q=cand,
             min_distance=args.min_distance, seed=args.seed, verbose=not args.quiet,
             collisions=not args.no_collisions, srdf=args.srdf, box=box, cone=cone)
    print(p.summary())
    print("predicted held-out position RMS [mm] against the number of poses:")
    for row in p.curve:
        f = lambda v: "-" if v is None else f"{1e3 * v:.4f}"  # noqa: E731
        print(f"  n = {row['n']:4d}: planned {f(row['planned_position_rms_m'])}, random "
              f"{f(row['random_position_rms_m'])}")
    for w in p.write(args.output, overwrite=args.overwrite, protect=inputs):
        print(f"wrote {w}")
    if args.curve:
        print(f"wrote {p.plot_curve(args.curve, overwrite=args.overwrite, protect=inputs)}")
    return 0


def _se3(v) -> "object":
    import pinocchio as pin
    return pin.SE3(pin.rpy.rpyToMatrix(*v[3:6]), np.array(v[:3]))


def _floats(text: str, count, option: str) -> list[float]:
    counts = (count,) if isinstance(count, int) else count
    try:
        v = [float(x) for x in text.split(",")]
    except ValueError:
        v = []
    if len(v) not in counts or not np.all(np.isfinite(v)):
        raise KincalError(f"{option} {text!r}: expected {' or '.join(map(str, counts))} numbers "
                          "separated by commas")
    return v


def cmd_robots(args) -> int:
    from .registry import REGISTRY
    for name, e in REGISTRY.items():
        print(f"{name:12s} {e.description}")
    print("\nplus every example-robot-data name, e.g. ur10, panda")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="kincal", description=DESCRIPTION, epilog=LIMITS_HELP,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")

    c = sub.add_parser("calibrate", help="identify geometric errors from a measurement CSV",
                       description="Identify the robot's geometric errors from DATA.csv "
                       "(joint columns [rad] named as in the URDF; x{k},y{k},z{k} [m] and "
                       "optionally phix{k},phiy{k},phiz{k} [rad] per marker k).")
    _add_robot_args(c)
    c.add_argument("data", metavar="DATA.csv")
    c.add_argument("--marker", action="append", metavar="K=LINK", help="link carrying marker K (repeatable)")
    c.add_argument("--validate", metavar="VAL.csv", help="held-out measurements for the report")
    c.add_argument("--params", default="auto", choices=["auto", *models.names()],
                   help="error model; auto = cross-validated choice (default); "
                   + "; ".join(f"{n} = {models.get(n).description}" for n in models.names()
                               if models.get(n).description))
    c.add_argument("--payload-kg", type=NONNEGATIVE, default=0.0, metavar="KG",
                   help="mass carried at the origin of the (first) marker's link while "
                   "measuring [kg]: the compliance model adds its weight to the gravity "
                   "torques (default 0)")
    c.add_argument("--solver", default="lm", choices=list(SOLVERS),
                   help="a local least-squares method by scipy's name: lm (default: "
                   "Levenberg-Marquardt, the dogleg past condition 1e4), minpack, trf, dogbox; or "
                   "a global optimizer for the final fit (ga, pso, qpso, sapso, de), searching "
                   "within the parameters' tolerances, then polished by LM (--no-refine: not)")
    c.add_argument("--population", type=_count("population"), default=40, help="global optimizers' population")
    c.add_argument("--generations", type=_count("generations"), default=100, help="global optimizers' generations")
    c.add_argument("--seed", type=_seed, default=0, help="global optimizers' random seed")
    c.add_argument("--no-refine", action="store_true",
                   help="keep the global optimizer's best point (no LM polish)")
    c.add_argument("--residual", default="auto", choices=["auto", "pose", "ik"],
                   help="pose: measured minus predicted poses (loops closed per pose); ik: "
                   "actuator values from each measured platform pose by the closed-form "
                   "inverse kinematics minus the readings (PUS platforms); auto = ik where it "
                   "applies to an explicitly chosen model")
    c.add_argument("--prior-mm", type=POSITIVE, default=1.0, metavar="MM",
                   help="prior std of length errors for shrunk [mm] (default 1)")
    c.add_argument("--prior-deg", type=POSITIVE, default=0.1, metavar="DEG",
                   help="prior std of angle errors for shrunk [deg] (default 0.1)")
    c.add_argument("--loss", default="linear", choices=["linear", "huber", "soft_l1"],
                   help="robust loss (threshold 3 sigma)")
    c.add_argument("--rule", default="1%", choices=["1%", "1se"],
                   help="model choice: 1%% (lowest held-out score, ties within 1 %% to the "
                   "fewest parameters; default) or 1se (the simplest model within one standard "
                   "error of the best)")
    c.add_argument("--cv-order", default="auto", choices=["auto", "random", "acquisition"],
                   help="model-choice folds: random, or contiguous blocks in row order "
                   "(acquisition); auto = acquisition when the CSV has a time column")
    c.add_argument("--folds", type=_number(int, 1, what="a whole number", limit="folds"),
                   help="k of k-fold CV, >= 2 (default LOO up to 30 poses, else 5)")
    c.add_argument("--sigma-position", type=POSITIVE, metavar="M", help="position noise [m] (default: estimated)")
    c.add_argument("--sigma-orientation", type=POSITIVE, metavar="DEG", help="orientation noise [deg] (default: estimated)")
    c.add_argument("--plausible-mm", type=POSITIVE, default=20.0, metavar="MM",
                   help="length corrections beyond this are flagged as implausible [mm] (default 20)")
    c.add_argument("--plausible-deg", type=POSITIVE, default=2.0, metavar="DEG",
                   help="angle corrections beyond this are flagged as implausible [deg] (default 2)")
    c.add_argument("--base", metavar="X,Y,Z,ROLL,PITCH,YAW",
                   help="known robot base in the sensor frame [m, rad]: fixed, not estimated")
    c.add_argument("--marker-pose", action="append", metavar="K=X,Y,Z[,R,P,Y]",
                   help="known placement of marker K on its link [m, rad] (repeatable)")
    c.add_argument("--export-urdf", metavar="OUT.urdf", help="write the corrected URDF")
    c.add_argument("--json", metavar="OUT.json", help="write everything as JSON")
    c.add_argument("--overwrite", action="store_true", help="replace existing output files")
    c.add_argument("--quiet", action="store_true", help="no progress messages")
    c.set_defaults(func=cmd_calibrate)

    s = sub.add_parser("simulate", help="simulate measurements of a robot with known errors")
    _add_robot_args(s)
    s.add_argument("-n", type=_count("poses"), default=100, help="number of poses (default 100)")
    s.add_argument("--marker", action="append", metavar="K=LINK", help="link carrying marker K")
    s.add_argument("-o", "--output", required=True, metavar="OUT.csv")
    s.add_argument("--validation-output", metavar="VAL.csv", help="also simulate validation poses")
    s.add_argument("--n-validation", type=_count("poses"), default=100)
    s.add_argument("--truth", metavar="TRUTH.json", help="write the injected truth")
    s.add_argument("--params", default="full", choices=models.names(geometric=True),
                   help="error model of the injected errors (physical: the robot's declared "
                   "parameters)")
    s.add_argument("--position-only", action="store_true", help="measure positions only")
    s.add_argument("--tolerance-mm", type=NONNEGATIVE, default=None,
                   help="std (or half-range, --draw uniform) of length errors [mm] (default: "
                   "each parameter's declared tolerance, else 1 mm)")
    s.add_argument("--tolerance-deg", type=NONNEGATIVE, default=None,
                   help="the same for angle errors [deg] (default: declared, else 0.1 deg)")
    s.add_argument("--draw", default="normal", choices=["normal", "uniform"],
                   help="distribution of the injected errors (default normal)")
    s.add_argument("--noise-mm", type=NONNEGATIVE, default=0.05, help="position noise std [mm]")
    s.add_argument("--noise-deg", type=NONNEGATIVE, default=0.01, help="orientation noise std [deg]")
    s.add_argument("--seed", type=_seed, default=0)
    s.add_argument("--overwrite", action="store_true")
    s.set_defaults(func=cmd_simulate)

    d = sub.add_parser("demo", help="simulate + calibrate + report + export on a bundled robot")
    d.add_argument("--robot", default="ur10")
    d.add_argument("--link", default="tool0", help="marker link (default tool0)")
    d.add_argument("-n", type=_number(int, 9, what="a whole number", limit="poses"), default=100,
                   help="poses (>= 10, default 100)")
    d.add_argument("--seed", type=_seed, default=0)
    d.add_argument("--out", default="demo_output", help="parent folder of the timestamped output")
    d.set_defaults(func=cmd_demo)

    v = sub.add_parser("view", help="view a result in meshcat (live, static HTML or PNG)",
                       description="Nominal (ghost) vs calibrated robot, measured and predicted "
                       "points, scaled residual vectors; one animation frame per pose. Without "
                       "--static/--png, starts a live viewer on 127.0.0.1 and prints its URL.")
    v.add_argument("result", metavar="RESULT.json|ROBOT",
                   help="a result file, or a robot (drawn alone, loops closed and marked)")
    v.add_argument("--actuated", metavar="V1,V2,...", help="actuated joint values for a robot [rad, m]")
    v.add_argument("--package-dir", action="append", metavar="DIR",
                   help="folder the robot may read from, besides its own (repeatable); the "
                   "package folders a result file records are not used")
    v.add_argument("--static", metavar="OUT.html", help="write a self-contained page")
    v.add_argument("--png", metavar="OUT.png", help="write a screenshot (headless Chromium)")
    v.add_argument("--split", default="train", choices=["train", "validation"])
    v.add_argument("--pose", type=_number(int, 0, strict=False, what="a whole number"), default=0,
                   help="pose shown first (0-based)")
    v.add_argument("--host", default="127.0.0.1", type=_loopback_host,
                   help="loopback address the live viewer listens on (default 127.0.0.1: "
                   "this machine only; other addresses are refused, forward the port instead: "
                   "ssh -L 7000:127.0.0.1:7000 HOST)")
    v.add_argument("--no-residuals", action="store_true",
                   help="hide the residual vectors (for a robot: the loop markers)")
    v.add_argument("--width", type=POSITIVE_INT, default=1280)
    v.add_argument("--height", type=POSITIVE_INT, default=800)
    v.add_argument("--overwrite", action="store_true")
    v.set_defaults(func=cmd_view)

    rp = sub.add_parser("report", help="write the HTML (and Markdown) report of a result")
    rp.add_argument("result", metavar="RESULT.json")
    rp.add_argument("-o", "--output", required=True, metavar="report.html")
    rp.add_argument("--markdown", metavar="report.md", help="also write Markdown (plots beside it)")
    rp.add_argument("--overwrite", action="store_true")
    rp.set_defaults(func=cmd_report)

    se = sub.add_parser("sensitivity", help="which parameters move the end effector most",
                        description="One-at-a-time Monte Carlo sensitivity (seed 002 section 3, "
                        "eq. 37). Default method 'normal' (the paper's): each parameter's error "
                        "drawn M times from N(0, (tolerance/6)^2) (tolerance declared by the "
                        "robot, else 1 mm / 0.1 deg), each draw evaluated at the same N random "
                        "configurations; the index is the largest E_pose = w_p E_p [mm] + w_o "
                        "E_o [deg] of the marker (pose variant, --marker) or the largest "
                        "joint-space error ||dq|| [rad] of the --predicted actuated joints with "
                        "the --measured joints imposed (joint-space variant: seed 002's wrist "
                        "and drive chains). Method 'uniform-levels' (the earlier reading): "
                        "errors uniform within the tolerance, 10 levels x M/10 configurations, "
                        "ranked by the largest position error. Prints the ranking and the "
                        "reduced parameter set.")
    _add_robot_args(se)
    se.add_argument("--marker", metavar="LINK", help="the link whose pose is the output (pose variant)")
    se.add_argument("--measured", metavar="J1,J2", help="joint-space variant: the tree joints a "
                    "sensor gives (e.g. wrist_beta,wrist_gamma)")
    se.add_argument("--predicted", metavar="A1,A2", help="joint-space variant: the actuated "
                    "joints the loops then predict (e.g. wrist_a_motor,wrist_b_motor)")
    se.add_argument("--method", choices=("normal", "uniform-levels"), default="normal",
                    help="normal (seed 002, default) or uniform-levels (the earlier reading)")
    se.add_argument("--params", default=None, choices=models.names(geometric=True),
                    help="the parameters studied (default: the robot's declared ones, else full)")
    se.add_argument("--select", action="append", metavar="NAME|GLOB[,...]",
                    help="study only these parameters (names or globs, e.g. 'main.*,arm.*')")
    se.add_argument("-M", "--samples", type=_count("samples"), default=1000,
                    help="draws per parameter (default 1000, as seed 002)")
    se.add_argument("-N", "--poses", type=_count("poses"), default=20,
                    help="configurations every draw is evaluated at (method normal; default 20)")
    se.add_argument("--weights", type=NONNEGATIVE, nargs=2, default=(1.0, 1.0),
                    metavar=("WP", "WO"), help="eq. 37's w_p [1/mm] and w_o [1/deg] (default 1 1)")
    se.add_argument("--keep", type=POSITIVE, default=0.1,
                    help="reduced set: effect at least this share of the largest (default 0.1)")
    se.add_argument("--seed", type=_seed, default=0)
    se.add_argument("--scheduler", default="serial", type=_scheduler, metavar="ADDRESS",
                    help="serial (this process, default), local (a Dask cluster of processes on "
                    "this machine, on 127.0.0.1) or an existing Dask scheduler's address "
                    "(tcp://host:8786); the result is the same")
    se.add_argument("--workers", type=_count("workers"), help="local cluster's workers (default: cores)")
    se.add_argument("--png", metavar="OUT.png", help="bar chart of the ranking")
    se.add_argument("--json", metavar="OUT.json")
    se.add_argument("--overwrite", action="store_true")
    se.add_argument("--quiet", action="store_true")
    se.set_defaults(func=cmd_sensitivity)

    pl = sub.add_parser("plan", help="choose the poses to measure and predict their accuracy",
                        description="Choose N configurations among candidates sampled within "
                        "the joint limits (or --candidates-csv) by an optimality criterion of "
                        "the identification Jacobian (D-optimal by default), and predict the "
                        "standard errors and the held-out RMS they will give. Writes OUT.csv "
                        "(joint columns [rad, m]) and OUT.json (the prediction).")
    _add_robot_args(pl)
    pl.add_argument("-n", type=_count("poses"), default=30, help="poses to plan (default 30)")
    pl.add_argument("--marker", action="append", metavar="K=LINK", help="link carrying marker K")
    pl.add_argument("-o", "--output", required=True, metavar="OUT.csv")
    pl.add_argument("--params", default="full", choices=models.names(geometric=True))
    pl.add_argument("--criterion", default="D", choices=["D", "A", "I", "E", "O1", "O4"])
    pl.add_argument("--candidates", type=_count("candidates"), default=5000,
                    help="candidates sampled within the limits (default 5000)")
    pl.add_argument("--candidates-csv", metavar="Q.csv", help="candidate configurations instead "
                    "(joint columns named as in the URDF)")
    pl.add_argument("--min-distance", type=NONNEGATIVE, default=0.0, metavar="RAD",
                    help="minimum joint-space distance between planned poses [rad]")
    pl.add_argument("--noise-mm", type=POSITIVE, default=0.05, help="position noise std [mm]")
    pl.add_argument("--noise-deg", type=POSITIVE, default=0.01, help="orientation noise std [deg]")
    pl.add_argument("--position-only", action="store_true", help="the sensor measures positions only")
    pl.add_argument("--no-collisions", action="store_true",
                    help="keep candidates in self-collision (default: rejected where the URDF "
                    "has collision geometry)")
    pl.add_argument("--srdf", metavar="FILE.srdf", help="disabled collision pairs")
    pl.add_argument("--box", metavar="XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX",
                    help="the sensor's working volume, a box in the robot base frame [m]")
    pl.add_argument("--cone", metavar="X,Y,Z,AX,AY,AZ,HALF_DEG[,RANGE]",
                    help="the sensor's field of view: apex, axis (base frame) [m], half angle "
                    "[deg], maximum range [m]")
    pl.add_argument("--curve", metavar="OUT.png", help="plot predicted RMS against poses")
    pl.add_argument("--seed", type=_seed, default=0)
    pl.add_argument("--quiet", action="store_true")
    pl.add_argument("--overwrite", action="store_true")
    pl.set_defaults(func=cmd_plan)

    for counted in (c, s, d, se, pl):
        counted.epilog = LIMITS_HELP
    r = sub.add_parser("robots", help="list the robots of robots/")
    r.set_defaults(func=cmd_robots)
    return ap


def _one_line(exc) -> str:
    return "; ".join(part.strip() for part in str(exc).splitlines() if part.strip())


def main(argv=None) -> int:
    """Run ``kincal``; every failure ends in one ``kincal: error:`` line and exit status 2
    (``KINCAL_DEBUG=1`` shows the traceback of an unexpected one)."""
    import os

    args = build_parser().parse_args(argv)
    from .allocator import keep_freed_memory
    keep_freed_memory()
    try:
        from .measurements import KincalWarning
        from .robot import RobotWarning
        with warnings.catch_warnings():
            warnings.simplefilter("always", KincalWarning)
            warnings.simplefilter("always", RobotWarning)
            warnings.showwarning = lambda m, c, f, l, file=None, line=None: print(
                f"warning: {m}", file=sys.stderr)
            return args.func(args)
    except KincalError as exc:
        print(f"kincal: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("kincal: error: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader of our output went away (| head): stop quietly
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 1
    except Exception as exc:  # a bug of ours, or an input nothing above checks: still one line
        if os.environ.get("KINCAL_DEBUG") == "1":
            raise
        print(f"kincal: error: unexpected {type(exc).__name__}: {_one_line(exc)} (please report it; "
              "KINCAL_DEBUG=1 shows where)", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
