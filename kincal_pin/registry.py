"""The registry of robots shipped in ``robots/``: one sorted entry per robot.

The folder ``robots/`` of the source tree is installed as the data package
``kincal_pin.robots_data``, so these files are found from a wheel too.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path


@dataclass(frozen=True)
class RobotEntry:
    """One robot of ``robots/``.

    Attributes:
        xacro: path of the description inside ``robots/``.
        description: one line saying what it is and where its numbers come from.
        markers: default marker links for simulation and demos.
        xacro_args: default xacro arguments.
    """

    xacro: str
    description: str
    markers: tuple[str, ...] = ()
    xacro_args: dict = field(default_factory=dict)


REGISTRY: dict[str, RobotEntry] = dict(sorted({
    "hybrid5dof": RobotEntry(
        xacro="hybrid5dof/hybrid5dof.urdf.xacro",
        description="5-DOF serial-parallel hybrid arm (seed 002): parallelogram-driven elbow, "
                    "RUS wrist on three-stage parallelogram drives",
        markers=("tool",),
    ),
    "docking_pus": RobotEntry(
        xacro="docking_pus/docking_pus.urdf.xacro",
        description="3-3-PUS 6-DOF docking simulator (seed 004): six rails, S joints on a "
                    "900 mm circle",
        markers=("platform",),
    ),
    "cmm3dof": RobotEntry(
        xacro="cmm3dof/cmm3dof.urdf.xacro",
        description="3-DOF arm used as a CMM (seed 003, Table 1 modified-DH parameters)",
        markers=("tip",),
    ),
}.items()))


def robots_root() -> Path:
    """Folder holding the robot descriptions (``robots/`` or its installed copy)."""
    return Path(str(resources.files("kincal_pin.robots_data")))


def robot_path(name: str) -> Path:
    return robots_root() / REGISTRY[name].xacro
