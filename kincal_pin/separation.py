"""Two-group identification of a platform on PUS legs (seed 004's parameter separation).

Group 1, the rail directions: a target on each slider, measured at several positions along
its rail, gives the rail's unit direction (the principal axis of its points, sensor frame,
turned into the base frame by the registered base). Every parameter of the model that turns
some rail (a non-zero column of dk_i/dx, ``loops.pus.PUSGeometry.dk`` mapped by the error
block: for robots/docking_pus's declared model ``leg_i.k_a``, ``leg_i.k_b``) is fitted to the
measured directions by Gauss-Newton (``rail_directions``: the directions and their analytic
Jacobian).

Group 2, every other parameter (for docking_pus m'_i, g_i, L_i, and the rails' zeros unless
held), Group 1 fixed at its estimate, by iterative linearized least squares (LM) on the
actuator-space residual of the closed-form inverse kinematics (seed 004 eqs. 20-26): the
rail displacement each measured platform pose implies minus the reading. Weighting, stated
with every figure:

- ``"unweighted"`` (the paper's eqs. 20-26): each leg's own actuator equations [m]. A
  chain's parameters touch its leg's rows only, so Group 2 falls apart into independent
  problems, one per chain (the connected parts of the rows-columns incidence of the
  Jacobian), solved one by one.
- ``"weighted"`` (generalized least squares): the residuals whitened by the stated pose
  noise (sigma position, sigma orientation) mapped through the inverse kinematics. The
  whitening mixes the legs of a pose, so Group 2 is one problem.

``compare=True`` adds the one-shot identification beside it: every parameter of both
groups at once from the nominal model, on the same poses, with the same weighting (like
with like). The frames are registered, never estimated: the robot base in the sensor frame
(default identity: the measurements are in the base frame O, as the paper converts them) and
the marker on the platform (default identity).
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .errors import InvalidArgument, MeasurementError, ModelError
from .measurements.dataset import Measurements
from .parameters.models import FRAMES
from .parameters.subset import ParameterSubset
from .problem import Problem, Sigmas, build_problem, ik_link
from .result import CalibrationResult, ModelMetrics
from .robot import Robot, load_robot

WEIGHTINGS = ("unweighted", "weighted")
#: a column of dk/dx or of the actuator Jacobian larger than this is "touched" [1 per unit]
TOUCH = 1e-12
#: Group 1's Gauss-Newton stops when a step is below this [rad] (or after GROUP1_STEPS)
GROUP1_STEP = 1e-13
GROUP1_STEPS = 30
#: the rails CSV's columns of rail ``J``: the target's position on J's slider [m]
RAIL_COLUMNS = ("{}.x_m", "{}.y_m", "{}.z_m")


# ---------------------------------------------------------------------------- data
@dataclass(frozen=True)
class Rails:
    """Positions [m] (sensor frame) of a target on each rail's slider, one row per slider
    position: {rail joint name: (M, 3)}."""

    points: Mapping
    source: str = "arrays"


def read_rails(path, rails: list[str]) -> Rails:
    """The rails CSV: per rail joint J the columns ``J.x_m, J.y_m, J.z_m`` [m] (sensor
    frame), one row per slider position (the sliders measured at the same number of
    positions). Errors name the file, row and column (``measurements.csv_io``)."""
    from .measurements.csv_io import read_joint_csv
    cols = [c.format(j) for j in rails for c in RAIL_COLUMNS]
    values = read_joint_csv(path, cols, what="rail")
    return Rails({j: values[:, 3 * i:3 * i + 3] for i, j in enumerate(rails)}, str(path))


@dataclass(frozen=True)
class LineFit:
    """One rail's line fit: the unit direction (base frame), the points' RMS distance from
    the line [m] (their straightness: the tracker's noise if the rail is straight)."""

    rail: str
    direction: np.ndarray
    straightness_rms_m: float
    n_points: int


def line_fit(rail: str, points: np.ndarray, base: pin.SE3, nominal: np.ndarray,
             source: str = "rails") -> LineFit:
    """The principal axis of ``points`` (M, 3) [m, sensor frame] in the base frame, signed
    like the nominal direction."""
    P = np.asarray(points, float) @ base.rotation  # R_B^T p: directions into the base frame
    if len(P) < 3:
        raise MeasurementError(f"rail {rail!r}: {len(P)} point(s); a line fit needs at least "
                               "3 slider positions", source=source)
    C = P - P.mean(0)
    _, s, Vt = np.linalg.svd(C, full_matrices=False)
    if s[0] < 1e-6 * np.sqrt(len(P)) or (len(s) > 1 and s[1] > 0.2 * s[0]):
        raise MeasurementError(f"rail {rail!r}: the points do not spread along a line "
                               f"(spread {s[0] / np.sqrt(len(P)) * 1e3:.3g} mm along, "
                               f"{s[1] / np.sqrt(len(P)) * 1e3:.3g} mm across): move the "
                               "slider along its rail between measurements", source=source)
    d = Vt[0] if Vt[0] @ nominal > 0 else -Vt[0]
    off = C - np.outer(C @ d, d)
    return LineFit(rail, d, float(np.sqrt(np.mean(np.sum(off ** 2, axis=1)))), len(P))


# ---------------------------------------------------------------------------- the rails
def rail_directions(prob: Problem, x: np.ndarray, jacobian: bool = True, legs=None):
    """Unit rail directions k (n_legs, 3) in the base frame at ``x`` and their Jacobian
    (n_legs, 3, n) w.r.t. the problem's parameters (zero beyond the geometric ones), and the
    legs' rail joints in that order; ``legs`` the PUS legs (``loops.pus.PUSLegs``; default
    those of a residual="ik" problem)."""
    from .loops.pus import PUSGeometry
    model, _ = prob.model_at(x)
    if legs is None:
        assert prob._ik is not None, "a residual='ik' problem"
        legs = prob._ik["legs"]
    geo = PUSGeometry.from_model(model, legs, derivatives=jacobian)
    if not jacobian:
        return geo.k, None, list(geo.legs)
    D = np.zeros(geo.k.shape + (prob.n,))
    if prob.blocks:
        assert geo.dk is not None  # (derivatives=True)
        geo_x = prob.split(x)[0]
        for b, xb in zip(prob.blocks, geo_x, strict=True):
            b.prepare(model, xb)
        D[..., :prob.n_geometric] = np.concatenate([b.finish(geo.dk) for b in prob.blocks],
                                                   axis=-1)
    return geo.k, D, list(geo.legs)


def _fit_group1(prob, x, cols, targets):
    """Gauss-Newton of the Group 1 columns to the measured directions (legs' order)."""
    x = x.copy()
    steps = 0
    for steps in range(1, GROUP1_STEPS + 1):  # noqa: B007 (the count is returned)
        k, D, _ = rail_directions(prob, x)
        r = (k - targets).ravel()
        A = D[..., cols].reshape(len(r), len(cols))
        step = np.linalg.lstsq(A, -r, rcond=None)[0]
        x[cols] += step
        if np.abs(step).max() < GROUP1_STEP:
            break
    k, _, _ = rail_directions(prob, x, jacobian=False)
    angle = np.arccos(np.clip(np.sum(k * targets, axis=1), -1.0, 1.0))
    return x, steps, angle


def _chains(J: np.ndarray, n_legs: int, cols: np.ndarray) -> list[tuple[list[int], list[int]]]:
    """The independent problems of Group 2: [(legs, columns)], the connected parts of the
    incidence of legs' rows and columns (rows pose-major, ``n_legs`` per pose)."""
    touch = np.abs(J[:, cols]).reshape(-1, n_legs, len(cols)).max(axis=0) > TOUCH  # (legs, cols)
    parent = list(range(n_legs))

    def root(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for c in range(len(cols)):
        legs = np.flatnonzero(touch[:, c])
        for a in legs[1:]:
            parent[root(a)] = root(legs[0])
    parts: dict[int, tuple[list, list]] = {}
    for c in range(len(cols)):
        legs = np.flatnonzero(touch[:, c])
        if legs.size:
            parts.setdefault(root(legs[0]), ([], []))[1].append(int(cols[c]))
    for leg in range(n_legs):
        if root(leg) in parts:
            parts[root(leg)][0].append(leg)
    return sorted(parts.values())


# ---------------------------------------------------------------------------- the result
@dataclass
class Chain:
    """One independent problem of Group 2: its legs, its parameters, the solver's work."""

    legs: list
    parameters: list
    nfev: int
    converged: bool
    seconds: float


@dataclass
class Separation:
    """The outcome of ``separate``: ``result`` (a CalibrationResult: parameters, pose-space
    figures, report, JSON, corrected URDF) and what the two groups did."""

    result: CalibrationResult
    weighting: str
    group1: list
    lines: list
    group1_angle_rad: np.ndarray
    group1_steps: int
    chains: list
    seconds: dict
    one_shot: dict | None = None
    #: the rails CSV (an input: no output may replace it)
    rails_source: str | None = None

    @property
    def converged(self) -> bool:
        return self.result.converged

    def index(self, model: str = "calibrated", split: str = "validation") -> np.ndarray | None:
        """Seed 004's accuracy index per axis, |mean| + 3 std of the pose errors (x, y, z
        [m]; rx, ry, rz [rad]) of ``model`` ("nominal", "calibrated", "one-shot")."""
        m = self.result.metrics[model]
        return None if getattr(m, split) is None else np.array(getattr(m, split)["index"])

    def report(self) -> str:
        w = ("unweighted: each leg's own actuator equations [m], Group 2 solved chain by "
             "chain" if self.weighting == "unweighted" else
             "noise-weighted: the actuator residuals whitened by the stated pose noise "
             "(generalized least squares), which couples the legs of a pose: Group 2 solved "
             "as one problem")
        L = [self.result.report(), "", f"parameter separation ({w})"]
        L.append(f"  Group 1 (the rail directions, {len(self.group1)} parameters: "
                 f"{', '.join(self.group1) or 'none'}) from line fits, {self.group1_steps} "
                 f"Gauss-Newton step(s); angle between model and measured rail [mrad]: "
                 + " ".join(f"{1e3 * a:.4f}" for a in self.group1_angle_rad))
        for f in self.lines:
            L.append(f"    {f.rail}: {f.n_points} points, straightness RMS "
                     f"{1e6 * f.straightness_rms_m:.2f} um, direction "
                     + np.array2string(f.direction, precision=6))
        L.append(f"  Group 2: {sum(len(c.parameters) for c in self.chains)} identifiable "
                 f"parameters in {len(self.chains)} problem(s)")
        for c in self.chains:
            L.append(f"    legs {', '.join(c.legs)}: {len(c.parameters)} parameters, "
                     f"{c.nfev} evaluations, {'converged' if c.converged else 'NOT converged'}"
                     f", {c.seconds:.3f} s")
        L.append(f"  time: Group 1 {self.seconds['group1']:.3f} s, Group 2 "
                 f"{self.seconds['group2']:.3f} s")
        L.append("accuracy index per axis, |mean| + 3 std of the pose errors (x / y / z [mm]; "
                 "rx / ry / rz [deg]):")
        for split in ("train", "validation"):
            for model in self.result.metrics:
                if model == "frames":
                    continue
                v = self.index(model, split)
                if v is not None:
                    L.append(f"  {split:10s} {model:10s} "
                             + " / ".join(f"{1e3 * a:.4f}" for a in v[:3]) + " mm | "
                             + " / ".join(f"{np.rad2deg(a):.4f}" for a in v[3:]) + " deg")
        if self.one_shot is not None:
            o = self.one_shot
            L.append(f"one shot (every parameter at once, same poses, {self.weighting}): "
                     f"{o['n_free']} identifiable parameters, {o['nfev']} evaluations, "
                     f"{'converged' if o['converged'] else 'NOT converged'}, "
                     f"{o['seconds']:.3f} s")
            for split in ("validation", "train"):
                a, b = self.index("calibrated", split), self.index("one-shot", split)
                if a is not None and b is not None:
                    L.append(f"  separated / one-shot, mean position index ({split}): "
                             f"{a[:3].mean() / b[:3].mean():.3f}")
                    break
        return "\n".join(L)

    def to_dict(self) -> dict:
        d = self.result.to_dict()
        d["separation"] = {
            "weighting": self.weighting,
            "group1": {"parameters": self.group1, "steps": self.group1_steps,
                       "angle_rad": self.group1_angle_rad.tolist(),
                       "line_fits": [{"rail": f.rail, "direction": f.direction.tolist(),
                                      "straightness_rms_m": f.straightness_rms_m,
                                      "n_points": f.n_points} for f in self.lines]},
            "group2": [dataclasses.asdict(c) for c in self.chains],
            "seconds": self.seconds,
            "one_shot": None if self.one_shot is None else
            {k: v for k, v in self.one_shot.items() if k != "x"}
            | {"parameters": dict(zip(self.result.fit.problem.names,
                                      self.one_shot["x"].tolist(), strict=True))}}
        return d

    def to_json(self, path, overwrite: bool = False):
        from .io.files import atomic_write_text
        return atomic_write_text(path, json.dumps(self.to_dict(), indent=1) + "\n",
                                 overwrite=overwrite, protect=self.result.input_files()
                                 + ([self.rails_source] if self.rails_source else []))

    def export_urdf(self, path: str | os.PathLike, overwrite: bool = False, **kw):
        return self.result.export_urdf(path, overwrite=overwrite, **kw)


# ---------------------------------------------------------------------------- the job
def check_robot(robot: Robot) -> str:
    """The platform link of a robot on PUS legs; ModelError naming the robot otherwise."""
    link = ik_link(robot)
    if link is None:
        raise ModelError(f"separation needs a platform on PUS legs (rails, U joints, links, S "
                         f"joints: a closed-form inverse kinematics); robot {robot.name!r} is "
                         "not one")
    return link


def _index(errors: dict) -> list:
    """|mean| + 3 std per axis of the first marker's pose errors (6,)."""
    dp, do = next(iter(errors.values()))
    e = np.hstack([dp, do])
    return (np.abs(e.mean(0)) + 3 * e.std(0)).tolist()


def _figures(pose: Problem, x, validation, robot, kind, sigmas, held) -> ModelMetrics:
    from .calibrate import _metrics
    m = _metrics(pose, x, validation, robot, kind, sigmas, held)
    m.train = {**m.train, "index": _index(pose.errors(x))}
    if validation is not None:
        vp = next(iter(held.values())) if held else None
        if vp is not None:
            m.validation = {**m.validation, "index": _index(vp.errors(x))}
    return m


def separate(robot: Robot | str, measurements: Measurements, rails: Rails,
             params: str = "physical", weighting: str = "unweighted",
             sigmas: Sigmas | tuple | None = None, known_base: pin.SE3 | None = None,
             known_marker: pin.SE3 | None = None, validation: Measurements | None = None,
             compare: bool = False, only=None, exclude=None) -> Separation:
    """Seed 004's two-group identification (see the module docstring).

    Args:
        robot: a platform on PUS legs (a Robot, or anything ``load_robot`` accepts).
        measurements: platform poses (one pose marker on the platform) with the readings.
        rails: target positions along each rail (``read_rails`` or ``Rails``).
        params: the error model, one with the legs' PUS geometry: physical (default),
            offsets (frames has no rails to fit).
        weighting: "unweighted" or "weighted" (needs ``sigmas``: the pose noise).
        sigmas: pose noise (position [m], orientation [rad]): the weights of "weighted";
            with "unweighted" only the pose-space figures' units.
        known_base, known_marker: the registered robot base in the sensor frame and marker
            placement on the platform (default identity each).
        validation: held-out poses for the figures.
        compare: also identify every parameter in one shot, same poses, same weighting.
        only, exclude: a parameter subset (``parameters.subset``): the others held at
            nominal, in both groups and in the one shot.
    """
    from .counters import evaluations
    t_all, evals0 = time.perf_counter(), evaluations()
    if not isinstance(robot, Robot):
        robot = load_robot(robot)
    if weighting not in WEIGHTINGS:
        raise InvalidArgument(f"weighting={weighting!r}: {' or '.join(WEIGHTINGS)}")
    link = check_robot(robot)
    if weighting == "weighted" and sigmas is None:
        raise InvalidArgument("weighting='weighted' whitens by the pose noise: give sigmas "
                              "(position [m], orientation [rad]; CLI: --sigma-position, "
                              "--sigma-orientation)")
    if isinstance(sigmas, tuple):
        sigmas = Sigmas(sigmas[0], sigmas[1], estimated=False)
    sig = sigmas or Sigmas(1e-3, 1e-2, estimated=False)
    if len(measurements.markers) != 1:
        raise ModelError(f"separation inverts the measured pose of {link!r}: give one marker")
    k = measurements.markers[0].index
    base = known_base if known_base is not None else pin.SE3.Identity()
    marker = known_marker if known_marker is not None else pin.SE3.Identity()
    frames = dict(base=base, markers={k: marker}, known={"base", f"marker{k}"})
    subset = ParameterSubset(only or (), exclude or ()) or None

    def problem(residual="ik"):
        p = build_problem(robot, measurements, params, sig, residual=residual, subset=subset,
                          **frames)
        p.ik_whiten = weighting == "weighted"
        return p

    prob = problem()
    ng = prob.n_geometric
    if ng == 0:
        raise ModelError(f"params={params!r} has no geometric parameters to separate: use "
                         "physical")
    held = prob.held.copy()
    x = np.zeros(prob.n)
    # Group 1: the columns that turn a rail
    k0, D0, legs = rail_directions(prob, x)
    g1 = np.flatnonzero((np.abs(D0).max(axis=(0, 1)) > TOUCH) & ~held
                        & (np.arange(prob.n) < ng))
    missing = [j for j in legs if j not in rails.points]
    if missing:
        raise MeasurementError(f"no line-fit points for rail(s) {', '.join(missing)} (columns "
                               + ", ".join(c.format(missing[0]) for c in RAIL_COLUMNS)
                               + ")", source=rails.source)
    t = time.perf_counter()
    lines = [line_fit(j, rails.points[j], base, k0[i], rails.source) for i, j in enumerate(legs)]
    x, steps, angle = _fit_group1(prob, x, g1, np.array([f.direction for f in lines]))
    t1 = time.perf_counter() - t
    # Group 2: the others, identifiable with Group 1 fixed
    from .fit import finished, identifiability
    from .solvers.lm import SolveResult, solve
    g2_mask = (np.arange(prob.n) < ng) & ~held
    g2_mask[g1] = False
    prob.held[:] = ~g2_mask & (np.arange(prob.n) < ng)
    ida2 = identifiability(prob)
    prob.held[:] = held
    t = time.perf_counter()
    free2 = np.flatnonzero(ida2.free)
    chains = []
    if weighting == "unweighted":
        _, J = prob.residuals(x, jacobian=True)
        parts = _chains(J[:prob.n_measurement_residuals], len(legs), free2)
    else:
        parts = [(list(range(len(legs))), free2.tolist())]
    x2 = x.copy()
    for leg_idx, cols in parts:
        tc = time.perf_counter()
        free = np.zeros(prob.n, bool)
        free[cols] = True
        sol = solve(prob, x, free)
        x2[cols] = sol.x[cols]
        chains.append(Chain([legs[i] for i in leg_idx], [prob.names[c] for c in cols],
                            int(sol.nfev), bool(sol.converged), time.perf_counter() - tc))
    t2 = time.perf_counter() - t
    # the final fit: both groups' identifiable parameters, at the separated estimate
    prob.held[:] = held
    want = np.zeros(prob.n, bool)
    want[g1] = True
    want[free2] = True
    prob.held[:ng] = ~want[:ng]
    ida = identifiability(prob)
    prob.held[:] = held
    r, J = prob.residuals(x2, jacobian=True)
    cost = 0.5 * float(r @ r)
    ok = all(c.converged for c in chains)
    msg = (f"separation ({weighting}): Group 1 by line fits ({steps} Gauss-Newton steps), "
           f"Group 2 in {len(chains)} problem(s), {sum(c.nfev for c in chains)} evaluations"
           + ("" if ok else "; a Group 2 problem did not converge"))
    sol = SolveResult(x2, cost, ok, sum(c.nfev for c in chains), msg, [], r, J)
    final = finished(prob, ida, sol)
    # pose-space figures (loops closed), the frames registered
    pose = problem("pose")
    fr_prob = build_problem(robot, measurements, FRAMES, sig, **frames)
    from .identifiability import Identifiability
    fr_ida = Identifiability(fr_prob.names, np.zeros(fr_prob.n, bool), 0, 1.0, [],
                             np.zeros((0, fr_prob.n)), np.zeros(0))
    fr_r = fr_prob.residuals(np.zeros(fr_prob.n), jacobian=False)[0]
    fr_sol = SolveResult(np.zeros(fr_prob.n), 0.5 * float(fr_r @ fr_r), True, 0,
                         "frames registered (known): not fitted")
    from .fit import Fit
    frames_fit = Fit(fr_prob, fr_ida, fr_sol, np.zeros((fr_prob.n, fr_prob.n)), len(fr_r))
    nominal = _figures(pose, np.zeros(prob.n), validation, robot, "nominal", sig, {})
    metrics = {"nominal": nominal, "frames": dataclasses.replace(nominal, kind=FRAMES),
               "calibrated": _figures(pose, x2, validation, robot, params, sig, {})}
    one = None
    if compare:
        p1 = problem()
        ida1 = identifiability(p1)
        tc = time.perf_counter()
        s1 = solve(p1, np.zeros(p1.n), ida1.free, condition=ida1.condition_number)
        one = {"x": s1.x, "nfev": int(s1.nfev), "converged": bool(s1.converged),
               "seconds": time.perf_counter() - tc, "n_free": int(ida1.free.sum()),
               "message": s1.message}
        metrics["one-shot"] = _figures(pose, s1.x, validation, robot, "one-shot", sig, {})
    notes = [f"registered frames (known, fixed, not estimated): base, marker{k}",
             "separation: the standard errors are those of a joint fit at the separated "
             "estimate (the line fits' own uncertainty is not propagated into Group 2)"]
    if subset is not None:
        notes.append(f"parameter subset ({subset.describe()}): {int(held[:ng].sum())} of the "
                     f"{ng} {params} parameters held at nominal")
    if weighting == "unweighted":
        notes.append("unweighted: the actuator rows are in metres, weight 1; the sigmas "
                     "shown only scale the pose-space figures")
    result = CalibrationResult(
        robot=robot, params=params, fit=final, frames_fit=frames_fit, sigmas=sig,
        metrics=metrics, notes=list(robot.notes) + list(measurements.notes) + notes,
        n_train=len(measurements), n_validation=0 if validation is None else len(validation),
        validation=validation,
        totals={"residual_evaluations": evaluations() - evals0,
                "wall_time_s": time.perf_counter() - t_all})
    from .diagnostics import check
    result = dataclasses.replace(result, diagnostics=check(result, user_sigmas=False))
    return Separation(result, weighting, [prob.names[c] for c in g1], lines, angle, steps,
                      chains, {"group1": t1, "group2": t2}, one,
                      rails_source=None if rails.source == "arrays" else rails.source)


__all__ = ["Chain", "LineFit", "Rails", "Separation", "WEIGHTINGS", "check_robot", "line_fit",
           "rail_directions", "read_rails", "separate"]
