"""Tables of tool poses, one per row: the commanded targets, and the attained poses measured
after commanding them (the confirmatory experiment's data).

The CSV contract (the header is the first line that is not blank nor a ``#`` comment):

- ``pose``: the pose's id (any text; a target's id is unique, attained rows repeat it); a
  targets file without it (``kincal compensate``'s) names each target by its row (the
  file's line), as compensate's commands do (their ``row`` column);
- the position: ``x_m, y_m, z_m`` [m] or ``x_mm, y_mm, z_mm`` [mm], or the measurement
  contract's ``x1, y1, z1`` [m] (one marker);
- the orientation, optional: ``roll_rad, pitch_rad, yaw_rad`` [rad] or ``roll_deg,
  pitch_deg, yaw_deg`` [deg], R = Rz(yaw) Ry(pitch) Rx(roll), or ``phix1, phiy1, phiz1``
  [rad], the same angles; or a unit quaternion ``qw, qx, qy, qz`` (Hamilton, scalar first);
- attained rows only: ``commands`` (``nominal`` or ``compensated``; also ``before`` /
  ``after``): which commands reached the row, when one file holds both; ``repeat``: the
  repeat's number (kept, not used); the joint commands, one column per joint named as the
  robot's readings [rad, m] (a joint column of another robot is an error);
- any other column is ignored, with a note; one that looks like a pose column without a
  unit (``x``, ``roll``, ``x_cm``) is an error;
- a comment ``# robot: NAME`` before the header says whose poses they are (``kincal
  simulate`` writes it); another robot than the result's is an error.

Every error names the file, the row (the file's line number) and the column.
"""

from __future__ import annotations

import csv
import io
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import MeasurementError, UnknownJoint
from ..measurements.csv_io import _NONFINITE, _NUMBER  # the measurement CSV's number rules

MAGNITUDE_BOUND = 1e6  # [m, rad]: as the measurement CSV (measurements.dataset)
_POSITION = re.compile(r"^(x|y|z)_(m|mm)$")
_ORIENTATION = re.compile(r"^(roll|pitch|yaw)_(rad|deg)$")
_MARKER_POSITION = re.compile(r"^(x|y|z)([0-9]+)$")
_MARKER_ORIENTATION = re.compile(r"^phi(x|y|z)([0-9]+)$")
_UNITLESS = re.compile(r"^(x|y|z|roll|pitch|yaw|rx|ry|rz)(_.*)?$", re.IGNORECASE)
_SCALE = {"m": 1.0, "mm": 1e-3, "rad": 1.0, "deg": np.pi / 180}
_ANGLE = {"roll": 0, "pitch": 1, "yaw": 2, "x": 0, "y": 1, "z": 2}
_QUATERNION = ("qw", "qx", "qy", "qz")
#: a quaternion's norm may differ from 1 by this much (rounding of printed values)
QUATERNION_NORM_TOLERANCE = 1e-6
COMMANDS = {"nominal": "before", "before": "before", "compensated": "after", "after": "after"}


@dataclass(frozen=True)
class PoseTable:
    """Tool poses, one per row.

    Attributes:
        source: the file (or "arrays"). pose: (N,) ids. rows: (N,) the file's line numbers.
        position: (N, 3) [m]. rpy: (N, 3) roll-pitch-yaw [rad] or None.
        commands: (N,) "before" (nominal commands) / "after" (compensated) or None.
        joint_names, q: the joint commands of the rows [rad, m], or None.
        repeat: (N,) repeat numbers or None. notes: what the reader ignored.
    """

    source: str
    pose: list
    position: np.ndarray
    rpy: np.ndarray | None = None
    rows: np.ndarray | None = None
    commands: list | None = None
    joint_names: list | None = None
    q: np.ndarray | None = None
    repeat: np.ndarray | None = None
    notes: list = field(default_factory=list)
    #: the robot the poses are of (a ``# robot: NAME`` comment before the header), or None
    robot: str | None = None

    def __len__(self) -> int:
        return len(self.pose)

    def row(self, i: int) -> int | None:
        return None if self.rows is None else int(self.rows[i])

    def subset(self, idx) -> PoseTable:
        idx = np.asarray(idx, int)

        def pick(v):
            return None if v is None else v[idx]

        return PoseTable(self.source, [self.pose[i] for i in idx], self.position[idx],
                         pick(self.rpy), pick(self.rows),
                         None if self.commands is None else [self.commands[i] for i in idx],
                         self.joint_names, pick(self.q), pick(self.repeat), list(self.notes),
                         self.robot)


