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

    def __init__(self, d: dict, robot: Robot | None = None, source: str = "result"):
        self.d = d
        self.source = source
        if robot is None:
            load = d["robot"].get("load") or {"source": d["robot"]["source"]}
            robot = load_robot(load["source"], package_dirs=load.get("package_dirs", ()),
                               **load.get("xacro_args", {}))
        self.robot = robot
        self.params = d["params"]
        sig = Sigmas(d["sigmas"]["position_m"], d["sigmas"]["orientation_rad"], estimated=False)
        cal_base = se3_from_dict(d["base_in_sensor"])
        cal_mk = {int(k): se3_from_dict(v) for k, v in d["marker_on_link"].items()}
        nom_base = se3_from_dict(d["frames_only"]["base_in_sensor"])
        nom_mk = {int(k): se3_from_dict(v) for k, v in d["frames_only"]["marker_on_link"].items()}
        values = {p["name"]: p["value"] for p in d["parameters"]}
        self.splits = {}
        for split in ("train", "validation"):
            md = d["data"].get(split)
            if md is None:
                continue
            meas = measurements_from_dict(md)
            cal = build_problem(robot, meas, self.params, sig, base=cal_base, markers=cal_mk)
            unknown = sorted(set(values) - set(cal.names))
            if unknown:
                from ..result_schema import ResultFileError
                raise ResultFileError(f"{source}: key 'parameters': {unknown[0]!r} is not a "
                                      f"parameter of the {self.params!r} model of {robot.name}")
            x = np.array([values.get(n, 0.0) if i < cal.n_geometric else 0.0
                          for i, n in enumerate(cal.names)])
            nom = build_problem(robot, meas, "frames", sig, base=nom_base, markers=nom_mk)
            self.splits[split] = {"nominal": ModelState("nominal", nom, np.zeros(nom.n)),
                                  "calibrated": ModelState("calibrated", cal, x)}

    @classmethod
    def from_json(cls, path: str | os.PathLike) -> "ResultData":
        from ..result_schema import load_result
        return cls(load_result(path), source=str(path))

    @classmethod
    def from_result(cls, result) -> "ResultData":
        return cls(result.to_dict(), robot=result.robot)

    def errors(self, split: str = "train", model: str = "calibrated") -> dict:
        st = self.splits[split][model]
        return st.problem.errors(st.x)
