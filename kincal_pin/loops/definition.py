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
      <kincal:parameter name="para1.l_t" loop="para1" side="a" component="tx"
                        tolerance="0.155" unit="mm"/>     <!-- a named physical parameter -->
      <kincal:parameter name="arm.r" tolerance="0.062" unit="mm">  <!-- several terms -->
        <kincal:term joint="crank_a" component="tz" scale="-0.5"/>
        <kincal:term joint="crank_b" component="tz" scale="0.5"/>
      </kincal:parameter>
    </robot>

Kinds: ``planar`` (two in-plane equations: the cut revolute's axis is the z axis of the first
frame), ``point`` (three: the origins coincide), ``rigid`` (six: the frames coincide). Each
frame is a link with an optional ``xyz`` [m] / ``rpy`` [rad] offset. The joints named in
``<kincal:actuated>`` are driven; every other movable joint is passive, solved by loop
closure. A multi-stage parallelogram drive is several planar loops in series.

``<kincal:parameter>`` names a physical parameter (a coupler length, a rail direction) as a
direction in the space of elementary errors: a term moves a joint placement
(``joint="j1 j2"``: every listed joint the same way, e.g. coaxial joints), a loop frame
(``loop="name" side="a|b"``) or an actuated joint's zero (``component="offset"``) by
``scale`` times the parameter. ``component`` is tx, ty, tz [m] or rx, ry, rz [rad] of a twist
in the joint's own frame (``in="child"``, the default: ``M <- M exp6(xi)``) or in its parent's
frame (``in="parent"``: ``M <- exp6(xi) M``). ``tolerance`` (in ``unit``: m, mm, um, rad, deg)
is the manufacturing tolerance: the range simulations draw truths from and the prior of
shrunk identification. The declared parameters form the ``physical`` error model.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from lxml import etree

from ..errors import LoopDefinitionError
from ..geometry import MAX_ANGLE_RAD, MAX_LENGTH_M
from ..rotations import rpy_se3

NS = "https://kincal-pin.org/loops"
KINDS = {"planar": 2, "point": 3, "rigid": 6}
COMPONENTS = ("tx", "ty", "tz", "rx", "ry", "rz", "offset")
#: units a tolerance may be written in, and their SI factor
#: the largest |scale| of a <kincal:term> (a physical parameter moves an elementary error by
#: a factor of order one: half a coupler length, a lever ratio)
MAX_SCALE = 1e3
UNITS = {"m": ("m", 1.0), "mm": ("m", 1e-3), "um": ("m", 1e-6),
         "rad": ("rad", 1.0), "deg": ("rad", np.pi / 180)}


@dataclass(frozen=True)
class Term:
    """One elementary error a declared parameter moves: ``joint`` (a joint name) or ``loop`` +
    ``side``, the ``component``, the frame it is expressed in ("child" or "parent") and the
    ``scale``."""

    component: str
    scale: float = 1.0
    joint: str | None = None
    loop: str | None = None
    side: str | None = None
    frame: str = "child"


@dataclass
class DeclaredParameter:
    """A named physical parameter: ``unit`` ("m" or "rad"), ``tolerance`` [unit] or None."""

    name: str
    unit: str
    terms: list
    tolerance: float | None = None
    line: int | None = None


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


@dataclass(frozen=True)
class Workspace:
    """A link's task workspace: a cylinder about ``axis`` (x, y or z of the base frame) through
    ``center`` [m], of ``radius`` and ``length`` [m], orientations within ``max_angle`` [rad]
    of the reference (a rotation vector's norm)."""

    link: str
    axis: str
    center: tuple
    radius: float
    length: float
    max_angle: float
    line: int | None = None


@dataclass
class LoopSpec:
    """The loops of a robot and its actuated joints."""

    loops: list = field(default_factory=list)
    actuated: list = field(default_factory=list)
    source: str = ""
    #: joint values of the reference (nominal) assembly, the warm start of loop closure
    reference: dict = field(default_factory=dict)
    #: the description's named physical parameters (``<kincal:parameter>``)
    parameters: list = field(default_factory=list)
    #: the task workspace of a link (``<kincal:workspace>``), where simulations sample poses
    workspace: Workspace | None = None

    def __bool__(self) -> bool:
        return bool(self.loops)


