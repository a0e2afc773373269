"""build_problem(): stack residuals and analytic Jacobians of one candidate error model.

Parameter vector ``x`` = [geometric blocks..., base twist (6), marker twists (6 or 3 each)].
Predicted marker pose in the sensor frame:

    S_T_m(q) = B * oMf(q; geometry) * M_k        B = B_ref exp6(zeta), M_k = M_ref exp6(eta)

Residuals are weighted by the sigmas: position [m] / sigma_position [m], orientation [rad] /
sigma_orientation [rad], so the weighted residual is dimensionless.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from . import allocator, counters, lie
from .errors import InvalidArgument, ModelError
from .fast_path import PoseRows, compose
from .measurements.dataset import Measurements
from .measurements.kind import TargetBlock, ToolPointKind
from .measurements.kinds import KINDS, tool_kind
from .measurements.layout import RowLayout
from .measurements.pose import Orientation
from .measurements.position import Position
from .parameters import ErrorModel, FrameBlock, Parameter, models
from .parameters.models import COMPLIANCE_PRIOR, PRIOR  # noqa: F401 (public names here too)
from .robot import Robot

#: the error models' names in simplicity order, from the registry (``parameters.models``)
CANDIDATES = models.names()
#: the candidates ``params="auto"`` cross-validates (shrunk with its prior's width chosen by
#: the same folds: ``selection.PRIOR_SCALES``)
AUTO_CANDIDATES = models.names(auto=True)


@dataclass
class Sigmas:
    """Measurement noise used as weights: position [m], orientation [rad]."""

    position: float = 1e-3
    orientation: float = 1e-2
    estimated: bool = True  # True: re-estimated from residuals; False: given by the user

    def __post_init__(self):
        if not all(v > 0 and np.isfinite(v) for v in (self.position, self.orientation)):
            raise InvalidArgument(f"sigmas must be positive and finite, got position="
                                  f"{self.position} m, orientation={self.orientation} rad")

    @classmethod
    def given(cls, sigmas: Sigmas | tuple[float, float] | None) -> Sigmas | None:
        """The user's noise: a ``Sigmas``, a (position [m], orientation [rad]) pair (fixed
        weights: ``estimated=False``), or None (estimated from the residuals)."""
        return cls(*sigmas, estimated=False) if isinstance(sigmas, tuple) else sigmas


@dataclass
class Prediction:
    """Predicted marker poses (sensor frame) per marker index: R (N,3,3), p (N,3)."""

    R: dict = field(default_factory=dict)
    p: dict = field(default_factory=dict)


class _ThreadEvaluations:
    """``Problem.evaluations``: ``counters.evaluations()``, the calling thread's residual
    evaluations (kept for code that read the former process-wide class counter)."""

    def __get__(self, obj, owner=None) -> int:
        return counters.evaluations()


def _tool(kind: str) -> ToolPointKind:
    """The tool-point kind ``kind`` of a target (planes, points, pivots)."""
    k = KINDS[kind]
    assert isinstance(k, ToolPointKind)
    return k


class Problem:
    """One identification problem: robot, measurements, error model, frames, weights.

    Inspect it before solving: ``parameters``, ``len(problem)``, ``jacobian(x)``.
    """

    #: residual evaluations done by the calling thread so far (read-only; count a call's own
    #: with ``counters.counting()``)
    evaluations = _ThreadEvaluations()

    def __init__(self, robot: Robot, meas: Measurements, blocks: list[ErrorModel],
                 base: FrameBlock, markers: dict[int, FrameBlock], sigmas: Sigmas,
                 kind: str, residual: str = "pose", ik: dict | None = None,
                 targets: Sequence[TargetBlock] = ()):
        allocator.from_environment()  # glibc's thresholds only if KINCAL_MALLOPT=1 asks
        self.robot, self.meas, self.blocks, self.kind = robot, meas, blocks, kind
        #: "pose": measured minus predicted marker poses; "ik": actuator values predicted by
        #: the closed-form inverse kinematics of the measured pose minus the readings
        self.residual_kind = residual
        self._n_meas_rows: int | None = None
        #: residual "ik": the legs and actuated indices (``_check_ik``), given at construction
        self._ik: dict | None = None if ik is None else dict(ik)
        #: (whitening matrices or None,) once the first "ik" evaluation made them
        self._ik_w: tuple[np.ndarray | None] | None = None
        #: "ik" residuals whitened by the pose noise (generalized least squares; default) or
        #: plain actuator differences [m] (each row one leg only: chain-by-chain solutions)
        self.ik_whiten = True
        self.base, self.markers, self.sigmas = base, markers, sigmas
        #: (x, errors at x) of the last errors() call
        self._errors: tuple[np.ndarray, dict] | None = None
        #: (x, sigmas, pose residuals) of the last evaluation
        self._last_residuals: tuple[np.ndarray, tuple[float, float], np.ndarray] | None = None
        self.nominal = robot.model
        self.qs = meas.bind(robot)
        self.frame_ids = {m.index: robot.frame_id(m.frame) for m in meas.markers}
        self._uniq_frames = sorted(set(self.frame_ids.values()))
        #: the unknown targets of tool-point markers (planes, points, pivots), after the markers
        self.targets = list(targets)
        sizes = ([len(b) for b in blocks] + [len(base)]
                 + [len(markers[m.index]) for m in meas.markers] + [len(t) for t in self.targets])
        self._slices, start = [], 0
        for s in sizes:
            self._slices.append(slice(start, start + s))
            start += s
        self.n = start
        self.parameters: list[Parameter] = (
            [p for b in blocks for p in b.parameters] + base.parameters
            + [p for m in meas.markers for p in markers[m.index].parameters]
            + [p for t in self.targets for p in t.parameters])
        nm = len(blocks) + 1 + len(meas.markers)
        #: {target name: its columns}
        self.target_cols = {t.name: sl
                            for t, sl in zip(self.targets, self._slices[nm:], strict=True)}
        self.n_geometric = sum(len(b) for b in blocks)
        self._static = None  # link poses of a model without geometric blocks (constant)
        self._closed_cache = None  # closed configurations of the last evaluation (loops)
        self._prior_idx, self._prior_w = np.zeros(0, int), np.zeros(0)
        #: True for the geometric parameters held at nominal by a parameter subset
        #: (``build_problem(subset=)``: ablations), never estimated
        self.held = np.zeros(self.n, bool)
        #: (structure, pin.Data) reused by every evaluation (_work_data)
        self._data: tuple[tuple[int, int], pin.Data] | None = None
        #: the perturbed model of the last evaluation (_perturbed_work_model)
        self._wmodel: pin.Model | None = None
        self._q_rows: list | None = None  # the readings as a list of rows (reading_rows)
        self._layout: RowLayout | None = None
        self._plans: dict = {}  # per-pose calls of _link_poses, with and without the Jacobian
        #: the pose rows of residuals() (``fast_path.PoseRows``), made on the first call
        self._rows: PoseRows | None = None

    # ------------------------------------------------------------------ helpers
    @property
    def names(self) -> list[str]:
        return [p.name for p in self.parameters]

    @property
    def known_mask(self) -> np.ndarray:
        """True for the parameters of frames the user gave as known (never estimated)."""
        out = np.zeros(self.n, bool)
        nb = len(self.blocks)
        blocks = [self.base] + [self.markers[m.index] for m in self.meas.markers]
        for blk, sl in zip(blocks, self._slices[nb:], strict=False):
            out[sl] = blk.known
        return out

    @property
    def fixed_mask(self) -> np.ndarray:
        """True for every parameter never estimated: the known frames' and those a
        parameter subset holds at nominal."""
        return self.known_mask | self.held

    def __len__(self) -> int:
        return self.n

    @property
    def reading_rows(self) -> list:
        """The configurations ``qs`` as a list of rows, made once: the per-pose loops iterate
        it (iterating a 2-D numpy array makes a view per row, 0.06 us each)."""
        if self._q_rows is None:
            self._q_rows = list(self.qs)
        return self._q_rows

    def __repr__(self) -> str:
        return (f"Problem(kind={self.kind!r}, poses={len(self.meas)}, parameters={self.n}, "
                f"residuals={self.n_residuals}, sigmas=({self.sigmas.position:.3g} m, "
                f"{self.sigmas.orientation:.3g} rad))")

    @property
    def layout(self) -> RowLayout:
        """Which measurement rows belong to which marker and kind (``RowLayout``): fixed by
        the measurements and the residual kind, made once."""
        if self._layout is None:
            n_act = len(self.robot.kinematics.actuated) if self.residual_kind == "ik" else None
            self._layout = RowLayout.of(self.meas, self.residual_kind, n_act)
        return self._layout

    @property
    def equations_per_pose(self) -> int:
        return self.layout.rows_per_pose

    @property
    def n_measurement_residuals(self) -> int:
        if self._n_meas_rows is None:  # fixed by the measurements and the residual kind
            self._n_meas_rows = self.layout.n_rows
        return self._n_meas_rows

    def targets_of(self, k: int, x: np.ndarray) -> list:
        """[(TargetBlock, its parameters in x)] of marker k's targets."""
        return [(t, x[self.target_cols[t.name]]) for t in self.targets if t.marker == k]

    @property
    def target_references(self) -> dict:
        """{target name: its reference} (``build_problem(targets=)``: another problem on other
        poses about the same targets, e.g. the validation's)."""
        return {t.name: t.reference for t in self.targets}

    def target_values(self, x: np.ndarray) -> dict:
        """{target name: its value at x} (a plane: unit normal and offset [m] (4,); a point
        or a pivot: coordinates [m] (3,)), in the robot's base frame."""
        x = np.asarray(x, float)
        return {t.name: _tool(t.kind).truth_value(t.reference, x[self.target_cols[t.name]])
                for t in self.targets}

    @property
    def n_residuals(self) -> int:
        """Measurement rows, then one row per parameter with a prior (``shrunk``)."""
        return self.n_measurement_residuals + len(self._prior_idx)

    def set_prior(self, sigma: np.ndarray) -> None:
        """Gaussian prior N(0, sigma_i^2) on each parameter (inf: none), as residual rows
        x_i / sigma_i after the measurement rows: maximum a posteriori identification."""
        sigma = np.asarray(sigma, float)
        self._prior_idx = np.flatnonzero(np.isfinite(sigma))
        self._prior_w = 1.0 / sigma[self._prior_idx]

    def tolerances(self, default: tuple | None = None, declared: bool = True) -> np.ndarray:
        """(n_geometric,) tolerance of each geometric parameter [its unit]: the one the robot
        declares (``declared``), else ``default`` (length [m], angle [rad]; default
        ``DEFAULT_TOLERANCE``) by unit, compliances ``COMPLIANCE_SCALE``."""
        from .parameters.base import DEFAULT_TOLERANCE, unit_scale
        default = DEFAULT_TOLERANCE if default is None else default
        out = np.array([unit_scale(p.unit, *default) for p in self.parameters[:self.n_geometric]])
        if declared and self.blocks:
            given = np.concatenate([getattr(b, "tolerances", np.full(len(b), np.nan))
                                    for b in self.blocks])
            out = np.where(np.isfinite(given), given, out)
        return out

    @property
    def base_cols(self) -> slice:
        """The sensor-to-base frame's columns of x."""
        return self._slices[len(self.blocks)]

    @property
    def marker_cols(self) -> dict:
        """{marker index: its frame's columns of x}."""
        nb = len(self.blocks)
        # (the targets' slices after the markers')
        return {m.index: sl
                for m, sl in zip(self.meas.markers, self._slices[nb + 1:], strict=False)}

    def split(self, x):
        nb = len(self.blocks)
        geo = [x[s] for s in self._slices[:nb]]
        base = x[self._slices[nb]]
        mk = {m.index: x[s] for m, s in zip(self.meas.markers, self._slices[nb + 1:], strict=False)}
        return geo, base, mk

    def model_at(self, x: np.ndarray) -> tuple[pin.Model, np.ndarray]:
        """The perturbed model (a copy of the nominal one) and the tangent joint offsets at
        parameters ``x``."""
        geo, _, _ = self.split(np.asarray(x, float))
        model = self.nominal.copy()
        return model, self._perturb(model, geo)

    def _perturb(self, model: pin.Model, geo) -> np.ndarray:
        """Perturb ``model`` (of the nominal structure) in place by the geometric parts
        ``geo`` of x; every block's ``apply`` writes its fields from the nominal values, so
        any such model may be re-perturbed. Returns the tangent joint offsets."""
        dv = np.zeros(model.nv)
        for b, xb in zip(self.blocks, geo, strict=False):
            b.apply(model, xb)
            if b.has_offsets:
                off = b.offsets(xb, model.nv)
                if off is not None:
                    dv += off
        return dv

    def _configs(self, model, dv, qs, geo=None):
        """Readings + constant offsets, and with the geometric parts ``geo`` of x the
        per-pose deflections of the blocks that have them (joint compliance, at the
        problem's own poses)."""
        if geo is not None:
            for b, xb in zip(self.blocks, geo, strict=False):
                if b.has_pose_offsets:
                    per_pose = b.pose_offsets(xb, model.nv)
                    if per_pose is not None:
                        dv = dv + per_pose
        if not dv.any():
            return qs
        if np.ndim(dv) == 2:
            if model.nq == model.nv:
                return qs + dv
            return np.array([pin.integrate(model, q, d) for q, d in zip(qs, dv, strict=False)])
        if model.nq == model.nv:
            return qs + dv
        return np.array([pin.integrate(model, q, dv) for q in qs])

    # ------------------------------------------------------------------ kinematics
    def link_poses(self, x: np.ndarray, qs: np.ndarray | None = None, jacobian: bool = False):
        """World placement of each marker link, and optionally its geometric Jacobian, by the
        robot's kinematics (``kincal_pin.kinematics``: serial or closed-loop).

        Returns ({fid: R (N,3,3)}, {fid: p (N,3)}, {fid: J (N,6,n_geometric)} or None).
        """
        return self.robot.kinematics.link_poses(self, np.asarray(x, float), qs, jacobian)

    def closed_configurations(self, x: np.ndarray) -> np.ndarray:
        """(N, nq) configurations of the perturbed model with its loops closed (closed-loop
        robots; the readings' configurations otherwise)."""
        return self.robot.kinematics.closed_configurations(self, np.asarray(x, float))

    def _work_data(self, model: pin.Model) -> pin.Data:
        """A Data for the perturbed copies of the nominal model, made once per problem: a
        Data depends only on the model's structure (joints, frames), not on its placements,
        and making one costs 15 us on UR10, 450 us on TALOS."""
        key = (model.njoints, model.nframes)
        if self._data is None or self._data[0] != key:
            self._data = (key, model.createData())
        return self._data[1]

    def _perturbed_work_model(self, geo):
        """``model_at(x)``, from x's geometric parts ``geo``, in a copy of the nominal model
        kept by the problem and perturbed in place (``_perturb``): a copy per evaluation costs
        6 us on UR10, ~100 us on TALOS. Internal: the model changes with the next evaluation."""
        if self._wmodel is None:
            self._wmodel = self.nominal.copy()
        return self._wmodel, self._perturb(self._wmodel, geo)

    def predict(self, x: np.ndarray, qs: np.ndarray | None = None) -> Prediction:
        """Predicted marker poses in the sensor frame."""
        R, p, _ = self.link_poses(x, qs)
        return self._compose(x, R, p)

    def _frame_placements(self, x) -> tuple[pin.SE3, dict]:
        """The sensor-to-base placement and each marker's placement on its link at x."""
        _, xb, xm = self.split(np.asarray(x, float))
        return (self.base.placement(xb),
                {m.index: self.markers[m.index].placement(xm[m.index]) for m in self.meas.markers})

    def _compose(self, x, R, p, frames=None) -> Prediction:
        B, Ms = self._frame_placements(x) if frames is None else frames
        out = Prediction()
        for m in self.meas.markers:
            out.R[m.index], out.p[m.index] = compose(B, R[self.frame_ids[m.index]],
                                                     p[self.frame_ids[m.index]], Ms[m.index])
        return out

    # ------------------------------------------------------------------ residuals
    def residuals(self, x: np.ndarray, jacobian: bool = True, kinematic: bool = False):
        """Weighted residual vector (dimensionless) and its Jacobian (n_res, n).

        ``kinematic=True`` gives, for orientation rows, the Jacobian of the predicted
        orientation itself (no ``Jlog3`` of the measured error): it does not depend on the
        measured values, which keeps the identifiability analysis independent of the noise.
        """
        counters.count_evaluation()
        x = np.asarray(x, float)
        if self.residual_kind == "ik":
            return self._ik_residuals(x, jacobian)
        if self._rows is None:
            self._rows = PoseRows(self)
        r, J = self._rows.residuals(x, jacobian, kinematic)
        return self._finish_residuals(x, r, J, self.n_measurement_residuals)

    def residuals_elsewhere(self, x: np.ndarray) -> np.ndarray:
        """The weighted residuals at ``x`` without replacing those kept for ``errors()`` (the
        metrics read the solution's while a verdict asks at another point)."""
        kept = self._last_residuals
        r, _ = self.residuals(x, jacobian=False)
        self._last_residuals = kept
        return r

    def _finish_residuals(self, x, r, J, row: int):
        """The prior's rows after the measurement rows (from ``row``), and the residuals kept
        for errors() at the same x (the metrics ask where the fit ended): a copy, as solvers
        may scale the returned vector in place (scipy's robust losses do)."""
        self._prior_rows(x, r, J, row)
        self._last_residuals = (x.copy(), (self.sigmas.position, self.sigmas.orientation),
                                r.copy())
        return r, J

    def _ik_residuals(self, x: np.ndarray, jacobian: bool):
        """Actuator-space residuals: the platform pose each measurement implies
        (``P = B^-1 T_meas M_k^-1``) through the closed-form inverse kinematics of the
        perturbed legs, minus the readings (plus their zero offsets) [m]. No loop is closed;
        the geometry and its derivatives are read once per evaluation.

        Weights (generalized least squares): per pose, the measurement noise (sigma position,
        sigma orientation) mapped through the IK Jacobian at the starting point,
        ``C = J_ik Ad(M_k) diag(sp^2, so^2) Ad(M_k)^T J_ik^T``, and the residual whitened by
        its Cholesky factor: dimensionless, like the pose residuals, and to first order the
        same estimator. The weights stay fixed during a fit (exact Jacobian)."""
        from .loops.pus import PUSGeometry

        assert self._ik is not None  # (residual "ik": given at construction, _check_ik)
        if self._ik_w is None:
            self._ik_w = (self._ik_weights() if self.ik_whiten else None,)
        model, dv = self.model_at(x)
        legs = self._ik["legs"]
        geo = PUSGeometry.from_model(model, legs, derivatives=jacobian,
                                     data=self._work_data(model))
        act_q, act_v = self._ik["actuated_q"], self._ik["actuated_v"]
        k = self.meas.markers[0].index
        nb = len(self.blocks)
        geo_x, xb, xm = self.split(x)
        R, p, Mk = self._ik_platform_poses(x)
        order = [self.robot.kinematics.actuated.index(n) for n in geo.legs]
        read = self.qs[:, act_q] + dv[act_v]
        q, Jpose, Jgeo = geo.inverse_with_derivatives(p, R)
        W = self._ik_w[0]
        n, nl = len(q), len(order)
        r = np.empty(self.n_residuals)
        nm = self.n_measurement_residuals
        e = q - read[:, order]
        r[:nm] = (e if W is None else np.einsum("nij,nj->ni", W, e)).ravel()
        J = None
        if jacobian:
            J = np.zeros((self.n_residuals, self.n))
            Jr = np.zeros((n, nl, self.n))
            if self.blocks:
                # (a fresh array from inverse_with_derivatives: changed in place)
                Jgeo[:, np.arange(nl), legs.layout.offset_columns[order]] -= 1.0
                for b, xb_ in zip(self.blocks, geo_x, strict=True):
                    b.prepare(model, xb_)
                Jr[:, :, :self.n_geometric] = np.concatenate([b.finish(Jgeo) for b in self.blocks],
                                                             axis=2)
            # base: P <- exp(-Jr dzeta) P, a right twist -Ad(P^-1) Jr dzeta
            Jr[:, :, self._slices[nb]] = Jpose @ (-lie.ad_inv(R, p) @ self.base.right_jacobian(xb))
            # marker: P <- P exp(-Ad(Mk) Jr deta)
            Jr[:, :, self._slices[nb + 1]] = Jpose @ (-Mk.action
                                                      @ self.markers[k].right_jacobian(xm[k]))
            J[:nm] = (Jr if W is None else W @ Jr).reshape(nm, self.n)
        self._prior_rows(x, r, J, nm)
        return r, J

    def _prior_rows(self, x, r, J, row: int) -> None:
        """The prior's rows x_i / sigma_i after the measurement rows (from ``row``)."""
        if self._prior_idx.size:
            r[row:] = x[self._prior_idx] * self._prior_w
            if J is not None:
                J[row + np.arange(self._prior_idx.size), self._prior_idx] = self._prior_w

    def _ik_platform_poses(self, x: np.ndarray):
        """The platform poses the measurements imply, ``P = B^-1 T_meas M_k^-1``: R (N, 3, 3),
        p (N, 3) in the base frame, and the marker placement M_k."""
        mk = self.meas.markers[0]
        _, xb, xm = self.split(x)
        B, Mk = self.base.placement(xb), self.markers[mk.index].placement(xm[mk.index])
        Bi, Mi = B.inverse(), Mk.inverse()
        R = Bi.rotation @ mk.rotation @ Mi.rotation
        p = (mk.rotation @ Mi.translation + mk.position) @ Bi.rotation.T + Bi.translation
        return R, p, Mk

    def _ik_weights(self) -> np.ndarray:
        """(N, 6, 6) whitening matrices of the actuator residuals at the starting point."""
        from .loops.pus import PUSGeometry
        assert self._ik is not None
        x0 = np.zeros(self.n)
        model, _ = self.model_at(x0)
        geo = PUSGeometry.from_model(model, self._ik["legs"])
        R, p, Mk = self._ik_platform_poses(x0)
        _, Jpose, _ = geo.inverse_with_derivatives(p, R)
        A = Mk.action
        S = np.diag([self.sigmas.position ** 2] * 3 + [self.sigmas.orientation ** 2] * 3)
        C = Jpose @ (A @ S @ A.T) @ np.transpose(Jpose, (0, 2, 1))
        L = np.linalg.cholesky(C)
        return np.linalg.inv(L)

    def errors(self, x: np.ndarray):
        """Per-pose errors for metrics: {k: (position error vectors (N,3) [m] or None,
        orientation error rotation vectors log3(R_meas^T R_pred) (N,3) [rad] or None)}
        (the last call's kept: the metrics and the diagnostics ask at the same x)."""
        x = np.asarray(x, float)
        if self._errors is not None and np.array_equal(self._errors[0], x):
            return self._errors[1]
        last = self._last_residuals
        tools = any(tool_kind(m) is not None for m in self.meas.markers)
        out: dict[int, tuple[np.ndarray | None, np.ndarray | None]]
        if last is not None and np.array_equal(last[0], x) and not tools:
            # (unweighted by the sigmas they were weighted with, whatever the problem's now)
            out = self._errors_from_residuals(last[2], *last[1])
        else:
            R, p, _ = self.link_poses(x)
            pred = self._compose(x, R, p)
            out = {}
            for m in self.meas.markers:
                tk = tool_kind(m)
                if tk is not None:  # the error along what the rows measure [m]
                    f, Mk = self.frame_ids[m.index], self._frame_placements(x)[1][m.index]
                    pw = np.einsum("nij,j->ni", R[f], Mk.translation) + p[f]
                    out[m.index] = (tk.errors(m, pw, self.targets_of(m.index, x)), None)
                    continue
                pos, ori = KINDS["position"], KINDS["orientation"]
                assert isinstance(pos, Position) and isinstance(ori, Orientation)
                dp = pos.errors(m, pred.p[m.index]) if m.has_position else None
                do = ori.errors(m, pred.R[m.index]) if m.has_orientation else None
                out[m.index] = (dp, do)
        self._errors = (x.copy(), out)
        return out

    def _errors_from_residuals(self, r: np.ndarray, sp: float, so: float) -> dict:
        """``errors()`` read from pose residuals (the same differences, weighted), through
        the row layout."""
        rows = self.layout.unweighted(r, Sigmas(sp, so))
        return {m.index: (rows.get((m.index, "position")), rows.get((m.index, "orientation")))
                for m in self.meas.markers}



