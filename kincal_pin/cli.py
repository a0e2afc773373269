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

from .errors import KincalError, LoopNotClosed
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
          "generations": 10**5, "iterations": 10**5, "folds": 1000,
          "workers": 4 * (os.cpu_count() or 1)}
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
    out: dict[int, str] = {}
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
    return load_robot(args.robot, package_dirs=args.package_dir or (),
                      **_xacro_args(args.xacro_arg))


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


class _ParamsChoices:
    """calibrate's --params choices: auto and the registry's models (read when asked, so a
    registered model is offered), and also accepted: parameter names / globs."""

    def __iter__(self):
        return iter(("auto", *models.names()))

    def __contains__(self, text) -> bool:
        from .parameters.subset import is_pattern_list
        return text == "auto" or text in models.MODELS or is_pattern_list(text)


def _add_robot_args(p):
    p.add_argument("robot", metavar="ROBOT",
                   help="URDF/xacro file, robots/ name or example-robot-data name")
    p.add_argument("--package-dir", action="append", metavar="DIR",
                   help="folder to resolve $(find pkg) and package:// against (repeatable)")
    p.add_argument("--xacro-arg", action="append", metavar="NAME=VALUE",
                   help="xacro argument (repeatable)")


def _add_bag_args(p, calibrate: bool):
    """The options that read a ROS recording (``measurements/bag.py``)."""
    g = p.add_argument_group("ROS recordings (ROS 1 .bag, rosbag2 folder, .mcap, .db3)")
    if calibrate:
        g.add_argument("--bag", metavar="REC", help="read the poses from a ROS recording "
                       "instead of a CSV (with --joints and --measure)")
        g.add_argument("--validate-bag", metavar="REC", help="held-out recording for the report "
                       "(the same topics)")
    g.add_argument("--joints", default="/joint_states", metavar="TOPIC",
                   help="the sensor_msgs/JointState topic (default /joint_states)")
    g.add_argument("--measure", action="append", metavar="TOPIC:K=LINK",
                   help="marker K on LINK, measured on TOPIC (PoseStamped, TransformStamped or "
                   "PointStamped), or 'TOPIC:PARENT>CHILD:K=LINK' for a TF topic: the pose of "
                   "CHILD in PARENT (quote it: the shell reads >) (repeatable)")
    g.add_argument("--tolerance", type=POSITIVE, default=0.05, metavar="S",
                   help="largest stamp difference of a marker sample and a joint state [s] "
                   "(default 0.05)")
    g.add_argument("--still-velocity", type=POSITIVE, default=0.01, metavar="RAD_S",
                   help="a still robot's largest joint speed [rad/s, m/s] (default 0.01)")
    g.add_argument("--still-window", type=POSITIVE, default=0.5, metavar="S",
                   help="shortest still stretch that becomes a pose [s] (default 0.5)")


def _read_bag(args, robot, path=None):
    """The poses of ``args``' recording, or of ``path`` with its options (``read_bag``)."""
    from .measurements import read_bag
    return read_bag(path or args.bag, robot, args.joints, args.measure, tolerance=args.tolerance,
                    still_velocity=args.still_velocity, still_window=args.still_window)


def _bag_markers(args) -> dict[int, str]:
    """{k: link} of the --measure sources, checked before the robot loads."""
    from .measurements.bag import marker_sources
    if not args.measure:
        raise KincalError("give the source of each marker: --measure TOPIC:K=LINK (or "
                          "'TOPIC:PARENT>CHILD:K=LINK' for a TF topic)")
    return {m.index: m.link for m in marker_sources(args.measure)}


def _bag_inputs(path) -> list:
    from .measurements.bag import bag_files
    return [path, *bag_files(path)] if os.path.exists(path) else [path]


def cmd_calibrate(args) -> int:
    from .calibrate import calibrate
    from .io.files import check_outputs
    from .measurements import read_csv
    from .problem import Sigmas

    if args.joint_space is not None:  # seed 002 eq. 39: joint angles, no markers
        return _calibrate_joint_space(args)
    if (args.data is None) == (args.bag is None):
        raise KincalError("give a CSV or --bag, not both" if args.data else
                          "give the measurements: DATA.csv, or --bag REC with --measure")
    if args.validate_bag and (args.bag is None or args.validate):
        raise KincalError("--validate-bag is the held-out recording of a --bag calibration "
                          "(and not with --validate)")
    if args.bag is not None:
        if args.marker:
            raise KincalError("--marker is for a CSV; with --bag each marker's link is in its "
                              "--measure TOPIC:K=LINK")
        markers = _bag_markers(args)
    else:
        if args.measure:
            raise KincalError("--measure is for --bag; a CSV's markers are --marker K=LINK")
        markers = _markers(args.marker)
    if not markers:
        raise KincalError("give the link of each marker: --marker 1=LINK (or, for joint "
                          "angles measured by a sensor, --joint-space PREDICTED)")
    _regular_inputs(("", args.data, "CSV file"), ("--validate", args.validate, "CSV file"),
                    ("--known-frames", args.known_frames, "frames file"))
    robot = _load(args)
    for link in markers.values():
        robot.check_chain(link)
    bag = [*(_bag_inputs(args.bag) if args.bag else []),
           *(_bag_inputs(args.validate_bag) if args.validate_bag else [])]
    inputs = [*robot.input_files, args.data, args.validate, args.known_frames, *bag]
    check_outputs({"--export-urdf": args.export_urdf, "--export-yaml": args.export_yaml,
                   "--export-xacro": args.export_xacro, "--json": args.json}, inputs,
                  args.overwrite)
    if args.export_xacro:  # before the work: a robot without a xacro has none to correct
        from .export.xacro_source import source_xacro
        source_xacro(robot)
    meas = _read_bag(args, robot).measurements if args.bag else \
        read_csv(args.data, markers, robot.joint_names)
    val = read_csv(args.validate, markers, robot.joint_names) if args.validate else None
    if args.validate_bag:
        val = _read_bag(args, robot, args.validate_bag).measurements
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
    known_base, known_markers = _known_frames(args, markers)
    res = calibrate(robot, meas, params=args.params, validation=val, sigmas=sig, loss=args.loss,
                    known_base=known_base, known_markers=known_markers, cv_order=args.cv_order,
                    residual=args.residual, solver=args.solver, rule=args.rule,
                    solver_options={"population": args.population, "generations": args.generations,
                                    "seed": args.seed, "refine": not args.no_refine},
                    folds=args.folds, verbose=not args.quiet,
                    plausible=(args.plausible_mm * 1e-3, np.deg2rad(args.plausible_deg)),
                    prior=(args.prior_mm * 1e-3, np.deg2rad(args.prior_deg)),
                    only=args.only, exclude=args.exclude)
    return _print_and_write(res, args)


