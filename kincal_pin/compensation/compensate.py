"""Compensated commands: the readings at which the calibrated model puts the tool on each
target, and what to send to a controller that knows only its nominal model.

For each target (a tool-frame pose or position in the sensor or robot base frame):

1. the nominal model's solution (nominal geometry, the frames-only fit's base and tool
   frames), from the target's seed (its seed columns, the ``seed`` argument, or the
   robot's reference configuration; along a ``path`` the previous target's solution);
2. the calibrated model's solution from there (a millimetre away: 2-3 iterations);
3. revolute readings wrapped by whole turns into their limits; a target whose solution
   nearest the seed is beyond a limit, or that is not reached within ``IKOptions.reach``,
   is refused by its row (``TargetError``), and nothing is returned.

Both solves are ``ik.solve_ik`` (damped least squares on Pinocchio's frame Jacobians), or,
for a platform on PUS legs with pose targets, the legs' closed form (seed 004 eq. 5) on the
calibrated geometry: the rail strokes directly, their residual checked by closing the loops.
Each command comes with its residual on the calibrated model and its predicted accuracy
(``CalibratedTool.predicted_errors``: the calibration's covariance through the tool pose's
parameter sensitivity at the command).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ..errors import InvalidArgument, LoopNotClosed, MeasurementError
from .ik import IKOptions, solve_ik
from .model import CalibratedTool, ResultMismatch, ToolChain, description_hash
from .targets import Targets, csv_text, orientation_columns, orientation_values, read_targets

FRAMES = ("sensor", "base")
#: targets of a path solved at once from the last solution of the block before (``path``)
PATH_BLOCK = 16
OUTPUT_KINDS = ("joints", "corrected-targets", "nominal-joints")


class TargetError(MeasurementError):
    """A target that cannot be commanded (unreachable, beyond the limits): names its row."""


@dataclass
class Compensation:
    """Compensated commands, one per target.

    Attributes:
        tool: the calibration's tool (``CalibratedTool``).
        targets: the targets (in ``frame``).
        frame: "sensor" or "base".
        q: (N, n) compensated readings [rad, m], ``tool.robot.reading_names``' order.
        nominal_q: (N, n) the nominal model's solution (nominal commands; for a program, its
            waypoints).
        position_error, angle_error: (N,) residual of the calibrated model at q [m], [rad].
        iterations, nominal_iterations: (N,) iterations of each solve (0: closed form).
        predicted_position, predicted_angle: (N,) standard errors of the attained pose at q
            from the calibration's covariance [m], [rad] (NaN: not computed, or position
            marker).
        method: how the commands were solved, with tolerances and iteration limits.
    """

    tool: CalibratedTool
    targets: Targets
    frame: str
    q: np.ndarray
    nominal_q: np.ndarray
    position_error: np.ndarray
    angle_error: np.ndarray
    iterations: np.ndarray
    nominal_iterations: np.ndarray
    predicted_position: np.ndarray
    predicted_angle: np.ndarray
    method: str
    notes: list = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.q)

    def corrected_targets(self):
        """(p (N, 3) [m], R (N, 3, 3)) the nominal model's tool pose at the compensated
        readings, in ``frame``: the targets to send a controller that inverts its nominal
        model, so that its own inverse kinematics lands on the compensated readings."""
        side = self.tool.nominal
        H, _, _ = ToolChain.of(side).poses(self.q)
        if self.frame == "sensor":
            H = side.B.homogeneous @ H
        return H[:, :3, 3].copy(), H[:, :3, :3].copy()

    def csv(self, kind: str = "joints") -> str:
        """The commands as CSV text, one row per target, led by its ``pose`` id (the
        targets' ``pose`` column, else its row) and its ``row`` in the targets file:

        - ``joints``: one column per reading [rad, m], residuals, iterations, predicted
          standard errors (the compensated commands: ``kincal simulate --commands``,
          ``kincal verify``'s "after");
        - ``corrected-targets``: x_m, y_m, z_m and the orientation as the targets gave it,
          the predicted standard errors (for a controller that inverts its nominal model);
        - ``nominal-joints``: the nominal model's solution, one column per reading [rad, m]
          and its iterations (the uncompensated commands: ``kincal verify``'s "before")."""
        if kind not in OUTPUT_KINDS:
            raise InvalidArgument(f"output kind {kind!r}: one of {', '.join(OUTPUT_KINDS)}")
        names = self.tool.robot.reading_names
        pred = ["predicted_position_se_m", "predicted_angle_se_deg"]
        pa = np.rad2deg(self.predicted_angle)
        lead = [[self.targets.id_of(i), int(self.targets.row_of(i))] for i in range(len(self))]
        if kind == "joints":
            header = (["pose", "row"] + names + ["residual_position_m", "residual_angle_deg",
                                                 "iterations"] + pred)
            rows = [[*lead[i], *self.q[i], self.position_error[i],
                     np.rad2deg(self.angle_error[i]), int(self.iterations[i]),
                     self.predicted_position[i], pa[i]] for i in range(len(self))]
            return csv_text(header, rows)
        if kind == "nominal-joints":
            header = ["pose", "row"] + names + ["iterations"]
            rows = [[*lead[i], *self.nominal_q[i], int(self.nominal_iterations[i])]
                    for i in range(len(self))]
            return csv_text(header, rows)
        p, R = self.corrected_targets()
        kind_o = self.targets.orientation if self.targets.R is not None else None
        ov = orientation_values(R, kind_o)
        header = ["pose", "row", "x_m", "y_m", "z_m", *orientation_columns(kind_o)] + pred
        rows = [[*lead[i], *p[i], *ov[i], self.predicted_position[i], pa[i]]
                for i in range(len(self))]
        return csv_text(header, rows)

    def summary(self) -> str:
        """What was done, with the figures (residuals, iterations, predicted accuracy)."""
        it = self.iterations
        L = [f"{len(self)} target(s) of marker {self.tool.marker} ({self.tool.link}) in the "
             f"{self.frame} frame, compensated on the {self.tool.params!r} calibration of "
             f"{self.tool.robot.name}",
             f"  method: {self.method}",
             f"  residual on the calibrated model: position max {self.position_error.max():.3g} m"
             + (f", angle max {np.rad2deg(self.angle_error.max()):.3g} deg"
                if self.targets.R is not None else ""),
             f"  iterations from the nominal solution: mean {it.mean():.2f}, max {it.max()}; "
             f"nominal solve from the seeds: mean {self.nominal_iterations.mean():.2f}, max "
             f"{self.nominal_iterations.max()}",
             "  change from the nominal commands: max "
             + ", ".join(f"{n} {v:.4g}" for n, v in zip(
                 self.tool.robot.reading_names, np.abs(self.q - self.nominal_q).max(0),
                 strict=True))]
        if np.isfinite(self.predicted_position).any():
            L.append("  predicted accuracy (standard error from the calibration's covariance): "
                     f"position RMS {1e3 * np.sqrt(np.mean(self.predicted_position ** 2)):.4f} "
                     f"mm, max {1e3 * self.predicted_position.max():.4f} mm"
                     + (f"; angle RMS "
                        f"{np.rad2deg(np.sqrt(np.nanmean(self.predicted_angle ** 2))):.4f} deg"
                        if np.isfinite(self.predicted_angle).any() else ""))
        L += [f"  note: {n}" for n in self.notes]
        return "\n".join(L)


def _tool(result, marker, robot, package_dirs) -> CalibratedTool:
    tool = result if isinstance(result, CalibratedTool) else CalibratedTool.of(
        result, marker, package_dirs)
    if robot is not None:
        if robot.name != tool.robot.name:
            raise ResultMismatch(f"{tool.source}: a calibration of {tool.robot.name!r}, not of "
                                 f"{robot.name!r}")
        if description_hash(robot) != description_hash(tool.robot):
            raise ResultMismatch(f"{tool.source}: a calibration of another description of "
                                 f"{robot.name!r} (its URDF differs from the one given)")
    return tool


def _in_base(side, targets: Targets, frame: str):
    """Targets as tool poses in the robot base frame of ``side``: p (N, 3), R or None."""
    if frame == "base":
        return targets.p, targets.R
    Bi = side.B.inverse()
    p = targets.p @ Bi.rotation.T + Bi.translation
    R = None if targets.R is None else Bi.rotation @ targets.R
    return p, R


def _closed_form(side, p, R, targets: Targets):
    """Readings by the side's closed form (link pose = tool pose x M^-1), per row on a
    failure (the first row whose leg cannot reach its rail is named)."""
    Mi = side.M.inverse()
    Rl = R @ Mi.rotation
    pl = np.einsum("nij,j->ni", R, Mi.translation) + p
    try:
        return side.inverse(Rl, pl)
    except LoopNotClosed:
        for i in range(len(p)):
            try:
                side.inverse(Rl[i:i + 1], pl[i:i + 1])
            except LoopNotClosed as exc:
                raise _target_error(targets, i, f"unreachable: {exc}") from None
        raise


def _solve_side(side, p, R, seeds, options, path: bool):
    """(q, iterations, position error, angle error, reached, closed) on one side."""
    chain = ToolChain.of(side)
    if side.inverse is not None and R is not None:
        return None  # the caller uses the closed form
    if not path:
        s = solve_ik(chain, p, R, seeds, options)
        return s.q, s.iterations, s.position_error, s.angle_error, s.reached, s.closed
    # along a path: blocks of PATH_BLOCK targets solved at once from the last solution of
    # the block before; a block whose commands jump (a joint moves more than ``max_step``
    # between two targets, or a target not reached) is solved again target by target, each
    # from the previous solution
    n = len(p)
    out = [np.empty_like(seeds), np.zeros(n, int), np.zeros(n), np.zeros(n),
           np.zeros(n, bool), np.zeros(n, bool)]
    seed = seeds[0]
    for b0 in range(0, n, PATH_BLOCK):
        sl = slice(b0, min(n, b0 + PATH_BLOCK))
        k = sl.stop - sl.start
        s = solve_ik(chain, p[sl], None if R is None else R[sl], np.tile(seed, (k, 1)), options)
        steps = np.abs(np.diff(np.vstack([seed, s.q]), axis=0)).max(axis=1)
        if not s.reached.all() or steps.max() > options.max_step:
            for i in range(sl.start, sl.stop):
                one = solve_ik(chain, p[i:i + 1], None if R is None else R[i:i + 1],
                               seed[None], options)
                for arr, v in zip(out, (one.q, one.iterations, one.position_error,
                                        one.angle_error, one.reached, one.closed),
                                  strict=True):
                    arr[i] = v[0]
                seed = one.q[0]
            continue
        for arr, v in zip(out, (s.q, s.iterations, s.position_error, s.angle_error,
                                s.reached, s.closed), strict=True):
            arr[sl] = v
        seed = s.q[-1]
    return tuple(out)


def _wrap_into_limits(robot, q: np.ndarray) -> np.ndarray:
    """Revolute readings moved by whole turns into their limits where that is possible."""
    q = q.copy()
    names = robot.reading_names
    m = robot.model
    for c, name in enumerate(names):
        j = robot.joint_id(name)
        jm = m.joints[j]
        if jm.nq != 1 or robot.is_prismatic(j):
            continue
        a, b = m.lowerPositionLimit[jm.idx_q], m.upperPositionLimit[jm.idx_q]
        if not (np.isfinite(a) and np.isfinite(b)):
            continue
        v = q[:, c]
        up = v < a
        v[up] += 2 * np.pi * np.ceil((a - v[up]) / (2 * np.pi))
        down = v > b
        v[down] -= 2 * np.pi * np.ceil((v[down] - b) / (2 * np.pi))
    return q


def _target_error(targets: Targets, i: int, message: str) -> TargetError:
    """The refusal of target i, by its row (and its id when the targets have a ``pose``
    column)."""
    if targets.ids is not None:
        message += f" (target {targets.id_of(i)!r})"
    return TargetError(message, source=targets.source, row=targets.row_of(i))


def _refuse(targets, robot, q, reached, closed, perr, aerr, options, what):
    """TargetError for the first row not reached or beyond the limits."""
    for i in range(len(q)):
        if not closed[i]:
            raise _target_error(targets, i, f"unreachable on the {what} model: its loops do "
                                "not close near this target")
        if not reached[i]:
            few = len(robot.reading_names)
            hint = (f"; {few} readings do not reach every 6-D pose: give positions, or poses "
                    "on the robot's own manifold" if targets.R is not None and few < 6 else "")
            raise _target_error(
                targets, i, f"unreachable on the {what} model: the tool stays {perr[i]:.3g} m / "
                f"{np.rad2deg(aerr[i]):.3g} deg from the target after the inverse kinematics "
                f"({options.describe()}){hint}")
        beyond = robot.beyond_limits(robot.reading_names, q[i])
        if beyond:
            raise _target_error(targets, i, f"beyond the joint limits: the {what} solution "
                                f"nearest the seed needs {'; '.join(beyond)}")


def _seeds(tool, targets: Targets, seed):
    n_read = len(tool.robot.reading_names)
    if targets.seeds is not None:
        if targets.seeds.shape[1] != n_read:
            raise InvalidArgument(f"targets: seeds must have {n_read} columns")
        return targets.seeds
    if seed is None:
        seed = _reference_readings(tool.robot, tool.robot.kinematics.reference_configuration())
    seed = np.asarray(seed, float).reshape(-1)
    if seed.shape != (n_read,) or not np.all(np.isfinite(seed)):
        raise InvalidArgument(f"seed: {n_read} finite readings [rad, m], one per "
                              f"{', '.join(tool.robot.reading_names)}")
    return np.tile(seed, (len(targets), 1))


def _reference_readings(robot, q0) -> np.ndarray:
    """The readings of a reference configuration q0 (the joints' values)."""
    m = robot.model
    out = []
    for name in robot.reading_names:
        jm = m.joints[robot.joint_id(name)]
        out.append(q0[jm.idx_q] if jm.nq == 1 else np.arctan2(q0[jm.idx_q + 1], q0[jm.idx_q]))
    return np.array(out)


def compensate(result, targets, frame: str = "sensor", seed=None, path: bool = False,
               marker: int | None = None, options: IKOptions = IKOptions(), robot=None,
               predicted: bool = True, package_dirs=(), nominal_q=None) -> Compensation:
    """The readings that put the calibrated robot's tool on each target (module docstring).

    Args:
        result: a ``CalibrationResult``, a result file's path, its dict, or a
            ``CalibratedTool``.
        targets: ``Targets``, or a targets CSV's path (``targets.read_targets``).
        frame: "sensor" (the frame of the calibration's measurements; default) or "base"
            (the robot base frame).
        seed: (n,) readings [rad, m] to start every target from when the targets give no
            seeds (default: the robot's reference configuration).
        path: the targets are a path: solved in order from the previous solution (the
            first from its seed), in blocks of ``PATH_BLOCK`` from the block before's last
            solution, a block whose commands jump by more than ``options.max_step`` in a
            joint solved again target by target: a path's commands stay on one branch.
        marker: the tool's marker index (default: the first position marker).
        options: ``IKOptions`` (tolerances, iteration limits).
        robot: the robot you mean: a result of another robot or description is refused
            (``ResultMismatch``).
        predicted: compute each command's predicted accuracy (the covariance propagation).
        nominal_q: (N, n) the nominal model's solutions when known (a taught program's
            waypoints): the nominal solve is skipped.

    Raises:
        TargetError: naming the first row that is unreachable or beyond the joint limits.
    """
    from ..calibrate import _blas_limit
    with _blas_limit(1):  # batched 6x6 products: a threaded BLAS only adds overhead
        return _compensate(result, targets, frame, seed, path, marker, options, robot,
                           predicted, package_dirs, nominal_q)


def _compensate(result, targets, frame, seed, path, marker, options, robot, predicted,
                package_dirs, nominal_q) -> Compensation:
    if frame not in FRAMES:
        raise InvalidArgument(f"frame={frame!r}: one of {', '.join(FRAMES)}")
    tool = _tool(result, marker, robot, package_dirs)
    rb = tool.robot
    if not isinstance(targets, Targets):
        targets = read_targets(targets, rb.reading_names)
    if targets.R is not None and not tool.orientation:
        raise MeasurementError(f"marker {tool.marker} measured positions only: its orientation "
                               "was not calibrated; give position targets (x_m, y_m, z_m)",
                               source=targets.source)
    seeds = _seeds(tool, targets, seed)
    notes = []
    methods = []
    # --- the nominal model's solution
    if nominal_q is not None:
        qn = np.asarray(nominal_q, float)
        itn = np.zeros(len(qn), int)
    else:
        p, R = _in_base(tool.nominal, targets, frame)
        out = _solve_side(tool.nominal, p, R, seeds, options, path)
        if out is None:
            qn, itn = _closed_form(tool.nominal, p, R, targets), np.zeros(len(p), int)
        else:
            qn, itn, _, _, ok_n, _ = out
            if not ok_n.all():
                notes.append(f"{int((~ok_n).sum())} target(s) not reached by the nominal model "
                             "(the calibrated solve started from its last iterate)")
    # --- the calibrated model's, from there
    side = tool.calibrated
    p, R = _in_base(side, targets, frame)
    out = _solve_side(side, p, R, qn, options, False)
    if out is None:
        q = _closed_form(side, p, R, targets)
        H, _, closed = ToolChain.of(side).poses(q)
        perr = np.linalg.norm(H[:, :3, 3] - p, axis=1)
        aerr = np.array([np.linalg.norm(pin.log3(Rt.T @ Hi[:3, :3]))
                         for Rt, Hi in zip(R, H, strict=True)])
        its = np.zeros(len(q), int)
        reached = closed & (perr <= options.reach[0]) & (aerr <= options.reach[1])
        methods.append("closed form of the PUS legs (seed 004 eq. 5) on the calibrated "
                       "geometry; residual from the loops closed at the strokes")
    else:
        q, its, perr, aerr, reached, closed = out
        retry = np.flatnonzero(~reached)
        if retry.size and nominal_q is None:
            # near a singularity the nominal solution may lie far along the singular
            # direction (a wrist's two joints trading): those start again from their seeds
            again = _solve_side(side, p[retry], None if R is None else R[retry],
                                seeds[retry], options, False)
            better = again[4] | (again[2] < perr[retry])
            for arr, v in zip((q, its, perr, aerr, reached, closed), again, strict=True):
                arr[retry[better]] = v[better]
            notes.append(f"{int(better.sum())} target(s) solved from their seeds instead of "
                         "the nominal solution (not reached from there)")
        methods.append(options.describe())
    q = _wrap_into_limits(rb, q)
    qn = _wrap_into_limits(rb, qn)
    _refuse(targets, rb, q, reached, closed, perr, aerr, options, "calibrated")
    if predicted:
        pp, pa = tool.predicted_errors(q, frame)
    else:
        pp = pa = np.full(len(q), np.nan)
    if targets.R is None:
        aerr = np.zeros(len(q))
    return Compensation(tool, targets, frame, q, qn, perr, aerr, its, itn, pp, pa,
                        "; ".join(methods), notes)


def solve_targets(robot, link: str, targets: Targets, M: pin.SE3 | None = None, seed=None,
                  options: IKOptions = IKOptions()) -> np.ndarray:
    """(N, n) readings [rad, m] at which the robot's nominal model puts the frame link x M
    (M default identity) on each target (robot base frame), from the targets' seeds, ``seed``
    or the reference configuration; refused by row as ``compensate`` refuses (planning for
    targets: ``kincal plan --targets``)."""
    fid = robot.frame_id(link)
    chain = ToolChain(robot.kinematics.chain(robot.model, np.zeros(robot.model.nv), fid),
                      pin.SE3.Identity() if M is None else M)
    n = len(robot.reading_names)
    if targets.seeds is not None:
        seeds = targets.seeds
    else:
        s = (_reference_readings(robot, robot.kinematics.reference_configuration())
             if seed is None else np.asarray(seed, float).reshape(-1))
        if s.shape != (n,):
            raise InvalidArgument(f"seed: {n} readings, one per {', '.join(robot.reading_names)}")
        seeds = np.tile(s, (len(targets), 1))
    sol = solve_ik(chain, targets.p, targets.R, seeds, options)
    q = _wrap_into_limits(robot, sol.q)
    _refuse(targets, robot, q, sol.reached, sol.closed, sol.position_error, sol.angle_error,
            options, "nominal")
    return q


def map_program(result, waypoints: np.ndarray, rows=None, frame: str = "sensor",
                marker: int | None = None, options: IKOptions = IKOptions(), robot=None,
                source: str = "program", predicted: bool = True,
                package_dirs=()) -> Compensation:
    """A program taught on the nominal model, mapped to the readings that put the tool
    where the nominal model believed it was: each waypoint's nominal tool pose (in
    ``frame``; the position only for a position marker) compensated, seeded by the waypoint.

    Args:
        waypoints: (N, n) readings [rad, m] of the program, ``reading_names``' order.
        rows: their rows in the program file (messages).
    """
    if frame not in FRAMES:
        raise InvalidArgument(f"frame={frame!r}: one of {', '.join(FRAMES)}")
    tool = _tool(result, marker, robot, package_dirs)
    W = np.atleast_2d(np.asarray(waypoints, float))
    if W.shape[1] != len(tool.robot.reading_names):
        raise InvalidArgument(f"waypoints: {len(tool.robot.reading_names)} columns, one per "
                              f"{', '.join(tool.robot.reading_names)}")
    side = tool.nominal
    H, _, closed = ToolChain.of(side).poses(W)
    rows = np.arange(1, len(W) + 1) if rows is None else np.asarray(rows)
    if not closed.all():
        i = int(np.flatnonzero(~closed)[0])
        raise TargetError("the nominal model's loops do not close at this waypoint",
                          source=source, row=int(rows[i]))
    if frame == "sensor":
        H = side.B.homogeneous @ H
    targets = Targets(H[:, :3, 3], H[:, :3, :3] if tool.orientation else None, W, rows,
                      source, "rpy_deg" if tool.orientation else None)
    return compensate(tool, targets, frame=frame, options=options, predicted=predicted,
                      nominal_q=W)
