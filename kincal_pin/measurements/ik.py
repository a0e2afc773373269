"""Actuator-space residuals of a platform on PUS legs (``residual="ik"``): the actuator
values the closed-form inverse kinematics predicts from each measured platform pose minus
the readings, whitened by the pose noise (rows: ``Problem._ik_residuals``)."""

from __future__ import annotations

from .kind import ResidualKind


class ActuatorIK(ResidualKind):
    """One row per actuated joint and pose, in noise units (whitened by both sigmas)."""

    name = "ik"
    rows_per_pose = 0  # one per actuated joint: the layout is given their number
    unit = "1"
    sigma = "whitened"
    columns = ("x{k}", "y{k}", "z{k}", "phix{k}", "phiy{k}", "phiz{k}")
    description = ("actuator values from the closed-form inverse kinematics of the measured "
                   "platform pose minus the readings, whitened by the pose noise")
    blind_spot = "the legs' PUS geometry beyond the declared parameters (frames, offsets, physical)"
    marker_frame = "pose"