def _print_and_write(res, args) -> int:
    """The report on stdout, then --json and --export-urdf (a result of calibrate or of
    separate)."""
    print(res.report())
    if args.json:
        print(f"\nwrote {res.to_json(args.json, overwrite=args.overwrite)}")
    if args.export_urdf:
        exported = res.export_urdf(args.export_urdf, overwrite=args.overwrite)
        print(f"wrote {exported.path}")
        for note in exported.notes:  # the export's own (a marker moved to its link)
            print(f"note: {note}", file=sys.stderr)
    if getattr(args, "export_yaml", None):
        print(f"wrote {res.export_origins_yaml(args.export_yaml, overwrite=args.overwrite)}")
    if getattr(args, "export_xacro", None):
        exported = res.export_xacro(args.export_xacro, overwrite=args.overwrite)
        print(f"wrote {exported.path} ({len(exported.written)} joint origin(s) written back, "
              f"{len(exported.not_written)} could not be)")
        for note in exported.notes:  # which could not, and why
            print(f"note: {note}", file=sys.stderr)
    return 0


def _known_frames(args, markers: dict) -> tuple:
    """(known base or None, {k: known marker placement} or None) from ``--base``,
    ``--marker-pose`` and ``--known-frames`` (a frame given twice is an error)."""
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
    if args.known_frames:
        from .io.frames_file import read_frames
        frames = read_frames(args.known_frames)
        if frames.base is not None:
            if known_base is not None:
                raise KincalError(f"--known-frames {args.known_frames}: it gives the base, and "
                                  "so does --base: give it once")
            known_base = frames.base
        for k, M in frames.markers.items():
            if k not in markers:
                raise KincalError(f"--known-frames {args.known_frames}: marker {k} is not one "
                                  f"given with --marker ({sorted(markers)})")
            if k in (known_markers or {}):
                raise KincalError(f"--known-frames {args.known_frames}: marker {k} is also "
                                  "given by --marker-pose: give it once")
            known_markers = {**(known_markers or {}), k: M}
    return known_base, known_markers


def _calibrate_joint_space(args) -> int:
    """``kincal calibrate --joint-space``: seed 002 eq. 39 from measured joint angles."""
    from .io.files import check_outputs
    from .joint_space_calibration import calibrate_joint_space, read_joint_space_csv
    for option in ("marker", "base", "marker_pose", "known_frames"):
        if getattr(args, option):
            raise KincalError(f"--{option.replace('_', '-')}: joint-space identification has "
                              "no markers or frames (the CSV gives joint values)")
    _regular_inputs(("", args.data, "CSV file"), ("--validate", args.validate, "CSV file"))
    robot = _load(args)
    predicted = [p.strip() for p in args.joint_space.split(",") if p.strip()]
    inputs = [*robot.input_files, args.data, args.validate]
    check_outputs({"--json": args.json}, inputs, args.overwrite)
    if args.export_urdf:
        raise KincalError("--export-urdf: not for a joint-space identification yet (its "
                          "parameters are in the --json result)")
    data = read_joint_space_csv(args.data, robot)
    val = read_joint_space_csv(args.validate, robot) if args.validate else None
    sigma = args.sigma_reading if args.sigma_reading is not None else np.deg2rad(0.01)
    res = calibrate_joint_space(robot, data, predicted, params=args.params, sigma=sigma,
                                poly=args.poly, validation=val, only=args.only,
                                exclude=args.exclude)
    print(res.report())
    if args.json:
        print(f"\nwrote {res.to_json(args.json, overwrite=args.overwrite, protect=inputs[-2:])}")
    return 0


def cmd_bag2csv(args) -> int:
    """A ROS recording's poses written as our CSV (the rest of the pipeline unchanged)."""
    from .io.files import check_outputs
    from .measurements import write_csv

    _bag_markers(args)
    robot = _load(args)
    check_outputs({"-o": args.output}, [*robot.input_files, *_bag_inputs(args.bag)],
                  args.overwrite)
    poses = _read_bag(args, robot)
    for note in poses.measurements.notes:
        print(f"note: {note}", file=sys.stderr)
    out = write_csv(poses.measurements, args.output, overwrite=args.overwrite,
                    protect=_bag_inputs(args.bag), extra=poses.columns())
    print(f"wrote {out} ({len(poses.measurements)} poses)")
    return 0


