"""Plausibility diagnostics: what the data say about the calibration, beyond "converged".

A least-squares solver converges on pure noise, on data of another robot, on data with gross
outliers; the numbers it returns are then garbage. These checks run after every calibration
and are printed in the report, the CLI output, the HTML report and the result file:

- ``implausible_correction``: an identified geometric correction beyond the plausible range
  (default 20 mm / 2 deg: far more than machining and assembly tolerances; settable); the
  chain's geometry (joint placements, DH/MDH, offsets) by its effect, a joint axis turned or
  moved that far (``axis_effects``), loop frames and declared parameters by their values;
- ``compensating_corrections``: chain corrections beyond the range in value whose effect on
  every joint axis is within it (DH/MDH pairs near parallel axes): informative, the fit is
  converged;
- ``residuals_above_noise``: with the noise given by the user, calibrated residuals whose RMS
  is more than twice that noise;
- ``outlier_poses``: poses whose error exceeds 5 robust standard deviations (1.4826 MAD),
  named by their CSV rows;
- ``heavy_tails``: a residual distribution far from Gaussian (RMS / robust sigma > 1.5, or
  more than 1 % of the residuals beyond 4 robust sigmas; a Gaussian has 0.006 %), with the
  advice to use a robust loss;
- ``worse_than_frames``: on validation data, the calibrated model predicts worse than the
  nominal geometry with fitted frames alone;
- ``not_converged``: the solver did not report convergence, or the fit is not converged
  whatever the solver says (``verdict``: corrections beyond the plausible range, or a
  training cost above the frames-only fit's);
- ``identical_poses``: the joint readings do not vary (every pose the same configuration
  within ``SAME_READING``), or so few distinct configurations repeat that they leave fewer
  than ``MIN_DOF`` equations beyond the identified parameters (then the residuals' shape
  says nothing about outliers: ``heavy_tails`` and ``outlier_poses`` are not given);
- ``validation_is_training``: validation poses that are training poses too (same joint
  readings and measured values): the held-out figures are not held out;
- ``validation_extrapolates``: validation poses where the calibrated model's own uncertainty
  (from the parameters' covariance, ``metrics.pose_uncertainty``) exceeds the measurement
  noise (``EXTRAPOLATED``) and any training pose's left out of the fit, named by their CSV
  rows: the training poses do not determine the model there, and the held-out error is
  mostly the model's, not the noise;
- ``measurements_unexplained``: the calibrated model leaves position residuals above
  ``UNEXPLAINED`` (10 %) of the measured positions' own spread about their centroid or
  above ``UNEXPLAINED_REACH`` (3 %) of the marker's reach (its largest distance from the
  robot's base origin), or orientation residuals above 10 % of the measured orientations'
  spread and above 1 deg: the model explains little of what was measured (pure noise, a
  marker on the wrong link, joint columns swapped). Scale-free. Measured: simulated good
  data (UR10, Panda, CMM3DOF) 1e-4 of the spread and of the reach; the real data sets with
  the nominal geometry (frames only) at most 0.036 of the spread and 0.0087 of the reach
  (UR10 camera), 0.006 of the orientation spread; UR10 data with the marker given on
  wrist_1_link instead of tool0 0.11-0.13 of the spread, 0.07-0.09 of the reach, 0.92-0.97
  of the orientation spread; pure noise 0.8-1.4 of the spread;
- ``unreliable_noise_estimate``: sigmas estimated from residuals with fewer than ``MIN_DOF``
  (30) degrees of freedom behind one of them (measurement residuals minus identified
  parameters, shared by the position and orientation sigmas in proportion to their rows):
  the relative standard error is about 1 / sqrt(2 dof), and with few spare equations the
  fit's weighing of position against orientation collapses (simulated UR10 and Panda pose
  data at 14-26 degrees of freedom: position sigma 0.00-0.01 of the true one; from 38
  on within 0.57-1.6).

The model-choice tie (two candidates within 1 % of the best held-out score) is stated by the
selection itself (:class:`kincal_pin.selection.Selection`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import pinocchio as pin

#: default plausible range of geometric corrections: length [m], angle [rad]
PLAUSIBLE = (20e-3, np.deg2rad(2.0))
#: joint readings closer than this [rad or m] in every joint are the same configuration
SAME_READING = 1e-4
#: fewest residual degrees of freedom for a trustworthy noise estimate (relative standard
#: error 1 / sqrt(2 * 30) = 13 %)
MIN_DOF = 30
#: calibrated residual RMS / measured spread RMS beyond which the model explains little
UNEXPLAINED = 0.1
#: calibrated position residual RMS / the marker's reach (its largest distance from the
#: robot's base origin over the poses) beyond which the model explains little
UNEXPLAINED_REACH = 0.03
#: orientation residuals below this RMS [rad] are never called unexplained
UNEXPLAINED_MIN_ANGLE = np.deg2rad(1.0)
#: a held-out pose where the calibrated model's own uncertainty exceeds this many noise
#: sigmas, and any training pose's left out of the fit, lies where the training poses do not
#: determine it (``metrics.pose_uncertainty``; at a training pose in the fit it is at most
#: 1, the hat matrix's diagonal; left out, it is what a new pose like it gets). With few
#: poses for the parameters new poses drawn like the training ones pass 1 (UR10 full, 12 /
#: 16 poses: up to 1.35 / 1.03), and so do training poses left out (1.80 / 1.17): those are
#: not flagged. Not tuned: on the robot zoo (full, mdh, shrunk, both set-ups) every held-out
#: pose is at most 0.58 but for hybrid5dof's full model's, 1.30 and 2.0 (training poses left
#: out: 1.14, 1.20; held-out 1.14x and 1.21x the floor)
EXTRAPOLATED = 1.0


@dataclass
class Diagnostic:
    """One finding. ``code`` is stable (for scripts), ``message`` is for people."""

    code: str
    message: str

    def to_dict(self) -> dict:
        return asdict(self)


def _robust_sigma(v: np.ndarray) -> float:
    return float(1.4826 * np.median(np.abs(v - np.median(v))))


def check(result, plausible: tuple[float, float] = PLAUSIBLE, loss: str = "linear",
          user_sigmas: bool = False, big: list | None = None) -> list[Diagnostic]:
    """The diagnostics of a CalibrationResult (see the module docstring); ``big``: the
    fit's ``implausible`` corrections when already found (else looked for here)."""
    out: list[Diagnostic] = []
    fit = result.fit
    # --- corrections beyond the plausible range
    if big is None:
        big = implausible(fit, plausible)
    if big:
        out.append(Diagnostic(
            "implausible_correction",
            f"{len(big)} correction(s) beyond the plausible range ({plausible[0] * 1e3:g} mm / "
            f"{np.rad2deg(plausible[1]):g} deg): {_shown(big)}. Real geometric errors are rarely "
            "this large: check the robot model (is it this robot?), the marker links, the units "
            "and the data, before using this result"))
    else:
        values = large_values(fit, plausible)
        if values:
            effects = axis_effects(fit)
            angle = max((a for _, a, _ in effects), default=0.0)
            dist = max((d for _, _, d in effects), default=0.0)
            out.append(Diagnostic(
                "compensating_corrections",
                f"{len(values)} correction(s) large in value but not in effect: {_shown(values)}; "
                f"every joint axis lies within {dist * 1e3:.1f} mm / {np.rad2deg(angle):.2f} deg "
                "of the nominal one. A compensating set of a parameterization near its "
                "singularity (DH/MDH near parallel axes): the values are not physical "
                "dimensions, the corrected geometry is (use the corrected URDF)"))
    # --- residual level and shape
    r = fit.solution.residuals  # at the solution, with the fit's weights
    if r is None:
        r, _ = fit.problem.residuals(fit.x, jacobian=False)
    r = r[:fit.problem.n_measurement_residuals]  # not the prior's rows
    dof = max(fit.dof, 1)
    if user_sigmas:
        ratio = float(np.sqrt(np.sum(r ** 2) / dof))
        if ratio > 2.0:
            out.append(Diagnostic(
                "residuals_above_noise",
                f"the calibrated residuals are {ratio:.1f} times the noise you gave "
                f"(sigma {result.sigmas.position * 1e3:.4g} mm / "
                f"{np.rad2deg(result.sigmas.orientation):.4g} deg): the model does not explain "
                "the data to the instrument's accuracy (unmodelled errors, wrong model, outliers)"))
    rs = _robust_sigma(r)
    if rs > 0 and len(r) >= 20:
        tail = float(np.mean(np.abs(r) > 4 * rs))
        spread = float(np.sqrt(np.mean(r ** 2)) / rs)
        if tail > 0.01 or spread > 1.5:
            advice = ("a robust loss is in use; check the rows named below" if loss != "linear"
                      else "rerun with a robust loss (--loss huber, or loss='huber'), which "
                      "down-weights them")
            out.append(Diagnostic(
                "heavy_tails",
                f"the residuals are heavy-tailed: RMS / robust sigma = {spread:.2f} (Gaussian: 1), "
                f"{100 * tail:.2f} % beyond 4 robust sigmas (Gaussian: 0.006 %); outliers pull "
                f"the least-squares fit: {advice}"))
    # --- outlier poses, by CSV row
    meas = fit.problem.meas
    errs = fit.problem.errors(fit.x)
    pos = [np.linalg.norm(dp, axis=1) for dp, _ in errs.values() if dp is not None]
    pose_err = np.max(pos, axis=0) if pos else np.zeros(0)
    med = float(np.median(pose_err)) if pos else 0.0
    mad = _robust_sigma(pose_err) if pos else 0.0
    scale = max(mad, 1e-12)
    bad = np.flatnonzero(pose_err > med + 5 * scale) if len(pose_err) >= 10 else np.zeros(0, int)
    if len(bad):
        rows = ", ".join(str(int(meas.rows[i])) for i in bad[:10])
        out.append(Diagnostic(
            "outlier_poses",
            f"{len(bad)} pose(s) with a position error above {1e3 * (med + 5 * scale):.3f} mm "
            f"(median {1e3 * med:.3f} mm + 5 robust sigmas): {meas.source} row(s) {rows}"
            + (" …" if len(bad) > 10 else "")))
    # --- held-out comparison with the frames-only model
    cal, fr = result.metrics["calibrated"].validation, result.metrics["frames"].validation
    if cal is not None and fr is not None and result.params != "frames":
        worse = []
        if cal["position_m"] and fr["position_m"]:
            cp, fp = cal["position_m"]["norm"]["rms"], fr["position_m"]["norm"]["rms"]
            worse = [f"position {1e3 * cp:.4f} vs {1e3 * fp:.4f} mm"] if cp > fp else []
        if cal["orientation_rad"] and fr["orientation_rad"]:
            co, fo = cal["orientation_rad"]["norm"]["rms"], fr["orientation_rad"]["norm"]["rms"]
            if co > fo:
                worse.append(f"orientation {np.rad2deg(co):.4f} vs {np.rad2deg(fo):.4f} deg")
        if worse:
            out.append(Diagnostic(
                "worse_than_frames",
                f"on the validation data the calibrated {result.params} model predicts worse "
                f"than the nominal geometry with fitted frames ({'; '.join(worse)} RMS): the "
                "geometric corrections do not generalize (overfitting, outliers or a wrong "
                "model); prefer params='frames' or fewer parameters"))
    if not fit.solution.converged:
        said = fit.solution.message
        out.append(Diagnostic("not_converged",
                              f"the final fit is {said}" if said.startswith(NOT_CONVERGED) else
                              f"the solver did not report convergence: {said}"))
    data = _identical_poses(fit) + _validation_is_training(meas, result.validation)
    out += _extrapolated(result)
    same = any(d.code == "identical_poses" for d in data)
    if same:  # repeats of few configurations: no robust loss helps, nothing to explain
        out = [d for d in out if d.code not in ("heavy_tails", "outlier_poses")]
    else:
        data += _unexplained(fit, errs)
    if not user_sigmas:
        data += _unreliable_noise(result)
    data += _no_length_scale(fit)
    return data + out  # the data's own problems first


