"""Monte Carlo one-at-a-time sensitivity of a robot's output to each geometric parameter
(seed 002 §3, eq. 37).

One parameter at a time carries an error, the others are at nominal. Two methods:

``method="normal"`` (default; seed 002 §3 as written): the error of parameter n is drawn
``samples`` = M times from a normal distribution N(0, σ²) with σ = tolerance / 6 (99.73 %
of the draws within the tolerance: ``sigma_fraction``); each draw is evaluated at the same
N = ``poses`` configurations, and the parameter's sensitivity index K_n is the largest
output error over the M x N evaluations. The output error is

- the pose variant (the main arm, ``marker``): eq. 37's E_pose = w_p E_p + w_o E_o, E_p the
  marker's position error [mm], E_o its orientation error [deg], ``weights`` = (w_p [1/mm],
  w_o [1/deg]) (default 1, 1: the index in "mm + deg"; the paper does not state its weights);
- the joint-space variant (the wrist and its drive chains, ``joint_space``): the tree joints
  a sensor gives (the wrist platform's angles) are imposed at their nominal values at N
  sampled poses, the loops predict the actuated joints named (the wrist motors): seed 002's
  inverse kinematics q_c and, through the drive chains, q_o; the index is the largest
  Euclidean norm of the predicted joints' change, Δq = ||q_actual - q_ideal|| [rad].

``method="uniform-levels"`` (this package's earlier reading, kept by name): errors uniform
within ± the tolerance, ``levels`` error values x ``samples // levels`` configurations per
parameter, the index the largest marker position error [m] (orientation [rad] for
orientation-only output), position and orientation reported separately.

Tolerances: declared by the robot (``<kincal:parameter tolerance>``), else 1 mm / 0.1 deg.
``select`` restricts the study to parameters by name or glob (a subsystem: ``main.*``).
The ranking orders the parameters by index; the reduced set keeps those whose index reaches
``keep`` of the largest one. The forward kinematics is the robot's own (loops closed for
closed-loop robots), not a linearization. One task per parameter, in this process or on Dask
(``scheduler``); each task has its own random stream, so the result is the same everywhere.
"""

from __future__ import annotations

import fnmatch
import logging
from dataclasses import dataclass, field

import numpy as np

from .errors import InvalidArgument
from .measurements.dataset import Measurements
from .measurements.pose import orientation_residual
from .problem import build_problem
from .progress import stage_messages
from .robot import Robot

log = logging.getLogger(__name__)
METHODS = ("normal", "uniform-levels")
#: seed 002 §3: σ = tolerance / 6 (the ±3σ principle)
SIGMA_FRACTION = 1.0 / 6.0


