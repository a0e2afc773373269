"""ROS recordings in, without ROS: a ROS 1 bag, a rosbag2 folder (sqlite3 or MCAP storage) or
a bare ``.mcap`` / ``.db3`` file, read with the ``rosbags`` package, become ``Measurements``.

- joint readings from one ``sensor_msgs/msg/JointState`` topic, by joint name (joints the
  robot does not have are ignored with a note; a message lacking one of the robot's joints
  is dropped and counted per joint);
- marker k from a ``geometry_msgs/msg/PoseStamped`` or ``TransformStamped`` topic (position
  and orientation), a ``PointStamped`` topic (position), or a ``tf2_msgs/msg/TFMessage``
  topic (``/tf``) between two named frames: the pose of CHILD in PARENT (the edge recorded in
  either direction). Each source is written ``TOPIC:K=LINK`` or ``TOPIC:PARENT>CHILD:K=LINK``;
- time is the header stamp (the recording time where a stamp is zero, with a note); each
  stream is sorted by stamp (messages out of order counted); poses are the still stretches
  of the joint stream, paired with the marker samples by stamp (``measurements/still.py``).

Safety: the messages are decoded with rosbags' own definitions of these standard types
(its typestores for ROS 1 Noetic and ROS 2 Humble), never with definitions the file carries:
rosbags would turn those into Python source and execute it (``Typestore.register``), and
they would be the file's. A topic whose recorded type hash differs from the standard one is
refused. Every failure of a damaged file is one ``MeasurementError`` naming the file.
"""

from __future__ import annotations

from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import KincalError, MeasurementError
from .dataset import MarkerData, Measurements, check_rotations
from .still import StillOptions, joint_speed, mean_rotation, pair, spread, still_stretches

JOINT_STATE = "sensor_msgs/msg/JointState"
#: marker message types and what they carry
MARKER_TYPES = {"geometry_msgs/msg/PoseStamped": "pose",
                "geometry_msgs/msg/TransformStamped": "transform",
                "geometry_msgs/msg/PointStamped": "point"}
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
#: ROS 1's md5 of tf2_msgs/TFMessage (rosbags' Noetic store lacks the type; a TFMessage is a
#: count and that many TransformStamped, split here and decoded as the store's)
TF_MESSAGE_MD5 = "94810edda583a504dfda3829e70d7eec"
#: quaternions further than this from unit norm are refused (a rounding of 1e-6 passes)
QUATERNION_TOLERANCE = 1e-3
#: the storage files of a rosbag2 folder that the reader opens
_BAG2_FILES = (".yaml", ".db3", ".mcap", ".zstd")


@dataclass(frozen=True)
class MarkerSource:
    """Where marker ``index`` on ``link`` is measured: a topic, and for a TF topic the two
    frames (the pose of ``child`` in ``parent``)."""

    topic: str
    index: int
    link: str
    parent: str | None = None
    child: str | None = None

    SYNTAX = "TOPIC:K=LINK or 'TOPIC:PARENT>CHILD:K=LINK' (quoted: a shell reads > itself)"

    @classmethod
    def parse(cls, text: str) -> MarkerSource:
        """``TOPIC:K=LINK`` (``/tracker/tool_pose:1=tool0``) or ``TOPIC:PARENT>CHILD:K=LINK``
        (``/tf:world>tool_marker:1=tool0``)."""
        if not isinstance(text, str):
            raise MeasurementError(f"measure {text!r}: expected {cls.SYNTAX}")
        parts = text.split(":")
        k, eq, link = parts[-1].partition("=")
        k, link = k.strip(), link.strip()
        frames = parts[1:-1]
        if (len(parts) not in (2, 3) or not eq or not (k.isascii() and k.isdigit()) or not link
                or not parts[0].strip()):
            hint = (" (an unquoted > is the shell's: the rest went to a file)"
                    if len(parts) == 2 and not eq else "")
            raise MeasurementError(f"measure {text!r}: expected {cls.SYNTAX}{hint}")
        parent = child = None
        if frames:
            parent, gt, child = frames[0].partition(">")
            parent, child = parent.strip().lstrip("/"), child.strip().lstrip("/")
            if not gt or not parent or not child or parent == child:
                raise MeasurementError(f"measure {text!r}: the frames are PARENT>CHILD, two "
                                       "different frame names (e.g. /tf:world>tool_marker:1=tool0)")
        return cls(parts[0].strip(), int(k), link, parent, child)

    def __str__(self) -> str:
        frames = f":{self.parent}>{self.child}" if self.parent else ""
        return f"{self.topic}{frames}"