#: parameter groups that describe the chain's geometry (joint placements, DH/MDH, joint
#: offsets): judged by their effect on the joint axes, not by their values
CHAIN_GROUPS = frozenset({"placement", "dh", "mdh", "offset"})
#: the lever [m] that turns an axis's direction into points for the rigid alignment of
#: ``axis_effects`` (the axis's point and a point this far along it)
AXIS_LEVER = 0.5


def _nominal_axes(robot, joints, q_ref) -> tuple:
    """The nominal model's axes of ``joints`` at the reference configuration: points P0
    (n, 3) and unit directions D0 (n, 3) in the robot's base frame, the axes in the joints'
    own frames A (n, 3) (read from the joint Jacobians: a constant of the model's structure,
    as a parameter moves a joint's placement, never its motion subspace), whether each is
    prismatic (n,) and the joints' names. A constant of the robot (``Robot.cached``): every
    check compares with it."""
    def make():
        model = robot.model
        data = model.createData()
        pin.computeJointJacobians(model, data, pin.integrate(model, q_ref, np.zeros(model.nv)))
        A, prismatic = np.empty((len(joints), 3)), np.empty(len(joints), bool)
        for i, j in enumerate(joints):
            s = pin.getJointJacobian(model, data, j, pin.LOCAL)[:, model.joints[j].idx_v]
            prismatic[i] = np.linalg.norm(s[3:]) < 0.5
            a = s[:3] if prismatic[i] else s[3:]
            A[i] = a / np.linalg.norm(a)
        P0, D0 = _placed(data, joints, A)
        return P0, D0, A, prismatic, [model.names[j] for j in joints]
    return robot.cached(("nominal_axes", tuple(joints), q_ref.tobytes()), make)


