"""Fixed point: the tool touching one unknown point (a cone, a ball socket) in many
orientations. Three rows per pose: the tool point minus the point [m], in the robot's base
frame. Each point (``point{k}`` column: its number) has three parameters, its coordinates.

A fixed point sees nothing that moves every pose's tool point alike: the point itself
carries a common translation (the first joints' translations, the base), and with one point
the arm's rotation about a vertical axis through it is unseen too. Nor does it measure a
length (the arm scaled about the point changes no row): as for a plane, the tool point must
be known or distances measured too (``diagnostics``: ``no_length_scale``).
"""

from __future__ import annotations

import numpy as np

from .kind import ToolPointKind


class FixedPoint(ToolPointKind):
    """Tool point minus its fixed point [m], three rows per pose."""

    name = "point"
    rows_per_pose = 3
    unit = "m"
    sigma = "position"
    columns = ("point{k}",)
    description = "tool point minus an unknown fixed point [m]"
    blind_spot = ("a fixed point sees nothing that moves every tool point alike: a common "
                  "translation is the point's own, so the translations before the first "
                  "moved joint are not identifiable; nor does scaling the arm about the point (no "
                  "length scale: give the tool point or add distance rows); the sensor frame "
                  "has no meaning")
    target = "point"
    target_axes = ("x", "y", "z")
    target_units = ("m", "m", "m")

    def target_rows(self, m, sel, p, reference, x):
        eye = np.broadcast_to(np.eye(3), (len(p), 3, 3))
        return p - (reference + x), eye, -eye

    def initial(self, m, R, t):
        """Linear least squares (pivot calibration): R_i t_k - c_j = -t_i."""
        ids = sorted({int(i) for i in np.unique(m.target)})
        n = len(R)
        A = np.zeros((n, 3, 3 + 3 * len(ids)))
        A[:, :, :3] = R
        for c, j in enumerate(ids):
            A[m.target == j, :, 3 + 3 * c:6 + 3 * c] = -np.eye(3)
        sol = np.linalg.lstsq(A.reshape(3 * n, -1), -t.ravel(), rcond=None)[0]
        return sol[:3], {j: sol[3 + 3 * c:6 + 3 * c] for c, j in enumerate(ids)}
