"""The registry of residual kinds: one entry per kind (``KINDS``), and which kinds a marker
has (``marker_kinds``). A new kind is a file of its own with a ``ResidualKind`` class and an
entry here; the row layout (``layout.RowLayout``), the weights, the sigma estimates,
planning and the metrics follow from its attributes."""

from __future__ import annotations

from .distance import Distance
from .fixed_point import FixedPoint
from .ik import ActuatorIK
from .joint_space import JointSpace
from .kind import ResidualKind, ToolPointKind
from .plane import Plane
from .pose import Orientation
from .position import Position

KINDS: dict[str, ResidualKind] = {k.name: k for k in (
    Position(), Orientation(), ActuatorIK(), JointSpace(), Plane(), FixedPoint(), Distance())}

#: the residual kinds of each marker kind (``MarkerData.kind``), in row order
MARKER_KINDS = {"pose": ("position", "orientation"), "position": ("position",),
                "orientation": ("orientation",), "plane": ("plane",), "point": ("point",),
                "distance": ("distance",)}

#: the marker kinds whose rows come from a tool point against a target (no sensor frame)
TOOL_KINDS = tuple(k for k, v in KINDS.items() if isinstance(v, ToolPointKind))


def marker_kinds(m) -> tuple:
    """The residual kinds of marker ``m`` (``MarkerData``), in row order."""
    return MARKER_KINDS[m.kind]


def tool_kind(m) -> ToolPointKind | None:
    """The tool-point kind of marker ``m``, or None (a sensor marker)."""
    k = KINDS.get(m.kind)
    return k if isinstance(k, ToolPointKind) else None
