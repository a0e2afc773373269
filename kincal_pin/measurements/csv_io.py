"""The CSV contract (compatible with FIGAROH's calibration files).

- one column per joint, named exactly as in the URDF [rad] (prismatic joints [m]);
- per marker k: ``x{k}, y{k}, z{k}`` [m] in the sensor frame and optionally
  ``phix{k}, phiy{k}, phiz{k}`` [rad], roll-pitch-yaw (R = Rz(phiz) Ry(phiy) Rx(phix));
  the phi columns alone are an orientation-only sensor (an attitude sensor on a wrist);
- or, for a tool point on marker k's link against an unknown target (no sensor):
  ``plane{k}`` (the number of the plane it touches), ``point{k}`` (the number of the fixed
  point it touches) or ``dist{k}`` [m] (a ball bar's or cable sensor's distance to a pivot,
  with ``pivot{k}`` its number, optional): ``measurements/plane.py``, ``fixed_point.py``,
  ``distance.py``;
- any other column is ignored, with a note naming it; a column that is a marker column but
  for its case (``X1``, ``PHIX1``) is ignored with a warning: marker columns are lower case;
- lines starting with ``#`` before the header are comments, skipped with a note (not after
  it); line endings may be LF, CRLF or CR alone; a quoted field may not span lines;
- every value must be finite and of a physical magnitude: ``|value| <= 1e6`` (m, rad).

Row numbers in messages count the file's lines: the header is row 1 unless comment or
blank lines come before it.
"""

from __future__ import annotations

import csv
import io
import os
import re
from pathlib import Path

import numpy as np

from ..errors import MeasurementError, UnknownJoint
from ..rotations import matrix_to_rpy, rpy_to_matrix
from .dataset import MAGNITUDE_BOUND, MarkerData, Measurements

#: column names that mark the rows as a time series (acquisition order)
TIME_COLUMNS = ("t", "time", "timestamp", "stamp", "time_s")
_MARKER_COL = re.compile(r"^(x|y|z|phix|phiy|phiz|plane|point|dist|pivot)([0-9]+)$", re.ASCII)
_MARKER_COL_ANY_CASE = re.compile(r"^(x|y|z|phix|phiy|phiz|plane|point|dist|pivot)([0-9]+)$",
                                  re.ASCII | re.IGNORECASE)
#: the tool-point kinds' columns (``measurements.kinds``): the column that says the kind
_CONTACT_COLS = {"plane": "plane", "point": "point", "dist": "distance"}
#: what a number may look like in a cell: ASCII digits, optional sign, point and exponent
_NUMBER = re.compile(r"^\s*[+-]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?\s*$", re.ASCII)
_NONFINITE = re.compile(r"^\s*[+-]?(nan|inf|infinity)\s*$", re.IGNORECASE)


def _data_end(raw: bytes, start: int) -> int:
    """Index after the last byte of data: trailing blanks and newlines excluded."""
    stop = len(raw)
    while stop > start and raw[stop - 1] in b" \t\r\n":
        stop -= 1
    return stop


_STARTS_BLANK = np.zeros(256, bool)
_STARTS_BLANK[[ord(c) for c in "\n\r, \t"]] = True


def _maybe_blank_lines(raw: bytes, start: int) -> bool:
    """True if a line after ``start`` may be blank (it starts with a newline, space, tab or
    comma) before the end of the data: one vectorized pass, erring on the side of True."""
    stop = _data_end(raw, start)
    if stop <= start:
        return False
    b = np.frombuffer(raw, np.uint8, count=stop - start, offset=start)
    after = np.flatnonzero(b[:-1] == 10) + 1
    return bool(_STARTS_BLANK[b[0]] or np.any(_STARTS_BLANK[b[after]]))


def _looks_like_joint(name: str) -> bool:
    return "joint" in name.lower()


def _cells(line: str) -> list[str]:
    return next(csv.reader([line]))


def _open_quote(line: str) -> int | None:
    """0-based column of a quoted field that the line opens and does not close, else None
    (as Python's csv reads it: a quote opens a field only at its start; "" inside is one)."""
    if '"' not in line:
        return None
    state, col = "start", 0  # start of a field, unquoted, quoted, quote seen inside quoted
    for ch in line:
        if state == "quoted":
            if ch == '"':
                state = "quote"
        elif state == "quote" and ch == '"':
            state = "quoted"
        elif ch == ",":
            state, col = "start", col + 1
        elif ch == '"' and state == "start":
            state = "quoted"
        else:
            state = "unquoted"
    return col if state == "quoted" else None


