"""The ``kincal`` command: thin over the Python API."""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from .errors import KincalError

DESCRIPTION = """Model-based kinematic calibration on Pinocchio and URDF.

ROBOT is a .urdf / .xacro file, a robot of robots/ (kincal robots), or an
example-robot-data name such as ur10 or panda. Units: joints [rad], positions [m],
orientations roll-pitch-yaw [rad]."""


def _markers(items) -> dict[int, str]:
    out = {}
    for it in items or []:
        k, sep, link = it.partition("=")
        if not sep or not k.strip().isdigit() or not link:
            raise KincalError(f"--marker {it!r}: expected K=LINK, e.g. --marker 1=tool0")
        out[int(k)] = link.strip()
    return out


def _xacro_args(items) -> dict:
    out = {}
    for it in items or []:
        k, sep, v = it.partition("=")
        if not sep:
            raise KincalError(f"--xacro-arg {it!r}: expected NAME=VALUE")
        out[k] = v
    return out


def _load(args):
    from .robot import load_robot
    return load_robot(args.robot, package_dirs=args.package_dir or (), **_xacro_args(args.xacro_arg))


def _add_robot_args(p):
    p.add_argument("robot", metavar="ROBOT", help="URDF/xacro file, robots/ name or example-robot-data name")
    p.add_argument("--package-dir", action="append", metavar="DIR",
                   help="folder to resolve $(find pkg) and package:// against (repeatable)")
    p.add_argument("--xacro-arg", action="append", metavar="NAME=VALUE", help="xacro argument (repeatable)")


def cmd_calibrate(args) -> int:
    from .calibrate import calibrate
    from .measurements import read_csv
    from .problem import Sigmas

    robot = _load(args)
    markers = _markers(args.marker)
    if not markers:
        raise KincalError("give the link of each marker: --marker 1=LINK")
    meas = read_csv(args.data, markers, robot.joint_names)
    val = read_csv(args.validate, markers, robot.joint_names) if args.validate else None
    sig = None
    if args.sigma_position is not None or args.sigma_orientation is not None:
        sig = Sigmas(args.sigma_position or 1e-3,
                     np.deg2rad(args.sigma_orientation) if args.sigma_orientation else 1e-2,
                     estimated=False)
    for out in (args.export_urdf, args.json):
        if out and Path(out).exists() and not args.overwrite:
            raise KincalError(f"{out}: exists; pass --overwrite to replace it")
    res = calibrate(robot, meas, params=args.params, validation=val, sigmas=sig, loss=args.loss,
                    folds=args.folds, verbose=not args.quiet)
    print(res.report())
    if args.json:
        print(f"\nwrote {res.to_json(args.json, overwrite=args.overwrite)}")
    if args.export_urdf:
        print(f"wrote {res.export_urdf(args.export_urdf, overwrite=args.overwrite)}")
    return 0


