"""Kinematics of a closed-loop robot: each pose's loops closed on the (perturbed) model by
``loops.closure.ClosedLoop``, the passive joints following the actuated readings; the link
poses' parameter Jacobians by the implicit function theorem (the passive joints move to keep
the loops closed) for every elementary error: joint placements, loop frames, actuator zeros."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..errors import InvalidArgument, KincalError, LoopDefinitionError, LoopNotClosed
from ..loops.closure import ClosedLoop, add_loop_frames
from ..loops.pus import PUSGeometry
from .base import Chain, Kinematics


class ClosedLoopKinematics(Kinematics):
    """A closed-loop robot's kinematics: the readings are its actuated joints."""

    closed = True
    reading_label = "actuated joints"

    def __init__(self, robot):
        super().__init__(robot)
        self.spec = robot.loops
        # the loop frames (kincal_loop_<name>_a/_b) belong to the model: loop geometry
        # errors perturb their placements like joint placements
        add_loop_frames(robot.model, self.spec)

    @property
    def actuated(self) -> tuple:
        return tuple(self.spec.actuated)

    def reference_configuration(self) -> np.ndarray:
        """Neutral configuration with the loops' reference joint values (nominal assembly)."""
        model = self.robot.model
        q = pin.neutral(model)
        for name, value in self.spec.reference.items():
            j = model.getJointId(name)
            q[model.joints[j].idx_q] = value
        return q

    def closed_loop(self) -> ClosedLoop:
        """Loop-closure kinematics of the nominal model, closed at the reference."""
        robot = self.robot
        cl = ClosedLoop(robot.model, self.spec, self.reference_configuration())
        q0 = cl.solve(cl.q[cl.actuated_q])
        cl.q_reference = q0.copy()
        try:
            cl.check_mobility(q0)
        except LoopDefinitionError as exc:
            if robot.urdf_xml is not None:
                raise
            # MJCF has no planar closure: its connect constraints on planar mechanisms carry
            # redundant (consistent) equations. Say so instead of refusing the file.
            robot.notes.append(f"redundant closure equations: {exc}")
        return cl

    def bind(self, meas) -> np.ndarray:
        return meas._bind_closed(self.robot)

    def check_chain(self, frame: str) -> None:
        """Nothing to refuse: a closed-loop robot's multi-dof joints are passive (a free
        platform located by its legs): loop closure sets them."""

    def nominal_configurations(self, qs: np.ndarray, model=None, meas=None):
        cl = self.closed_loop()  # (the nominal model's closure: ``model`` is not used)
        out = np.empty((len(qs), cl.model.nq))
        for i, q in enumerate(qs):
            try:
                out[i] = cl.solve(q[cl.actuated_q], cl.q_reference)
            except LoopNotClosed as exc:
                if meas is None:
                    raise
                hint = ("the nominal robot cannot assemble at this row's actuated readings: "
                        "check them (units, zeros, column order) or leave the row out")
                raise exc.at(meas.source, None if meas.rows is None else int(meas.rows[i]),
                             hint=hint, cli_hint=hint) from None
        return cl.model, out

    def close(self, readings: np.ndarray):
        cl = self.closed_loop()
        q_reference = cl.q_reference
        assert q_reference is not None  # closed by closed_loop()
        closed, ok = np.empty((len(readings), cl.model.nq)), np.ones(len(readings), bool)
        for i, a in enumerate(readings):
            try:
                cl.q = q_reference.copy()
                closed[i] = cl.solve(a)
            except LoopNotClosed:
                ok[i] = False
        return closed, ok

    def sample(self, n, rng, margin=0.05, min_singularity=0.05, refused=None):
        return sample_closed(self.robot, n, rng, margin=margin, min_singularity=min_singularity,
                             refused=refused)

    def singularity(self, configurations, threshold):
        cl = self.closed_loop()
        s_ref = cl.closeness_to_singularity(cl.q_reference)
        s = [cl.closeness_to_singularity(q) / s_ref for q in configurations]
        return {"closest": float(min(s)), "pose": int(np.argmin(s)), "threshold": threshold}

    # ------------------------------------------------------------------ models
    def error_blocks(self, model, meas) -> list:
        return model.closed_loop_blocks(self.robot, meas)

    @property
    def declares_parameters(self) -> bool:
        return bool(self.spec.parameters)

    def ik_link(self) -> str | None:
        """The platform of a robot whose loops are PUS legs (closed-form inverse
        kinematics), or None."""
        robot = self.robot
        if "ik_link" not in robot.cache:
            link = self.spec.workspace.link if self.spec.workspace else None
            cl = self.closed_loop()
            if link is None:  # the body every loop's second frame is on
                names = {cl.model.frames[fb].parentFrame for _, fb in cl.loop_frames}
                link = cl.model.frames[names.pop()].name if len(names) == 1 else None
            try:
                if link is None or any(lp.kind != "point" for lp in self.spec.loops):
                    raise KincalError("not PUS")
                PUSGeometry.from_closed_loop(cl, link)
            except KincalError:
                link = None
            robot.cache["ik_link"] = link
        return robot.cache["ik_link"]

    def chain(self, model, dv, frame_id) -> ClosedChain:
        return ClosedChain(self, model, dv, frame_id)

    def closed_form_inverse(self, model, dv, frame_id):
        """The PUS legs' closed form (seed 004 eq. 5, ``loops.pus``) on ``model``'s geometry
        when ``frame_id`` is the platform they carry: rail strokes minus the calibrated zero
        offsets ``dv``, in reading order; None otherwise."""
        from ..loops.pus import PUSLegs
        link = self.ik_link()
        if link is None or model.frames[frame_id].name != link:
            return None
        cl = ClosedLoop(model, self.spec, self.reference_configuration())
        geo = PUSGeometry.from_model(cl.model, PUSLegs.of(cl, link))
        order = [geo.legs.index(n) for n in self.actuated]
        offsets = np.asarray(dv, float)[cl.actuated_v]

        def inverse(R, p):
            return geo.inverse(p, R)[:, order] - offsets
        return inverse

    def require_serial(self, what: str) -> None:
        raise InvalidArgument(f"{what}: serial robots")

    # ------------------------------------------------------------------ display
    def at(self, readings=None):
        cl = self.closed_loop()
        q = cl.solve(readings) if readings is not None else cl.q
        return cl.model, q

    def closures(self) -> list:
        cl = self.closed_loop()
        return [(lp.name, fa, fb)
                for (lp, _, _), (fa, fb) in zip(cl.constraints, cl.loop_frames, strict=True)]

    def closure_residual(self, q) -> float:
        return float(max(self.closed_loop().loop_residuals(q).values()))

    def describe(self) -> str:
        return f", {len(self.spec.loops)} loops"

    # ------------------------------------------------------------------ link poses
    def shape_joints(self, frame_ids) -> list[int]:
        """Every one-dof joint: the legs of the loops place the marker links together."""
        model = self.robot.model
        return [j for j in range(1, model.njoints) if model.joints[j].nv == 1]

    def link_poses(self, prob, x, qs=None, jacobian=False):
        """Marker-link poses of a closed-loop robot: each pose's loops closed on the
        perturbed model (warm-started from the last evaluation, on the reference assembly
        branch), and the parameter Jacobian by the implicit function theorem (the passive
        joints move to keep the loops closed: ``ClosedLoop.parameter_jacobians``)."""
        x = np.asarray(x, float)
        if not prob.blocks and prob._static is not None:
            R, p = prob._static
            return R, p, ({f: np.zeros((len(prob.qs), 6, 0)) for f in R} if jacobian else None)
        model, dv = prob.model_at(x)
        cl = ClosedLoop(model, self.spec, self.reference_configuration())
        cl.q_reference = cl.solve(cl.q[cl.actuated_q])
        geo, _, _ = prob.split(x)
        for b, xb in zip(prob.blocks, geo, strict=True):
            b.prepare(model, xb)
        n, frames = len(prob.qs), prob._uniq_frames
        Q = np.empty((n, model.nq))
        H = {f: np.empty((n, 4, 4)) for f in frames}
        raw = {f: None for f in frames}
        data = cl.model.createData()
        warm = prob._closed_cache
        act = prob.qs[:, cl.actuated_q] + dv[cl.actuated_v]  # readings + zero offsets
        for i in range(n):
            # each pose from its own last closure, or from the reference: never from another
            # pose (a path between two poses may lead to another assembly mode)
            cl.q = warm[i] if warm is not None else cl.q_reference.copy()
            try:
                q = cl.solve(act[i])
            except LoopNotClosed as exc:
                raise exc.at(prob.meas.source, int(prob.meas.rows[i])) from None
            Q[i] = q
            pin.framesForwardKinematics(cl.model, data, q)
            for f in frames:
                H[f][i] = data.oMf[f].homogeneous
            if jacobian and prob.blocks:
                for f, P in cl.parameter_jacobians(frames, q).items():
                    if raw[f] is None:
                        raw[f] = np.empty((n,) + P.shape)
                    raw[f][i] = P
        prob._closed_cache = Q
        R = {f: H[f][:, :3, :3] for f in frames}
        p = {f: H[f][:, :3, 3] for f in frames}
        if not prob.blocks:
            prob._static = (R, p)
        J = None
        if jacobian:
            J = {f: (np.concatenate([b.finish(raw[f]) for b in prob.blocks], axis=2)
                     if prob.blocks else np.zeros((n, 6, 0))) for f in frames}
        return R, p, J

    def closed_configurations(self, prob, x):
        self.link_poses(prob, np.asarray(x, float), None, False)
        return prob._closed_cache.copy()