@dataclass
class BagPoses:
    """The poses read from a recording and what was seen on the way.

    Attributes:
        measurements: one pose per still stretch (``Measurements``, acquisition order).
        times: (P,) mean header stamp of each pose's joint samples [s].
        samples: (P,) joint samples averaged into each pose.
        joint_spread: (P,) largest standard deviation over the joints of each pose's joint
            samples [rad; m for prismatic joints].
        position_spread: {k: (P,)} RMS distance of marker k's samples from their mean [m].
        orientation_spread: {k: (P,)} RMS angle of marker k's samples about their mean [rad].
        counts: named counts (messages read, dropped, unpaired, stretches, ...).
    """

    measurements: Measurements
    times: np.ndarray
    samples: np.ndarray
    joint_spread: np.ndarray
    position_spread: dict = field(default_factory=dict)
    orientation_spread: dict = field(default_factory=dict)
    counts: dict = field(default_factory=dict)

    def columns(self) -> dict[str, np.ndarray]:
        """The per-pose extras as CSV columns (``kincal bag2csv``): ``time_s`` (marks the rows
        as a time series), ``samples``, the spreads (``spread_q_rad``, ``spread_pos{k}_m``,
        ``spread_rot{k}_rad``)."""
        out = {"time_s": self.times, "samples": self.samples.astype(float),
               "spread_q_rad": self.joint_spread}
        for k, v in sorted(self.position_spread.items()):
            out[f"spread_pos{k}_m"] = v
        for k, v in sorted(self.orientation_spread.items()):
            out[f"spread_rot{k}_rad"] = v
        return out


def marker_sources(measure) -> list[MarkerSource]:
    """``measure`` as sources: one spec string, a list of them (``TOPIC:K=LINK``,
    ``TOPIC:PARENT>CHILD:K=LINK``) or ``MarkerSource`` objects, or a dict
    ``{"TOPIC" or "TOPIC:PARENT>CHILD": "K=LINK" or (k, link)}``."""
    if isinstance(measure, (str, MarkerSource)):
        measure = [measure]
    if isinstance(measure, dict):
        items = []
        for src, spec in measure.items():
            if isinstance(spec, tuple) and len(spec) == 2:
                spec = f"{spec[0]}={spec[1]}"
            items.append(f"{src}:{spec}")
        measure = items
    out = [m if isinstance(m, MarkerSource) else MarkerSource.parse(m) for m in measure or []]
    if not out:
        raise MeasurementError(f"no marker source: give one per marker, {MarkerSource.SYNTAX}")
    seen: dict[int, str] = {}
    for m in out:
        if m.index in seen:
            raise MeasurementError(f"marker {m.index} given twice ({seen[m.index]} and {m}); "
                                   "give each marker once")
        seen[m.index] = str(m)
    return out


def bag_files(path) -> list[Path]:
    """The files a recording's reader opens: the file itself, or a rosbag2 folder's
    metadata and storage files (the inputs an output must not replace)."""
    path = Path(path)
    if path.is_dir():
        return sorted(p for p in path.iterdir() if p.suffix in _BAG2_FILES)
    return [path]


def _check_input(path: Path) -> None:
    from ..io.files import InputFileError, require_regular_file
    try:
        if path.is_dir():
            if not (path / "metadata.yaml").exists():
                raise MeasurementError("a folder without metadata.yaml: not a rosbag2 recording "
                                       "(give the folder rosbag2 wrote, or a .bag, .mcap or "
                                       ".db3 file)", source=str(path))
            for p in bag_files(path):
                require_regular_file(p, "recording file")
        else:
            require_regular_file(path, "recording")
            if path.suffix not in (".bag", ".mcap", ".db3"):
                raise MeasurementError(f"unknown recording format {path.suffix or '(none)'!r}: "
                                       "a ROS 1 .bag, a rosbag2 folder, or a .mcap or .db3 file",
                                       source=str(path))
    except InputFileError as exc:
        raise MeasurementError(exc.reason, source=exc.path) from None


