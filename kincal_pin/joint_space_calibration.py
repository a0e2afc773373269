"""Joint-space identification from measured joint angles (seed 002 eq. 39), as a job:
data -> problem (``loops.joint_space.JointSpaceProblem``) -> identifiable set -> LM ->
figures, report, JSON. ``kincal calibrate ROBOT DATA.csv --joint-space PREDICTED``.

The data (``read_joint_space_csv``): per pose the readings of every actuated joint (columns
named as the robot's actuated joints [rad or m]) and the values of the tree joints a sensor
gives (any other joint of the robot [rad or m]: seed 002's attitude sensor gives the wrist
platform's ``wrist_beta``, ``wrist_gamma``). With the sensed joints imposed and the actuated
joints other than ``predicted`` at their readings, the loops predict the ``predicted``
readings; the residual is predicted minus read [rad or m]. No marker, no frames.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field

import numpy as np

from .errors import MeasurementError, ModelError
from .loops.joint_space import JointSpaceProblem
from .parameters.subset import ParameterSubset, is_pattern_list, split_patterns
from .robot import Robot, load_robot

#: the error models a joint-space problem takes (``JointSpaceProblem(params=)``)
MODELS = ("physical", "full", "offsets")


@dataclass(frozen=True)
class JointSpaceData:
    """Readings (N, n_actuated) in the robot's actuated order and {sensed joint: (N,)}."""

    readings: np.ndarray
    sensed: dict
    source: str = "arrays"
    notes: tuple = ()

    def __len__(self) -> int:
        return len(self.readings)


def read_joint_space_csv(path, robot: Robot) -> JointSpaceData:
    """The joint-space CSV: one column per actuated joint (the readings) and one per sensed
    tree joint (every other column naming a joint of the robot); other columns are ignored
    (noted). Errors name the file, row and column."""
    from .measurements.csv_io import csv_header, read_joint_csv
    header = csv_header(path)
    actuated = list(robot.reading_names)
    joints = set(robot.joint_names) | {robot.model.names[j] for j in range(1, robot.model.njoints)}
    sensed = [h for h in header if h in joints and h not in actuated]
    if not sensed:
        raise MeasurementError("no sensed joint column: a joint-space CSV gives, besides the "
                               f"readings ({', '.join(actuated)}), the values of the joints a "
                               "sensor measures (columns named as those joints, e.g. "
                               "wrist_beta, wrist_gamma)", source=str(path))
    values = read_joint_csv(path, actuated + sensed)
    ignored = [h for h in header if h not in actuated and h not in sensed]
    notes = (f"{path}: column(s) {', '.join(ignored)} ignored (neither a reading nor a "
             "joint of the robot)",) if ignored else ()
    n = len(actuated)
    return JointSpaceData(values[:, :n], {s: values[:, n + i] for i, s in enumerate(sensed)},
                          str(path), notes)