class ClosedChain(Chain):
    """A closed-loop robot's frame at actuated readings: the loops closed on ``model`` from
    the reference assembly at each pose (``ClosedLoop.solve``: on the reference branch), the
    Jacobian through the implicit function theorem (``ClosedLoop.frame_jacobian``)."""

    def __init__(self, kin, model, dv, frame_id):
        self.cl = ClosedLoop(model, kin.spec, kin.reference_configuration())
        self.cl.q_reference = self.cl.solve(self.cl.q[self.cl.actuated_q])
        self.fid, self.n = int(frame_id), len(kin.actuated)
        self.offsets = np.asarray(dv, float)[self.cl.actuated_v]
        self.data = self.cl.model.createData()

    def poses(self, readings):
        A = np.atleast_2d(np.asarray(readings, float))
        n, cl = len(A), self.cl
        H, J = np.tile(np.eye(4), (n, 1, 1)), np.zeros((n, 6, self.n))
        ok = np.ones(n, bool)
        for i, a in enumerate(A):
            cl.q = cl.q_reference.copy()
            try:
                q = cl.solve(a + self.offsets)
            except LoopNotClosed:
                ok[i] = False
                continue
            J[i] = cl.frame_jacobian(self.fid, q)
            pin.framesForwardKinematics(cl.model, self.data, q)
            H[i] = self.data.oMf[self.fid].homogeneous
        return H, J, ok


