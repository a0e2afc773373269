"""What every residual kind is: its rows per pose, unit, noise group, CSV columns, and what
it cannot see. One class per kind, one file per kind, one registry (``kinds.KINDS``).

Two families fill rows of ``Problem.residuals``:

- the sensor kinds (``position``, ``orientation``): a marker pose measured in a sensor's
  frame (the base frame block ``B`` moves them);
- the tool-point kinds (``ToolPointKind``: ``plane``, ``point``, ``distance``): a point
  ``t_k`` on a link touches or is measured against an unknown target (a plane, a point, a
  pivot) in the robot's base frame; no sensor frame. Each gives its rows as a function of the
  tool point ``p = oMf(q) t_k`` [m] and of its targets' parameters; the problem maps
  ``d p / d x`` (geometry, marker) through them.

The others (``ik``, ``joint_space``) describe rows computed by their own problems.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..lie import rmul
from ..parameters.base import Parameter


class ResidualKind:
    """One residual kind (class attributes; see the subclasses)."""

    #: registry name
    name: str = ""
    #: rows per pose and marker
    rows_per_pose: int = 3
    #: unit of the unweighted rows
    unit: str = "m"
    #: noise group weighting the rows: a field of ``Sigmas`` ("position", "orientation") or
    #: "whitened"
    sigma: str = "position"
    #: CSV columns of a marker k of this kind ("{k}" replaced by the marker number)
    columns: tuple = ()
    #: what one row measures, for the report
    description: str = ""
    #: what the kind cannot identify, for the identifiability report
    blind_spot: str = ""
    #: the marker's frame block on its link: "pose" (6), "position" (3), "rotation" (3)
    marker_frame: str = "position"
    #: it needs the sensor-to-base frame (the rows are in the sensor's frame)
    uses_sensor: bool = True

    def fill(self, prob, ctx, m, blk, r, J) -> None:
        """The rows of ``blk`` (marker ``m``) in ``r`` and ``J`` (``fast_path.PoseRows``): each
        kind of marker rows fills its own (the ik and joint-space rows are not made there)."""
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"<residual kind {self.name}: {self.rows_per_pose} rows per pose [{self.unit}]>"


@dataclass
class TargetBlock:
    """The unknown parameters of one target of a tool-point kind (a plane, a point, a pivot)
    in the robot's base frame, about a reference: ``name.axis`` [unit] each, in the frames
    group (estimated like the sensor and marker frames)."""

    name: str
    kind: str
    marker: int
    ident: int
    reference: np.ndarray
    axes: tuple
    units: tuple
    known: bool = False

    @property
    def parameters(self) -> list[Parameter]:
        return [Parameter(f"{self.name}.{a}", u, "frames")
                for a, u in zip(self.axes, self.units, strict=True)]

    def __len__(self) -> int:
        return len(self.axes)


class ToolPointKind(ResidualKind):
    """A tool point on a link against an unknown target in the robot's base frame."""

    uses_sensor = False
    marker_frame = "position"
    #: target name prefix ("plane", "point", "pivot")
    target: str = ""
    target_axes: tuple = ()
    target_units: tuple = ()

    # -- to be given by each kind
    def target_rows(self, m, sel: np.ndarray, p: np.ndarray, reference: np.ndarray,
                    x: np.ndarray):
        """Rows of the poses ``sel`` of marker ``m`` against one target (``reference`` moved by
        its parameters ``x``), at their world tool points ``p`` (n, 3) [m]: e (n, k) [m],
        de/dp (n, k, 3), de/dx (n, k, len(x))."""
        raise NotImplementedError

    # -- shared
    def values(self, m, p: np.ndarray, targets: list):
        """Rows of marker ``m`` at world tool points ``p`` (N, 3) [m] with its targets
        ``[(TargetBlock, parameters)]``: e (N, k) [m], de/dp (N, k, 3), and per target
        de/dtheta (N, k, len(target)), zero on the poses of the other targets."""
        n, k = len(p), self.rows_per_pose
        e, Dp, Dt = np.empty((n, k)), np.empty((n, k, 3)), []
        for tb, xs in targets:
            sel = m.target == tb.ident
            e[sel], Dp[sel], d = self.target_rows(m, sel, p[sel], tb.reference, xs)
            D = np.zeros((n, k, len(xs)))
            D[sel] = d
            Dt.append(D)
        return e, Dp, Dt

    def initial(self, m, R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, dict]:
        """Closed-form (or a few Gauss-Newton steps) tool point on the link (3,) [m] and
        target references {ident: reference} from the nominal link poses R (N,3,3), t (N,3)."""
        raise NotImplementedError

    def truth_value(self, reference: np.ndarray, x: np.ndarray):
        """The target at parameters ``x`` about ``reference`` (for reports and simulation)."""
        return reference + x

    def rebase(self, reference: np.ndarray, x: np.ndarray) -> np.ndarray:
        """The reference that ``x`` moved to (a point's or pivot's: ``reference + x``)."""
        return reference + x

    # -- shared
    def target_blocks(self, m, references: dict) -> list[TargetBlock]:
        idents = sorted({int(i) for i in np.unique(m.target)})
        return [TargetBlock(self.target_name(m.index, j), self.name, m.index, j,
                            np.asarray(references[j], float), self.target_axes,
                            self.target_units) for j in idents]

    def target_name(self, k: int, ident: int) -> str:
        return f"{self.target}{k}_{ident}"

    def fill(self, prob, ctx, m, blk, r, J) -> None:
        """The rows of ``blk`` (marker ``m``) in ``r`` and ``J``: the kind's rows ``e`` of the
        tool point ``p`` (the marker frame's origin in the base frame, R_w its rotation) and
        its targets; Jacobian de/dp R_w Ml_lin (``fast_path.MarkerRows``: no sensor frame
        columns) and the targets' de/dtheta, over sigma."""
        k = m.index
        Rw, pw = ctx.world[k]
        tg = prob.targets_of(k, ctx.x)
        e, Dp, Dt = self.values(m, pw, tg)
        n, kk = e.shape
        s = prob.layout.sigma_of(blk, ctx.sigmas)  # the block's weight (its noise group)
        r[blk.rows] = e.ravel() / s
        if J is None:
            return
        Jr = J[blk.rows].reshape(n, kk, prob.n)
        ctx.put(Jr, k, Dp / s, "point")
        for (tb, _), D in zip(tg, Dt, strict=True):
            Jr[:, :, prob.target_cols[tb.name]] = D / s

    def errors(self, m, p: np.ndarray, targets: list) -> np.ndarray:
        """(N, 3) error vectors [m] for the metrics: the rows' error along the direction
        they measure (a plane's normal, the line to the pivot), or the point's difference."""
        e, Dp, _ = self.values(m, p, targets)
        if e.shape[1] == 3:
            return e
        return e[:, :1] * Dp[:, 0]