def _check_quotes(src, lines, linenos, header) -> None:
    """A quoted field that spans lines, named by its row and column (csv would otherwise
    give a cell count)."""
    for line, lineno in zip(lines, linenos, strict=True):
        c = _open_quote(line)
        if c is not None:
            name = header[c] if header is not None and c < len(header) else f"{c + 1}"
            raise MeasurementError("a quoted field spans lines (a newline inside quotes); "
                                   "write each row on one line", source=src, row=int(lineno),
                                   column=name)


def _check_magnitude(src, values, linenos, header, used) -> None:
    """Values beyond any physical measurement (|value| > MAGNITUDE_BOUND [m, rad]), named by
    row and column: later they would only show up as absurd sigmas."""
    if values.size and max(values.max(), -values.min()) > MAGNITUDE_BOUND:  # no copy
        i, j = np.argwhere(np.abs(values) > MAGNITUDE_BOUND)[0]
        raise MeasurementError(f"{values[i, j]:.6g} is beyond any physical value (|value| <= "
                               f"{MAGNITUDE_BOUND:g} [m, rad])", source=src,
                               row=int(linenos[i]), column=header[used[j]])


def _skip_comments(raw: bytes, pos: int, lineno: int):
    """(pos, lineno, n_comments) after the lines starting with '#' (and blank lines) that
    come before the header."""
    n = 0
    while pos < len(raw):
        end = raw.find(b"\n", pos)
        end = len(raw) if end < 0 else end
        line = raw[pos:end].strip(b" \t\r")
        if line.startswith(b"#"):
            n += 1
        elif line.strip(b","):
            break
        pos, lineno = end + 1, lineno + 1
    return pos, lineno, n


def _locate_bad_cell(src, lines, linenos, header, used) -> MeasurementError:
    """The first bad cell of the data (slow path, run only when the fast parse failed)."""
    for line, lineno in zip(lines, linenos, strict=False):
        if line.lstrip().startswith("#"):
            return MeasurementError("a line starting with '#': comment lines are allowed only "
                                    "before the header", source=src, row=int(lineno))
        r = _cells(line)
        if len(r) != len(header):
            return MeasurementError(f"{len(r)} cells for {len(header)} header columns",
                                    source=src, row=int(lineno))
        for c in used:
            cell = r[c]
            if _NONFINITE.match(cell):
                return MeasurementError(f"{cell!r} is not a finite number", source=src,
                                        row=int(lineno), column=header[c])
            if not _NUMBER.match(cell):
                what = "an empty cell" if not cell.strip() else f"{cell!r}"
                hint = ""
                if "_" in cell or not cell.isascii():
                    hint = " (write plain ASCII digits, no '_' separators)"
                elif "," in cell or ";" in cell:
                    hint = " (one number per cell; the decimal separator is '.')"
                return MeasurementError(f"{what} is not a number{hint}", source=src,
                                        row=int(lineno), column=header[c])
    return MeasurementError("cannot be read as numbers", source=src)


def _read_input(path: Path, what: str) -> bytes:
    """The bytes of an input CSV, which must be a regular file (a FIFO or a device such as
    ``/dev/zero`` is refused before reading: it would block or never end)."""
    from ..io.files import InputFileError, read_input_bytes
    try:
        return read_input_bytes(path, what)
    except InputFileError as exc:
        raise MeasurementError(exc.reason, source=str(path)) from None


