"""Position measurement of a marker (laser tracker, optical tracker, camera) [m].

Residual: predicted minus measured position, in the sensor frame [m]. Jacobian: the
translation moves by ``R_m v`` for a local twist ``[v, w]`` of the marker frame.
"""

from __future__ import annotations

import numpy as np


def position_residual(p_m: np.ndarray, p_meas: np.ndarray) -> np.ndarray:
    """Residual: predicted minus measured positions (N, 3) [m] (the Jacobian rows are
    assembled in ``Problem.residuals``)."""
    return p_m - p_meas
