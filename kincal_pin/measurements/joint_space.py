"""Joint-space identification (seed 002 eq. 39): a sensor gives tree joints directly; the
loops predict the other readings (rows: ``loops.joint_space.JointSpaceProblem``, a problem of
its own: its data are joint values, not marker poses)."""

from __future__ import annotations

from .kind import ResidualKind


class JointSpace(ResidualKind):
    """Predicted minus read joint values [rad] of the joints the sensor does not give."""

    name = "joint_space"
    rows_per_pose = 0  # one per predicted reading (JointSpaceProblem)
    unit = "rad"
    sigma = "orientation"
    columns = ()
    description = "predicted minus read joint values of the loops' remaining readings [rad]"
    blind_spot = "what moves no predicted reading (the sensed joints' own placements)"
    marker_frame = "none"
    uses_sensor = False
