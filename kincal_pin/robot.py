"""Loading robots: URDF, xacro (without ROS), example-robot-data names, and robots/ entries.

``load_robot(source)`` returns a :class:`Robot`: the Pinocchio model (kinematics only), the
URDF text it came from (kept for a lossless corrected export) and notes about the load.
"""

from __future__ import annotations

import contextlib
import io
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin
from lxml import etree

from .errors import (
    KincalError,
    ModelError,
    RobotLoadError,
    UnknownFrame,
    UnknownJoint,
    UnknownRobot,
)
from .geometry import MAX_ANGLE_RAD, MAX_LENGTH_M, is_prismatic  # noqa: F401 (public here too)
from .io.paths import ResourceRoots
from .registry import REGISTRY, robot_path

if TYPE_CHECKING:
    from .kinematics.base import Kinematics
    from .loops.definition import LoopSpec

_XACRO_SUFFIXES = (".xacro", ".urdf.xacro")

#: links a description may have unless ``KINCAL_MAX_LINKS`` says otherwise (real robots, even
#: humanoids with hands, have a few hundred at most)
DEFAULT_MAX_LINKS = 1000
#: the most ``KINCAL_MAX_LINKS`` may allow. Measured with Pinocchio 4.1 (urdfdom), 8 MB stack:
#: a 3000-link chain loads in 0.44 s, 3750 in 0.73 s, 4000 segfaults (the parser recurses once
#: per level of the tree: the crash is the chain's depth, at about 2.1 kB of stack per level:
#: 4 MB crashes between 1800 and 2000, 16 MB between 7000 and 7800); a flat tree of 10^4
#: revolute joints loads in 3.9 s, 2x10^4 in 25.6 s (quadratic)
MAX_LINKS_CAP = 3000
#: movable degrees of freedom (Pinocchio's nv) a robot may have unless ``KINCAL_MAX_DOF`` says
#: otherwise, and the most it may allow. Pinocchio's work data (``createData``) hold nv^3
#: tensors (second-order derivatives): measured, one of them takes 10 MB at nv = 50, 70 MB at
#: 100, 0.5 GB at 200, 1.7 GB at 300; at 1000 a `simulate` filled 24 GB. Humanoids with hands
#: have 50-70.
DEFAULT_MAX_DOF = 100
MAX_DOF_CAP = 200
_DOF_WHY = ("Pinocchio's work data grow as the cube of that number (measured: 70 MB at 100, "
            "0.5 GB at 200, 1.7 GB at 300, over 24 GB at 1000)")
