"""Monte Carlo one-at-a-time sensitivity of the end effector to each geometric parameter
(seed 002 §3, eq. 37).

For each parameter in turn (the others at nominal), random errors drawn uniformly within its
tolerance (declared by the robot, else 1 mm / 0.1 deg) move the marker at random
configurations; the parameter's sensitivity is the largest output error it causes: position
[m] and orientation [rad] of the marker, over ``samples`` (error, configuration) draws. The
ranking orders the parameters by position effect (orientation for orientation-only
markers); the reduced set keeps those whose largest effect reaches ``keep`` of the largest
one, the parameters a calibration of this robot should identify first.

The forward kinematics is the robot's own (loops closed for closed-loop robots), not a
linearization. Draws are organised as ``levels`` error values x ``samples // levels``
configurations per parameter, so that each model perturbation closes its loops once per
configuration. One task per parameter, in this process or on Dask (``scheduler``).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from .measurements.dataset import Measurements
from .measurements.pose import orientation_residual
from .problem import build_problem
from .progress import stage_messages
from .robot import Robot

log = logging.getLogger(__name__)


@dataclass
class Sensitivity:
    """Per parameter (``names``, ``units``, ``tolerances`` [m or rad]): the largest position
    error [m] and orientation error [rad] of the marker it causes; ``order``: indices, most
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

    def table(self) -> str:
        L = [f"one-at-a-time Monte Carlo sensitivity of {self.robot} ({self.params} model, "
             f"{self.samples} draws per parameter, errors uniform within their tolerances)",
             f"  {'rank':>4s} {'parameter':32s} {'tolerance':>14s} {'max position':>14s} "
             f"{'max orientation':>16s}"]
        for r, i in enumerate(self.order):
            tol = (f"{1e3 * self.tolerances[i]:.4g} mm" if self.units[i] == "m"
                   else f"{np.rad2deg(self.tolerances[i]):.4g} deg")
            mark = "" if self.names[i] in self.reduced else "   (below the reduced set)"
            L.append(f"  {r + 1:4d} {self.names[i]:32s} {tol:>14s} {1e3 * self.position[i]:11.4f} mm "
                     f"{np.rad2deg(self.orientation[i]):12.5f} deg{mark}")
        L.append(f"reduced set ({len(self.reduced)} of {len(self.names)}: effect at least "
                 f"{100 * self.keep:g} % of the largest): " + ", ".join(self.reduced))
        return "\n".join(L)

    def to_dict(self) -> dict:
        return {"robot": self.robot, "params": self.params, "samples": self.samples,
                "keep": self.keep, "reduced": self.reduced,
                "parameters": [{"name": self.names[i], "unit": self.units[i],
                                "tolerance": float(self.tolerances[i]),
                                "max_position_error_m": float(self.position[i]),
                                "max_orientation_error_rad": float(self.orientation[i]),
                                "rank": int(np.flatnonzero(self.order == i)[0]) + 1}
                               for i in range(len(self.names))]}

    def plot(self, path, overwrite: bool = False, protect=()) -> str:
        """A bar chart of the ranking (position effect [mm]), PNG."""
        import io

        from .io.files import atomic_write_bytes
        from .view.plots import figure
        fig = figure(figsize=(10, 0.25 * len(self.names) + 1.5))
        ax = fig.subplots()
        idx = self.order[::-1]
        colors = ["tab:blue" if self.names[i] in self.reduced else "tab:gray" for i in idx]
        ax.barh([self.names[i] for i in idx], 1e3 * self.position[idx], color=colors)
        ax.set_xlabel("largest marker position error [mm] (errors within tolerance)")
        ax.set_title(f"{self.robot}: one-at-a-time sensitivity ({self.samples} draws each); "
                     "blue: reduced set")
        ax.grid(axis="x", alpha=0.3)
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=100)
        return str(atomic_write_bytes(path, buf.getvalue(), overwrite, protect))


