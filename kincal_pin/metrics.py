"""Accuracy figures in the spirit of ISO 9283: position [m] and orientation [rad] errors
between predicted and measured marker poses, in norm and per axis."""

from __future__ import annotations

import numpy as np


def _figures(v: np.ndarray, axes) -> dict:
    """Stats (rms, mean, max of the absolute value, std) of the norm and of each component
    of (N, 3) error vectors, the four columns at once."""
    a = np.column_stack([np.linalg.norm(v, axis=1), v])
    mean = a.mean(axis=0)
    rms = np.sqrt(np.square(a).mean(axis=0))
    std = np.sqrt(np.square(a - mean).mean(axis=0))
    big = np.abs(a).max(axis=0)
    return {name: {"rms": float(rms[i]), "mean": float(mean[i]), "max": float(big[i]),
                   "std": float(std[i])}
            for i, name in enumerate(("norm", *axes))}


def error_metrics(errors: dict) -> dict:
    """Figures from ``Problem.errors`` output ({k: (dp (N,3) [m], do (N,3) [rad] or None)}).

    Returns {"n_poses", "position_m": {"norm", "x", "y", "z"} or None (orientation-only
    data), "orientation_rad": {"norm", "rx", "ry", "rz"} or None}, each a dict of rms / mean
    / max / std, markers pooled. The orientation error is the rotation vector
    log3(R_meas^T R_pred); its norm is the angle.
    """
    dps = [dp for dp, _ in errors.values() if dp is not None]
    first = next(iter(errors.values()))
    out = {"n_poses": int(len(first[0] if first[0] is not None else first[1])),
           "position_m": _figures(np.vstack(dps), "xyz") if dps else None,
           "orientation_rad": None}
    dos = [do for _, do in errors.values() if do is not None]
    if dos:
        out["orientation_rad"] = _figures(np.vstack(dos), ("rx", "ry", "rz"))
    return out


def per_pose_errors(errors: dict) -> dict:
    """{"position_m": (N,) error norm per pose, "orientation_rad": (N,) angle per pose};
    with several markers, the largest per pose."""
    pos = [np.linalg.norm(dp, axis=1) for dp, _ in errors.values() if dp is not None]
    angs = [np.linalg.norm(do, axis=1) for _, do in errors.values() if do is not None]
    return {"position_m": np.max(pos, axis=0).tolist() if pos else None,
            "orientation_rad": np.max(angs, axis=0).tolist() if angs else None}


def pose_uncertainty(fit, prob=None) -> np.ndarray | None:
    """(N,) the calibrated model's own uncertainty at each pose of ``prob``: the standard
    deviation of its predicted marker pose that the parameters' covariance gives, in units of
    the fitted noise (per component, the largest over the pose's row blocks: position,
    orientation, ...). ``prob``: a problem over the fit's parameters at other poses (the
    validation poses': ``build_problem`` with the fit's frames and targets); default the
    fit's own (training) poses. None when the covariance failed its check.

    With ``H = (J^T J)^-1`` (the covariance over the reduced chi-square; the prior's rows
    included) and ``J_i`` a pose's weighted Jacobian rows, it is the square root of the mean
    of ``J_i H J_i^T``'s diagonal. At a training pose that is the hat matrix's diagonal, at
    most 1: a fitted pose is never more uncertain than its own measurement. Above 1 at a
    held-out pose, the training poses do not determine the model there, and its held-out
    error is mostly the model's uncertainty, not the noise (``diagnostics``,
    ``validation_extrapolates``)."""
    if fit.covariance_problem:
        return None
    s2 = 2.0 * fit.solution.cost / max(fit.dof, 1)
    idx = np.flatnonzero(fit.identifiability.free)
    if s2 <= 0 or not idx.size:
        return None
    p = fit.problem if prob is None else prob
    J = fit.solution.jacobian if prob is None else None
    if J is None:
        _, J = p.residuals(fit.x, jacobian=True)
    Jf = J[:p.n_measurement_residuals, idx]
    if p is not fit.problem:  # its rows in the fit's noise units (its weights may differ)
        w = np.ones(len(Jf))
        for b in p.layout:
            w[b.rows] = p.layout.sigma_of(b, p.sigmas) / p.layout.sigma_of(b, fit.problem.sigmas)
        Jf = Jf * w[:, None]
    H = fit.covariance[np.ix_(idx, idx)] / s2
    h = np.einsum("ij,jk,ik->i", Jf, H, Jf)
    rows = p.layout.pose_rows()
    out = np.zeros(len(rows))
    for _, cols in p.layout.pose_row_blocks():
        out = np.maximum(out, h[rows[:, cols]].mean(axis=1))
    return np.sqrt(np.clip(out, 0.0, None))