def _placed(data, joints, A) -> tuple[np.ndarray, np.ndarray]:
    """Points (n, 3) and directions (n, 3) in the base frame of the joints' axes ``A`` (in
    their own frames) after a forward kinematics on ``data`` (one homogeneous matrix read per
    joint: each read of a Pinocchio placement's part costs ~1 us)."""
    oMi = data.oMi
    H = np.array([oMi[j].homogeneous for j in joints])
    return H[:, :3, 3], np.einsum("nij,nj->ni", H[:, :3, :3], A)


def _axis_lines(prob, x, joints, q_ref, A) -> tuple[np.ndarray, np.ndarray]:
    """Points (n, 3) and unit directions (n, 3) of ``joints``' axes ``A`` (in the joints'
    own frames, ``_nominal_axes``) in the robot's base frame, on the problem's model at
    parameters ``x`` at the reference configuration (with the model's joint offsets): the
    forward kinematics alone, on the problem's work model and data
    (``Problem._perturbed_work_model``): no copies."""
    geo, _, _ = prob.split(np.asarray(x, float))
    model, dv = prob._perturbed_work_model(geo)
    data = prob._work_data(model)
    pin.forwardKinematics(model, data, pin.integrate(model, q_ref, dv))
    return _placed(data, joints, A)


def _rigid(P: np.ndarray, Q: np.ndarray):
    """(R, t) minimizing sum |R P_i + t - Q_i|^2 (Kabsch)."""
    cp, cq = P.mean(0), Q.mean(0)
    U, _, Vt = np.linalg.svd((P - cp).T @ (Q - cq))
    R = Vt.T @ np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))]) @ U.T
    return R, cq - R @ cp