@contextmanager
def _damaged(src: str, what: str = "cannot be read as a ROS recording"):
    """Any failure of the third-party reader or decoder on a damaged file: one
    MeasurementError naming the file (ours pass through)."""
    try:
        yield
    except KincalError:
        raise
    except Exception as exc:  # noqa: BLE001 (rosbags raises many kinds on a damaged file)
        raise MeasurementError(f"{what} ({type(exc).__name__}: {exc})", source=src) from None


class _Recording:
    """An open recording: its topics and their messages decoded with the standard types."""

    def __init__(self, path: Path, stack):
        from rosbags.typesys import Stores, get_typestore
        self.src = str(path)
        self.ros1 = path.suffix == ".bag"
        opener: Callable[[Path], Any]
        if self.ros1:
            from rosbags.rosbag1 import Reader as opener
        else:
            from rosbags.rosbag2 import Reader as opener
        with _damaged(self.src):
            self.reader = stack.enter_context(opener(path))
            self.store = get_typestore(Stores.ROS1_NOETIC if self.ros1 else Stores.ROS2_HUMBLE)
            self.topics: dict[str, list] = {}
            for c in self.reader.connections:
                self.topics.setdefault(c.topic, []).append(c)

    def present(self) -> str:
        return ", ".join(f"{t} ({cs[0].msgtype})" for t, cs in sorted(self.topics.items())) \
            or "none"

    def connections(self, topic: str, types, role: str):
        cs = self.topics.get(topic)
        if not cs:
            raise MeasurementError(f"topic {topic} ({role}) is not in the recording; topics "
                                   f"present: {self.present()}", source=self.src)
        for c in cs:
            if c.msgtype not in types:
                raise MeasurementError(f"topic {topic} ({role}) carries {c.msgtype}; expected "
                                       f"{' or '.join(types)}", source=self.src)
            if c.digest and c.digest != self._digest(c.msgtype):
                raise MeasurementError(f"topic {topic}: its {c.msgtype} definition differs from "
                                       f"the standard one (type hash {c.digest}): refused",
                                       source=self.src)
            fmt = getattr(c.ext, "serialization_format", "cdr")
            if fmt != "cdr":
                raise MeasurementError(f"topic {topic}: serialization {fmt!r} (only cdr is read)",
                                       source=self.src)
        return cs

    def _digest(self, msgtype: str) -> str:
        if self.ros1:
            return TF_MESSAGE_MD5 if msgtype == TF_MESSAGE else \
                self.store.generate_msgdef(msgtype)[1]
        return self.store.hash_rihs01(msgtype)

    def messages(self, connections):
        """(log time [ns], decoded message) of the connections, in the file's order."""
        decode = self.store.deserialize_ros1 if self.ros1 else self.store.deserialize_cdr
        with _damaged(self.src):
            for c, t, raw in self.reader.messages(connections=connections):
                if self.ros1 and c.msgtype == TF_MESSAGE:
                    yield t, _TF(self._ros1_transforms(raw))
                else:
                    yield t, decode(raw, c.msgtype)

    def _ros1_transforms(self, raw) -> list:
        """A ROS 1 TFMessage's TransformStamped: uint32 count, then each one's header (seq,
        stamp: 12 bytes, frame_id), child_frame_id (uint32 length + bytes each) and its
        7 float64 (56 bytes)."""
        import struct
        raw = memoryview(raw)
        (n,), pos, out = struct.unpack_from("<I", raw, 0), 4, []
        for _ in range(n):
            start = pos
            pos += 12
            for _ in range(2):
                (length,) = struct.unpack_from("<I", raw, pos)
                pos += 4 + length
            pos += 56
            if pos > len(raw):
                raise ValueError("a TFMessage shorter than its transforms")
            out.append(self.store.deserialize_ros1(raw[start:pos],
                                                   "geometry_msgs/msg/TransformStamped"))
        if pos != len(raw):
            raise ValueError("a TFMessage longer than its transforms")
        return out