def _floats(text: str | None, n: int, what: str, source: str, line,
            bound: float | None = None, element: str = "") -> np.ndarray:
    """``n`` finite numbers from an attribute; with ``bound``, each of magnitude at most
    ``bound`` (lengths [m]: ``MAX_LENGTH_M``, angles [rad]: ``MAX_ANGLE_RAD``, as for a URDF
    joint origin)."""
    if text is None:
        return np.zeros(n)
    try:
        v = np.array([float(x) for x in text.split()])
    except ValueError:
        v = np.array([])
    where = f"{element}: " if element else ""
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise LoopDefinitionError(source, f"{where}{what}={text!r}: needs {n} finite numbers",
                                  line=line)
    if bound is not None and np.max(np.abs(v)) > bound:
        raise LoopDefinitionError(source, f"{where}{what}={text!r}: beyond {bound:g} "
                                  "(m or rad): not a robot's geometry", line=line)
    return v


def _joint_range(root, joint: str):
    """(lower, upper) of a revolute / prismatic joint's <limit>, else None."""
    for j in root.findall("joint"):
        if j.get("name") == joint and j.get("type") in ("revolute", "prismatic"):
            lim = j.find("limit")
            try:
                return float(lim.get("lower")), float(lim.get("upper"))
            except (AttributeError, TypeError, ValueError):
                return None
    return None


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
                raise LoopDefinitionError(source, "<kincal:actuated> needs joints=\"...\"",
                                          line=line)
            for n in names:
                if n not in joints:
                    raise LoopDefinitionError(
                        source, f"<kincal:actuated>: joint {n!r} is not a joint of the robot "
                        f"(joints: {', '.join(sorted(joints))})", line=line)
                if joints[n] in ("fixed", "floating", "planar"):
                    raise LoopDefinitionError(source, f"<kincal:actuated>: joint {n!r} is "
                                              f"{joints[n]}, not a one-dof joint", line=line)
                if n in spec.actuated:
                    raise LoopDefinitionError(source,
                                              f"<kincal:actuated>: joint {n!r} listed twice",
                                              line=line)
                spec.actuated.append(n)
        elif tag == "loop":
            name = el.get("name")
            if not name:
                raise LoopDefinitionError(source, "<kincal:loop> without a name", line=line)
            if name in seen:
                raise LoopDefinitionError(source, f"<kincal:loop name={name!r}> defined twice",
                                          line=line)
            seen.add(name)
            kind = el.get("type")
            if kind not in KINDS:
                raise LoopDefinitionError(source,
                                          f"<kincal:loop name={name!r}>: type {kind!r} is not "
                                          f"one of {', '.join(KINDS)}", line=line)
            frames = [c for c in el if isinstance(c.tag, str) and c.tag == _q("frame")]
            others = [c for c in el if isinstance(c.tag, str) and c.tag != _q("frame")]
            if others:
                raise LoopDefinitionError(source, f"<kincal:loop name={name!r}>: unexpected "
                                          f"<{etree.QName(others[0]).localname}>",
                                          line=others[0].sourceline)
            if len(frames) != 2:
                raise LoopDefinitionError(source, f"<kincal:loop name={name!r}> needs exactly two "
                                          f"<kincal:frame>, found {len(frames)}", line=line)
            sides = []
            for f in frames:
                link = f.get("link")
                if link not in links:
                    raise LoopDefinitionError(source, f"<kincal:loop name={name!r}>: frame link "
                                              f"{link!r} is not a link of the robot",
                                              line=f.sourceline)
                el_name = f"<kincal:loop name={name!r}> frame on {link!r}"
                xyz = _floats(f.get("xyz"), 3, "xyz", source, f.sourceline, MAX_LENGTH_M, el_name)
                rpy = _floats(f.get("rpy"), 3, "rpy", source, f.sourceline, MAX_ANGLE_RAD, el_name)
                sides.append(LoopFrame(link, rpy_se3(xyz, rpy)))
            if sides[0].link == sides[1].link:
                raise LoopDefinitionError(source, f"<kincal:loop name={name!r}>: both frames on "
                                          f"link {sides[0].link!r}: nothing to close", line=line)
            spec.loops.append(LoopDef(name, kind, sides[0], sides[1], line))
        elif tag == "reference":
            joint, value = el.get("joint"), el.get("value")
            if joint not in joints:
                raise LoopDefinitionError(source, f"<kincal:reference>: joint {joint!r} is not a "
                                          "joint of the robot", line=line)
            where = f"<kincal:reference joint={joint!r}>"
            v = float(_floats(value, 1, "value", source, line,
                              MAX_LENGTH_M if joints[joint] == "prismatic" else MAX_ANGLE_RAD,
                              where)[0])
            rng = _joint_range(root, joint)
            if rng is not None and not rng[0] - 1e-9 <= v <= rng[1] + 1e-9:
                raise LoopDefinitionError(source, f"{where}: value {v:g} is outside the joint's "
                                          f"limits [{rng[0]:g}, {rng[1]:g}]", line=line)
            spec.reference[joint] = v
        elif tag == "parameter":
            spec.parameters.append(_parameter(el, source, joints))
        elif tag == "workspace":
            spec.workspace = _workspace(el, source, links)
        elif tag == "term":
            if el.getparent() is None or el.getparent().tag != _q("parameter"):
                raise LoopDefinitionError(source, "<kincal:term> outside a <kincal:parameter>",
                                          line=line)
        elif tag != "frame":
            raise LoopDefinitionError(source, f"unknown element <kincal:{tag}> (known: actuated, "
                                      "loop, frame, reference, parameter, term, workspace)",
                                      line=line)
        elif el.getparent() is None or el.getparent().tag != _q("loop"):
            raise LoopDefinitionError(source, "<kincal:frame> outside a <kincal:loop>", line=line)
    if spec.loops and not spec.actuated:
        raise LoopDefinitionError(source,
                                  "the robot has loops but no <kincal:actuated joints=\"...\"/>: "
                                  "say which joints are driven", line=root.sourceline)
    _check_parameters(spec, source, joints)
    return spec


