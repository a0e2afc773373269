"""Loop-closure kinematics on Pinocchio constraint models.

Each loop becomes a Pinocchio 4 constraint model between its two frames:
``PointAnchorConstraintModel`` for point and planar loops (residual: position of frame b in
frame a; planar keeps its two in-plane components), ``FrameAnchorConstraintModel`` for rigid
ones (residual ``log6(aMb)``, Jacobian ``Jlog6 Ad(bMa)`` times the constraint's own).

Given the actuated joints, the passive ones solve ``c(q) = 0`` by damped Gauss–Newton,
warm-started from the last solution. Derivatives follow from the implicit function theorem:
``dq_p = -C_p^+ (C_a dq_a + C_theta dtheta)``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pinocchio as pin
from scipy.linalg.lapack import dgesv

from ..errors import LoopDefinitionError, LoopNotClosed
from .definition import LoopSpec

#: closure residual [m, rad] below which one simplified-Newton step (the Jacobian kept)
#: finishes the closure: from 1e-8 it lands at ~1e-16, below ``ClosedLoop.tol`` (1e-12);
#: when it does not, the damped Gauss-Newton iteration goes on. Saves one Jacobian and one
#: solve per pose along a trajectory (2.95 -> ~1.95 closure Jacobians)
FINISH_RESIDUAL = 1e-8


def _solve_passive(Jp: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Jp^-1 rhs: LU when there are as many closure equations as passive joints (the usual
    mechanism; LAPACK's dgesv directly, 3 us against numpy.linalg.solve's 7 us at 18 x 18),
    least squares otherwise or at a singularity."""
    if Jp.shape[0] == Jp.shape[1]:
        x, info = dgesv(Jp, rhs)[2:]
        if info == 0:
            return x
    return np.linalg.lstsq(Jp, rhs, rcond=None)[0]


class GeometryLayout:
    """Columns of the elementary geometric errors of a closed-loop robot: 6 per joint
    placement (``M_j <- M_j exp6(xi)``, joint ids 1..njoints-1), 6 per loop frame
    (``kincal_loop_*`` placements, loop order, side a then b), 1 per actuated joint's reading
    offset (``spec.actuated`` order)."""

    def __init__(self, njoints: int, n_loops: int, n_actuated: int):
        self.n_joint_columns = 6 * (njoints - 1)
        self.n_loops, self.n_actuated = n_loops, n_actuated
        self.n = self.n_joint_columns + 12 * n_loops + n_actuated

    def joint_columns(self, j: int) -> slice:
        return slice(6 * (j - 1), 6 * j)

    def loop_frame_columns(self, k: int, side: str) -> slice:
        start = self.n_joint_columns + 12 * k + (6 if side == "b" else 0)
        return slice(start, start + 6)

    @property
    def offset_columns(self) -> np.ndarray:
        return self.n_joint_columns + 12 * self.n_loops + np.arange(self.n_actuated)


def loop_frame_name(loop: str, side: str) -> str:
    return f"kincal_loop_{loop}_{side}"


def add_loop_frames(m: pin.Model, spec: LoopSpec) -> list[tuple[int, int]]:
    """Ids of the two frames of every loop (``kincal_loop_<name>_a`` / ``_b``), added to ``m``
    where it does not have them yet (a model that has them, perhaps with perturbed placements,
    keeps its own)."""
    out = []
    for lp in spec.loops:
        ids = []
        for side, fr in (("a", lp.a), ("b", lp.b)):
            name = loop_frame_name(lp.name, side)
            if m.existFrame(name):
                ids.append(m.getFrameId(name))
                continue
            if fr.link is None:  # given on a joint (MJCF constraints)
                parent_joint, placement = fr.joint, fr.placement
                parent_frame = next((f for f in range(m.nframes)
                                     if m.frames[f].parentJoint == fr.joint
                                     and m.frames[f].type == pin.FrameType.JOINT), 0)
            else:
                parent_frame = m.getFrameId(fr.link, pin.FrameType.BODY)
                body = m.frames[parent_frame]
                parent_joint, placement = body.parentJoint, body.placement * fr.placement
            ids.append(m.addFrame(pin.Frame(name, parent_joint, parent_frame, placement,
                                            pin.FrameType.OP_FRAME)))
        out.append(tuple(ids))
    return out


