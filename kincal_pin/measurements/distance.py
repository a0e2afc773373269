"""Distance: a ball-bar or a cable (draw-wire) sensor between the tool point and an unknown
pivot. One row per pose: the predicted distance minus the measured one [m] (``dist{k}``
column). Each pivot (``pivot{k}`` column: its number; one pivot when absent) has three
parameters, its coordinates in the robot's base frame.

A distance sees only along the bar: what moves the tool point on the sphere about the pivot
changes no row; with one pivot the arm's rotation about the vertical axis through it and
translations shared with the pivot are unseen.
"""

from __future__ import annotations

import numpy as np

from .kind import ToolPointKind, polish


class Distance(ToolPointKind):
    """|tool point - pivot| minus the measured distance [m], one row per pose."""

    name = "distance"
    rows_per_pose = 1
    unit = "m"
    sigma = "position"
    columns = ("dist{k}", "pivot{k}")
    description = "distance from an unknown pivot to the tool point (ball bar, cable sensor) [m]"
    blind_spot = ("a distance sees only along the bar: motions of the tool point on the "
                  "sphere about the pivot change no row (with one pivot: a common "
                  "translation is the pivot's own); the sensor frame has no meaning")
    target = "pivot"
    target_axes = ("x", "y", "z")
    target_units = ("m", "m", "m")

    def target_rows(self, m, sel, p, reference, x):
        v = p - (reference + x)
        L = np.linalg.norm(v, axis=1)
        u = (v / L[:, None])[:, None, :]
        return (L - m.distance[sel])[:, None], u, -u

    def initial(self, m, R, t):
        """Pivot from the link origins by linear least squares (|t_i|^2 - 2 t_i . c + |c|^2 =
        d_i^2 with |c|^2 a free unknown), tool point zero; then Gauss-Newton on both."""
        ids = sorted({int(i) for i in np.unique(m.target)})
        refs = {}
        for j in ids:
            sel = m.target == j
            P, d = t[sel], m.distance[sel]
            A = np.column_stack([2 * P, -np.ones(len(P))])
            refs[j] = np.linalg.lstsq(A, np.sum(P ** 2, 1) - d ** 2, rcond=None)[0][:3]
        return polish(self, m, R, t, np.zeros(3), refs, iterations=60)