@dataclass(frozen=True)
class _TF:
    """A decoded TFMessage (ROS 1)."""

    transforms: list
    __msgtype__ = TF_MESSAGE


def _stamp(header, log_ns: int) -> tuple[float, bool]:
    """(time [s], whether the log time stood in for a zero header stamp)."""
    ns = int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)
    return (ns * 1e-9, False) if ns else (log_ns * 1e-9, True)


def _order(t: np.ndarray) -> tuple[np.ndarray, int]:
    """(stable sort order of the stamps, number of messages stamped before an earlier one)."""
    late = int(np.sum(t[1:] < np.maximum.accumulate(t)[:-1])) if len(t) > 1 else 0
    return np.argsort(t, kind="stable"), late


def _quaternion_matrix(x, y, z, w) -> np.ndarray | None:
    """The rotation of a quaternion (x, y, z, w), None if its norm is not 1 within
    QUATERNION_TOLERANCE (unnormalized or zero: not a measurement)."""
    n = np.sqrt(x * x + y * y + z * z + w * w)
    if not np.isfinite(n) or abs(n - 1.0) > QUATERNION_TOLERANCE:
        return None
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _joint_stream(rec: _Recording, topic: str, names: list[str], notes: list, counts: dict):
    """(stamps [s], positions (N, J), velocities (N, J) or None, the joint names kept)."""
    conns = rec.connections(topic, (JOINT_STATE,), "joint states")
    cols: dict[tuple, np.ndarray] = {}
    rows: list[np.ndarray] = []
    vel: list[np.ndarray | None] = []
    stamps: list[float] = []
    zero = bad = 0
    seen, foreign = set(), set()
    want = {n: i for i, n in enumerate(names)}
    for log_ns, msg in rec.messages(conns):
        key = tuple(msg.name)
        pos, speed = np.asarray(msg.position, float), np.asarray(msg.velocity, float)
        if len(pos) != len(key) or len(set(key)) != len(key):
            bad += 1
            continue
        idx = cols.get(key)
        if idx is None:
            idx = cols[key] = np.array([key.index(n) if n in key else -1 for n in names])
            seen |= set(key) & set(want)
            foreign |= set(key) - set(want)
        row = np.where(idx >= 0, pos[np.maximum(idx, 0)], np.nan) if len(key) else \
            np.full(len(names), np.nan)
        rows.append(row)
        vel.append(np.where(idx >= 0, speed[np.maximum(idx, 0)], np.nan)
                   if len(speed) == len(key) and len(key) else None)
        s, z = _stamp(msg.header, log_ns)
        stamps.append(s)
        zero += z
    counts["joint_messages"] = len(rows) + bad
    if not rows:
        raise MeasurementError(f"topic {topic} has no JointState message", source=rec.src)
    kept = [n for n in names if n in seen]
    if not kept:
        raise MeasurementError(f"no joint of the robot on {topic} (names there: "
                               f"{', '.join(sorted(foreign)) or 'none'}; the robot's joints: "
                               f"{', '.join(names)})", source=rec.src)
    k = [want[n] for n in kept]
    q = np.array(rows)[:, k]
    t = np.array(stamps)
    if foreign:
        notes.append(f"{topic}: joint(s) {', '.join(sorted(foreign))} are not the robot's "
                     "readings: ignored")
    never = [n for n in names if n not in seen]
    if never:
        notes.append(f"{topic}: joint(s) {', '.join(never)} of the robot never appear")
    if bad:
        notes.append(f"{topic}: {bad} message(s) with as many names as positions not, or a "
                     "name twice: dropped")
    missing = np.isnan(q)
    lacks = missing.any(axis=1) | ~np.isfinite(q).all(axis=1)
    if lacks.any():
        per = ", ".join(f"{n} ({int(c)})" for n, c in zip(kept, missing.sum(axis=0),
                                                          strict=True) if c)
        notes.append(f"{topic}: {int(lacks.sum())} of {len(q)} message(s) lack a joint "
                     f"reading ({per or 'non-finite values'}): dropped")
    counts["joint_messages_incomplete"] = int(lacks.sum())
    v: np.ndarray | None = None
    if all(x is not None for x in vel):
        v = np.array(vel)[:, k]
    keep = ~lacks
    q, t = q[keep], t[keep]
    if v is not None:
        v = v[keep]
        if not np.isfinite(v).all():
            v = None
    order, late = _order(t)
    q, t = q[order], t[order]
    v = None if v is None else v[order]
    if late:
        notes.append(f"{topic}: {late} message(s) stamped before an earlier one: sorted by "
                     "header stamp")
    counts["joint_messages_out_of_order"] = late
    dup = np.r_[False, np.diff(t) <= 0]
    if dup.any():
        notes.append(f"{topic}: {int(dup.sum())} message(s) with the stamp of the one before: "
                     "dropped")
        q, t = q[~dup], t[~dup]
        v = None if v is None else v[~dup]
    counts["joint_messages_duplicate_stamp"] = int(dup.sum())
    if zero:
        notes.append(f"{topic}: {zero} message(s) with a zero header stamp: their recording "
                     "time used")
    if not len(t):
        raise MeasurementError(f"topic {topic}: no message carries every joint reading "
                               f"({', '.join(kept)})", source=rec.src)
    return t, q, v, kept


