"""Poses out of a recording: where the robot stood still, and what was measured there.

A recording streams joint readings and marker samples, each at its own rate, while the robot
moves from pose to pose; a calibration needs poses. Here (pure numpy, no ROS types):

- a joint sample is *still* when every joint's speed there is at most ``velocity``
  [rad/s; m/s for a prismatic joint]: the recorded velocity when the recording has one for
  every joint, else central finite differences of the positions over +-``window`` / 10;
- a *still stretch* is a maximal run of still samples lasting at least ``window`` [s];
  shorter runs are dropped (counted);
- a marker sample is *paired* when a joint sample's stamp differs from its own by at most
  ``tolerance`` [s] (else it is unpaired, counted); a paired one whose stamp lies within a
  still stretch (from its first to its last still sample) belongs to that stretch, any
  other was taken while the robot moved or settled and is dropped (counted);
- one pose per still stretch that every marker has a sample in: the mean of its joint
  samples and of each marker's samples (positions averaged, rotations by the chordal mean,
  the rotation nearest the average matrix), their spread (standard deviation) kept beside it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin


@dataclass(frozen=True)
class StillOptions:
    """How a recording becomes poses.

    Attributes:
        tolerance: largest stamp difference between a marker sample and the joint sample it
            is paired with [s].
        velocity: largest joint speed of a still robot [rad/s; m/s for prismatic joints].
        window: shortest still stretch that becomes a pose [s].
    """

    tolerance: float = 0.05
    velocity: float = 0.01
    window: float = 0.5

    def __post_init__(self):
        for name, low in (("tolerance", 0.0), ("velocity", 0.0), ("window", 0.0)):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > low):
                from ..errors import InvalidArgument
                raise InvalidArgument(f"{name} {v!r}: a finite number > 0 is needed")


def joint_speed(t: np.ndarray, q: np.ndarray, v: np.ndarray | None = None,
                span: float = 0.05) -> np.ndarray:
    """(N,) largest joint speed at each sample [rad/s, m/s]: ``|v|`` when given, else central
    finite differences of ``q`` (N, J) over the stamps ``t`` (N,) [s] (strictly increasing)
    between the samples ``span`` [s] before and after (the neighbours where the samples are
    further apart; one-sided at the ends). Over a span rather than neighbour to neighbour,
    the encoders' noise does not grow with the rate: 1e-5 rad of noise at 500 Hz, a UR10 at
    rest for 0.9 s, reads median 5.7e-3 and largest 1.4e-2 rad/s neighbour to neighbour (over
    the default 0.01 threshold), 2.3e-4 and 5.5e-4 rad/s over +-0.05 s
    (tests/test_bag.py::test_noisy_encoders_at_a_high_rate_still_stand_still, -s)."""
    if v is not None:
        return np.abs(v).max(axis=1)
    n = len(t)
    if n < 2:
        return np.full(n, np.inf)
    i = np.arange(n)
    lo = np.minimum(np.searchsorted(t, t - span, side="left"), np.maximum(i - 1, 0))
    hi = np.maximum(np.searchsorted(t, t + span, side="right") - 1, np.minimum(i + 1, n - 1))
    dq = np.abs(q[hi] - q[lo]).max(axis=1)
    return dq / (t[hi] - t[lo])


def still_stretches(t: np.ndarray, speed: np.ndarray, velocity: float,
                    window: float) -> tuple[list[tuple[int, int]], int]:
    """([(start, stop)] index ranges of the still stretches, count of still runs shorter
    than ``window`` [s], dropped)."""
    still = speed <= velocity
    edges = np.flatnonzero(np.diff(np.r_[0, still.astype(np.int8), 0]))
    runs = list(zip(edges[::2], edges[1::2], strict=True))
    kept = [(int(a), int(b)) for a, b in runs if t[b - 1] - t[a] >= window]
    return kept, len(runs) - len(kept)


def pair(t_joint: np.ndarray, stretches: list[tuple[int, int]], t_marker: np.ndarray,
         tolerance: float) -> tuple[np.ndarray, int, int]:
    """((M,) stretch number of each marker sample, -1 if none; count unpaired (no joint
    sample within ``tolerance`` [s]); count paired but outside every still stretch (taken
    while moving, or between a moving and a still joint sample)).

    A marker sample belongs to a stretch when its stamp lies within the stretch's span
    (first to last still joint sample): one stamped just before the first still sample may
    see the robot still settling, so it is not averaged in."""
    t_marker = np.asarray(t_marker, float)
    if len(t_joint) == 0:
        return np.full(len(t_marker), -1), len(t_marker), 0
    j = np.clip(np.searchsorted(t_joint, t_marker), 1, max(len(t_joint) - 1, 1))
    j = np.minimum(j, len(t_joint) - 1)
    gap = np.minimum(np.abs(t_marker - t_joint[j - 1]), np.abs(t_joint[j] - t_marker))
    near = gap <= tolerance
    if stretches:
        first = t_joint[[a for a, _ in stretches]]
        last = t_joint[[b - 1 for _, b in stretches]]
        s = np.searchsorted(first, t_marker, side="right") - 1
        inside = (s >= 0) & (t_marker <= last[np.maximum(s, 0)])
    else:
        s = np.full(len(t_marker), -1)
        inside = np.zeros(len(t_marker), bool)
    out = np.where(near & inside, s, -1)
    return out, int((~near).sum()), int((near & ~inside).sum())


def mean_rotation(R: np.ndarray) -> tuple[np.ndarray, float]:
    """(the chordal mean of (M, 3, 3) rotations, the RMS angle of the samples about it [rad])."""
    U, _, Vt = np.linalg.svd(R.mean(axis=0))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    Rm = U @ D @ Vt
    ang = [np.linalg.norm(pin.log3(Rm.T @ r)) for r in R]
    return Rm, float(np.sqrt(np.mean(np.square(ang))))


def spread(x: np.ndarray) -> float:
    """RMS distance of (M, D) samples from their mean (0 for one sample) [their unit]."""
    return float(np.sqrt(np.mean(np.sum((x - x.mean(axis=0)) ** 2, axis=1))))
