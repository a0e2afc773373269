"""Roll-pitch-yaw angles [rad] and rotation matrices, in URDF's convention, by SciPy.

URDF's ``rpy="r p y"`` (and our CSV's ``phix phiy phiz``) is a rotation about the fixed x axis
by roll, then the fixed y axis by pitch, then the fixed z axis by yaw:
``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``, which is ``Rotation.from_euler("xyz", ...)`` (lower-case
axes: extrinsic). Vectorized over any leading shape. A leaf: it imports nothing of kincal_pin.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from scipy.spatial.transform import Rotation

#: below this cos(pitch) the pitch is taken as +-90 deg (gimbal lock: only roll - yaw or
#: roll + yaw is defined). SciPy warns from about 1e-7 on; the rows within 1e-6 go to
#: Pinocchio's ``matrixToRpy``, which picks a decomposition without a warning (SciPy's
#: ``suppress_warnings`` only exists from SciPy 1.17 on)
_GIMBAL_LOCK_COS = 1e-6


def rpy_to_matrix(rpy) -> np.ndarray:
    """Roll-pitch-yaw [rad], shape (..., 3), to rotation matrices, shape (..., 3, 3):
    ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    rpy = np.asarray(rpy, float)
    flat = rpy.reshape(-1, 3)
    R = Rotation.from_euler("xyz", flat).as_matrix().reshape(len(flat), 3, 3)
    return R.reshape(*rpy.shape[:-1], 3, 3)


def matrix_to_rpy(R) -> np.ndarray:
    """Rotation matrices, shape (..., 3, 3), to roll-pitch-yaw [rad], shape (..., 3), with
    the pitch in [-pi/2, pi/2] and roll, yaw in [-pi, pi]; the inverse of ``rpy_to_matrix``.
    At gimbal lock (pitch +-90 deg) one of the decompositions, as Pinocchio chooses it."""
    R = np.asarray(R, float)
    flat = R.reshape(-1, 3, 3)
    out = np.empty((len(flat), 3))
    lock = np.hypot(flat[:, 0, 0], flat[:, 1, 0]) < _GIMBAL_LOCK_COS
    if (~lock).any():
        out[~lock] = Rotation.from_matrix(flat[~lock]).as_euler("xyz")
    for i in np.flatnonzero(lock):
        out[i] = pin.rpy.matrixToRpy(flat[i])
    return out.reshape(*R.shape[:-2], 3)


def rpy_se3(xyz, rpy) -> pin.SE3:
    """A placement from a translation [m] and roll-pitch-yaw [rad] (as URDF's ``<origin>``)."""
    return pin.SE3(rpy_to_matrix(rpy), np.asarray(xyz, float).reshape(3))


__all__ = ["matrix_to_rpy", "rpy_se3", "rpy_to_matrix"]
