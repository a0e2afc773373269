"""Measurements: joint readings plus, per marker, a measured position (and orientation).

Everything inside is SI: joint readings [rad] (prismatic [m]), positions [m] in the
sensor frame, orientations as rotation matrices (given as roll-pitch-yaw [rad]). Values are
checked where the object is made; errors name the source, row and column.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from ..errors import MeasurementError, ModelError, UnknownJoint
from ..robot import Robot
from ..rotations import rpy_to_matrix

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
        contact: a tool-point kind instead of a sensor (``measurements.kinds``): "plane"
            (the marker touches a plane), "point" (it touches a fixed point) or "distance"
            (a ball bar or cable sensor to a pivot); position and rotation are then None.
        target: (N,) integer number of the plane, point or pivot of each pose (contact).
        distance: (N,) measured distances [m] (contact "distance").
    """

    index: int
    frame: str
    position: np.ndarray | None
    rotation: np.ndarray | None = None
    contact: str | None = None
    target: np.ndarray | None = None
    distance: np.ndarray | None = None

    @property
    def has_orientation(self) -> bool:
        return self.rotation is not None

    @property
    def has_position(self) -> bool:
        return self.position is not None

    @property
    def kind(self) -> str:
        """"pose", "position" or "orientation", or the contact kind ("plane", "point",
        "distance")."""
        if self.contact is not None:
            return self.contact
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
        for name, col in zip(self.joint_names, self.q.T, strict=True):
            self._finite(col, name)
        for m in self.markers:
            if m.contact is not None:
                self._check_contact(m, n)
                continue
            if m.position is None and m.rotation is None:
                raise MeasurementError(f"marker {m.index}: neither positions nor orientations",
                                       source=self.source)
            if m.position is not None:
                m.position = np.asarray(m.position, dtype=float).reshape(-1, 3)
                if len(m.position) != n:
                    raise MeasurementError(f"marker {m.index}: {len(m.position)} positions for "
                                           f"{n} joint rows", source=self.source)
                for a, col in zip("xyz", m.position.T, strict=True):
                    self._finite(col, f"{a}{m.index}")
            if m.rotation is not None:
                m.rotation = np.asarray(m.rotation, dtype=float).reshape(-1, 3, 3)
                if len(m.rotation) != n:
                    raise MeasurementError(f"marker {m.index}: {len(m.rotation)} orientations "
                                           f"for {n} joint rows", source=self.source)
            if (m.position is not None and m.position.size
                    and np.nanmax(np.abs(m.position)) > 50.0):
                self._warn(f"marker {m.index} positions reach {np.abs(m.position).max():.1f}; "
                           "they look like millimetres, positions are expected in metres")

    def _check_contact(self, m, n):
        """A tool-point marker (plane, point, distance): its target numbers and distances."""
        from .kinds import TOOL_KINDS
        if m.contact not in TOOL_KINDS:
            raise MeasurementError(f"marker {m.index}: unknown contact kind {m.contact!r} "
                                   f"(known: {', '.join(TOOL_KINDS)})", source=self.source)
        if m.position is not None or m.rotation is not None:
            raise MeasurementError(f"marker {m.index}: a {m.contact} marker has no measured "
                                   "position or orientation (x, y, z, phi columns)",
                                   source=self.source)
        t = np.zeros(n) if m.target is None else np.asarray(m.target, float).reshape(-1)
        if len(t) != n:
            raise MeasurementError(f"marker {m.index}: {len(t)} target numbers for {n} joint "
                                   "rows", source=self.source)
        col = {"plane": "plane", "point": "point", "distance": "pivot"}[m.contact]
        self._finite(t, f"{col}{m.index}")
        bad = np.flatnonzero((t != np.round(t)) | (t < 0))
        if bad.size:
            raise MeasurementError(f"{t[bad[0]]:g} is not a {col} number (an integer >= 0)",
                                   source=self.source, row=int(self.rows[bad[0]]),
                                   column=f"{col}{m.index}")
        m.target = t.astype(int)
        if m.contact == "distance":
            if m.distance is None:
                raise MeasurementError(f"marker {m.index}: a distance marker needs its "
                                       f"distances (column dist{m.index})", source=self.source)
            d = np.asarray(m.distance, float).reshape(-1)
            if len(d) != n:
                raise MeasurementError(f"marker {m.index}: {len(d)} distances for {n} joint "
                                       "rows", source=self.source)
            self._finite(d, f"dist{m.index}")
            neg = np.flatnonzero(d <= 0)
            if neg.size:
                raise MeasurementError(f"distance {d[neg[0]]:g} m: a distance must be > 0",
                                       source=self.source, row=int(self.rows[neg[0]]),
                                       column=f"dist{m.index}")
            m.distance = d
        elif m.distance is not None:
            raise MeasurementError(f"marker {m.index}: distances given to a {m.contact} "
                                   "marker", source=self.source)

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
        from .kinds import KINDS, marker_kinds
        return sum(KINDS[k].rows_per_pose for m in self.markers for k in marker_kinds(m))

    @classmethod
    def placeholder(cls, joint_names, q, markers: dict, position: bool = True,
                    orientation: bool = True, source: str = "arrays",
                    contacts: dict | None = None) -> Measurements:
        """Configurations ``q`` with markers {k: link} whose measured values are zeros and
        identities: the structure a problem needs to predict, plan or simulate, before any
        value is measured. ``contacts``: {k: "plane" | "point" | "distance"} for tool-point
        markers (target 0 at every pose; distances 1 m)."""
        n = len(q)
        contacts = contacts or {}

        def marker(k, f):
            c = contacts.get(k)
            if c is not None:
                return MarkerData(k, f, None, None, contact=c, target=np.zeros(n, int),
                                  distance=np.ones(n) if c == "distance" else None)
            return MarkerData(k, f, np.zeros((n, 3)) if position else None,
                              np.tile(np.eye(3), (n, 1, 1)) if orientation else None)
        return cls(list(joint_names), np.asarray(q, float),
                   [marker(k, f) for k, f in sorted(markers.items())], source=source)

    def subset(self, idx) -> Measurements:
        """The poses at ``idx`` (integer indices, negative from the end, or a boolean mask of
        one entry per pose)."""
        idx = np.asarray(idx)
        if idx.dtype == bool:
            if idx.shape != (len(self),):
                raise MeasurementError(f"subset: a boolean mask of {idx.shape} for {len(self)} "
                                       "poses", source=self.source)
            idx = np.flatnonzero(idx)
        elif idx.size == 0:
            idx = idx.astype(int)
        elif not np.issubdtype(idx.dtype, np.integer) or idx.ndim > 1:
            raise MeasurementError(f"subset: indices must be integers (got {idx.dtype} of "
                                   f"shape {idx.shape})", source=self.source)
        out = idx[(idx >= len(self)) | (idx < -len(self))]
        if out.size:
            raise MeasurementError(f"subset: index {int(out[0])} out of range for {len(self)} "
                                   "poses", source=self.source)
        return Measurements(
            self.joint_names, self.q[idx],
            [MarkerData(m.index, m.frame, None if m.position is None else m.position[idx],
                        None if m.rotation is None else m.rotation[idx], m.contact,
                        None if m.target is None else m.target[idx],
                        None if m.distance is None else m.distance[idx])
             for m in self.markers],
            source=self.source, rows=None if self.rows is None else self.rows[idx],
            notes=list(self.notes), ordered=self.ordered, payload_kg=self.payload_kg)

    def bind(self, robot: Robot) -> np.ndarray:
        """(N, nq) Pinocchio configurations of ``robot`` for these readings (read-only: one
        array per robot model, shared by every problem on these measurements).

        Joints the robot has but the data lacks are set to zero, with a note, unless a marker
        depends on them (then UnknownJoint-style error listing the missing ones).
        """
        def make():
            q = self._bind(robot)
            q.flags.writeable = False
            return q
        return self.cached("bind", make, robot.model)

    def cached(self, key, make, model=None):
        """``make()``'s value, made once per ``key`` for these measurements (in ``cache``)
        and, for what depends on a robot's model too, per ``model``: made again when the
        robot's model has been replaced (the model is kept with it: its id stays its own).
        A ``make`` that raises caches nothing."""
        k = key if model is None else (key, id(model))
        hit = self.cache.get(k)
        if hit is None or hit[0] is not model:
            hit = self.cache[k] = (model, make())
        return hit[1]

    def _bind(self, robot: Robot) -> np.ndarray:
        return robot.kinematics.bind(self)

    def _bind_serial(self, robot: Robot) -> np.ndarray:
        """A tree's readings: every movable one-dof joint (those no marker needs may be
        absent, set to zero)."""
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
                f"the robot's joints are: {', '.join(names)}"
                + _mimic_advice(robot, missing, self.joint_names), source=self.source)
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
        act = list(robot.kinematics.actuated)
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


