"""Pose accuracy and repeatability, commanded against attained, after ISO 9283:1998 §7.2.

For one commanded pose c = (x_c, y_c, z_c, R_c) reached n times, the attained poses
j = 1..n measured as (x_j, y_j, z_j, R_j):

    barycentre          x̄ = (1/n) Σ_j x_j           (ȳ, z̄ alike)
    accuracy (§7.2.1)   AP_x = x̄ - x_c,  AP_y = ȳ - y_c,  AP_z = z̄ - z_c
                        AP_p = sqrt(AP_x² + AP_y² + AP_z²)
                        AP_a = ā - a_c,  AP_b = b̄ - b_c,  AP_c = c̄ - c_c
    repeatability       l_j = sqrt((x_j - x̄)² + (y_j - ȳ)² + (z_j - z̄)²)
    (§7.2.2)            l̄ = (1/n) Σ_j l_j,   S_l = sqrt(Σ_j (l_j - l̄)² / (n - 1))
                        RP_l = l̄ + 3 S_l
                        RP_a = ±3 S_a,  S_a = sqrt(Σ_j (a_j - ā)² / (n - 1))   (b, c alike)

The standard's a, b, c are the rotations about the x, y, z axes of the frame the poses are
given in. Here the orientation error of a measurement is the rotation vector of its error
rotation in that frame, (rx, ry, rz)_j = log3(R_j R_c^T) (R_j = exp([r_j]) R_c), so that
a_j - a_c = rx_j, and AP_a = mean_j rx_j, RP_a = 3 S of rx (ry, rz alike). To first order
these are the standard's angle differences where the commanded orientation is the frame's
own; unlike differences of Euler angles (seed 004's Δα, Δβ, Δγ) they keep their meaning at
every orientation (roll and yaw share an axis at pitch ±90°).

Seed 004's Table III pools every attained measurement of every pose: per axis the mean
error e̅ and its spread 3σ (σ the sample standard deviation, n - 1), written e̅ ± 3σ, and
the improvement of an axis is the cut of that 3σ index: 1 - 3σ_after / 3σ_before. Its
Table IV lists per pose the commanded pose and the mean error per axis (AP_x ... AP_c).

Everything here is in SI units: positions [m], angles [rad].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

POSITION_AXES = ("x", "y", "z")
ORIENTATION_AXES = ("rx", "ry", "rz")


def rotation_errors(commanded: np.ndarray, attained: np.ndarray) -> np.ndarray:
    """(n, 3) rotation vectors log3(R_j R_c^T) [rad] of attained rotations (n, 3, 3) about
    the commanded one (3, 3), in the frame both are given in."""
    from ..lie import log3_batch
    E = np.asarray(attained, float).reshape(-1, 3, 3) @ np.asarray(commanded, float).T
    return log3_batch(E)


def sample_std(v: np.ndarray, axis: int = 0) -> np.ndarray:
    """Sample standard deviation, divisor n - 1 (ISO 9283's S)."""
    return np.std(v, axis=axis, ddof=1)


@dataclass(frozen=True)
class PoseFigures:
    """ISO 9283 figures of one commanded pose (SI units: [m], [rad]).

    Attributes:
        pose: the pose's id. n: attained measurements of it.
        commanded: (3,) position [m]; commanded_R: (3, 3) rotation or None.
        mean_error: (3,) AP_x, AP_y, AP_z [m]; mean_error_rot: AP_a, AP_b, AP_c [rad] or None.
        three_sigma: (3,) 3 S_x, 3 S_y, 3 S_z [m]; three_sigma_rot: RP_a, RP_b, RP_c [rad].
        ap_p: AP_p [m]. rp_l: RP_l = l̄ + 3 S_l [m].
    """

    pose: str
    n: int
    commanded: np.ndarray
    commanded_R: np.ndarray | None
    mean_error: np.ndarray
    mean_error_rot: np.ndarray | None
    three_sigma: np.ndarray
    three_sigma_rot: np.ndarray | None
    ap_p: float
    rp_l: float

    @property
    def commanded_rpy(self) -> np.ndarray | None:
        """The commanded roll, pitch, yaw [rad], R = Rz(yaw) Ry(pitch) Rx(roll)."""
        from ..rotations import matrix_to_rpy
        return None if self.commanded_R is None else matrix_to_rpy(self.commanded_R[None])[0]


def pose_figures(pose: str, commanded: np.ndarray, attained: np.ndarray,
                 commanded_R: np.ndarray | None = None,
                 attained_R: np.ndarray | None = None) -> PoseFigures:
    """AP and RP of one pose from its commanded position (3,) [m] (and rotation (3, 3)) and
    its n >= 2 attained positions (n, 3) [m] (and rotations (n, 3, 3))."""
    attained = np.asarray(attained, float).reshape(-1, 3)
    n = len(attained)
    if n < 2:
        raise ValueError(f"pose {pose}: {n} attained measurement(s); RP needs n >= 2")
    bary = attained.mean(axis=0)
    ap = bary - commanded
    dist = np.linalg.norm(attained - bary, axis=1)
    rp_l = float(dist.mean() + 3 * sample_std(dist))
    mean_rot = sigma_rot = None
    if commanded_R is not None and attained_R is not None:
        d = rotation_errors(commanded_R, attained_R)
        mean_rot, sigma_rot = d.mean(axis=0), 3 * sample_std(d)
    return PoseFigures(str(pose), n, np.asarray(commanded, float),
                       None if commanded_R is None else np.asarray(commanded_R, float),
                       ap, mean_rot, 3 * sample_std(attained), sigma_rot,
                       float(np.linalg.norm(ap)), rp_l)


@dataclass(frozen=True)
class AxisIndex:
    """Seed 004's Table III of one axis: mean error ± 3σ over every measurement [m or rad]."""

    mean: float
    three_sigma: float


@dataclass(frozen=True)
class Accuracy:
    """Figures of one set of commands (nominal or compensated) on every pose.

    Attributes:
        poses: per pose, in the targets' order.
        axes: {axis: AxisIndex} pooled over every measurement (x, y, z [m]; rx, ry, rz
            [rad] when both targets and attained poses have orientations).
        n_measurements: attained rows used.
    """

    poses: list[PoseFigures]
    axes: dict
    n_measurements: int

    @property
    def orientation(self) -> bool:
        return "rx" in self.axes

    @property
    def ap_p_max(self) -> float:
        return max(p.ap_p for p in self.poses)

    @property
    def ap_p_mean(self) -> float:
        return float(np.mean([p.ap_p for p in self.poses]))

    @property
    def rp_l_max(self) -> float:
        return max(p.rp_l for p in self.poses)

    def to_dict(self) -> dict:
        def axes(v, names):
            return None if v is None else {a: float(x) for a, x in zip(names, v, strict=True)}
        out: dict = {"n_poses": len(self.poses), "n_measurements": self.n_measurements,
               "AP_p_max_m": self.ap_p_max, "AP_p_mean_m": self.ap_p_mean,
               "RP_l_max_m": self.rp_l_max,
               "axes": {a: {"mean" + _unit(a): v.mean, "three_sigma" + _unit(a): v.three_sigma}
                        for a, v in self.axes.items()},
               "poses": []}
        for p in self.poses:
            out["poses"].append({
                "pose": p.pose, "n": p.n,
                "commanded_m": axes(p.commanded, POSITION_AXES),
                "commanded_rpy_rad": axes(p.commanded_rpy, ("roll", "pitch", "yaw")),
                "AP_m": axes(p.mean_error, POSITION_AXES), "AP_p_m": p.ap_p,
                "AP_rad": axes(p.mean_error_rot, ORIENTATION_AXES),
                "three_sigma_m": axes(p.three_sigma, POSITION_AXES), "RP_l_m": p.rp_l,
                "RP_rad": axes(p.three_sigma_rot, ORIENTATION_AXES)})
        return out


def _unit(axis: str) -> str:
    return "_m" if axis in POSITION_AXES else "_rad"


def accuracy(ids: list[str], commanded: np.ndarray, commanded_R: np.ndarray | None,
             groups: list[np.ndarray], attained: np.ndarray,
             attained_R: np.ndarray | None) -> Accuracy:
    """Figures of every pose: ``ids`` (P,) and ``commanded`` (P, 3) [m] (``commanded_R``
    (P, 3, 3) or None) of the targets; ``groups[i]`` the rows of ``attained`` (N, 3) [m]
    (``attained_R`` (N, 3, 3) or None) that reached pose i."""
    rpy = commanded_R is not None and attained_R is not None
    poses, errs = [], []
    for i, rows in enumerate(groups):
        cR, aR = ((commanded_R[i], attained_R[rows])
                  if commanded_R is not None and attained_R is not None else (None, None))
        pf = pose_figures(ids[i], commanded[i], attained[rows], cR, aR)
        poses.append(pf)
        e = attained[rows] - commanded[i]
        if cR is not None and aR is not None:
            e = np.hstack([e, rotation_errors(cR, aR)])
        errs.append(e)
    e = np.vstack(errs)
    names = POSITION_AXES + (ORIENTATION_AXES if rpy else ())
    axes = {a: AxisIndex(float(e[:, j].mean()), float(3 * sample_std(e[:, j])))
            for j, a in enumerate(names)}
    return Accuracy(poses, axes, len(e))


def improvement(before: Accuracy, after: Accuracy) -> dict:
    """{axis: 1 - 3σ_after / 3σ_before} (seed 004's "improved by"), for the axes of both."""
    return {a: float(1 - after.axes[a].three_sigma / before.axes[a].three_sigma)
            for a in after.axes if a in before.axes and before.axes[a].three_sigma > 0}
