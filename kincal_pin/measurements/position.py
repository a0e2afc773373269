"""Position measurement of a marker (laser tracker, optical tracker, camera) [m].

Residual: predicted minus measured position, in the sensor frame [m]. Jacobian: the
translation moves by ``R_m v`` for a local twist ``[v, w]`` of the marker frame.
"""

from __future__ import annotations

import numpy as np


def position_residual(R_m: np.ndarray, p_m: np.ndarray, p_meas: np.ndarray,
                      Jm: np.ndarray | None = None):
    """Residual (N, 3) [m] and, if ``Jm`` (N, 6, n) is given, its Jacobian (N, 3, n)."""
    r = p_m - p_meas
    if Jm is None:
        return r, None
    return r, R_m @ Jm[:, :3, :]