def mimic_joints(robot: Robot) -> dict[str, tuple[str, float, float]]:
    """{joint: (the joint it mimics, multiplier, offset)} of the URDF's ``<mimic>`` tags."""
    if robot.urdf_xml is None or "mimic" not in robot.urdf_xml:
        return {}
    from lxml import etree
    try:
        root = etree.fromstring(robot.urdf_xml.encode(),
                                etree.XMLParser(resolve_entities=False, no_network=True))
    except etree.XMLSyntaxError:
        return {}
    out = {}
    for j in root.iter("joint"):
        mm = j.find("mimic")
        if mm is None or not j.get("name") or not mm.get("joint"):
            continue
        try:
            mult, off = float(mm.get("multiplier", 1.0)), float(mm.get("offset", 0.0))
        except ValueError:
            mult, off = float("nan"), float("nan")
        out[j.get("name")] = (mm.get("joint"), mult, off)
    return out


def _mimic_advice(robot: Robot, missing: list[str], given: list[str]) -> str:
    """What the URDF's mimic tags say about the missing columns ('' when nothing)."""
    mim = mimic_joints(robot)
    if not mim:
        return ""
    said = []
    for n in missing:
        if n in mim:
            src, mult, off = mim[n]
            said.append(f"joint {n} mimics {src} in the URDF (multiplier {mult:g}, offset "
                        f"{off:g}), but kincal_pin reads every joint from its own column and "
                        f"calibrates it as a joint of its own: give a column for {n} (its "
                        f"reading, or {mult:g} * {src} + {off:g})")
        followers = sorted(k for k, v in mim.items() if v[0] == n)
        if followers:
            said.append(f"joint {n} is mimicked by {', '.join(followers)} in the URDF; the "
                        f"mimicking joint(s) do not stand in for it: give a column for {n}")
    return ("; " + "; ".join(said)) if said else ""


