"""How the parameters the data cannot identify are represented in a fit.

The identifiability analysis keeps a base set and drops the parameters whose effect, at the
starting point, is a combination of the kept ones' (``Identifiability.K``: moving a dropped
parameter by d and the kept ones by -K d changes no residual to first order). Those moves
are the null directions N of the identification Jacobian. A fit determines the class
x + N z, not a point in it; two representatives of it are used:

- **base** (the default): the dropped parameters at their nominal value (0), the kept ones
  carrying their effects. Interpretable, and exact where the dependencies are (a base
  frame's translation and the first joint's along the same axis).
- **minimum norm**: the representative of least tolerance-weighted norm,
  x = P x_base with P = I - N (N^T W N)^-1 N^T W (W = 1 / tolerance^2:
  ``Problem.tolerances``, the frames by ``PRIOR``): every parameter
  takes its share. Where the dependencies hold only to first order (closed loops:
  hybrid5dof's kept parameters carried its dropped ones' effects at 70x the truth's size,
  0.34 deg for errors of 0.005 deg, and the curvature there left a bias that grows as the
  square of the errors), the least-norm representative stays where the first-order model
  holds. The fit is then solved over the base coordinates theta of the minimum-norm
  family x = B theta (B = P restricted to the base columns; ``Along``).

``fit.fit`` solves the base representation, and takes the minimum-norm one only when it
fits the training data better by ``MIN_GAIN`` chi-square, the 95 % point of a chi-square of
one degree of freedom (a gain that noise alone gives one choice of one in 20 data sets), so
robots whose dependencies are exact keep their base values unchanged, and so does a gain at
the noise's level (hybrid5dof's wrist from 100 attitude readings: 1.3, where the base and
minimum-norm values of the same data part by more than their standard errors).
"""

from __future__ import annotations

import numpy as np

from .base import unit_scale
from .models import PRIOR

#: chi-square units [noise sigmas^2] the minimum-norm representative must gain on the
#: training rows to be taken instead of the base one: chi2.ppf(0.95, 1)
MIN_GAIN = 3.841


def null_directions(ida) -> np.ndarray:
    """(n, n_dropped) moves that leave every residual unchanged to first order: dropped
    parameter j by +1 and the kept ones by -K[:, j] (``Identifiability.K``)."""
    n = len(ida.names)
    base, dep = np.flatnonzero(ida.free), np.flatnonzero(~ida.free)
    N = np.zeros((n, dep.size))
    N[dep, np.arange(dep.size)] = 1.0
    N[base] = -ida.K
    return N


def tolerance_weights(problem, prior: tuple[float, float] = PRIOR) -> np.ndarray:
    """1 / scale^2 per parameter of ``problem``: the geometric parameters' tolerances (the
    robot's declared ones, else ``prior`` by unit; compliances their scale:
    ``Problem.tolerances``), the frames' and targets' ``prior`` by unit (``unit_scale``)."""
    scale = np.array([unit_scale(p.unit, *prior) for p in problem.parameters])
    scale[:problem.n_geometric] = problem.tolerances(prior)
    return 1.0 / scale ** 2


def minimum_norm_map(ida, weights: np.ndarray) -> np.ndarray | None:
    """B (n, rank): x = B theta is the least-weighted-norm member of the class of the base
    representative with base values theta (x_base = theta, dropped = 0); None when no
    parameter is dropped."""
    N = null_directions(ida)
    if not N.shape[1]:
        return None
    A = N.T @ (weights[:, None] * N)
    P = np.eye(len(weights)) - N @ np.linalg.lstsq(A, N.T * weights[None, :], rcond=None)[0]
    return P[:, np.flatnonzero(ida.free)]


class Along:
    """``problem`` over theta, x = B theta: the residuals at B theta and their Jacobian
    J B (what the solvers need: ``residuals`` and ``n_residuals``)."""

    def __init__(self, problem, B: np.ndarray):
        self.problem, self.B = problem, B
        self.n_residuals = problem.n_residuals
        self.n = B.shape[1]

    def residuals(self, theta: np.ndarray, jacobian: bool = True):
        r, J = self.problem.residuals(self.B @ theta, jacobian=jacobian)
        return r, (None if J is None else J @ self.B)
