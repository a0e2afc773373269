"""Measurements: joint readings plus, per marker, a measured position (and orientation).

Everything inside is SI: joint readings [rad] (prismatic [m]), positions [m] in the
sensor frame, orientations as rotation matrices (given as roll-pitch-yaw [rad]). Values are
checked where the object is made; errors name the source, row and column.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ..errors import MeasurementError, ModelError, UnknownJoint
from ..robot import Robot


#: the largest magnitude a joint reading or a measured coordinate may have [m, rad]: far
#: beyond any robot or sensor; larger values are refused where they are read
MAGNITUDE_BOUND = 1e6


class KincalWarning(UserWarning):
    """Suspicious but usable input (values that look like degrees or millimetres)."""


@dataclass
class MarkerData:
    """One marker's measurements.

    Attributes:
        index: the k of the CSV columns ``x{k}, y{k}, z{k}, phix{k}, ...``.
        frame: the link or frame of the robot that carries the marker.
        position: (N, 3) measured positions in the sensor frame [m], or None (an
            orientation-only sensor: an attitude sensor, an inclinometer pair).
        rotation: (N, 3, 3) measured orientations, or None (position-only sensor).
    """

    index: int
    frame: str
    position: np.ndarray | None
    rotation: np.ndarray | None = None

    @property
    def has_orientation(self) -> bool:
        return self.rotation is not None

    @property
    def has_position(self) -> bool:
        return self.position is not None

    @property
    def kind(self) -> str:
        """"pose", "position" or "orientation"."""
        return "pose" if self.has_position and self.has_orientation else \
            "position" if self.has_position else "orientation"


@dataclass
class Measurements:
    """A set of N measured poses.

    Attributes:
        joint_names: names of the joint columns, as in the URDF.
        q: (N, len(joint_names)) joint readings [rad, or m for prismatic joints].
        markers: the markers, one entry per marker index.
        source: file name (or "arrays") for error messages.
        rows: CSV row numbers (header = row 1) of each pose, for messages.
        notes: things said about the input (ignored columns, defaults used).
    """

    joint_names: list[str]
    q: np.ndarray
    markers: list[MarkerData]
    source: str = "arrays"
    rows: np.ndarray | None = None
    notes: list[str] = field(default_factory=list)
    #: the rows are in acquisition order (the file has a time column): neighbouring poses are
    #: not independent, so cross-validation holds out contiguous blocks
    ordered: bool = False
    #: a point mass [kg] carried at the origin of the (first) marker's link while measuring
    #: (a tool, a target): the compliance model adds its weight to the gravity torques
    payload_kg: float = 0.0
    #: derived data that depends on these measurements only (nominal link poses), per robot
    cache: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
        self.q = np.atleast_2d(np.asarray(self.q, dtype=float))
        n = len(self.q)
        if self.q.shape[1] != len(self.joint_names):
            raise MeasurementError(f"q has {self.q.shape[1]} columns for "
                                   f"{len(self.joint_names)} joint names", source=self.source)
        if self.rows is None:
            self.rows = np.arange(2, n + 2)
        if not self.markers:
            raise MeasurementError("no marker measurements", source=self.source)
        if not (np.isfinite(self.payload_kg) and self.payload_kg >= 0):
            raise MeasurementError(f"payload {self.payload_kg!r} kg: a mass >= 0 is needed",
                                   source=self.source)
        for name, col in zip(self.joint_names, self.q.T):
            self._finite(col, name)
        for m in self.markers:
            if m.position is None and m.rotation is None:
                raise MeasurementError(f"marker {m.index}: neither positions nor orientations",
                                       source=self.source)
            if m.position is not None:
                m.position = np.asarray(m.position, dtype=float).reshape(-1, 3)
                if len(m.position) != n:
                    raise MeasurementError(f"marker {m.index}: {len(m.position)} positions for "
                                           f"{n} joint rows", source=self.source)
                for a, col in zip("xyz", m.position.T):
                    self._finite(col, f"{a}{m.index}")
            if m.rotation is not None:
                m.rotation = np.asarray(m.rotation, dtype=float).reshape(-1, 3, 3)
                if len(m.rotation) != n:
                    raise MeasurementError(f"marker {m.index}: {len(m.rotation)} orientations "
                                           f"for {n} joint rows", source=self.source)
            if m.position is not None and np.nanmax(np.abs(m.position)) > 50.0:
                self._warn(f"marker {m.index} positions reach {np.abs(m.position).max():.1f}; "
                           "they look like millimetres, positions are expected in metres")

    def _finite(self, col, name):
        bad = np.flatnonzero(~np.isfinite(col))
        if bad.size:
            raise MeasurementError(f"value {col[bad[0]]!r} is not a finite number",
                                   source=self.source, row=int(self.rows[bad[0]]), column=name)
        if col.size and max(col.max(), -col.min()) > MAGNITUDE_BOUND:
            bad = np.flatnonzero(np.abs(col) > MAGNITUDE_BOUND)
            raise MeasurementError(f"value {col[bad[0]]:.6g} is beyond any physical value "
                                   f"(|value| <= {MAGNITUDE_BOUND:g} [m, rad])",
                                   source=self.source, row=int(self.rows[bad[0]]), column=name)

    def _warn(self, msg):
        self.notes.append(msg)
        warnings.warn(f"{self.source}: {msg}", KincalWarning, stacklevel=3)

    def __len__(self) -> int:
        return len(self.q)

    @property
    def equations_per_pose(self) -> int:
        return sum(3 * m.has_position + 3 * m.has_orientation for m in self.markers)

    @classmethod
    def placeholder(cls, joint_names, q, markers: dict, position: bool = True,
                    orientation: bool = True, source: str = "arrays") -> "Measurements":
        """Configurations ``q`` with markers {k: link} whose measured values are zeros and
        identities: the structure a problem needs to predict, plan or simulate, before any
        value is measured."""
        n = len(q)
        return cls(list(joint_names), np.asarray(q, float),
                   [MarkerData(k, f, np.zeros((n, 3)) if position else None,
                               np.tile(np.eye(3), (n, 1, 1)) if orientation else None)
                    for k, f in sorted(markers.items())], source=source)

    def subset(self, idx) -> "Measurements":
        idx = np.asarray(idx)
        return Measurements(
            self.joint_names, self.q[idx],
            [MarkerData(m.index, m.frame, None if m.position is None else m.position[idx],
                        None if m.rotation is None else m.rotation[idx]) for m in self.markers],
            source=self.source, rows=self.rows[idx], notes=list(self.notes), ordered=self.ordered,
            payload_kg=self.payload_kg)

    def bind(self, robot: Robot) -> np.ndarray:
        """(N, nq) Pinocchio configurations of ``robot`` for these readings (read-only: one
        array per robot model, shared by every problem on these measurements).

        Joints the robot has but the data lacks are set to zero, with a note, unless a marker
        depends on them (then UnknownJoint-style error listing the missing ones).
        """
        key = ("bind", id(robot.model))
        hit = self.cache.get(key)
        if hit is None or hit[0] is not robot.model:  # the model kept: its id stays its own
            q = self._bind(robot)
            q.flags.writeable = False
            hit = self.cache[key] = (robot.model, q)
        return hit[1]

    def _bind(self, robot: Robot) -> np.ndarray:
        if robot.loops:
            return self._bind_closed(robot)
        names = robot.joint_names
        for m in self.markers:
            robot.check_chain(m.frame)  # raises UnknownFrame, or ModelError for multi-dof joints
        for n in self.joint_names:
            if n not in names:
                raise UnknownJoint(n, names, where=f"{self.source}, column {n!r}")
        needed = set()
        for m in self.markers:
            needed |= {robot.model.names[j] for j in robot.chain_joints(m.frame)
                       if robot.model.joints[j].nv == 1}
        missing = [n for n in names if n in needed and n not in self.joint_names]
        if missing:
            raise MeasurementError(
                f"missing joint column(s) {', '.join(missing)}, needed by the marker link(s); "
                f"the robot's joints are: {', '.join(names)}", source=self.source)
        absent = [n for n in names if n not in self.joint_names]
        if absent and not any("set to zero" in s for s in self.notes):
            self.notes.append(f"joint(s) {', '.join(absent)} not in the data (no marker depends "
                              "on them): set to zero")
        col = {n: i for i, n in enumerate(self.joint_names)}
        angles = np.zeros((len(self), len(names)))
        for k, n in enumerate(names):
            if n in col:
                angles[:, k] = self.q[:, col[n]]
        self._check_units(robot, angles)
        if robot.model.nq == robot.model.nv == len(names):
            return angles
        if robot.model.nv != len(names):
            multi = [robot.model.names[j] for j in range(1, robot.model.njoints)
                     if robot.model.joints[j].nv > 1]
            raise ModelError(f"joint(s) {', '.join(multi)} of {robot.name} have several degrees "
                             "of freedom (floating, planar, spherical): kincal_pin reads one "
                             "value per joint; model them as chains of 1-dof joints or fix them")
        return np.array([robot.configuration(a) for a in angles])

    def _bind_closed(self, robot: Robot) -> np.ndarray:
        """A closed-loop robot's readings are its actuated joints only: (N, nq) reference
        configurations with the actuated values set (the loops are closed by the problem)."""
        act = list(robot.loops.actuated)
        for m in self.markers:
            robot.frame_id(m.frame)
        passive = [n for n in self.joint_names if n not in act and n in robot.joint_names]
        if passive:
            raise MeasurementError(
                f"column(s) {', '.join(passive)} are passive joints of the closed-loop robot "
                f"{robot.name}: the data carry the actuated joints only ({', '.join(act)})",
                source=self.source, column=passive[0])
        for n in self.joint_names:
            if n not in act:
                raise UnknownJoint(n, act, where=f"{self.source}, column {n!r}")
        missing = [a for a in act if a not in self.joint_names]
        if missing:
            raise MeasurementError(f"missing actuated joint column(s) {', '.join(missing)}; the "
                                   f"robot's actuated joints are: {', '.join(act)}",
                                   source=self.source)
        q = np.tile(robot.reference_configuration(), (len(self), 1))
        model = robot.model
        for k, n in enumerate(self.joint_names):
            q[:, model.joints[model.getJointId(n)].idx_q] = self.q[:, k]
        return q

    def _check_units(self, robot: Robot, angles: np.ndarray) -> None:
        for k, n in enumerate(robot.joint_names):
            if n not in self.joint_names:
                continue
            if robot.is_prismatic(robot.model.getJointId(n)):
                continue
            big = np.abs(angles[:, k]).max()
            if big > 2 * np.pi + 0.1 and not any(f"column {n!r}" in s for s in self.notes):
                self._warn(f"column {n!r} reaches {big:.1f}: it looks like degrees; joint "
                           "readings are expected in radians")


def rpy_to_matrices(rpy: np.ndarray) -> np.ndarray:
    """(N, 3) roll-pitch-yaw [rad] to (N, 3, 3), R = Rz(yaw) Ry(pitch) Rx(roll) (vectorized)."""
    rpy = np.asarray(rpy, float).reshape(-1, 3)
    cr, cp, cy = np.cos(rpy).T
    sr, sp, sy = np.sin(rpy).T
    R = np.empty((len(rpy), 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 0, 2] = cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr
    R[:, 1, 0], R[:, 1, 1], R[:, 1, 2] = sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr
    R[:, 2, 0], R[:, 2, 1], R[:, 2, 2] = -sp, cp * sr, cp * cr
    return R


def matrices_to_rpy(R: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations to (N, 3) roll-pitch-yaw [rad] (pitch in [-pi/2, pi/2]); the
    inverse of ``rpy_to_matrices``. Pinocchio's ``matrixToRpy`` where the pitch is +-90 deg."""
    R = np.asarray(R, float).reshape(-1, 3, 3)
    out = np.empty((len(R), 3))
    out[:, 1] = np.arctan2(-R[:, 2, 0], np.hypot(R[:, 0, 0], R[:, 1, 0]))
    out[:, 2] = np.arctan2(R[:, 1, 0], R[:, 0, 0])
    out[:, 0] = np.arctan2(R[:, 2, 1], R[:, 2, 2])
    lock = np.hypot(R[:, 0, 0], R[:, 1, 0]) < 1e-9
    for i in np.flatnonzero(lock):
        out[i] = pin.rpy.matrixToRpy(R[i])
    return out


def from_arrays(joint_names, q, markers: dict) -> Measurements:
    """Measurements from numpy arrays, no CSV needed.

    Args:
        joint_names: joint names as in the URDF, one per column of ``q``.
        q: (N, J) joint readings [rad].
        markers: ``{k: {"frame": link, "position": (N, 3) [m] (optional: an
            orientation-only sensor), "rpy": (N, 3) [rad] (optional) or "rotation": (N, 3, 3)}}``.
    """
    ms = []
    for k, spec in sorted(markers.items()):
        rot = spec.get("rotation")
        if rot is None and spec.get("rpy") is not None:
            rot = rpy_to_matrices(spec["rpy"])
        pos = spec.get("position")
        ms.append(MarkerData(int(k), spec["frame"], None if pos is None else np.asarray(pos), rot))
    return Measurements(list(joint_names), q, ms)
