"""The CSV contract (compatible with FIGAROH's calibration files).

- one column per joint, named exactly as in the URDF [rad] (prismatic joints [m]);
- per marker k: ``x{k}, y{k}, z{k}`` [m] in the sensor frame and optionally
  ``phix{k}, phiy{k}, phiz{k}`` [rad], roll-pitch-yaw (R = Rz(phiz) Ry(phiy) Rx(phix));
- any other column is ignored, with a note naming it.

Row numbers in messages count the header as row 1.
"""

from __future__ import annotations

import csv
import os
import re
from pathlib import Path

import numpy as np

from ..errors import MeasurementError, UnknownJoint
from .dataset import MarkerData, Measurements, matrices_to_rpy, rpy_to_matrices

_MARKER_COL = re.compile(r"^(x|y|z|phix|phiy|phiz)(\d+)$")


def _looks_like_joint(name: str) -> bool:
    return "joint" in name.lower()


def read_csv(path: str | os.PathLike, markers: dict[int, str], joint_names: list[str]) -> Measurements:
    """Read a measurement CSV.

    Args:
        path: the CSV file.
        markers: ``{k: link}``: the link or frame carrying marker k.
        joint_names: the robot's joint names (``Robot.joint_names``), to tell joint columns
            from others and to name them in errors.
    """
    path = Path(path)
    src = str(path)
    try:
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))
    except OSError as exc:
        raise MeasurementError(f"cannot read: {exc.strerror or exc}", source=src) from exc
    except UnicodeDecodeError as exc:
        raise MeasurementError("not a text file", source=src) from exc
    rows = [r for r in rows if any(c.strip() for c in r)]
    if not rows:
        raise MeasurementError("empty file", source=src)
    header = [h.strip() for h in rows[0]]
    body = rows[1:]
    if not body:
        raise MeasurementError("header only, no data rows", source=src)

    joint_cols, marker_cols, ignored = {}, {}, []
    for c, h in enumerate(header):
        m = _MARKER_COL.match(h)
        if h in joint_names:
            joint_cols[h] = c
        elif m:
            marker_cols.setdefault(int(m.group(2)), {})[m.group(1)] = c
        elif _looks_like_joint(h):
            raise UnknownJoint(h, joint_names, where=f"{src}, column {h!r}")
        else:
            ignored.append(h)
    if not joint_cols:
        raise MeasurementError("no joint column; columns must be named as the robot's joints: "
                               + ", ".join(joint_names), source=src)
    for k in markers:
        if k not in marker_cols:
            raise MeasurementError(f"marker {k} was given a link but the file has no x{k}, y{k}, "
                                   f"z{k} columns (marker columns: {sorted(marker_cols)})",
                                   source=src)
    for k, cols in sorted(marker_cols.items()):
        if k not in markers:
            raise MeasurementError(f"marker {k} has columns but no link: say which link carries "
                                   f"it (--marker {k}=LINK, or markers={{{k}: 'link'}})", source=src)
        for a in "xyz":
            if a not in cols:
                raise MeasurementError(f"marker {k}: column {a}{k} missing", source=src)
        phis = [p for p in ("phix", "phiy", "phiz") if p in cols]
        if phis and len(phis) != 3:
            raise MeasurementError(f"marker {k}: orientation needs phix{k}, phiy{k}, phiz{k}; "
                                   f"found only {', '.join(p + str(k) for p in phis)}", source=src)

    values = np.empty((len(body), len(header)))
    for i, r in enumerate(body):
        rownum = i + 2
        if len(r) != len(header):
            raise MeasurementError(f"{len(r)} cells for {len(header)} header columns",
                                   source=src, row=rownum)
        for c, cell in enumerate(r):
            if header[c] in ignored:
                values[i, c] = np.nan
                continue
            try:
                values[i, c] = float(cell)
            except ValueError:
                raise MeasurementError(f"{cell!r} is not a number", source=src, row=rownum,
                                       column=header[c]) from None
            if not np.isfinite(values[i, c]):
                raise MeasurementError(f"{cell!r} is not a finite number", source=src,
                                       row=rownum, column=header[c])

    names = list(joint_cols)
    q = values[:, [joint_cols[n] for n in names]]
    mdata = []
    for k in sorted(markers):
        cols = marker_cols[k]
        pos = values[:, [cols["x"], cols["y"], cols["z"]]]
        rot = None
        if "phix" in cols:
            rot = rpy_to_matrices(values[:, [cols["phix"], cols["phiy"], cols["phiz"]]])
        mdata.append(MarkerData(k, markers[k], pos, rot))
    notes = [f"ignored column(s): {', '.join(ignored)}"] if ignored else []
    return Measurements(names, q, mdata, source=src, rows=np.arange(2, len(body) + 2), notes=notes)


def write_csv(meas: Measurements, path: str | os.PathLike, overwrite: bool = False,
              protect=()) -> Path:
    """Write measurements in the CSV contract (marker columns first, then joints).

    ``protect``: files that must not be replaced (the inputs of the run)."""
    from ..io.files import atomic_write_text

    header, cols = [], []
    for m in meas.markers:
        header += [f"x{m.index}", f"y{m.index}", f"z{m.index}"]
        cols.append(m.position)
        if m.rotation is not None:
            header += [f"phix{m.index}", f"phiy{m.index}", f"phiz{m.index}"]
            cols.append(matrices_to_rpy(m.rotation))
    header += meas.joint_names
    cols.append(meas.q)
    table = np.hstack(cols)
    lines = [",".join(header)] + [",".join(repr(float(v)) for v in row) for row in table]
    return atomic_write_text(path, "\n".join(lines) + "\n", overwrite=overwrite, protect=protect)
