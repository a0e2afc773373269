"""Targets of the tool frame and taught programs, read from CSV; commands written to CSV.

The targets CSV (one target per row; lines starting with ``#`` before the header are
comments; other columns, e.g. a name, are ignored):

- ``x_m, y_m, z_m``: the tool frame's position [m] (required);
- ``pose``, optional: the target's id (any text, unique), carried to the commands (their
  ``pose`` column) and so to ``kincal simulate --commands`` and ``kincal verify``; without
  it a target's id is its row;
- orientation, optional, one of
  ``roll_deg, pitch_deg, yaw_deg`` (or ``roll_rad, pitch_rad, yaw_rad``): R = Rz(yaw)
  Ry(pitch) Rx(roll), URDF's rpy (fixed axes x, y, z); or ``qw, qx, qy, qz``: a unit
  quaternion (Hamilton, scalar first; a norm off 1 by more than 1e-6 is refused);
- a seed configuration, optional: one column per reading named as the robot's joints (the
  measurement CSV's contract: [rad], prismatic [m]), all of them or none; the inverse
  kinematics starts there and stays on its branch.

The frame the targets are in (the sensor's or the robot base's) is an option of
``compensate``, not a column. A program CSV (``read_program``) has one column per reading
[rad, m], one waypoint per row. Rows in messages are the file's lines (the header is row 1
unless comments come first).
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..errors import MeasurementError, UnknownJoint
from ..measurements.csv_io import read_table, table_numbers
from ..rotations import matrix_to_rpy, rpy_to_matrix

POSITION = ("x_m", "y_m", "z_m")
RPY = {"deg": ("roll_deg", "pitch_deg", "yaw_deg"), "rad": ("roll_rad", "pitch_rad", "yaw_rad")}
QUATERNION = ("qw", "qx", "qy", "qz")
#: a quaternion's norm may differ from 1 by this much (rounding of printed values)
QUATERNION_NORM_TOLERANCE = 1e-6


@dataclass
class Targets:
    """Tool-frame targets.

    Attributes:
        p: (N, 3) positions [m]; R: (N, 3, 3) rotations, or None (positions only).
        seeds: (N, n) seed readings [rad, m] or None.
        rows: (N,) the file's row of each target (1-based; from arrays: 1, 2, ...).
        source: the file, or "arrays".
        orientation: how the orientation was written ("rpy_deg", "rpy_rad", "quaternion",
            None), so corrected targets are written the same way.
        ids: (N,) the targets' ids (the ``pose`` column), or None: their rows.
    """

    p: np.ndarray
    R: np.ndarray | None = None
    seeds: np.ndarray | None = None
    rows: np.ndarray | None = None
    source: str = "arrays"
    orientation: str | None = None
    ids: list | None = None

    def __post_init__(self):
        self.p = np.atleast_2d(np.asarray(self.p, float))
        n = len(self.p)
        if self.p.shape != (n, 3) or not np.all(np.isfinite(self.p)):
            raise MeasurementError("targets: positions must be (N, 3) finite values [m]",
                                   source=self.source)
        if self.R is not None:
            self.R = np.asarray(self.R, float).reshape(-1, 3, 3)
            if len(self.R) != n or not np.all(np.isfinite(self.R)):
                raise MeasurementError("targets: rotations must be (N, 3, 3), one per position",
                                       source=self.source)
            err = np.abs(np.einsum("nji,njk->nik", self.R, self.R) - np.eye(3)).max(axis=(1, 2))
            det = np.linalg.det(self.R)
            bad = np.flatnonzero((err > 1e-6) | (det < 0))
            if bad.size:
                raise MeasurementError("target rotation is not a rotation matrix",
                                       source=self.source, row=int(self.row_of(bad[0])))
            self.orientation = self.orientation or "rpy_deg"
        if self.rows is None:
            self.rows = np.arange(1, n + 1)
        if self.seeds is not None:
            self.seeds = np.atleast_2d(np.asarray(self.seeds, float))
            if len(self.seeds) != n or not np.all(np.isfinite(self.seeds)):
                raise MeasurementError("targets: seeds must be (N, n) finite readings",
                                       source=self.source)

    def __len__(self) -> int:
        return len(self.p)

    def id_of(self, i: int) -> str:
        """Target i's id: its ``pose`` cell, else its row."""
        return str(self.ids[i]) if self.ids is not None else str(self.row_of(i))

    def row_of(self, i: int) -> int:
        return int(self.rows[i]) if self.rows is not None else i + 1

    def where(self, i: int) -> str:
        """"<file> row <r>" of target i."""
        return f"{self.source} row {self.row_of(i)}"


def _joint_columns(src, header, names) -> list[int] | None:
    """Indices of the seed/joint columns: every reading or none; a column that looks like a
    joint but is not one of the robot's is refused (a file of another robot)."""
    given = [n for n in names if n in header]
    for h in header:
        if h not in names and "joint" in h.lower():
            raise UnknownJoint(h, names, where=f"{src}, column {h!r}")
    if not given:
        return None
    if len(given) != len(names):
        missing = [n for n in names if n not in header]
        raise MeasurementError(f"joint columns give a seed configuration: name every joint, or "
                               f"none; missing {', '.join(missing)}", source=src)
    return [header.index(n) for n in names]


