"""What a view or a report needs of a calibration, from a result file or a live result.

``ResultData`` rebuilds, from ``result.json`` alone, the robot, the measurements and the two
models to compare: *nominal* (nominal geometry, frames-only fit: the fair "before") and
*calibrated*. Their predictions reproduce the figures stored in the file.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..problem import Problem, Sigmas, build_problem
from ..result import measurements_from_dict, se3_from_dict
from ..robot import Robot, load_robot


@dataclass
class ModelState:
    """One model: a problem on some measurements and its parameter vector."""

    name: str
    problem: Problem
    x: np.ndarray

    @property
    def base(self) -> pin.SE3:
        """Robot base in the sensor frame."""
        return self.problem.base.placement(self.problem.split(self.x)[1])

    def configurations(self) -> np.ndarray:
        """Pinocchio configurations with this model's joint offsets applied."""
        return self.problem.closed_configurations(self.x)


class ResultData:
    """A calibration result ready to draw: robot, data, nominal and calibrated models.

    Attributes:
        d: the result as a dict (the JSON content).
        robot: the robot, rebuilt with the arguments it was loaded with.
        splits: {"train": {...}, "validation": {...}} -> {"nominal": ModelState,
            "calibrated": ModelState}.
    """

    def __init__(self, d: dict, robot: Robot | None = None, source: str = "result",
                 package_dirs=()):
        self.d = d
        self.source = source
        #: package folders the result file names but that were not given: never used
        self.ignored_package_dirs: list[str] = []
        if robot is None:
            robot = self._load(d, source, package_dirs)
        self.robot = robot
        self.params = d["params"]
        sig = Sigmas(d["sigmas"]["position_m"], d["sigmas"]["orientation_rad"], estimated=False)
        cal_base = se3_from_dict(d["base_in_sensor"])
        cal_mk = {int(k): se3_from_dict(v) for k, v in d["marker_on_link"].items()}
        nom_base = se3_from_dict(d["frames_only"]["base_in_sensor"])
        nom_mk = {int(k): se3_from_dict(v) for k, v in d["frames_only"]["marker_on_link"].items()}
        values = {p["name"]: p["value"] for p in d["parameters"]}
        # the tool-point kinds' targets, as the references of the rebuilt problems
        cal_t = {k: np.array(v) for k, v in d.get("targets", {}).items()}
        nom_t = {k: np.array(v) for k, v in d["frames_only"].get("targets", {}).items()}
        self.splits = {}
        for split in ("train", "validation"):
            md = d["data"].get(split)
            if md is None:
                continue
            meas = measurements_from_dict(md)
            cal = build_problem(robot, meas, self.params, sig, base=cal_base, markers=cal_mk,
                                targets=cal_t)
            unknown = sorted(set(values) - set(cal.names))
            if unknown:
                from ..result_schema import ResultFileError
                raise ResultFileError(f"{source}: key 'parameters': {unknown[0]!r} is not a "
                                      f"parameter of the {self.params!r} model of {robot.name}")
            x = np.array([values.get(n, 0.0) if i < cal.n_geometric else 0.0
                          for i, n in enumerate(cal.names)])
            nom = build_problem(robot, meas, "frames", sig, base=nom_base, markers=nom_mk,
                                targets=nom_t)
            self.splits[split] = {"nominal": ModelState("nominal", nom, np.zeros(nom.n)),
                                  "calibrated": ModelState("calibrated", cal, x)}

    def _load(self, d: dict, source: str, package_dirs) -> Robot:
        """The result's robot, loaded as if named on the command line: its own folders and
        ``package_dirs`` (the caller's, ``--package-dir``) only. A result file is data, not
        authority: the package folders it records are never added (one naming ``/`` would
        let the description read, and a static page embed, any file)."""
        from ..errors import RobotLoadError

        load = d["robot"].get("load") or {"source": d["robot"]["source"]}
        given = {os.path.realpath(p) for p in package_dirs}
        self.ignored_package_dirs = [p for p in load.get("package_dirs", ())
                                     if os.path.realpath(p) not in given]
        try:
            return load_robot(load["source"], package_dirs=list(package_dirs),
                              **load.get("xacro_args", {}))
        except RobotLoadError as exc:
            if not self.ignored_package_dirs:
                raise
            where = exc.source if exc.line is None else f"{exc.source}:{exc.line}"
            text = str(exc)
            text = text[len(where) + 2:] if text.startswith(where + ": ") else text
            raise RobotLoadError(
                exc.source, f"{text} (the result file {source} was made with the package "
                f"folder(s) {', '.join(self.ignored_package_dirs)}, which a result file cannot "
                "grant: give the ones you trust with --package-dir)", exc.line) from None

    @classmethod
    def from_json(cls, path: str | os.PathLike, package_dirs=()) -> ResultData:
        """Rebuild from a result file; its robot may read only inside its own folders and
        ``package_dirs`` (see ``_load``)."""
        from ..result_schema import load_result
        return cls(load_result(path), source=str(path), package_dirs=package_dirs)

    @classmethod
    def from_result(cls, result) -> ResultData:
        return cls(result.to_dict(), robot=result.robot)

    def errors(self, split: str = "train", model: str = "calibrated") -> dict:
        st = self.splits[split][model]
        return st.problem.errors(st.x)