def _marker_stream(rec: _Recording, src: MarkerSource, notes: list, counts: dict):
    """(stamps [s] sorted, positions (M, 3) or None, rotations (M, 3, 3) or None)."""
    if src.parent is not None:
        conns = rec.connections(src.topic, (TF_MESSAGE,), f"marker {src.index}")
    else:
        types = tuple(MARKER_TYPES)
        cs = rec.topics.get(src.topic, [])
        if cs and cs[0].msgtype == TF_MESSAGE:
            raise MeasurementError(f"topic {src.topic} is a TF topic: name the two frames, "
                                   f"{src.topic}:PARENT>CHILD:{src.index}={src.link}",
                                   source=rec.src)
        conns = rec.connections(src.topic, types, f"marker {src.index}")
    stamps: list[float] = []
    P: list[np.ndarray] = []
    R: list[np.ndarray | None] = []
    frames: set[str] = set()
    edges: set[str] = set()
    zero = bad = 0

    def add(stamped, log_ns, p, rot, inverse=False):
        nonlocal zero, bad
        if rot is not None:
            q = rot
            rot = _quaternion_matrix(q.x, q.y, q.z, q.w)
            if rot is None:
                bad += 1
                return
        p = np.array([p.x, p.y, p.z], float)
        if not np.isfinite(p).all():
            bad += 1
            return
        if inverse:
            rot = rot.T
            p = -rot @ p
        s, z = _stamp(stamped.header, log_ns)
        zero += z
        stamps.append(s)
        P.append(p)
        R.append(rot)
        frames.add(stamped.header.frame_id.lstrip("/") if not inverse
                   else stamped.child_frame_id.lstrip("/"))

    for log_ns, msg in rec.messages(conns):
        kind = MARKER_TYPES.get(msg.__msgtype__, "tf")
        if kind == "pose":
            add(msg, log_ns, msg.pose.position, msg.pose.orientation)
        elif kind == "transform":
            add(msg, log_ns, msg.transform.translation, msg.transform.rotation)
        elif kind == "point":
            add(msg, log_ns, msg.point, None)
        else:
            for tr in msg.transforms:
                a, b = tr.header.frame_id.lstrip("/"), tr.child_frame_id.lstrip("/")
                edges.add(f"{a}>{b}")
                if (a, b) == (src.parent, src.child):
                    add(tr, log_ns, tr.transform.translation, tr.transform.rotation)
                elif (a, b) == (src.child, src.parent):
                    add(tr, log_ns, tr.transform.translation, tr.transform.rotation, inverse=True)
    name = f"marker {src.index} ({src})"
    counts[f"marker{src.index}_samples"] = len(stamps) + bad
    if not stamps and src.parent is not None:
        raise MeasurementError(f"{name}: no transform between {src.parent} and {src.child} on "
                               f"{src.topic}; the edges there: "
                               f"{', '.join(sorted(edges)) or 'none'}",
                               source=rec.src)
    if not stamps:
        raise MeasurementError(f"{name}: no usable sample on {src.topic}", source=rec.src)
    if len(frames) > 1:
        raise MeasurementError(f"{name}: measured in several frames ({', '.join(sorted(frames))}); "
                               "one sensor frame per marker", source=rec.src)
    if bad:
        notes.append(f"{name}: {bad} sample(s) with a non-finite position or a quaternion not "
                     f"of unit norm (within {QUATERNION_TOLERANCE:g}): dropped")
    if zero:
        notes.append(f"{name}: {zero} sample(s) with a zero header stamp: their recording time "
                     "used")
    t = np.array(stamps)
    order, late = _order(t)
    if late:
        notes.append(f"{name}: {late} sample(s) stamped before an earlier one: sorted by header "
                     "stamp")
    counts[f"marker{src.index}_out_of_order"] = late
    Ps = np.array(P)[order]
    Rs = None if R[0] is None else np.array(R)[order]
    return t[order], Ps, Rs


