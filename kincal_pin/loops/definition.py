"""Loop definitions next to the URDF tree.

Inside the robot description (xacro keeps these elements; URDF parsers ignore them)::

    <robot name="r" xmlns:kincal="https://kincal-pin.org/loops">
      <kincal:actuated joints="motor_a motor_b"/>
      <kincal:loop name="para1" type="planar">        <!-- four-bar / parallelogram -->
        <kincal:frame link="coupler" xyz="0.074 0 0"/>  <!-- the cut revolute joint, seen -->
        <kincal:frame link="output" xyz="0 0 0"/>       <!-- from both sides; its axis is z -->
      </kincal:loop>
      <kincal:loop name="leg1" type="point"> ... </kincal:loop>   <!-- S joint of RUS / PUS -->
      <kincal:loop name="weld" type="rigid"> ... </kincal:loop>   <!-- 6D closure -->
      <kincal:reference joint="motor_a" value="1.0"/>  <!-- nominal assembly (warm start) -->
    </robot>

Kinds: ``planar`` (two in-plane equations: the cut revolute's axis is the z axis of the first
frame), ``point`` (three: the origins coincide), ``rigid`` (six: the frames coincide). Each
frame is a link with an optional ``xyz`` [m] / ``rpy`` [rad] offset. The joints named in
``<kincal:actuated>`` are driven; every other movable joint is passive, solved by loop
closure. A multi-stage parallelogram drive is several planar loops in series.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from lxml import etree

from ..errors import LoopDefinitionError

NS = "https://kincal-pin.org/loops"
KINDS = {"planar": 2, "point": 3, "rigid": 6}


@dataclass(frozen=True)
class LoopFrame:
    """One side of a closure: a link and a placement in it, or (loops read from MJCF) a
    Pinocchio joint id and a placement in that joint's frame."""

    link: str | None
    placement: pin.SE3
    joint: int | None = None


@dataclass
class LoopDef:
    name: str
    kind: str
    a: LoopFrame
    b: LoopFrame
    line: int | None = None

    @property
    def size(self) -> int:
        return KINDS[self.kind]


@dataclass
class LoopSpec:
    """The loops of a robot and its actuated joints."""

    loops: list = field(default_factory=list)
    actuated: list = field(default_factory=list)
    source: str = ""
    #: joint values of the reference (nominal) assembly, the warm start of loop closure
    reference: dict = field(default_factory=dict)

    def __bool__(self) -> bool:
        return bool(self.loops)


def _floats(text: str | None, n: int, what: str, source: str, line) -> np.ndarray:
    if text is None:
        return np.zeros(n)
    try:
        v = np.array([float(x) for x in text.split()])
    except ValueError:
        v = np.array([])
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise LoopDefinitionError(source, f"{what}={text!r}: needs {n} finite numbers", line=line)
    return v


def _q(tag: str) -> str:
    return f"{{{NS}}}{tag}"