def tangent_basis(n: np.ndarray) -> np.ndarray:
    """(3, 2) two unit vectors orthogonal to the unit vector ``n`` and to each other."""
    a = np.eye(3)[int(np.argmin(np.abs(n)))]
    u = np.cross(n, a)
    u /= np.linalg.norm(u)
    return np.column_stack([u, np.cross(n, u)])


def gauss_newton(fun, x0: np.ndarray, iterations: int = 50) -> np.ndarray:
    """A few damped Gauss-Newton steps on ``fun(x) -> (r, J)`` (the closed-form starts of
    the tool-point kinds: six to a dozen unknowns)."""
    x, lam = np.asarray(x0, float).copy(), 1e-6
    r, J = fun(x)
    cost = r @ r
    for _ in range(iterations):
        H = J.T @ J
        g = J.T @ r
        try:
            step = np.linalg.solve(H + lam * np.diag(np.diag(H) + 1e-12), -g)
        except np.linalg.LinAlgError:
            break
        rn, Jn = fun(x + step)
        cn = rn @ rn
        if cn < cost:
            x, r, J, lam = x + step, rn, Jn, lam / 10
            if cost - cn < 1e-15 * max(cost, 1e-30):
                break
            cost = cn
        else:
            lam *= 10
            if lam > 1e8:
                break
    return x


def polish(kind: ToolPointKind, m, R: np.ndarray, t: np.ndarray, tk: np.ndarray, refs: dict,
           iterations: int = 30) -> tuple[np.ndarray, dict]:
    """Gauss-Newton steps (with backtracking) on the tool point ``tk`` and the targets'
    references ``refs`` of a tool-point kind, from nominal link poses R (N,3,3), t (N,3)."""
    def cost_of(tk_, refs_):
        tbs = kind.target_blocks(m, refs_)
        e, Dp, Dt = kind.values(m, rmul(R, tk_[:, None])[:, :, 0] + t,
                                [(tb, np.zeros(len(tb))) for tb in tbs])
        return float(np.sum(e ** 2)), e, Dp, Dt, tbs

    cost, e, Dp, Dt, tbs = cost_of(tk, refs)
    for _ in range(iterations):
        n, kk = e.shape
        Jf = np.concatenate([Dp @ R] + list(Dt), axis=2).reshape(n * kk, -1)
        step = np.linalg.lstsq(Jf, -e.ravel(), rcond=None)[0]
        for _half in range(12):
            tk_n, refs_n, off = tk + step[:3], dict(refs), 3
            for tb in tbs:
                refs_n[tb.ident] = kind.rebase(tb.reference, step[off:off + len(tb)])
                off += len(tb)
            got = cost_of(tk_n, refs_n)
            if got[0] < cost:
                break
            step = step / 2
        else:
            break
        done = cost - got[0] < 1e-14 * max(cost, 1e-30)
        tk, refs = tk_n, refs_n
        cost, e, Dp, Dt, tbs = got
        if done:
            break
    return tk, refs