def _lines(path: Path, what: str) -> tuple[list[str], list[int], dict]:
    """(lines, 1-based line numbers) of the non-blank lines, comments before the header out,
    and the ``# key: value`` comments {key: (value, line)} (``# robot: ur10``)."""
    from ..io.files import InputFileError, read_input_bytes
    src = str(path)
    try:
        raw = read_input_bytes(path, what)
    except InputFileError as exc:
        raise MeasurementError(exc.reason, source=src) from None
    if b"\0" in raw:
        raise MeasurementError("not a text file (NUL bytes)", source=src)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise MeasurementError(f"not a UTF-8 text file (byte {exc.start})", source=src) from None
    lines, numbers, header_seen, keys = [], [], False, {}
    for i, ln in enumerate(text.splitlines(), start=1):
        if not ln.strip().strip(",").strip():
            continue
        if ln.lstrip().startswith("#"):
            if header_seen:
                raise MeasurementError("a line starting with '#': comment lines are allowed "
                                       "only before the header", source=src, row=i)
            key, sep, value = ln.lstrip()[1:].partition(":")
            if sep and key.strip():
                keys[key.strip().lower()] = (value.strip(), i)
            continue
        header_seen = True
        lines.append(ln)
        numbers.append(i)
    if not lines:
        raise MeasurementError("empty file", source=src)
    if len(lines) < 2:
        raise MeasurementError("header only, no data rows", source=src, row=numbers[0])
    return lines, numbers, keys


def _quaternion_rpy(wxyz, src: str, row: int) -> np.ndarray:
    """Roll, pitch, yaw [rad] of a unit quaternion (Hamilton, scalar first)."""
    import pinocchio as pin

    from ..rotations import matrix_to_rpy
    w, x, y, z = wxyz
    norm = float(np.sqrt(w * w + x * x + y * y + z * z))
    if abs(norm - 1) > QUATERNION_NORM_TOLERANCE:
        raise MeasurementError(f"the quaternion's norm is {norm:.9g}, not 1 (within "
                               f"{QUATERNION_NORM_TOLERANCE:g})", source=src, row=row,
                               column="qw")
    R = pin.Quaternion(w, x, y, z).normalized().toRotationMatrix()
    return matrix_to_rpy(R[None])[0]


def _same_robot(keys: dict, robot: str, src: str, what: str) -> None:
    """Refuse a file whose ``# robot: NAME`` comment names another robot than ``robot``."""
    if "robot" in keys and robot != "the robot" and keys["robot"][0] != robot:
        raise MeasurementError(f"'# robot: {keys['robot'][0]}': {what} of another robot "
                               f"than {robot}", source=src, row=keys["robot"][1])


def _number(cell: str, src: str, row: int, column: str) -> float:
    """A cell's number: plain ASCII digits (Python's float would also take ``1_000`` and
    other scripts' digits), finite."""
    if _NONFINITE.match(cell):
        raise MeasurementError(f"{cell!r} is not a finite number", source=src, row=row,
                               column=column)
    if not _NUMBER.match(cell):
        what = "an empty cell" if not cell.strip() else repr(cell)
        raise MeasurementError(f"{what} is not a number", source=src, row=row,
                               column=column)
    return float(cell)