@dataclass
class Sensitivity:
    """Per parameter (``names``, ``units``, ``tolerances`` [m or rad]): the largest marker
    position error [m] and orientation error [rad] it causes (pose variant; NaN in the
    joint-space variant), the largest joint-space error [rad] (joint-space variant; NaN
    otherwise) and the index the ranking uses (``index_unit``); ``order``: indices, most
    influential first; ``reduced``: the names of the reduced set."""

    robot: str
    params: str
    names: list
    units: list
    tolerances: np.ndarray
    position: np.ndarray
    orientation: np.ndarray
    samples: int
    order: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    reduced: list = field(default_factory=list)
    keep: float = 0.1
    method: str = "normal"
    poses: int = 0
    weights: tuple = (1.0, 1.0)
    joint: np.ndarray | None = None
    index: np.ndarray | None = None
    index_unit: str = ""

    def describe(self) -> str:
        if self.method == "uniform-levels":
            return (f"{self.samples} draws per parameter, errors uniform within their "
                    "tolerances, ranked by the largest position error")
        what = ("joint-space error ||dq|| of the predicted joints" if self.joint is not None
                else f"E_pose = {self.weights[0]:g}/mm E_p + {self.weights[1]:g}/deg E_o (eq. 37)")
        return (f"M = {self.samples} normal draws (sigma = tolerance / 6) over N = {self.poses} "
                f"poses per parameter, index: the largest {what}")

    def table(self) -> str:
        joint, jv, index = self.joint is not None, self.joint, self._index()
        L = [f"one-at-a-time Monte Carlo sensitivity of {self.robot} ({self.params} model, "
             f"{self.describe()})",
             f"  {'rank':>4s} {'parameter':32s} {'tolerance':>14s} {'index':>12s} "
             + (f"{'max joint error':>16s}" if joint else
                f"{'max position':>14s} {'max orientation':>16s}")]
        for r, i in enumerate(self.order):
            tol = (f"{1e3 * self.tolerances[i]:.4g} mm" if self.units[i] == "m"
                   else f"{np.rad2deg(self.tolerances[i]):.4g} deg")
            mark = "" if self.names[i] in self.reduced else "   (below the reduced set)"
            what = (f"{1e3 * jv[i]:12.5f} mrad" if jv is not None else
                    f"{1e3 * self.position[i]:11.4f} mm "
                    f"{np.rad2deg(self.orientation[i]):12.5f} deg")
            L.append(f"  {r + 1:4d} {self.names[i]:32s} {tol:>14s} {index[i]:12.5g} "
                     f"{what}{mark}")
        L.append(f"index unit: {self.index_unit}")
        L.append(f"reduced set ({len(self.reduced)} of {len(self.names)}: index at least "
                 f"{100 * self.keep:g} % of the largest): " + ", ".join(self.reduced))
        return "\n".join(L)

    def _index(self) -> np.ndarray:
        """The ranking's index (the position error where a study set none: uniform-levels)."""
        return self.position if self.index is None else self.index

    def to_dict(self) -> dict:
        f = lambda v: None if not np.isfinite(v) else float(v)  # noqa: E731
        index = self._index()
        return {"robot": self.robot, "params": self.params, "method": self.method,
                "samples": self.samples, "poses": self.poses, "weights": list(self.weights),
                "index_unit": self.index_unit, "keep": self.keep, "reduced": self.reduced,
                "parameters": [{"name": self.names[i], "unit": self.units[i],
                                "tolerance": float(self.tolerances[i]),
                                "index": float(index[i]),
                                "max_position_error_m": f(self.position[i]),
                                "max_orientation_error_rad": f(self.orientation[i]),
                                "max_joint_error_rad": (None if self.joint is None
                                                        else float(self.joint[i])),
                                "rank": int(np.flatnonzero(self.order == i)[0]) + 1}
                               for i in range(len(self.names))]}

    def plot(self, path, overwrite: bool = False, protect=()) -> str:
        """A bar chart of the ranking (the index), PNG."""
        import io

        from .io.files import atomic_write_bytes
        from .view.plots import figure
        fig = figure(figsize=(10, 0.25 * len(self.names) + 1.5))
        ax = fig.subplots()
        idx = self.order[::-1]
        colors = ["tab:blue" if self.names[i] in self.reduced else "tab:gray" for i in idx]
        ax.barh([self.names[i] for i in idx], self._index()[idx], color=colors)
        ax.set_xlabel(f"sensitivity index [{self.index_unit}]")
        ax.set_title(f"{self.robot}: one-at-a-time sensitivity ({self.method}, {self.samples} "
                     "draws each); blue: reduced set")
        ax.grid(axis="x", alpha=0.3)
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=100)
        return str(atomic_write_bytes(path, buf.getvalue(), overwrite, protect))


def select_names(names: list[str], patterns) -> np.ndarray:
    """Indices of ``names`` matching any of ``patterns`` (names or globs); a pattern that
    matches nothing is an error naming it."""
    if not patterns:
        return np.arange(len(names))
    keep = np.zeros(len(names), bool)
    for pat in patterns:
        hit = np.array([fnmatch.fnmatchcase(n, pat) for n in names], bool)
        if not hit.any():
            raise InvalidArgument(f"parameter {pat!r} matches none of the model's parameters "
                                  f"({', '.join(names)})")
        keep |= hit
    return np.flatnonzero(keep)