def read_csv(path: str | os.PathLike, markers: dict[int, str],
             joint_names: list[str]) -> Measurements:
    """Read a measurement CSV (vectorized: 10⁶ rows in a few seconds).

    Args:
        path: the CSV file (UTF-8, a byte-order mark is accepted).
        markers: ``{k: link}``: the link or frame carrying marker k.
        joint_names: the robot's joint names (``Robot.joint_names``), to tell joint columns
            from others and to name them in errors.

    Errors name the file, the row (the file's line number; the header is row 1, blank lines
    count) and the column.
    """
    path = Path(path)
    src = str(path)
    if path.is_dir():
        raise MeasurementError("is a folder, not a CSV file", source=src)
    raw = _read_input(path, "CSV file")
    if b"\0" in raw:
        raise MeasurementError("not a text file (NUL bytes)", source=src)
    if not raw.isascii():
        try:
            raw.decode("utf-8-sig")
        except UnicodeDecodeError as exc:
            raise MeasurementError(f"not a UTF-8 text file (byte {exc.start})",
                                   source=src) from None
    if raw.startswith(b"\xef\xbb\xbf"):
        raw = raw[3:]
    if b"\r" in raw and raw.count(b"\r") != raw.count(b"\r\n"):
        # CR-only line endings (old Mac, some instruments): read as LF (CRLF is read as it is)
        raw = raw.replace(b"\r\n", b"\n").replace(b"\r", b"\n")
    # comment lines before the header are skipped; the header: the first line not blank
    pos, lineno, n_comments = _skip_comments(raw, 0, 0)
    header_line = None
    while pos < len(raw):
        end = raw.find(b"\n", pos)
        end = len(raw) if end < 0 else end
        lineno += 1
        if raw[pos:end].strip(b" \t\r,"):
            header_line = raw[pos:end].decode("utf-8")
            break
        pos = end + 1
    if header_line is None:
        raise MeasurementError("empty file", source=src)
    first = lineno - 1  # 0-based index of the header line
    _check_quotes(src, [header_line], [lineno], None)
    header = [h.strip() for h in _cells(header_line)]
    # fast path: no blank line and no quote after the header (the usual file): numpy reads
    # it in C; otherwise the lines are split in Python so that blank lines keep their numbers
    fast = raw.find(b'"', end + 1) < 0 and not _maybe_blank_lines(raw, end + 1)
    if fast:
        stop = _data_end(raw, end + 1)
        n_data = raw.count(b"\n", end + 1, stop) + 1 if stop > end + 1 else 0
        data_lines = None
        linenos = np.arange(lineno + 1, lineno + 1 + n_data)
    else:
        text = raw.decode("utf-8")
        lines = text.splitlines()
        blank = [not ln.strip().strip(",").strip() for ln in lines]
        keep = [i for i in range(first + 1, len(lines)) if not blank[i]]
        data_lines = [lines[i] for i in keep]
        linenos = np.array(keep, dtype=int) + 1
        _check_quotes(src, data_lines, linenos, header)
    if not len(linenos):
        raise MeasurementError("header only, no data rows", source=src, row=first + 1)

    joint_cols: dict[str, int] = {}  # joint name: column
    marker_cols: dict[int, dict[str, int]] = {}  # marker: {quantity (x, phiy, plane ...): column}
    seen: dict[str, int] = {}
    ignored: list[str] = []
    upper: list[str] = []
    for c, h in enumerate(header):
        if h and h in seen:
            raise MeasurementError(f"column {h!r} appears twice (columns {seen[h] + 1} and "
                                   f"{c + 1}); each column name once", source=src, row=first + 1)
        seen[h] = c
        m = _MARKER_COL.match(h)
        if h in joint_names:
            joint_cols[h] = c
        elif m:
            if m.group(2) != str(int(m.group(2))):
                raise MeasurementError(f"marker column {h!r}: write the marker number without "
                                       f"leading zeros ({m.group(1)}{int(m.group(2))})",
                                       source=src, row=first + 1, column=h)
            marker_cols.setdefault(int(m.group(2)), {})[m.group(1)] = c
        elif _looks_like_joint(h):
            raise UnknownJoint(h, joint_names, where=f"{src}, column {h!r}")
        elif _MARKER_COL_ANY_CASE.match(h):
            upper.append(h)
        else:
            ignored.append(h if h else f"(unnamed column {c + 1})")
    if not joint_cols:
        raise MeasurementError("no joint column; columns must be named as the robot's joints: "
                               + ", ".join(joint_names), source=src)
    case_note = ""
    if upper:
        lower = ", ".join(h.lower() for h in upper[:3]) + (", ..." if len(upper) > 3 else "")
        case_note = (f"marker columns are lower case: column(s) {', '.join(upper)} are not "
                     f"read ({lower} would be)")
    for k in markers:
        if k not in marker_cols:
            raise MeasurementError(f"marker {k} was given a link but the file has no x{k}, y{k}, "
                                   f"z{k} columns (marker columns: {sorted(marker_cols)})"
                                   + (f"; {case_note}" if case_note else ""), source=src)
    for k, cols in sorted(marker_cols.items()):
        if k not in markers:
            raise MeasurementError(f"marker {k} has columns but no link: say which link carries "
                                   f"it (--marker {k}=LINK, or markers={{{k}: 'link'}})",
                                   source=src)
        xyz = [a for a in "xyz" if a in cols]
        phis = [p for p in ("phix", "phiy", "phiz") if p in cols]
        contacts = [c for c in _CONTACT_COLS if c in cols]
        if contacts or "pivot" in cols:
            if len(contacts) != 1 or xyz or phis or ("pivot" in cols and contacts != ["dist"]):
                raise MeasurementError(
                    f"marker {k}: a tool-point marker has one of plane{k} (plane number), "
                    f"point{k} (point number) or dist{k} [m] (with pivot{k}, the pivot "
                    f"number, optional), and no x, y, z or phi columns; found "
                    + ", ".join(f"{c}{k}" for c in sorted(cols)), source=src)
            continue
        if len(xyz) != 3 and (xyz or not phis):  # orientation-only: phi columns, no x, y, z
            missing = next(a for a in "xyz" if a not in cols)
            raise MeasurementError(f"marker {k}: column {missing}{k} missing", source=src)
        if phis and len(phis) != 3:
            raise MeasurementError(f"marker {k}: orientation needs phix{k}, phiy{k}, phiz{k}; "
                                   f"found only {', '.join(p + str(k) for p in phis)}", source=src)

    used = sorted(list(joint_cols.values())
                  + [c for cols in marker_cols.values() for c in cols.values()])

    def lines_of_data():
        if data_lines is not None:
            return data_lines
        return raw[end + 1:].decode("utf-8").splitlines()

    try:
        if data_lines is not None:
            source: list[str] | io.BytesIO = data_lines
            skip = 0
        else:
            source, skip = io.BytesIO(raw), lineno
        values = np.loadtxt(source, delimiter=",", quotechar='"', usecols=used, dtype=float,
                            ndmin=2, comments=None, encoding="utf-8", skiprows=skip)
        # loadtxt accepts "nan", "inf", and rows with more or fewer cells than the header
        # beyond the used columns: check both
        if values.shape != (len(linenos), len(used)) or not np.all(np.isfinite(values)):
            raise ValueError
        if data_lines is None:
            ragged = raw.count(b",", end + 1) != (len(header) - 1) * len(linenos)
        else:
            ragged = any(len(_cells(ln)) != len(header) for ln in data_lines)
        if ragged:
            raise ValueError
    except ValueError:
        raise _locate_bad_cell(src, lines_of_data(), linenos, header, used) from None
    _check_magnitude(src, values, linenos, header, used)
    col = {c: i for i, c in enumerate(used)}

    names = list(joint_cols)
    q = values[:, [col[joint_cols[n]] for n in names]]
    mdata, notes = [], []
    for k in sorted(markers):
        cols = marker_cols[k]
        contact = next((c for c in _CONTACT_COLS if c in cols), None)
        if contact is not None:
            first = col[cols[contact]]
            ids = values[:, first] if contact != "dist" else (
                values[:, col[cols["pivot"]]] if "pivot" in cols else np.zeros(len(values)))
            kind = _CONTACT_COLS[contact]
            mdata.append(MarkerData(k, markers[k], None, None, contact=kind, target=ids,
                                    distance=values[:, first] if kind == "distance" else None))
            continue
        pos = values[:, [col[cols["x"]], col[cols["y"]], col[cols["z"]]]] if "x" in cols else None
        rot = None
        if "phix" in cols:
            rpy = values[:, [col[cols["phix"]], col[cols["phiy"]], col[cols["phiz"]]]]
            big = np.abs(rpy).max()
            if big > np.pi + 1e-6:
                notes.append(f"marker {k}: orientation columns reach {big:.1f}, beyond pi: they "
                             "look like degrees; roll-pitch-yaw is expected in radians")
            rot = rpy_to_matrix(rpy)
        mdata.append(MarkerData(k, markers[k], pos, rot))
    if upper:
        notes.append(f"{case_note}; rename them to use them")
    if ignored:
        notes.append(f"ignored column(s): {', '.join(ignored)}")
    if n_comments:
        notes.append(f"skipped {n_comments} comment line(s) starting with '#' before the header")
    time_cols = [h for h in header if h.lower() in TIME_COLUMNS]
    meas = Measurements(names, q, mdata, source=src, rows=linenos, notes=[],
                        ordered=bool(time_cols))
    if time_cols:
        notes.append(f"column {time_cols[0]!r} marks the rows as a time series: model choice holds "
                     "out contiguous blocks of poses")
    for n in notes:
        if n.startswith("marker"):
            meas._warn(n)
        else:
            meas.notes.append(n)
    return meas


