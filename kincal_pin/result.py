"""CalibrationResult: parameters, uncertainty, metrics, model choice; text and JSON."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from .fit import Fit
from .io.files import atomic_write_text
from .measurements.dataset import Measurements
from .parameters.base import display, unit_scale
from .parameters.models import PRIOR
from .problem import Sigmas
from .robot import Robot
from .rotations import matrix_to_rpy
from .selection import Selection


@dataclass
class ModelMetrics:
    """Figures of one model (nominal / frames / calibrated) on training and validation."""

    kind: str
    train: dict
    train_per_pose: dict
    validation: dict | None = None
    validation_per_pose: dict | None = None
    #: the calibrated model's own uncertainty at each training pose left out (leave-one-out)
    #: / at each held-out pose, in noise sigmas (``metrics.pose_uncertainty``): given for the
    #: calibrated model with validation data, else None
    train_uncertainty: list | None = None
    validation_uncertainty: list | None = None


def measurements_dict(meas) -> dict:
    """Measurements as JSON-ready lists (joint readings [rad], positions [m], rpy [rad])."""
    def marker(m):
        d = {"index": m.index, "frame": m.frame,
             "position_m": None if m.position is None else m.position.tolist(),
             "rpy_rad": None if m.rotation is None else matrix_to_rpy(m.rotation).tolist()}
        if m.contact is not None:  # a tool-point marker: its kind, targets and distances
            d.update(contact=m.contact, target=m.target.tolist(),
                     distance_m=None if m.distance is None else m.distance.tolist())
        return d
    return {"source": meas.source, "joint_names": meas.joint_names, "q_rad": meas.q.tolist(),
            "payload_kg": meas.payload_kg, "markers": [marker(m) for m in meas.markers]}


def measurements_from_dict(d: dict):
    from .measurements.dataset import from_arrays
    def spec(mk):
        if mk.get("contact") is not None:
            c = mk["contact"]
            out = {"frame": mk["frame"], {"distance": "pivot"}.get(c, c): np.array(mk["target"])}
            if mk.get("distance_m") is not None:
                out["distance"] = np.array(mk["distance_m"])
            return out
        return {"frame": mk["frame"],
                "position": None if mk["position_m"] is None else np.array(mk["position_m"]),
                "rpy": None if mk["rpy_rad"] is None else np.array(mk["rpy_rad"])}
    m = from_arrays(d["joint_names"], np.array(d["q_rad"]),
                    {mk["index"]: spec(mk) for mk in d["markers"]})
    m.source = d.get("source", "result file")
    m.payload_kg = float(d.get("payload_kg", 0.0))  # (files before it was recorded: none)
    return m


def _kinds():
    from .measurements.kinds import KINDS
    return KINDS


def se3_from_dict(d: dict) -> pin.SE3:
    H = np.array(d["matrix"])
    return pin.SE3(H[:3, :3], H[:3, 3])


def se3_dict(M: pin.SE3) -> dict:
    return {"matrix": M.homogeneous.tolist(), "xyz_m": M.translation.tolist(),
            "rpy_rad": matrix_to_rpy(M.rotation).tolist()}


@dataclass
class CalibrationResult:
    """The outcome of ``calibrate()``.

    Attributes:
        robot: the robot calibrated.
        params: the error model used ("frames", "offsets", "full", "dh", "mdh").
        fit: the final fit (problem, identifiability, solution, covariance).
        frames_fit: the frames-only fit (nominal geometry), the fair "before".
        sigmas: the weights used (position [m], orientation [rad]).
        metrics: {"nominal", "frames", "calibrated"} -> ModelMetrics.
        selection: cross-validation table when params="auto", else None.
        notes: what the user should know (ignored columns, skipped candidates, ...).
    """

    robot: Robot
    params: str
    fit: Fit
    frames_fit: Fit
    sigmas: Sigmas
    metrics: dict
    selection: Selection | None = None
    notes: list = field(default_factory=list)
    n_train: int = 0
    n_validation: int = 0
    validation: Measurements | None = None
    #: plausibility findings (``kincal_pin.diagnostics``); empty when nothing looks wrong
    diagnostics: list = field(default_factory=list)
    #: the whole calibration: residual evaluations (every fit, fold and metric), wall time [s]
    totals: dict = field(default_factory=dict)

    # ------------------------------------------------------------------ accessors
    @property
    def converged(self) -> bool:
        return self.fit.solution.converged

    @property
    def identifiability(self):
        return self.fit.identifiability

    def parameters(self) -> list[dict]:
        """One row per requested parameter: name, value, std (standard error), unit,
        identifiable. Parameters the data cannot identify have value 0 and std None, but
        with the minimum-norm representation (``fit.representation``), where they hold
        their least-norm share and its standard error."""
        prob, ida = self.fit.problem, self.fit.identifiability
        std = self.fit.std
        moved = self.fit.moved
        return [{"name": p.name, "value": float(self.fit.x[i]),
                 "std": float(std[i]) if moved[i] and np.isfinite(std[i]) else None,
                 "unit": p.unit,
                 "group": p.group, "identifiable": bool(ida.free[i])}
                for i, p in enumerate(prob.parameters)]

    def values(self) -> dict:
        return {p["name"]: p["value"] for p in self.parameters()}

    @property
    def base(self) -> pin.SE3:
        """Sensor-to-robot-base placement (robot base frame expressed in the sensor frame)."""
        return self.fit.base_placement()

    @property
    def markers(self) -> dict:
        """Marker placements on their links {k: SE3}."""
        return self.fit.marker_placements()

    def calibrated_model(self) -> tuple[pin.Model, np.ndarray]:
        """The corrected Pinocchio model and the joint offsets (tangent) to add to readings."""
        return self.fit.problem.model_at(self.fit.x)

    # ------------------------------------------------------------------ output
    def to_dict(self) -> dict:
        """The result file's content (``kincal_pin.result_schema.ResultFile``), JSON-ready."""
        ida = self.fit.identifiability
        sol = self.fit.solution
        from .result_schema import dump_result
        d = {
            "kincal_pin_version": __import__("kincal_pin").__version__,
            "robot": {"name": self.robot.name, "source": self.robot.source,
                      "urdf_path": str(self.robot.urdf_path) if self.robot.urdf_path else None,
                      "joints": self.robot.joint_names, "load": self.robot.load_args,
                      # the description's text (compensation refuses a result of another)
                      "description_sha256": self.robot.description_sha256()},
            "params": self.params,
            "residual": self.fit.problem.residual_kind,
            "n_train_poses": self.n_train,
            "n_validation_poses": self.n_validation,
            "markers": [{"index": m.index, "link": m.frame, "orientation": m.has_orientation}
                        for m in self.fit.problem.meas.markers],
            "sigmas": {"position_m": self.sigmas.position,
                       "orientation_rad": self.sigmas.orientation,
                       "estimated_from_residuals": self.sigmas.estimated},
            "identifiability": {
                "n_requested": len(ida.names), "rank": ida.rank,
                # (null: infinite, no identifiable parameter; JSON has no infinity)
                "condition_number": (ida.condition_number
                                     if np.isfinite(ida.condition_number) else None),
                "dropped": [{"name": x.name, "reason": x.reason,
                             "combined_with": [[n, c] for n, c in x.combined_with]}
                            for x in ida.dropped],
                # how the dropped parameters are held: "base" (at nominal) or
                # "minimum-norm" (their least-norm share, with its chi-square gain on the
                # training rows; parameters.representation)
                "representation": self.fit.representation,
                "representation_gain": self.fit.representation_gain,
                # what each tool-point kind's rows cannot see (measurements/<kind>.py)
                "blind_spots": {b.kind: _kinds()[b.kind].blind_spot
                                for b in self.fit.problem.layout
                                if b.kind in ("plane", "point", "distance")}},
            "parameters": self.parameters(),
            "correlations": [[a, b, r] for a, b, r in self.fit.correlations()],
            "uncertainty": {"ok": not self.fit.covariance_problem,
                            "problem": self.fit.covariance_problem},
            "base_in_sensor": se3_dict(self.base),
            "marker_on_link": {str(k): se3_dict(v) for k, v in self.markers.items()},
            # the tool-point kinds' targets (planes: unit normal and offset [m]; points and
            # pivots [m]) in the robot's base frame
            "targets": {k: v.tolist()
                        for k, v in self.fit.problem.target_values(self.fit.x).items()},
            "frames_only": {"base_in_sensor": se3_dict(self.frames_fit.base_placement()),
                            "marker_on_link": {str(k): se3_dict(v) for k, v in
                                               self.frames_fit.marker_placements().items()},
                            "targets": {k: v.tolist() for k, v in
                                        self.frames_fit.problem.target_values(
                                            self.frames_fit.x).items()}},
            "data": {"train": measurements_dict(self.fit.problem.meas),
                     "validation": (measurements_dict(self.validation)
                                    if self.validation is not None else None)},
            "solver": {"converged": sol.converged, "message": sol.message, "nfev": sol.nfev,
                       "cost": sol.cost, "history": sol.history, "dof": self.fit.dof,
                       **{f"total_{k}": v for k, v in self.totals.items()}},
            "metrics": {k: {"train": m.train, "validation": m.validation,
                            "train_per_pose": m.train_per_pose,
                            "validation_per_pose": m.validation_per_pose,
                            "train_uncertainty": m.train_uncertainty,
                            "validation_uncertainty": m.validation_uncertainty}
                        for k, m in self.metrics.items()},
            "selection": None,
            "notes": self.notes,
            "diagnostics": [dg.to_dict() for dg in self.diagnostics],
        }
        if self.selection is not None:
            d["selection"] = {"scheme": self.selection.scheme, "chosen": self.selection.chosen,
                              "candidates": [vars(s) for s in self.selection.scores],
                              "tie": self.selection.tie,
                              "rule": (self.selection.RULE_1SE if self.selection.rule == "1se"
                                       else self.selection.RULE),
                              "one_se_choice": self.selection.one_se,
                              # the scores' units (noise sigmas) and shrunk's chosen prior
                              "score_units": (None if self.selection.units is None else
                                              {"position_m": self.selection.units[0],
                                               "orientation_rad": self.selection.units[1]}),
                              "shrunk_prior": (None if self.selection.shrunk_prior is None else
                                               {"length_m": self.selection.shrunk_prior[0],
                                                "angle_rad": self.selection.shrunk_prior[1]})}
        return dump_result(d)

    def input_files(self) -> list:
        """Every file this result was made from (robot description and includes, CSVs):
        no output may replace one."""
        files: list[str | os.PathLike] = list(self.robot.input_files)
        for m in (self.fit.problem.meas, self.validation):
            if m is not None and m.source not in ("arrays", "simulation", "result file"):
                files.append(m.source)
        return files

    def to_json(self, path: str | os.PathLike, overwrite: bool = False):
        """Write everything as JSON (SI units, keys say _m / _rad)."""
        return atomic_write_text(path, json.dumps(self.to_dict(), indent=1) + "\n",
                                 overwrite=overwrite, protect=self.input_files())

    def export_urdf(self, path: str | os.PathLike, overwrite: bool = False, **kw):
        """Write the corrected URDF; returns its path and the export's notes, ``.path`` and
        ``.notes`` (see ``kincal_pin.export.export_urdf``). The result is not changed."""
        from .export import export_urdf
        return export_urdf(self, path, overwrite=overwrite, **kw)

    def export_origins_yaml(self, path: str | os.PathLike, overwrite: bool = False, **kw):
        """Write the corrected joint origins (x y z [m], roll pitch yaw [rad], and the delta
        from the nominal) as YAML, for a xacro that reads its origins from a file (see
        ``kincal_pin.export.origins_yaml``); returns the path. The result is not changed."""
        from .export import export_origins_yaml
        return export_origins_yaml(self, path, overwrite=overwrite, **kw)

    def export_xacro(self, path: str | os.PathLike, overwrite: bool = False, **kw):
        """Write the robot's xacro with the corrections written back into the origins and
        properties they came from; returns the path, ``.written``, ``.not_written`` (joint ->
        reason) and ``.notes`` (see ``kincal_pin.export.xacro_source``)."""
        from .export import export_xacro
        return export_xacro(self, path, overwrite=overwrite, **kw)

    def report(self) -> str:
        """A readable text report."""
        ida = self.fit.identifiability
        L = [f"kincal_pin calibration of {self.robot.name} ({self.robot.source})",
             f"  {self.n_train} training poses, {self.n_validation} validation poses; markers: "
             + ", ".join(f"{m.index} on {m.frame} ({m.kind})"
                         for m in self.fit.problem.meas.markers),
             *([f"  payload {self.fit.problem.meas.payload_kg:.4g} kg at the "
                f"{self.fit.problem.meas.markers[0].frame} origin (in the gravity torques)"]
               if self.fit.problem.meas.payload_kg else []),
             "  weights: sigma " + ", ".join(
                 ([f"position {self.sigmas.position * 1e3:.4g} mm"]
                  if {"position", "whitened"} & self.fit.problem.layout.groups() else [])
                 + ([f"orientation {np.rad2deg(self.sigmas.orientation):.4g} deg"]
                    if {"orientation", "whitened"} & self.fit.problem.layout.groups() else []))
             + f" ({'estimated from residuals' if self.sigmas.estimated else 'given'})", ""]
        if self.diagnostics:
            L += [f"DIAGNOSTICS: {len(self.diagnostics)} finding(s) to check before using this "
                  "result:"] + [f"  ! [{dg.code}] {dg.message}" for dg in self.diagnostics] + [""]
        if self.selection is not None:
            L += [self.selection.table(), ""]
        L += [f"model: {self.params}"]
        if self.fit.problem.residual_kind == "ik":
            weights = ("whitened by the pose noise" if self.fit.problem.ik_whiten else
                       "unweighted, each leg's own equations")
            L.append("residuals: actuator-space (closed-form inverse kinematics of each measured "
                     f"pose minus the readings [m], {weights}); metrics below "
                     "in pose space, loops closed")
        L += ["identifiability: " + ida.summary().replace("\n", "\n  ")]
        if self.fit.representation == "minimum-norm":
            L.append("  the parameters not identifiable hold their minimum-norm share "
                     "(tolerance-weighted) instead of their nominal value: it fits the training "
                     f"poses better by {self.fit.representation_gain:.1f} chi-square "
                     "(the dependencies hold only to first order)")
        from .measurements.kinds import KINDS
        for b in self.fit.problem.layout:  # what each kind of rows cannot see
            if b.kind in ("plane", "point", "distance"):
                L.append(f"  marker {b.marker} ({b.kind} rows, {KINDS[b.kind].description}): "
                         f"{KINDS[b.kind].blind_spot}")
        L.append("")
        L.append("metrics (position [mm]: RMS / mean / max; orientation [deg]: RMS / max):")
        if self.fit.problem.targets:
            L.append("  (tool-point markers: the error along what their rows measure, [mm])")
        for split in ("train", "validation"):
            for name, m in self.metrics.items():
                fig = getattr(m, split)
                if fig is None:
                    continue
                p = fig["position_m"]
                line = (f"  {split:10s} {name:10s} " + (
                    f"{1e3 * p['norm']['rms']:9.4f} {1e3 * p['norm']['mean']:9.4f} "
                    f"{1e3 * p['norm']['max']:9.4f}" if p else f"{'-':>9s} {'-':>9s} {'-':>9s}"))
                o = fig["orientation_rad"]
                if o:
                    line += (f"   {np.rad2deg(o['norm']['rms']):8.4f}"
                             f" {np.rad2deg(o['norm']['max']):8.4f}")
                L.append(line)
        if self.fit.covariance_problem:
            L += ["", "parameters (value; no standard errors: the covariance is not to be "
                  f"trusted, {self.fit.covariance_problem}):"]
        else:
            L += ["", "parameters (value ± standard error):"]
        shares = []
        for p in self.parameters():
            if p["group"] == "frames" or not (p["identifiable"] or p["value"] != 0.0):
                continue
            scale, unit = display(p["unit"])
            err = "" if p["std"] is None else f" ± {p['std'] * scale:.4f}"
            line = f"  {p['name']:32s} {p['value'] * scale:+10.4f}{err} {unit}"
            if p["identifiable"]:
                L.append(line)
            else:  # (hundreds on a closed-loop robot: the largest here, all in the file)
                shares.append((abs(p["value"]) / unit_scale(p["unit"], *PRIOR), line))
        if shares:
            shares.sort(key=lambda t: -t[0])
            L.append(f"  and {len(shares)} minimum-norm shares of the parameters not "
                     "identifiable (all in the result file), the largest against "
                     f"{PRIOR[0] * 1e3:g} mm / {np.rad2deg(PRIOR[1]):g} deg:")
            L += [line for _, line in shares[:5]]
        B = self.base
        L += ["", "base in sensor frame: xyz [m] " + np.array2string(B.translation, precision=5)
              + ", rpy [rad] " + np.array2string(matrix_to_rpy(B.rotation), precision=5)]
        for k, M in self.markers.items():
            L.append(f"marker {k} on its link: xyz [m] "
                     + np.array2string(M.translation, precision=5)
                     + ", rpy [rad] " + np.array2string(matrix_to_rpy(M.rotation), precision=5))
        corr = self.fit.correlations()
        if corr:
            L += ["", f"strongly correlated pairs (|rho| >= 0.95): {len(corr)}"]
            L += [f"  {a} ~ {b}: {r:+.3f}" for a, b, r in corr[:10]]
        L.append(f"\nsolver: {'converged' if self.converged else 'NOT converged'} "
                 f"(final fit: {self.fit.solution.nfev} evaluations): {self.fit.solution.message}")
        if self.totals:
            L.append(f"the whole calibration: {self.totals['residual_evaluations']} residual "
                     "evaluations (every fit, fold and figure) in "
                     f"{self.totals['wall_time_s']:.2f} s")
        if self.notes:
            L += ["", "notes:"] + [f"  - {n}" for n in self.notes]
        return "\n".join(L)