def read_pose_table(path: str | os.PathLike, what: str = "targets",
                    reading_names: list[str] | None = None, robot: str = "the robot") -> PoseTable:
    """Read a targets or attained CSV (the contract above).

    Args:
        what: "targets" (pose ids unique; no commands column) or "attained".
        reading_names: the robot's joint readings: columns named so are the joint commands;
            another column that names a joint is refused as another robot's.
        robot: the robot's name, for messages.
    """
    path = Path(path)
    src = str(path)
    if path.is_dir():
        raise MeasurementError("is a folder, not a CSV file", source=src)
    lines, numbers, keys = _lines(path, f"{what} CSV file")
    _same_robot(keys, robot, src, "these poses are")
    try:
        header = [h.strip() for h in next(csv.reader([lines[0]]))]
        body = list(csv.reader(lines[1:]))
    except csv.Error as exc:
        raise MeasurementError(f"cannot read as CSV: {exc}", source=src) from None
    hrow = numbers[0]
    seen: dict = {}
    pos_col: dict[str, tuple[int, float]] = {}  # axis: (column, scale to [m])
    rpy_col: dict[int, tuple[int, float]] = {}  # angle 0-2: (column, scale to [rad])
    joint_col: dict[str, int] = {}
    ignored: list[str] = []
    special: dict[str, int] = {}
    quat_col: dict[str, int] = {}
    reading_names = list(reading_names or [])
    for c, h in enumerate(header):
        if h in seen:
            raise MeasurementError(f"column {h!r} appears twice (columns {seen[h] + 1} and "
                                   f"{c + 1})", source=src, row=hrow)
        seen[h] = c
        m_p, m_o = _POSITION.match(h), _ORIENTATION.match(h)
        m_mp, m_mo = _MARKER_POSITION.match(h), _MARKER_ORIENTATION.match(h)
        if h in ("pose", "commands", "repeat"):
            special[h] = c
        elif h in _QUATERNION:
            quat_col[h] = c
        elif mp := m_p or m_mp:
            axis = mp.group(1)
            unit = m_p.group(2) if m_p else "m"
            if axis in pos_col:
                raise MeasurementError(f"two columns give {axis}: {header[pos_col[axis][0]]!r} "
                                       f"and {h!r}; one tool pose per row", source=src, row=hrow)
            pos_col[axis] = (c, _SCALE[unit])
        elif mo := m_o or m_mo:
            axis = _ANGLE[mo.group(1)]
            unit = m_o.group(2) if m_o else "rad"
            if axis in rpy_col:
                raise MeasurementError(f"two columns give the same angle: "
                                       f"{header[rpy_col[axis][0]]!r} and {h!r}", source=src,
                                       row=hrow)
            rpy_col[axis] = (c, _SCALE[unit])
        elif h in reading_names:
            joint_col[h] = c
        elif "joint" in h.lower() and reading_names:
            raise UnknownJoint(h, reading_names, where=f"{src}, column {h!r} (a joint of "
                               f"another robot? the result is of {robot})")
        elif _UNITLESS.match(h):
            raise MeasurementError("a pose column needs its unit: x_m or x_mm, roll_rad or "
                                   "roll_deg (likewise y, z, pitch, yaw)", source=src,
                                   row=hrow, column=h)
        else:
            ignored.append(h or f"(unnamed column {c + 1})")
    if "pose" not in special and what != "targets":
        raise MeasurementError("no 'pose' column: each row needs the id of its pose",
                               source=src, row=hrow)
    if quat_col and (rpy_col or len(quat_col) != 4):
        raise MeasurementError("an orientation is roll, pitch, yaw or the quaternion qw, qx, "
                               "qy, qz (all four), not both", source=src, row=hrow)
    missing = [a for a in "xyz" if a not in pos_col]
    if missing:
        raise MeasurementError(f"no column for {missing[0]} (x_m, y_m, z_m [m] or x_mm, y_mm, "
                               "z_mm [mm])", source=src, row=hrow)
    if rpy_col and len(rpy_col) != 3:
        raise MeasurementError("an orientation needs roll, pitch and yaw; found only "
                               + ", ".join(header[c] for c, _ in rpy_col.values()),
                               source=src, row=hrow)
    if what == "targets" and "commands" in special:
        raise MeasurementError("a targets file has no 'commands' column (it belongs to the "
                               "attained measurements)", source=src, row=hrow, column="commands")
    if joint_col and len(joint_col) != len(reading_names):
        gone = [n for n in reading_names if n not in joint_col]
        raise MeasurementError(f"joint command column(s) {', '.join(gone)} missing: give every "
                               f"joint of {robot} or none", source=src, row=hrow)
    n = len(body)
    ids, P = [], np.empty((n, 3))
    R = np.empty((n, 3)) if rpy_col or quat_col else None
    Q = np.empty((n, len(joint_col))) if joint_col else None
    commands: list[str] | None = [] if "commands" in special else None
    repeat = np.empty(n, int) if "repeat" in special else None
    first_row: dict = {}
    for i, cells in enumerate(body):
        row = numbers[i + 1]
        if len(cells) != len(header):
            raise MeasurementError(f"{len(cells)} cells for {len(header)} header columns",
                                   source=src, row=row)
        # without a pose column (a targets file, as kincal compensate reads it), a target's
        # id is its row (what compensate's commands name it by)
        pid = cells[special["pose"]].strip() if "pose" in special else str(row)
        if not pid:
            raise MeasurementError("an empty pose id", source=src, row=row, column="pose")
        if what == "targets" and pid in first_row:
            raise MeasurementError(f"pose {pid!r} appears twice (rows {first_row[pid]} and "
                                   f"{row}); a target's id is unique", source=src, row=row,
                                   column="pose")
        first_row.setdefault(pid, row)
        ids.append(pid)
        for a, (c, s) in pos_col.items():
            P[i, "xyz".index(a)] = _number(cells[c], src, row, header[c]) * s
        for k, (c, s) in rpy_col.items():
            assert R is not None  # (made with angle columns)
            R[i, k] = _number(cells[c], src, row, header[c]) * s
        if quat_col:
            assert R is not None
            R[i] = _quaternion_rpy([_number(cells[quat_col[k]], src, row, k)
                                    for k in _QUATERNION], src, row)
        for j, nm in enumerate(reading_names if joint_col else ()):
            assert Q is not None  # (made with joint columns)
            Q[i, j] = _number(cells[joint_col[nm]], src, row, nm)
        if commands is not None:
            word = cells[special["commands"]].strip().lower()
            if word not in COMMANDS:
                raise MeasurementError(f"{cells[special['commands']]!r}: the commands are "
                                       "'nominal' or 'compensated' (or 'before' / 'after')",
                                       source=src, row=row, column="commands")
            commands.append(COMMANDS[word])
        if repeat is not None:
            v = _number(cells[special["repeat"]], src, row, "repeat")
            if v != int(v):
                raise MeasurementError(f"{v!r}: a repeat's number is a whole number",
                                       source=src, row=row, column="repeat")
            repeat[i] = int(v)
    for arr, cols in ((P, [pos_col[a][0] for a in "xyz"]),
                      (R, [rpy_col[a][0] for a in range(3)] if rpy_col else []),
                      (Q, [joint_col[nm] for nm in reading_names] if joint_col else [])):
        if arr is not None and arr.size and np.abs(arr).max() > MAGNITUDE_BOUND:
            i, j = np.argwhere(np.abs(arr) > MAGNITUDE_BOUND)[0]
            raise MeasurementError(f"{arr[i, j]:.6g} is beyond any physical value (|value| <= "
                                   f"{MAGNITUDE_BOUND:g} [m, rad])", source=src,
                                   row=numbers[i + 1], column=header[cols[j]])
    notes = [f"{src}: ignored column(s): {', '.join(ignored)}"] if ignored else []
    return PoseTable(src, ids, P, R, np.array(numbers[1:]), commands,
                     list(reading_names) if joint_col else None, Q, repeat, notes,
                     keys["robot"][0] if "robot" in keys else None)


