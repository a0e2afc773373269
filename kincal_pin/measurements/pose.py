"""Orientation part of a pose measurement (camera, optical tracker, attitude sensor) [rad].

Residual: ``log3(R_meas^T R_pred)`` [rad]; Jacobian: ``Jlog3`` times the angular part of the
marker frame's local twist (Pinocchio's ``log3``/``Jlog3``, exact, not small-angle).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin


def orientation_residual(R_m: np.ndarray, R_meas: np.ndarray, Jm: np.ndarray | None = None):
    """Residual (N, 3) [rad] and, if ``Jm`` (N, 6, n) is given, its Jacobian (N, 3, n)."""
    E = np.einsum("nji,njk->nik", R_meas, R_m)
    r = np.array([pin.log3(e) for e in E])
    if Jm is None:
        return r, None
    Jl = np.array([pin.Jlog3(e) for e in E])
    return r, np.einsum("nij,njk->nik", Jl, Jm[:, 3:, :])


def angle_errors(R_m: np.ndarray, R_meas: np.ndarray) -> np.ndarray:
    """(N,) angle of the rotation between predicted and measured orientation [rad]."""
    E = np.einsum("nji,njk->nik", R_meas, R_m)
    c = np.clip((np.trace(E, axis1=1, axis2=2) - 1) / 2, -1, 1)
    return np.arccos(c)