def _parameter(el, source: str, joints: dict) -> DeclaredParameter:
    """One ``<kincal:parameter>``: its terms (attributes, or ``<kincal:term>`` children)."""
    line, name = el.sourceline, el.get("name")
    where = f"<kincal:parameter name={name!r}>"
    if not name:
        raise LoopDefinitionError(source, "<kincal:parameter> without a name", line=line)
    children = [c for c in el if isinstance(c.tag, str)]
    bad = [c for c in children if c.tag != _q("term")]
    if bad:
        raise LoopDefinitionError(source, f"{where}: unexpected <{etree.QName(bad[0]).localname}>",
                                  line=bad[0].sourceline)
    sources = children if children else [el]
    if children and el.get("component") is not None:
        raise LoopDefinitionError(source, f"{where}: give the terms either as attributes or as "
                                  "<kincal:term> children, not both", line=line)
    terms = []
    for t in sources:
        comp = t.get("component")
        if comp not in COMPONENTS:
            raise LoopDefinitionError(source, f"{where}: component {comp!r} is not one of "
                                      f"{', '.join(COMPONENTS)}", line=t.sourceline)
        frame = t.get("in", "child")
        if frame not in ("child", "parent"):
            raise LoopDefinitionError(source, f"{where}: in={frame!r} is not child or parent",
                                      line=t.sourceline)
        scale = float(_floats(t.get("scale", "1"), 1, "scale", source, t.sourceline,
                              MAX_SCALE, where)[0])
        jnames, loop = (t.get("joint") or "").split(), t.get("loop")
        if bool(jnames) == bool(loop):
            raise LoopDefinitionError(source, f"{where}: each term moves joint=\"...\" or "
                                      "loop=\"...\" side=\"a|b\" (one of them)", line=t.sourceline)
        if loop:
            side = t.get("side")
            if side not in ("a", "b"):
                raise LoopDefinitionError(source, f"{where}: side={side!r} is not a or b",
                                          line=t.sourceline)
            if comp == "offset":
                raise LoopDefinitionError(source, f"{where}: a loop frame has no offset; use "
                                          "tx..rz", line=t.sourceline)
            terms.append(Term(comp, scale, loop=loop, side=side, frame=frame))
        for j in jnames:
            if j not in joints:
                raise LoopDefinitionError(source, f"{where}: joint {j!r} is not a joint of the "
                                          f"robot", line=t.sourceline)
            if joints[j] in ("fixed", "floating", "planar"):
                raise LoopDefinitionError(source, f"{where}: joint {j!r} is {joints[j]}; terms "
                                          "move one-dof joints (a fixed joint's placement is "
                                          "that of the next one-dof joint)", line=t.sourceline)
            terms.append(Term(comp, scale, joint=j, frame=frame))
    kinds = {"length" if t.component[0] == "t" or (t.component == "offset"
                                                   and joints[t.joint] == "prismatic")
             else "angle" for t in terms}
    if len(kinds) != 1:
        raise LoopDefinitionError(source, f"{where}: its terms mix lengths and angles", line=line)
    unit = "m" if kinds == {"length"} else "rad"
    tol = None
    if el.get("tolerance") is not None:
        given = el.get("unit", unit)
        if given not in UNITS or UNITS[given][0] != unit:
            ok = [u for u, (si, _) in UNITS.items() if si == unit]
            raise LoopDefinitionError(source, f"{where}: unit {given!r} is not a unit of "
                                      f"{'length' if unit == 'm' else 'angle'} ({', '.join(ok)})",
                                      line=line)
        tol = float(_floats(el.get("tolerance"), 1, "tolerance", source, line,
                            element=where)[0]) * UNITS[given][1]
        if not tol > 0:
            raise LoopDefinitionError(source, f"{where}: tolerance must be positive", line=line)
        if tol > (MAX_LENGTH_M if unit == "m" else MAX_ANGLE_RAD):
            raise LoopDefinitionError(source, f"{where}: tolerance {el.get('tolerance')} "
                                      f"{given} is beyond {MAX_LENGTH_M:g} m / "
                                      f"{MAX_ANGLE_RAD:g} rad: not a manufacturing tolerance",
                                      line=line)
    return DeclaredParameter(name, unit, terms, tol, line)