def parse_loops(root: etree._Element, source: str, links: set[str],
                joints: dict[str, str]) -> LoopSpec:
    """Read the ``kincal:`` elements of a parsed URDF.

    Args:
        links: the URDF's link names; joints: {joint name: type}.
    Raises:
        LoopDefinitionError naming the element and its line.
    """
    spec = LoopSpec(source=source)
    seen = set()
    for el in root.iter():
        if not isinstance(el.tag, str) or not el.tag.startswith(f"{{{NS}}}"):
            continue
        tag = etree.QName(el).localname
        line = el.sourceline
        if tag == "actuated":
            names = (el.get("joints") or "").split()
            if not names:
                raise LoopDefinitionError(source, "<kincal:actuated> needs joints=\"...\"", line=line)
            for n in names:
                if n not in joints:
                    raise LoopDefinitionError(
                        source, f"<kincal:actuated>: joint {n!r} is not a joint of the robot "
                        f"(joints: {', '.join(sorted(joints))})", line=line)
                if joints[n] in ("fixed", "floating", "planar"):
                    raise LoopDefinitionError(source, f"<kincal:actuated>: joint {n!r} is "
                                              f"{joints[n]}, not a one-dof joint", line=line)
                if n in spec.actuated:
                    raise LoopDefinitionError(source, f"<kincal:actuated>: joint {n!r} listed twice", line=line)
                spec.actuated.append(n)
        elif tag == "loop":
            name = el.get("name")
            if not name:
                raise LoopDefinitionError(source, "<kincal:loop> without a name", line=line)
            if name in seen:
                raise LoopDefinitionError(source, f"<kincal:loop name={name!r}> defined twice", line=line)
            seen.add(name)
            kind = el.get("type")
            if kind not in KINDS:
                raise LoopDefinitionError(source, f"<kincal:loop name={name!r}>: type {kind!r} is not "
                                          f"one of {', '.join(KINDS)}", line=line)
            frames = [c for c in el if isinstance(c.tag, str) and c.tag == _q("frame")]
            others = [c for c in el if isinstance(c.tag, str) and c.tag != _q("frame")]
            if others:
                raise LoopDefinitionError(source, f"<kincal:loop name={name!r}>: unexpected "
                                          f"<{etree.QName(others[0]).localname}>", line=others[0].sourceline)
            if len(frames) != 2:
                raise LoopDefinitionError(source, f"<kincal:loop name={name!r}> needs exactly two "
                                          f"<kincal:frame>, found {len(frames)}", line=line)
            sides = []
            for f in frames:
                link = f.get("link")
                if link not in links:
                    raise LoopDefinitionError(source, f"<kincal:loop name={name!r}>: frame link "
                                              f"{link!r} is not a link of the robot", line=f.sourceline)
                xyz = _floats(f.get("xyz"), 3, "xyz", source, f.sourceline)
                rpy = _floats(f.get("rpy"), 3, "rpy", source, f.sourceline)
                sides.append(LoopFrame(link, pin.SE3(pin.rpy.rpyToMatrix(*rpy), xyz)))
            if sides[0].link == sides[1].link:
                raise LoopDefinitionError(source, f"<kincal:loop name={name!r}>: both frames on "
                                          f"link {sides[0].link!r}: nothing to close", line=line)
            spec.loops.append(LoopDef(name, kind, sides[0], sides[1], line))
        elif tag == "reference":
            joint, value = el.get("joint"), el.get("value")
            if joint not in joints:
                raise LoopDefinitionError(source, f"<kincal:reference>: joint {joint!r} is not a "
                                          "joint of the robot", line=line)
            spec.reference[joint] = float(_floats(value, 1, "value", source, line)[0])
        elif tag != "frame":
            raise LoopDefinitionError(source, f"unknown element <kincal:{tag}> (known: actuated, "
                                      "loop, frame, reference)", line=line)
        elif el.getparent() is None or el.getparent().tag != _q("loop"):
            raise LoopDefinitionError(source, "<kincal:frame> outside a <kincal:loop>", line=line)
    if spec.loops and not spec.actuated:
        raise LoopDefinitionError(source, "the robot has loops but no <kincal:actuated joints=\"...\"/>: "
                                  "say which joints are driven", line=root.sourceline)
    return spec


YAML_TYPES = {"6d": "rigid", "3d": "point"}


