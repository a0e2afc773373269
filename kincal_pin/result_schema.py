"""The result file's schema: version, keys, types, shapes; checked whenever a file is read.

A result file is input too (``kincal view``, ``kincal report``): someone may have edited or
truncated it. :func:`load_result` reads it and checks every key that the viewer and the
report use, and the shapes that tie them together (joint readings N x J, positions N x 3,
per-pose figures N), so that a bad file ends in one error naming the key, e.g.
``result.json: key 'data.train.markers[0].position_m': expected 23 rows of 3 numbers``.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

from .errors import KincalError

SCHEMA_VERSION = 1

#: a larger result file is refused before it is read. Measured: a UR10 result (full model,
#: positions and orientations) takes 1.06 kB per training pose with as many validation
#: poses, so this is about 240 000 poses; json.loads holds 2.5 times the file's size
MAX_RESULT_BYTES = 256 * 10**6


class ResultFileError(KincalError):
    """A result file that is missing, not JSON, of another version, or malformed."""


class _Bad(Exception):
    pass


#: the largest magnitude a result file's parameter values, translations, joint readings and
#: measured coordinates may have [m, rad, or the parameter's unit]: far beyond any robot or
#: calibration, and below where the rebuilt model breaks down (as ``dataset.MAGNITUDE_BOUND``)
MAGNITUDE_BOUND = 1e6


def _num(v, key, positive=False, bounded=False):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise _Bad(f"key {key!r}: expected a finite number, got {v!r:.60}")
    if bounded and abs(v) > MAGNITUDE_BOUND:
        raise _Bad(f"key {key!r}: {v:.6g} is beyond any physical value (|value| <= "
                   f"{MAGNITUDE_BOUND:g} [m, rad])")
    if positive and v <= 0:
        raise _Bad(f"key {key!r}: expected a positive number, got {v!r}")
    return v


def _type(v, t, key, what):
    if not isinstance(v, t) or (t is int and isinstance(v, bool)):
        raise _Bad(f"key {key!r}: expected {what}, got {type(v).__name__}")
    return v


def _get(d, k, key):
    if not isinstance(d, dict):
        raise _Bad(f"key {key!r}: expected an object")
    if k not in d:
        full = f"{key}.{k}" if key else k
        raise _Bad(f"key {full!r} missing")
    return d[k]


def _matrix(v, key, rows, cols, bounded=False):
    if not isinstance(v, list) or (rows is not None and len(v) != rows):
        raise _Bad(f"key {key!r}: expected {rows if rows is not None else 'N'} rows of {cols} numbers")
    for i, r in enumerate(v):
        if not isinstance(r, list) or len(r) != cols:
            raise _Bad(f"key {key!r}: row {i} is not {cols} numbers")
        for x in r:
            _num(x, f"{key}[{i}]", bounded=bounded)
    return v


def _vector(v, key, n, optional=False):
    if v is None and optional:
        return v
    if not isinstance(v, list) or (n is not None and len(v) != n):
        raise _Bad(f"key {key!r}: expected a list of {n} numbers")
    for i, x in enumerate(v):
        _num(x, f"{key}[{i}]")
    return v


def _se3(v, key):
    H = _matrix(_get(v, "matrix", key), f"{key}.matrix", 4, 4)
    R = [r[:3] for r in H[:3]]
    for i in range(3):
        for j in range(3):
            dot = sum(R[k][i] * R[k][j] for k in range(3))
            if abs(dot - (i == j)) > 1e-6:
                raise _Bad(f"key {key + '.matrix'!r}: the rotation part is not orthonormal")
    if any(abs(a - b) > 1e-9 for a, b in zip(H[3], (0, 0, 0, 1))):
        raise _Bad(f"key {key + '.matrix'!r}: last row must be 0 0 0 1")
    for i in range(3):
        _num(H[i][3], f"{key}.matrix[{i}]", bounded=True)


def _measurements(m, key) -> int:
    names = _type(_get(m, "joint_names", key), list, f"{key}.joint_names", "a list of joint names")
    for i, n in enumerate(names):
        _type(n, str, f"{key}.joint_names[{i}]", "a string")
    q = _get(m, "q_rad", key)
    if not isinstance(q, list) or not q:
        raise _Bad(f"key {key + '.q_rad'!r}: expected a non-empty list of rows")
    n = len(q)
    _matrix(q, f"{key}.q_rad", n, len(names), bounded=True)
    payload = m.get("payload_kg", 0.0)
    if (isinstance(payload, bool) or not isinstance(payload, (int, float))
            or not math.isfinite(payload) or payload < 0):
        raise _Bad(f"key {key + '.payload_kg'!r}: expected a mass >= 0 [kg], got {payload!r}")
    markers = _type(_get(m, "markers", key), list, f"{key}.markers", "a list")
    if not markers:
        raise _Bad(f"key {key + '.markers'!r}: no marker")
    for i, mk in enumerate(markers):
        k = f"{key}.markers[{i}]"
        _type(_get(mk, "index", k), int, f"{k}.index", "an integer")
        _type(_get(mk, "frame", k), str, f"{k}.frame", "a link name")
        if mk.get("contact") is not None:  # a tool-point marker (plane, point, distance)
            if mk["contact"] not in ("plane", "point", "distance"):
                raise _Bad(f"key {k + '.contact'!r}: {mk['contact']!r} is not plane, point or "
                           "distance")
            _vector(_get(mk, "target", k), f"{k}.target", n)
            _vector(mk.get("distance_m"), f"{k}.distance_m", n,
                    optional=mk["contact"] != "distance")
            continue
        if _get(mk, "position_m", k) is not None:
            _matrix(mk["position_m"], f"{k}.position_m", n, 3, bounded=True)
        if _get(mk, "rpy_rad", k) is not None:
            _matrix(mk["rpy_rad"], f"{k}.rpy_rad", n, 3, bounded=True)
        if mk["position_m"] is None and mk["rpy_rad"] is None:
            raise _Bad(f"key {k!r}: neither position_m nor rpy_rad")
    return n


def _stats(v, key):
    for s in ("rms", "mean", "max", "std"):
        _num(_get(v, s, key), f"{key}.{s}")


def _metrics(v, key, n):
    if v is None:
        return
    p = _get(v, "position_m", key)
    for a in ("norm", "x", "y", "z") if p is not None else ():
        _stats(_get(p, a, f"{key}.position_m"), f"{key}.position_m.{a}")
    o = _get(v, "orientation_rad", key)
    if o is not None:
        for a in ("norm", "rx", "ry", "rz"):
            _stats(_get(o, a, f"{key}.orientation_rad"), f"{key}.orientation_rad.{a}")


def validate(d) -> None:
    """Raise _Bad naming the first key that is missing or malformed."""
    if not isinstance(d, dict):
        raise _Bad("the top level is not a JSON object")
    ver = _get(d, "schema_version", "")
    if ver != SCHEMA_VERSION:
        raise _Bad(f"schema_version {ver!r}; this kincal_pin reads version {SCHEMA_VERSION}")
    r = _get(d, "robot", "")
    for k in ("name", "source"):
        _type(_get(r, k, "robot"), str, f"robot.{k}", "a string")
    load = _get(r, "load", "robot")
    _type(load, dict, "robot.load", "an object")
    _type(_get(load, "source", "robot.load"), str, "robot.load.source", "a string")
    for i, p in enumerate(_type(load.get("package_dirs", []), list, "robot.load.package_dirs", "a list")):
        _type(p, str, f"robot.load.package_dirs[{i}]", "a string")
    for k, v in _type(load.get("xacro_args", {}), dict, "robot.load.xacro_args", "an object").items():
        _type(v, str, f"robot.load.xacro_args.{k}", "a string")
    from .parameters import models
    if _get(d, "params", "") not in models.MODELS:
        raise _Bad(f"key 'params': {d['params']!r} is not one of {', '.join(models.names())}")
    if d.get("residual", "pose") not in ("pose", "ik"):
        raise _Bad(f"key 'residual': {d['residual']!r} is not pose or ik")
    for k in ("n_train_poses", "n_validation_poses"):
        _type(_get(d, k, ""), int, k, "an integer")
    for where in (d, d.get("frames_only") or {}):
        for name, v in _type(where.get("targets", {}), dict, "targets", "an object").items():
            if len(_vector(v, f"targets.{name}", None)) not in (3, 4):
                raise _Bad(f"key 'targets.{name}': expected 3 (a point) or 4 (a plane) numbers")
    for i, m in enumerate(_type(_get(d, "markers", ""), list, "markers", "a list")):
        _type(_get(m, "index", f"markers[{i}]"), int, f"markers[{i}].index", "an integer")
        _type(_get(m, "link", f"markers[{i}]"), str, f"markers[{i}].link", "a string")
        _type(_get(m, "orientation", f"markers[{i}]"), bool, f"markers[{i}].orientation", "true/false")
    s = _get(d, "sigmas", "")
    _num(_get(s, "position_m", "sigmas"), "sigmas.position_m", positive=True)
    _num(_get(s, "orientation_rad", "sigmas"), "sigmas.orientation_rad", positive=True)
    _type(_get(s, "estimated_from_residuals", "sigmas"), bool, "sigmas.estimated_from_residuals", "true/false")
    ida = _get(d, "identifiability", "")
    for k in ("n_requested", "rank"):
        _type(_get(ida, k, "identifiability"), int, f"identifiability.{k}", "an integer")
    _num(_get(ida, "condition_number", "identifiability"), "identifiability.condition_number")
    for i, x in enumerate(_type(_get(ida, "dropped", "identifiability"), list, "identifiability.dropped", "a list")):
        k = f"identifiability.dropped[{i}]"
        _type(_get(x, "name", k), str, f"{k}.name", "a string")
        _type(_get(x, "reason", k), str, f"{k}.reason", "a string")
        for j, c in enumerate(_type(_get(x, "combined_with", k), list, f"{k}.combined_with", "a list")):
            if not (isinstance(c, list) and len(c) == 2 and isinstance(c[0], str)):
                raise _Bad(f"key '{k}.combined_with[{j}]': expected [name, coefficient]")
            _num(c[1], f"{k}.combined_with[{j}]")
    unc = d.get("uncertainty")  # (absent in results written before it was checked)
    if unc is not None:
        _type(unc, dict, "uncertainty", "an object")
        _type(_get(unc, "ok", "uncertainty"), bool, "uncertainty.ok", "true/false")
        _type(_get(unc, "problem", "uncertainty"), str, "uncertainty.problem", "a string")
    unreliable = unc is not None and not unc["ok"]
    for i, p in enumerate(_type(_get(d, "parameters", ""), list, "parameters", "a list")):
        k = f"parameters[{i}]"
        for f in ("name", "unit", "group"):
            _type(_get(p, f, k), str, f"{k}.{f}", "a string")
        if abs(_num(_get(p, "value", k), f"{k}.value")) > MAGNITUDE_BOUND:
            raise _Bad(f"key '{k}.value': {p['value']:.6g} is no physical correction of "
                       f"{p.get('name')!r} (|value| <= {MAGNITUDE_BOUND:g} [m, rad])")
        _type(_get(p, "identifiable", k), bool, f"{k}.identifiable", "true/false")
        if p["identifiable"] and not (p.get("std") is None and unreliable):
            _num(_get(p, "std", k), f"{k}.std")
    for i, c in enumerate(_type(_get(d, "correlations", ""), list, "correlations", "a list")):
        if not (isinstance(c, list) and len(c) == 3 and all(isinstance(x, str) for x in c[:2])):
            raise _Bad(f"key 'correlations[{i}]': expected [name, name, coefficient]")
        _num(c[2], f"correlations[{i}]")
    _se3(_get(d, "base_in_sensor", ""), "base_in_sensor")
    mk = _type(_get(d, "marker_on_link", ""), dict, "marker_on_link", "an object")
    fo = _get(d, "frames_only", "")
    _se3(_get(fo, "base_in_sensor", "frames_only"), "frames_only.base_in_sensor")
    fo_mk = _type(_get(fo, "marker_on_link", "frames_only"), dict, "frames_only.marker_on_link", "an object")
    indices = {str(m["index"]) for m in d["markers"]}
    for name, table in (("marker_on_link", mk), ("frames_only.marker_on_link", fo_mk)):
        if set(table) != indices:
            raise _Bad(f"key {name!r}: markers {sorted(table)} do not match the markers "
                       f"{sorted(indices)}")
        for k, v in table.items():
            _se3(v, f"{name}.{k}")
    data = _get(d, "data", "")
    sizes = {"train": _measurements(_get(data, "train", "data"), "data.train")}
    if data.get("validation") is not None:
        sizes["validation"] = _measurements(data["validation"], "data.validation")
    for split in sizes:
        got = {str(m["index"]) for m in data[split]["markers"]}
        if got != indices:
            raise _Bad(f"key 'data.{split}.markers': markers {sorted(got)} do not match the "
                       f"markers {sorted(indices)}")
    sol = _get(d, "solver", "")
    _type(_get(sol, "converged", "solver"), bool, "solver.converged", "true/false")
    _type(_get(sol, "message", "solver"), str, "solver.message", "a string")
    _type(_get(sol, "nfev", "solver"), int, "solver.nfev", "an integer")
    _num(_get(sol, "cost", "solver"), "solver.cost")
    _vector(_get(sol, "history", "solver"), "solver.history", None)
    met = _get(d, "metrics", "")
    for model in ("nominal", "frames", "calibrated"):
        m = _get(met, model, "metrics")
        for split, n in (("train", sizes["train"]), ("validation", sizes.get("validation"))):
            key = f"metrics.{model}"
            v = m.get(split) if isinstance(m, dict) else None
            if split == "train" or v is not None:
                _metrics(_get(m, split, key), f"{key}.{split}", n)
            pp = m.get(f"{split}_per_pose") if isinstance(m, dict) else None
            if split == "train" or pp is not None:
                pp = _get(m, f"{split}_per_pose", key)
                _vector(_get(pp, "position_m", f"{key}.{split}_per_pose"),
                        f"{key}.{split}_per_pose.position_m", n, optional=True)
                _vector(_get(pp, "orientation_rad", f"{key}.{split}_per_pose"),
                        f"{key}.{split}_per_pose.orientation_rad", n, optional=True)
    sel = d.get("selection")
    if sel is not None:
        _type(_get(sel, "scheme", "selection"), str, "selection.scheme", "a string")
        _type(_get(sel, "chosen", "selection"), str, "selection.chosen", "a string")
        for i, t in enumerate(_type(sel.get("tie", []), list, "selection.tie", "a list")):
            _type(t, str, f"selection.tie[{i}]", "a model name")
        for i, c in enumerate(_type(_get(sel, "candidates", "selection"), list, "selection.candidates", "a list")):
            k = f"selection.candidates[{i}]"
            _type(_get(c, "kind", k), str, f"{k}.kind", "a string")
            if _get(c, "score", k) is not None:
                _num(c["score"], f"{k}.score")
                _num(_get(c, "position_rms_m", k), f"{k}.position_rms_m")
                _type(_get(c, "n_parameters", k), int, f"{k}.n_parameters", "an integer")
                _type(_get(c, "n_identifiable", k), int, f"{k}.n_identifiable", "an integer")
                _num(_get(c, "n_effective", k), f"{k}.n_effective")
                _num(_get(c, "score_se", k), f"{k}.score_se")
                if c.get("orientation_rms_rad") is not None:
                    _num(c["orientation_rms_rad"], f"{k}.orientation_rms_rad")
            else:
                _type(c.get("note", ""), str, f"{k}.note", "a string")
    for i, n in enumerate(_type(_get(d, "notes", ""), list, "notes", "a list")):
        _type(n, str, f"notes[{i}]", "a string")
    for i, n in enumerate(_type(d.get("diagnostics", []), list, "diagnostics", "a list")):
        _type(n, dict, f"diagnostics[{i}]", "an object")
        _type(_get(n, "message", f"diagnostics[{i}]"), str, f"diagnostics[{i}].message", "a string")


def check_result(d, source: str = "result") -> dict:
    """Validate a result dict; raise ResultFileError naming ``source`` and the bad key."""
    try:
        validate(d)
    except _Bad as exc:
        raise ResultFileError(f"{source}: not a valid kincal result file: {exc}") from None
    return d


def load_result(path: str | os.PathLike) -> dict:
    """Read and validate a result file (``CalibrationResult.to_json``)."""
    from .io.files import InputFileError, read_input_bytes

    path = Path(path)
    if not path.exists():
        raise ResultFileError(f"{path}: no such result file")
    if path.is_dir():
        raise ResultFileError(f"{path}: is a folder, not a result file")
    try:  # a regular file only (a pipe or a device would block or never end), of bounded size
        raw = read_input_bytes(path, "result file", MAX_RESULT_BYTES,
                               "; to read it deliberately, raise "
                               "kincal_pin.result_schema.MAX_RESULT_BYTES")
    except InputFileError as exc:
        raise ResultFileError(str(exc)) from None
    try:
        d = json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise ResultFileError(f"{path}: not a text file (expected a kincal result .json)") from None
    except RecursionError:
        raise ResultFileError(f"{path}: not a kincal result file: its JSON is nested too "
                              "deeply") from None
    except json.JSONDecodeError as exc:
        raise ResultFileError(f"{path}: not JSON: {exc.msg} at line {exc.lineno}, column "
                              f"{exc.colno}") from None
    return check_result(d, str(path))