def read_targets(path, joint_names) -> Targets:
    """Read a targets CSV (see the module docstring). ``joint_names``: the readings' names
    (``robot.reading_names``), for the seed columns."""
    src = str(path)
    header, body, linenos = read_table(path, "targets CSV")
    seen = set()
    for h in header:
        if h and h in seen:
            raise MeasurementError(f"column {h!r} appears twice", source=src,
                                   row=int(linenos[0]) - 1)
        seen.add(h)
    missing = [c for c in POSITION if c not in header]
    if missing:
        raise MeasurementError(f"missing column(s) {', '.join(missing)} (the tool frame's "
                               "position [m])", source=src)
    kinds = [k for k, cols in (("rpy_deg", RPY["deg"]), ("rpy_rad", RPY["rad"]),
                               ("quaternion", QUATERNION)) if any(c in header for c in cols)]
    if len(kinds) > 1:
        raise MeasurementError(f"orientation given twice ({' and '.join(kinds)}): give one of "
                               "roll/pitch/yaw or a quaternion", source=src)
    kind = kinds[0] if kinds else None
    ocols = orientation_columns(kind)
    lack = [c for c in ocols if c not in header]
    if lack:
        raise MeasurementError(f"orientation columns incomplete: missing {', '.join(lack)}",
                               source=src)
    seed_cols = _joint_columns(src, header, list(joint_names))
    cols = [header.index(c) for c in POSITION + tuple(ocols)] + (seed_cols or [])
    v = table_numbers(src, header, body, linenos, cols)
    p = v[:, :3]
    R = None
    if kind == "quaternion":
        qv = v[:, 3:7]
        norm = np.linalg.norm(qv, axis=1)
        bad = np.flatnonzero(np.abs(norm - 1) > QUATERNION_NORM_TOLERANCE)
        if bad.size:
            raise MeasurementError(f"quaternion (qw, qx, qy, qz) of norm {norm[bad[0]]:.9g}, not "
                                   "a unit quaternion", source=src, row=int(linenos[bad[0]]))
        qv = qv / norm[:, None]
        R = np.array([pin.Quaternion(w, x, y, z).toRotationMatrix() for w, x, y, z in qv])
    elif kind is not None:
        a = v[:, 3:6] if kind == "rpy_rad" else np.deg2rad(v[:, 3:6])
        R = rpy_to_matrix(a)
    seeds = v[:, 3 + len(ocols):] if seed_cols else None
    return Targets(p, R, seeds, linenos, src, kind, _ids(src, header, body, linenos))


def _ids(src, header, body, linenos) -> list | None:
    """The ``pose`` column's ids (non-empty, unique), or None without that column."""
    if "pose" not in header:
        return None
    c = header.index("pose")
    ids: list[str] = []
    first: dict[str, int] = {}  # pose id: its row
    for line, row in zip(body, linenos, strict=True):
        cells = next(csv.reader([line]))
        pid = cells[c].strip() if c < len(cells) else ""
        if not pid:
            raise MeasurementError("an empty pose id", source=src, row=int(row), column="pose")
        if pid in first:
            raise MeasurementError(f"pose {pid!r} appears twice (rows {first[pid]} and {row}); "
                                   "a target's id is unique", source=src, row=int(row),
                                   column="pose")
        first[pid] = int(row)
        ids.append(pid)
    return ids


def read_program(path, joint_names) -> tuple[np.ndarray, np.ndarray]:
    """(waypoints (N, n) [rad, m], their rows) of a program CSV: one column per reading
    named as the robot's joints; other columns are ignored."""
    src = str(path)
    header, body, linenos = read_table(path, "program CSV")
    cols = _joint_columns(src, header, list(joint_names))
    if cols is None:
        raise MeasurementError("no joint column; a program has one column per joint: "
                               + ", ".join(joint_names), source=src)
    return table_numbers(src, header, body, linenos, cols), linenos


def orientation_columns(kind: str | None) -> tuple:
    if kind is None:
        return ()
    return {"rpy_deg": RPY["deg"], "rpy_rad": RPY["rad"], "quaternion": QUATERNION}.get(kind, ())


def orientation_values(R: np.ndarray, kind: str | None) -> np.ndarray:
    """(N, 3 or 4) the rotations R written as ``kind`` (``orientation_columns``)."""
    if kind is None:
        return np.zeros((len(R), 0))
    if kind == "quaternion":
        out = []
        for Ri in R:
            q = pin.Quaternion(Ri)
            out.append([q.w, q.x, q.y, q.z] if q.w >= 0 else [-q.w, -q.x, -q.y, -q.z])
        return np.array(out)
    rpy = matrix_to_rpy(np.asarray(R).reshape(-1, 3, 3))
    return rpy if kind == "rpy_rad" else np.rad2deg(rpy)


def csv_text(header: list[str], rows) -> str:
    """CSV text: the header, then each row's values (floats exactly, repr)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        w.writerow([v if isinstance(v, (int, str, np.integer)) else repr(float(v)) for v in r])
    return buf.getvalue()
