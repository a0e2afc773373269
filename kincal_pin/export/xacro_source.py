"""The corrected xacro: the description's own file with each corrected joint origin written
back where it came from, and a note of every joint where that cannot be done.

A joint's ``<origin xyz rpy>`` components are written back one by one, and only those the
calibration changed (by more than ``CHANGED`` [m, rad]):

- a literal number in a ``<joint>`` of the file itself (outside any macro) is replaced;
- ``${name}`` of a ``<xacro:property name value="number">`` of the file (outside any macro),
  used nowhere else in the description, gets the corrected value;
- anything else cannot be written back unambiguously: a property used several times (by
  several joints, or in other expressions), an expression, an xacro argument, a joint made
  by a macro or defined in an included file. Such a joint is left as it was, whole (never
  half corrected), and named in the notes with the reason; the corrected URDF and the
  origins YAML have it.

A joint with no ``<origin>`` gets one. The markers and the sensor frame are appended as fixed
links, as in the corrected URDF. The input is never modified: a new file is written through
``kincal_pin.io.files``. Loop frames (``<kincal:frame>``) are not written back; a note says
how many the calibration changed.
"""

from __future__ import annotations

import os
import re
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from lxml import etree

from ..errors import ExportError
from ..io.files import atomic_write_text
from .corrections import WrittenFile, add_fixed, corrections, fmt

#: a component that moved by less than this [m, rad] is unchanged (round-off of the model
#: rebuilt from the calibrated parameters is ~1e-15)
CHANGED = 1e-12

_SUFFIXES = (".xacro", ".urdf")
_COMPONENTS = {"xyz": ("x", "y", "z"), "rpy": ("roll", "pitch", "yaw")}
_PROPERTY_REF = re.compile(r"\$\{\s*([A-Za-z_]\w*)\s*\}")
_ARG_REF = re.compile(r"\$\(\s*arg\s+([A-Za-z_]\w*)\s*\)")
_EXPRESSION = re.compile(r"\$\{(.*?)\}", re.S)
_NAME = re.compile(r"[A-Za-z_]\w*")


@dataclass(frozen=True)
class ExportedXacro(WrittenFile):
    """What ``export_xacro`` wrote: the file, the joints written back, those that could not
    be (name -> reason), and the export's notes. Usable as the path."""
    path: Path
    written: tuple[str, ...]
    not_written: dict
    notes: tuple[str, ...] = ()


def _is_xacro(el, local: str) -> bool:
    return (isinstance(el.tag, str) and el.tag.startswith("{")
            and "xacro" in el.tag[1:el.tag.index("}")] and el.tag.endswith("}" + local))


def _in_macro(el) -> bool:
    return any(_is_xacro(a, "macro") for a in el.iterancestors())


def tokens(text: str) -> list[str]:
    """The whitespace-separated parts of an attribute, ``${...}`` and ``$(...)`` kept whole."""
    out, cur, depth, prev = [], "", 0, ""
    for c in text:
        if depth == 0 and c.isspace():
            if cur:
                out.append(cur)
            cur, prev = "", c
            continue
        cur += c
        if c in "{(" and (depth or prev == "$"):
            depth += 1
        elif c in "})" and depth:
            depth -= 1
        elif c == "[" and depth:
            depth += 1
        elif c == "]" and depth:
            depth -= 1
        prev = c
    if cur:
        out.append(cur)
    return out


def _number(token: str) -> float | None:
    try:
        return None if "$" in token else float(token)
    except ValueError:
        return None


def source_xacro(robot) -> Path:
    """The xacro file ``robot`` was loaded from; ExportError if it was not loaded from one."""
    files = [Path(f) for f in robot.input_files if str(f).endswith(_SUFFIXES)]
    if not files or not files[0].name.endswith(".xacro"):
        raise ExportError(f"{robot.source}: not loaded from a xacro file, so there is no xacro "
                          "to correct (export the URDF or the origins YAML instead)")
    return files[0]


