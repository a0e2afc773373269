"""Simulated measurements with a known truth, for tests, demos and benchmarks.

A "true" robot = nominal robot + injected geometric errors of one error model, an unknown
sensor-to-base transform and marker placements; measurements = its marker poses at random
joint configurations within the limits, plus Gaussian noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .errors import InvalidArgument
from .measurements.dataset import MarkerData, Measurements
from .problem import build_problem
from .robot import Robot


@dataclass
class Simulation:
    """Simulated data and the truth that produced it.

    Attributes:
        measurements: noisy measurements.
        truth: injected geometric errors {parameter name: value [m or rad]}.
        params: the error model the truth was drawn in ("full", "offsets", "dh", "mdh").
        base: true sensor-to-base placement. markers: true marker placements {k: SE3}.
        noise: the noise sigmas (position [m], orientation [rad]).
        x_true: the injected geometric errors as a vector, in the order of ``truth``.
    """

    measurements: Measurements
    truth: dict
    params: str
    base: pin.SE3
    markers: dict
    noise: tuple
    x_true: np.ndarray
    #: tool-point kinds (``simulate_contact``): the true targets {name: value} (a plane: unit
    #: normal and offset [m]; a point, a pivot: coordinates [m]), robot base frame
    targets: dict | None = None


def sample_configurations(robot: Robot, n: int, rng: np.random.Generator,
                          margin: float = 0.05) -> np.ndarray:
    """(n, J) joint readings uniform within the limits (shrunk by ``margin`` of the range)."""
    lo, hi = robot.joint_limits()
    span = hi - lo
    return rng.uniform(lo + margin * span, hi - margin * span, size=(n, len(lo)))


def sample_closed_configurations(robot: Robot, n: int, rng: np.random.Generator,
                                 margin: float = 0.05, min_singularity: float = 0.05,
                                 max_tries: int = 50, refused: dict | None = None) -> np.ndarray:
    """(n, n_actuated) actuated values within their limits (shrunk by ``margin``) at which the
    loops close on the reference branch and stay clear of singularities (smallest singular
    value of the passive constraint Jacobian above ``min_singularity`` times its reference
    value, all along the straight actuated path from the reference).

    A robot whose description declares a workspace (``<kincal:workspace>``) and whose legs
    have a closed-form inverse kinematics (PUS) is sampled in its workspace instead: link
    poses uniform in the cylinder (orientations within its angle), actuated values by the
    IK, then the same checks, and the closed pose must be the sampled one (else it is another
    assembly). ``refused``, a dict of the caller's, gets the refused samples added to its
    counts by reason (also when too few samples close and a KincalError is raised)."""
    from .errors import KincalError, LoopNotClosed
    cl = robot.closed_loop()
    m = cl.model
    lo, hi = m.lowerPositionLimit[cl.actuated_q], m.upperPositionLimit[cl.actuated_q]
    lo, hi = np.where(np.isfinite(lo), lo, -np.pi), np.where(np.isfinite(hi), hi, np.pi)
    span = hi - lo
    alo, ahi = lo + margin * span, hi - margin * span
    s_ref = cl.closeness_to_singularity(cl.q_reference)
    out = []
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


def _workspace_sampler(robot: Robot, cl, rng, refused):
    """A function drawing (actuated values, (frame id, target pose)) from the robot's declared
    workspace through the closed-form IK, or None (no workspace, or no closed-form IK)."""
    ws = robot.loops.workspace
    if ws is None:
        return None
    from .errors import KincalError, LoopNotClosed
    from .loops.pus import PUSGeometry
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


def simulate(robot: Robot, n_poses: int = 100, markers: dict[int, str] | None = None,
             params: str = "full", errors: dict | None = None,
             tolerance: tuple[float, float] | None = None,
             noise: tuple[float, float] = (50e-6, np.deg2rad(0.01)), orientation: bool = True,
             position: bool = True,
             base: pin.SE3 | None = None, marker_placements: dict | None = None,
             q: np.ndarray | None = None, seed: int = 0, draw: str = "normal") -> Simulation:
    """Simulate measurements.

    Args:
        markers: {k: link}; default: the robot's last link.
        params: error model of the injected truth.
        errors: {parameter name: value} to inject; unnamed parameters are zero. Default:
            random: ``draw="normal"`` with standard deviation ``tolerance`` (length [m], angle
            [rad]) or ``draw="uniform"`` within +-tolerance. Without ``tolerance``: each
            parameter's declared tolerance (``<kincal:parameter tolerance>``, the physical
            model) or 1 mm / 0.1 deg.
        noise: measurement noise sigmas (position [m], orientation [rad]).
        orientation: measure marker orientation too (pose) or position only.
        position: measure marker positions; False with ``orientation``: an orientation-only
            sensor (attitude sensor).
        base, marker_placements: true frames; default random (base ~1.5 m away, markers
            ~0.1 m from their link).
        q: (n, J) joint readings; default uniform within joint limits.
    """
    rng = np.random.default_rng(seed)
    if markers is None:
        markers = {1: robot.model.frames[-1].name}
    names = robot.reading_names
    if q is None:
        q = (sample_closed_configurations if robot.loops else sample_configurations)(
            robot, n_poses, rng)
    dummy = Measurements.placeholder(names, q, markers, orientation=orientation,
                                     source="simulation")
    if base is None:
        base = pin.SE3(pin.exp3(rng.normal(size=3)), rng.uniform(-1.5, 1.5, 3))
    if marker_placements is None:
        marker_placements = {k: pin.SE3(pin.exp3(rng.normal(size=3)) if orientation else np.eye(3),
                                        rng.uniform(-0.1, 0.1, 3)) for k in markers}
    prob = build_problem(robot, dummy, params, base=base, markers=marker_placements)
    x = np.zeros(prob.n)
    if draw not in ("normal", "uniform"):
        raise InvalidArgument(f"draw={draw!r}: normal or uniform")
    if errors is None:
        tol = prob.tolerances(tolerance, declared=tolerance is None)
        for i, p in enumerate(prob.parameters[:prob.n_geometric]):
            t = tol[i]
            x[i] = rng.normal(0, t) if draw == "normal" else rng.uniform(-t, t)
            if p.group == "compliance":  # a joint yields, it does not stiffen: c >= 0
                x[i] = abs(x[i])
    else:
        unknown = set(errors) - set(prob.names[:prob.n_geometric])
        if unknown:
            raise KeyError(f"unknown parameter(s) {sorted(unknown)}; valid: {prob.names[:prob.n_geometric]}")
        for i, n in enumerate(prob.names[:prob.n_geometric]):
            x[i] = errors.get(n, 0.0)
    pred = prob.predict(x)
    ms = []
    if not (position or orientation):
        raise InvalidArgument("simulate: measure positions, orientations or both")
    for k, f in sorted(markers.items()):
        p = pred.p[k] + rng.normal(0, noise[0], size=pred.p[k].shape)
        p = p if position else None
        R = None
        if orientation:
            R = np.array([Ri @ pin.exp3(rng.normal(0, noise[1], 3)) for Ri in pred.R[k]])
        ms.append(MarkerData(k, f, p, R))
    meas = Measurements(names, q, ms, source="simulation")
    truth = {n: float(v) for n, v in zip(prob.names[:prob.n_geometric], x)}
    sim = Simulation(meas, truth, params, base, marker_placements, tuple(noise), x)
    return sim


def simulate_contact(robot: Robot, kind: str, n_poses: int = 100, link: str | None = None,
                     marker: int = 1, params: str = "full", errors: dict | None = None,
                     tolerance: tuple[float, float] | None = None, noise: float = 30e-6,
                     tool: np.ndarray | None = None, n_targets: int = 1, seed: int = 0,
                     draw: str = "normal") -> Simulation:
    """Simulated tool-point measurements (``kind``: "plane", "point" or "distance").

    The true robot is the nominal one with geometric errors of ``params`` (drawn as in
    ``simulate``), a tool point ``tool`` on ``link`` (default random, ~0.1 m), and
    ``n_targets`` targets. Configurations: uniform within the limits, then for a plane or a
    point moved by Newton steps on the true model until the tool point touches its target
    (a plane: signed distance = noise; a point: tool point = point + noise (3)); for a
    distance, as drawn, with the measured distance = true distance + noise. ``noise`` [m].
    """
    from .measurements.kinds import KINDS, TOOL_KINDS
    if kind not in TOOL_KINDS:
        raise InvalidArgument(f"kind={kind!r}: one of {', '.join(TOOL_KINDS)}")
    if robot.loops:
        raise InvalidArgument("simulate_contact: serial robots")
    rng = np.random.default_rng(seed)
    link = link or robot.model.frames[-1].name
    names = robot.reading_names
    q0 = sample_configurations(robot, max(n_poses, 1), rng)
    dummy = Measurements.placeholder(names, q0, {marker: link}, orientation=False,
                                     source="simulation")
    prob = build_problem(robot, dummy, params, base=pin.SE3.Identity(),
                         markers={marker: pin.SE3.Identity()})
    x = np.zeros(prob.n)
    if errors is None:
        tol = prob.tolerances(tolerance, declared=tolerance is None)
        for i in range(prob.n_geometric):
            x[i] = rng.normal(0, tol[i]) if draw == "normal" else rng.uniform(-tol[i], tol[i])
    else:
        for i, nm in enumerate(prob.names[:prob.n_geometric]):
            x[i] = errors.get(nm, 0.0)
    model, dv = prob.model_at(x)
    tool = rng.uniform(-0.1, 0.1, 3) if tool is None else np.asarray(tool, float)
    f0 = robot.frame_id(link)
    fr = model.frames[f0]
    fid = model.addFrame(pin.Frame("kincal_sim_tool", fr.parentJoint, f0,
                                   fr.placement * pin.SE3(np.eye(3), tool), pin.FrameType.OP_FRAME))
    data = model.createData()
    lo, hi = robot.joint_limits()

    def point(qr):  # tool point and its Jacobian in the readings (world-aligned)
        qc = robot.configuration(qr) + dv if model.nq == model.nv else robot.configuration(qr)
        J = pin.computeFrameJacobian(model, data, qc, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
        return data.oMf[fid].translation.copy(), J[:, [model.joints[model.getJointId(nm)].idx_v
                                                        for nm in names]]

    # the targets: through the tool point at random configurations
    seeds = [point(qr)[0] for qr in sample_configurations(robot, n_targets, rng)]
    if kind == "plane":
        truth_t = []
        for c in seeds:
            nrm = rng.normal(size=3)
            nrm /= np.linalg.norm(nrm)
            truth_t.append(np.concatenate([nrm, [nrm @ c]]))
    elif kind == "point":
        truth_t = seeds
    else:  # a pivot 0.3-0.6 m from a tool point
        truth_t = [c + rng.normal(size=3) * 0.25 for c in seeds]
    ids = np.arange(n_poses) % n_targets
    qs, dist, tries = [], [], 0
    while len(qs) < n_poses and tries < 50 * n_poses:
        tries += 1
        qr = sample_configurations(robot, 1, rng)[0]
        j = int(ids[len(qs)])
        tg = truth_t[j]
        eps = rng.normal(0, noise, 1 if kind == "plane" else 3)
        if kind == "distance":
            p, _ = point(qr)
            qs.append(qr)
            dist.append(np.linalg.norm(p - tg) + eps[0])
            continue
        for _ in range(60):
            p, Jq = point(qr)
            if kind == "plane":
                g, G = np.array([tg[:3] @ p - tg[3] - eps[0]]), tg[:3][None] @ Jq
            else:
                g, G = p - tg - eps, Jq
            if np.abs(g).max() < 1e-13:
                break
            qr = qr - np.linalg.lstsq(G, g, rcond=None)[0]
        if np.abs(g).max() < 1e-12 and np.all((qr > lo) & (qr < hi)):
            qs.append(qr)
    if len(qs) < n_poses:
        raise InvalidArgument(f"simulate_contact: only {len(qs)} of {n_poses} configurations "
                              f"reach the {kind} target(s)")
    m = MarkerData(marker, link, None, None, contact=kind, target=ids,
                   distance=np.array(dist) if kind == "distance" else None)
    meas = Measurements(names, np.array(qs), [m], source="simulation")
    k = KINDS[kind]
    targets = {k.target_name(marker, j): np.asarray(v, float) for j, v in enumerate(truth_t)}
    truth = {nm: float(v) for nm, v in zip(prob.names[:prob.n_geometric], x)}
    return Simulation(meas, truth, params, pin.SE3.Identity(),
                      {marker: pin.SE3(np.eye(3), tool)}, (noise, 0.0), x[:prob.n_geometric],
                      targets)
