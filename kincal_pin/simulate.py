"""Simulated measurements with a known truth, for tests, demos and benchmarks.

A "true" robot = nominal robot + injected geometric errors of one error model, an unknown
sensor-to-base transform and marker placements; measurements = its marker poses at random
joint configurations within the limits, plus Gaussian noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .errors import InvalidArgument, KincalError, LoopNotClosed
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
    """(n, J) joint readings uniform within the limits (shrunk by ``margin`` of the range):
    a tree's sampling (``kinematics.serial.SerialKinematics.sample``)."""
    from .kinematics.serial import SerialKinematics
    return SerialKinematics(robot).sample(n, rng, margin)


def sample_closed_configurations(robot: Robot, n: int, rng: np.random.Generator,
                                 margin: float = 0.05, min_singularity: float = 0.05,
                                 max_tries: int = 50, refused: dict | None = None) -> np.ndarray:
    """(n, n_actuated) actuated values of a closed-loop robot where its loops close on the
    reference branch clear of singularities (``kinematics.closed_loop.sample_closed``).
    ``robot.kinematics.sample`` samples any robot."""
    from .kinematics.closed_loop import sample_closed
    return sample_closed(robot, n, rng, margin, min_singularity, max_tries, refused)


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
        q = robot.kinematics.sample(n_poses, rng)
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
        for i, par in enumerate(prob.parameters[:prob.n_geometric]):
            t = tol[i]
            x[i] = rng.normal(0, t) if draw == "normal" else rng.uniform(-t, t)
            if par.group == "compliance":  # a joint yields, it does not stiffen: c >= 0
                x[i] = abs(x[i])
    else:
        unknown = set(errors) - set(prob.names[:prob.n_geometric])
        if unknown:
            raise KeyError(f"unknown parameter(s) {sorted(unknown)}; "
                           f"valid: {prob.names[:prob.n_geometric]}")
        for i, n in enumerate(prob.names[:prob.n_geometric]):
            x[i] = errors.get(n, 0.0)
    try:
        pred = prob.predict(x)
    except LoopNotClosed as exc:  # the drawn truth's loops, at one of the poses
        raise exc.at("simulation", *_truth_hints(prob, params, errors, tolerance, draw,
                                                 len(q))) from None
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
    truth = {n: float(v) for n, v in zip(prob.names[:prob.n_geometric], x, strict=False)}
    sim = Simulation(meas, truth, params, base, marker_placements, tuple(noise), x)
    return sim


def drawn_tolerance(prob, tolerance: tuple[float, float] | None = None) -> str:
    """The tolerance ``simulate`` draws the errors of ``prob``'s geometric parameters with,
    as words: "1 mm / 0.1 deg" (lengths / angles), "up to" where they differ by parameter."""
    tol = prob.tolerances(tolerance, declared=tolerance is None)
    units = [p.unit for p in prob.parameters[:prob.n_geometric]]
    parts = []
    for unit, scale, label in (("m", 1e3, "mm"), ("rad", np.rad2deg(1.0), "deg")):
        t = [v for v, u in zip(tol, units, strict=True) if u == unit]
        if t:
            parts.append(f"{'up to ' if max(t) > min(t) else ''}{scale * max(t):.3g} {label}")
    return " / ".join(parts)


def _truth_hints(prob, params: str, errors, tolerance, draw: str, n: int) -> tuple:
    """(None, hint, CLI hint) when the drawn truth's loops do not close at a pose
    (``simulate``; the row stays the one the closure named)."""
    if errors is not None:
        hint = (f"the true robot of the errors given ({params} model) does not close its "
                f"loops at this one of the {n} poses: give smaller errors")
        return None, hint, hint
    spread = "standard deviation" if draw == "normal" else "half-range"
    cause = (f"the true robot drawn ({params} model, errors of {spread} "
             f"{drawn_tolerance(prob, tolerance)} on each of its {prob.n_geometric} "
             "parameters) does not close its loops there; draw errors its loops survive: ")
    return (None, cause + "params='physical' (the parameters and tolerances the robot "
            "declares) or a smaller tolerance=(length [m], angle [rad])",
            cause + "--params physical (the parameters and tolerances the robot declares) "
            "or a smaller --tolerance-mm / --tolerance-deg")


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
    from .measurements.kind import ToolPointKind
    from .measurements.kinds import KINDS, TOOL_KINDS
    if kind not in TOOL_KINDS:
        raise InvalidArgument(f"kind={kind!r}: one of {', '.join(TOOL_KINDS)}")
    robot.kinematics.require_serial("simulate_contact")
    rng = np.random.default_rng(seed)
    link = link or robot.model.frames[-1].name
    names = robot.reading_names
    q0 = robot.kinematics.sample(max(n_poses, 1), rng)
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
    seeds = [point(qr)[0] for qr in robot.kinematics.sample(n_targets, rng)]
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
    qs: list[np.ndarray] = []
    dist: list[float] = []
    tries = 0
    while len(qs) < n_poses and tries < 50 * n_poses:
        tries += 1
        qr = robot.kinematics.sample(1, rng)[0]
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
    assert isinstance(k, ToolPointKind)  # kind is checked above: plane, point or distance
    targets = {k.target_name(marker, j): np.asarray(v, float) for j, v in enumerate(truth_t)}
    truth = {nm: float(v) for nm, v in zip(prob.names[:prob.n_geometric], x, strict=False)}
    return Simulation(meas, truth, params, pin.SE3.Identity(),
                      {marker: pin.SE3(np.eye(3), tool)}, (noise, 0.0), x[:prob.n_geometric],
                      targets)