def _add_joint_space_args(c) -> None:
    """calibrate's joint-space identification (seed 002 eq. 39): --joint-space, --poly."""
    c.add_argument("--joint-space", metavar="J1,J2", help="identify in joint space from "
                   "measured joint angles: DATA.csv has the readings of every actuated joint and "
                   "the sensed joints' values (columns named as the joints [rad, m]); the loops "
                   "predict these readings (as many as sensed joints) with the others imposed; "
                   "no --marker (see README: joint-space identification)")
    c.add_argument("--poly", type=int, choices=[0, 1, 2, 3], default=None,
                   help="--joint-space: a polynomial reading error of this degree per predicted "
                   "joint (seed 002's zero calibration 0, 1st and 2nd order fits)")
    c.add_argument("--sigma-reading", type=POSITIVE, metavar="RAD",
                   help="--joint-space: noise of a predicted reading [rad or m] (default 0.01 "
                   "deg; only the standard errors' scale)")


def _add_subset_args(c) -> None:
    """calibrate's parameter subsets (ablations): --only, --exclude."""
    c.add_argument("--only", metavar="GLOBS",
                   help="estimate only the model's parameters matching these names / globs, "
                   "comma-separated (e.g. 'joint[1-3].*'); the others held at nominal")
    c.add_argument("--exclude", metavar="GLOBS",
                   help="hold the parameters matching these names / globs at nominal (e.g. "
                   "'*.rz'); a glob matching no parameter is an error listing the names")


def _add_known_frames_args(c) -> None:
    """calibrate's registered frames: --base, --marker-pose, --known-frames."""
    c.add_argument("--base", metavar="X,Y,Z,ROLL,PITCH,YAW",
                   help="known robot base in the sensor frame [m, rad]: fixed, not estimated")
    c.add_argument("--marker-pose", action="append", metavar="K=X,Y,Z[,R,P,Y]",
                   help="known placement of marker K on its link [m, rad] (repeatable)")
    c.add_argument("--known-frames", metavar="FRAMES.yaml",
                   help="registered frames, fixed, not estimated: a YAML file with base "
                   "and/or markers (xyz_m, rpy_rad or rpy_deg, or matrix), or a result / "
                   "truth JSON (see README: registered frames)")


def cmd_separate(args) -> int:
    """Seed 004's two-group identification of a platform on PUS legs."""
    from .io.files import check_outputs
    from .measurements import read_csv
    from .separation import check_robot, read_rails, separate

    _regular_inputs(("", args.data, "CSV file"), ("--rails", args.rails, "CSV file"),
                    ("--validate", args.validate, "CSV file"),
                    ("--known-frames", args.known_frames, "frames file"))
    robot = _load(args)
    link = check_robot(robot)  # before reading any data: a robot without PUS legs is refused
    markers = _markers(args.marker) or {1: link}
    inputs = [*robot.input_files, args.data, args.rails, args.validate, args.known_frames]
    check_outputs({"--export-urdf": args.export_urdf, "--json": args.json}, inputs, args.overwrite)
    known_base, known_markers = _known_frames(args, markers)
    sig = None
    if args.sigma_position is not None or args.sigma_orientation is not None:
        if args.sigma_position is None or args.sigma_orientation is None:
            raise KincalError("give both --sigma-position [m] and --sigma-orientation [deg] "
                              "(the pose noise) or neither")
        from .problem import Sigmas
        sig = Sigmas(args.sigma_position, np.deg2rad(args.sigma_orientation), estimated=False)
    meas = read_csv(args.data, markers, robot.joint_names)
    val = read_csv(args.validate, markers, robot.joint_names) if args.validate else None
    rails = read_rails(args.rails, list(robot.reading_names))
    k = meas.markers[0].index
    sep = separate(robot, meas, rails, params=args.params, weighting=args.weighting,
                   sigmas=sig, known_base=known_base,
                   known_marker=(known_markers or {}).get(k), validation=val,
                   compare=args.compare, only=args.only, exclude=args.exclude)
    return _print_and_write(sep, args)


def _add_separate_parser(sub) -> None:
    """``kincal separate``: its own subparser (seed 004's parameter separation)."""
    from .separation import RAIL_COLUMNS, WEIGHTINGS
    sp = sub.add_parser(
        "separate", help="two-group identification of a platform on PUS legs (seed 004)",
        description="Seed 004's parameter separation. Group 1, the rail directions, from line "
        "fits of a target on each slider (RAILS.csv: per rail joint J the columns "
        + ", ".join(c.format("J") for c in RAIL_COLUMNS) + " [m], sensor frame, one row per "
        "slider position); Group 2, every other parameter, by iterative linearized least "
        "squares on the actuator-space residual of the closed-form inverse kinematics from "
        "the platform poses of DATA.csv (x1, y1, z1 [m], phix1, phiy1, phiz1 [rad] and the "
        "rail readings [m]). The frames are registered, not estimated: --base / "
        "--known-frames (default identity: the data in the base frame).")
    _add_robot_args(sp)
    sp.add_argument("data", metavar="DATA.csv")
    sp.add_argument("--rails", required=True, metavar="RAILS.csv",
                    help="the line-fit points of each rail's slider")
    sp.add_argument("--marker", action="append", metavar="K=LINK",
                    help="the platform marker (default 1=the platform link)")
    sp.add_argument("--validate", metavar="VAL.csv", help="held-out poses for the figures")
    sp.add_argument("--params", default="physical", choices=models.names(ik=True),
                    help="error model with the legs' PUS geometry (default physical: the "
                    "robot's declared parameters)")
    sp.add_argument("--weighting", default="unweighted", choices=list(WEIGHTINGS),
                    help="Group 2's residuals: unweighted (each leg's own actuator equations "
                    "[m], chain by chain; default, the paper's) or weighted (whitened by the "
                    "pose noise --sigma-position/--sigma-orientation: the legs of a pose "
                    "coupled, Group 2 as one problem)")
    sp.add_argument("--compare", action="store_true",
                    help="also identify every parameter in one shot, same poses, same weighting")
    sp.add_argument("--sigma-position", type=POSITIVE, metavar="M", help="pose noise, position [m]")
    sp.add_argument("--sigma-orientation", type=POSITIVE, metavar="DEG",
                    help="pose noise, orientation [deg]")
    _add_subset_args(sp)
    _add_known_frames_args(sp)
    sp.add_argument("--export-urdf", metavar="OUT.urdf", help="write the corrected URDF")
    sp.add_argument("--json", metavar="OUT.json", help="write the result as JSON")
    sp.add_argument("--overwrite", action="store_true", help="replace existing output files")
    sp.set_defaults(func=cmd_separate)