def write_pose_table(table: PoseTable, path: str | os.PathLike, overwrite: bool = False,
                     protect=()) -> Path:
    """Write ``table`` in the contract above: pose, repeat, commands, x_m, y_m, z_m,
    roll_rad, pitch_rad, yaw_rad, the joint commands; numbers with 17 significant digits."""
    from ..io.files import atomic_write_text
    header = ["pose"]
    cols = []
    if table.repeat is not None:
        header.append("repeat")
    if table.commands is not None:
        header.append("commands")
    header += ["x_m", "y_m", "z_m"]
    cols.append(table.position)
    if table.rpy is not None:
        header += ["roll_rad", "pitch_rad", "yaw_rad"]
        cols.append(table.rpy)
    if table.q is not None:
        assert table.joint_names is not None  # (the q columns' names)
        header += list(table.joint_names)
        cols.append(table.q)
    values = np.hstack(cols)
    buf = io.StringIO()
    if table.robot:
        buf.write(f"# robot: {table.robot}\n")
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    word = {"before": "nominal", "after": "compensated"}
    for i in range(len(table)):
        lead = [table.pose[i]]
        if table.repeat is not None:
            lead.append(int(table.repeat[i]))
        if table.commands is not None:
            lead.append(word[table.commands[i]])
        w.writerow(lead + [f"{v:.17g}" for v in values[i]])
    return atomic_write_text(path, buf.getvalue(), overwrite=overwrite, protect=protect)


def read_commands(path: str | os.PathLike, reading_names: list[str],
                  robot: str = "the robot") -> tuple[list, np.ndarray]:
    """(pose ids, (N, J) joint commands [rad, m]) from a commands CSV: one row per target,
    its id in a ``pose`` column, or in ``row`` (``kincal compensate``'s commands: the
    target's row in its file), else the row's number 1..N; one column per joint reading;
    other columns are ignored."""
    from ..measurements.csv_io import read_joint_csv
    path = Path(path)
    src = str(path)
    lines, numbers, keys = _lines(path, "commands CSV file")
    _same_robot(keys, robot, src, "these commands are")
    header = [h.strip() for h in next(csv.reader([lines[0]]))]
    for h in header:
        if "joint" in h.lower() and h not in reading_names:
            raise UnknownJoint(h, reading_names, where=f"{src}, column {h!r} (a joint of "
                               f"another robot? the commands are for {robot})")
    q = read_joint_csv(path, reading_names)
    key = "pose" if "pose" in header else "row" if "row" in header else None
    if key is None:
        return [str(i + 1) for i in range(len(q))], q
    c = header.index(key)
    ids: list[str] = []
    first: dict[str, int] = {}
    for ln, row in zip(lines[1:], numbers[1:], strict=False):
        cells = next(csv.reader([ln]))
        pid = cells[c].strip() if c < len(cells) else ""
        if not pid:
            raise MeasurementError("an empty pose id", source=src, row=row, column=key)
        if pid in first:
            raise MeasurementError(f"pose {pid!r} appears twice (rows {first[pid]} and {row})",
                                   source=src, row=row, column=key)
        first[pid] = row
        ids.append(pid)
    return ids, q
