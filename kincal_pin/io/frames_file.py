"""A file of registered frames: placements known from elsewhere (a tracker's registration of
the robot base, a marker's mounting measured on a CMM), fixed in a calibration
(``calibrate(known_base=, known_markers=)``, ``kincal calibrate --known-frames``).

YAML (or JSON, which is YAML), read by the package's own plain-data loader::

    base:                      # the robot base in the sensor frame
      xyz_m: [1.0, 0.2, -0.3]
      rpy_deg: [0.0, 0.0, 90.0]    # roll, pitch, yaw (or rpy_rad)
    markers:                   # marker K on its link
      1: {xyz_m: [0.0, 0.0, 0.1]}  # rpy omitted: no rotation

A frame is also read as ``matrix`` (a 4 x 4 homogeneous transform), and a result file
(``base_in_sensor``, ``marker_on_link``) or a simulation's truth (``kincal simulate
--truth``) is itself a frames file. Every bad entry is one ``FramesFileError`` naming the
file and the key.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ..errors import KincalError

#: top-level keys: ours, and those of a result file / a simulation's truth
BASE_KEYS = ("base", "base_in_sensor")
MARKER_KEYS = ("markers", "marker_on_link")


class FramesFileError(KincalError):
    """A frames file that is not what the module docstring describes; names file and key."""


@dataclass(frozen=True)
class KnownFrames:
    """Registered frames: ``base`` (robot base in the sensor frame, or None) and
    ``markers`` ({k: placement of marker k on its link})."""

    base: pin.SE3 | None = None
    markers: dict = field(default_factory=dict)


def _numbers(path, key, value, count) -> np.ndarray:
    try:
        v = np.array(value, float)
    except (TypeError, ValueError):
        v = None
    if v is None or v.shape != (count,) or not np.all(np.isfinite(v)) \
            or any(isinstance(a, (bool, str)) for a in np.ravel(np.array(value, object))):
        raise FramesFileError(f"{path}: {key}: expected {count} finite numbers, got {value!r}")
    return v


def frame_from(path, key: str, entry) -> pin.SE3:
    """One frame of the file: {xyz_m, rpy_rad | rpy_deg} or {matrix}."""
    if not isinstance(entry, dict):
        raise FramesFileError(f"{path}: {key}: expected a mapping with xyz_m and rpy_rad / "
                              f"rpy_deg (or matrix), got {type(entry).__name__}")
    unknown = sorted(set(map(str, entry)) - {"xyz_m", "rpy_rad", "rpy_deg", "matrix"})
    if unknown:
        raise FramesFileError(f"{path}: {key}: unknown key(s) {', '.join(unknown)} (known: "
                              "xyz_m, rpy_rad, rpy_deg, matrix)")
    if "matrix" in entry:
        try:
            T = np.array(entry["matrix"], float)
        except (TypeError, ValueError):
            T = np.zeros(0)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)) \
                or not np.allclose(T[3], [0, 0, 0, 1]):
            raise FramesFileError(f"{path}: {key}.matrix: expected a 4 x 4 homogeneous "
                                  "transform (last row 0 0 0 1)")
        R = T[:3, :3]
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise FramesFileError(f"{path}: {key}.matrix: its 3 x 3 block is not a rotation")
        U, _, Vt = np.linalg.svd(R)  # the nearest rotation (rounded decimals)
        return pin.SE3(U @ Vt, T[:3, 3].copy())
    if "rpy_rad" in entry and "rpy_deg" in entry:
        raise FramesFileError(f"{path}: {key}: give rpy_rad or rpy_deg, not both")
    xyz = _numbers(path, f"{key}.xyz_m", entry.get("xyz_m", [0, 0, 0]), 3)
    if "rpy_deg" in entry:
        rpy = np.deg2rad(_numbers(path, f"{key}.rpy_deg", entry["rpy_deg"], 3))
    else:
        rpy = _numbers(path, f"{key}.rpy_rad", entry.get("rpy_rad", [0, 0, 0]), 3)
    return pin.SE3(pin.rpy.rpyToMatrix(*rpy), xyz)


def _one_of(path, data: dict, keys: tuple):
    present = [k for k in keys if k in data]
    if len(present) > 1:
        raise FramesFileError(f"{path}: both {present[0]!r} and {present[1]!r}: give one")
    return (present[0], data[present[0]]) if present else (None, None)


def read_frames(path) -> KnownFrames:
    """The registered frames of ``path`` (see the module docstring); FramesFileError on a
    bad entry, a file without frames, or one that is not plain YAML."""
    from .safe_yaml import YamlError, load_file
    try:
        data = load_file(path)
    except YamlError as exc:
        raise FramesFileError(f"{path}: {exc}") from None
    except OSError as exc:
        raise FramesFileError(f"{path}: cannot read it ({exc.strerror or exc})") from None
    if not isinstance(data, dict):
        raise FramesFileError(f"{path}: expected a mapping with 'base' and/or 'markers'")
    bkey, bval = _one_of(path, data, BASE_KEYS)
    mkey, mval = _one_of(path, data, MARKER_KEYS)
    base = None if bkey is None else frame_from(path, bkey, bval)
    markers = {}
    if mkey is not None:
        if not isinstance(mval, dict):
            raise FramesFileError(f"{path}: {mkey}: expected a mapping {{marker number: frame}}")
        for k, v in mval.items():
            text = str(k).strip()
            if not (text.isascii() and text.isdigit()):
                raise FramesFileError(f"{path}: {mkey}: {k!r} is not a marker number (1, 2, ...)")
            if int(text) in markers:
                raise FramesFileError(f"{path}: {mkey}: marker {int(text)} given twice")
            markers[int(text)] = frame_from(path, f"{mkey}.{text}", v)
    if base is None and not markers:
        raise FramesFileError(f"{path}: no frames: expected 'base' and/or 'markers' "
                              f"(or a result file's base_in_sensor / marker_on_link)")
    return KnownFrames(base, markers)


__all__ = ["FramesFileError", "KnownFrames", "frame_from", "read_frames"]