def read_bag(path, robot, joints_topic: str = "/joint_states", measure=(),
             tolerance: float = 0.05, still_velocity: float = 0.01,
             still_window: float = 0.5) -> BagPoses:
    """Poses from a ROS recording, and what was dropped on the way.

    Args:
        path: a ROS 1 ``.bag``, a rosbag2 folder (sqlite3 or MCAP storage) or a bare
            ``.mcap`` / ``.db3`` file.
        robot: the robot (its reading joints name the JointState entries read).
        joints_topic: the ``sensor_msgs/msg/JointState`` topic.
        measure: the marker sources (``marker_sources``): ``"TOPIC:K=LINK"`` for a
            PoseStamped, TransformStamped or PointStamped topic, ``"TOPIC:PARENT>CHILD:K=LINK"``
            for a TF topic (the pose of CHILD in PARENT). Positions [m] in the sensor frame.
        tolerance: largest stamp difference of a marker sample and a joint sample [s].
        still_velocity: largest joint speed of a still robot [rad/s; m/s prismatic].
        still_window: shortest still stretch that becomes a pose [s].

    Every bad input (a topic missing, of the wrong type, a robot that never stands still,
    a damaged file) raises one ``MeasurementError`` naming the file and the topic.
    """
    from contextlib import ExitStack
    opts = StillOptions(tolerance, still_velocity, still_window)
    path = Path(path)
    src = str(path)
    if not path.exists():
        raise MeasurementError("no such recording", source=src)
    sources = marker_sources(measure)
    for m in sources:
        robot.check_chain(m.link)
    _check_input(path)
    notes: list[str] = []
    counts: dict[str, int] = {}
    with ExitStack() as stack:
        rec = _Recording(path, stack)
        t, q, v, names = _joint_stream(rec, joints_topic, list(robot.kinematics.reading_names),
                                       notes, counts)
        streams = [(m, *_marker_stream(rec, m, notes, counts)) for m in sources]
    speed = joint_speed(t, q, v, span=opts.window / 10)
    stretches, short = still_stretches(t, speed, opts.velocity, opts.window)
    how = "the recorded velocities" if v is not None else \
        f"finite differences of the positions over +-{opts.window / 10:g} s"
    counts.update(joint_samples=len(t), still_stretches=len(stretches), short_stretches=short)
    if not stretches:
        runs, _ = still_stretches(t, speed, opts.velocity, 0.0)
        longest = max((t[b - 1] - t[a] for a, b in runs), default=0.0)
        raise MeasurementError(
            f"the robot never stands still on {joints_topic}: no stretch of at least "
            f"{opts.window:g} s with every joint slower than {opts.velocity:g} rad/s (speeds from "
            f"{how}; the longest still run lasts {longest:.3g} s, the lowest speed is "
            f"{np.min(speed):.3g} rad/s); lower the window or raise the velocity threshold if "
            "the robot did stop", source=src)
    # per marker: the stretch of each sample; a pose needs a sample of every marker
    member = {}
    for m, tm, _, _ in streams:
        stretch_of, unpaired, moving = pair(t, stretches, tm, opts.tolerance)
        member[m.index] = stretch_of
        counts[f"marker{m.index}_unpaired"] = unpaired
        counts[f"marker{m.index}_moving"] = moving
        notes.append(f"marker {m.index} ({m}): {len(tm)} sample(s), "
                     f"{int((stretch_of >= 0).sum())} in "
                     f"still stretches, {moving} taken while the robot moved or settled "
                     f"(dropped), {unpaired} with no joint state within {opts.tolerance:g} s "
                     "(unpaired, dropped)")
        if (stretch_of < 0).all():
            raise MeasurementError(
                f"marker {m.index} ({m}): none of its {len(tm)} samples lies in a still "
                f"stretch of {joints_topic} within {opts.tolerance:g} s of a joint state "
                f"(its stamps span {tm[0]:.3f}-{tm[-1]:.3f} s, the joint states' "
                f"{t[0]:.3f}-{t[-1]:.3f} s)", source=src)
    poses = [i for i in range(len(stretches))
             if all((member[m.index] == i).any() for m, *_ in streams)]
    lost = len(stretches) - len(poses)
    counts["stretches_without_marker"] = lost
    notes.insert(0, f"read {src} ({'ROS 1 bag' if rec.ros1 else 'rosbag2'}): "
                 f"{len(t)} joint states of {joints_topic} ({', '.join(names)}); still: every "
                 f"joint slower than {opts.velocity:g} rad/s for at least {opts.window:g} s (from "
                 f"{how}): {len(stretches)} stretch(es), {short} shorter run(s) dropped"
                 + (f", {lost} stretch(es) without a sample of every marker dropped" if lost
                    else "")
                 + f"; {len(poses)} pose(s), each the mean of its samples")
    if not poses:
        raise MeasurementError(f"no still stretch of {joints_topic} has a sample of every marker "
                               f"({', '.join(str(m) for m, *_ in streams)})", source=src)
    Q = np.empty((len(poses), len(names)))
    times, nsamp, jspread = (np.empty(len(poses)) for _ in range(3))
    pos_sp, rot_sp = {}, {}
    markers = []
    for m, _, P, R in streams:
        pos = np.empty((len(poses), 3))
        rot = None if R is None else np.empty((len(poses), 3, 3))
        ps, rs = np.empty(len(poses)), np.empty(len(poses))
        for i, s in enumerate(poses):
            sel = member[m.index] == s
            pos[i] = P[sel].mean(axis=0)
            ps[i] = spread(P[sel])
            if rot is not None:
                rot[i], rs[i] = mean_rotation(R[sel])
        pos_sp[m.index] = ps
        if rot is not None:
            check_rotations(rot, f"marker {m.index} mean rotation", src)
            rot_sp[m.index] = rs
        markers.append(MarkerData(m.index, m.link, pos, rot))
    for i, s in enumerate(poses):
        a, b = stretches[s]
        Q[i] = q[a:b].mean(axis=0)
        times[i] = t[a:b].mean()
        nsamp[i] = b - a
        jspread[i] = q[a:b].std(axis=0).max()
    sp = [f"joints {np.median(jspread):.2g} / {jspread.max():.2g} rad"]
    sp += [f"marker {k} position {np.median(v):.2g} / {v.max():.2g} m" for k, v in pos_sp.items()]
    sp += [f"marker {k} orientation {np.median(v):.2g} / {v.max():.2g} rad"
           for k, v in rot_sp.items()]
    notes.append("spread of the samples within a pose (median / largest; reported, not used as "
                 "weights: every pose is weighted alike): " + ", ".join(sp))
    meas = Measurements(names, Q, markers, source=src, notes=notes, ordered=True)
    return BagPoses(meas, times, nsamp.astype(int), jspread, pos_sp, rot_sp, counts)


def from_bag(path, robot, joints_topic: str = "/joint_states", measure=(),
             tolerance: float = 0.05, still_velocity: float = 0.01,
             still_window: float = 0.5) -> Measurements:
    """``Measurements`` from a ROS recording, one pose per still stretch: ``read_bag``'s
    measurements (its counts and spreads are in ``.notes``)."""
    return read_bag(path, robot, joints_topic, measure, tolerance, still_velocity,
                    still_window).measurements