class _Source:
    """The description's files, read as XML (never evaluated): the joints and properties of
    the main file outside macros, and how often each name is used in any expression."""

    def __init__(self, robot) -> None:
        self.path = source_xacro(robot)
        files = [self.path] + [Path(f) for f in robot.input_files[1:]
                               if str(f).endswith(_SUFFIXES)]
        try:  # (read again: it may have changed since it was loaded)
            self.tree = etree.parse(str(self.path), _parser())
        except (etree.XMLSyntaxError, OSError) as exc:
            raise ExportError(f"{self.path}: cannot read it again to correct it: {exc}") from None
        self.joints: dict[str, list] = {}
        self.properties: dict[str, list] = {}
        self.elsewhere: set[str] = set()  # joints named literally in an included file
        self.uses: Counter = Counter()
        self.definitions: Counter = Counter()
        self.relative_files: list[str] = []
        for k, f in enumerate(files):
            root = self.tree.getroot() if k == 0 else _parse(f)
            if root is None:
                continue
            for el in root.iter():
                if not isinstance(el.tag, str):
                    continue
                for value in [*el.attrib.values(), el.text or ""]:
                    for expr in _EXPRESSION.findall(value):
                        self.uses.update(_NAME.findall(expr))
                if _is_xacro(el, "property") and el.get("name"):
                    self.definitions[el.get("name")] += 1
                    if k == 0 and not _in_macro(el):
                        self.properties.setdefault(el.get("name"), []).append(el)
                if k == 0 and _is_xacro(el, "include") and not os.path.isabs(el.get("filename",
                                                                                    "/")) \
                        and "$(find" not in el.get("filename", ""):
                    self.relative_files.append(el.get("filename"))
                if el.tag == "joint" and el.get("name") and "$" not in el.get("name") \
                        and not _in_macro(el):
                    if k == 0:
                        self.joints.setdefault(el.get("name"), []).append(el)
                    else:
                        self.elsewhere.add(el.get("name"))
        text = self.path.read_text(errors="replace")
        if re.search(r"load_yaml\(\s*['\"](?!/)", text):
            self.relative_files.append("a load_yaml file")

    def writable_property(self, name: str) -> tuple[etree._Element | None, str]:
        """The property element ``name`` if its value may be replaced, else the reason."""
        els = self.properties.get(name, [])
        if self.definitions[name] != 1 or len(els) != 1:
            return None, (f"property {name!r} is defined {self.definitions[name]} times"
                          if self.definitions[name] > 1 else
                          f"{name!r} is no property of the file outside a macro")
        if _number(els[0].get("value", "")) is None:
            return None, f"property {name!r} is the expression {els[0].get('value')!r}"
        if self.uses[name] != 1:
            return None, f"property {name!r} is used {self.uses[name]} times"
        return els[0], ""


def _parser() -> etree.XMLParser:
    """The description is untrusted: no entity expanded, no DTD or network read (the file's
    own text only, as the loader's xacro reads it)."""
    return etree.XMLParser(remove_blank_text=False, remove_comments=False,
                           resolve_entities=False, load_dtd=False, no_network=True)


def _parse(path: Path):
    try:
        return etree.parse(str(path), _parser()).getroot()
    except (etree.XMLSyntaxError, OSError):
        return None


def _plan(src: _Source, jo) -> tuple[list, str]:
    """The (element, attribute, token index or None, value) writes that correct ``jo`` in
    the source, or [] and the reason it cannot be written back."""
    els = src.joints.get(jo.name, [])
    if len(els) != 1:
        if els:
            return [], f"defined {len(els)} times in {src.path.name} (under conditions)"
        if jo.name in src.elsewhere:
            return [], "defined in an included file"
        return [], "made by a macro: its origin comes from the macro's parameters"
    origin = els[0].find("origin")
    new = {"xyz": jo.corrected.translation, "rpy": jo.corrected_rpy()}
    old = {"xyz": jo.nominal.translation, "rpy": jo.nominal_rpy}
    #: (element or "origin", attribute, component or None, value)
    writes: list[tuple[object, str, int | None, float]] = []
    why: list[str] = []
    for attr in ("xyz", "rpy"):
        changed = [i for i in range(3) if abs(new[attr][i] - old[attr][i]) > CHANGED]
        if not changed:
            continue
        text = "0 0 0" if origin is None else origin.get(attr, "0 0 0")
        parts = tokens(text)
        if len(parts) != 3:
            why.append(f"{attr} is written as {text!r}")
            continue
        for i in changed:
            t, v = parts[i], float(new[attr][i])
            where = f"{attr} {_COMPONENTS[attr][i]} is {t!r}"
            if _number(t) is not None:
                writes.append(("origin", attr, i, v))
            elif m := _PROPERTY_REF.fullmatch(t):
                el, reason = src.writable_property(m.group(1))
                if el is None:
                    why.append(f"{where}: {reason}")
                else:
                    writes.append((el, "value", None, v))
            elif m := _ARG_REF.fullmatch(t):
                why.append(f"{where}: the xacro argument {m.group(1)!r} (corrected: "
                           f"--xacro-arg {m.group(1)}={v!r})")
            else:
                why.append(f"{where}: an expression")
    if why:
        return [], "; ".join(why)
    return [(els[0], *w) for w in writes], ""


