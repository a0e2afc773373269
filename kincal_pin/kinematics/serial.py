"""Kinematics of a tree (no loops): Pinocchio's forward kinematics and frame kinematic
regressor, per pose; the readings are every movable one-dof joint."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .. import lie
from ..errors import ModelError
from .base import Chain, Kinematics

# the batched helpers of the leaf module ``lie``, under the names this code uses
_rmul, _regressor_root, _pose_from_regressor = lie.rmul, lie.regressor_root, lie.pose_from_regressor


class SerialKinematics(Kinematics):
    """A tree's kinematics: the readings are the movable one-dof joints."""

    closed = False

    @property
    def actuated(self) -> tuple:
        return tuple(self.robot.joint_names)

    def reference_configuration(self) -> np.ndarray:
        return pin.neutral(self.robot.model)

    def bind(self, meas) -> np.ndarray:
        return meas._bind_serial(self.robot)

    def check_chain(self, frame: str) -> None:
        """Refuse a marker link moved by a joint of several degrees of freedom (floating,
        planar): readings are one value per joint."""
        robot = self.robot
        j = robot.model.frames[robot.frame_id(frame)].parentJoint
        multi = []
        while j > 0:
            if robot.model.joints[j].nv != 1:
                multi.append(f"{robot.model.names[j]} ({robot.model.joints[j].shortname()}, "
                             f"{robot.model.joints[j].nv} dof)")
            j = robot.model.parents[j]
        if multi:
            raise ModelError(f"{robot.name}: the link {frame!r} is moved by joint(s) with several "
                             f"degrees of freedom: {', '.join(multi)}; kincal_pin reads one value "
                             "per joint: describe them as chains of 1-dof joints, or fix them")

    def nominal_configurations(self, qs: np.ndarray, model=None, meas=None):
        return (self.robot.model if model is None else model), qs

    def close(self, readings: np.ndarray):
        Q = np.array([self.robot.configuration(a) for a in readings]).reshape(
            len(readings), self.robot.model.nq)
        return Q, np.ones(len(readings), bool)

    def sample(self, n: int, rng: np.random.Generator, margin: float = 0.05,
               min_singularity: float = 0.05, refused: dict | None = None) -> np.ndarray:
        """(n, J) joint readings uniform within the limits (shrunk by ``margin`` of the
        range); a tree has no singularity of its own to keep clear of."""
        lo, hi = self.robot.joint_limits()
        span = hi - lo
        return rng.uniform(lo + margin * span, hi - margin * span, size=(n, len(lo)))

    def error_blocks(self, model, meas) -> list:
        return model.serial_blocks(self.robot, meas)

    def chain(self, model, dv, frame_id) -> SerialChain:
        return SerialChain(self.robot, model, dv, frame_id)

    def at(self, readings=None):
        model = self.robot.model
        return model, (pin.neutral(model) if readings is None
                       else self.robot.configuration(readings))

    # ------------------------------------------------------------------ link poses
    def link_poses(self, prob, x, qs=None, jacobian=False):
        if not prob.blocks and qs is None:
            # nominal geometry: the link poses do not depend on x; computed once, shared by
            # every nominal-geometry problem on these measurements and robot and by the
            # closed-form frames (``Kinematics.nominal_link_poses``)
            if prob._static is None:
                prob._static = self.nominal_link_poses(prob.meas, prob._uniq_frames)
            R, p = prob._static
            return R, p, ({f: np.zeros((len(prob.qs), 6, 0)) for f in R} if jacobian else None)
        return _link_poses(prob, x, qs, jacobian)

    def closed_configurations(self, prob, x):
        model, dv = prob.model_at(x)
        return prob._configs(model, dv, prob.qs, prob.split(np.asarray(x, float))[0])


class SerialChain(Chain):
    """A tree's frame at readings: Pinocchio's frame Jacobian (LOCAL) per pose, its columns
    of the readings' joints (three Pinocchio calls per pose: ~2.5 us on UR10;
    ``computeFrameJacobian`` alone would not place the frame, as it leaves ``oMi`` alone)."""

    def __init__(self, robot, model, dv, frame_id):
        self.model, self.data, self.fid = model, model.createData(), int(frame_id)
        self.dv = np.asarray(dv, float)
        self.flat = model.nq == model.nv
        self.cols = np.array([model.joints[robot.joint_id(n)].idx_v for n in robot.joint_names])
        self.n = len(self.cols)
        self._q0 = pin.neutral(model)

    def poses(self, readings):
        A = np.atleast_2d(np.asarray(readings, float))
        n = len(A)
        H, J = np.empty((n, 4, 4)), np.empty((n, 6, self.n))
        model, data, fid, cols = self.model, self.data, self.fid, self.cols
        jj, upd, get = pin.computeJointJacobians, pin.updateFramePlacement, pin.getFrameJacobian
        L, oMf = pin.LOCAL, data.oMf
        if self.flat:
            Q = np.tile(self._q0 + self.dv, (n, 1))
            Q[:, cols] += A
        else:
            Q = [pin.integrate(model, self._q0, self._v(a)) for a in A]
        for i, q in enumerate(Q):
            jj(model, data, q)
            upd(model, data, fid)
            J[i] = get(model, data, fid, L)[:, cols]
            H[i] = oMf[fid].homogeneous
        return H, J, np.ones(n, bool)

    def _v(self, a):
        v = self.dv.copy()
        v[self.cols] += a
        return v