#: the rolled component orders of a cross product, (1, 2, 0) and (2, 0, 1)
_ROLL1, _ROLL2 = np.array([1, 2, 0]), np.array([2, 0, 1])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross products of (n, 3) arrays (without np.cross's per-call overhead):
    a_(i+1) b_(i+2) - a_(i+2) b_(i+1) per component i, on rolled copies (``take``)."""
    return a.take(_ROLL1, 1) * b.take(_ROLL2, 1) - a.take(_ROLL2, 1) * b.take(_ROLL1, 1)


def _align(nominal, calibrated, iterations: int = 20):
    """(R, t) moving the calibrated axis lines (points, directions) onto the nominal ones
    (points, directions, prismatic): least squares of each
    nominal joint origin's distance from its calibrated line and of ``AXIS_LEVER`` times the
    directions' cross product (zero for an exact rigid move), by Gauss-Newton (forward
    differences in the 6 alignment coordinates) from Kabsch's alignment of the joint origins
    and a point ``AXIS_LEVER`` along each axis."""
    (p0, d0, pr), (p1, d1) = nominal, calibrated
    R0, t0 = _rigid(np.vstack([p1, p1 + AXIS_LEVER * d1]), np.vstack([p0, p0 + AXIS_LEVER * d0]))
    revolute = ~pr

    def misfit(z):
        R = pin.exp3(z[:3]) @ R0
        d = d1 @ R.T
        line = _cross(p0 - (p1 @ R.T + t0 + z[3:]), d)[revolute]
        return np.concatenate([line.ravel(), AXIS_LEVER * _cross(d0, d).ravel()])

    z, h = np.zeros(6), 1e-7
    r = misfit(z)
    for _ in range(iterations):
        J = np.column_stack([(misfit(z + h * e) - r) / h for e in np.eye(6)])
        step = np.linalg.lstsq(J, -r, rcond=None)[0]
        z_new = z + step
        r_new = misfit(z_new)
        gain = r @ r - r_new @ r_new
        if gain <= 0:
            break
        z, r = z_new, r_new
        if gain <= 1e-12 * (r @ r) + 1e-30:  # converged (quadratically, from Kabsch's start)
            break
    return pin.exp3(z[:3]) @ R0, t0 + z[3:]


def axis_effects(fit, align: bool = True) -> list[tuple[str, float, float]]:
    """(joint name, angle [rad], distance [m]) by which each joint axis of the calibrated
    model lies off the nominal one, at the reference configuration: the angle between the
    axes' directions and the distance of the nominal joint origin from the calibrated axis
    line (0 for a prismatic joint, whose line has no place). This is what a correction
    does, whatever parameterization wrote it: near parallel axes DH/MDH (Hayati) pairs such
    as ``dh_theta -2.6 deg`` with ``dh_beta -2.5 deg`` compensate each other and leave every
    axis within 0.4 deg / 4 mm of the nominal one, as the full model's corrections of the
    same data do. With the base estimated, the calibrated axes are first moved by the rigid
    transform that best aligns them with the nominal ones (the robot's placement in the
    world is the base frame's part, not the geometry's; ``_align``); ``align=False``: as
    they are, in the robot's base frame."""
    prob = fit.problem
    kin = prob.robot.kinematics
    frames = tuple(sorted(set(prob.frame_ids.values())))
    joints = prob.robot.cached(("shape_joints", frames), lambda: kin.shape_joints(list(frames)))
    if not joints:
        return []
    q_ref = kin.reference_configuration()
    p0, d0, local, prismatic, names = _nominal_axes(prob.robot, joints, q_ref)
    p1, d1 = _axis_lines(prob, fit.x, joints, q_ref, local)
    if align and not getattr(prob.base, "known", False) and len(joints) > 1:
        R, t = _align((p0, d0, prismatic), (p1, d1))
        p1, d1 = p1 @ R.T + t, d1 @ R.T
    # every joint at once: (n, 3) points and directions
    angle = np.arctan2(np.sqrt(np.sum(_cross(d0, d1) ** 2, axis=1)),
                       np.abs(np.sum(d0 * d1, axis=1)))
    dist = np.sqrt(np.sum(_cross(p0 - p1, d1) ** 2, axis=1))
    return [(name, a, 0.0 if pr else d)
            for name, a, d, pr in zip(names, angle.tolist(), dist.tolist(), prismatic.tolist(),
                                      strict=True)]