def check_prior(prior) -> tuple[float, float]:
    """The shrunk model's prior as (length [m], angle [rad]), two finite positive numbers."""
    try:
        length, angle = (float(v) for v in prior)
    except (TypeError, ValueError):
        raise InvalidArgument(f"prior={prior!r}: give (length [m], angle [rad]), two "
                              "positive numbers") from None
    if not (np.isfinite(length) and np.isfinite(angle) and length > 0 and angle > 0):
        raise InvalidArgument(f"prior={prior!r}: the standard deviations (length [m], angle "
                              "[rad]) must be finite and positive")
    return length, angle


def make_blocks(robot: Robot, meas: Measurements, kind: str) -> list[ErrorModel]:
    """The geometric error blocks of a candidate model ``kind`` (see ``parameters.models``)."""
    return models.get(kind).blocks(robot, meas)


def ik_link(robot: Robot) -> str | None:
    """The link whose pose the closed-form inverse kinematics inverts (the platform of a
    robot whose loops are PUS legs), or None."""
    return robot.kinematics.ik_link()


def _check_ik(robot: Robot, meas: Measurements, params: str) -> dict:
    link = ik_link(robot)
    if link is None:
        raise ModelError(f"residual='ik' needs a closed-form inverse kinematics: robot "
                         f"{robot.name!r} is not a platform on PUS legs (use residual='pose')")
    if (len(meas.markers) != 1 or not meas.markers[0].has_orientation
            or meas.markers[0].frame != link):
        raise ModelError(f"residual='ik' inverts the measured pose of {link!r}: give one marker "
                         f"with position and orientation on {link!r}")
    if not models.get(params).ik:
        raise ModelError(f"residual='ik' keeps the legs' PUS geometry (rail, U joint, link, S "
                         f"joint): params frames, offsets or physical, not {params!r}")
    from .loops.pus import PUSLegs
    cl = robot.closed_loop()
    return {"link": link, "legs": PUSLegs.of(cl, link), "actuated_q": cl.actuated_q,
            "actuated_v": cl.actuated_v}