def write_csv(meas: Measurements, path: str | os.PathLike, overwrite: bool = False,
              protect=(), extra: dict | None = None) -> Path:
    """Write measurements in the CSV contract (marker columns first, then joints).

    Numbers are written with 17 significant digits (they read back exactly); column names
    that need it are quoted. ``protect``: files that must not be replaced (the run's inputs).
    ``extra``: {name: (N,) values} columns written after the joints (a time column, the
    spreads of a recording's poses); the reader ignores them with a note, a time column
    marks the rows as a time series.
    """
    from ..io.files import atomic_write_text

    header, cols = [], []
    for m in meas.markers:
        if m.contact is not None:  # a tool-point marker: its target number (and distance)
            assert m.target is not None  # (a tool-point marker's targets)
            if m.contact == "distance":
                assert m.distance is not None
                header += [f"dist{m.index}", f"pivot{m.index}"]
                cols.append(np.column_stack([m.distance, m.target]))
            else:
                header.append(f"{m.contact}{m.index}")
                cols.append(m.target[:, None].astype(float))
            continue
        if m.position is not None:
            header += [f"x{m.index}", f"y{m.index}", f"z{m.index}"]
            cols.append(m.position)
        if m.rotation is not None:
            header += [f"phix{m.index}", f"phiy{m.index}", f"phiz{m.index}"]
            cols.append(matrix_to_rpy(m.rotation))
    header += meas.joint_names
    cols.append(meas.q)
    for name, values in (extra or {}).items():
        header.append(name)
        cols.append(np.asarray(values, float).reshape(len(meas), 1))
    table = np.hstack(cols)
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(header)
    np.savetxt(buf, table, delimiter=",", fmt="%.17g")
    return atomic_write_text(path, buf.getvalue(), overwrite=overwrite, protect=protect)