def _simulate(robot, args, markers, seed, n, sim_truth=None):
    from .simulate import simulate
    kw = {}
    if sim_truth is not None:
        kw = dict(errors=sim_truth.truth, base=sim_truth.base, marker_placements=sim_truth.markers)
    return simulate(robot, n, markers, params=args.params, orientation=not args.position_only,
                    tolerance=(args.tolerance_mm * 1e-3, np.deg2rad(args.tolerance_deg)),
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

    robot = _load(args)
    markers = _markers(args.marker)
    if not markers:
        entry = REGISTRY.get(args.robot)
        markers = {1: entry.markers[0] if entry and entry.markers else robot.model.frames[-1].name}
    sim = _simulate(robot, args, markers, args.seed, args.n)
    print(f"wrote {write_csv(sim.measurements, args.output, overwrite=args.overwrite)} "
          f"({args.n} poses, markers {markers})")
    if args.validation_output:
        val = _simulate(robot, args, markers, args.seed + 1000, args.n_validation, sim)
        print(f"wrote {write_csv(val.measurements, args.validation_output, overwrite=args.overwrite)}"
              f" ({args.n_validation} poses, same truth)")
    if args.truth:
        atomic_write_text(args.truth, json.dumps(_truth_json(sim), indent=1), overwrite=args.overwrite)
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
    res.export_urdf(out / f"{robot.name}_calibrated.urdf")
    (out / "report.txt").write_text(res.report() + "\n")
    from .view.report import write_report
    print("[demo] rendering the HTML report", file=sys.stderr)
    write_report(res.to_dict(), out / "report.html")
    print(f"\n[demo] wrote {out}/: train.csv validation.csv truth.json result.json report.txt "
          f"report.html {robot.name}_calibrated.urdf\n[demo] look at it: kincal view "
          f"{out}/result.json (live) or --png view.png")
    return 0


def cmd_view(args) -> int:
    """Live meshcat viewer of a result file, or a static page / PNG screenshot of it."""
    import contextlib
    import io

    from .io.files import atomic_write_text
    from .view.data import ResultData
    from .view.scene import SceneBuilder, new_visualizer, static_html, stop

    for out in (args.static, args.png):
        if out and Path(out).exists() and not args.overwrite:
            raise KincalError(f"{out}: exists; pass --overwrite to replace it")
    print(f"[view] loading {args.result}", file=sys.stderr)
    robot_only = not (Path(args.result).suffix == ".json" and Path(args.result).is_file())
    if robot_only:  # a robot, not a result: draw it with its loops
        from .robot import load_robot
        robot = load_robot(args.result)
        q_act = [float(v) for v in args.actuated.split(",")] if args.actuated else None
    else:
        data = ResultData.from_json(args.result)
    if args.static or args.png:
        print("[view] building the scene (meshcat server on 127.0.0.1, stopped afterwards)",
              file=sys.stderr)
        with contextlib.redirect_stdout(io.StringIO()):
            if robot_only:
                from .view.scene import robot_static_html
                page = robot_static_html(robot, q_act, loops=not args.no_residuals)
            else:
                page = static_html(data, residuals=not args.no_residuals, split=args.split, pose=args.pose)
        if args.static:
            print(f"wrote {atomic_write_text(args.static, page, overwrite=args.overwrite)}")
        if args.png:
            import tempfile

            from .view.browser import screenshot
            print("[view] rendering with headless Chromium", file=sys.stderr)
            with tempfile.TemporaryDirectory() as tmp:
                page_path = Path(tmp) / "scene.html"
                page_path.write_text(page)
                shot = screenshot(page_path, Path(tmp) / "scene.png", size=(args.width, args.height))
                import shutil
                if Path(args.png).exists() and args.overwrite:
                    Path(args.png).unlink()
                Path(args.png).parent.mkdir(parents=True, exist_ok=True)
                shutil.move(str(shot), args.png)
            print(f"wrote {args.png}")
        return 0
    import signal

    def _stop_on_signal(signum, frame):
        raise KeyboardInterrupt  # so that the finally below stops the meshcat server

    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, _stop_on_signal)
    with contextlib.redirect_stdout(io.StringIO()):
        vis = new_visualizer()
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
    import json as _json

    from .view.report import write_report
    d = _json.loads(Path(args.result).read_text())
    print("[report] rendering plots and tables", file=sys.stderr)
    for p in write_report(d, args.output, markdown=args.markdown, overwrite=args.overwrite):
        print(f"wrote {p}")
    return 0