def implausible(fit, plausible: tuple[float, float] = PLAUSIBLE) -> list[tuple[str, float, str]]:
    """(name, value, unit) of the identified corrections of ``fit`` beyond the plausible range
    (length [m], angle [rad]), the farthest (relative to its limit) first. The chain's
    geometry (``CHAIN_GROUPS``) is judged by its effect (``axis_effects``: a joint axis
    turned or moved beyond the range, named ``"<joint> axis"``); the other geometric
    corrections (loop frames, declared physical parameters) by their values; compliances have
    no geometric limit."""
    big = []
    chain = False
    moved = fit.moved  # (a minimum-norm share is judged too)
    for i, p in enumerate(fit.problem.parameters):
        if not moved[i] or p.group == "frames" or p.unit not in ("m", "rad"):
            continue
        if p.group in CHAIN_GROUPS:
            chain = True
            continue
        value = float(fit.x[i])
        if abs(value) > (plausible[0] if p.unit == "m" else plausible[1]):
            big.append((p.name, value, p.unit))
    if chain:
        def beyond(effects):
            out = []
            for name, angle, dist in effects:
                if angle > plausible[1]:
                    out.append((f"{name} axis", angle, "rad"))
                if dist > plausible[0]:
                    out.append((f"{name} axis", dist, "m"))
            return out
        # within the range as they are, the axes need no alignment (the common case: the
        # alignment costs ~3x the comparison); beyond it, the base frame's share is removed
        far = beyond(axis_effects(fit, align=False))
        big += beyond(axis_effects(fit)) if far else []
    return sorted(big, key=lambda b: -abs(b[1]) / (plausible[0] if b[2] == "m" else plausible[1]))


def large_values(fit, plausible: tuple[float, float] = PLAUSIBLE) -> list[tuple[str, float, str]]:
    """(name, value, unit) of the chain's identified corrections (``CHAIN_GROUPS``) whose
    values lie beyond the plausible range, the largest first: beside a plausible effect
    (``axis_effects``), a compensating set of a parameterization near its singularity."""
    moved = fit.moved
    big = [(p.name, float(fit.x[i]), p.unit) for i, p in enumerate(fit.problem.parameters)
           if moved[i] and p.group in CHAIN_GROUPS and p.unit in ("m", "rad")
           and abs(fit.x[i]) > (plausible[0] if p.unit == "m" else plausible[1])]
    return sorted(big, key=lambda b: -abs(b[1]) / (plausible[0] if b[2] == "m" else plausible[1]))


def _shown(big: list, most: int = 4) -> str:
    def one(n, v, u):
        if n.endswith(" axis"):
            return (f"{n} moved {v * 1e3:.1f} mm" if u == "m" else
                    f"{n} turned {np.rad2deg(v):.2f} deg")
        return f"{n} {v * 1e3:+.1f} mm" if u == "m" else f"{n} {np.rad2deg(v):+.2f} deg"
    return ", ".join(one(*b) for b in big[:most])


#: the start of a fit's solver message when the verdict overrules the solver (``verdict``)
NOT_CONVERGED = "not converged:"
#: the robust losses' threshold in the fits of ``calibrate`` [weighted residual units]
#: (``solvers.lm.solve``'s ``f_scale``)
F_SCALE = 3.0


