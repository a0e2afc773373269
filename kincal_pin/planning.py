"""Pose planning: which configurations to measure, and what accuracy they will give, before
anyone measures.

Candidates are sampled within the joint limits (or given). At the nominal model, each
candidate's rows of the identification Jacobian (weighted by the instrument noise, frames
included) are computed once; the base parameter set is the identifiable set of all
candidates together. The plan is chosen greedily — each step adds the candidate that
improves the criterion most (D-optimal by default: the log-determinant of the information
matrix ``M = Σ J_iᵀ J_i``, through rank-k updates of ``M⁻¹``) — then refined by exchange
(Fedorov: swap a chosen pose for a candidate while the criterion improves).

Criteria (``criterion=``): ``"D"`` log det M; ``"A"`` −trace M⁻¹ (mean parameter variance);
``"I"`` −trace(W M⁻¹), W the moment matrix of the workspace's rows (the mean prediction
variance over the workspace: what the held-out RMS measures);
``"E"`` smallest eigenvalue of M; ``"O1"`` (σ₁…σₚ)^(1/p) / √m; ``"O4"`` σ_min² / σ_max (the
observability indices of Sun and Hollerbach, on the singular values σ of the weighted
Jacobian). D, A and I are evaluated for every candidate at every step; E, O1 and O4 on the
64 best candidates by D gain.

Prediction (linearized, Gaussian noise): the covariance of the base parameters is ``M⁻¹``
(weighted units), so the predicted standard error of each one follows; the predicted held-out
error at a workspace configuration is the instrument noise plus the model uncertainty
``J_w M⁻¹ J_wᵀ`` (in metres / radians), averaged over workspace configurations the plan
does not contain.
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from .errors import InvalidArgument
from .identifiability import analyze
from .measurements.dataset import Measurements
from .problem import Sigmas, build_problem
from .progress import stage_messages
from .progress import steps as progress_steps
from .robot import Robot

log = logging.getLogger(__name__)

CRITERIA = ("D", "A", "I", "E", "O1", "O4")
#: closed-loop candidates whose loops come closer to a singularity than this (smallest
#: singular value of the passive constraint Jacobian relative to the reference assembly's,
#: anywhere on the path from the reference) are refused
SINGULAR = 0.1


@dataclass
class Plan:
    """A planned set of configurations and its predicted accuracy.

    Attributes:
        q: (n, J) joint values to measure [rad, m], one column per ``joint_names``.
        indices: their rows among the candidates (as given or sampled).
        criterion / value: the optimality criterion and its value for the plan.
        predicted_std: {base parameter: predicted standard error [m or rad]}.
        predicted_rms: predicted held-out RMS of the position error norm [m] and of the
            orientation error angle [rad] (None without orientation) over the workspace.
        curve: [{"n", "planned_position_rms_m", "random_position_rms_m"}] — predicted
            held-out RMS against the number of poses, for the greedy order and random poses.
        closest: smallest joint-space distance between two planned poses [rad].
    """

    joint_names: list
    q: np.ndarray
    indices: np.ndarray
    criterion: str
    value: float
    predicted_std: dict
    predicted_rms: dict
    curve: list = field(default_factory=list)
    noise: tuple = (50e-6, np.deg2rad(0.01))
    n_candidates: int = 0
    closest: float = 0.0
    #: candidates rejected before planning, by reason
    rejected: dict = field(default_factory=dict)
    #: unit of each parameter of ``predicted_std`` ("m" or "rad")
    units: dict = field(default_factory=dict)
    #: closed-loop robots: how close the planned poses come to a singularity of the loops
    #: (a flat parallelogram stage, a stretched leg): {"closest": smallest singular value of
    #: the passive constraint Jacobian over the planned poses, relative to the reference
    #: assembly's (1 = as well-conditioned as the reference, 0 = singular), "pose": its row}
    singularity: dict | None = None
    #: the most any plan of this many poses from these candidates can give: a certified lower
    #: bound of the predicted held-out position RMS [m] ("position_m", ``design_bound``)
    bound: dict | None = None
    #: what planning left out (collision meshes not found or outside the robot's folders)
    notes: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"joint_names": self.joint_names, "q_rad": self.q.tolist(),
                "criterion": self.criterion, "value": self.value,
                "noise": {"position_m": self.noise[0], "orientation_rad": self.noise[1]},
                "n_candidates": self.n_candidates, "rejected": self.rejected,
                "closest_pair_rad": self.closest,
                "predicted_std": self.predicted_std, "units": self.units,
                "predicted_rms": self.predicted_rms,
                "singularity": self.singularity, "bound": self.bound,
                "curve": self.curve, "notes": self.notes}

    def write(self, csv_path, overwrite: bool = False, protect=()) -> tuple:
        """The CSV of joint columns (ready for the controller; after measurement, add the
        marker columns and it is the calibration input) and its companion JSON beside it."""
        import csv
        import io

        from .io.files import atomic_write_text, check_outputs
        csv_path = os.fspath(csv_path)
        json_path = os.path.splitext(csv_path)[0] + ".json"
        check_outputs({"csv": csv_path, "json": json_path}, protect, overwrite)
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow(self.joint_names)
        np.savetxt(buf, self.q, delimiter=",", fmt="%.17g")
        a = atomic_write_text(csv_path, buf.getvalue(), overwrite, protect)
        b = atomic_write_text(json_path, json.dumps(self.to_dict(), indent=1) + "\n", overwrite,
                              protect)
        return a, b

    def plot_curve(self, path, overwrite: bool = False, protect=()) -> str:
        """PNG of the predicted held-out position RMS against the number of poses, planned
        and random: "how many poses do I need"."""
        import io

        from .io.files import atomic_write_bytes
        from .view.plots import figure
        fig = figure(figsize=(7, 4))
        ax = fig.subplots()
        for key, style in (("planned", "o-"), ("random", "s--")):
            pts = [(r["n"], 1e3 * r[f"{key}_position_rms_m"]) for r in self.curve
                   if r[f"{key}_position_rms_m"] is not None]
            if pts:
                ax.plot(*zip(*pts, strict=True), style, label=f"{key} poses")
        ax.axhline(1e3 * self.noise[0] * np.sqrt(3), color="grey", lw=0.8,
                   label="noise floor (perfect model)")
        ax.axvline(len(self.q), color="k", lw=0.6, ls=":")
        ax.set_xlabel("poses measured")
        ax.set_ylabel("predicted held-out position RMS [mm]")
        ax.set_title(f"{self.criterion}-optimal plan of {len(self.q)} poses")
        ax.grid(alpha=0.3)
        ax.legend()
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110)
        return str(atomic_write_bytes(path, buf.getvalue(), overwrite, protect))

    def summary(self) -> str:
        rej = "".join(f", {v} rejected ({k})" for k, v in self.rejected.items())
        L = [f"planned {len(self.q)} poses of {self.n_candidates} candidates{rej}, criterion "
             f"{self.criterion} = {self.value:.6g}; closest pair {self.closest:.3f} rad apart",
             f"predicted held-out RMS (noise {self.noise[0] * 1e3:.4g} mm / "
             f"{np.rad2deg(self.noise[1]):.4g} deg): position "
             f"{self.predicted_rms['position_m'] * 1e3:.4f} mm"
             + ("" if self.predicted_rms.get("orientation_rad") is None else
                f", orientation {np.rad2deg(self.predicted_rms['orientation_rad']):.4f} deg")]
        if self.bound:
            L.append(f"no plan of {len(self.q)} poses from these candidates can predict below "
                     f"{self.bound['position_m'] * 1e3:.4f} mm (certified bound of the best "
                     "continuous design)")
        if self.singularity:
            L.append(f"closest to a loop singularity: planned pose {self.singularity['pose'] + 1}, "
                     f"conditioning {self.singularity['closest']:.3f} of the reference assembly's "
                     f"(candidates below {self.singularity['threshold']:.2f} were refused)")
        for unit, scale, name in (("m", 1e3, "mm"), ("rad", np.rad2deg(1), "deg")):
            items = [(k, v) for k, v in self.predicted_std.items() if self.units.get(k) == unit]
            worst = sorted(items, key=lambda kv: -kv[1])[:3]
            if worst:
                L.append(f"largest predicted standard errors [{name}]: " + ", ".join(
                    f"{k} {v * scale:.4f}" for k, v in worst))
        L += [f"note: {n}" for n in self.notes]
        return "\n".join(L)


def _pose_jacobians(robot, q, markers, params, orientation, sigmas, base, marker_placements,
                    names=None, contacts=None, targets=None):
    """(N, k, p) weighted Jacobian rows per configuration (each pose's rows in the order of
    the problem's row layout), and the problem."""
    meas = Measurements.placeholder(names or robot.reading_names, q, markers,
                                    orientation=orientation, source="planning",
                                    contacts=contacts)
    prob = build_problem(robot, meas, params, sigmas, base=base, markers=marker_placements,
                         targets=targets)
    _, J = prob.residuals(np.zeros(prob.n), jacobian=True, kinematic=True)
    return J[prob.layout.pose_rows()], prob


def _criterion(kind: str, M: np.ndarray, m_rows: int, W: np.ndarray | None = None) -> float:
    if kind == "I":
        try:
            return -float(np.trace(W @ np.linalg.inv(M)))
        except np.linalg.LinAlgError:
            return -np.inf
    if kind == "D":
        sign, ld = np.linalg.slogdet(M)
        return ld if sign > 0 else -np.inf
    if kind == "A":
        try:
            return -float(np.trace(np.linalg.inv(M)))
        except np.linalg.LinAlgError:
            return -np.inf
    ev = np.clip(np.linalg.eigvalsh(M), 0, None)
    if kind == "E":
        return float(ev[0])
    s = np.sqrt(ev)
    if kind == "O1":
        return float(np.exp(np.mean(np.log(np.maximum(s, 1e-300)))) / np.sqrt(max(m_rows, 1)))
    return float(s[0] ** 2 / max(s[-1], 1e-300))  # O4


def _gains(Minv, Jc, kind, W=None):
    """Criterion gain of adding each candidate, batched: D, the log-det increase; A (W = I)
    and I, the decrease of trace(W M^-1) (Woodbury:
    trace(W M^-1 J^T (I + J M^-1 J^T)^-1 J M^-1))."""
    n, k, p = Jc.shape
    T = (Jc.reshape(n * k, p) @ Minv).reshape(n, k, p)  # J M^-1, one BLAS product
    S = T @ Jc.transpose(0, 2, 1)
    eye = np.eye(k)
    if kind in ("A", "I"):
        X = np.linalg.solve(eye + S, T)
        TW = T if kind == "A" else (T.reshape(n * k, p) @ W).reshape(n, k, p)
        return np.einsum("nkq,nkq->n", TW, X)
    sign, ld = np.linalg.slogdet(eye + S)
    return np.where(sign > 0, ld, -np.inf)


def design_bound(Jc: np.ndarray, W: np.ndarray, n: int, iterations: int = 60,
                 rtol: float = 1e-3) -> tuple[float, float]:
    """A certified lower bound of ``trace(W M^-1)`` over every design of ``n`` poses drawn
    from the candidates (rows ``Jc`` (N, k, p)), and the value of the best continuous design
    found: Fedorov-Wynn (Frank-Wolfe) on the continuous relaxation, with its duality gap.

    Any exact design is a continuous one of weight 1/n per pose, so no plan of n poses can
    predict better than the bound. For the normalized design xi, f = trace(W M(xi)^-1) is
    convex and its directional derivatives give ``f* >= 2 f(xi) - max_i d_i`` with
    ``d_i = trace(J_i M^-1 W M^-1 J_i^T)`` (the equivalence theorem); the bound is the best
    such value met, divided by n: valid after any number of iterations, and tight soon (UR10,
    full model, 4600 candidates: after 25 iterations the bound's RMS is within 0.4 % of the
    best continuous design's, 0.3 s). Line search on the step by the Woodbury identity."""
    N, k, p = Jc.shape
    flat = Jc.reshape(N * k, p)
    M = flat.T @ flat / N
    lb, f = 0.0, np.inf
    steps = np.geomspace(1e-4, 0.5, 24)
    I_k = np.eye(k)
    for _ in range(iterations):
        Mi = np.linalg.inv(M)
        f = float(np.trace(W @ Mi))
        A = Mi @ W @ Mi
        d = np.einsum("nkp,nkp->n", (flat @ A).reshape(N, k, p), Jc)
        j = int(np.argmax(d))
        lb = max(lb, 2 * f - float(d[j]))
        if d[j] - f <= rtol * f:
            break
        Jj = Jc[j]
        T = Jj @ Mi                      # (k, p)
        S = T @ Jj.T                     # (k, k)
        TW = T @ W @ T.T                 # (k, k)
        best = (f, None)
        for g in steps:  # ((1-g) M + g J^T J)^-1 = (M^-1 - c T^T (I + c S)^-1 T) / (1 - g)
            c = g / (1 - g)
            v = (f - c * float(np.trace(np.linalg.solve(I_k + c * S, TW)))) / (1 - g)
            if v < best[0]:
                best = (v, g)
        if best[1] is None:
            break
        g = best[1]
        M = (1 - g) * M + g * (Jj.T @ Jj)
    return lb / n, f / n


def collision_checker(robot: Robot, srdf: str | os.PathLike | None = None,
                      notes: list | None = None) -> _CollisionCheck | None:
    """A function ``colliding(q (N, J)) -> (N,) bool`` from the URDF's collision geometry
    (Pinocchio's collision model, coal), or None when the robot has none.

    Pairs of geometries on the same or on adjacent links are never checked; the SRDF's
    ``<disable_collisions>`` pairs are removed too when given. Mesh files are read only
    inside the robot's folders (``robot.resources``); collision elements whose mesh is
    refused or missing are left out (a note saying how many is appended to ``notes``, a list
    of the caller's; the robot is not changed).
    """
    from lxml import etree

    if robot.urdf_xml is None:
        return None
    root = etree.fromstring(robot.urdf_xml.encode())
    dropped = 0
    found = 0
    for link in root.findall("link"):
        for col in link.findall("collision"):
            mesh = col.find("geometry/mesh")
            if mesh is not None:
                path, _ = robot.resources.resolve(mesh.get("filename", ""))
                if path is None or not path.is_file():
                    link.remove(col)
                    dropped += 1
                    continue
                mesh.set("filename", str(path))
            found += 1
    if dropped and notes is not None:
        notes.append(f"planning: {dropped} collision mesh(es) not found or outside the "
                     "robot's folders, left out of the self-collision check")
    if not found:
        return None
    model = robot.model
    geom = pin.buildGeomFromUrdfString(model, etree.tostring(root).decode(), pin.COLLISION)
    geom.addAllCollisionPairs()
    if srdf is not None:
        from pathlib import Path

        from .errors import RobotLoadError
        from .io.files import InputFileError, read_input_bytes
        try:  # a regular file only: a pipe or a device would block or never end
            text = read_input_bytes(Path(srdf), "SRDF file").decode("utf-8")
            pin.removeCollisionPairsFromXML(model, geom, text)
        except InputFileError as exc:
            raise RobotLoadError(srdf, exc.reason) from None
        except (OSError, RuntimeError, ValueError) as exc:
            raise RobotLoadError(srdf, f"cannot use the SRDF: {exc}") from None
    for k in reversed(range(len(geom.collisionPairs))):
        cp = geom.collisionPairs[k]
        j1 = geom.geometryObjects[cp.first].parentJoint
        j2 = geom.geometryObjects[cp.second].parentJoint
        if j1 == j2 or model.parents[j1] == j2 or model.parents[j2] == j1:
            geom.removeCollisionPair(cp)
    return _CollisionCheck(robot, model, geom)


class _CollisionCheck:
    """``colliding(q) -> (N,) bool`` of ``collision_checker``; ``n_pairs``: the geometry
    pairs it checks."""

    def __init__(self, robot: Robot, model: pin.Model, geom: pin.GeometryModel):
        self.robot, self.model, self.geom = robot, model, geom
        self.gdata, self.data = pin.GeometryData(geom), model.createData()
        self.n_pairs = len(geom.collisionPairs)

    def __call__(self, q, configurations: bool = False) -> np.ndarray:
        """``q``: (N, J) joint readings, or with ``configurations`` (N, nq) full
        configurations (a closed-loop robot's, loops closed)."""
        qs = (np.atleast_2d(q) if configurations else
              np.array([self.robot.configuration(a) for a in np.atleast_2d(q)]))
        return np.array([pin.computeCollisions(self.model, self.data, self.geom, self.gdata,
                                               qi, True) for qi in qs])


def check_volume(box=None, cone=None, names=("box", "cone")) -> None:
    """InvalidArgument naming the option and its values if the sensor's volume is empty or
    undefined: a box whose minimum is not below its maximum on an axis, a cone with a zero
    or non-finite axis, a half angle outside (0, 180] deg or a range not > 0."""
    if box is not None:
        lo, hi = np.asarray(box[0], float), np.asarray(box[1], float)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(np.isfinite([lo, hi])):
            raise InvalidArgument(f"{names[0]}: expected (xmin, ymin, zmin), (xmax, ymax, zmax), "
                                  "six finite numbers [m]")
        for a, low, h in zip("xyz", lo, hi, strict=True):
            if not low < h:
                raise InvalidArgument(f"{names[0]}: {a}min {low:g} is not below {a}max {h:g}; "
                                      "give XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX [m]")
    if cone is not None:
        apex, axis, half, rng = cone
        axis = np.asarray(axis, float)
        if axis.shape != (3,) or not np.all(np.isfinite(axis)) or not np.linalg.norm(axis) > 0:
            shown = ", ".join(f"{v:g}" for v in np.ravel(axis))
            raise InvalidArgument(f"{names[1]}: the axis ({shown}) "
                                  "must be a non-zero direction")
        if not 0 < half <= np.pi:
            raise InvalidArgument(f"{names[1]}: half angle {np.rad2deg(half):g} deg must be "
                                  "above 0 and at most 180")
        if rng is not None and not rng > 0:
            raise InvalidArgument(f"{names[1]}: range {rng:g} m must be > 0")


def inside_volume(points: np.ndarray, box=None, cone=None) -> np.ndarray:
    """(N,) True where marker positions (N, 3) [m, robot base frame] are inside the sensor's
    working volume: a ``box`` ((xmin, ymin, zmin), (xmax, ymax, zmax)) and/or a ``cone``
    (apex (3), axis (3), half angle [rad], max range [m] or None) — a camera's field of view."""
    ok = np.ones(len(points), bool)
    if box is not None:
        lo, hi = np.asarray(box[0], float), np.asarray(box[1], float)
        ok &= np.all((points >= lo) & (points <= hi), axis=1)
    if cone is not None:
        apex, axis, half, rng = cone
        axis = np.asarray(axis, float) / np.linalg.norm(axis)
        v = points - np.asarray(apex, float)
        dist = np.linalg.norm(v, axis=1)
        along = v @ axis
        ok &= along > np.cos(half) * dist
        if rng is not None:
            ok &= dist <= rng
    return ok


def plan(robot: Robot, n: int, markers: dict, params: str = "full", candidates: int = 5000,
         criterion: str = "D", noise: tuple = (50e-6, np.deg2rad(0.01)), orientation: bool = True,
         candidate_q: np.ndarray | None = None, min_distance: float = 0.0, seed: int = 0,
         base: pin.SE3 | None = None, marker_placements: dict | None = None,
         exchange_passes: int = 3, workspace: int = 500, evaluate=None,
         collisions: bool = True, srdf=None, box=None, cone=None,
         verbose: bool = False, contacts: dict | None = None,
         targets: dict | None = None, predict_at: np.ndarray | None = None) -> Plan:
    """Choose ``n`` configurations to measure (see the module docstring).

    Args:
        markers: {k: link} as for calibration.
        params: the error model to identify (its base parameter set is what is optimized).
        candidates: how many configurations to sample within the joint limits (ignored when
            ``candidate_q`` (N, J) [rad, m] is given).
        criterion: "D" (default), "A", "E", "O1" or "O4".
        noise: instrument noise (position [m], orientation [rad]): the weights, and the noise
            of the prediction.
        min_distance: minimum joint-space distance between planned poses [rad].
        base, marker_placements: the expected sensor-to-base and marker placements (default:
            identity; the marker offset changes the geometry's effect slightly).
        workspace: configurations (not planned) over which the held-out RMS is predicted.
        evaluate: indices of candidates to evaluate as they are (no selection): the
            criterion and the predicted accuracy of a design you already have.
        collisions: reject candidates in self-collision (when the URDF has collision
            geometry; ``srdf`` adds its disabled pairs).
        box, cone: the sensor's working volume in the robot base frame (``inside_volume``):
            candidates whose markers fall outside are rejected.
        verbose: progress messages at INFO level on the ``kincal_pin.planning`` logger (else
            DEBUG).
        contacts: {k: "plane" | "point" | "distance"}: marker k is a tool point against a
            target instead of a sensor marker; ``targets`` {name: reference} the expected
            plane (unit normal, offset [m]), point or pivot (default: fitted to the
            candidates' nominal tool points, which serves a rough plan only). Rows, weights
            and predictions follow the problem's row layout.
        predict_at: (M, J) readings [rad, m] where the accuracy matters (e.g. the nominal
            solutions of the targets to be commanded, ``compensation``): the I criterion's
            moment matrix W and the predicted RMS are taken over them instead of over the
            sampled workspace (I-optimality over the given configurations).
    """
    from .calibrate import _blas_limit
    with _blas_limit(1):  # small products: a threaded BLAS on a loaded machine was 13x slower
        return _plan(robot, n, markers, params, candidates, criterion, noise, orientation,
                     candidate_q, min_distance, seed, base, marker_placements, exchange_passes,
                     workspace, evaluate, collisions, srdf, box, cone, verbose, contacts,
                     targets, predict_at)


def _plan(robot, n, markers, params, candidates, criterion, noise, orientation, candidate_q,
          min_distance, seed, base, marker_placements, exchange_passes, workspace, evaluate,
          collisions, srdf, box, cone, verbose, contacts, targets, predict_at) -> Plan:
    check_volume(box, cone)
    if criterion not in CRITERIA:
        raise InvalidArgument(f"unknown criterion {criterion!r}; choose one of "
                              f"{', '.join(CRITERIA)}")
    for link in markers.values():  # an unknown link is named before any sampling
        robot.frame_id(link)
    names = robot.reading_names
    say = stage_messages(log, "plan", verbose)

    rng = np.random.default_rng(seed)
    rejected: dict[str, int] = {}  # why: how many candidates
    notes: list[str] = []
    kin = robot.kinematics
    if candidate_q is None:
        # within the limits (a closed-loop robot's: closing on the reference branch, clear of
        # singularities all along the path)
        say(f"sampling {candidates} candidates")
        refused: dict[str, int] = {}
        cand = kin.sample(candidates, rng, min_singularity=SINGULAR, refused=refused)
        rejected.update({f"sampling: {k}": v for k, v in refused.items() if v})
    else:
        cand = np.atleast_2d(np.asarray(candidate_q, float))
        if cand.shape[1] != len(names) or not np.all(np.isfinite(cand)):
            raise InvalidArgument(f"candidate configurations must be (N, {len(names)}) "
                                  f"finite values, one column per "
                                  f"{kin.reading_label.removesuffix('s')} {names}")
    orig = np.arange(len(cand))  # rows of the candidates as given or sampled
    closed = None
    if candidate_q is not None or box is not None or cone is not None:
        # given candidates must close (a closed-loop robot's loops); the volume test needs
        # the configurations (sampled candidates were closed by the sampler already)
        closed, ok = kin.close(cand)
        if not ok.all():
            rejected["loops do not close"] = int((~ok).sum())
            cand, orig, closed = cand[ok], orig[ok], closed[ok]
    if evaluate is None and collisions:
        check = collision_checker(robot, srdf, notes)
        if check is not None:
            say(f"self-collision check of {len(cand)} candidates ({check.n_pairs} pairs)")
            if closed is None:  # every link where the (closed) kinematics puts it
                closed = kin.close(cand)[0]
            hit = check(closed, configurations=True)
            rejected["self-collision"] = int(hit.sum())
            cand, orig = cand[~hit], orig[~hit]
            closed = None if closed is None else closed[~hit]
    if evaluate is None and (box is not None or cone is not None):
        data = robot.model.createData()
        assert closed is not None  # (closed above for the volume test)
        keep = np.ones(len(cand), bool)
        for k, link in markers.items():
            fid = robot.frame_id(link)
            Mk = (marker_placements or {}).get(k, pin.SE3.Identity())
            pts = np.empty((len(cand), 3))
            for i in range(len(cand)):
                pin.framesForwardKinematics(robot.model, data, closed[i])
                pts[i] = (data.oMf[fid] * Mk).translation
            keep &= inside_volume(pts, box, cone)
        rejected["outside the sensor's volume"] = int((~keep).sum())
        cand, orig = cand[keep], orig[keep]
        closed = None if closed is None else closed[keep]
    if rejected:
        say("rejected: " + ", ".join(f"{v} {k}" for k, v in rejected.items()))
    if evaluate is None and not 0 < n <= len(cand):
        raise InvalidArgument(f"cannot plan {n} poses from {len(cand)} candidates"
                              + (" (" + ", ".join(f"{v} rejected: {k}"
                                                  for k, v in rejected.items()) + ")"
                                 if rejected else ""))
    sig = Sigmas(noise[0], noise[1], estimated=False)
    base = pin.SE3.Identity() if base is None else base
    marker_placements = marker_placements or {k: pin.SE3.Identity() for k in markers}
    say(f"identification Jacobian of {len(cand)} candidates")
    Jc, prob = _pose_jacobians(robot, cand, markers, params, orientation, sig, base,
                               marker_placements, names, contacts, targets)
    layout = prob.layout
    ida = analyze(Jc.reshape(-1, prob.n), prob.names, [p.group for p in prob.parameters])
    free = np.flatnonzero(ida.free)
    Jc = np.ascontiguousarray(Jc[:, :, free])
    p = free.size
    k_rows = Jc.shape[1]
    if n * k_rows < p:
        raise InvalidArgument(f"{n} poses give {n * k_rows} equations for the {p} parameters of "
                              f"the {params!r} model these candidates can identify: plan at least "
                              f"{-(-p // k_rows)} poses, or a smaller model")
    say(f"{p} identifiable parameters; greedy {criterion}-optimal selection of {n}")
    eps = 1e-9 * np.trace(np.einsum("nkp,nkq->pq", Jc, Jc)) / p
    chosen: list[int] = []
    available = np.ones(len(cand), bool)
    M = eps * np.eye(p)
    order_kind = criterion if criterion in ("A", "I") else "D"
    work_idx = rng.choice(len(cand), min(workspace, len(cand)), replace=False)
    J_at = None
    if predict_at is not None:
        notes.append(f"accuracy predicted at the {len(predict_at)} given configurations "
                     "(the targets), not over the workspace")
        at = np.atleast_2d(np.asarray(predict_at, float))
        if at.shape[1] != len(names) or not np.all(np.isfinite(at)):
            raise InvalidArgument(f"predict_at: (M, {len(names)}) finite readings, one column "
                                  f"per {kin.reading_label.removesuffix('s')} {names}")
        J_at = np.ascontiguousarray(_pose_jacobians(
            robot, at, markers, params, orientation, sig, base, marker_placements, names,
            contacts, targets)[0][:, :, free])
        Jw2 = J_at.reshape(-1, p)
        W = Jw2.T @ Jw2 / len(J_at)  # moment matrix of the rows at the given configurations
    else:
        Jw2 = Jc[work_idx].reshape(-1, p)
        W = Jw2.T @ Jw2 / len(work_idx)  # workspace moment matrix of the prediction rows

    def exact_best(M, pool):
        vals = [_criterion(criterion, M + Jc[i].T @ Jc[i], (len(chosen) + 1) * k_rows, W)
                for i in pool]
        return pool[int(np.argmax(vals))]

    def best_candidate(M, mask):
        Minv = np.linalg.inv(M)
        g = _gains(Minv, Jc, order_kind, W)
        g[~mask] = -np.inf
        if criterion in ("D", "A", "I"):
            return int(np.argmax(g))
        pool = np.argsort(-g)[:64]
        pool = pool[np.isfinite(g[pool])]
        return int(exact_best(M, pool))

    def exclude_near(i, mask):
        mask[i] = False
        if min_distance > 0:
            mask &= np.linalg.norm(cand - cand[i], axis=1) >= min_distance

    steps = n if evaluate is None else 0
    if evaluate is not None:
        chosen = [int(i) for i in evaluate]
        n = len(chosen)
        for i in chosen:
            M = M + Jc[i].T @ Jc[i]
        exchange_passes = 0
    for _ in progress_steps(range(steps), f"greedy {criterion}-optimal poses", unit="pose"):
        if not available.any():
            raise InvalidArgument(f"only {len(chosen)} candidates are at least {min_distance} rad "
                                  "apart; lower min_distance or add candidates")
        i = best_candidate(M, available)
        chosen.append(i)
        M = M + Jc[i].T @ Jc[i]
        exclude_near(i, available)
    greedy_order = list(chosen)
    value = _criterion(criterion, M, n * k_rows, W)
    for pass_ in range(exchange_passes):
        improved = False
        for slot in progress_steps(range(n), f"exchange pass {pass_ + 1}", unit="pose"):
            out = chosen[slot]
            M_out = M - Jc[out].T @ Jc[out]
            mask = np.ones(len(cand), bool)
            for j in chosen:
                if j != out:
                    exclude_near(j, mask)
            mask[out] = False
            if not mask.any():
                continue
            i = best_candidate(M_out, mask)
            M_new = M_out + Jc[i].T @ Jc[i]
            v = _criterion(criterion, M_new, n * k_rows, W)
            if v > value + 1e-12 * abs(value):
                chosen[slot], M, value, improved = i, M_new, v, True
        say(f"exchange pass {pass_ + 1}: {criterion} = {value:.6g}")
        if not improved:
            break
    chosen_arr = np.array(chosen)
    # --- prediction
    cov = np.linalg.inv(M - eps * np.eye(p) + 1e-300 * np.eye(p))
    pnames = [prob.names[j] for j in free]
    std = np.sqrt(np.clip(np.diag(cov), 0, None))
    unit = np.array([prob.parameters[j].unit for j in free])
    work_idx = np.setdiff1d(work_idx, chosen_arr)
    J_work = Jc[work_idx] if J_at is None else J_at
    pred = _predict(J_work, cov, noise, layout)
    # the position rows of the workspace, weighted units: sigma_p^2 trace(Wp cov) + 3 sigma_p^2
    # is the predicted held-out position RMS squared (_predict)
    rows = np.concatenate([np.arange(k_rows)[c] for b, c in layout.pose_row_blocks()
                           if b.sigma == "position"])
    Jp = J_work[:, rows].reshape(-1, p)
    lb, _ = design_bound(Jc, Jp.T @ Jp / len(J_work), n)
    bound = {"position_m": float(noise[0] * np.sqrt(lb + 3))}
    curve = []
    lo_n = max(1, p // k_rows + 1)
    for m in sorted(set(np.linspace(lo_n, 2 * n, 10).astype(int)) | {n}):
        if m > len(cand):
            continue
        planned = greedy_order[:m] if m <= n else greedy_order + list(rng.choice(
            np.setdiff1d(np.arange(len(cand)), greedy_order), m - n, replace=False))
        rand = rng.choice(len(cand), m, replace=False)
        row: dict[str, float | None] = {"n": int(m)}
        for key, idx in (("planned", planned), ("random", rand)):
            Mm = sum(Jc[i].T @ Jc[i] for i in idx)
            try:
                cm = np.linalg.inv(Mm) if np.linalg.matrix_rank(Mm) == p else None
            except np.linalg.LinAlgError:
                cm = None
            row[f"{key}_position_rms_m"] = (None if cm is None else
                                            _predict(J_work, cm, noise, layout)["position_m"])
        curve.append(row)
    d = np.linalg.norm(cand[chosen_arr][:, None] - cand[chosen_arr][None], axis=2)
    closest = float(np.min(d[np.triu_indices(n, 1)])) if n > 1 else 0.0
    # how close the chosen poses come to a singularity of the loops (None for a tree)
    singular = kin.singularity(closed[chosen_arr] if closed is not None
                               else kin.close(cand[chosen_arr])[0], SINGULAR)
    say("done")
    return Plan(names, cand[chosen_arr], orig[chosen_arr], criterion, float(value),
                {nm: float(s) for nm, s in zip(pnames, std, strict=False)}, pred, curve,
                tuple(noise), len(cand), closest, rejected,
                {nm: str(u) for nm, u in zip(pnames, unit, strict=False)},
                singular, bound, notes)


def _predict(Jw: np.ndarray, cov: np.ndarray, noise: tuple, layout) -> dict:
    """Predicted held-out RMS: instrument noise plus model uncertainty, raw units; per pose
    and block of the row layout (``RowLayout.pose_row_blocks``), the error's squared norm
    (a position: 3 rows, a plane's distance: 1), pooled by noise group."""
    n, k, p = Jw.shape
    T = (Jw.reshape(n * k, p) @ cov).reshape(n, k, p)
    diag = np.einsum("nkp,nkp->nk", T, Jw)  # diagonal of J cov J^T, weighted units
    out: dict[str, float | None] = {"position_m": None, "orientation_rad": None}
    sig = {"position": noise[0], "orientation": noise[1]}
    parts: dict[str, list[np.ndarray]] = {"position": [], "orientation": []}
    for b, cols in layout.pose_row_blocks():
        s2 = sig[b.sigma] ** 2
        parts[b.sigma].append(diag[:, cols].sum(1) * s2 + b.per_pose * s2)
    for g, key in (("position", "position_m"), ("orientation", "orientation_rad")):
        if parts[g]:
            out[key] = float(np.sqrt(np.mean(np.concatenate(parts[g]))))
    return out