def cmd_robots(args) -> int:
    from .registry import REGISTRY
    for name, e in REGISTRY.items():
        print(f"{name:12s} {e.description}")
    print("\nplus every example-robot-data name, e.g. ur10, panda")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="kincal", description=DESCRIPTION,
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
    c.add_argument("--params", default="auto", choices=["auto", "frames", "offsets", "full", "dh", "mdh"],
                   help="error model; auto = cross-validated choice (default)")
    c.add_argument("--loss", default="linear", choices=["linear", "huber", "soft_l1"],
                   help="robust loss (threshold 3 sigma)")
    c.add_argument("--folds", type=int, help="k of k-fold CV (default LOO up to 30 poses, else 5)")
    c.add_argument("--sigma-position", type=float, metavar="M", help="position noise [m] (default: estimated)")
    c.add_argument("--sigma-orientation", type=float, metavar="DEG", help="orientation noise [deg] (default: estimated)")
    c.add_argument("--export-urdf", metavar="OUT.urdf", help="write the corrected URDF")
    c.add_argument("--json", metavar="OUT.json", help="write everything as JSON")
    c.add_argument("--overwrite", action="store_true", help="replace existing output files")
    c.add_argument("--quiet", action="store_true", help="no progress messages")
    c.set_defaults(func=cmd_calibrate)

    s = sub.add_parser("simulate", help="simulate measurements of a robot with known errors")
    _add_robot_args(s)
    s.add_argument("-n", type=int, default=100, help="number of poses (default 100)")
    s.add_argument("--marker", action="append", metavar="K=LINK", help="link carrying marker K")
    s.add_argument("-o", "--output", required=True, metavar="OUT.csv")
    s.add_argument("--validation-output", metavar="VAL.csv", help="also simulate validation poses")
    s.add_argument("--n-validation", type=int, default=100)
    s.add_argument("--truth", metavar="TRUTH.json", help="write the injected truth")
    s.add_argument("--params", default="full", choices=["offsets", "full", "dh", "mdh"],
                   help="error model of the injected errors")
    s.add_argument("--position-only", action="store_true", help="measure positions only")
    s.add_argument("--tolerance-mm", type=float, default=1.0, help="std of length errors [mm]")
    s.add_argument("--tolerance-deg", type=float, default=0.1, help="std of angle errors [deg]")
    s.add_argument("--noise-mm", type=float, default=0.05, help="position noise std [mm]")
    s.add_argument("--noise-deg", type=float, default=0.01, help="orientation noise std [deg]")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--overwrite", action="store_true")
    s.set_defaults(func=cmd_simulate)

    d = sub.add_parser("demo", help="simulate + calibrate + report + export on a bundled robot")
    d.add_argument("--robot", default="ur10")
    d.add_argument("--link", default="tool0", help="marker link (default tool0)")
    d.add_argument("-n", type=int, default=100)
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--out", default="demo_output", help="parent folder of the timestamped output")
    d.set_defaults(func=cmd_demo)

    v = sub.add_parser("view", help="view a result in meshcat (live, static HTML or PNG)",
                       description="Nominal (ghost) vs calibrated robot, measured and predicted "
                       "points, scaled residual vectors; one animation frame per pose. Without "
                       "--static/--png, starts a live viewer on 127.0.0.1 and prints its URL.")
    v.add_argument("result", metavar="RESULT.json|ROBOT",
                   help="a result file, or a robot (drawn alone, loops closed and marked)")
    v.add_argument("--actuated", metavar="V1,V2,...", help="actuated joint values for a robot [rad, m]")
    v.add_argument("--static", metavar="OUT.html", help="write a self-contained page")
    v.add_argument("--png", metavar="OUT.png", help="write a screenshot (headless Chromium)")
    v.add_argument("--split", default="train", choices=["train", "validation"])
    v.add_argument("--pose", type=int, default=0, help="pose shown first (0-based)")
    v.add_argument("--no-residuals", action="store_true",
                   help="hide the residual vectors (for a robot: the loop markers)")
    v.add_argument("--width", type=int, default=1280)
    v.add_argument("--height", type=int, default=800)
    v.add_argument("--overwrite", action="store_true")
    v.set_defaults(func=cmd_view)

    rp = sub.add_parser("report", help="write the HTML (and Markdown) report of a result")
    rp.add_argument("result", metavar="RESULT.json")
    rp.add_argument("-o", "--output", required=True, metavar="report.html")
    rp.add_argument("--markdown", metavar="report.md", help="also write Markdown (plots beside it)")
    rp.add_argument("--overwrite", action="store_true")
    rp.set_defaults(func=cmd_report)

    r = sub.add_parser("robots", help="list the robots of robots/")
    r.set_defaults(func=cmd_robots)
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        from .measurements import KincalWarning
        with warnings.catch_warnings():
            warnings.simplefilter("always", KincalWarning)
            warnings.showwarning = lambda m, c, f, l, file=None, line=None: print(
                f"warning: {m}", file=sys.stderr)
            return args.func(args)
    except KincalError as exc:
        print(f"kincal: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