def objective(r: np.ndarray, loss: str = "linear", f_scale: float = F_SCALE) -> float:
    """What the solver minimizes for weighted residuals ``r``: half their sum of squares, or
    with a robust loss scipy's ``0.5 sum f^2 rho((r / f)^2)``."""
    z = np.square(np.asarray(r, float))
    if loss == "linear":
        return 0.5 * float(z.sum())
    z = z / f_scale ** 2
    if loss == "huber":
        rho = np.where(z <= 1, z, 2 * np.sqrt(z) - 1)
    elif loss == "soft_l1":
        rho = 2 * (np.sqrt(1 + z) - 1)
    else:
        from .errors import InvalidArgument
        raise InvalidArgument(f"unknown loss {loss!r}")
    return 0.5 * f_scale ** 2 * float(rho.sum())


def verdict(fit, frames_objective: float | None, plausible: tuple[float, float] = PLAUSIBLE,
            loss: str = "linear", big: list | None = None) -> str | None:
    """Why ``fit`` is not converged whatever its solver says, or None: identified
    corrections beyond the plausible range, or a training objective (``objective`` of its
    residuals at the solution) above ``frames_objective``, the same objective at the
    frames-only fit (a model that contains the frames-only one ends at most there)."""
    reasons = []
    if big is None:
        big = implausible(fit, plausible)
    if big:
        reasons.append(f"{len(big)} correction(s) beyond the plausible range "
                       f"({plausible[0] * 1e3:g} mm / {np.rad2deg(plausible[1]):g} deg): "
                       f"{_shown(big, 2)}")
    if frames_objective is not None:
        r = fit.solution.residuals
        if r is None:
            r, _ = fit.problem.residuals(fit.x, jacobian=False)
        cost = objective(r, loss)
        if cost > frames_objective * (1 + 1e-9) + 1e-12:
            reasons.append(f"its training cost ({cost:.6g}) ends above the frames-only fit's "
                           f"({frames_objective:.6g})")
    return "; ".join(reasons) or None


def _no_length_scale(fit) -> list[Diagnostic]:
    """Plane and fixed-point rows alone measure no length: the arm scaled about the targets
    (with the planes' offsets) changes no row. With every tool point estimated and length
    parameters in the model, the least-squares optimum shrinks the arm (the noise shrinks
    with it)."""
    prob = fit.problem
    kinds = {b.kind for b in prob.layout}
    if not kinds or not kinds <= {"plane", "point"}:
        return []
    lengths = [p.name for p, free in zip(prob.parameters[:prob.n_geometric],
                                         fit.identifiability.free,
                                         strict=False) if free and p.unit == "m"]
    tools = [prob.markers[m.index] for m in prob.meas.markers]
    if not lengths or all(b.known for b in tools):
        return []
    return [Diagnostic(
        "no_length_scale",
        f"{' and '.join(sorted(kinds))} rows measure no length: scaling the arm about the "
        f"target(s) changes none of them, so with the tool point estimated the fit may shrink "
        f"the arm ({len(lengths)} length parameters estimated, e.g. {lengths[0]}); give the "
        "tool point (known_markers, a probe's calibrated stylus) or add distance rows "
        "(a ball bar) or a sensor marker")]


def distinct_configurations(q: np.ndarray, tol: float = SAME_READING) -> int:
    """How many different joint configurations the rows of ``q`` hold (readings within
    ``tol`` in every joint are the same; one when no joint moves by more than ``tol``)."""
    q = np.asarray(q, float)
    if len(q) == 0:
        return 0
    if np.ptp(q, axis=0).max(initial=0.0) <= tol:
        return 1
    # np.unique(..., axis=0)'s count, by one lexicographic sort of the rows (4x faster)
    k = np.round(q / tol)
    k = k[np.lexsort(k.T[::-1])]
    return 1 + int(np.count_nonzero(np.any(k[1:] != k[:-1], axis=1)))


def _identical_poses(fit) -> list[Diagnostic]:
    meas = fit.problem.meas
    n, eq = len(meas), meas.equations_per_pose
    k = meas.cached("distinct_configurations", lambda: distinct_configurations(meas.q))
    rank = fit.identifiability.rank
    if k == 1 and n > 1:
        return [Diagnostic(
            "identical_poses",
            f"all {n} poses have the same joint readings (no joint moves by more than "
            f"{SAME_READING:g} rad or m): one configuration determines no geometric error and "
            "the residuals measure only the sensor's repeatability; measure the robot in many "
            "different configurations (kincal plan suggests them)")]
    if k < n and k * eq - rank < MIN_DOF <= n * eq - rank:  # (else: the noise check says)
        return [Diagnostic(
            "identical_poses",
            f"only {k} distinct joint configurations among the {n} poses (the others repeat "
            f"them): {k * eq} equations for {rank} identified parameters leave "
            f"{max(k * eq - rank, 0)} degrees of freedom between configurations; the fit "
            "interpolates them and its residuals measure repeatability, not the model: "
            "measure more different configurations")]
    return []