# ---------------------------------------------------------------------------- sampling
def sample_closed(robot, n: int, rng: np.random.Generator, margin: float = 0.05,
                  min_singularity: float = 0.05, max_tries: int = 50,
                  refused: dict | None = None) -> np.ndarray:
    """(n, n_actuated) actuated values of ``robot`` (a ``kincal_pin.Robot``; not imported
    here, which imports this module) within their limits (shrunk by ``margin``) at which the
    loops close on the reference branch and stay clear of singularities (smallest singular
    value of the passive constraint Jacobian above ``min_singularity`` times its reference
    value, all along the straight actuated path from the reference).

    A robot whose description declares a workspace (``<kincal:workspace>``) and whose legs
    have a closed-form inverse kinematics (PUS) is sampled in its workspace instead: link
    poses uniform in the cylinder (orientations within its angle), actuated values by the
    IK, then the same checks, and the closed pose must be the sampled one (else it is another
    assembly). ``refused``, a dict of the caller's, gets the refused samples added to its
    counts by reason (also when too few samples close and a KincalError is raised)."""
    cl = robot.closed_loop()
    m = cl.model
    lo, hi = m.lowerPositionLimit[cl.actuated_q], m.upperPositionLimit[cl.actuated_q]
    lo, hi = np.where(np.isfinite(lo), lo, -np.pi), np.where(np.isfinite(hi), hi, np.pi)
    span = hi - lo
    alo, ahi = lo + margin * span, hi - margin * span
    s_ref = cl.closeness_to_singularity(cl.q_reference)
    out: list[np.ndarray] = []
    refused = {} if refused is None else refused
    for reason in ("unreachable", "near-singular", "passive limits"):
        refused.setdefault(reason, 0)
    # passive joints kept inside their limits shrunk like the actuated ones: a perturbed
    # parallelogram folds a few degrees before its nominal flat configuration
    pspan = np.where(np.isfinite(m.upperPositionLimit - m.lowerPositionLimit),
                     m.upperPositionLimit - m.lowerPositionLimit, 0.0)
    pspan = np.where(pspan > 1e6, 0.0, pspan)
    plo, phi = m.lowerPositionLimit + margin * pspan, m.upperPositionLimit - margin * pspan
    plo[cl.actuated_q], phi[cl.actuated_q] = -np.inf, np.inf
    for j in range(1, m.njoints):  # a free body's quaternion has no limits to keep
        if m.joints[j].nq != 1:
            sl = slice(m.joints[j].idx_q, m.joints[j].idx_q + m.joints[j].nq)
            plo[sl], phi[sl] = -np.inf, np.inf
    # first-order screen: the passive joints predicted from the reference by the implicit
    # function theorem (exact for ideal parallelograms), before any loop is closed
    S = cl.passive_sensitivity(cl.q_reference)
    a_ref = cl.q_reference[cl.actuated_q]
    pv = cl.passive_v  # velocity indices; equal to configuration indices when nq == nv
    same = all(m.joints[j].nq == m.joints[j].nv for j in range(1, m.njoints))
    draw = _workspace_sampler(robot, cl, rng, refused)
    data = m.createData()  # for the workspace samples' check
    for _ in range(max_tries * n):
        if len(out) == n:
            break
        if draw is None:
            a, target = rng.uniform(alo, ahi), None
        else:
            a, target = draw()
            if a is None:
                continue
            if np.any(a < alo) or np.any(a > ahi):
                refused["actuated limits"] = refused.get("actuated limits", 0) + 1
                continue
        if same:
            pred = cl.q_reference[pv] + S @ (a - a_ref)
            if np.any(pred < plo[pv] - 0.2) or np.any(pred > phi[pv] + 0.2):
                refused["passive limits"] += 1
                continue
        cl.q = cl.q_reference.copy()
        try:
            q = cl.solve(a)
        except LoopNotClosed:
            refused["unreachable"] += 1
            continue
        if np.any((q < plo - 1e-9) | (q > phi + 1e-9)):
            refused["passive limits"] += 1
            continue
        if target is not None:
            fid, M = target
            pin.framesForwardKinematics(m, data, q)
            if np.abs(pin.log6(data.oMf[fid].inverse() * M).vector).max() > 1e-6:
                refused["other assembly"] = refused.get("other assembly", 0) + 1
                continue
        # the straight actuated path from the reference must stay clear of singularities too:
        # a perturbed robot cannot pass where the nominal one is singular
        cl.q = cl.q_reference.copy()
        worst = np.inf
        for t in np.linspace(0.2, 1.0, 5):
            worst = min(worst, cl.closeness_to_singularity(cl.solve(a_ref + t * (a - a_ref))))
        if worst < min_singularity * s_ref:
            refused["near-singular"] += 1
            continue
        out.append(a)
    if len(out) < n:
        raise KincalError(f"{robot.name}: only {len(out)} of {n} sampled configurations close on "
                          f"the reference branch clear of singularities ({refused})")
    return np.array(out)