def build_problem(robot: Robot, meas: Measurements, params: str = "full",
                  sigmas: Sigmas | None = None, base: pin.SE3 | None = None,
                  markers: dict | None = None, prior: tuple[float, float] = PRIOR,
                  known: frozenset | set = frozenset(), residual: str = "pose",
                  targets: dict | None = None, subset=None) -> Problem:
    """An inspectable problem for the error model ``params``.

    ``shrunk`` is the full model with a Gaussian prior on every geometric parameter,
    standard deviation ``prior`` (length [m], angle [rad]): the estimate is pulled toward
    the nominal model as far as the data do not say otherwise, and parameters the data
    cannot separate stay near nominal instead of being dropped.

    Args:
        known: names of frames whose placement is known ("base", "marker<k>"): given as
            ``base`` / ``markers``, never estimated.
        base: reference sensor-to-base placement (default: closed-form estimate).
        markers: reference marker placements on their links {k: SE3} (default: closed form).
        residual: "pose" (measured minus predicted marker poses, loops closed per pose) or
            "ik" (closed-loop robots with a closed-form inverse kinematics, PUS legs:
            actuator values predicted from each measured platform pose minus the readings
            [m], whitened by the pose noise mapped through the inverse kinematics; no loop
            solve).
        targets: references of the tool-point markers' targets {name: reference} (a
            plane's (unit normal, offset), a point's or a pivot's coordinates, robot base
            frame), e.g. ``Problem.target_values`` of the fit whose poses these are not
            (validation); default: closed form (``frames_init.tool_starts``).
        subset: a ``parameters.subset.ParameterSubset``: the model's geometric parameters
            outside it are held at nominal (``Problem.held``); ignored by a model without
            geometric parameters (frames).
    """
    from .solvers.frames_init import initial_frames, tool_starts

    if residual not in ("pose", "ik"):
        raise InvalidArgument(f"residual={residual!r}: pose or ik")
    ik = _check_ik(robot, meas, params) if residual == "ik" else None

    sigmas = sigmas or Sigmas()
    robot.check_moved((m.index, m.frame) for m in meas.markers)
    blocks = make_blocks(robot, meas, params)
    if base is None or markers is None or any(m.index not in markers for m in meas.markers):
        b0, m0 = initial_frames(robot, meas)
        base = b0 if base is None else base
        markers = {**m0, **(markers or {})}
    # tool-point markers see no sensor: without a sensor marker the base frame is fixed
    sensor = any(tool_kind(m) is None for m in meas.markers)
    fb = FrameBlock("base", base, True, known="base" in known or not sensor)
    tb = []
    starts = tool_starts(robot, meas)
    for m in meas.markers:
        kind = tool_kind(m)
        if kind is not None:
            refs = {j: (targets or {}).get(kind.target_name(m.index, j), ref)
                    for j, ref in starts[m.index][1].items()}
            tb += kind.target_blocks(m, refs)
    mb = {m.index: FrameBlock(f"marker{m.index}", markers[m.index], m.kind == "pose",
                              known=f"marker{m.index}" in known,
                              rotation_only=m.kind == "orientation")
          for m in meas.markers}
    prob = Problem(robot, meas, blocks, fb, mb, sigmas, params, residual, ik=ik,
                   targets=tb)
    if subset and prob.n_geometric:
        prob.held[:prob.n_geometric] = subset.held(prob.names[:prob.n_geometric], params)
    model = models.get(params)
    if model.prior is not None:
        # (shrunk: every geometric parameter toward nominal by ``prior``; compliant: the
        # compliances by COMPLIANCE_PRIOR)
        widths = check_prior(prior) if model.prior_widths else prior
        sd = np.full(prob.n, np.inf)
        sd[:prob.n_geometric] = model.prior(prob.parameters[:prob.n_geometric], widths)
        prob.set_prior(sd)
    return prob