def sensitivity(robot: Robot, marker: str | None = None, params: str | None = None,
                samples: int = 1000, poses: int = 20, method: str = "normal",
                weights: tuple = (1.0, 1.0), select=None, joint_space: dict | None = None,
                levels: int = 10, keep: float = 0.1, seed: int = 0, progress=None,
                scheduler: str | None = "serial", workers: int | None = None,
                verbose: bool = False) -> Sensitivity:
    """One-at-a-time Monte Carlo sensitivity (see the module docstring).

    Args:
        marker: the link whose pose is the output (pose variant).
        params: the error model whose parameters are studied (default: the robot's declared
            physical parameters where it declares them, else "full").
        samples: draws per parameter (seed 002: M = 1000).
        poses: configurations each draw is evaluated at (N; ``method="normal"``).
        method: "normal" (seed 002) or "uniform-levels" (the earlier reading).
        weights: (w_p [1/mm], w_o [1/deg]) of eq. 37 (pose variant, ``method="normal"``).
        select: parameter names or globs to study (default: all geometric ones).
        joint_space: {"measured": [tree joints a sensor gives], "predicted": [actuated
            joints the loops then predict]}: the joint-space variant (closed-loop robots;
            ``method="normal"``), instead of ``marker``.
        scheduler: "serial" (this process, default), None or "local" (a pool of processes
            on this machine, ``workers`` of them) or a Dask scheduler's address: one task per
            parameter, each with its own seed, so the result is the same everywhere.
        verbose: "k of n tasks done" at INFO level on the ``kincal_pin.sensitivity`` logger
            (else DEBUG); ``progress(message)``, if given, is told the same.
    """
    if method not in METHODS:
        raise InvalidArgument(f"method={method!r}: one of {', '.join(METHODS)}")
    if (marker is None) == (joint_space is None):
        raise InvalidArgument("sensitivity: give a marker link (pose variant) or joint_space "
                              "(joint-space variant), one of them")
    if joint_space is not None and method != "normal":
        raise InvalidArgument("the joint-space variant is seed 002's method: method='normal'")
    if marker is not None:
        robot.frame_id(marker)  # an unknown link is named before any work
    if params is None:
        params = "physical" if robot.kinematics.declares_parameters else "full"
    rng = np.random.default_rng(seed)
    n_conf = max(1, samples // levels) if method == "uniform-levels" else int(poses)
    if n_conf < 1:
        raise InvalidArgument(f"poses={poses}: at least 1")
    q = robot.kinematics.sample(n_conf, rng)
    study = _Study(robot, marker, params, q, levels, seed, method, samples, weights, joint_space)
    prob = study.problem()[0]
    ng = prob.n_geometric
    chosen = select_names(prob.names[:ng], select)
    tol = prob.tolerances()
    from .parallel import run_tasks
    tasks = [(int(i), float(tol[i])) for i in chosen]
    log_say = stage_messages(log, "sensitivity", verbose, timed=False)

    def say(message):
        log_say(message)
        if progress is not None:
            progress(message)
    out = run_tasks(_one_parameter, tasks, scheduler=scheduler, workers=workers, progress=say,
                    shared=study, desc="Monte Carlo sensitivity")
    pos, ori, worst = (np.array([o[k] for o in out]) for k in range(3))
    names = [prob.names[i] for i in chosen]
    if method == "uniform-levels":
        index, unit, n_draws = pos, "m (position)", levels * n_conf
    elif joint_space is not None:
        index, unit, n_draws = worst, "rad (joint space)", samples
    else:
        index, n_draws = worst, samples
        unit = f"{weights[0]:g}/mm x E_p [mm] + {weights[1]:g}/deg x E_o [deg]"
    order = np.argsort(-index, kind="stable")
    reduced = [names[i] for i in order if index[i] >= keep * index.max()]
    return Sensitivity(robot.name, params, names, [prob.parameters[i].unit for i in chosen],
                       tol[chosen], pos, ori, n_draws, order, reduced, keep, method,
                       n_conf, tuple(weights), worst if joint_space is not None else None,
                       index, unit)


class _Study:
    """What the tasks of one study share: the robot, the problem of its parameters at the
    sampled configurations and the nominal prediction, built once where the study runs. On
    Dask the study is sent to each worker once (``run_tasks(shared=...)``) without them and
    the worker builds them again (the robot from its ``load_robot`` arguments)."""

    def __init__(self, robot, marker, params, q, levels, seed, method="uniform-levels",
                 samples=1000, weights=(1.0, 1.0), joint_space=None):
        self.load_args, self.marker, self.params, self.q = robot.load_args, marker, params, q
        self.levels, self.seed, self.method, self.samples = levels, seed, method, samples
        self.weights, self.joint_space = weights, joint_space
        self._robot, self._built = robot, None

    def __getstate__(self):
        return {**self.__dict__, "_robot": None, "_built": None}

    def problem(self):
        """(problem, nominal output, the nominal closed configurations or None)."""
        if self._built is None:
            if self._robot is None:
                from .parallel import load_robot_of
                self._robot = load_robot_of(self.load_args)
            self._built = (self._joint_problem() if self.joint_space is not None
                           else self._pose_problem())
        return self._built

    def _pose_problem(self):
        import pinocchio as pin
        meas = Measurements.placeholder(self._robot.reading_names, self.q, {1: self.marker},
                                        source="sensitivity")
        prob = build_problem(self._robot, meas, self.params, base=pin.SE3.Identity(),
                             markers={1: pin.SE3.Identity()})
        ref = prob.predict(np.zeros(prob.n))
        return prob, ref, prob._closed_cache

    def _joint_problem(self):
        """The joint-space problem whose measured joints are the nominal closure's at the
        sampled readings: its residuals times sigma are the predicted joints' errors."""
        from .loops.joint_space import JointSpaceProblem
        robot, js = self._robot, self.joint_space
        measured, predicted = list(js["measured"]), list(js["predicted"])
        # the joints named (one error) before any closure: the problem checks them
        JointSpaceProblem(robot, self.q, {m: np.zeros(len(self.q)) for m in measured},
                          predicted, 1.0, params=self.params, source="sensitivity poses")
        cl = robot.closed_loop()
        model = robot.model
        Q = np.array([cl.solve(np.asarray(qi, float)) for qi in self.q])
        values = {m: Q[:, model.joints[model.getJointId(m)].idx_q] for m in measured}
        prob = JointSpaceProblem(robot, self.q, values, predicted, 1.0, params=self.params,
                                 source="sensitivity poses")
        ref = prob.residuals(np.zeros(prob.n), jacobian=False)[0]
        return prob, ref, prob._warm.copy()


def _pose_errors(prob, ref, x):
    pr = prob.predict(x)
    dp = np.linalg.norm(pr.p[1] - ref.p[1], axis=1)
    da = np.linalg.norm(orientation_residual(pr.R[1], ref.R[1]), axis=1)
    return dp, da


def _one_parameter(study: _Study, task):
    """(largest position error [m], largest orientation error [rad], largest index) that
    parameter i causes: one task. The index is eq. 37's E_pose (pose variant; the largest
    over the evaluations of the weighted sum, not the sum of the largest), the joint-space
    error [rad] (joint-space variant), NaN for "uniform-levels"."""
    i, tol = task
    prob, ref, closed = study.problem()
    rng = np.random.default_rng([study.seed, i])  # its own stream: the same on any worker
    nan = float("nan")
    if study.joint_space is not None:  # every task starts from the nominal closure
        prob._warm = closed.copy()
        npred = len(study.joint_space["predicted"])
        worst = 0.0
        for e in rng.normal(0.0, SIGMA_FRACTION * tol, study.samples):
            x = np.zeros(prob.n)
            x[i] = e
            r = prob.residuals(x, jacobian=False)[0]
            dq = np.linalg.norm((r - ref).reshape(-1, npred), axis=1)
            worst = max(worst, float(dq.max()))
        return nan, nan, worst
    if closed is not None:  # every task closes its loops from the nominal closure: the same
        prob._closed_cache = closed.copy()  # answer whichever tasks ran before on this worker
    if study.method == "uniform-levels":
        draws = rng.uniform(-tol, tol, study.levels)
        pos = ori = 0.0
        for e in draws:
            x = np.zeros(prob.n)
            x[i] = e
            dp, da = _pose_errors(prob, ref, x)
            pos, ori = max(pos, float(dp.max())), max(ori, float(da.max()))
        return pos, ori, nan
    wp, wo = study.weights
    pos = ori = worst = 0.0
    for e in rng.normal(0.0, SIGMA_FRACTION * tol, study.samples):
        x = np.zeros(prob.n)
        x[i] = e
        dp, da = _pose_errors(prob, ref, x)
        pos, ori = max(pos, float(dp.max())), max(ori, float(da.max()))
        worst = max(worst, float(np.max(wp * 1e3 * dp + wo * np.rad2deg(da))))
    return pos, ori, worst