class ClosedLoop:
    """Closed-loop kinematics of a model with loops.

    Attributes:
        model: a copy of the model with one frame per loop side
            (``kincal_loop_<name>_a`` / ``_b``).
        actuated_v / passive_v: velocity indices of the actuated and passive joints.
        q: the last closed configuration (the warm start of the next solve).
    """

    def __init__(self, model: pin.Model, spec: LoopSpec, q_reference: np.ndarray | None = None,
                 tol: float = 1e-12, max_iter: int = 60, max_step: float = 0.25,
                 jump_tol: float = 0.05):
        self.spec, self.tol, self.max_iter, self.max_step = spec, tol, max_iter, max_step
        #: largest passive-joint change [rad, m] a corrector may make beyond the prediction
        self.jump_tol = jump_tol
        self.model = model.copy()
        m = self.model
        self.loop_frames = add_loop_frames(m, spec)
        self.constraints = []
        for lp, ids in zip(spec.loops, self.loop_frames, strict=True):
            fa, fb = m.frames[ids[0]], m.frames[ids[1]]
            C = (pin.FrameAnchorConstraintModel if lp.kind == "rigid" else
                 pin.PointAnchorConstraintModel)
            cm = C(m, fa.parentJoint, fa.placement, fb.parentJoint, fb.placement)
            self.constraints.append((lp, cm, cm.createData()))
        self.data = m.createData()
        names = {m.names[j]: j for j in range(1, m.njoints)}
        self.actuated_joints = [names[n] for n in spec.actuated]
        for j in self.actuated_joints:
            if m.joints[j].nq != 1:
                raise LoopDefinitionError(spec.source, f"actuated joint {m.names[j]!r} must be "
                                          "revolute or prismatic")
        self.actuated_v = np.array([m.joints[j].idx_v for j in self.actuated_joints], dtype=int)
        self.actuated_q = np.array([m.joints[j].idx_q for j in self.actuated_joints], dtype=int)
        self.passive_v = np.setdiff1d(np.arange(m.nv), self.actuated_v)
        #: the columns of the parameter Jacobians (elementary geometric errors)
        self.layout = GeometryLayout(m.njoints, len(spec.loops), len(self.actuated_v))
        self.n_joint_columns, self.n_geometry = self.layout.n_joint_columns, self.layout.n
        from ..geometry import is_prismatic
        self._revolute_q = np.array([m.joints[j].idx_q for j in range(1, m.njoints)
                                     if m.joints[j].nq == 1 and not is_prismatic(m, j)], dtype=int)
        self.n_rows = sum(lp.size for lp in spec.loops)
        # (kind, first row, last row, constraint model, its data) per loop, read once: the
        # attribute look-ups cost ~1 us per loop and evaluation
        rows, i = [], 0
        for lp, cm, cd in self.constraints:
            rows.append((lp.kind, i, i + lp.size, cm, cd))
            i += lp.size
        self._rows = tuple(rows)
        self.q = pin.neutral(m) if q_reference is None else np.asarray(q_reference, float).copy()
        #: the reference assembly (closed by the first solve): where a failed walk restarts
        self.q_reference: np.ndarray | None = None
        #: (q, closure Jacobian at q) of the last closure (to round-off): a walk that starts
        #: where the last one ended (forward kinematics along a trajectory) takes its first
        #: predictor from it instead of evaluating the closure again
        self._last_closed: tuple[np.ndarray, np.ndarray] | None = None

    # ------------------------------------------------------------------ residual
    def residual(self, q: np.ndarray, jacobian: bool = True):
        """Stacked closure residual c(q) [m, rad] and its Jacobian (rows, nv)."""
        m, d = self.model, self.data
        if jacobian:
            pin.computeJointJacobians(m, d, q)
        else:
            pin.forwardKinematics(m, d, q)
        r = np.empty(self.n_rows)
        J = np.empty((self.n_rows, m.nv)) if jacobian else None
        for kind, i, j, cm, cd in self._rows:
            cm.calc(m, d, cd)
            if kind == "point":
                r[i:j] = cd.constraint_position_error
                if J is not None:
                    J[i:j] = cm.jacobian(m, d, cd)
            elif kind == "planar":
                r[i:j] = cd.constraint_position_error[:2]
                if J is not None:
                    J[i:j] = cm.jacobian(m, d, cd)[:2]
            else:
                e = cd.constraint_position_error
                r[i:j] = e
                if J is not None:
                    M = pin.exp6(e)  # aMb
                    J[i:j] = pin.Jlog6(M) @ M.inverse().action @ cm.jacobian(m, d, cd)
        return r, J

    def loop_residuals(self, q) -> dict:
        """{loop name: |residual|} at q."""
        r, _ = self.residual(q, jacobian=False)
        out, i = {}, 0
        for lp, _, _ in self.constraints:
            out[lp.name] = float(np.abs(r[i:i + lp.size]).max())
            i += lp.size
        return out

    # ------------------------------------------------------------------ solve
    def set_actuated(self, q: np.ndarray, q_act: np.ndarray) -> np.ndarray:
        q = q.copy()
        q[self.actuated_q] = q_act
        return q

    def solve(self, q_act: np.ndarray, q_guess: np.ndarray | None = None) -> np.ndarray:
        """The closed configuration for actuated values ``q_act`` [rad, m] (forward kinematics),
        on the assembly branch of the reference configuration.

        Predictor-corrector continuation along the straight actuated path: each step
        predicts the passive joints to first order (implicit function theorem) and closes the
        loops from there; a step whose closure lands farther than ``jump_tol`` from the
        prediction (a jump to another assembly branch, near a singularity) is halved. The
        walk starts from the warm start (the last solution, or ``q_guess``); when that walk
        fails it starts again from the reference configuration, whose branch is the nominal
        assembly by definition.

        Raises:
            LoopNotClosed: naming the loops left open (unreachable or singular on the path
                from the reference assembly).
        """
        q_act = np.asarray(q_act, float)
        starts = [self.q if q_guess is None else np.asarray(q_guess, float)]
        if self.q_reference is not None:
            starts.append(self.q_reference)
        err: LoopNotClosed | None = None
        for start in starts:
            try:
                q = self._walk(start.copy(), q_act)
            except LoopNotClosed as exc:
                err = exc
                continue
            self.q = self._wrap(q)
            if self._last_closed is not None and self._last_closed[0] is q:
                self._last_closed = (self.q, self._last_closed[1])  # the same pose, wrapped
            return self.q
        assert err is not None  # starts is never empty: every walk failed
        raise err

    def _walk(self, q: np.ndarray, q_act: np.ndarray) -> np.ndarray:
        m = self.model

        def where():
            return f"at actuated {np.round(q_act, 6).tolist()}"
        last = self._last_closed
        if last is not None and np.array_equal(last[0], q):
            J0 = last[1]  # closed there by the last walk: its Jacobian for the first step
        else:
            r0, J0 = self.residual(q)  # the start's closure, and its Jacobian for the first step
            if np.abs(r0).max() > self.tol:
                q, J0 = self.close(q, self.passive_v, where), None
        a0 = q[self.actuated_q].copy()
        delta = q_act - a0
        span = float(np.abs(delta).max())
        if span == 0.0:
            return q
        t, h = 0.0, min(1.0, self.max_step / span)
        while t < 1.0 - 1e-15:
            h = min(h, 1.0 - t)
            da = delta * h
            dv = np.zeros(m.nv)
            dv[self.actuated_v] = da
            if J0 is None:
                _, J0 = self.residual(q)
            # first-order prediction: the passive joints' move for this actuated step (one
            # right-hand side instead of the whole sensitivity matrix)
            dv[self.passive_v] = -_solve_passive(J0[:, self.passive_v],
                                                 J0[:, self.actuated_v] @ da)
            J0 = None
            q_pred = pin.integrate(m, q, dv)
            try:
                q_new = self.close(q_pred, self.passive_v, where)
                jump = np.abs(pin.difference(m, q_pred, q_new)[self.passive_v]).max()
            except LoopNotClosed:
                jump = np.inf
            if jump <= self.jump_tol:
                q, t = q_new, t + h
                h = min(2 * h, self.max_step / span)
                continue
            h /= 2
            if h * span < 1e-6:
                # no step forward on this branch: say why, with the residual at the target
                detail = (f"{where()}: the path meets a singularity at actuated "
                          f"{np.round(q[self.actuated_q], 6).tolist()} (closest "
                          f"{self.closeness_to_singularity(q):.2e})")
                try:
                    self.close(self.set_actuated(q, q_act), self.passive_v, where)
                except LoopNotClosed as exc:
                    raise LoopNotClosed(exc.loops, exc.residual, f"{detail}; unreachable") from None
                res = self.loop_residuals(q_pred)  # where the branch could not be followed
                raise LoopNotClosed(list(res), max(res.values()), f"{detail}; it closes there "
                                    "only on another assembly branch")
        return q

    def _wrap(self, q: np.ndarray) -> np.ndarray:
        """Revolute angles back into (-pi, pi]."""
        q = q.copy()
        q[self._revolute_q] = np.arctan2(np.sin(q[self._revolute_q]), np.cos(q[self._revolute_q]))
        return q

    def close(self, q: np.ndarray, free_v: np.ndarray,
              where: str | Callable[[], str] = "") -> np.ndarray:
        """Close the loops moving only the velocity indices ``free_v`` (damped Gauss-Newton).

        With ``free_v`` the passive joints this is forward kinematics; with the actuated
        joints and the passive ones a target does not fix, it is a numeric inverse
        kinematics on the loop model.
        """
        m = self.model
        free_v = np.asarray(free_v, dtype=int)
        r, J = self.residual(q)
        cost = float(r @ r)
        lam = 0.0
        for _ in range(self.max_iter):
            Jp = J[:, free_v]
            worst = np.abs(r).max()
            if worst < FINISH_RESIDUAL:
                # one simplified-Newton step with this Jacobian: from below FINISH_RESIDUAL
                # it lands at round-off (quadratic convergence), without a new Jacobian
                dv = np.zeros(m.nv)
                dv[free_v] = self._step(Jp, r, 0.0)
                qn = pin.integrate(m, q, dv)
                rn, _ = self.residual(qn, jacobian=False)
                if worst < self.tol or np.abs(rn).max() < self.tol:
                    out = qn if float(rn @ rn) <= cost else q
                    if np.array_equal(free_v, self.passive_v):
                        # J at q, within FINISH_RESIDUAL of out: the next walk's predictor
                        self._last_closed = (out, J)
                    return out
            dv = np.zeros(m.nv)
            dv[free_v] = self._step(Jp, r, lam)
            qn = pin.integrate(m, q, dv)
            rn, Jn = self.residual(qn)
            cn = float(rn @ rn)
            if cn < cost:
                q, r, J, cost = qn, rn, Jn, cn
                lam = 0.0 if lam < 1e-12 else lam / 10
            else:
                lam = max(1e-9, 10 * lam) if lam else 1e-6
                if lam > 1e8:
                    break
        res = self.loop_residuals(q)
        worst = max(res.values())
        if worst < max(self.tol * 1e3, 1e-10):
            return q
        raise LoopNotClosed([n for n, v in res.items() if v >= 1e-9] or list(res), worst,
                            where() if callable(where) else where)

    @staticmethod
    def _step(Jp, r, lam):
        """Gauss-Newton step (square: LU; otherwise least squares), damped when lam > 0."""
        if lam == 0.0:
            return _solve_passive(Jp, -r)
        return np.linalg.solve(Jp.T @ Jp + lam * np.eye(Jp.shape[1]), -Jp.T @ r)

    def joint_v(self, names) -> np.ndarray:
        """Velocity indices of the named joints (all their dofs)."""
        m = self.model
        out = []
        for n in names:
            j = m.getJointId(n)
            out += list(range(m.joints[j].idx_v, m.joints[j].idx_v + m.joints[j].nv))
        return np.array(out, dtype=int)

    # ------------------------------------------------------------------ derivatives
    def closeness_to_singularity(self, q: np.ndarray) -> float:
        """Smallest singular value of the passive constraint Jacobian (0 at a singularity)."""
        _, J = self.residual(q)
        return float(np.linalg.svd(J[:, self.passive_v], compute_uv=False).min())

    def passive_sensitivity(self, q: np.ndarray) -> np.ndarray:
        """d q_passive / d q_actuated (n_passive, n_actuated), implicit function theorem."""
        _, J = self.residual(q)
        return -_solve_passive(J[:, self.passive_v], J[:, self.actuated_v])

    def frame_jacobian(self, frame_id: int, q: np.ndarray) -> np.ndarray:
        """Local-twist Jacobian of a frame w.r.t. the actuated joints, loops closed (6, n_a)."""
        S = self.passive_sensitivity(q)
        m, d = self.model, self.data
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        Jf = pin.getFrameJacobian(m, d, frame_id, pin.LOCAL)
        return Jf[:, self.actuated_v] + Jf[:, self.passive_v] @ S

    def constraint_parameter_jacobian(self, q: np.ndarray,
                                      J: np.ndarray | None = None) -> np.ndarray:
        """d c / d theta for the elementary geometric errors ``theta`` (rows, n_geometry):
        joint placements from the frame kinematic regressors of the loop frames, loop frames
        directly (their local twist), reading offsets through the actuated columns of the
        closure Jacobian ``J`` (computed when not given)."""
        m, d = self.model, self.data
        if J is None:  # else the caller's residual(q) has the kinematics of q in self.data
            _, J = self.residual(q)
        nj, out, i = self.n_joint_columns, np.zeros((self.n_rows, self.n_geometry)), 0
        for k, ((lp, _, _), (fa, fb)) in enumerate(zip(self.constraints, self.loop_frames,
                                                       strict=True)):
            Ra = np.zeros((6, self.n_geometry))
            Rb = np.zeros((6, self.n_geometry))
            Ra[:, :nj] = pin.computeFrameKinematicRegressor(m, d, fa, pin.LOCAL)
            Rb[:, :nj] = pin.computeFrameKinematicRegressor(m, d, fb, pin.LOCAL)
            Ra[:, self.layout.loop_frame_columns(k, "a")] = np.eye(6)
            Rb[:, self.layout.loop_frame_columns(k, "b")] = np.eye(6)
            aMb = d.oMf[fa].inverse() * d.oMf[fb]
            if lp.kind == "rigid":
                out[i:i + 6] = pin.Jlog6(aMb) @ (Rb - aMb.inverse().action @ Ra)
            else:
                t = aMb.translation
                dt = aMb.rotation @ Rb[:3] - Ra[:3] + pin.skew(t) @ Ra[3:]
                out[i:i + lp.size] = dt[:lp.size]
            i += lp.size
        out[:, self.layout.offset_columns] = J[:, self.actuated_v]
        return out

    def passive_parameter_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """d q_passive / d theta (n_passive, n_geometry) at a closed q, the passive joints
        moving to keep the loops closed (``dq_p = -C_p^-1 C_theta``), and the closure
        Jacobian at q."""
        _, J = self.residual(q)
        Cth = self.constraint_parameter_jacobian(q, J)
        return -_solve_passive(J[:, self.passive_v], Cth), J

    def parameter_jacobians(self, frame_ids, q: np.ndarray) -> dict:
        """{frame id: (6, n_geometry)} local-twist Jacobians of frames w.r.t. the elementary
        geometric errors, the passive joints moving to keep the loops closed (implicit
        function theorem: ``dq_p = -C_p^+ C_theta``)."""
        dqp, J = self.passive_parameter_jacobian(q)  # leaves the joint Jacobians of q in data
        m, d = self.model, self.data
        out = {}
        for f in frame_ids:
            reg = pin.computeFrameKinematicRegressor(m, d, f, pin.LOCAL)
            Jf = pin.getFrameJacobian(m, d, f, pin.LOCAL)
            P = Jf[:, self.passive_v] @ dqp
            P[:, :self.n_joint_columns] += reg
            P[:, self.layout.offset_columns] += Jf[:, self.actuated_v]
            out[f] = P
        return out

    def frame_parameter_jacobian(self, frame_id: int, q: np.ndarray) -> np.ndarray:
        """Local-twist Jacobian of one frame w.r.t. the elementary geometric errors
        (6, n_geometry), loops kept closed: see ``parameter_jacobians``."""
        return self.parameter_jacobians([frame_id], q)[frame_id]

    # ------------------------------------------------------------------ checks
    def check_mobility(self, q: np.ndarray) -> None:
        """Raise if the loops over-constrain the tree at q (dependent closure equations)."""
        _, J = self.residual(q)
        Jp = J[:, self.passive_v]
        s = np.linalg.svd(Jp, compute_uv=False)
        rank = int(np.sum(s > 1e-9 * max(1.0, s.max())))
        if rank < self.n_rows:
            names = ", ".join(lp.name for lp in self.spec.loops)
            raise LoopDefinitionError(
                self.spec.source, f"loops ({names}) over-constrain the tree: {self.n_rows} "
                f"closure equations but only {rank} independent ones on {len(self.passive_v)} "
                "passive joint velocities; use a planar or point loop where the mechanism allows "
                "motion", line=self.spec.loops[0].line)
