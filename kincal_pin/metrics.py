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


def pose_uncertainty(fit, prob=None, left_out: bool = False) -> np.ndarray | None:
    """(N,) the calibrated model's own uncertainty at each pose of ``prob``: the standard
    deviation of its predicted marker pose that the parameters' covariance gives, in units of
    the fitted noise (per component, the largest over the pose's row blocks: position,
    orientation, ...). ``prob``: a problem over the fit's parameters at other poses (the
    validation poses': ``build_problem`` with the fit's frames and targets); default the
    fit's own (training) poses. ``left_out``: at each of the fit's own poses, the uncertainty
    of the fit made without that pose (leave-one-out; what a new pose like it gets).
    None when the covariance failed its check, no parameter is free, the residuals are zero
    or a figure is not finite.

    With ``H = (J^T J)^-1`` (the covariance over the reduced chi-square; the prior's rows
    included) and ``J_i`` a pose's weighted Jacobian rows, ``P_i = J_i H J_i^T``, it is the
    square root of the mean of ``P_i``'s diagonal over a block's rows. At a training pose
    ``P_i`` is a block of the hat matrix, at most 1: a fitted pose is never more uncertain
    than its own measurement; left out, a linear fit's is ``P_i (I - P_i)^-1`` (unbounded: a
    pose that alone determines a direction). A held-out pose above both lies where the
    training poses do not determine the model, and its held-out error is mostly the model's
    uncertainty, not the noise (``diagnostics``, ``validation_extrapolates``)."""
    if fit.covariance_problem:
        return None
    s2 = 2.0 * fit.solution.cost / max(fit.dof, 1)
    # the parameters the fit moves (with the minimum-norm representation H has the base
    # set's rank over more of them)
    idx = np.flatnonzero(fit.moved)
    if not s2 > 0 or not idx.size:
        return None
    p = fit.problem if prob is None else prob
    if list(p.names) != list(fit.problem.names):
        from .errors import InvalidArgument
        raise InvalidArgument("pose_uncertainty: the problem's parameters are not the fit's")
    J = fit.solution.jacobian if p is fit.problem else None
    if J is None:
        _, J = p.residuals(fit.x, jacobian=True)
    Jf = J[:p.n_measurement_residuals, idx]
    if p is not fit.problem:  # its rows in the fit's noise units (its weights may differ)
        w = np.ones(len(Jf))
        for b in p.layout:
            w[b.rows] = p.layout.sigma_of(b, p.sigmas) / p.layout.sigma_of(b, fit.problem.sigmas)
        Jf = Jf * w[:, None]
    H = fit.covariance[np.ix_(idx, idx)] / s2
    rows = p.layout.pose_rows()
    if left_out:
        d = np.empty(rows.shape)
        for a in range(0, len(rows), 4096):  # (N, k, k) blocks, a bounded number at a time
            Ji = Jf[rows[a:a + 4096]]
            lam, V = np.linalg.eigh(Ji @ H @ Ji.transpose(0, 2, 1))
            lam = np.clip(lam, 0.0, 1.0)
            with np.errstate(divide="ignore"):
                g = np.where(lam < 1.0 - 1e-12, lam / (1.0 - lam), np.inf)
            d[a:a + 4096] = np.einsum("nij,nj,nij->ni", V, g, V)
    else:
        d = np.einsum("ij,jk,ik->i", Jf, H, Jf)[rows]
    out = np.zeros(len(rows))
    for _, cols in p.layout.pose_row_blocks():
        out = np.maximum(out, d[:, cols].mean(axis=1))
    out = np.sqrt(np.clip(out, 0.0, None))
    return out if np.all(np.isfinite(out)) else None