def _workspace_sampler(robot, cl, rng, refused):
    """A function drawing (actuated values, (frame id, target pose)) from the robot's declared
    workspace through the closed-form IK, or None (no workspace, or no closed-form IK)."""
    ws = robot.loops.workspace
    if ws is None:
        return None
    try:
        ik = PUSGeometry.from_closed_loop(cl, ws.link)
    except KincalError:
        return None
    m = cl.model
    fid = m.getFrameId(ws.link, pin.FrameType.BODY)
    data = m.createData()
    pin.framesForwardKinematics(m, data, cl.q_reference)
    R0 = data.oMf[fid].rotation.copy()
    ax = "xyz".index(ws.axis)
    others = [i for i in range(3) if i != ax]

    def draw():
        p = np.array(ws.center, float)
        rad, ang = ws.radius * np.sqrt(rng.uniform()), rng.uniform(0, 2 * np.pi)
        p[ax] += rng.uniform(-ws.length / 2, ws.length / 2)
        p[others[0]] += rad * np.cos(ang)
        p[others[1]] += rad * np.sin(ang)
        w = rng.normal(size=3)
        w *= ws.max_angle * rng.uniform() ** (1 / 3) / np.linalg.norm(w)
        R = pin.exp3(w) @ R0
        try:
            a = ik.inverse(p, R[None])[0]
        except LoopNotClosed:
            refused["unreachable"] += 1
            return None, None
        return a, (fid, pin.SE3(R, p))
    return draw