def _apply(joint, target, attr: str, index, value: float) -> None:
    if target == "origin":
        origin = joint.find("origin")
        if origin is None:  # a new <origin>, after <child> (where URDF files put it)
            origin = etree.Element("origin")
            child = joint.find("child")
            at = list(joint).index(child) + 1 if child is not None else 0
            joint.insert(at, origin)
            origin.tail = child.tail if child is not None else joint.text
        parts = tokens(origin.get(attr, "0 0 0"))
        parts[index] = fmt([value])
        origin.set(attr, " ".join(parts))
    else:
        target.set(attr, fmt([value]))


def _loop_frames_changed(result) -> int:
    model, _ = result.calibrated_model()
    nominal = result.robot.model
    n = 0
    for f in model.frames:
        if f.name.startswith("kincal_loop_") and nominal.existFrame(f.name):
            g = nominal.frames[nominal.getFrameId(f.name)]
            if np.abs(f.placement.homogeneous - g.placement.homogeneous).max() > CHANGED:
                n += 1
    return n


def export_xacro(result, path: str | os.PathLike, overwrite: bool = False,
                 add_frames: bool = True) -> ExportedXacro:
    """Write the description's xacro with the corrections of ``result`` written back where
    they came from (see the module docstring) to ``path``; returns the path, the joints
    written back, those that could not be (with the reason) and the notes."""
    robot = result.robot
    src = _Source(robot)
    cor = corrections(result, add_frames)
    notes = list(cor.notes)
    written, not_written = [], {}
    for jo in cor.joints:
        plan, reason = _plan(src, jo)
        if reason:
            not_written[jo.name] = reason
            continue
        for joint, target, attr, index, value in plan:
            _apply(joint, target, attr, index, value)
        if plan:
            written.append(jo.name)
    root = src.tree.getroot()
    if cor.frames:
        n = len(root)
        root.append(etree.Comment(" kincal_pin: the markers and the sensor frame "))
        for f in cor.frames:
            add_fixed(root, f.name, f.parent, f.placement)
        for el in root[n - 1:]:  # one element a line
            el.tail = "\n  "
        root[-1].tail = "\n"
    if not_written:
        by_reason: dict[str, list] = {}
        for joint, r in not_written.items():
            by_reason.setdefault(r, []).append(joint)
        notes.append(f"corrected xacro: {len(not_written)} joint origin(s) could not be written "
                     "back and are left as they were (the corrected URDF and the origins YAML "
                     "have them): " + "; ".join(f"{', '.join(names)} ({r})"
                                                for r, names in by_reason.items()))
    loops = _loop_frames_changed(result)
    if loops:
        notes.append(f"corrected xacro: {loops} loop frame(s) (<kincal:frame>) corrected by the "
                     "calibration are not written back (the corrected URDF has them)")
    out_dir = os.path.realpath(Path(path).parent)
    if src.relative_files and out_dir != os.path.realpath(src.path.parent):
        notes.append(f"corrected xacro: {src.path.name} includes or reads files by relative "
                     f"path ({', '.join(src.relative_files[:3])}); write the corrected xacro "
                     "beside it, or copy them beside the corrected one")
    comment = etree.Comment(
        f" corrected by kincal_pin {__import__('kincal_pin').__version__}: model "
        f"'{result.params}', {result.n_train} poses; joint offsets folded into <origin>; "
        f"{len(written)} joint(s) written back, {len(not_written)} could not be ")
    comment.tail = "\n  "
    root.insert(0, comment)
    text = etree.tostring(src.tree, xml_declaration=True, encoding="utf-8").decode()
    out = atomic_write_text(path, text, overwrite=overwrite, protect=result.input_files())
    return ExportedXacro(Path(out), tuple(written), not_written, tuple(notes))