def loops_from_yaml(path, links: set[str], joints: dict[str, str]) -> LoopSpec:
    """Loops of a Gepetto example-parallel-robots sidecar (``robot.yaml``).

    Keys: ``closed_loop`` (pairs of frame names: here, links), ``type`` ("6d" rigid,
    "3d" point), ``name_mot`` (actuated joints: exact names, or a substring every actuated
    joint contains, as in that project), ``joint_name`` / ``joint_type`` (joints the sidecar
    would turn into spherical or universal ones: not supported; describe them as revolute
    chains in the URDF instead).
    """
    import yaml

    src = str(path)
    try:
        with open(path) as fh:
            d = yaml.safe_load(fh) or {}
    except (OSError, yaml.YAMLError) as exc:
        line = getattr(getattr(exc, "problem_mark", None), "line", None)
        raise LoopDefinitionError(src, f"cannot read the loop sidecar: {exc}",
                                  line=None if line is None else line + 1) from exc
    if not isinstance(d, dict):
        raise LoopDefinitionError(src, "expected a mapping with closed_loop, type, name_mot")
    pairs, types, mots = d.get("closed_loop") or [], d.get("type") or [], d.get("name_mot") or []
    for key, val in (("closed_loop", pairs), ("type", types), ("name_mot", mots)):
        if not isinstance(val, list):
            raise LoopDefinitionError(src, f"{key}: expected a list, got {type(val).__name__} "
                                      f"{val!r:.60}")
    for k, name in enumerate(mots):
        if not isinstance(name, str):
            raise LoopDefinitionError(src, f"name_mot[{k}]: expected a joint name, got {name!r:.60}")
    for k, pair in enumerate(pairs):
        if not (isinstance(pair, list) and all(isinstance(f, str) for f in pair)):
            raise LoopDefinitionError(src, f"closed_loop {k}: expected two frame names, got "
                                      f"{pair!r:.60}")
    if len(pairs) != len(types):
        raise LoopDefinitionError(src, f"{len(pairs)} closed_loop pairs but {len(types)} types")
    if d.get("joint_name") or d.get("joint_type"):
        raise LoopDefinitionError(src, "joint_name/joint_type (joints replaced by spherical or "
                                  "universal models) are not supported: write them as revolute "
                                  "chains in the URDF")
    spec = LoopSpec(source=src)
    for k, (pair, t) in enumerate(zip(pairs, types)):
        if not isinstance(t, str) or t not in YAML_TYPES:
            raise LoopDefinitionError(src, f"closed_loop {k}: type {t!r} is not one of 6d, 3d")
        if not isinstance(pair, (list, tuple)) or len(pair) != 2:
            raise LoopDefinitionError(src, f"closed_loop {k}: expected two frame names, got {pair!r}")
        for f in pair:
            if f not in links:
                raise LoopDefinitionError(src, f"closed_loop {k}: {f!r} is not a link of the robot")
        spec.loops.append(LoopDef(f"{pair[0]}-{pair[1]}", YAML_TYPES[t],
                                  LoopFrame(pair[0], pin.SE3.Identity()),
                                  LoopFrame(pair[1], pin.SE3.Identity())))
    for name in mots:
        hits = [name] if name in joints else sorted(j for j in joints if name in j)
        if not hits:
            raise LoopDefinitionError(src, f"name_mot {name!r} matches no joint (joints: "
                                      f"{', '.join(sorted(joints))})")
        spec.actuated += [h for h in hits if h not in spec.actuated]
    if spec.loops and not spec.actuated:
        raise LoopDefinitionError(src, "loops but no name_mot (actuated joints)")
    return spec


def loops_from_mjcf(path, model: pin.Model, point_constraints, frame_constraints) -> LoopSpec:
    """Loops of an MJCF file (``<equality>`` connect / weld, as Pinocchio's
    ``buildModelAndConstraintsFromMJCF`` returns them); actuated joints from ``<actuator>``."""
    src = str(path)
    spec = LoopSpec(source=src)
    for kind, cms in (("point", point_constraints), ("rigid", frame_constraints)):
        for k, cm in enumerate(cms):
            name = cm.name or f"{kind}{k}"
            spec.loops.append(LoopDef(name, kind, LoopFrame(None, cm.joint1_placement, cm.joint1_id),
                                      LoopFrame(None, cm.joint2_placement, cm.joint2_id)))
    root = etree.parse(src).getroot()
    for act in root.iter():
        if isinstance(act.tag, str) and act.getparent() is not None and act.getparent().tag == "actuator":
            j = act.get("joint")
            if j and j not in spec.actuated:
                if not model.existJointName(j):
                    raise LoopDefinitionError(src, f"<{act.tag} joint={j!r}>: no such joint", line=act.sourceline)
                spec.actuated.append(j)
    if spec.loops and not spec.actuated:
        raise LoopDefinitionError(src, "the MJCF has equality constraints but no <actuator> naming "
                                  "a joint: say which joints are driven", line=root.sourceline)
    return spec