def sensitivity(robot: Robot, marker: str, params: str | None = None, samples: int = 1000,
                levels: int = 10, keep: float = 0.1, seed: int = 0, progress=None,
                scheduler: str | None = "serial", workers: int | None = None,
                verbose: bool = False) -> Sensitivity:
    """One-at-a-time Monte Carlo sensitivity (see the module docstring).

    Args:
        marker: the link whose pose is the output.
        params: the error model whose parameters are studied (default: the robot's declared
            physical parameters where it declares them, else "full").
        samples: draws per parameter (seed 002: M = 1000).
        scheduler: "serial" (this process, default), None or "local" (a pool of processes
            on this machine, ``workers`` of them) or a Dask scheduler's address: one task per
            parameter, each with its own seed, so the result is the same everywhere.
        verbose: "k of n tasks done" at INFO level on the ``kincal_pin.sensitivity`` logger
            (else DEBUG); ``progress(message)``, if given, is told the same.
    """
    robot.frame_id(marker)  # an unknown link is named before any work
    if params is None:
        params = "physical" if robot.kinematics.declares_parameters else "full"
    rng = np.random.default_rng(seed)
    n_conf = max(1, samples // levels)
    q = robot.kinematics.sample(n_conf, rng)
    study = _Study(robot, marker, params, q, levels, seed)
    prob = study.problem()[0]
    ng = prob.n_geometric
    tol = prob.tolerances()
    from .parallel import run_tasks
    tasks = [(i, float(tol[i])) for i in range(ng)]
    log_say = stage_messages(log, "sensitivity", verbose, timed=False)

    def say(message):
        log_say(message)
        if progress is not None:
            progress(message)
    out = run_tasks(_one_parameter, tasks, scheduler=scheduler, workers=workers, progress=say,
                    shared=study, desc="Monte Carlo sensitivity")
    pos, ori = np.array([o[0] for o in out]), np.array([o[1] for o in out])
    order = np.argsort(-pos, kind="stable")
    reduced = [prob.names[i] for i in order if pos[i] >= keep * pos.max()]
    return Sensitivity(robot.name, params, prob.names[:ng],
                       [p.unit for p in prob.parameters[:ng]], tol, pos, ori,
                       levels * n_conf, order, reduced, keep)


class _Study:
    """What the tasks of one study share: the robot, the problem of its parameters at the
    sampled configurations and the nominal prediction, built once where the study runs. On
    Dask the study is sent to each worker once (``run_tasks(shared=...)``) without them and
    the worker builds them again (the robot from its ``load_robot`` arguments)."""

    def __init__(self, robot, marker, params, q, levels, seed):
        self.load_args, self.marker, self.params, self.q = robot.load_args, marker, params, q
        self.levels, self.seed = levels, seed
        self._robot, self._built = robot, None

    def __getstate__(self):
        return {**self.__dict__, "_robot": None, "_built": None}

    def problem(self):
        """(problem, nominal prediction, nominal closed configurations or None)."""
        if self._built is None:
            import pinocchio as pin
            if self._robot is None:
                from .parallel import load_robot_of
                self._robot = load_robot_of(self.load_args)
            meas = Measurements.placeholder(self._robot.reading_names, self.q, {1: self.marker},
                                            source="sensitivity")
            prob = build_problem(self._robot, meas, self.params, base=pin.SE3.Identity(),
                                 markers={1: pin.SE3.Identity()})
            ref = prob.predict(np.zeros(prob.n))
            self._built = (prob, ref, prob._closed_cache)
        return self._built


def _one_parameter(study: _Study, task):
    """The largest position [m] and orientation [rad] error parameter i causes: one task."""
    i, tol = task
    levels, seed = study.levels, study.seed
    prob, ref, closed = study.problem()
    if closed is not None:  # every task closes its loops from the nominal closure: the same
        prob._closed_cache = closed.copy()  # answer whichever tasks ran before on this worker
    rng = np.random.default_rng([seed, i])  # its own stream: the same on any worker
    pos = ori = 0.0
    for e in rng.uniform(-tol, tol, levels):
        x = np.zeros(prob.n)
        x[i] = e
        pr = prob.predict(x)
        dp = np.linalg.norm(pr.p[1] - ref.p[1], axis=1).max()
        da = np.linalg.norm(orientation_residual(pr.R[1], ref.R[1]), axis=1).max()
        pos, ori = max(pos, float(dp)), max(ori, float(da))
    return pos, ori