#: largest |R^T R - I| entry and |det R - 1| accepted in a measured rotation matrix: a matrix
#: printed with 6 decimals passes (its entries' rounding gives ~1e-6), a scaled or sheared
#: one does not
ROTATION_TOLERANCE = 1e-5

_SPEC_KEYS = {"frame", "position", "rpy", "rotation", "plane", "point", "distance", "pivot"}


def _array(value, shape_tail: tuple, what: str, finite: bool = False) -> np.ndarray:
    """``value`` as a float array of shape (N, *shape_tail); ``finite``: every entry finite
    (the constructor checks the joint readings and positions, naming row and column)."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise MeasurementError(f"{what}: not an array of numbers ({exc})", source="arrays") \
            from None
    if a.ndim != 1 + len(shape_tail) or a.shape[1:] != shape_tail:
        want = "(N, " + ", ".join(map(str, shape_tail)) + ")"
        raise MeasurementError(f"{what}: shape {a.shape}, expected {want}", source="arrays")
    bad = np.flatnonzero(~np.isfinite(a.reshape(len(a), -1)).all(axis=1)) if finite else \
        np.zeros(0, int)
    if len(bad):
        raise MeasurementError(f"{what}: row index {int(bad[0])} holds a value that is not a "
                               "finite number", source="arrays")
    return a


def check_rotations(R: np.ndarray, what: str, source: str = "arrays",
                    tolerance: float = ROTATION_TOLERANCE) -> None:
    """Refuse (N, 3, 3) matrices that are not rotations (R^T R = I, det R = +1 within
    ``tolerance``), naming the first bad row index."""
    dev = np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(R)
    bad = np.flatnonzero((dev > tolerance) | (np.abs(det - 1.0) > tolerance))
    if bad.size:
        i = int(bad[0])
        raise MeasurementError(
            f"{what}: the matrix at row index {i} is not a rotation (largest |R^T R - I| entry "
            f"{dev[i]:.3g}, det {det[i]:.6g}; both must be within {tolerance:g} of a rotation's)"
            + (f"; {bad.size} such rows" if bad.size > 1 else ""), source=source)


def from_arrays(joint_names, q, markers: dict) -> Measurements:
    """Measurements from numpy arrays, no CSV needed.

    Args:
        joint_names: joint names as in the URDF, one per column of ``q``.
        q: (N, J) joint readings [rad] (with one joint, (N,) too).
        markers: ``{k: {"frame": link, "position": (N, 3) [m] (optional: an
            orientation-only sensor), "rpy": (N, 3) [rad] (optional) or "rotation": (N, 3, 3)}}``.

    Every input is checked: shapes, finite values, rotation matrices orthonormal with
    determinant +1 (within ``ROTATION_TOLERANCE``); errors name the marker and row index.
    """
    if isinstance(joint_names, str):
        raise MeasurementError(f"joint_names {joint_names!r}: a list of names is expected, "
                               "not one string", source="arrays")
    joint_names = list(joint_names)
    if not all(isinstance(n, str) and n for n in joint_names):
        raise MeasurementError(f"joint_names: every name must be a non-empty string "
                               f"({joint_names!r})", source="arrays")
    twice = sorted({n for n in joint_names if joint_names.count(n) > 1})
    if twice:
        raise MeasurementError(f"joint_names: {', '.join(twice)} given twice", source="arrays")
    if len(joint_names) == 1 and np.ndim(q) == 1:  # one joint: (N,) readings
        q = np.reshape(q, (-1, 1))
    q = _array(q, (len(joint_names),), "q (joint readings)")
    if not isinstance(markers, dict) or not markers:
        raise MeasurementError("markers: a non-empty dict {k: {'frame': link, 'position': ...}} "
                               "is expected", source="arrays")
    specs = {}
    for k, spec in markers.items():
        if isinstance(k, str) and k.isdigit():
            k = int(k)
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 0:
            raise MeasurementError(f"marker key {k!r}: a marker number (int >= 0) is expected",
                                   source="arrays")
        if int(k) in specs:
            raise MeasurementError(f"marker {k} given twice", source="arrays")
        specs[int(k)] = spec
    ms = []
    for k, spec in sorted(specs.items()):  # (row counts: checked by the constructor)
        if not isinstance(spec, dict):
            raise MeasurementError(f"marker {k}: a dict with 'frame' and 'position', 'rpy' or "
                                   "'rotation' is expected", source="arrays")
        unknown = sorted(set(map(str, spec)) - _SPEC_KEYS)
        if unknown:
            raise MeasurementError(f"marker {k}: unknown key(s) {', '.join(unknown)} (known: "
                                   f"{', '.join(sorted(_SPEC_KEYS))})", source="arrays")
        frame = spec.get("frame")
        if not isinstance(frame, str) or not frame:
            raise MeasurementError(f"marker {k}: 'frame' must name a link of the robot "
                                   f"(got {frame!r})", source="arrays")
        contact = [c for c in ("plane", "point", "distance") if spec.get(c) is not None]
        if contact or spec.get("pivot") is not None:  # a tool point against a target
            c = contact[0] if len(contact) == 1 else None
            if c is None or any(spec.get(o) is not None for o in ("position", "rpy", "rotation")) \
                    or (spec.get("pivot") is not None and c != "distance"):
                raise MeasurementError(f"marker {k}: a tool-point marker has one of 'plane' "
                                       "(plane numbers), 'point' (point numbers) or 'distance' "
                                       "[m] (with 'pivot' numbers, optional), and no position "
                                       "or orientation", source="arrays")
            ids = spec.get("pivot") if c == "distance" else spec[c]
            ms.append(MarkerData(k, frame, None, None, contact=c,
                                 target=None if ids is None else _array(ids, (), f"marker {k} {c}"),
                                 distance=(_array(spec["distance"], (), f"marker {k} distance")
                                           if c == "distance" else None)))
            continue
        if spec.get("rotation") is not None and spec.get("rpy") is not None:
            raise MeasurementError(f"marker {k}: give 'rpy' or 'rotation', not both",
                                   source="arrays")
        rot = spec.get("rotation")
        if rot is not None:
            rot = _array(rot, (3, 3), f"marker {k} rotation", finite=True)
            check_rotations(rot, f"marker {k} rotation")
        elif spec.get("rpy") is not None:
            rot = rpy_to_matrix(_array(spec["rpy"], (3,), f"marker {k} rpy", finite=True))
        pos = spec.get("position")
        if pos is not None:
            pos = _array(pos, (3,), f"marker {k} position")
        ms.append(MarkerData(k, frame, pos, rot))
    return Measurements(joint_names, q, ms)