@dataclass
class JointSpaceResult:
    """The outcome of ``calibrate_joint_space``."""

    robot: Robot
    problem: JointSpaceProblem
    free: np.ndarray
    x: np.ndarray
    std: np.ndarray
    converged: bool
    nfev: int
    message: str
    rank: int
    condition_number: float
    dropped: list
    metrics: dict
    notes: list = field(default_factory=list)
    seconds: float = 0.0

    def parameters(self) -> list[dict]:
        return [{"name": p.name, "unit": p.unit, "group": p.group, "value": float(v),
                 "std": float(s) if f else None, "identifiable": bool(f)}
                for p, v, s, f in zip(self.problem.parameters, self.x, self.std, self.free,
                                      strict=True)]

    def report(self) -> str:
        p = self.problem
        L = [f"kincal_pin joint-space identification of {self.robot.name} (seed 002 eq. 39)",
             f"  {len(p.readings)} training poses; sensed joints {', '.join(p.measured_names)}; "
             f"predicted readings {', '.join(p.predicted)}; the other readings imposed",
             f"model: {p.kind}" + (f" + reading polynomial of degree {p.poly}"
                                   if p.poly is not None else ""),
             f"identifiability: {len(p.names)} parameters requested, {self.rank} identifiable, "
             f"condition number {self.condition_number:.3g}"]
        L += [f"    not identifiable: {d}" for d in self.dropped[:20]]
        L += ["", "predicted minus read [deg for angles, mm for lengths]: RMS / max per "
              "predicted joint"]
        for split in ("train", "validation"):
            for model in ("nominal", "calibrated"):
                m = self.metrics.get(split, {}).get(model)
                if m is not None:
                    L.append(f"  {split:10s} {model:10s} " + "   ".join(
                        f"{j} {_show(v['rms'], v['unit'])} / {_show(v['max'], v['unit'])}"
                        for j, v in m.items()))
        L += ["", "parameters (value ± standard error):"]
        from .result import display
        for q in self.parameters():
            if q["identifiable"]:
                scale, unit = display(q["unit"])
                L.append(f"  {q['name']:32s} {q['value'] * scale:+10.4f} ± "
                         f"{q['std'] * scale:.4f} {unit}")
        L.append(f"\nsolver: {'converged' if self.converged else 'NOT converged'} "
                 f"({self.nfev} evaluations, {self.seconds:.2f} s): {self.message}")
        if self.notes:
            L += ["", "notes:"] + [f"  - {n}" for n in self.notes]
        return "\n".join(L)

    def to_dict(self) -> dict:
        p = self.problem
        return {"kind": "joint_space", "robot": self.robot.name, "params": p.kind,
                "poly": p.poly, "sensed": p.measured_names, "predicted": p.predicted,
                "n_train_poses": len(p.readings), "sigma": p.sigma,
                "identifiability": {"rank": self.rank, "condition_number": self.condition_number,
                                    "dropped": self.dropped},
                "parameters": self.parameters(), "metrics": self.metrics,
                "solver": {"converged": self.converged, "nfev": self.nfev,
                           "message": self.message, "seconds": self.seconds},
                "notes": self.notes}

    def to_json(self, path, overwrite: bool = False, protect=()):
        from .io.files import atomic_write_text
        return atomic_write_text(path, json.dumps(self.to_dict(), indent=1) + "\n",
                                 overwrite=overwrite, protect=[*self.robot.input_files, *protect])


def _show(v: float, unit: str) -> str:
    return f"{np.rad2deg(v):.4f}" if unit == "rad" else f"{1e3 * v:.4f}"


def _figures(problem, x) -> dict:
    """{predicted joint: {rms, max, unit}} of predicted minus read readings at ``x``."""
    r, _ = problem.residuals(x, jacobian=False)
    e = (r * problem.sigma).reshape(len(problem.readings), len(problem.predicted))
    units = {j: _unit(problem.robot, j) for j in problem.predicted}
    return {j: {"rms": float(np.sqrt(np.mean(e[:, i] ** 2))), "max": float(np.abs(e[:, i]).max()),
                "unit": units[j]} for i, j in enumerate(problem.predicted)}


def _unit(robot, joint: str) -> str:
    import pinocchio as pin
    jm = robot.model.joints[robot.model.getJointId(joint)]
    return "m" if "Prismatic" in jm.shortname() or isinstance(jm, pin.JointModelPX) else "rad"


def _model_of(robot, data, predicted, params, sigma, poly):
    """The model of ``params``: one of MODELS, auto (physical where the robot declares
    parameters, else full), or names / globs (the first of MODELS that has them all)."""
    from .loops.joint_space import JointSpaceProblem

    def problem(kind):
        return JointSpaceProblem(robot, data.readings, data.sensed, predicted, sigma,
                                 params=kind, poly=poly, source=data.source)

    if params == "auto":
        return problem("physical" if robot.kinematics.declares_parameters else "full"), None
    if params in MODELS:
        return problem(params), None
    if not is_pattern_list(params):
        raise ModelError(f"params {params!r}: joint-space identification takes "
                         f"{', '.join(MODELS)}, auto, or parameter names / globs")
    patterns = split_patterns(params)
    first = None
    for kind in MODELS:
        if kind == "physical" and not robot.kinematics.declares_parameters:
            continue
        p = problem(kind)
        first = first or p
        try:
            ParameterSubset(patterns).held(p.names)
        except ModelError:
            continue
        return p, patterns
    ParameterSubset(patterns).held(first.names, first.kind)  # raises, listing the names
    raise AssertionError("unreachable")


