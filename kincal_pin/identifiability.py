"""Identifiability: which requested parameters these measurements can identify.

The identification Jacobian at the starting point is column-normalized; parameters are
taken in priority order (frames, then offsets, then the rest). A parameter is kept when

1. the part of its column that the parameters kept before it cannot explain is at least
   ``rtol`` of its norm (Gram-Schmidt / unpivoted QR): numerically independent; and
2. the kept set has no combination of its normalized columns shorter than ``UNIQUE``
   (1e-5): no kept parameter's effect is, but for that share of it, a combination of the
   others'.

Test 1 alone is not rank-revealing: columns that are each 2e-6 apart from kept ones pass it
one by one and leave a kept set of condition 1e15. That is what the rounding of a
description makes: xarm7's ``rpy="-1.5708 0 0"`` puts axes 3.7e-6 rad off parallel, and a
solver then traded metres of one parameter against another without changing the residuals
(held-out 3.6x the noise floor; 1.02x with test 2). Test 2 takes the smallest singular value
of the kept set: while it is below UNIQUE, its singular vector names the parameters of that
near-dependence, and the one of them latest in priority order (among those weighing at
least half the largest) goes; then test 1 runs again without it, since what it dropped may
have leaned on that parameter. A dropped parameter's effect is carried by the kept ones but
for at most UNIQUE of it.

Why 1e-5 (below four or five decimals of a description's numbers, above round-off): on
the robot zoo (``benchmarks/bench_zoo.py``) 1e-3 and 1e-5 give the same figures; 1e-3 also
handles descriptions rounded to two decimals (``1.57``: 8e-4 off parallel; xarm7 so rounded,
mdh: 2.89x the floor at 1e-5, 1.02x at 1e-3), but on TALOS's real arm data it drops four
parameters that the held-out poses use (last third: full 0.914 -> 1.028 mm; the model choice
moves from compliant to shrunk). Parameters with a larger share than UNIQUE that the data
still cannot determine show up in the standard errors and the condition number, both
reported.

Every other parameter is reported by name with the reason: no effect at all, or which
identifiable parameters it is combined with (it is fixed at its nominal value, and its
effect is carried by those), and how much of its effect is its own (zero, or below UNIQUE).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import solve_triangular

GROUP_PRIORITY = ("frames", "offset", "dh", "mdh", "placement")
#: the least share of its effect a kept parameter must not share with the others (test 2)
UNIQUE = 1e-5


@dataclass
class Dropped:
    """A parameter that cannot be identified: ``reason`` is "no effect" or "combined";
    ``combined_with`` lists (name, coefficient) such that its effect equals that of the
    kept parameters moved by coefficient x its value."""

    name: str
    reason: str
    combined_with: list = field(default_factory=list)
    #: share of its (normalized) effect that the kept parameters cannot carry
    unique: float = 0.0

    def __str__(self) -> str:
        if self.reason == "no effect":
            return f"{self.name}: no effect on these measurements"
        terms = ", ".join(f"{n} ({c:+.3g})" for n, c in self.combined_with[:4])
        more = f" and {len(self.combined_with) - 4} more" if len(self.combined_with) > 4 else ""
        own = (f" (all but {self.unique:.2g} of its effect, below the {UNIQUE:g} a kept "
               "parameter needs)" if self.unique > 1e-6 else "")
        return f"{self.name}: combined with {terms}{more}{own}"


@dataclass
class Identifiability:
    """Rank analysis of one problem.

    Attributes:
        names: all requested parameter names.
        free: boolean mask of the identifiable (base) parameters.
        rank: number of identifiable parameters.
        condition_number: of the column-normalized Jacobian restricted to the base set.
        dropped: the others, each with its reason.
        K: (n_base, n_dropped) base-parameter map: base_value = x_base + K x_dropped.
    """

    names: list
    free: np.ndarray
    rank: int
    condition_number: float
    dropped: list
    K: np.ndarray
    singular_values: np.ndarray

    def project(self, x: np.ndarray) -> np.ndarray:
        """Map a full parameter vector to the values the base parameters take for it."""
        x = np.asarray(x, float)
        out = x.copy()
        base = np.flatnonzero(self.free)
        dep = np.flatnonzero(~self.free)
        out[base] = x[base] + self.K @ x[dep]
        out[dep] = 0.0
        return out

    def summary(self) -> str:
        lines = [f"{len(self.names)} parameters requested, {self.rank} identifiable, "
                 f"condition number {self.condition_number:.3g}"]
        lines += [f"  not identifiable: {d}" for d in self.dropped]
        return "\n".join(lines)


def analyze(J: np.ndarray, names: list, groups: list, rtol: float = 1e-6,
            unique: float = UNIQUE) -> Identifiability:
    """Base parameter set of Jacobian ``J`` (n_res x n).

    Columns are taken in priority order (``GROUP_PRIORITY``, then the model's own order):
    a parameter is kept when at least ``rtol`` of its normalized column lies outside the span
    of the parameters kept before it (Gram-Schmidt over the kept columns). Among equivalent
    parameters the first one is therefore kept, deterministically: e.g. a base-frame parameter
    rather than the first joint's placement, the earlier joint rather than the later. Then
    parameters sharing all but
    ``unique`` of their effect with the others are dropped (module docstring, test 2).
    """
    n = J.shape[1]
    if J.shape[0] > 8 * n:
        # J = Q R: R has the same column norms, inner products and least-squares relations,
        # so the analysis of the n x n factor is that of J, at a fraction of the cost;
        # factored by blocks of rows (the R of stacked R factors is the R of J)
        step = max(20 * n, 65536)
        parts = [np.linalg.qr(J[i:i + step], mode="r") for i in range(0, J.shape[0], step)]
        # numpy's stub types every mode as QRResult; mode="r" returns the R array
        J = np.linalg.qr(np.vstack(parts),
                         mode="r") if len(parts) > 1 else parts[0]  # type: ignore[assignment]
    norms = np.linalg.norm(J, axis=0)
    scale = norms.max() if n else 1.0
    dead = norms <= 1e-10 * scale
    Js = np.where(dead, 0.0, J / np.where(dead, 1.0, norms))
    rank_of = {g: i for i, g in enumerate(GROUP_PRIORITY)}
    order = sorted(range(n), key=lambda i: (rank_of.get(groups[i], len(GROUP_PRIORITY)), i))
    order = [i for i in order if not dead[i]]
    excluded: set = set()
    while True:  # a parameter test 2 drops may have been what an earlier one leaned on
        chosen, Q, Rk = _gram_schmidt(Js, [i for i in order if i not in excluded], rtol)
        pruned, s = _prune(Rk, unique)
        if not pruned:
            break
        excluded |= {chosen[j] for j in pruned}
    free = np.zeros(n, bool)
    free[chosen] = True
    base = np.flatnonzero(free)
    dep = np.flatnonzero(~free)
    K = np.zeros((base.size, dep.size))
    own = np.zeros(dep.size)
    if dep.size and base.size:
        # least squares Js_base k = Js_dep through the factor, in the kept columns' order,
        # then back to the sorted base order and the columns' own scales
        QtD = Q.T @ Js[:, dep]
        Kc = solve_triangular(Rk, QtD, check_finite=False)
        own = np.sqrt(np.clip(1.0 - np.sum(QtD ** 2, axis=0), 0.0, None))
        K[np.searchsorted(base, chosen)] = Kc
        K *= norms[dep][None, :] / norms[base][:, None]
    dropped = []
    rel = np.abs(K) * norms[base][:, None] / np.where(dead[dep], 1.0, norms[dep])[None, :]
    ranked = np.argsort(-rel, axis=0, kind="stable")  # each column's partners, largest first
    counts = (rel > 1e-6).sum(axis=0)
    for c, i in enumerate(dep):
        if dead[i]:
            dropped.append(Dropped(names[i], "no effect"))
            continue
        partners = [(names[base[b]], float(K[b, c])) for b in ranked[:counts[c], c]]
        dropped.append(Dropped(names[i], "combined", partners, float(own[c])))
    # Js_base = Q Rk with orthonormal Q: the same singular values as the triangular factor
    # (those _prune found, nothing pruned)
    s = s if base.size else np.array([0.0])
    cond = float(s[0] / s[-1]) if s[-1] > 0 else np.inf
    return Identifiability(list(names), free, int(base.size), cond, dropped, K, s)


def _gram_schmidt(Js: np.ndarray, order: list, rtol: float):
    """The columns of ``order`` kept by test 1, and the factor Js[:, chosen] = Q Rk."""
    chosen: list[int] = []
    Qall = np.zeros((Js.shape[0], len(order)))
    Rk = np.zeros((len(order), len(order)))
    for i in order:
        t = len(chosen)
        Q = Qall[:, :t]
        a = Q.T @ Js[:, i]
        c = Js[:, i] - Q @ a
        nc = math.sqrt(c @ c)
        if nc < 0.7:  # cancellation: orthogonalize again (twice is enough; Kahan-Parlett)
            b = Q.T @ c
            c -= Q @ b
            a += b
            nc = math.sqrt(c @ c)
        if nc > rtol:
            Qall[:, t] = c / nc
            Rk[:t, t] = a
            Rk[t, t] = nc
            chosen.append(i)
    t = len(chosen)
    return chosen, Qall[:, :t], Rk[:t, :t]


def _prune(R: np.ndarray, unique: float) -> tuple[set, np.ndarray]:
    """Positions (in R's column order, the priority order) of the kept parameters to drop
    until the normalized columns have no combination of norm below ``unique``: while the
    smallest singular value of the kept set is below it, its singular vector names the
    parameters of that near-dependence, and the one of them latest in priority order (among
    those weighing at least half the largest) goes (Golub, Klema and Stewart's subset
    selection, with the priority order breaking the choice). Also returns the singular
    values of ``R`` (the condition number's, when nothing is dropped): the vectors are
    computed only where a value is below ``unique``."""
    alive = list(range(R.shape[1]))
    out: set = set()
    Ra = R
    s = np.linalg.svd(R, compute_uv=False) if alive else np.zeros(0)
    sv = s
    while alive:
        if sv[-1] >= unique:
            break
        _, sv, vt = np.linalg.svd(Ra)
        if sv[-1] >= unique:  # (round-off of the two drivers at the threshold)
            break
        v = np.abs(vt[-1])
        near = np.flatnonzero(v >= 0.5 * v.max())
        out.add(alive.pop(int(near[-1])))
        if alive:
            Ra = np.linalg.qr(R[:, alive],
                              mode="r")  # type: ignore[assignment]  # an array (numpy's stub: QRResult)
    return out, s