def _link_poses(prob, x, qs, jacobian):
    """Per pose only Pinocchio calls run in Python; everything else is batched."""
    geo, _, _ = prob.split(x)
    model, dv = prob._perturbed_work_model(geo)
    data = prob._work_data(model)
    qs = prob._configs(model, dv, prob.qs, geo) if qs is None else prob._configs(model, dv, qs)
    n = len(qs)
    blocks = prob.blocks if jacobian else []
    for b, xb in zip(blocks, geo, strict=False):
        b.prepare(model, xb)
    plan = _link_plan(prob, model, data, jacobian)
    frames, fk, ufp, from_reg = plan["frames"], plan["fk"], plan["ufp"], plan["from_reg"]
    H = {f: np.empty((n, 4, 4)) for f in frames if f not in from_reg}
    raw = {fk_: np.empty((n,) + shape) for fk_, shape in plan["shapes"].items()}
    stores = [(f, [(b.record, raw[f, k], getattr(b, "records_full_regressor", False))
                   for k, b in enumerate(blocks)], H.get(f))
              for f in frames]
    # attribute look-ups cost ~0.3 us each: bound once
    oMf, update, L = data.oMf, pin.updateFramePlacement, pin.LOCAL
    reg = pin.computeFrameKinematicRegressor
    if qs is prob.qs:
        qs = prob.reading_rows
    if len(frames) == 1 and frames[0] in from_reg:
        # the common case (one marker link, the full model, poses from the regressor):
        # two Pinocchio calls per pose
        f, out = frames[0], raw[frames[0], 0]
        for i, q in enumerate(qs):
            fk(model, data, q)
            out[i] = reg(model, data, f, L)
    else:
        for i, q in enumerate(qs):
            fk(model, data, q)
            for f, recs, Hf in stores:
                if ufp:
                    update(model, data, f)
                for rec, out, is_reg in recs:
                    # (the full regressor called directly: a method call costs 0.3 us)
                    out[i] = reg(model, data, f, L) if is_reg else rec(model, data, f)
                if Hf is not None:
                    Hf[i] = oMf[f].homogeneous
    R = {f: H[f][:, :3, :3] for f in H}
    p = {f: H[f][:, :3, 3] for f in H}
    for f, j0 in from_reg.items():
        R[f], p[f] = _pose_from_regressor(raw[f, 0][:, :, 6 * (j0 - 1):6 * j0],
                                          model.jointPlacements[j0])
    J = None
    if jacobian:
        J = {}
        for f in frames:
            parts = [b.finish(raw[f, k]) for k, b in enumerate(blocks)]
            J[f] = (parts[0] if len(parts) == 1 else
                    np.concatenate(parts, axis=2) if parts else np.zeros((n, 6, 0)))
    return R, p, J


def _link_plan(prob, model, data, jacobian: bool) -> dict:
    """What one ``_link_poses`` evaluation calls per pose, fixed by the model's structure
    and the blocks (worked out once per problem, kept in ``prob._plans``): the marker links,
    the forward kinematics call, whether the frames need an update, the links whose poses
    come from their full regressor, and the shape of each block's record."""
    if jacobian in prob._plans:
        return prob._plans[jacobian]
    blocks = prob.blocks if jacobian else []
    frames = prob._uniq_frames
    jj = any(b.needs == "joint_jacobians" for b in blocks)
    fk = pin.computeJointJacobians if jj else pin.forwardKinematics
    # the full regressor of a frame holds its pose: no per-pose copy of oMf needed
    from_reg = {}
    if len(blocks) == 1 and getattr(blocks[0], "records_full_regressor", False):
        from_reg = {f: j0 for f in frames
                    if (j0 := _regressor_root(model, f)) is not None}
    shapes = {}
    fk(model, data, prob.qs[0])
    for f in frames:
        pin.updateFramePlacement(model, data, f)
        for k, b in enumerate(blocks):
            shapes[f, k] = b.record(model, data, f).shape
    plan = {"frames": frames, "fk": fk, "from_reg": from_reg, "shapes": shapes,
            "ufp": not (len(blocks) == 1 and blocks[0].updates_frame)}
    prob._plans[jacobian] = plan
    return plan