def calibrate_joint_space(robot: Robot | str, data: JointSpaceData, predicted: list[str],
                          params: str = "auto", sigma: float = 1e-4, poly: int | None = None,
                          validation: JointSpaceData | None = None, only=None,
                          exclude=None) -> JointSpaceResult:
    """Identify a closed-loop mechanism's parameters in joint space (see the module
    docstring).

    Args:
        robot: a robot with loops.
        data: readings and sensed joints (``read_joint_space_csv`` or ``JointSpaceData``).
        predicted: the actuated joints whose readings the loops predict (as many as the
            sensed joints).
        params: physical, full, offsets, auto (physical where declared, else full) or
            names / globs of one of them ("wrist*").
        sigma: standard deviation of a predicted reading [rad or m]: the weight (the
            standard errors are scaled by the residuals' own level).
        poly: degree of a polynomial reading error per predicted joint (None: none).
        validation: held-out data for the figures.
        only, exclude: a parameter subset (``parameters.subset``), the others at nominal.
    """
    from .identifiability import analyze
    from .solvers.lm import solve
    t0 = time.perf_counter()
    if not isinstance(robot, Robot):
        robot = load_robot(robot)
    predicted = list(predicted)
    if len(predicted) != len(data.sensed):
        raise MeasurementError(f"{len(data.sensed)} sensed joint(s) ({', '.join(data.sensed)}) "
                               f"predict as many readings; {len(predicted)} given "
                               f"({', '.join(predicted)})", source=data.source)
    prob, patterns = _model_of(robot, data, predicted, params, sigma, poly)
    if patterns and only:
        raise ModelError(f"params {params!r} names the parameters already: give only= with a "
                         "model name")
    subset = ParameterSubset(patterns or only or (), exclude or ())
    held = subset.held(prob.names, prob.kind) if subset else np.zeros(prob.n, bool)
    _, J0 = prob.residuals(np.zeros(prob.n))
    keep = np.flatnonzero(~held)
    ida = analyze(J0[:, keep], [prob.names[i] for i in keep],
                  [prob.parameters[i].group for i in keep])
    free = np.zeros(prob.n, bool)
    free[keep[ida.free]] = True
    if prob.n_residuals <= free.sum():
        from .errors import NotEnoughData
        raise NotEnoughData(len(data), int(free.sum()), len(predicted), source=data.source)
    sol = solve(prob, np.zeros(prob.n), free, condition=ida.condition_number)
    r, J = prob.residuals(sol.x)
    idx = np.flatnonzero(free)
    dof = prob.n_residuals - idx.size
    Jf = J[:, idx]
    cov = (r @ r / dof) * np.linalg.pinv(Jf.T @ Jf)
    std = np.zeros(prob.n)
    std[idx] = np.sqrt(np.clip(np.diag(cov), 0, None))
    metrics = {"train": {"nominal": _figures(prob, np.zeros(prob.n)),
                         "calibrated": _figures(prob, sol.x)}}
    if validation is not None:
        from .loops.joint_space import JointSpaceProblem
        vp = JointSpaceProblem(robot, validation.readings, validation.sensed, predicted, sigma,
                               params=prob.kind, poly=poly, source=validation.source)
        metrics["validation"] = {"nominal": _figures(vp, np.zeros(vp.n)),
                                 "calibrated": _figures(vp, sol.x)}
    notes = list(robot.notes) + list(data.notes)
    if subset:
        notes.append(f"parameter subset ({subset.describe()}): {int(held.sum())} of the "
                     f"{prob.n} parameters held at nominal")
    dropped = [f"{d.name}: {d.reason}" + (" with " + ", ".join(
        f"{n} ({c:+.3g})" for n, c in d.combined_with) if d.combined_with else "")
        for d in ida.dropped]
    return JointSpaceResult(robot, prob, free, sol.x, std, bool(sol.converged), int(sol.nfev),
                            sol.message, int(free.sum()), float(ida.condition_number), dropped,
                            metrics, notes, time.perf_counter() - t0)


__all__ = ["JointSpaceData", "JointSpaceResult", "MODELS", "calibrate_joint_space",
           "read_joint_space_csv"]