def _simulate(robot, args, markers, seed, n, sim_truth=None):
    from .simulate import simulate
    kw = {}
    if sim_truth is not None:
        kw = dict(errors=sim_truth.truth, base=sim_truth.base, marker_placements=sim_truth.markers)
    from .parameters.base import DEFAULT_TOLERANCE
    tol = None
    if args.tolerance_mm is not None or args.tolerance_deg is not None:
        tol = (DEFAULT_TOLERANCE[0] if args.tolerance_mm is None else args.tolerance_mm * 1e-3,
               DEFAULT_TOLERANCE[1] if args.tolerance_deg is None
               else np.deg2rad(args.tolerance_deg))
    return simulate(robot, n, markers, params=args.params, orientation=not args.position_only,
                    tolerance=tol, draw=args.draw,
                    noise=(args.noise_mm * 1e-3, np.deg2rad(args.noise_deg)), seed=seed, **kw)


def _truth_json(sim) -> dict:
    from .simulate import truth_dict
    return truth_dict(sim)


def _simulate_attained(args, robot, markers) -> int:
    """``kincal simulate --commands``: the true robot of a truth file moved to joint commands,
    repeats measured (the confirmatory experiment's attained poses)."""
    from .io.files import check_outputs
    from .simulate import load_truth, simulate_attained
    from .verification import read_commands, write_pose_table
    for opt, given in (("--truth", args.truth), ("--validation-output", args.validation_output)):
        if given:
            raise KincalError(f"{opt}: not with --commands (the truth is read from "
                              "--from-truth; the attained poses go to -o)")
    if not args.from_truth:
        raise KincalError("--commands needs --from-truth TRUTH.json: the true robot "
                          "(written by kincal simulate --truth)")
    _regular_inputs(("--commands", args.commands, "CSV file"),
                    ("--from-truth", args.from_truth, "truth file"))
    inputs = [*robot.input_files, args.commands, args.from_truth]
    check_outputs({"-o": args.output}, inputs, args.overwrite)
    truth = load_truth(args.from_truth, robot, markers)
    # the instrument of the calibration measures the attained poses unless told otherwise
    if args.noise_mm is None:
        args.noise_mm = truth.noise[0] * 1e3
    if args.noise_deg is None:
        args.noise_deg = float(np.rad2deg(truth.noise[1]))
    ids, q = read_commands(args.commands, robot.reading_names, robot.name)
    for what in robot.beyond_limits(robot.reading_names, q.min(axis=0)) + \
            robot.beyond_limits(robot.reading_names, q.max(axis=0)):
        print(f"warning: --commands: {what}", file=sys.stderr)
    table = simulate_attained(robot, q, truth, ids, repeats=args.repeats,
                              repeatability=(np.deg2rad(args.repeatability_deg),
                                             args.repeatability_mm * 1e-3),
                              noise=(args.noise_mm * 1e-3, np.deg2rad(args.noise_deg)),
                              orientation=not args.position_only, seed=args.seed)
    out = write_pose_table(table, args.output, overwrite=args.overwrite, protect=inputs)
    print(f"wrote {out} ({len(ids)} poses x {args.repeats} repeats, marker {min(markers)} on "
          f"{markers[min(markers)]}; repeatability {args.repeatability_deg:g} deg / "
          f"{args.repeatability_mm:g} mm per joint, noise {args.noise_mm:g} mm / "
          f"{args.noise_deg:g} deg)")
    return 0


def cmd_simulate(args) -> int:
    from .io.files import atomic_write_text, check_outputs
    from .measurements import write_csv
    from .registry import REGISTRY

    markers = _markers(args.marker)
    robot = _load(args)
    if args.commands:
        if not markers:
            entry = REGISTRY.get(args.robot)
            markers = {1: entry.markers[0] if entry and entry.markers
                       else robot.model.frames[-1].name}
        return _simulate_attained(args, robot, markers)
    if args.from_truth:
        raise KincalError("--from-truth: only with --commands (the attained poses of a "
                          "true robot at given joint commands)")
    args.noise_mm = 0.05 if args.noise_mm is None else args.noise_mm
    args.noise_deg = 0.01 if args.noise_deg is None else args.noise_deg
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
                page = static_html(data, residuals=not args.no_residuals, split=args.split,
                                   pose=args.pose)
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
                shot = screenshot(page_path, Path(tmp) / "scene.png",
                                  size=(args.width, args.height))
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
            legend = SceneBuilder(data, args.split).draw(vis, residuals=not args.no_residuals,
                                                         pose=args.pose)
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


