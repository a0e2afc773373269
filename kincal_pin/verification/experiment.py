"""The confirmatory experiment, simulated end to end (seed 004 section 4, ISO 9283):

1. a true robot: the nominal one with injected errors of an error model, a base in the
   sensor frame and a marker placement (``simulate``);
2. its calibration on measured poses (``calibrate``);
3. new targets (tool poses of the true robot, or given ones) compensated on the calibrated
   model (``compensate``), and the nominal model's commands for the same targets;
4. the true robot moved to both sets of commands, each reached ``repeats`` times (joint
   repeatability) and measured with noise (``simulate_attained``);
5. commanded against attained, before (nominal commands) and after (compensated), ISO 9283
   AP / RP and seed 004's Table III / IV figures (``verify``).

The floor the compensated commands can reach: per target the calibration's remaining
uncertainty at the command (compensate's predicted standard error, the covariance through
the pose's parameter sensitivity) and the measurement noise of the mean of ``repeats``
measurements, ``floor_p = sqrt(mean(se_p^2) + 3 sigma_p^2 / repeats)`` for AP_p's RMS (three
axes of noise sigma_p), likewise for the angle; the joints' repeatability is not in it (run
with ``repeatability=(0, 0)`` to compare with the floor alone).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import InvalidArgument
from .attained import PoseTable
from .verify import Verification, verify


@dataclass
class Experiment:
    """A simulated confirmatory experiment's data and figures.

    Attributes:
        truth: the true robot (``Simulation``: injected errors, base, marker, noise) and its
            calibration measurements. result: the calibration (``CalibrationResult``).
        compensation: the commands (``Compensation``; ``nominal_q``: the "before" ones).
        targets, before, after: the commanded poses and the attained ones (``PoseTable``).
        verification: the figures (``Verification``).
        floor: {"position_m", "angle_rad"}: the RMS of AP_p / AP_c the compensated commands
            can reach (module docstring). settings: what was simulated.
    """

    truth: object
    result: object
    compensation: object
    targets: PoseTable
    before: PoseTable
    after: PoseTable
    verification: Verification
    floor: dict
    settings: dict = field(default_factory=dict)

    def ap_rms(self, which: str = "after") -> tuple[float, float]:
        """(RMS over the targets of AP_p [m], of the orientation's AP [rad])."""
        acc = getattr(self.verification, which)
        p = np.sqrt(np.mean([f.ap_p ** 2 for f in acc.poses]))
        a = [np.sum(np.square(f.mean_error_rot)) for f in acc.poses
             if f.mean_error_rot is not None]
        return float(p), float(np.sqrt(np.mean(a))) if a else float("nan")

    def summary(self) -> str:
        s = self.settings
        (bp, ba), (ap, aa) = self.ap_rms("before"), self.ap_rms("after")
        fp, fa = self.floor["position_m"], self.floor["angle_rad"]
        L = [f"confirmatory experiment on {s['robot']}: {s['n_calibration']} calibration poses "
             f"({s['params']!r} errors, calibrated as {s['calibrate_params']!r}), "
             f"{s['n_targets']} targets x {s['repeats']} repeats; noise {1e3 * s['noise'][0]:g} mm"
             f" / {np.rad2deg(s['noise'][1]):g} deg, joint repeatability "
             f"{np.rad2deg(s['repeatability'][0]):g} deg / {1e3 * s['repeatability'][1]:g} mm",
             f"  AP_p RMS: before {1e3 * bp:.4f} mm, after {1e3 * ap:.4f} mm, floor "
             f"{1e3 * fp:.4f} mm (after / floor {ap / fp:.2f}; before / after {bp / ap:.1f})"]
        if np.isfinite(aa):
            L.append(f"  orientation AP RMS: before {np.rad2deg(ba):.4f} deg, after "
                     f"{np.rad2deg(aa):.4f} deg, floor {np.rad2deg(fa):.4f} deg")
        return "\n".join(L)


def _rpy(R):
    from ..rotations import matrix_to_rpy
    return None if R is None else matrix_to_rpy(R)


#: the default measurement noise: position [m], orientation [rad] per axis
NOISE = (50e-6, float(np.deg2rad(0.01)))
#: the default joint repeatability: revolute [rad], prismatic [m]
REPEATABILITY = (float(np.deg2rad(0.002)), 5e-6)


def confirmatory_experiment(robot, n_calibration: int = 60, targets=100, link: str | None = None,
                            params: str = "full", calibrate_params: str | None = None,
                            errors: dict | None = None, tolerance=None, draw: str = "normal",
                            noise=NOISE, repeats: int = 5,
                            repeatability=REPEATABILITY,
                            target_orientation: bool | None = None, frame: str = "sensor",
                            base=None, marker_placement=None, known_frames: bool = False,
                            seed_jitter: float = 0.05, seed: int = 0) -> Experiment:
    """Simulate the confirmatory experiment (module docstring) on ``robot``.

    Args:
        n_calibration: poses measured for the calibration.
        targets: a number of targets (the true robot's tool poses at random readings,
            ``robot.kinematics.sample``, each seeded ``seed_jitter`` [rad, m] from its true
            readings), or a ``compensation.Targets`` (in ``frame``).
        link: the marker's link (default: the registry's first marker, else the last frame).
        params: the injected errors' model; ``errors`` {name: value} replaces the drawn ones;
            ``tolerance``, ``draw``: as ``simulate``.
        calibrate_params: the model identified (default ``params``).
        noise: measurement noise (position [m], orientation [rad]) per axis.
        repeats: measurements per commanded pose; repeatability: each joint's spread about
            its command (revolute [rad], prismatic [m]).
        target_orientation: command poses (True) or positions (False); default poses when
            the robot has six readings or more (fewer do not reach every 6-D pose).
        frame: the targets' frame, "sensor" or "base" (the robot's).
        base, marker_placement: the true frames (default random, as ``simulate``);
            ``known_frames``: the calibration is given them (fixed, not estimated).
    """
    from ..calibrate import calibrate
    from ..compensation import Targets, compensate
    from ..registry import REGISTRY
    from ..simulate import simulate, simulate_attained

    if link is None:
        entry = REGISTRY.get(robot.name)
        link = entry.markers[0] if entry and entry.markers else robot.model.frames[-1].name
    names = robot.reading_names
    if target_orientation is None:
        target_orientation = len(names) >= 6
    kw = dict(errors=errors, base=base,
              marker_placements=None if marker_placement is None else {1: marker_placement})
    truth = simulate(robot, n_calibration, {1: link}, params=params, tolerance=tolerance,
                     draw=draw, noise=noise, seed=seed, **{k: v for k, v in kw.items()
                                                           if v is not None})
    ckw = {}
    if known_frames:
        ckw = dict(known_base=truth.base, known_markers={1: truth.markers[1]})
    result = calibrate(robot, truth.measurements, params=calibrate_params or params, **ckw)
    rng = np.random.default_rng(seed + 7919)
    if isinstance(targets, (int, np.integer)):
        if targets < 1:
            raise InvalidArgument(f"targets={targets}: at least one")
        qt = robot.kinematics.sample(int(targets), rng)
        exact = simulate_attained(robot, qt, truth, repeats=1, repeatability=(0.0, 0.0),
                                  noise=(0.0, 0.0), orientation=True, seed=seed)
        p, R = exact.position, None
        if target_orientation:
            from ..rotations import rpy_to_matrix
            R = rpy_to_matrix(exact.rpy)
        if frame == "base":
            Bi = truth.base.inverse()
            p = p @ Bi.rotation.T + Bi.translation
            R = None if R is None else Bi.rotation @ R
        targets = Targets(p, R, qt + rng.normal(0, seed_jitter, qt.shape),
                          ids=[f"T{i + 1}" for i in range(len(qt))])
    elif not isinstance(targets, Targets):
        raise InvalidArgument("targets: a number of targets or a compensation.Targets")
    comp = compensate(result, targets, frame=frame)
    ids = [targets.id_of(i) for i in range(len(targets))]
    att = dict(repeats=repeats, repeatability=repeatability, noise=noise,
               orientation=targets.R is not None)
    after = simulate_attained(robot, comp.q, truth, ids, seed=seed + 1, **att)
    before = simulate_attained(robot, comp.nominal_q, truth, ids, seed=seed + 2, **att)
    table = PoseTable("targets", ids, targets.p, _rpy(targets.R), robot=robot.name)
    v = verify(result, table, after, before, frame=frame, source="simulation")
    pp, pa = comp.predicted_position, comp.predicted_angle
    floor = {"position_m": float(np.sqrt(np.mean(pp ** 2) + 3 * noise[0] ** 2 / repeats)),
             "angle_rad": float(np.sqrt(np.nanmean(pa ** 2) + 3 * noise[1] ** 2 / repeats))
             if targets.R is not None and np.isfinite(pa).any() else float("nan")}
    settings = dict(robot=robot.name, link=link, n_calibration=n_calibration,
                    n_targets=len(targets), params=params,
                    calibrate_params=calibrate_params or params, noise=tuple(noise),
                    repeats=repeats, repeatability=tuple(repeatability), frame=frame,
                    seed=seed, orientation=targets.R is not None)
    return Experiment(truth, result, comp, table, before, after, v, floor, settings)