def truth_dict(sim: Simulation) -> dict:
    """The truth of a simulation as ``kincal simulate --truth`` writes it (JSON-ready)."""
    from .result import se3_dict
    return {"params": sim.params, "errors": sim.truth, "base_in_sensor": se3_dict(sim.base),
            "marker_on_link": {str(k): se3_dict(v) for k, v in sim.markers.items()},
            "noise": {"position_m": sim.noise[0], "orientation_rad": sim.noise[1]}}


def load_truth(path, robot: Robot, markers: dict[int, str]) -> Simulation:
    """The truth a ``kincal simulate --truth`` file holds (params, errors, base in the sensor
    frame, marker placements), checked against ``robot`` and ``markers`` {k: link}: an error
    the model of ``robot`` does not have, a marker without placement, a malformed entry each
    raise one InvalidArgument naming the file and the key. The measurements are empty."""
    import json

    from .io.files import InputFileError, read_input_bytes
    src = str(path)
    try:
        d = json.loads(read_input_bytes(path, "truth file", 10**8).decode("utf-8"))
    except InputFileError as exc:
        raise InvalidArgument(str(exc)) from None
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise InvalidArgument(f"{src}: not a truth file (JSON of kincal simulate --truth): "
                              f"{type(exc).__name__}") from None

    def need(obj, key, kind, where):
        if not isinstance(obj, dict) or key not in obj or not isinstance(obj[key], kind):
            raise InvalidArgument(f"{src}: key {where!r}: missing or not a {kind.__name__}")
        return obj[key]

    def number(v, where):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
            raise InvalidArgument(f"{src}: key {where!r}: not a finite number")
        return float(v)

    def se3(v, where):
        rows = need(v, "matrix", list, where + ".matrix")
        if len(rows) != 4 or not all(isinstance(r, list) and len(r) == 4 for r in rows):
            raise InvalidArgument(f"{src}: key {where + '.matrix'!r}: not a 4x4 matrix")
        H = np.array([[number(x, where + ".matrix") for x in r] for r in rows])
        if not np.allclose(H[:3, :3] @ H[:3, :3].T, np.eye(3), atol=1e-6) or \
                abs(np.linalg.det(H[:3, :3]) - 1) > 1e-6 or \
                not np.allclose(H[3], [0, 0, 0, 1]):
            raise InvalidArgument(f"{src}: key {where + '.matrix'!r}: not a rigid transform")
        U, _, Vt = np.linalg.svd(H[:3, :3])  # the nearest rotation (JSON rounds)
        return pin.SE3(U @ Vt, H[:3, 3])

    params = need(d, "params", str, "params")
    errors = need(d, "errors", dict, "errors")
    for k, v in errors.items():
        number(v, f"errors.{k}")
    base = se3(need(d, "base_in_sensor", dict, "base_in_sensor"), "base_in_sensor")
    mk = need(d, "marker_on_link", dict, "marker_on_link")
    placements = {}
    for k in markers:
        placements[k] = se3(need(mk, str(k), dict, f"marker_on_link.{k}"), f"marker_on_link.{k}")
    noise = d.get("noise") or {}
    if not isinstance(noise, dict):
        raise InvalidArgument(f"{src}: key 'noise': not an object")
    noise = {k: number(noise.get(k, 0.0), f"noise.{k}")
             for k in ("position_m", "orientation_rad")}
    sim = Simulation(Measurements.placeholder(robot.reading_names,  # (no values: the frames)
                                              np.zeros((1, len(robot.reading_names))),
                                              markers, source=src),
                     {k: float(v) for k, v in errors.items()}, params, base, placements,
                     (noise["position_m"], noise["orientation_rad"]),
                     np.array([float(v) for v in errors.values()]))
    from .parameters import models
    if params not in models.names(geometric=True):
        raise InvalidArgument(f"{src}: key 'params': {params!r} is not an error model "
                              f"({', '.join(models.names(geometric=True))})")
    return sim


