"""What compensation needs of a calibration: the tool frame on the calibrated and on the
nominal model, and the calibration's covariance.

``CalibratedTool.of(result)`` takes a ``CalibrationResult``, a result file's path or its
dict. The tool is one sensor marker of the calibration (its frame on its link, as
calibrated); targets are poses of that frame in the sensor frame (where the calibration's
measurements were: ``B T_link(q) M``) or in the robot base frame (``T_link(q) M``).

- *calibrated*: the corrected Pinocchio model (``result.calibrated_model()``: the geometry
  identified, the joint zero offsets), the calibrated base B and marker M;
- *nominal*: the nominal model with the frames-only fit's B and M (nominal geometry, frames
  calibrated: what a controller that knows only its nominal kinematics would command).

The covariance of the parameters (geometry and frames) is the calibration's, computed again
from the training data stored with the result: ``s^2 (J_f^T J_f)^-1`` over the identifiable
parameters, J the weighted identification Jacobian at the calibrated parameters (pose
residuals, loops closed), ``s^2`` the reduced chi-square (as ``fit.fit`` computes it).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..errors import KincalError
from ..measurements.dataset import Measurements
from ..problem import build_problem


class ResultMismatch(KincalError):
    """A result that is not of the robot the user means (another name or description)."""


def description_hash(robot) -> str:
    """``robot.description_sha256()``."""
    return robot.description_sha256()


@dataclass
class ToolSide:
    """The tool frame on one model.

    Attributes:
        name: "calibrated" or "nominal".
        chain: the link's kinematics on this model (``Kinematics.chain``).
        B: robot base in the sensor frame; M: the tool (marker) on its link.
        inverse: a closed-form inverse of the link's pose (PUS legs), or None.
    """

    name: str
    model: pin.Model
    dv: np.ndarray
    B: pin.SE3
    M: pin.SE3
    chain: object
    inverse: object = None


class ToolChain:
    """The tool frame (link x M) as a ``Chain``: poses in the robot base frame, local-twist
    Jacobians ``Ad(M^-1) J_link``."""

    def __init__(self, chain, M: pin.SE3):
        self.chain, self.n = chain, chain.n
        self._H = M.homogeneous
        self._A = M.inverse().action

    @classmethod
    def of(cls, side: ToolSide) -> ToolChain:
        return cls(side.chain, side.M)

    def poses(self, readings):
        H, J, ok = self.chain.poses(readings)
        return H @ self._H, self._A @ J, ok


class CalibratedTool:
    """The tool frame of a calibration on its calibrated and nominal models, and the
    parameters' covariance (see the module docstring).

    Attributes:
        robot: the result's robot; marker: the tool's marker index; link: its link.
        orientation: whether the marker measured orientation (pose targets allowed).
        calibrated, nominal: ``ToolSide``.
        covariance: (n, n) over the calibrated problem's parameters [units^2].
        sigmas: the calibration's noise (position [m], orientation [rad]).
    """

    def __init__(self, data, marker: int | None = None, source: str = "result"):
        d, robot = data.d, data.robot
        self.source, self.robot, self.d = source, robot, d
        stored = d["robot"].get("joints")
        if stored is not None and list(stored) != list(robot.joint_names):
            raise ResultMismatch(f"{source}: made on a robot with joints {stored}, but "
                                 f"{robot.name!r} loads with {robot.joint_names}")
        h = d["robot"].get("description_sha256")
        if h is not None and h != description_hash(robot):
            raise ResultMismatch(f"{source}: made on another description of {robot.name!r} "
                                 f"(sha256 {h[:12]}..., the one loaded now "
                                 f"{description_hash(robot)[:12]}...): calibrate again")
        md = d["data"]["train"]["markers"]
        if any(m.get("contact") is not None for m in md):
            raise KincalError(f"{source}: a calibration with tool-point markers (plane, point, "
                              "distance) has no sensor frame to command in; compensation "
                              "needs a position or pose marker")
        sensors = [m for m in d["markers"] if any(x["index"] == m["index"] and
                                                  x["position_m"] is not None for x in md)]
        if marker is None:
            if not sensors:
                raise KincalError(f"{source}: no marker measured positions: no tool to command")
            marker = sensors[0]["index"]
        info = next((m for m in sensors if m["index"] == marker), None)
        if info is None:
            raise KincalError(f"{source}: no position marker {marker} (markers: "
                              f"{', '.join(str(m['index']) for m in sensors)})")
        self.marker, self.link, self.orientation = marker, info["link"], bool(info["orientation"])
        self.fid = robot.frame_id(self.link)
        st = data.splits["train"]
        cal, nom = st["calibrated"], st["nominal"]
        self.params = d["params"]
        self.problem, self.x = cal.problem, cal.x
        kin = robot.kinematics
        model, dv = cal.problem.model_at(cal.x)
        Bc, Mc = cal.problem._frame_placements(cal.x)
        Bn, Mn = nom.problem._frame_placements(nom.x)
        from ..parameters import models
        # a closed form holds where the error model keeps its structure (PUS legs: rail, U
        # joint centre, link, S joint; ``Model.ik``): else the loops are closed numerically
        self.calibrated = ToolSide("calibrated", model, dv, Bc, Mc[marker],
                                   kin.chain(model, dv, self.fid),
                                   kin.closed_form_inverse(model, dv, self.fid)
                                   if models.get(self.params).ik else None)
        nmodel = robot.model
        ndv = np.zeros(nmodel.nv)
        self.nominal = ToolSide("nominal", nmodel, ndv, Bn, Mn[marker],
                                kin.chain(nmodel, ndv, self.fid),
                                kin.closed_form_inverse(nmodel, ndv, self.fid))
        self.sigmas = (float(d["sigmas"]["position_m"]), float(d["sigmas"]["orientation_rad"]))
        self._covariance: np.ndarray | None = None

    @classmethod
    def of(cls, result, marker: int | None = None, package_dirs=()) -> CalibratedTool:
        """From a ``CalibrationResult``, a result file's path, or a result dict."""
        from ..view.data import ResultData
        if isinstance(result, (str, os.PathLike)):
            return cls(ResultData.from_json(result, package_dirs=package_dirs), marker,
                       str(result))
        if isinstance(result, dict):
            return cls(ResultData(result, package_dirs=package_dirs), marker)
        return cls(ResultData.from_result(result), marker, "result")

    # ------------------------------------------------------------------ covariance
    @property
    def covariance(self) -> np.ndarray:
        """(n, n) covariance of the calibrated problem's parameters (module docstring)."""
        if self._covariance is None:
            prob, x = self.problem, self.x
            r, J = prob.residuals(x, jacobian=True)
            ident = {p["name"]: p["identifiable"] for p in self.d["parameters"]}
            free = np.array([ident.get(n, False) for n in prob.names])
            idx = np.flatnonzero(free)
            dof = max(prob.n_residuals - idx.size, 1)
            s2 = float(r @ r) / dof
            Jf = J[:, idx]
            C = np.zeros((prob.n, prob.n))
            C[np.ix_(idx, idx)] = s2 * np.linalg.pinv(Jf.T @ Jf)
            self._covariance = C
        return self._covariance

    def sensitivity(self, readings: np.ndarray, frame: str = "sensor") -> np.ndarray:
        """(N, k, n) derivatives of the tool pose at readings (N, n_readings) with respect
        to the calibrated parameters: rows position [m] (3) and, for a pose marker,
        orientation [rad] (3, the rotation vector in the tool's axes), from the
        identification Jacobian's rows at those poses (the calibration's own derivatives).
        ``frame="base"``: the sensor-to-base frame's columns zero (the base frame is the
        robot model's)."""
        d = self.d
        markers = {m["index"]: m["link"] for m in d["markers"]}
        ori = {m["index"]: m["orientation"] for m in d["markers"]}
        meas = Measurements.placeholder(self.robot.reading_names, readings, markers,
                                        orientation=True, source="compensation")
        for m in meas.markers:  # each marker as it was measured
            if not ori[m.index]:
                m.rotation = None
        prob = build_problem(self.robot, meas, self.params, self.problem.sigmas,
                             base=self.problem.base.reference,
                             markers={k: b.reference for k, b in self.problem.markers.items()})
        if prob.names != self.problem.names:
            raise KincalError(f"{self.source}: the parameters at the commanded poses differ "
                              "from the calibration's")
        _, J = prob.residuals(self.x, jacobian=True, kinematic=True)
        parts = []
        for b in prob.layout.of_marker(self.marker):
            rows = J[b.rows] * prob.layout.sigma_of(b, prob.sigmas)
            parts.append(rows.reshape(len(readings), b.per_pose, prob.n))
        S = np.concatenate(parts, axis=1)
        if frame == "base":
            S[:, :, prob.base_cols] = 0.0
        return S

    def predicted_errors(self, readings: np.ndarray, frame: str = "sensor"):
        """Standard errors at the commands (N,): position [m] (the RMS of the error's norm,
        sqrt(trace(S_p C S_p^T))) and angle [rad] (NaN for a position marker), where the
        calibration's remaining uncertainty puts the tool (not counting measurement noise)."""
        S = self.sensitivity(readings, frame)
        C = self.covariance
        T = S @ C
        v = np.einsum("nkp,nkp->nk", T, S)
        pos = np.sqrt(np.clip(v[:, :3].sum(1), 0, None))
        ang = (np.sqrt(np.clip(v[:, 3:6].sum(1), 0, None)) if v.shape[1] >= 6
               else np.full(len(v), np.nan))
        return pos, ang