def _workspace(el, source: str, links: set) -> Workspace:
    """``<kincal:workspace link shape="cylinder" axis radius length center max_angle
    angle_unit/>`` (lengths in m; max_angle in angle_unit, deg or rad, default deg)."""
    line = el.sourceline
    link = el.get("link")
    if link not in links:
        raise LoopDefinitionError(source, f"<kincal:workspace>: link {link!r} is not a link of "
                                  "the robot", line=line)
    if el.get("shape", "cylinder") != "cylinder":
        raise LoopDefinitionError(source, f"<kincal:workspace>: shape {el.get('shape')!r}: only "
                                  "cylinder is known", line=line)
    axis = el.get("axis", "z")
    if axis not in ("x", "y", "z"):
        raise LoopDefinitionError(source, f"<kincal:workspace>: axis {axis!r} is not x, y or z",
                                  line=line)
    unit = el.get("angle_unit", "deg")
    if unit not in ("deg", "rad"):
        raise LoopDefinitionError(source, f"<kincal:workspace>: angle_unit {unit!r} is not deg "
                                  "or rad", line=line)
    vals = {k: float(_floats(el.get(k), 1, k, source, line, MAX_LENGTH_M,
                             "<kincal:workspace>")[0]) for k in ("radius", "length")}
    angle = float(_floats(el.get("max_angle", "0"), 1, "max_angle", source, line,
                          MAX_ANGLE_RAD * (180 / np.pi if unit == "deg" else 1.0),
                          "<kincal:workspace>")[0])
    if not (vals["radius"] > 0 and vals["length"] > 0 and angle >= 0):
        raise LoopDefinitionError(source, "<kincal:workspace>: radius and length must be "
                                  "positive, max_angle not negative", line=line)
    center = tuple(_floats(el.get("center", "0 0 0"), 3, "center", source, line, MAX_LENGTH_M,
                           "<kincal:workspace>"))
    return Workspace(link, axis, center, vals["radius"], vals["length"],
                     angle * (np.pi / 180 if unit == "deg" else 1.0), line)


