"""The pose rows of every problem (``Problem.residuals``, residual "pose"): one formulation.

Every measurement row of a marker k is a function of the marker frame's pose and, for the
Jacobian, of the marker frame's local twist per parameter,

    Ml_k (N, 6, n_k)  over the columns [geometry | sensor frame | marker k],

so each residual kind is written once, as one batched product on it (the kinds' ``fill``,
``measurements/<kind>.py``, through ``MarkerRows.put``):

    position rows      R_pred Ml_lin / sigma_p               R_pred: the marker's rotation in
    orientation rows   Jlog3(E) Ml_ang / sigma_o             the sensor frame, E = R_meas^T R_pred
    tool-point rows    de/dp R_world Ml_lin / sigma_p (no sensor frame columns) + the targets'

Two ways to get the marker poses and ``Ml`` (``MarkerRows``), one set of rows:

- **the marker as a Pinocchio frame** (``MarkerFrames``; the full joint-placement model, alone
  (``full``, ``shrunk``), on a serial chain whose first joint hangs from the universe, any
  number of markers of any kinds, each on a link of its own): each marker is a frame of a
  work model of its own (placement: the link frame's times ``M_k``, set per evaluation), so
  the one frame kinematic regressor per pose and marker is already the marker's local twist
  per joint-placement error ``G`` (N, 6, 6 n_joints). The root joint's block of ``G`` is
  ``Ad(Y)``, ``Y = oMm^-1 M_0``
  (``M_0`` the root joint's placement), so it gives the marker's pose ``oMm = M_0 Y^-1`` and
  the sensor frame's columns: ``B exp6(V dz) oMm = B oMm exp6(Ad(oMm^-1) V dz)``,
  ``Ad(oMm^-1) = Ad(Y) Ad(M_0^-1)``; ``Ml = [G blockdiag(Jexp6(xi_j)) | Ad(Y) Ad(M_0^-1) V | Jk]``.
- **the link poses** (every other case: other models, several error blocks, closed loops):
  the problem's ``link_poses`` (poses and geometric Jacobians ``Jg`` of the marker links,
  whatever the kinematics), and ``Ml = [Ad(M_k^-1) Jg | Ad(oMm^-1) V | Jk]``. Without a
  Jacobian every problem takes this one.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from . import lie
from .measurements.kinds import KINDS, tool_kind
from .parameters.joint_placement import JointPlacementErrors

regressor_root = lie.regressor_root  # (where the pose rows read it)


def marker_pose(R: np.ndarray, p: np.ndarray, Mk: pin.SE3):
    """The poses ``(R, p) M_k`` of a marker on a link at the link's poses R (N,3,3), p (N,3):
    R R_k and R t_k + p, as one-BLAS-call products."""
    return lie.rmul(R, Mk.rotation), lie.rmul(R, Mk.translation[:, None])[:, :, 0] + p


def in_sensor_frame(B: pin.SE3, R: np.ndarray, p: np.ndarray):
    """The poses ``B (R, p)``: R_B R (a transposed view) and R_B p + t_B."""
    return lie.lmul(B.rotation, R), p @ B.rotation.T + B.translation


def compose(B: pin.SE3, R: np.ndarray, p: np.ndarray, Mk: pin.SE3):
    """The poses ``B (R, p) M_k`` (a marker's in the sensor frame from its link's)."""
    return in_sensor_frame(B, *marker_pose(R, p, Mk))


class MarkerRows:
    """One evaluation's marker poses and local Jacobians: what the kinds' ``fill`` read.

    Attributes: ``n`` poses, ``x``, ``sigmas``, ``kinematic`` (orientation rows without
    Jlog3), ``jacobian``; per marker k: ``world[k]`` (R (N,3,3), p (N,3)) the marker frame in
    the robot's base frame (tool-point markers), ``sensor[k]`` the same in the sensor frame
    (sensor markers), and its local twist per parameter: with the marker frames ``Ml[k]``
    (N, 6, w) over its columns (``cols[k]``, a ``Columns``); from the link poses its factors:
    ``Tg[k]`` (the geometry's), ``spatial`` (the sensor frame's twists in the sensor frame)
    and ``Jk[k]`` (6, len) over the marker's own (the same at every pose).
    """

    def __init__(self, prob, x, kinematic: bool, jacobian: bool, cols: dict):
        self.n, self.x, self.kinematic, self.jacobian = len(prob.qs), x, kinematic, jacobian
        self.sigmas, self.cols = prob.sigmas, cols
        self.world: dict = {}
        self.sensor: dict = {}
        self.Ml: dict = {}
        self.Jk: dict = {}
        self.Tg: dict = {}
        #: with the link poses: the sensor frame's twists per parameter in the sensor frame,
        #: ``S = Ad(B) V``, as (R_B V_lin, R_B V_ang, t_B) (S_lin = R_B V_lin + [t_B]x S_ang)
        self.spatial: tuple | None = None

    def put(self, Jr: np.ndarray, k: int, A, part: str) -> None:
        """``Jr`` (N, rows, n) = ``A`` times a part of ``Ml_k`` on marker k's columns, zero
        elsewhere, with ``A`` (N, rows, 3) or a number and ``part``:

        - "point": ``R Ml_lin``, the velocity of the marker's origin along the axes its pose
          is given in (R its rotation there: the sensor frame's for a sensor marker, the
          base frame's for a tool point);
        - "ang": ``Ml_ang``, the marker frame's angular velocity along its own axes.

        One batched product on ``Ml``; with the link poses, three blocks stay factored: the
        geometry ``Ml_geo = T Jg`` (``Tg``): ``(A R T) Jg``; the sensor frame's, from its
        twists in the sensor frame ``S = Ad(B) V`` (``spatial``): ``R Ml_lin = S_lin -
        [p]x S_ang`` and ``Ml_ang = R^T S_ang`` (no per-pose 3x3 product); and the marker's
        own columns when they are apart (``Columns``): one BLAS product."""
        point = part == "point"
        number = isinstance(A, float)
        c = self.cols[k]
        for z in c.zero:  # (the other markers', the targets', ...: written by no one here)
            Jr[:, :, z] = 0.0
        if c.spatial:  # the sensor frame's columns, on S = Ad(B) V: (R_B V_lin, R_B V_ang)
            assert self.spatial is not None  # (set with the link poses' Jacobian)
            BV, W, tB = self.spatial
            R, p = self.sensor[k]
            if point:  # R_B V_lin - [p - t_B]x R_B V_ang, [q]x W = sum_a q_a [e_a]x W
                if number:
                    BV, W = BV * A, W * A
                P = BV - ((p - tB) @ (lie.SKEW_BASIS @ W).reshape(3, -1)).reshape(self.n, 3, -1)
                if number:
                    Jr[:, :, c.base] = P
                else:
                    np.matmul(A, P, out=Jr[:, :, c.base])
            else:  # R^T W: one BLAS product on R's transposed view (a transposed view)
                P = lie.lmul(W.T, R).transpose(0, 2, 1)
                if number:
                    np.multiply(P, A, out=Jr[:, :, c.base])
                else:
                    np.matmul(A, P, out=Jr[:, :, c.base])
        if point and (c.width or c.factored or c.apart):  # A R, on Ml_lin
            R = (self.sensor if c.sensor else self.world)[k][0]
            A, number = (R * A if number else A @ R), False
        rows = slice(0, 3) if point else slice(3, 6)
        if c.width:
            M = self.Ml[k][:, rows]
            if c.full:  # marker k's columns are all of x's, in order: straight into J
                (np.multiply if number else np.matmul)(A, M, out=Jr[:, :, :c.width])
            else:
                P = M * A if number else A @ M
                for src, dst in c.pairs:
                    Jr[:, :, dst] = P[:, :, src]
        if c.factored:  # Ml_geo = T Jg, T = Ad(M_k^-1) = [[Rk^T, -Rk^T [tk]x], [0, Rk^T]]
            T, Jg = self.Tg[k]
            if point:
                np.matmul(lie.rmul(A, T[:3]), Jg, out=Jr[:, :, c.geo])
            else:  # (the angular rows of T: zero on the translations)
                AT = T[3:, 3:] * A if number else lie.rmul(A, T[3:, 3:])
                np.matmul(AT, Jg[:, 3:], out=Jr[:, :, c.geo])
        if c.apart:
            K = self.Jk[k][rows]
            Jr[:, :, c.own] = K * A if number else lie.rmul(A, K)


class Columns:
    """Marker k's columns: ``pairs`` [(Ml columns, x columns)] of what ``Ml`` holds, ``width``
    its number of columns, ``full`` (the pairs are all of x's columns in order), ``zero``
    (slices of the columns neither they nor ``geo``, ``base`` and ``own`` write),
    ``sensor``.

    With the marker frames (``frames``) Ml holds the geometry's columns, the sensor frame's
    (a sensor marker) and the marker frame's own (``own``), one batched product over all.
    From the link poses Ml holds none: the geometry is ``factored`` (``Ml_geo = Ad(M_k^-1)
    Jg``: the constant Ad folded into the kind's A, one BLAS product, then one batched
    product on Jg), the sensor frame's columns (``base``) are ``spatial`` (from the sensor
    frame's twists in the sensor frame, ``MarkerRows.put``), and the marker's own columns,
    the same at every pose, are ``apart`` (a BLAS product)."""

    def __init__(self, prob, k: int, sensor: bool, frames: bool):
        ng = prob.n_geometric
        self.own, self.sensor, self.base = prob.marker_cols[k], sensor, prob.base_cols
        self.factored, self.apart = not frames and ng > 0, not frames
        self.spatial = sensor and not frames
        self.geo = slice(0, ng)
        pairs, c = [], 0
        if frames:
            pairs.append((slice(0, ng), slice(0, ng)))
            c = ng
        if sensor and frames:
            pairs.append((slice(c, c + 6), prob.base_cols))
            c += 6
        if not self.apart:
            pairs.append((slice(c, c + self.own.stop - self.own.start), self.own))
            c += self.own.stop - self.own.start
        self.pairs = [(s, d) for s, d in pairs if s.stop > s.start]
        self.width = c
        self.full = frames and all(s == d for s, d in self.pairs) and c == prob.n
        covered = {i for _, d in self.pairs for i in range(d.start, d.stop)}
        if self.factored:
            covered |= set(range(ng))
        if self.apart:
            covered |= set(range(self.own.start, self.own.stop))
        if self.spatial:
            covered |= set(range(self.base.start, self.base.stop))
        self.zero, start = [], None
        for i in range(prob.n + 1):
            if i < prob.n and i not in covered:
                start = i if start is None else start
            elif start is not None:
                self.zero.append(slice(start, i))
                start = None


class MarkerFrames:
    """Marker poses and local Jacobians with each marker a Pinocchio frame of a work model
    (the full model on a serial chain from the universe: see the module)."""

    @classmethod
    def for_problem(cls, prob) -> MarkerFrames | None:
        """This kinematics for ``prob`` if its case is the one above, else None."""
        if prob.robot.kinematics.closed or prob.residual_kind != "pose":
            return None
        if len(prob.blocks) != 1 or type(prob.blocks[0]) is not JointPlacementErrors:
            return None
        links = [prob.frame_ids[m.index] for m in prob.meas.markers]
        if len(set(links)) < len(links):
            # (markers sharing a link: the link poses' one regressor per link and pose beats
            # one per marker: three position markers on UR10's tool0, 4.7 vs 6.5 ms at 1000)
            return None
        roots = {}
        for m in prob.meas.markers:
            roots[m.index] = regressor_root(prob.nominal, prob.frame_ids[m.index])
            if roots[m.index] is None:
                return None
        return cls(prob, roots)

    def __init__(self, prob, roots: dict):
        """``roots``: per marker the first joint of its link's chain (parent: the universe)."""
        self.prob, self.block, self.roots = prob, prob.blocks[0], roots
        model = prob.nominal.copy()
        self.frames, self._link_placements = {}, {}
        for m in prob.meas.markers:
            fid = prob.frame_ids[m.index]
            link = model.frames[fid]
            self._link_placements[m.index] = link.placement.copy()
            self.frames[m.index] = model.addFrame(pin.Frame(
                f"kincal_marker{m.index}", link.parentJoint, fid, link.placement,
                pin.FrameType.OP_FRAME))
        self.model, self.data = model, model.createData()
        # (allocated per evaluation, not kept: with freed memory reused they cost ~1 us, and
        # a problem of 10^5 poses would otherwise hold 0.4 GB between evaluations)
        self._raw_shape = (len(prob.qs), 6, 6 * (model.njoints - 1))

    def evaluate(self, out: MarkerRows, x: np.ndarray, B: pin.SE3, V: np.ndarray,
                 frames: dict) -> None:
        """Fill ``out`` at x (``B``, ``V``: the sensor frame's placement and right Jacobian;
        ``frames``: {k: (M_k, Jk)})."""
        prob, b, model, data = self.prob, self.block, self.model, self.data
        ng = prob.n_geometric
        xg = x[:ng]
        b.apply(model, xg)
        b.prepare(model, xg)
        ks = list(self.frames)
        for k in ks:
            model.frames[self.frames[k]].placement = self._link_placements[k] * frames[k][0]
        raw = {k: np.empty(self._raw_shape) for k in ks}
        fk, reg, L = pin.forwardKinematics, pin.computeFrameKinematicRegressor, pin.LOCAL
        rows = prob.reading_rows
        if len(ks) == 1:  # (the common case: two Pinocchio calls per pose)
            f, a = self.frames[ks[0]], raw[ks[0]]
            for i, q in enumerate(rows):
                fk(model, data, q)
                a[i] = reg(model, data, f, L)
        else:
            fr = [(self.frames[k], raw[k]) for k in ks]
            for i, q in enumerate(rows):
                fk(model, data, q)
                for f, a in fr:
                    a[i] = reg(model, data, f, L)
        n = len(rows)
        for m in prob.meas.markers:
            k = m.index
            sensor = out.cols[k].sensor
            j0 = self.roots[k]
            M0 = model.jointPlacements[j0]
            root = raw[k][:, :, 6 * (j0 - 1):6 * j0]
            if sensor:  # the marker's pose in the sensor frame, B oMm = (B M_0) Y^-1
                out.sensor[k] = lie.pose_from_regressor(root, B * M0)
            else:
                out.world[k] = lie.pose_from_regressor(root, M0)
            Ml = np.empty((n, 6, out.cols[k].width))
            b.finish(raw[k], out=Ml[:, :, :ng])
            c = ng
            if sensor:
                Ml[:, :, c:c + 6] = (root.reshape(6 * n, 6) @ (M0.inverse().action @ V)
                                     ).reshape(n, 6, 6)
                c += 6
            Ml[:, :, c:] = frames[k][1]  # (the marker's own: not apart, the model has geometry)
            out.Ml[k] = Ml


class PoseRows:
    """The pose residuals and their Jacobian of one problem (see the module)."""

    def __init__(self, prob, marker_frames: bool = True):
        """``marker_frames=False``: the link poses' way even where the marker frames apply
        (tests)."""
        self.prob = prob
        #: the marker frames (``MarkerFrames``) or None where they do not apply; made with
        #: the first Jacobian (a model copy and its Data: 450 us on TALOS)
        self._frames: MarkerFrames | None = None
        self._use_frames = marker_frames
        self._markers = {m.index: m for m in prob.meas.markers}
        self._cols = {way: {m.index: Columns(prob, m.index, tool_kind(m) is None, way)
                            for m in prob.meas.markers} for way in (True, False)}
        # fixed per problem: the frames' columns of x and each row block's fill
        self._base_cols, self._marker_cols = prob.base_cols, prob.marker_cols
        self._fills = [(KINDS[blk.kind].fill, self._markers[blk.marker], blk)
                       for blk in prob.layout]

    @property
    def frames(self) -> MarkerFrames | None:
        if self._use_frames:
            self._frames, self._use_frames = MarkerFrames.for_problem(self.prob), False
        return self._frames

    def residuals(self, x: np.ndarray, jacobian: bool = True, kinematic: bool = False):
        """Weighted residuals (n_residuals,) and Jacobian (n_residuals, n) or None at x; the
        prior's rows are left to the problem (zeros in J)."""
        prob = self.prob
        mf = self.frames if jacobian else None
        out = MarkerRows(prob, x, kinematic, jacobian, self._cols[mf is not None])
        B, V = prob.base.placement_and_jacobian(x[self._base_cols])
        frames = {k: prob.markers[k].placement_and_jacobian(x[sl])
                  for k, sl in self._marker_cols.items()}
        if mf is not None:
            mf.evaluate(out, x, B, V, frames)
        else:
            if jacobian:
                out.spatial = (B.rotation @ V[:3], B.rotation @ V[3:], B.translation)
            self._from_link_poses(out, x, B, frames)
        r = np.empty(prob.n_residuals)
        J = np.empty((prob.n_residuals, prob.n)) if jacobian else None
        # the rows of each (marker, kind) block, by its kind (measurements/<kind>.py)
        for fill, m, blk in self._fills:
            fill(prob, out, m, blk, r, J)
        if J is not None:
            J[prob.n_measurement_residuals:] = 0.0
        return r, J

    def _from_link_poses(self, out: MarkerRows, x, B, frames) -> None:
        """The marker poses and, with a Jacobian, Ml's factors (``MarkerRows.put``: the
        geometry's ``Ad(M_k^-1) Jg``, the marker's own ``Jk``; the sensor frame's are
        ``out.spatial``)."""
        prob = self.prob
        R, p, Jg = prob.link_poses(x, jacobian=out.jacobian)
        ng = prob.n_geometric
        for m in prob.meas.markers:
            k, f = m.index, prob.frame_ids[m.index]
            Mk, Jk = frames[k]
            Rw, pw = out.world[k] = marker_pose(R[f], p[f], Mk)
            if out.cols[k].sensor:
                out.sensor[k] = in_sensor_frame(B, Rw, pw)
            if not out.jacobian:
                continue
            if ng:  # Ml_geo = Ad(M_k^-1) Jg, left factored (MarkerRows.put)
                out.Tg[k] = Mk.inverse().action, Jg[f]
            out.Jk[k] = Jk
