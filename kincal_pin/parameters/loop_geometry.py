"""Geometric errors of a closed-loop robot: joint placements, loop frames, actuator zeros.

The elementary errors ``theta`` (``kincal_pin.loops.closure.GeometryLayout``) are a twist per
joint placement (``M_j <- M_j exp6(xi_j)``, every joint, actuated and passive), a twist per loop
frame (``M_f <- M_f exp6(xi_f)``: coupler lengths, S/U joint positions on their links) and a
reading offset per actuated joint. A block's own parameters ``x`` map onto them linearly,
``theta = S x``: the identity over a subset (``full``, ``offsets``), or the robot's declared
physical parameters (``physical``: ``<kincal:parameter>`` elements, a column of ``S`` each).

The problem closes the loops of the perturbed model per pose and gives ``finish`` the
(N, 6, n_theta) frame Jacobians of ``ClosedLoop.parameter_jacobians``; the block applies the
right Jacobians of exp6 and ``S``. Exact at any ``x``.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..errors import ModelError
from ..loops.closure import GeometryLayout, add_loop_frames, loop_frame_name
from .base import AXES, AXIS_UNITS, ErrorModel, Parameter


class LoopGeometryErrors(ErrorModel):
    """A block of closed-loop geometric errors ``theta = S x``.

    Build it with ``LoopGeometryErrors.for_full``, ``.for_offsets`` or ``.for_physical``.
    """

    def __init__(self, model: pin.Model, spec, S: np.ndarray, parameters: list[Parameter],
                 kind: str, tolerances: np.ndarray | None = None):
        super().__init__(parameters)
        self.kind, self.spec = kind, spec
        self.layout = GeometryLayout(model.njoints, len(spec.loops), len(spec.actuated))
        self.S = np.asarray(S, float)
        #: per parameter, its declared tolerance [m or rad] (nan: none declared)
        self.tolerances = (np.full(len(parameters), np.nan) if tolerances is None
                           else np.asarray(tolerances, float))
        lay = self.layout
        touched = np.any(self.S != 0, axis=1)
        self._joints = [j for j in range(1, model.njoints) if touched[lay.joint_columns(j)].any()]
        self._nominal_j = {j: model.jointPlacements[j].copy() for j in self._joints}
        self._frames = []  # (frame id, columns, nominal placement)
        ids = add_loop_frames(model, spec)  # the robot's model has them: their ids
        for k, pair in enumerate(ids):
            for side, fid in zip("ab", pair, strict=True):
                cols = lay.loop_frame_columns(k, side)
                if touched[cols].any():
                    self._frames.append((loop_frame_name(spec.loops[k].name, side), cols,
                                         model.frames[fid].placement.copy()))
        names = {model.names[j]: j for j in range(1, model.njoints)}
        self._act_v = np.array([model.joints[names[n]].idx_v for n in spec.actuated], dtype=int)
        self._rows = np.flatnonzero(touched)
        self._G = self.S[self._rows]

    # ------------------------------------------------------------------ constructors
    @classmethod
    def for_full(cls, model: pin.Model, spec) -> LoopGeometryErrors:
        """Every one-dof joint's placement, every loop frame, every actuated joint's zero."""
        lay = GeometryLayout(model.njoints, len(spec.loops), len(spec.actuated))
        cols, params = [], []
        for j in range(1, model.njoints):
            if model.joints[j].nv == 1:
                cols += list(range(lay.joint_columns(j).start, lay.joint_columns(j).stop))
                params += [Parameter(f"{model.names[j]}.{a}", u, "placement")
                           for a, u in zip(AXES, AXIS_UNITS, strict=True)]
        for k, lp in enumerate(spec.loops):
            for side in "ab":
                c = lay.loop_frame_columns(k, side)
                cols += list(range(c.start, c.stop))
                params += [Parameter(f"{lp.name}.{side}.{a}", u, "loop frame")
                           for a, u in zip(AXES, AXIS_UNITS, strict=True)]
        cls._add_offsets(model, spec, lay, cols, params)
        return cls(model, spec, _selection(lay.n, cols), params, "full")

    @classmethod
    def for_offsets(cls, model: pin.Model, spec) -> LoopGeometryErrors:
        """The actuated joints' reading offsets alone."""
        lay = GeometryLayout(model.njoints, len(spec.loops), len(spec.actuated))
        cols: list[int] = []
        params: list[Parameter] = []
        cls._add_offsets(model, spec, lay, cols, params)
        return cls(model, spec, _selection(lay.n, cols), params, "offsets")

    @staticmethod
    def _add_offsets(model, spec, lay, cols, params):
        from ..robot import is_prismatic
        for i, name in enumerate(spec.actuated):
            cols.append(int(lay.offset_columns[i]))
            params.append(Parameter(f"{name}.offset", "m" if is_prismatic(model,
                                                                          model.getJointId(name))
                                    else "rad", "offset"))

    @classmethod
    def for_physical(cls, model: pin.Model, spec) -> LoopGeometryErrors:
        """The robot's declared physical parameters (``<kincal:parameter>``)."""
        if not spec.parameters:
            raise ModelError(f"{spec.source}: the description declares no physical parameters "
                             "(<kincal:parameter> elements); use params='full'")
        lay = GeometryLayout(model.njoints, len(spec.loops), len(spec.actuated))
        loops = {lp.name: k for k, lp in enumerate(spec.loops)}
        frames = dict(zip([lp.name for lp in spec.loops], add_loop_frames(model, spec),
                          strict=True))
        S = np.zeros((lay.n, len(spec.parameters)))
        for c, p in enumerate(spec.parameters):
            for t in p.terms:
                if t.component == "offset":
                    S[lay.offset_columns[spec.actuated.index(t.joint)], c] += t.scale
                    continue
                e = np.zeros(6)
                e[AXES.index(t.component)] = 1.0
                if t.joint is not None:
                    j = model.getJointId(t.joint)
                    cols, M = lay.joint_columns(j), model.jointPlacements[j]
                else:
                    k = loops[t.loop]
                    cols = lay.loop_frame_columns(k, t.side)
                    fid = frames[t.loop][0 if t.side == "a" else 1]
                    M = model.frames[fid].placement
                if t.frame == "parent":  # exp6(e) M = M exp6(Ad(M^-1) e), exactly
                    e = M.inverse().action @ e
                S[cols, c] += t.scale * e
        params = [Parameter(p.name, p.unit, "physical") for p in spec.parameters]
        tol = np.array([np.nan if p.tolerance is None else p.tolerance for p in spec.parameters])
        return cls(model, spec, S, params, "physical", tol)

    # ------------------------------------------------------------------ ErrorModel
    def theta(self, x: np.ndarray) -> np.ndarray:
        return self.S @ np.asarray(x, float)

    def apply(self, model, x):
        th = self.theta(x)
        lay = self.layout
        for j in self._joints:
            model.jointPlacements[j] = self._nominal_j[j] * pin.exp6(th[lay.joint_columns(j)])
        for name, cols, M0 in self._frames:
            fid = model.getFrameId(name)
            f = model.frames[fid]
            f.placement = M0 * pin.exp6(th[cols])
            model.frames[fid] = f

    def offsets(self, x, nv):
        th = self.theta(x)[self.layout.offset_columns]
        if not np.any(th):
            return None
        dv = np.zeros(nv)
        dv[self._act_v] = th
        return dv

    def prepare(self, model, x):
        th = self.theta(x)
        G = self.S.copy()
        lay = self.layout
        blocks = [lay.joint_columns(j) for j in self._joints] + [c for _, c, _ in self._frames]
        for cols in blocks:
            G[cols] = pin.Jexp6(th[cols]) @ self.S[cols]
        self._G = G[self._rows]

    def record(self, model, data, frame_id):  # the problem records closed-loop Jacobians itself
        raise NotImplementedError("closed-loop errors are recorded by the problem")

    def finish(self, raw):
        """(..., n_theta) elementary-error Jacobians -> (..., len(self))."""
        sub = raw[..., self._rows]
        return (sub.reshape(-1, len(self._rows)) @ self._G).reshape(raw.shape[:-1] + (len(self),))


def _selection(n: int, cols: list[int]) -> np.ndarray:
    S = np.zeros((n, len(cols)))
    S[cols, np.arange(len(cols))] = 1.0
    return S
