"""Point on a plane: a probe or contact on a link touching an unknown plane (a table, a
fixture's face) at every pose. One row per pose: the tool point's signed distance to the
plane [m]. Each plane (``plane{k}`` column: its number) has three parameters in the robot's
base frame: the normal's tilt along two tangent directions [rad] and the offset [m].

A plane sees nothing along itself: moving the tool point within the plane changes no row,
so what only does that (with one plane, the translations within it and the rotation about
its normal of the whole arm) is not identifiable; several planes of different normals see
more. Nor does a plane measure a length: the arm scaled about any point, the planes' offsets
with it, changes no row, and the least-squares optimum with every length free is the arm
shrunk to a point on the planes (zero residuals). So the tool point must be known (a probe's
calibrated stylus: ``known_markers``), or distances measured too (``distance.py``);
``diagnostics`` says so (``no_length_scale``).
"""

from __future__ import annotations

import numpy as np

from ..lie import rmul
from .kind import ToolPointKind, polish, tangent_basis


def plane_at(reference: np.ndarray, x: np.ndarray):
    """Unit normal (3,), offset h [m] and d normal / d (nu, nv) (3, 2) of the plane
    ``n . p = h`` at parameters x = (nu, nv, d) about ``reference`` = (n0 (3), h0):
    n = (n0 + U (nu, nv)) / |n0 + U (nu, nv)| (U an orthonormal tangent basis of n0),
    h = h0 + d."""
    n0, h0 = reference[:3], reference[3]
    U = tangent_basis(n0)
    v = n0 + U @ x[:2]
    nv = np.linalg.norm(v)
    nrm = v / nv
    return nrm, h0 + x[2], (np.eye(3) - np.outer(nrm, nrm)) @ U / nv


class Plane(ToolPointKind):
    """Signed distance of the tool point to its plane [m], one row per pose."""

    name = "plane"
    rows_per_pose = 1
    unit = "m"
    sigma = "position"
    columns = ("plane{k}",)
    description = "signed distance of the tool point to an unknown plane [m]"
    blind_spot = ("a plane sees nothing along itself: motions of the tool point within the "
                  "plane (with one plane: translations within it and the rotation about its "
                  "normal) change no row; nor does scaling the arm about the planes (no "
                  "length scale: give the tool point or add distance rows); the sensor frame "
                  "has no meaning (no sensor)")
    target = "plane"
    target_axes = ("nu", "nv", "d")
    target_units = ("rad", "rad", "m")

    def target_rows(self, m, sel, p, reference, x):
        nrm, h, dn = plane_at(reference, x)
        d = np.empty((len(p), 1, 3))
        d[:, 0, :2] = p @ dn
        d[:, 0, 2] = -1.0
        return (p @ nrm - h)[:, None], np.broadcast_to(nrm, (len(p), 1, 3)), d

    def rebase(self, reference, x):
        nrm, h, _ = plane_at(reference, x)
        return np.concatenate([nrm, [h]])

    def truth_value(self, reference, x):
        return self.rebase(reference, x)

    def initial(self, m, R, t):
        """Alternating: planes through the current tool points (SVD), then tool point and
        offsets by linear least squares given the normals; then Gauss-Newton."""
        ids = sorted({int(i) for i in np.unique(m.target)})
        tk = np.zeros(3)
        refs = {}
        for _ in range(40):
            P = rmul(R, tk[:, None])[:, :, 0] + t
            A, b = np.zeros((len(P), 3 + len(ids))), np.empty(len(P))
            for c, j in enumerate(ids):
                sel = m.target == j
                mid = P[sel].mean(0)
                nrm = np.linalg.svd(P[sel] - mid)[2][-1]
                refs[j] = np.concatenate([nrm, [nrm @ mid]])
                A[sel, :3] = np.einsum("j,njk->nk", nrm, R[sel])
                A[sel, 3 + c] = -1.0
                b[sel] = -t[sel] @ nrm
            new = np.linalg.lstsq(A, b, rcond=None)[0][:3]
            if np.linalg.norm(new - tk) < 1e-12:
                break
            tk = new
        return polish(self, m, R, t, tk, refs)