def _check_parameters(spec: LoopSpec, source: str, joints: dict) -> None:
    names, loops = set(), {lp.name for lp in spec.loops}
    for p in spec.parameters:
        if p.name in names:
            raise LoopDefinitionError(source, f"<kincal:parameter name={p.name!r}> declared twice",
                                      line=p.line)
        names.add(p.name)
        for t in p.terms:
            if t.loop is not None and t.loop not in loops:
                raise LoopDefinitionError(source, f"<kincal:parameter name={p.name!r}>: loop "
                                          f"{t.loop!r} is not a loop of the robot", line=p.line)
            if t.component == "offset" and t.joint not in spec.actuated:
                raise LoopDefinitionError(source, f"<kincal:parameter name={p.name!r}>: joint "
                                          f"{t.joint!r} is not actuated; only a reading has a "
                                          "zero offset", line=p.line)


YAML_TYPES = {"6d": "rigid", "3d": "point"}


def loops_from_yaml(path, links: set[str], joints: dict[str, str]) -> LoopSpec:
    """Loops of a Gepetto example-parallel-robots sidecar (``robot.yaml``).

    Keys: ``closed_loop`` (pairs of frame names: here, links), ``type`` ("6d" rigid,
    "3d" point), ``name_mot`` (actuated joints: exact names, or a substring every actuated
    joint contains, as in that project), ``joint_name`` / ``joint_type`` (joints the sidecar
    would turn into spherical or universal ones: not supported; describe them as revolute
    chains in the URDF instead).
    """
    from ..io.safe_yaml import YamlError, load_file

    src = str(path)
    try:  # our own loader: plain data only, never PyYAML's (xacro-extended) global one
        d = load_file(path)
        d = {} if d is None else d
    except (OSError, YamlError) as exc:
        raise LoopDefinitionError(src, f"cannot read the loop sidecar: {exc}") from None
    if not isinstance(d, dict):
        raise LoopDefinitionError(src, "expected a mapping with closed_loop, type, name_mot")
    # a key left empty (None) is an empty list; any other non-list (closed_loop: 0.0, a
    # string) is refused, not read as "no loops"
    lists: dict[str, list] = {}
    for key in ("closed_loop", "type", "name_mot"):
        val = [] if d.get(key) is None else d.get(key)
        if not isinstance(val, list):
            raise LoopDefinitionError(src, f"{key}: expected a list, got {type(val).__name__} "
                                      f"{val!r:.60}")
        lists[key] = val
    pairs, types, mots = lists["closed_loop"], lists["type"], lists["name_mot"]
    for key in ("joint_name", "joint_type"):
        if d.get(key) is not None and not isinstance(d.get(key), list):
            raise LoopDefinitionError(src, f"{key}: expected a list, got "
                                      f"{type(d.get(key)).__name__} {d.get(key)!r:.60}")
    for k, name in enumerate(mots):
        if not isinstance(name, str):
            raise LoopDefinitionError(src,
                                      f"name_mot[{k}]: expected a joint name, got {name!r:.60}")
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
    for k, (pair, t) in enumerate(zip(pairs, types, strict=True)):
        if not isinstance(t, str) or t not in YAML_TYPES:
            raise LoopDefinitionError(src, f"closed_loop {k}: type {t!r} is not one of 6d, 3d")
        if not isinstance(pair, (list, tuple)) or len(pair) != 2:
            raise LoopDefinitionError(src,
                                      f"closed_loop {k}: expected two frame names, got {pair!r}")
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
            spec.loops.append(LoopDef(name, kind, LoopFrame(None, cm.joint1_placement,
                                                            cm.joint1_id),
                                      LoopFrame(None, cm.joint2_placement, cm.joint2_id)))
    root = etree.parse(src).getroot()
    for act in root.iter():
        if isinstance(act.tag,
                      str) and act.getparent() is not None and act.getparent().tag == "actuator":
            j = act.get("joint")
            if j and j not in spec.actuated:
                if not model.existJointName(j):
                    raise LoopDefinitionError(src, f"<{act.tag} joint={j!r}>: no such joint",
                                              line=act.sourceline)
                spec.actuated.append(j)
    if spec.loops and not spec.actuated:
        raise LoopDefinitionError(src, "the MJCF has equality constraints but no <actuator> naming "
                                  "a joint: say which joints are driven", line=root.sourceline)
    return spec
