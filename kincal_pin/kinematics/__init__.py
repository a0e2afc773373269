"""A robot's kinematics behind one protocol (``base.Kinematics``): ``serial`` for trees,
``closed_loop`` for robots with loops. ``kinematics_of(robot)`` is what the loader calls."""

from __future__ import annotations

from .base import Kinematics


def kinematics_of(robot) -> Kinematics:
    """The kinematics of a loaded robot: closed-loop where its description declares loops."""
    if robot.loops:
        from .closed_loop import ClosedLoopKinematics
        return ClosedLoopKinematics(robot)
    from .serial import SerialKinematics
    return SerialKinematics(robot)


__all__ = ["Kinematics", "kinematics_of"]