def read_table(path, what: str = "CSV file") -> tuple[list[str], list[str], np.ndarray]:
    """(header, data lines, their line numbers) of a small CSV (comments before the header,
    blank lines skipped; the file checked as every input is). For files of joint values,
    targets or programs; the measurement reader (``read_csv``) has its own vectorized path."""
    path = Path(path)
    src = str(path)
    if path.is_dir():
        raise MeasurementError("is a folder, not a CSV file", source=src)
    try:
        text = _read_input(path, what).decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise MeasurementError(f"not a UTF-8 text file (byte {exc.start})", source=src) from None
    if "\0" in text:
        raise MeasurementError("not a text file (NUL bytes)", source=src)
    lines = text.splitlines()
    keep = [i for i, ln in enumerate(lines) if ln.strip().strip(",").strip()]
    while keep and lines[keep[0]].lstrip().startswith("#"):  # comments before the header
        keep.pop(0)
    if len(keep) < 2:
        raise MeasurementError("needs a header and at least one row", source=src)
    _check_quotes(src, [lines[keep[0]]], [keep[0] + 1], None)
    header = [h.strip() for h in _cells(lines[keep[0]])]
    body = [lines[i] for i in keep[1:]]
    linenos = np.array(keep[1:]) + 1
    _check_quotes(src, body, linenos, header)
    return header, body, linenos


def table_numbers(src: str, header, body, linenos, cols) -> np.ndarray:
    """(N, len(cols)) finite numbers of physical magnitude from the columns ``cols`` (their
    indices in ``header``) of ``read_table``'s lines; the first bad cell named by row and
    column (a row of another length than the header too)."""
    try:
        if any(len(_cells(ln)) != len(header) for ln in body):
            raise ValueError
        q = np.loadtxt(body, delimiter=",", usecols=cols, ndmin=2, comments=None,
                       quotechar='"')
        if not np.all(np.isfinite(q)):
            raise ValueError
    except ValueError:
        raise _locate_bad_cell(src, body, linenos, header, cols) from None
    _check_magnitude(src, q, linenos, header, cols)
    return q


def csv_header(path) -> list[str]:
    """The column names of a CSV (after its comment lines), checked as ``read_joint_csv``."""
    return read_table(path)[0]


def read_joint_csv(path, joint_names: list[str], what: str = "joint") -> np.ndarray:
    """(N, J) joint values [rad, m] from a CSV of joint columns (e.g. candidate
    configurations for planning), one column per joint in ``joint_names``' order; ``what``
    names the columns in the messages (any numeric columns: "rail", "sensed joint")."""
    src = str(path)
    header, body, linenos = read_table(path)
    missing = [n for n in joint_names if n not in header]
    if missing:
        raise MeasurementError(f"missing {what} column(s) {', '.join(missing)}", source=src)
    return table_numbers(src, header, body, linenos, [header.index(n) for n in joint_names])
