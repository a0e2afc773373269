"""Joint-space identification of a closed-loop mechanism (seed 002 section 4.2, eq. 39).

A sensor gives the values of some tree joints directly, for example an attitude sensor on
seed 002's wrist platform gives the angles (beta, gamma) of its central universal joint. With
those joints imposed, and the remaining actuated joints at their readings, the loops
determine the other actuated joints: the predicted readings. The residual is predicted minus
measured reading, in joint space: seed 002's ``q_c(x_m, P) - q_o(q_m, X)`` with the parallel
mechanism's inverse kinematics and the transmission chains both solved by closing the loops
(the same closure that computes the forward kinematics; for the RUS wrist it agrees with the
closed form of ``loops.rus``, a test). No forward kinematics of the parallel mechanism is
solved, and the measured link's placement (base, sensor mounting) does not enter.

Derivatives by the implicit function theorem over the elementary geometric errors
(``ClosedLoop.constraint_parameter_jacobian``), mapped onto the error model's parameters
by its block, like the pose residuals.

The readings of the predicted joints may carry a polynomial error instead of (or beside)
the physical transmission model: ``q_true = q_read + c0 + c1 q_read + c2 q_read^2``
(``poly=`` degree; seed 002's 2nd- and 1st-order fits, degree 0 its zero calibration).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..counters import count_evaluation
from ..errors import InvalidArgument, LoopNotClosed
from ..parameters.base import Parameter
from ..parameters.loop_geometry import LoopGeometryErrors
from .closure import ClosedLoop


class JointSpaceProblem:
    """Joint-space residuals of a closed-loop robot (see the module docstring).

    Args:
        robot: a robot with loops.
        readings: (N, n_actuated) readings of the robot's actuated joints [rad or m], in the
            order of ``robot.loops.actuated``.
        measured: {joint name: (N,) values [rad or m]} of the tree joints the sensor gives.
        predicted: the actuated joints whose readings the loops predict (as many as there are
            measured joints).
        sigma: standard deviation of a predicted reading [rad or m] (residual weight).
        params: "physical" (declared parameters), "full" or "offsets".
        poly: degree of the reading polynomial of each predicted joint (None: none).
        source: what the data are, for error messages.

    Attributes mirror ``Problem`` where the solvers use them: ``n``, ``parameters``,
    ``names``, ``n_geometric`` (all parameters), ``n_residuals``, ``residuals(x)``.
    """

    def __init__(self, robot, readings: np.ndarray, measured: dict, predicted: list[str],
                 sigma: float, params: str = "physical", poly: int | None = None,
                 source: str = "joint-space data"):
        spec = robot.loops
        if not spec:
            raise InvalidArgument(f"robot {robot.name!r} has no loops: joint-space "
                                  "identification needs a closed-loop mechanism")
        self.robot, self.source = robot, source
        self.actuated = list(spec.actuated)
        self.readings = np.asarray(readings, float)
        n = len(self.readings)
        if self.readings.ndim != 2 or self.readings.shape[1] != len(self.actuated):
            raise InvalidArgument(f"readings: (N, {len(self.actuated)}) for the actuated joints "
                                  f"{', '.join(self.actuated)}, got {self.readings.shape}")
        unknown = [p for p in predicted if p not in self.actuated]
        if unknown:
            raise InvalidArgument(f"predicted joint(s) {', '.join(unknown)} are not actuated "
                                  f"({', '.join(self.actuated)})")
        names = {robot.model.names[j] for j in range(1, robot.model.njoints)}
        bad = [m for m in measured if m not in names]
        if bad:
            raise InvalidArgument(f"measured joint(s) {', '.join(bad)}: no such joint in "
                                  f"{robot.name!r}")
        if len(measured) != len(predicted):
            raise InvalidArgument(f"{len(measured)} measured joints cannot predict "
                                  f"{len(predicted)} readings: give as many of each")
        self.predicted = list(predicted)
        self.measured_names = list(measured)
        self.measured = np.column_stack([np.asarray(measured[k], float) for k in measured])
        if self.measured.shape[0] != n:
            raise InvalidArgument(f"measured joints: {self.measured.shape[0]} values for {n} poses")
        for name, column in zip(self.measured_names, self.measured.T, strict=True):
            if not np.all(np.isfinite(column)):
                raise InvalidArgument(f"measured joint {name!r}: non-finite value at pose "
                                      f"{int(np.flatnonzero(~np.isfinite(column))[0])}")
        if not np.all(np.isfinite(self.readings)):
            i, j = np.argwhere(~np.isfinite(self.readings))[0]
            raise InvalidArgument(f"readings: non-finite value of {self.actuated[j]!r} at pose {i}")
        self.sigma = float(sigma)
        kept = [a for a in self.actuated if a not in self.predicted]
        self._kept = kept
        self._spec = dataclasses.replace(spec, actuated=kept + self.measured_names)
        base = robot.closed_loop()
        self._layout = base.layout
        model = robot.model
        make = {"physical": LoopGeometryErrors.for_physical, "full": LoopGeometryErrors.for_full,
                "offsets": LoopGeometryErrors.for_offsets}
        if params not in make:
            raise InvalidArgument(f"params={params!r}: physical, full or offsets")
        self.blocks = [make[params](model, spec)]
        self.kind = params
        self.poly = poly
        poly_params = []
        if poly is not None:
            if poly not in (0, 1, 2, 3):
                raise InvalidArgument(f"poly={poly!r}: a degree 0 to 3")
            units = ["rad", "1", "1/rad", "1/rad^2"]
            poly_params = [Parameter(f"{j}.c{k}", units[k], "polynomial")
                           for j in self.predicted for k in range(poly + 1)]
        self.parameters = [p for b in self.blocks for p in b.parameters] + poly_params
        self.n = len(self.parameters)
        self.n_geometric = self.n
        self._n_blocks = sum(len(b) for b in self.blocks)
        self.n_measurement_residuals = self.n_residuals = n * len(self.predicted)
        self._pred_i = [self.actuated.index(p) for p in self.predicted]
        self._kept_i = [self.actuated.index(k) for k in kept]
        self._warm: np.ndarray | None = None
        self.nominal = model

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.parameters]

    def __len__(self) -> int:
        return self.n_residuals

    def tolerances(self) -> np.ndarray:
        """Declared tolerances of the block's parameters (else ``DEFAULT_TOLERANCE`` by
        unit: 1 mm, 0.1 deg); polynomial coefficients 0.2 deg per unit of their power (the
        zero-offset tolerance of seed 002 Table 2)."""
        from ..parameters.base import DEFAULT_TOLERANCE, unit_scale
        params = self.parameters[:self._n_blocks]
        tol = np.concatenate([b.tolerances for b in self.blocks]) if self.blocks else np.zeros(0)
        default = np.array([unit_scale(p.unit, *DEFAULT_TOLERANCE) for p in params])
        tol = np.where(np.isfinite(tol), tol, default)
        return np.concatenate([tol, np.full(self.n - self._n_blocks, np.deg2rad(0.2))])

    def _poly(self, x, readings=None):
        """(N, n_predicted) polynomial reading errors and their (N, n_pred, n_poly) columns."""
        readings = self.readings if readings is None else np.asarray(readings, float)
        npred, N = len(self.predicted), len(readings)
        if self.poly is None:
            return np.zeros((N, npred)), np.zeros((N, npred, 0))
        d = self.poly + 1
        c = np.asarray(x[self._n_blocks:], float).reshape(npred, d)
        q = readings[:, self._pred_i]
        powers = q[:, :, None] ** np.arange(d)  # (N, npred, d)
        err = np.einsum("npd,pd->np", powers, c)
        cols = np.zeros((N, npred, npred * d))
        for i in range(npred):
            cols[:, i, i * d:(i + 1) * d] = powers[:, i]
        return err, cols

    def model_at(self, x):
        model = self.nominal.copy()
        dv = np.zeros(model.nv)
        xb = np.asarray(x, float)[:self._n_blocks]
        for b in self.blocks:
            b.apply(model, xb)
            off = b.offsets(xb, model.nv)
            if off is not None:
                dv += off
        return model, dv

    def closed_configurations(self, x, jacobian: bool = False):
        """(N, nq) configurations with the measured joints imposed and the loops closed, and
        optionally the (N, n_predicted, n_theta) derivatives of the predicted joints w.r.t.
        the elementary geometric errors (original layout; reading offsets included)."""
        count_evaluation()
        model, dv = self.model_at(x)
        cl = ClosedLoop(model, self._spec, self.robot.reference_configuration())
        cl.q_reference = cl.solve(cl.q[cl.actuated_q])
        act_v = np.array([model.joints[model.getJointId(a)].idx_v for a in self.actuated])
        kept = self.readings[:, self._kept_i] + dv[act_v[self._kept_i]]
        targets = np.hstack([kept, self.measured])
        N = len(targets)
        Q = np.empty((N, model.nq))
        pred_v = [model.joints[model.getJointId(p)].idx_v for p in self.predicted]
        rows = [int(np.flatnonzero(cl.passive_v == v)[0]) for v in pred_v]
        lay0, lay1 = self._layout, cl.layout
        prefix = lay0.n - len(lay0.offset_columns)
        D = np.zeros((N, len(self.predicted), lay0.n)) if jacobian else None
        for i in range(N):
            cl.q = self._warm[i] if self._warm is not None else cl.q_reference.copy()
            try:
                Q[i] = cl.solve(targets[i])
            except LoopNotClosed as exc:
                raise exc.at(f"{self.source}, pose {i}") from None  # (its poses count from 0)
            if D is not None:
                dqp = cl.passive_parameter_jacobian(Q[i])[0][rows]
                D[i, :, :prefix] = dqp[:, :prefix]
                for k, a in enumerate(self._kept_i):
                    D[i, :, lay0.offset_columns[a]] = dqp[:, lay1.offset_columns[k]]
        self._warm = Q
        return Q, pred_v, D, model, dv

    def residuals(self, x, jacobian: bool = True, kinematic: bool = False):
        """Weighted residuals (predicted minus measured reading) / sigma, and the Jacobian."""
        x = np.asarray(x, float)
        Q, pred_v, D, model, dv = self.closed_configurations(x, jacobian)
        act_q = [model.joints[model.getJointId(p)].idx_q for p in self.predicted]
        perr, pcols = self._poly(x)
        read = self.readings[:, self._pred_i] + dv[pred_v] + perr
        r = ((Q[:, act_q] - read) / self.sigma).ravel()
        if not jacobian:
            return r, None
        lay0 = self._layout
        for k, a in enumerate(self._pred_i):  # the reading's own zero offset
            D[:, k, lay0.offset_columns[a]] -= 1.0
        xb = x[:self._n_blocks]
        for b in self.blocks:
            b.prepare(model, xb)
        J = np.concatenate([b.finish(D) for b in self.blocks] + [-pcols], axis=2)
        return r, (J / self.sigma).reshape(self.n_residuals, self.n)

    def corrected_readings(self, x, readings=None) -> np.ndarray:
        """(N, n_actuated) readings (default: the problem's) with the polynomial reading
        errors at ``x`` added: the values a pose model of the same robot takes, its zero
        offsets aside."""
        out = np.array(self.readings if readings is None else readings, float)
        out[:, self._pred_i] += self._poly(np.asarray(x, float), out)[0]
        return out

    def identifiable(self, want) -> np.ndarray:
        """Boolean mask of the identifiable parameters among those ``want`` selects (a mask
        or a predicate on names), from the nominal Jacobian's base set
        (``identifiability.analyze``)."""
        from ..identifiability import analyze
        want = (np.array([bool(want(n)) for n in self.names]) if callable(want)
                else np.asarray(want, bool))
        _, J = self.residuals(np.zeros(self.n))
        idx = np.flatnonzero(want)
        ida = analyze(J[:, idx], [self.names[i] for i in idx],
                      [self.parameters[i].group for i in idx])
        free = np.zeros(self.n, bool)
        free[idx[ida.free]] = True
        return free
