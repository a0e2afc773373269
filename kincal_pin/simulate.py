"""Simulated measurements with a known truth, for tests, demos and benchmarks.

A "true" robot = nominal robot + injected geometric errors of one error model, an unknown
sensor-to-base transform and marker placements; measurements = its marker poses at random
joint configurations within the limits, plus Gaussian noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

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


def sample_configurations(robot: Robot, n: int, rng: np.random.Generator,
                          margin: float = 0.05) -> np.ndarray:
    """(n, J) joint readings uniform within the limits (shrunk by ``margin`` of the range)."""
    lo, hi = robot.joint_limits()
    span = hi - lo
    return rng.uniform(lo + margin * span, hi - margin * span, size=(n, len(lo)))


def simulate(robot: Robot, n_poses: int = 100, markers: dict[int, str] | None = None,
             params: str = "full", errors: dict | None = None,
             tolerance: tuple[float, float] = (1e-3, np.deg2rad(0.1)),
             noise: tuple[float, float] = (50e-6, np.deg2rad(0.01)), orientation: bool = True,
             base: pin.SE3 | None = None, marker_placements: dict | None = None,
             q: np.ndarray | None = None, seed: int = 0) -> Simulation:
    """Simulate measurements.

    Args:
        markers: {k: link}; default: the robot's last link.
        params: error model of the injected truth.
        errors: {parameter name: value} to inject; unnamed parameters are zero. Default:
            random, normal with standard deviation ``tolerance`` (length [m], angle [rad]).
        noise: measurement noise sigmas (position [m], orientation [rad]).
        orientation: measure marker orientation too (pose) or position only.
        base, marker_placements: true frames; default random (base ~1.5 m away, markers
            ~0.1 m from their link).
        q: (n, J) joint readings; default uniform within joint limits.
    """
    robot.require_tree("simulate()")  # sampling joints independently would open the loops
    rng = np.random.default_rng(seed)
    if markers is None:
        markers = {1: robot.model.frames[-1].name}
    if q is None:
        q = sample_configurations(robot, n_poses, rng)
    names = robot.joint_names
    dummy = Measurements(names, q, [MarkerData(k, f, np.zeros((len(q), 3)),
                                               np.tile(np.eye(3), (len(q), 1, 1)) if orientation else None)
                                    for k, f in sorted(markers.items())], source="simulation")
    if base is None:
        base = pin.SE3(pin.exp3(rng.normal(size=3)), rng.uniform(-1.5, 1.5, 3))
    if marker_placements is None:
        marker_placements = {k: pin.SE3(pin.exp3(rng.normal(size=3)) if orientation else np.eye(3),
                                        rng.uniform(-0.1, 0.1, 3)) for k in markers}
    prob = build_problem(robot, dummy, params, base=base, markers=marker_placements)
    x = np.zeros(prob.n)
    if errors is None:
        for i, p in enumerate(prob.parameters[:prob.n_geometric]):
            x[i] = rng.normal(0, tolerance[0] if p.unit == "m" else tolerance[1])
    else:
        unknown = set(errors) - set(prob.names[:prob.n_geometric])
        if unknown:
            raise KeyError(f"unknown parameter(s) {sorted(unknown)}; valid: {prob.names[:prob.n_geometric]}")
        for i, n in enumerate(prob.names[:prob.n_geometric]):
            x[i] = errors.get(n, 0.0)
    pred = prob.predict(x)
    ms = []
    for k, f in sorted(markers.items()):
        p = pred.p[k] + rng.normal(0, noise[0], size=pred.p[k].shape)
        R = None
        if orientation:
            R = np.array([Ri @ pin.exp3(rng.normal(0, noise[1], 3)) for Ri in pred.R[k]])
        ms.append(MarkerData(k, f, p, R))
    meas = Measurements(names, q, ms, source="simulation")
    truth = {n: float(v) for n, v in zip(prob.names[:prob.n_geometric], x)}
    sim = Simulation(meas, truth, params, base, marker_placements, tuple(noise), x)
    return sim