def simulate_attained(robot: Robot, commands: np.ndarray, truth: Simulation,
                      pose: list | None = None, repeats: int = 5,
                      repeatability: tuple[float, float] = (np.deg2rad(0.002), 5e-6),
                      noise: tuple[float, float] | None = None, orientation: bool = True,
                      marker: int | None = None, seed: int = 0):
    """The confirmatory experiment, simulated: the true robot (``truth``: the injected errors
    of ``truth.params``, its base in the sensor frame and marker placement) moved to each
    row of ``commands`` (N, J) [rad, m] (the joint readings: actuator strokes of a
    closed-loop robot) ``repeats`` times, and its tool (marker) pose measured each time.

    The model of a repeat: each joint reaches its command within N(0, sigma) (joint-level
    repeatability; ``repeatability`` = (sigma of a revolute joint [rad], of a prismatic one
    [m]), independent per joint and repeat), then the marker pose is measured with
    Gaussian noise (``noise`` = (position [m] per axis, orientation [rad] per axis of a
    rotation vector); default the truth's own noise). A closed-loop robot's loops close at
    the reached strokes (``robot.kinematics``).

    Returns:
        a ``verification.PoseTable``: per row the pose id (``pose``, default 1..N), the
        repeat's number, the measured position [m] and roll-pitch-yaw [rad] in the sensor
        frame, and the commands [rad, m] (as commanded, not as reached).
    """
    from .rotations import matrix_to_rpy
    from .verification.attained import PoseTable
    commands = np.asarray(commands, float)
    names = robot.reading_names
    if commands.ndim != 2 or commands.shape[1] != len(names):
        raise InvalidArgument(f"simulate_attained: commands of shape {commands.shape} for the "
                              f"{len(names)} readings {', '.join(names)}")
    if not (isinstance(repeats, (int, np.integer)) and repeats >= 1):
        raise InvalidArgument(f"repeats={repeats!r}: a whole number >= 1")
    pose = [str(i + 1) for i in range(len(commands))] if pose is None else [str(p) for p in pose]
    if len(pose) != len(commands):
        raise InvalidArgument(f"simulate_attained: {len(pose)} pose ids for {len(commands)} rows")
    marker = min(truth.markers) if marker is None else marker
    frame = next((m.frame for m in truth.measurements.markers if m.index == marker), None)
    if frame is None:
        raise InvalidArgument(f"simulate_attained: marker {marker} is not in the truth "
                              f"(markers {sorted(truth.markers)})")
    noise = truth.noise if noise is None else noise
    _, reached = robot.kinematics.close(commands)  # (a tree reaches every command)
    if not reached.all():
        i = int(np.flatnonzero(~reached)[0])
        raise InvalidArgument(f"simulate_attained: pose {pose[i]!r}: the robot's loops do not "
                              f"close at its commands {np.round(commands[i], 6).tolist()}: "
                              "not a pose it can reach")
    rng = np.random.default_rng(seed)
    prismatic = np.array([robot.is_prismatic(robot.joint_id(n)) for n in names])
    sigma = np.where(prismatic, repeatability[1], repeatability[0])
    q_cmd = np.repeat(commands, repeats, axis=0)
    q = q_cmd + rng.normal(size=q_cmd.shape) * sigma
    dummy = Measurements.placeholder(names, q, {marker: frame}, orientation=orientation,
                                     source="simulation")
    prob = build_problem(robot, dummy, truth.params, base=truth.base,
                         markers={marker: truth.markers[marker]})
    x = np.zeros(prob.n)
    geometric = prob.names[:prob.n_geometric]
    unknown = sorted(set(truth.truth) - set(geometric))
    if unknown:
        raise InvalidArgument(f"simulate_attained: {unknown[0]!r} is not a parameter of the "
                              f"{truth.params!r} model of {robot.name}")
    for i, nm in enumerate(geometric):
        x[i] = truth.truth.get(nm, 0.0)
    try:
        pred = prob.predict(x)
    except KincalError as exc:  # the true robot's loops, at a command and its spread
        def fails(i):
            sub = build_problem(robot, dummy.subset(np.arange(i * repeats, (i + 1) * repeats)),
                                truth.params, base=truth.base,
                                markers={marker: truth.markers[marker]})
            try:
                sub.predict(x)
            except KincalError:
                return True
            return False
        bad = next((pose[i] for i in range(len(pose)) if fails(i)), "?")
        detail = (f"loop(s) {', '.join(exc.loops)} do not close" if isinstance(exc, LoopNotClosed)
                  else str(exc).split(": ", 1)[0])
        raise InvalidArgument(f"simulate_attained: pose {bad!r}: the true robot does not "
                              f"reach its commands ({detail})") from None
    p = pred.p[marker] + rng.normal(0, noise[0], size=pred.p[marker].shape)
    rpy = None
    if orientation:
        R = pred.R[marker] @ np.array([pin.exp3(w) for w in rng.normal(0, noise[1], (len(q), 3))])
        rpy = matrix_to_rpy(R)
    ids = [pid for pid in pose for _ in range(repeats)]
    return PoseTable("simulation", ids, p, rpy, None, None, list(names), q_cmd,
                     np.tile(np.arange(1, repeats + 1), len(commands)), robot=robot.name)