def _pose_table(meas) -> np.ndarray:
    """(N, ...) one row per pose: joint readings in name order, then each marker's measured
    position and rotation (zeros where it has none: the marker kinds are compared apart)."""
    n = len(meas)
    parts = [meas.q[:, np.argsort(meas.joint_names)]]
    for m in sorted(meas.markers, key=lambda m: m.index):
        parts.append(m.position if m.position is not None else np.zeros((n, 3)))
        parts.append(m.rotation.reshape(n, 9) if m.rotation is not None else np.zeros((n, 9)))
        if m.contact is not None:  # a tool-point marker: its target and distance
            parts.append(np.column_stack([m.target, m.distance if m.distance is not None
                                          else np.zeros(n)]))
    return np.hstack(parts) + 0.0  # (-0.0 as 0.0)


def _validation_is_training(train, val) -> list[Diagnostic]:
    if val is None or sorted(train.joint_names) != sorted(val.joint_names):
        return []
    if sorted((m.index, m.kind) for m in train.markers) != \
            sorted((m.index, m.kind) for m in val.markers):
        return []
    a, b = _pose_table(train), _pose_table(val)
    rows = np.dtype((np.void, a.dtype.itemsize * a.shape[1]))  # one pose: one bytes key
    seen = set(np.ascontiguousarray(a).view(rows).ravel().tolist())
    shared = sum(key in seen for key in np.ascontiguousarray(b).view(rows).ravel().tolist())
    if not shared:
        return []
    if shared == len(val) == len(train):
        what = (f"the validation data ({val.source}, {len(val)} poses) are the training data "
                "(the same poses, joint readings and measured values)")
    elif shared == len(val):
        what = (f"every one of the {len(val)} validation poses ({val.source}) is a training "
                "pose too")
    else:
        what = (f"{shared} of the {len(val)} validation poses ({val.source}) are training "
                "poses too (same joint readings and measured values)")
    return [Diagnostic(
        "validation_is_training",
        f"{what}: the validation figures are not held out and overstate how well the model "
        "predicts new poses; validate on poses measured apart from the training set")]


def _extrapolated(result) -> list[Diagnostic]:
    m, val = result.metrics.get("calibrated"), result.validation
    if m is None or val is None or not m.validation_uncertainty or not m.train_uncertainty:
        return []
    u = np.asarray(m.validation_uncertainty)
    loo = max(m.train_uncertainty)
    far = np.flatnonzero(u > max(EXTRAPOLATED, loo))
    if not far.size:
        return []
    worst = far[np.argsort(-u[far], kind="stable")]
    rows = ", ".join(f"{int(val.rows[i])} ({u[i]:.2f})" for i in worst[:10])
    return [Diagnostic(
        "validation_extrapolates",
        f"{far.size} of the {len(u)} validation poses {'lies' if far.size == 1 else 'lie'} "
        "where the training poses do not determine the calibrated model: its own uncertainty "
        "there exceeds the measurement noise and any training pose's left out of the fit "
        f"(at most {loo:.2f}), in noise sigmas: {val.source} row(s) {rows}"
        f"{' …' if far.size > 10 else ''}. Their held-out errors are mostly the model's "
        "uncertainty, not the noise, and other poses like them will be as uncertain: measure "
        "training poses covering those configurations (`kincal plan --candidates-csv` "
        "chooses among configurations you give), or use fewer parameters (params='auto' or "
        "'shrunk')")]


def _chordal_mean(R: np.ndarray) -> np.ndarray:
    U, _, Vt = np.linalg.svd(R.sum(axis=0))
    if np.linalg.det(U @ Vt) < 0:
        U[:, -1] *= -1
    return U @ Vt


def _percent(a: float, b: float) -> str:
    """``a`` as a percentage of ``b``, readable when ``b`` is (near) zero."""
    return f"{100 * a / b:.0f} %" if b > 0 and a < 1e3 * b else "over 100000 %"


def _spreads(meas, m) -> tuple:
    """(RMS distance of the measured positions from their centroid [m], RMS angle of the
    measured orientations from their chordal mean [rad]) of marker ``m`` (None where it
    measures none): constants of the measurements, found once (``Measurements.cache``)."""
    def make():
        pos = ori = None
        if m.position is not None:
            pos = float(np.sqrt(np.mean(np.sum((m.position - m.position.mean(axis=0)) ** 2,
                                               axis=1))))
        if m.rotation is not None:
            M = _chordal_mean(m.rotation)
            c = (np.einsum("ij,nij->n", M, m.rotation) - 1.0) / 2.0  # cos of angle to M
            ori = float(np.sqrt(np.mean(np.arccos(np.clip(c, -1.0, 1.0)) ** 2)))
        return pos, ori
    return meas.cached(("spreads", m.index), make)


