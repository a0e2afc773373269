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
