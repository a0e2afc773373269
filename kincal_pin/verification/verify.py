"""The confirmatory experiment's figures: commanded targets against the attained poses
measured after commanding them, with the nominal commands (before) and the compensated
ones (after), ISO 9283 style (``iso9283``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..errors import InvalidArgument, MeasurementError
from .attained import PoseTable
from .iso9283 import Accuracy, accuracy, improvement

FRAMES = ("sensor", "base")


@dataclass(frozen=True)
class Verification:
    """Accuracy as commanded against attained.

    Attributes:
        robot: the result's robot. frame: the frame of the targets ("sensor": the
            measuring instrument's; "base": the robot's base, the attained poses mapped into
            it by the result's base-in-sensor placement).
        after: the compensated commands' figures; before: the nominal ones' or None.
        improvement: {axis: 1 - 3σ_after / 3σ_before} or {}.
        sources: {"result", "targets", "after", "before"}: the files read.
        notes: what the reader ignored or the comparison left out.
    """

    robot: str
    frame: str
    after: Accuracy
    before: Accuracy | None
    improvement: dict
    sources: dict
    notes: list

    def to_dict(self) -> dict:
        return {"kind": "kincal verification (ISO 9283 pose accuracy and repeatability)",
                "robot": self.robot, "frame": self.frame, "sources": self.sources,
                "units": {"position": "m", "orientation": "rad: rx, ry, rz, the rotation "
                          "vector log3(R_attained R_commanded^T) about the frame's x, y, z; "
                          "commanded roll, pitch, yaw: R = Rz(yaw) Ry(pitch) Rx(roll)"},
                "after": self.after.to_dict(),
                "before": None if self.before is None else self.before.to_dict(),
                "improvement": self.improvement, "notes": self.notes}


def result_robot(d: dict) -> tuple[str, list]:
    """(robot name, its joint reading names) of a result dict."""
    data = d["data"].get("train") or next(iter(d["data"].values()))
    return d["robot"]["name"], list(data["joint_names"])


def _to_base(table: PoseTable, B: pin.SE3) -> PoseTable:
    """``table``'s poses (sensor frame) in the robot base frame, B the base in the sensor."""
    from ..rotations import matrix_to_rpy, rpy_to_matrix
    Binv = B.inverse()
    P = table.position @ Binv.rotation.T + Binv.translation
    rpy = None
    if table.rpy is not None:
        rpy = matrix_to_rpy(Binv.rotation[None] @ rpy_to_matrix(table.rpy))
    return PoseTable(table.source, table.pose, P, rpy, table.rows, table.commands,
                     table.joint_names, table.q, table.repeat, table.notes, table.robot)


def _groups(targets: PoseTable, attained: PoseTable, label: str) -> list:
    """Per target, the rows of ``attained`` that reached it; every attained row's pose must
    be a target and every target reached at least twice (RP needs repeats)."""
    index = {p: i for i, p in enumerate(targets.pose)}
    groups: list[list[int]] = [[] for _ in targets.pose]
    for r, p in enumerate(attained.pose):
        if p not in index:
            raise MeasurementError(f"pose {p!r} is not a target of {targets.source}",
                                   source=attained.source, row=attained.row(r), column="pose")
        groups[index[p]].append(r)
    for i, rows in enumerate(groups):
        if not rows:
            raise MeasurementError(f"pose {targets.pose[i]!r} has no attained row in "
                                   f"{attained.source} ({label})", source=targets.source,
                                   row=targets.row(i), column="pose")
        if len(rows) < 2:
            raise MeasurementError(f"pose {targets.pose[i]!r} was attained once; its "
                                   "repeatability (RP) needs repeats: at least 2 rows per pose",
                                   source=attained.source, row=attained.row(rows[0]),
                                   column="pose")
    return [np.array(g) for g in groups]


def verify(result, targets, attained, before=None, frame: str = "sensor",
           source: str = "result") -> Verification:
    """Figures of the attained poses against the commanded targets.

    Args:
        result: the calibration result (a ``CalibrationResult``, its ``to_dict()``, or the
            path of a result file): its robot (the attained rows' joint commands must be its
            joints) and its base in the sensor frame (``frame="base"``).
        targets: the commanded tool poses (a ``PoseTable`` or the path of a targets CSV).
            attained: the measured ones (a table or a CSV's path); with a ``commands``
            column, its nominal rows are the "before" and its compensated rows the "after".
        before: the attained poses of the nominal commands, in a file of their own.
        frame: where the targets are given: "sensor" (as measured) or "base" (the robot's
            base frame; the attained poses are mapped into it).
    """
    if frame not in FRAMES:
        raise InvalidArgument(f"frame={frame!r}: one of {', '.join(FRAMES)}")
    if hasattr(result, "to_dict"):
        result = result.to_dict()
    elif not isinstance(result, dict):
        from ..result_schema import load_result
        source, result = str(result), load_result(result)
    robot, names = result_robot(result)
    from .attained import read_pose_table
    targets, attained, before = (
        t if t is None or isinstance(t, PoseTable) else
        read_pose_table(t, what, names, robot)
        for t, what in ((targets, "targets"), (attained, "attained"), (before, "attained")))
    notes = list(targets.notes) + list(attained.notes)
    sets = {"after": attained}
    if attained.commands is not None:
        if before is not None:
            raise MeasurementError(f"has a 'commands' column and {before.source} was given as "
                                   "the nominal commands' measurements too: give one or the "
                                   "other", source=attained.source, column="commands")
        tags = np.array(attained.commands)
        sets = {k: attained.subset(np.flatnonzero(tags == k)) for k in ("before", "after")
                if np.any(tags == k)}
        if "after" not in sets:
            raise MeasurementError("no row of compensated commands ('commands' is 'nominal' in "
                                   "every row)", source=attained.source, column="commands")
    elif before is not None:
        if before.commands is not None:
            raise MeasurementError("has a 'commands' column: the --before file holds the "
                                   "nominal commands' measurements only", source=before.source,
                                   column="commands")
        sets["before"] = before
        notes += list(before.notes)
    for tab in (targets, *sets.values()):
        if tab.robot is not None and tab.robot != robot:
            raise MeasurementError(f"these poses are of {tab.robot}, the result {source} of "
                                   f"{robot}", source=tab.source)
        if tab.joint_names is not None and list(tab.joint_names) != names:
            raise MeasurementError(f"its joint commands are not those of {robot}, the robot "
                                   f"of {source}", source=tab.source)
    if frame == "base":
        from ..result import se3_from_dict
        B = se3_from_dict(result["base_in_sensor"])
        sets = {k: _to_base(v, B) for k, v in sets.items()}
    use_rpy = targets.rpy is not None and all(t.rpy is not None for t in sets.values())
    if targets.rpy is not None and not use_rpy:
        notes.append("the targets have orientations but the attained poses do not: "
                     "positions only")
    from ..rotations import rpy_to_matrix
    figs = {}
    for k, tab in sets.items():
        label = "nominal commands" if k == "before" else "compensated commands"
        groups = _groups(targets, tab, label)
        figs[k] = accuracy(targets.pose, targets.position,
                           rpy_to_matrix(targets.rpy) if use_rpy else None,
                           groups, tab.position, rpy_to_matrix(tab.rpy) if use_rpy else None)
    b = figs.get("before")
    return Verification(robot, frame, figs["after"], b,
                        improvement(b, figs["after"]) if b is not None else {},
                        {"result": source, "targets": targets.source,
                         "after": sets["after"].source,
                         "before": sets["before"].source if "before" in sets else None},
                        notes)