def _unexplained(fit, errs: dict) -> list[Diagnostic]:
    """Per marker, the calibrated residuals against the spread of what was measured."""
    said = []
    origin = fit.base_placement().translation  # the robot's base origin, in the sensor frame
    for m in fit.problem.meas.markers:
        found = []
        dp, do = errs.get(m.index, (None, None))
        if m.contact is not None:  # a tool point against a target: no measured positions
            dp = None
        if dp is not None and len(dp) > 1:
            spread = _spreads(fit.problem.meas, m)[0]
            res = float(np.sqrt(np.mean(np.sum(dp ** 2, axis=1))))
            reach = float(np.max(np.linalg.norm(m.position + dp - origin, axis=1)))
            if res > UNEXPLAINED * spread or res > UNEXPLAINED_REACH * reach:
                found.append(f"position residuals {1e3 * res:.4g} mm RMS, "
                             f"{_percent(res, spread)} of the measured "
                             f"positions' own spread ({1e3 * spread:.4g} mm RMS about their "
                             f"centroid) and {_percent(res, reach)} of the "
                             f"marker's reach ({1e3 * reach:.4g} mm from the robot's base)")
        if do is not None and len(do) > 1:
            spread = _spreads(fit.problem.meas, m)[1]
            res = float(np.sqrt(np.mean(np.sum(do ** 2, axis=1))))
            if res > UNEXPLAINED * spread and res > UNEXPLAINED_MIN_ANGLE:
                found.append(f"orientation residuals "
                             f"{np.rad2deg(res):.3g} deg RMS, "
                             f"{_percent(res, spread)} of the measured "
                             f"orientations' own spread ({np.rad2deg(spread):.3g} deg RMS)")
        if found:
            said.append(f"marker {m.index} ({m.frame}): " + ", ".join(found))
    if not said:
        return []
    return [Diagnostic(
        "measurements_unexplained",
        "the model does not explain the measurements: " + "; ".join(said)
        + f" (calibrations leave well under {100 * UNEXPLAINED:g} % of the spread and "
        f"{100 * UNEXPLAINED_REACH:g} % of the reach). Check the marker's link "
        "and the joint columns (names, order, units), that the data are of this robot, and "
        "that the poses move the marker well beyond the sensor's noise")]


def _unreliable_noise(result) -> list[Diagnostic]:
    """Few degrees of freedom behind an estimated sigma: the residual degrees of freedom
    shared among the sigmas by their rows (position and orientation rows each carry about
    half of a pose marker's)."""
    fit = result.fit
    m = fit.problem.n_measurement_residuals
    rank = fit.identifiability.rank
    dof = m - rank
    s = result.sigmas
    layout = fit.problem.layout  # the rows of each noise group
    n_pos, n_ori = layout.rows_in_group("position"), layout.rows_in_group("orientation")
    kinds = []
    if "whitened" in layout.groups():  # one scale for both: every row behind it
        kinds = [("noise scale", 1.0)]
    else:
        if n_pos:
            kinds.append(("position sigma", n_pos / (n_pos + n_ori)))
        if n_ori:
            kinds.append(("orientation sigma", n_ori / (n_pos + n_ori)))
    per = min(share * dof for _, share in kinds)
    if per >= MIN_DOF:
        return []
    shown = []
    if n_pos:
        shown.append(f"{s.position * 1e3:.3g} mm")
    if n_ori:
        shown.append(f"{np.rad2deg(s.orientation):.3g} deg")
    split = ("" if len(kinds) == 1 else
             ", about " + " and ".join(f"{max(share * dof, 0):.0f} behind the {k}"
                                       for k, share in kinds))
    rel = 1 / np.sqrt(2 * max(per, 1))
    return [Diagnostic(
        "unreliable_noise_estimate",
        f"the noise ({' / '.join(shown)}) was estimated from {m} residuals with {max(dof, 0)} "
        f"degree(s) of freedom beyond the {rank} identified parameters{split} (fewer than "
        f"{MIN_DOF} behind a sigma: relative standard error {100 * rel:.0f} % or more, and a fit "
        "with so few spare equations absorbs noise into its parameters, more so where it "
        "weighs position against orientation): the noise estimate, the weights and every "
        "standard deviation are unreliable; give the sensor's noise (--sigma-position / "
        "--sigma-orientation, or sigmas=) or measure more poses")]