#: stack bytes allowed per level of the tree (measured 2.1-2.2 kB per level at the crash;
#: 3 kB leaves a third in reserve)
_STACK_PER_LEVEL = 3000
@dataclass
class Robot:
    """A loaded robot.

    Attributes:
        name: robot name (from the URDF ``<robot name>``).
        model: Pinocchio kinematic model built from the URDF.
        urdf_xml: the URDF text (xacro already expanded) the model was built from.
        source: where it came from (file path or registry / example-robot-data name).
        urdf_path: the URDF file on disk, if the source was a plain URDF file.
        notes: things the user should know about the load (e.g. missing meshes).
    """

    name: str
    model: pin.Model
    #: None for an MJCF model (no URDF export)
    urdf_xml: str | None
    source: str
    urdf_path: Path | None = None
    package_dirs: list[Path] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    #: the arguments of ``load_robot`` that rebuild this robot (saved in result files)
    load_args: dict = field(default_factory=dict)
    #: loop definitions (``kincal:`` elements of the description), empty for a tree
    loops: LoopSpec | None = None
    #: the folders the description may read from (meshes, includes): its own and the given ones
    resources: ResourceRoots = field(default_factory=ResourceRoots)
    #: every file the load read (description, xacro includes, loop sidecar): never an output
    input_files: list[Path] = field(default_factory=list)
    #: derived data that depends on this robot only (e.g. its inverse-kinematics link)
    cache: dict = field(default_factory=dict, repr=False, compare=False)

    #: the robot's kinematics (``kincal_pin.kinematics``): serial or closed-loop, built by
    #: the loader; everything else asks it instead of asking whether there are loops
    kinematics: Kinematics = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        from .kinematics import kinematics_of
        self.kinematics = kinematics_of(self)

    def reference_configuration(self) -> np.ndarray:
        """The nominal configuration: neutral, with a closed-loop robot's reference joint
        values (nominal assembly)."""
        return self.kinematics.reference_configuration()

    def description_sha256(self) -> str:
        """sha256 of the description's text (the URDF after xacro; an MJCF model: its name):
        what a result records, so that a result of another description is recognized."""
        import hashlib
        text = self.urdf_xml if self.urdf_xml is not None else f"mjcf:{self.name}"
        return hashlib.sha256(text.encode()).hexdigest()

    def closed_loop(self):
        """Loop-closure kinematics (``kincal_pin.loops.ClosedLoop``), closed at the reference
        (closed-loop robots)."""
        return self.kinematics.closed_loop()

    # ----------------------------------------------------------------- joints
    @property
    def joint_names(self) -> list[str]:
        """Names of the movable one-degree-of-freedom joints, in model order."""
        return [self.model.names[j] for j in range(1, self.model.njoints)
                if self.model.joints[j].nv == 1]

    @property
    def reading_names(self) -> list[str]:
        """The joints a data set of this robot reads: the actuated joints of a closed-loop
        robot (its passive joints follow from the loops), every movable joint otherwise."""
        return self.kinematics.reading_names

    def joint_id(self, name: str) -> int:
        if not self.model.existJointName(name) or name == "universe":
            raise UnknownJoint(name, self.joint_names)
        return self.model.getJointId(name)

    def check_chain(self, frame: str) -> None:
        """Refuse a marker link moved by a joint of several degrees of freedom (floating,
        planar): readings are one value per joint. A closed-loop robot's multi-dof joints
        are passive (a free platform located by its legs): loop closure sets them."""
        self.kinematics.check_chain(frame)

    def check_moved(self, markers) -> None:
        """Refuse markers none of which is moved by a joint (a marker on the root link): the
        data would say nothing about the joints. ``markers``: (index, link) pairs."""
        markers = list(markers)
        # (every problem asks: checked once per set of links)
        self.cached(("moved", tuple(f for _, f in markers)),
                    lambda: self._check_moved(markers))

    def _check_moved(self, markers: list) -> bool:
        moved = [any(self.model.joints[j].nv > 0 for j in self.chain_joints(f)) for _, f in markers]
        if markers and not any(moved):
            which = "; ".join(f"marker {k}'s link {f}" for k, f in markers)
            raise ModelError(f"{which} {'is' if len(markers) == 1 else 'are'} not moved by any "
                             "joint: nothing to calibrate; put the marker on a link the joints "
                             f"move (the robot's joints: {', '.join(self.joint_names)})")
        return True

    def cached(self, key, make):
        """``make()``'s value, made once per ``key`` for the robot's current model (a
        constant of it: frame ids, chains, joint axes), in ``Robot.cache``; made again when
        the model has been replaced. A ``make`` that raises caches nothing."""
        hit = self.cache.get(key)
        if hit is None or hit[0] is not self.model:
            hit = self.cache[key] = (self.model, make())
        return hit[1]

    def is_prismatic(self, joint_id: int) -> bool:
        """True for a translational one-dof joint (readings in m, not rad)."""
        return is_prismatic(self.model, joint_id)

    def frame_id(self, name: str) -> int:
        """Id of a Pinocchio frame (link, joint or fixed-joint frame) by name."""
        # (every problem asks for its markers')
        return self.cached(("frame_id", name), lambda: self._frame_id(name))

    def _frame_id(self, name: str) -> int:
        if not self.model.existFrame(name):
            raise UnknownFrame(name, [f.name for f in self.model.frames
                                      if f.type == pin.FrameType.BODY])
        # Prefer the BODY frame when a link and a joint share a name.
        for ftype in (pin.FrameType.BODY, pin.FrameType.OP_FRAME, pin.FrameType.FIXED_JOINT,
                      pin.FrameType.JOINT):
            if self.model.existFrame(name, ftype):
                return self.model.getFrameId(name, ftype)
        return self.model.getFrameId(name)

    def chain_joints(self, frame: str) -> list[int]:
        """Movable joint ids from the root to the joint carrying ``frame``."""
        j = self.model.frames[self.frame_id(frame)].parentJoint
        out = []
        while j > 0:
            out.append(j)
            j = self.model.parents[j]
        return out[::-1]

    def configuration(self, angles: np.ndarray) -> np.ndarray:
        """Pinocchio configuration from joint readings [rad or m], one per ``joint_names``.

        Handles continuous joints (nq = 2) through ``pin.integrate`` from the neutral pose.
        """
        v = np.asarray(angles, dtype=float)
        if self.model.nq == self.model.nv:
            return v.copy()
        return pin.integrate(self.model, pin.neutral(self.model), v)

    def joint_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper limits per ``joint_names`` [rad or m]; ±π where unbounded."""
        lo, hi = [], []
        for j in range(1, self.model.njoints):
            jm = self.model.joints[j]
            if jm.nv != 1:
                continue
            if jm.nq == 1:
                a = self.model.lowerPositionLimit[jm.idx_q]
                b = self.model.upperPositionLimit[jm.idx_q]
            else:
                a, b = -np.pi, np.pi
            if not np.isfinite(a) or not np.isfinite(b) or b - a > 1e6:
                a, b = -np.pi, np.pi
            lo.append(a)
            hi.append(b)
        return np.array(lo), np.array(hi)

    def beyond_limits(self, names, values) -> list[str]:
        """``name = value beyond [lower, upper]`` for each joint value outside its URDF limits
        (joints without finite limits, continuous ones, are never beyond)."""
        out = []
        for name, v in zip(names, values, strict=False):
            jm = self.model.joints[self.joint_id(name)]
            if jm.nq != 1:
                continue
            a, b = self.model.lowerPositionLimit[jm.idx_q], self.model.upperPositionLimit[jm.idx_q]
            if np.isfinite(a) and np.isfinite(b) and b - a <= 1e6 and not a - 1e-9 <= v <= b + 1e-9:
                unit = "m" if self.is_prismatic(self.joint_id(name)) else "rad"
                out.append(f"{name} = {v:g} beyond its limits [{a:g}, {b:g}] {unit}")
        return out

    def __repr__(self) -> str:
        return (f"Robot({self.name!r}, joints={self.joint_names}, source={self.source!r}, "
                f"notes={len(self.notes)})")


# --------------------------------------------------------------------------- xacro
def _process_xacro(path: Path, roots: ResourceRoots, args: dict) -> tuple[str, list[Path]]:
    """Expand a xacro file without executing code from it (``kincal_pin.io.xacro_safe``).

    Returns the URDF text and the files xacro read (the description's inputs)."""
    import xacro

    from .io.xacro_safe import safe_xacro

    def find(pkg: str) -> str:
        found = roots.find_package(pkg)
        if found is None:
            raise RobotLoadError(path, f"$(find {pkg}): no folder named {pkg!r} among "
                                 f"{roots.describe()}; pass its parent with --package-dir")
        return str(found)

    mappings = {k: str(v) for k, v in args.items()}
    err = io.StringIO()
    try:
        with safe_xacro(roots, find) as read, contextlib.redirect_stderr(err):
            doc = xacro.process_file(str(path), mappings=mappings)
    except RobotLoadError:
        raise
    except Exception as exc:  # xacro raises its own types, and xml.dom errors
        inner = getattr(exc, "exc", None)
        if isinstance(inner, RobotLoadError):  # ours, wrapped by xacro
            raise inner from None
        detail = _shorten(str(exc) or type(exc).__name__)  # xacro quotes whole expressions
        where = _shorten(err.getvalue().strip().replace("\n", "; "))
        raise RobotLoadError(path, f"xacro failed: {detail}" + (f" ({where})" if where else ""),
                             line=getattr(exc, "lineno", None)) from exc
    unused = sorted(set(mappings) - _declared_xacro_args(path, read))
    if unused:
        raise RobotLoadError(path, f"xacro argument(s) {', '.join(unused)} not declared by the "
                             "description (<xacro:arg name=...>); check the spelling")
    return doc.toprettyxml(indent="  "), [path.resolve()] + [Path(f).resolve() for f in read]


def _shorten(text: str, n: int = 400) -> str:
    text = " ".join(text.split())
    return text if len(text) <= n else text[: n - 3] + "..."


def _declared_xacro_args(path: Path, included) -> set[str]:
    """Names of the ``<xacro:arg>`` of a description and its includes."""
    names: set[str] = set()
    for f in [path, *included]:
        try:
            root = etree.parse(str(f)).getroot()
        except (etree.XMLSyntaxError, OSError):
            continue
        for e in root.iter("{http://www.ros.org/wiki/xacro}arg", "{http://ros.org/wiki/xacro}arg"):
            if e.get("name"):
                names.add(e.get("name"))
    return names


# --------------------------------------------------------------------------- URDF checks
def _env_limit(var: str, default: int, cap: int, why: str) -> int:
    raw = os.environ.get(var)
    if raw is None or not raw.strip():
        return default
    try:
        n = int(raw)
    except ValueError:
        n = 0
    if not 1 <= n <= cap:
        raise KincalError(f"{var}={raw!r}: expected a whole number from 1 to {cap} ({why})")
    return n


def max_links() -> int:
    """The link limit: ``KINCAL_MAX_LINKS`` if set (1 to ``MAX_LINKS_CAP``), else
    ``DEFAULT_MAX_LINKS``."""
    return _env_limit("KINCAL_MAX_LINKS", DEFAULT_MAX_LINKS, MAX_LINKS_CAP,
                      "Pinocchio's URDF parser crashes on chains of about 4000 links and slows "
                      "quadratically with the count")


def max_dof() -> int:
    """The limit on movable degrees of freedom: ``KINCAL_MAX_DOF`` if set (1 to
    ``MAX_DOF_CAP``), else ``DEFAULT_MAX_DOF``."""
    return _env_limit("KINCAL_MAX_DOF", DEFAULT_MAX_DOF, MAX_DOF_CAP, _DOF_WHY)


def _check_dof(source: str, model: pin.Model) -> None:
    """Refuse a model whose Pinocchio work data would not fit (checked before any
    ``createData``)."""
    limit = max_dof()
    if model.nv > limit:
        lift = (f"to load it deliberately set KINCAL_MAX_DOF={model.nv} (at most {MAX_DOF_CAP})"
                if model.nv <= MAX_DOF_CAP else f"KINCAL_MAX_DOF lifts the limit to "
                f"{MAX_DOF_CAP} at most")
        raise RobotLoadError(source, f"{model.nv} movable degrees of freedom, more than the limit "
                             f"of {limit}: {_DOF_WHY}; {lift}")


def _max_depth() -> int:
    """The deepest chain Pinocchio's recursive parser is given, for this process's stack."""
    try:
        import resource
        soft = resource.getrlimit(resource.RLIMIT_STACK)[0]
        unlimited = soft == resource.RLIM_INFINITY or soft < 0
    except (ImportError, ValueError, OSError):  # no POSIX limits (Windows: 1 MB main stack)
        soft, unlimited = 1 << 20, False
    if unlimited:
        return MAX_LINKS_CAP
    return max(1, min(MAX_LINKS_CAP, soft // _STACK_PER_LEVEL))


def _check_size(source: str, what: str, n: int, line=None) -> None:
    """Refuse a description of more than ``max_links()`` links (or MJCF bodies) before
    Pinocchio parses it."""
    limit = max_links()
    if n > limit:
        lift = (f"to load it deliberately set KINCAL_MAX_LINKS={n} (at most {MAX_LINKS_CAP})"
                if n <= MAX_LINKS_CAP else
                f"KINCAL_MAX_LINKS lifts the limit to {MAX_LINKS_CAP} at most: split or reduce "
                "the description")
        raise RobotLoadError(source, f"{n} {what}, more than the limit of {limit}: refused before "
                             "Pinocchio parses it (its parser crashes on chains of about 4000 "
                             f"links and slows quadratically with the count); {lift}", line=line)


def _check_depth(source: str, parent_of: dict[str, tuple[str, ...]], line=None) -> None:
    """Refuse a chain deeper than the stack allows Pinocchio's recursive parser to walk."""
    limit = _max_depth()
    depth: dict[str, int] = {}
    for start in parent_of:
        path: list[str] = []
        link = start
        while link in parent_of and link not in depth and len(path) <= len(parent_of):
            path.append(link)
            link = parent_of[link][0]
        base = depth.get(link, 0)
        for k, lk in enumerate(reversed(path)):
            depth[lk] = base + k + 1
    deepest = max(depth, key=depth.__getitem__, default=None)
    if deepest is not None and depth[deepest] > limit:
        raise RobotLoadError(source, f"a chain {depth[deepest]} joints deep (to link "
                             f"{deepest!r}), deeper than {limit}: Pinocchio's URDF parser "
                             "recurses once per level and would crash with this process's stack "
                             "(ulimit -s; measured: 4000 levels crash with 8 MB)", line=line)


def _check_numbers(source: str, name: str, attr: str, nums, bound: float, unit: str, line) -> None:
    if not np.all(np.isfinite(nums)) or np.max(np.abs(nums)) > bound:
        raise RobotLoadError(source, f"joint {name!r}: <origin {attr}="
                             f"{' '.join(f'{x:g}' for x in nums)!r}> is not finite or beyond "
                             f"{bound:g} {unit}: not a robot's geometry", line=line)


def _parse_urdf(text: str, source: str) -> etree._Element:
    try:
        root = etree.fromstring(text.encode() if isinstance(text, str) else text)
    except etree.XMLSyntaxError as exc:
        line = exc.lineno if exc.lineno else None
        raise RobotLoadError(source, f"malformed XML: {exc.msg}", line=line) from exc
    if root.tag != "robot":
        raise RobotLoadError(source, f"root element is <{root.tag}>, expected <robot>",
                             line=root.sourceline)
    link_elements = root.findall("link")
    if not link_elements:
        raise RobotLoadError(source, "no <link> element", line=root.sourceline)
    _check_size(source, "links", len(link_elements), line=root.sourceline)
    _check_size(source, "joints", len(root.findall("joint")), line=root.sourceline)
    links = {e.get("name") for e in link_elements}
    seen_joints: dict[str, int] = {}
    #: child link -> (joint, its line, parent link)
    parent_of: dict[str, tuple[str, int, str]] = {}
    for j in root.findall("joint"):
        name = j.get("name")
        if not name:
            raise RobotLoadError(source, "<joint> without a name", line=j.sourceline)
        jtype = j.get("type")
        if jtype not in {"revolute", "continuous", "prismatic", "fixed", "floating", "planar"}:
            raise RobotLoadError(source, f"joint {name!r} has unknown type {jtype!r}",
                                 line=j.sourceline)
        for tag in ("parent", "child"):
            e = j.find(tag)
            if e is None or e.get("link") not in links:
                link = None if e is None else e.get("link")
                raise RobotLoadError(
                    source, f"joint {name!r}: <{tag}> link {link!r} is not a <link> of the robot",
                    line=(e if e is not None else j).sourceline)
        if name in seen_joints:
            raise RobotLoadError(source, f"joint {name!r} defined twice (first at line "
                                 f"{seen_joints[name]})", line=j.sourceline)
        seen_joints[name] = j.sourceline
        child = j.find("child").get("link")
        if child in parent_of:
            other, line, _ = parent_of[child]
            raise RobotLoadError(source, f"link {child!r} is the child of two joints, {other!r} "
                                 f"(line {line}) and {name!r}: a URDF is a tree; declare the "
                                 "second one as a kincal:loop", line=j.sourceline)
        parent_of[child] = (name, j.sourceline, j.find("parent").get("link"))
        if jtype in ("revolute", "prismatic"):
            lim = j.find("limit")
            if lim is None or lim.get("lower") is None or lim.get("upper") is None:
                raise RobotLoadError(source, f"{jtype} joint {name!r} needs <limit lower upper>",
                                     line=j.sourceline)
            try:
                lo, hi = float(lim.get("lower")), float(lim.get("upper"))
            except ValueError:
                raise RobotLoadError(source, f"joint {name!r}: <limit lower={lim.get('lower')!r} "
                                     f"upper={lim.get('upper')!r}> are not numbers",
                                     line=lim.sourceline) from None
            if not (np.isfinite(lo) and np.isfinite(hi)) or lo > hi:
                raise RobotLoadError(source, f"joint {name!r}: <limit lower={lo:g} upper={hi:g}> "
                                     "is reversed or not finite (lower <= upper)",
                                     line=lim.sourceline)
        if jtype in ("revolute", "continuous", "prismatic", "planar"):
            ax = j.find("axis")
            if ax is not None:
                try:
                    v = [float(x) for x in ax.get("xyz", "1 0 0").split()]
                except ValueError:
                    v = []
                if len(v) != 3 or not np.all(np.isfinite(v)):
                    raise RobotLoadError(source, f"joint {name!r}: <axis xyz={ax.get('xyz')!r}> "
                                         "needs three numbers", line=ax.sourceline)
                if max(abs(x) for x in v) > MAX_LENGTH_M:
                    raise RobotLoadError(source, f"joint {name!r}: <axis xyz={ax.get('xyz')!r}> "
                                         f"has a component beyond {MAX_LENGTH_M:g}: write a "
                                         "direction (it is normalised)", line=ax.sourceline)
                if np.linalg.norm(v) < 1e-9:
                    raise RobotLoadError(source, f"joint {name!r}: <axis xyz={ax.get('xyz')!r}> "
                                         "is zero; a joint needs a direction", line=ax.sourceline)
        origin = j.find("origin")
        if origin is not None:
            for attr in ("xyz", "rpy"):
                val = origin.get(attr)
                if val is None:
                    continue
                try:
                    nums = [float(x) for x in val.split()]
                except ValueError:
                    nums = []
                if len(nums) != 3:
                    raise RobotLoadError(
                        source, f"joint {name!r}: <origin {attr}={val!r}> needs three numbers",
                        line=origin.sourceline)
                _check_numbers(source, name, attr, nums,
                               MAX_LENGTH_M if attr == "xyz" else MAX_ANGLE_RAD,
                               "m" if attr == "xyz" else "rad", origin.sourceline)
    _check_depth(source, {c: (p[2],) for c, p in parent_of.items()}, line=root.sourceline)
    return root


def _mesh_notes(root: etree._Element, roots: ResourceRoots) -> list[str]:
    """Notes on meshes that cannot be found or that lie outside the robot's folders."""
    missing, refused = [], []
    for mesh in root.iter("mesh"):
        fn = mesh.get("filename", "")
        path, why = roots.resolve(fn)
        if path is None and ("outside" in why or "leaves" in why):
            refused.append(why)
        elif path is None or not path.is_file():
            missing.append(fn)
    notes = []
    if missing:
        notes.append(f"{len(missing)} mesh file(s) not found (kinematics unaffected), e.g. "
                     f"{missing[0]}")
    if refused:
        notes.append(f"{len(refused)} mesh file(s) refused (not read, not drawn): {refused[0]}")
    return notes


@contextlib.contextmanager
def _c_stderr():
    """Capture what C++ code (urdfdom) writes on file descriptor 2 while the block runs.

    Yields a function that returns the text, one line, shortened (``at line N in
    /project/...cpp`` locations dropped). Without a usable fd 2, nothing is captured."""
    import re
    import sys
    import tempfile

    text = [""]

    def said() -> str:
        return text[0]

    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError, AttributeError):
        yield said
        return
    with tempfile.TemporaryFile() as tmp:
        try:
            os.dup2(tmp.fileno(), 2)
            yield said
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            raw = tmp.read(20000).decode("utf-8", "replace")
            lines = [ln.strip() for ln in raw.splitlines()
                     if ln.strip() and not re.match(r"\s*at line \d+ in ", ln)]
            msg = "; ".join(re.sub(r"^Error:\s*", "", ln) for ln in lines)
            text[0] = msg if len(msg) <= 500 else msg[:497] + "..."


def _check_movable(source: str, model: pin.Model, n_joints: int | None = None) -> None:
    """Refuse a robot without a movable joint: there is nothing to calibrate.
    ``n_joints``: the joints the description declares (fixed ones included), if known."""
    if not any(model.joints[j].nv > 0 for j in range(1, model.njoints)):
        what = ("" if n_joints is None else " (it declares no joint)" if n_joints == 0
                else f" (its {n_joints} joint(s) are fixed)")
        raise RobotLoadError(source, f"the robot has no movable joint{what}: nothing to "
                             "calibrate")


def _pinocchio(source, what: str, label: str, build):
    """``build()``'s result and what the C++ side wrote on stderr meanwhile ("" if nothing);
    a failure is one RobotLoadError naming ``source``, with that text (after ``label``)."""
    with _c_stderr() as said:
        try:
            out = build()
        except Exception as exc:
            failed: Exception | None = exc
        else:
            failed = None
    if failed is not None:
        raise RobotLoadError(source, f"Pinocchio could not {what}: {failed}"
                             + (f" ({label}{said()})" if said() else "")) from failed
    return out, said()


def _build(text: str, source: str, roots: ResourceRoots, package_dirs: Sequence[Path],
           notes: list[str]) -> Robot:
    root = _parse_urdf(text, source)
    notes.extend(_mesh_notes(root, roots))
    model, said = _pinocchio(source, "build the model", "urdfdom: ",
                             lambda: pin.buildModelFromXML(text))
    if said:  # urdfdom complained about a part it skipped (an <inertial>, a <visual>)
        notes.append(f"urdfdom: {said}")
    _check_movable(source, model, len(root.findall("joint")))
    _check_dof(source, model)
    from .loops.definition import parse_loops
    loops = parse_loops(root, source, {e.get("name") for e in root.findall("link")},
                        {e.get("name"): e.get("type") for e in root.findall("joint")})
    return Robot(name=root.get("name", "robot"), model=model, urdf_xml=text, source=source,
                 urdf_path=None, package_dirs=list(package_dirs), notes=notes, loops=loops,
                 resources=roots)


def _erd_names() -> list[str]:
    from example_robot_data.robots_loader import ROBOTS
    return sorted(ROBOTS)


def load_robot(source: str | os.PathLike, package_dirs: Sequence[str | os.PathLike] = (),
               loops: str | os.PathLike | None = None, **xacro_args) -> Robot:
    """Load a robot for calibration.

    Args:
        source: a path to ``.urdf``, ``.xacro`` or ``.urdf.xacro``; the name of a robot in
            ``robots/`` (see ``kincal_pin.registry``); or an example-robot-data name
            such as ``"ur10"`` or ``"panda"``.
        package_dirs: folders against which ``$(find pkg)`` and ``package://pkg`` resolve,
            besides the file's own folder and its parents.
        loops: a loop sidecar (Gepetto example-parallel-robots ``robot.yaml``) for a URDF
            without ``kincal:`` loop elements; by default a ``robot.yaml`` beside the file is
            read when present. An MJCF file (``.xml`` with ``<mujoco>``) brings its own loops
            (``<equality>`` connect / weld).
        **xacro_args: xacro arguments (``<xacro:arg>``), passed as strings.

    Raises:
        RobotLoadError: naming the file (and line where known) on any failure;
            UnknownRobot (a subclass) for a name that is neither a file nor a robot.
    """
    robot = _load_robot(source, package_dirs, xacro_args)
    src = Path(str(source))
    sidecar = Path(loops) if loops is not None else \
        (src.parent / "robot.yaml" if src.is_file() else None)
    if robot.urdf_xml is not None and not robot.loops and sidecar is not None and sidecar.is_file():
        from .loops.definition import loops_from_yaml
        root = etree.fromstring(robot.urdf_xml.encode())
        robot.loops = loops_from_yaml(sidecar, {e.get("name") for e in root.findall("link")},
                                      {e.get("name"): e.get("type") for e in root.findall("joint")})
        robot.__post_init__()  # its kinematics, closed-loop now (and its loop frames)
        robot.notes.append(f"loops read from {sidecar}")
        robot.input_files.append(sidecar.resolve())
    elif loops is not None and not Path(loops).is_file():
        raise RobotLoadError(loops, "loop sidecar not found")
    robot.load_args = {"source": str(src.resolve()) if src.is_file() else str(source),
                       "package_dirs": [str(Path(d).resolve()) for d in package_dirs],
                       "xacro_args": {k: str(v) for k, v in xacro_args.items()}}
    return robot


def _load_robot(source, package_dirs, xacro_args) -> Robot:
    dirs = [Path(d) for d in package_dirs]
    src = str(source)
    path = Path(src)
    looks_like_file = path.suffix in (".urdf", ".xacro", ".xml") or os.sep in src
    if path.exists() and path.is_file():
        return _load_file(path, dirs, xacro_args)
    if looks_like_file and path.exists():  # a pipe, a device or a folder: never opened
        from .io.files import InputFileError, require_regular_file
        try:
            require_regular_file(path, "robot file")
        except InputFileError as exc:
            raise RobotLoadError(src, exc.reason) from None
    if looks_like_file:
        raise RobotLoadError(src, "file not found")
    if src in REGISTRY:
        entry = REGISTRY[src]
        args = {**entry.xacro_args, **xacro_args}
        robot = _load_file(robot_path(src), dirs, args)
        robot.source = src
        return robot
    if src in _erd_names():
        return _load_erd(src, dirs)
    raise UnknownRobot(src, list(REGISTRY) + _erd_names())


def _load_mjcf(path: Path) -> Robot:
    from .loops.definition import loops_from_mjcf

    try:
        root = etree.parse(str(path)).getroot()
    except etree.XMLSyntaxError as exc:
        raise RobotLoadError(path, f"malformed XML: {exc.msg}", line=exc.lineno) from exc
    world = root.find("worldbody")
    bodies = [] if world is None else world.findall("body")
    if len(bodies) != 1:
        raise RobotLoadError(path,
                             f"Pinocchio parses only the first <body> under <worldbody>; this "
                             f"file has {len(bodies)} "
                             f"({', '.join(b.get('name', '?') for b in bodies)}): "
                             "wrap the mechanism in one root body",
                             line=None if world is None else world.sourceline)
    _check_size(str(path), "bodies", sum(1 for _ in root.iter("body")))
    (model, points, frames), _ = _pinocchio(
        path, "read the MJCF", "", lambda: pin.buildModelAndConstraintsFromMJCF(str(path)))
    _check_movable(str(path), model)
    _check_dof(str(path), model)
    spec = loops_from_mjcf(path, model, points, frames)
    return Robot(name=root.get("model", path.stem), model=model, urdf_xml=None, source=str(path),
                 urdf_path=None, notes=["MJCF model: kinematics and loops only (no URDF export)"],
                 loops=spec)


def _load_file(path: Path, dirs: list[Path], xacro_args: dict) -> Robot:
    roots = ResourceRoots.for_file(path, dirs)
    notes: list[str] = []
    inputs = [path.resolve()]
    if path.suffix == ".xml":
        head = path.read_text(errors="replace")[:2000]
        if "<mujoco" in head:
            robot = _load_mjcf(path)
            robot.input_files = inputs
            return robot
    if path.name.endswith(_XACRO_SUFFIXES):
        text, inputs = _process_xacro(path, roots, xacro_args)
        urdf_path = None
    else:
        if xacro_args:
            notes.append(f"xacro arguments {sorted(xacro_args)} ignored for a plain URDF")
        try:
            text = path.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise RobotLoadError(path, f"cannot read: {exc}") from exc
        urdf_path = path
    robot = _build(text, str(path), roots, dirs, notes)
    robot.urdf_path = urdf_path
    robot.input_files = inputs
    return robot


def _load_erd(name: str, dirs: list[Path]) -> Robot:
    import example_robot_data
    from example_robot_data.robots_loader import ROBOTS

    loader = ROBOTS[name]
    sub = os.path.join(loader.path, loader.urdf_subpath, loader.urdf_filename)
    model_dir = Path(example_robot_data.getModelPath(sub))  # .../share/example-robot-data/robots
    robot = _load_file(model_dir / sub, dirs + [model_dir], {})
    robot.source = name
    if _other_model(name, Path(loader.urdf_filename).stem, robot.name):
        import warnings

        msg = (f"example-robot-data maps {name!r} to {loader.urdf_filename} (robot "
               f"{robot.name!r}): that is the model loaded, check that it is your robot")
        robot.notes.append(msg)
        warnings.warn(msg, RobotWarning, stacklevel=3)
    return robot


def _other_model(name: str, *loaded: str) -> bool:
    """True when ``name`` reads as one model (``ur3``) and what was loaded as another of the
    same family (``ur5_robot.urdf``): same letters, other number."""
    import re

    m = re.match(r"([a-z]+)(\d+)", name.lower())
    if not m:
        return False
    tokens = {t for s in loaded for t in re.findall(r"[a-z]+\d+", s.lower())}
    return m.group(0) not in tokens and any(t.rstrip("0123456789") == m.group(1) for t in tokens)


class RobotWarning(UserWarning):
    """A load that worked but may not be what was asked (an alias of another model)."""