def cmd_verify(args) -> int:
    """Accuracy as commanded against attained (ISO 9283), before and after compensation."""
    from .io.files import check_outputs
    from .result_schema import load_result
    from .verification import verify
    from .verification.report import output_plan, render_text, write_reports

    _regular_inputs(("", args.attained, "CSV file"), ("--targets", args.targets, "CSV file"),
                    ("--before", args.before, "CSV file"))
    inputs = [args.result, args.attained, args.targets, args.before]
    outputs = args.output or []
    check_outputs(output_plan(outputs), inputs, args.overwrite)  # before any work
    v = verify(load_result(args.result), args.targets, args.attained, args.before,
               frame=args.frame, source=args.result)
    written = write_reports(v, outputs, args.overwrite, protect=inputs)
    print(render_text(v), end="")
    for w in written:
        print(f"wrote {w}")
    return 0


def cmd_experiment(args) -> int:
    """The confirmatory experiment, simulated: calibration, compensation, attained, verify."""
    from .io.files import check_outputs
    from .verification import confirmatory_experiment
    from .verification.report import output_plan, render_text, write_reports

    robot = _load(args)
    outputs = args.output or []
    inputs = list(robot.input_files)
    check_outputs(output_plan(outputs), inputs, args.overwrite)  # before any work
    tol = None
    if args.tolerance_mm is not None or args.tolerance_deg is not None:
        from .parameters.base import DEFAULT_TOLERANCE
        tol = (DEFAULT_TOLERANCE[0] if args.tolerance_mm is None else args.tolerance_mm * 1e-3,
               DEFAULT_TOLERANCE[1] if args.tolerance_deg is None
               else np.deg2rad(args.tolerance_deg))
    e = confirmatory_experiment(
        robot, args.n, args.targets, link=args.marker, params=args.params,
        calibrate_params=args.calibrate_params, tolerance=tol, draw=args.draw,
        noise=(args.noise_mm * 1e-3, np.deg2rad(args.noise_deg)), repeats=args.repeats,
        repeatability=(np.deg2rad(args.repeatability_deg), args.repeatability_mm * 1e-3),
        target_orientation=False if args.position_only else None, seed=args.seed)
    written = write_reports(e.verification, outputs, args.overwrite, protect=inputs)
    print(render_text(e.verification), end="")
    print(e.summary())
    for w in written:
        print(f"wrote {w}")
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
    select = [t.strip() for v in (args.select or []) for t in v.split(",") if t.strip()]
    s = sensitivity(robot, args.marker, params=args.params, samples=args.samples,
                    poses=args.poses, method=args.method, weights=tuple(args.weights),
                    select=select or None, joint_space=joint_space,
                    keep=args.keep, seed=args.seed, verbose=not args.quiet,
                    scheduler=None if args.scheduler == "local" else args.scheduler,
                    workers=args.workers)
    print(s.table())
    if args.json:
        wrote = atomic_write_text(args.json, json.dumps(s.to_dict(), indent=1),
                                  overwrite=args.overwrite)
        print(f"wrote {wrote}")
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
                    ("--srdf", args.srdf, "SRDF file"), ("--targets", args.targets, "CSV file"))
    robot = _load(args)
    cand = None
    inputs = list(robot.input_files)
    at = None
    if args.targets:
        from .compensation import read_targets, solve_targets
        tg = read_targets(args.targets, robot.reading_names)
        at = solve_targets(robot, markers[min(markers)], tg)
        inputs.append(args.targets)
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
             criterion=args.criterion or ("I" if at is not None else "D"),
             noise=(args.noise_mm * 1e-3, np.deg2rad(args.noise_deg)),
             orientation=not args.position_only, candidate_q=cand,
             min_distance=args.min_distance, seed=args.seed, verbose=not args.quiet,
             collisions=not args.no_collisions, srdf=args.srdf, box=box, cone=cone,
             predict_at=at)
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


def cmd_compensate(args) -> int:
    """Compensated commands for targets (or a taught program) from a calibration result."""
    from .compensation import IKOptions, compensate, map_program, read_program, read_targets
    from .compensation.model import CalibratedTool
    from .io.files import atomic_write_text, check_outputs

    if (args.targets is None) == (args.program is None):
        raise KincalError("give a targets CSV or --program TAUGHT.csv (one of them)")
    if args.program and args.output_kind != "joints":
        raise KincalError("--program maps joint waypoints to joint waypoints: "
                          "--output-kind corrected-targets applies to targets")
    _regular_inputs(("", args.result, "result file"), ("", args.targets, "targets CSV"),
                    ("--program", args.program, "program CSV"))
    robot = _load(args) if args.robot else None
    tool = CalibratedTool.of(args.result, args.marker_index, package_dirs=args.package_dir or ())
    inputs = list(tool.robot.input_files) + [args.result, args.targets or args.program]
    if args.nominal_output and args.program:
        raise KincalError("--nominal-output: the nominal commands of targets (a taught "
                          "program's are its own waypoints)")
    check_outputs({"-o": args.output, "--nominal-output": args.nominal_output}, inputs,
                  args.overwrite)
    opts = IKOptions(max_iterations=args.max_iterations)
    seed = None if args.seed_config is None else _floats(
        args.seed_config, len(tool.robot.reading_names), "--seed-config")
    if args.program:
        W, rows = read_program(args.program, tool.robot.reading_names)
        c = map_program(tool, W, rows, frame=args.frame, options=opts, robot=robot,
                        source=args.program, predicted=not args.no_predicted)
    else:
        targets = read_targets(args.targets, tool.robot.reading_names)
        c = compensate(tool, targets, frame=args.frame, seed=seed, path=args.path,
                       options=opts, robot=robot, predicted=not args.no_predicted)
    texts = {args.output: (args.output_kind, c.csv(args.output_kind))}
    if args.nominal_output:
        texts[args.nominal_output] = ("nominal-joints", c.csv("nominal-joints"))
    print(c.summary())
    for path, (kind, text) in texts.items():  # every text rendered before the first write
        print(f"wrote {atomic_write_text(path, text, overwrite=args.overwrite, protect=inputs)}"
              f" ({kind}: {len(c)} rows)")
    return 0


