"""Accuracy figures in the spirit of ISO 9283: position [m] and orientation [rad] errors
between predicted and measured marker poses, in norm and per axis."""

from __future__ import annotations

import numpy as np


def _stats(v: np.ndarray) -> dict:
    v = np.asarray(v, float)
    return {"rms": float(np.sqrt(np.mean(v ** 2))), "mean": float(np.mean(v)),
            "max": float(np.max(np.abs(v))), "std": float(np.std(v))}


def error_metrics(errors: dict) -> dict:
    """Figures from ``Problem.errors`` output ({k: (dp (N,3) [m], angles (N,) [rad] or None)}).

    Returns {"n_poses", "position_m": {"norm": stats, "x"/"y"/"z": stats},
    "orientation_rad": {"norm": stats} or None}, all markers pooled.
    """
    dps = np.vstack([dp for dp, _ in errors.values()])
    out = {"n_poses": int(len(next(iter(errors.values()))[0])),
           "position_m": {"norm": _stats(np.linalg.norm(dps, axis=1)),
                          **{a: _stats(dps[:, i]) for i, a in enumerate("xyz")}},
           "orientation_rad": None}
    angs = [a for _, a in errors.values() if a is not None]
    if angs:
        out["orientation_rad"] = {"norm": _stats(np.concatenate(angs))}
    return out


def per_pose_errors(errors: dict) -> dict:
    """{"position_m": (N,) norm per pose (markers pooled by max), "orientation_rad": (N,)}."""
    pos = np.max([np.linalg.norm(dp, axis=1) for dp, _ in errors.values()], axis=0)
    angs = [a for _, a in errors.values() if a is not None]
    return {"position_m": pos.tolist(),
            "orientation_rad": np.max(angs, axis=0).tolist() if angs else None}