def _se3(v) -> object:
    from .rotations import rpy_se3
    return rpy_se3(v[:3], v[3:6])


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
    from . import __version__
    ap.add_argument("--version", action="version", version=f"kincal {__version__}")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")

    c = sub.add_parser("calibrate", help="identify geometric errors from a measurement CSV",
                       description="Identify the robot's geometric errors from DATA.csv "
                       "(joint columns [rad] named as in the URDF; x{k},y{k},z{k} [m] and "
                       "optionally phix{k},phiy{k},phiz{k} [rad] per marker k).")
    _add_robot_args(c)
    c.add_argument("data", metavar="DATA.csv", nargs="?",
                   help="the measurement CSV (or --bag REC)")
    c.add_argument("--marker", action="append", metavar="K=LINK",
                   help="link carrying marker K (repeatable)")
    c.add_argument("--validate", metavar="VAL.csv", help="held-out measurements for the report")
    c.add_argument("--params", default="auto", choices=_ParamsChoices(), metavar="MODEL|NAMES",
                   help="error model: auto = cross-validated choice (default); "
                   + "; ".join(f"{n} = {models.get(n).description}" for n in models.names()
                               if models.get(n).description)
                   + "; or parameter names / globs, comma-separated ('joint2.tx,joint3.*'): "
                   "those of the simplest model that has them, the others held at nominal")
    _add_subset_args(c)
    _add_joint_space_args(c)
    c.add_argument("--payload-kg", type=NONNEGATIVE, default=0.0, metavar="KG",
                   help="mass carried at the origin of the (first) marker's link while "
                   "measuring [kg]: the compliance model adds its weight to the gravity "
                   "torques (default 0)")
    c.add_argument("--solver", default="lm", choices=list(SOLVERS),
                   help="a local least-squares method by scipy's name: lm (default: "
                   "Levenberg-Marquardt, the dogleg past condition 1e4), minpack, trf, dogbox; or "
                   "a global optimizer for the final fit (ga, pso, qpso, sapso, de), searching "
                   "within the parameters' tolerances, then polished by LM (--no-refine: not)")
    c.add_argument("--population", type=_count("population"), default=40,
                   help="global optimizers' population")
    c.add_argument("--generations", type=_count("generations"), default=100,
                   help="global optimizers' generations")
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
    c.add_argument("--sigma-position", type=POSITIVE, metavar="M",
                   help="position noise [m] (default: estimated)")
    c.add_argument("--sigma-orientation", type=POSITIVE, metavar="DEG",
                   help="orientation noise [deg] (default: estimated)")
    c.add_argument("--plausible-mm", type=POSITIVE, default=20.0, metavar="MM",
                   help="length corrections beyond this are flagged as implausible [mm] "
                        "(default 20)")
    c.add_argument("--plausible-deg", type=POSITIVE, default=2.0, metavar="DEG",
                   help="angle corrections beyond this are flagged as implausible [deg] "
                        "(default 2)")
    _add_known_frames_args(c)
    c.add_argument("--export-urdf", metavar="OUT.urdf", help="write the corrected URDF")
    c.add_argument("--export-yaml", metavar="OUT.yaml",
                   help="write the corrected joint origins (x y z [m], roll pitch yaw [rad], "
                        "and the delta) as YAML, for a xacro that reads its origins from a file")
    c.add_argument("--export-xacro", metavar="OUT.urdf.xacro",
                   help="write the robot's xacro with the corrections written back into the "
                        "origins and properties they came from (a note names those that "
                        "cannot be)")
    c.add_argument("--json", metavar="OUT.json", help="write everything as JSON")
    c.add_argument("--overwrite", action="store_true", help="replace existing output files")
    c.add_argument("--quiet", action="store_true", help="no progress messages")
    _add_bag_args(c, calibrate=True)
    c.set_defaults(func=cmd_calibrate)

    b2 = sub.add_parser("bag2csv", help="write the poses of a ROS recording as a measurement CSV",
                        description="One pose per still stretch of the joint states (the mean "
                        "of its samples), paired with the markers' samples by header stamp; "
                        "written in the CSV contract with the columns time_s [s], samples, "
                        "spread_q_rad and per marker spread_pos{k}_m, spread_rot{k}_rad (the "
                        "samples' spread), which the reader ignores.")
    _add_robot_args(b2)
    b2.add_argument("bag", metavar="REC", help="ROS 1 .bag, rosbag2 folder, .mcap or .db3")
    b2.add_argument("-o", "--output", required=True, metavar="OUT.csv")
    b2.add_argument("--overwrite", action="store_true")
    _add_bag_args(b2, calibrate=False)
    b2.set_defaults(func=cmd_bag2csv)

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
    s.add_argument("--noise-mm", type=NONNEGATIVE, default=None,
                   help="position noise std [mm] (default 0.05; with --commands the truth "
                   "file's)")
    s.add_argument("--noise-deg", type=NONNEGATIVE, default=None,
                   help="orientation noise std [deg] (default 0.01; with --commands the truth "
                   "file's)")
    s.add_argument("--seed", type=_seed, default=0)
    s.add_argument("--commands", metavar="COMMANDS.csv",
                   help="the confirmatory experiment: move the true robot of --from-truth to "
                   "these joint commands (one row per target, a 'pose' column and one column "
                   "per joint reading [rad, m]: actuator strokes of a closed-loop robot) and "
                   "write the attained tool poses, --repeats per pose, to -o")
    s.add_argument("--from-truth", metavar="TRUTH.json",
                   help="the true robot (a --truth file of an earlier kincal simulate)")
    s.add_argument("--repeats", type=_count("poses"), default=5,
                   help="measurements per commanded pose (default 5, as seed 004)")
    s.add_argument("--repeatability-deg", type=NONNEGATIVE, default=0.002,
                   help="std of a revolute joint's reached value about its command [deg] "
                   "(default 0.002)")
    s.add_argument("--repeatability-mm", type=NONNEGATIVE, default=0.005,
                   help="std of a prismatic joint's (an actuator stroke's) [mm] (default 0.005)")
    s.add_argument("--overwrite", action="store_true")
    s.set_defaults(func=cmd_simulate)

    ve = sub.add_parser("verify", help="accuracy as commanded against attained (ISO 9283)",
                        description="The confirmatory experiment's figures: the targets "
                        "(commanded tool poses) against the attained poses measured after "
                        "commanding them, per pose and per axis: mean error, its 3 sigma, "
                        "ISO 9283's AP (accuracy) and RP (repeatability), before (nominal "
                        "commands) and after (compensated), as seed 004's Tables III and IV. "
                        "CSV columns: pose, x_m, y_m, z_m (or _mm), optionally roll, pitch, "
                        "yaw _rad or _deg; attained rows may carry 'commands' (nominal or "
                        "compensated) and the joint commands.")
    ve.add_argument("result", metavar="RESULT.json", help="the calibration result")
    ve.add_argument("attained", metavar="ATTAINED.csv",
                    help="the attained poses (of the compensated commands, or of both with a "
                    "'commands' column)")
    ve.add_argument("--targets", required=True, metavar="TARGETS.csv",
                    help="the commanded tool poses, one row per pose id")
    ve.add_argument("--before", metavar="ATTAINED_NOMINAL.csv",
                    help="the attained poses of the nominal commands")
    ve.add_argument("--frame", default="sensor", choices=["sensor", "base"],
                    help="where the targets are given: sensor (as measured, default) or base "
                    "(the robot's base frame: attained poses mapped by the result's base)")
    ve.add_argument("-o", "--output", action="append", metavar="REPORT",
                    help="write the report; the format by suffix: .txt, .html, .md (plots "
                    "beside it), .json (repeatable)")
    ve.add_argument("--overwrite", action="store_true")
    ve.set_defaults(func=cmd_verify)

    ex = sub.add_parser("experiment", help="the confirmatory experiment, simulated end to end",
                        description="A true robot (injected errors, a random base and "
                        "marker), calibrated on -n measured poses; --targets new tool poses of "
                        "the true robot compensated on the calibrated model (and solved on the "
                        "nominal one); the true robot moved to both sets of commands, each "
                        "reached --repeats times and measured with noise; the figures as "
                        "kincal verify's (ISO 9283 AP/RP, seed 004's Tables III and IV), with "
                        "the floor the calibration's covariance and the noise predict.")
    _add_robot_args(ex)
    ex.add_argument("-n", type=_count("poses"), default=60,
                    help="calibration poses (default 60)")
    ex.add_argument("--targets", type=_count("poses"), default=100,
                    help="new targets commanded (default 100)")
    ex.add_argument("--marker", metavar="LINK", help="the tool's link (default: the robot's "
                    "registered marker, else the last frame)")
    ex.add_argument("--params", default="full", choices=models.names(geometric=True),
                    help="error model of the injected errors (default full)")
    ex.add_argument("--calibrate-params", default=None, choices=models.names(geometric=True),
                    help="the model identified (default --params)")
    ex.add_argument("--tolerance-mm", type=NONNEGATIVE, default=None,
                    help="size of length errors [mm] (as kincal simulate)")
    ex.add_argument("--tolerance-deg", type=NONNEGATIVE, default=None,
                    help="size of angle errors [deg] (as kincal simulate)")
    ex.add_argument("--draw", default="normal", choices=["normal", "uniform"])
    ex.add_argument("--noise-mm", type=NONNEGATIVE, default=0.05, help="position noise std [mm]")
    ex.add_argument("--noise-deg", type=NONNEGATIVE, default=0.01,
                    help="orientation noise std [deg]")
    ex.add_argument("--repeats", type=_count("poses"), default=5,
                    help="measurements per commanded pose (default 5, as seed 004)")
    ex.add_argument("--repeatability-deg", type=NONNEGATIVE, default=0.002,
                    help="std of a revolute joint's reached value about its command [deg]")
    ex.add_argument("--repeatability-mm", type=NONNEGATIVE, default=0.005,
                    help="std of a prismatic joint's [mm]")
    ex.add_argument("--position-only", action="store_true",
                    help="command positions only (default: poses with 6 readings or more)")
    ex.add_argument("--seed", type=_seed, default=0)
    ex.add_argument("-o", "--output", action="append", metavar="REPORT",
                    help="write the report; the format by suffix: .txt, .html, .md (plots "
                    "beside it), .json (repeatable)")
    ex.add_argument("--overwrite", action="store_true")
    ex.set_defaults(func=cmd_experiment)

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
    v.add_argument("--actuated", metavar="V1,V2,...",
                   help="actuated joint values for a robot [rad, m]")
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
    se.add_argument("--marker", metavar="LINK",
                    help="the link whose pose is the output (pose variant)")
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
                    help="serial (this process, default), local (a pool of processes on this "
                    "machine) or an existing Dask scheduler's address (tcp://host:8786, needs "
                    "pip install 'kincal_pin[dask]'); the result is the same")
    se.add_argument("--workers", type=_count("workers"),
                    help="local pool's processes (default: cores)")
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
    pl.add_argument("--criterion", default=None, choices=["D", "A", "I", "E", "O1", "O4"],
                    help="optimality criterion (default D; I with --targets)")
    pl.add_argument("--targets", metavar="TARGETS.csv",
                    help="the targets the robot will be commanded to (compensate's targets "
                    "CSV, the first marker's frame in the robot base frame): the plan "
                    "minimises the predicted error there (I-optimality over their nominal "
                    "solutions instead of the whole workspace)")
    pl.add_argument("--candidates", type=_count("candidates"), default=5000,
                    help="candidates sampled within the limits (default 5000)")
    pl.add_argument("--candidates-csv", metavar="Q.csv", help="candidate configurations instead "
                    "(joint columns named as in the URDF)")
    pl.add_argument("--min-distance", type=NONNEGATIVE, default=0.0, metavar="RAD",
                    help="minimum joint-space distance between planned poses [rad]")
    pl.add_argument("--noise-mm", type=POSITIVE, default=0.05, help="position noise std [mm]")
    pl.add_argument("--noise-deg", type=POSITIVE, default=0.01, help="orientation noise std [deg]")
    pl.add_argument("--position-only", action="store_true",
                    help="the sensor measures positions only")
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

    cp = sub.add_parser(
        "compensate", help="joint commands that put the calibrated robot's tool on targets",
        description="For each target of the tool (a calibration's marker frame) the readings "
        "at which the calibrated model reaches it: inverse kinematics (damped least squares on "
        "Pinocchio's frame Jacobians, or a PUS platform's closed form) started from the "
        "nominal model's solution, on the branch of each target's seed (its joint columns, "
        "--seed-config, or the previous target with --path), within the joint limits. "
        "TARGETS.csv: x_m,y_m,z_m [m], optionally roll_deg,pitch_deg,yaw_deg (R = Rz(yaw) "
        "Ry(pitch) Rx(roll)) or qw,qx,qy,qz, optionally one column per joint (the seed). "
        "Writes OUT.csv: per target its row, the readings [rad, m] (or, with --output-kind "
        "corrected-targets, the nominal model's tool pose at them: what to send a controller "
        "that knows only its nominal model), the residual, the iterations and the predicted "
        "standard error from the calibration's covariance. --program maps a program taught on "
        "the nominal model (joint waypoints) to the waypoints that put the tool where the "
        "nominal model believed it was. A target that cannot be reached, or only beyond the "
        "joint limits, is refused by its row; nothing is written then.")
    cp.add_argument("result", metavar="RESULT.json")
    cp.add_argument("targets", metavar="TARGETS.csv", nargs="?")
    cp.add_argument("-o", "--output", required=True, metavar="OUT.csv")
    cp.add_argument("--program", metavar="TAUGHT.csv",
                    help="joint waypoints taught on the nominal model, instead of targets")
    cp.add_argument("--frame", default="sensor", choices=["sensor", "base"],
                    help="the targets' frame: the sensor's (the calibration's measurements; "
                    "default) or the robot base frame")
    cp.add_argument("--output-kind", default="joints",
                    choices=["joints", "corrected-targets", "nominal-joints"],
                    help="joints: the compensated commands (default); corrected-targets: the "
                    "targets to send a controller that knows only its nominal model; "
                    "nominal-joints: the nominal model's commands (uncompensated: the "
                    "'before' of kincal verify)")
    cp.add_argument("--nominal-output", metavar="NOMINAL.csv",
                    help="also write the nominal model's commands (as --output-kind "
                    "nominal-joints), to measure the accuracy before compensation")
    cp.add_argument("--marker", dest="marker_index", type=_whole, default=None, metavar="K",
                    help="the tool: the calibration's marker K (default: the first position "
                    "marker)")
    cp.add_argument("--seed-config", metavar="Q1,Q2,...",
                    help="readings [rad, m] to start from where the targets give no seed "
                    "columns (default: the reference configuration; write "
                    "--seed-config=-0.1,... when the first is negative)")
    cp.add_argument("--path", action="store_true",
                    help="the targets are a path: each starts from the previous solution")
    cp.add_argument("--max-iterations", type=_count("iterations"), default=100,
                    help="inverse kinematics iterations per solve (default 100)")
    cp.add_argument("--robot", metavar="ROBOT",
                    help="the robot you mean: a result of another robot or description is "
                    "refused")
    cp.add_argument("--package-dir", action="append", metavar="DIR",
                    help="folder to resolve $(find pkg) and package:// against (repeatable)")
    cp.add_argument("--xacro-arg", action="append", metavar="NAME=VALUE",
                    help="xacro argument of --robot (repeatable)")
    cp.add_argument("--no-predicted", action="store_true",
                    help="skip the predicted accuracy (covariance propagation)")
    cp.add_argument("--overwrite", action="store_true")
    cp.set_defaults(func=cmd_compensate)

    for counted in (c, s, ex, d, se, pl):
        counted.epilog = LIMITS_HELP
    _add_separate_parser(sub)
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

            def showwarning(message, category, filename, lineno, file=None, line=None):
                print(f"warning: {message}", file=sys.stderr)

            warnings.showwarning = showwarning
            from .console import showing
            with showing():  # the library's messages and progress bars, for this command
                return args.func(args)
    except KincalError as exc:
        if isinstance(exc, LoopNotClosed):
            exc = exc.for_cli()  # its way out in options, not in arguments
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
        print(f"kincal: error: unexpected {type(exc).__name__}: {_one_line(exc)} "
              "(please report it; KINCAL_DEBUG=1 shows where)", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
