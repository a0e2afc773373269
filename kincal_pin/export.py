"""The corrected URDF, written into a copy of the original with lxml (lossless).

Each joint's ``<origin>`` is recomputed from the calibrated Pinocchio model: the placement
of its child link relative to its parent link, evaluated with the calibrated joint offsets
folded in (so a consumer feeding raw readings gets the calibrated poses; ``<calibration>``
tags, which consumers ignore, are not used). A closed-loop robot's ``<kincal:frame>``
elements get their calibrated placements (coupler lengths, S/U joint positions). Meshes,
inertias, comments and unknown elements are kept. Markers and the sensor frame are added as fixed links
(``kincal_marker<k>``, ``kincal_sensor``) so the whole measurement chain is in the file.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import pinocchio as pin
from lxml import etree

from .errors import ExportError
from .io.files import atomic_write_text
from .rotations import matrix_to_rpy


def _fmt(v) -> str:
    return " ".join(repr(float(x)) if abs(x) > 1e-300 else "0" for x in v)


@dataclass(frozen=True)
class ExportedURDF:
    """What ``export_urdf`` wrote: the file and the notes of the export (a marker moved to
    the link that carries it or not exported, mesh paths kept as written). The result it was
    made from is left as it was. Usable as the path (``os.fspath``, ``str``)."""
    path: Path
    notes: tuple[str, ...] = ()

    def __fspath__(self) -> str:
        return os.fspath(self.path)

    def __str__(self) -> str:
        return str(self.path)


def export_urdf(result, path: str | os.PathLike, overwrite: bool = False,
                add_frames: bool = True) -> ExportedURDF:
    """Write the corrected URDF of ``result`` to ``path``; returns the path written and the
    export's notes (``ExportedURDF``).

    Args:
        overwrite: replace an existing ``path`` (never the input URDF itself).
        add_frames: add ``kincal_marker<k>`` and ``kincal_sensor`` fixed links.
    """
    robot = result.robot
    notes: list[str] = []
    model, dv = result.calibrated_model()
    q = pin.integrate(model, pin.neutral(model), dv)
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)

    def link_pose(name: str) -> pin.SE3:
        if not model.existFrame(name, pin.FrameType.BODY):
            raise ExportError(f"link {name!r} of the URDF has no frame in the model")
        return data.oMf[model.getFrameId(name, pin.FrameType.BODY)]

    parser = etree.XMLParser(remove_blank_text=False, remove_comments=False)
    root = etree.fromstring(robot.urdf_xml.encode(), parser)
    for j in root.findall("joint"):
        parent, child = j.find("parent").get("link"), j.find("child").get("link")
        M = link_pose(parent).inverse() * link_pose(child)
        origin = j.find("origin")
        if origin is None:
            origin = etree.Element("origin")
            j.insert(0, origin)
        origin.set("xyz", _fmt(M.translation))
        origin.set("rpy", _fmt(matrix_to_rpy(M.rotation)))
    _write_loop_frames(root, model)  # (a description without loops has none to write)
    if add_frames:
        links = {e.get("name") for e in root.findall("link")}
        children = {j.find("child").get("link") for j in root.findall("joint")}
        roots = [n for n in links if n not in children]
        for k, Mk in result.markers.items():
            frame = next(m.frame for m in result.fit.problem.meas.markers if m.index == k)
            link = _carrying_link(root, model, robot.frame_id(frame), frame, links)
            if link is None:
                notes.append(f"marker {k}: {frame!r} is not a URDF link nor rigidly "
                             "attached to one: not exported")
                continue
            if link != frame:
                notes.append(f"marker {k}: {frame!r} is not a link; exported on the link "
                             f"that carries it, {link!r}")
            fid = robot.frame_id(frame)
            # marker placement is relative to the frame the user named; express it in the link
            rel = link_pose(link).inverse() * data.oMf[fid] * Mk
            _add_fixed(root, f"kincal_marker{k}", link, rel)
        if len(roots) == 1:
            _add_fixed(root, "kincal_sensor", roots[0],
                       link_pose(roots[0]).inverse() * result.base.inverse())
    _rewrite_mesh_paths(root, robot, Path(path), notes)
    comment = etree.Comment(
        f" corrected by kincal_pin {__import__('kincal_pin').__version__}: model "
        f"'{result.params}', {result.n_train} poses; joint offsets folded into <origin> ")
    root.insert(0, comment)
    text = etree.tostring(root, xml_declaration=True, encoding="utf-8").decode()
    written = atomic_write_text(path, text, overwrite=overwrite, protect=result.input_files())
    return ExportedURDF(Path(written), tuple(notes))


def _carrying_link(root, model: pin.Model, fid: int, frame: str, links: set) -> str | None:
    """The URDF link rigidly carrying a marker frame: the link itself; for a joint's frame
    (a marker given as a joint name), the joint's child link, whose frame it is; for another
    frame (a loop frame), the link frame it was attached to. None if there is none."""
    if frame in links:
        return frame
    for j in root.findall("joint"):
        if j.get("name") == frame:
            return j.find("child").get("link")
    f, seen = model.frames[fid], set()
    while f.name not in links or f.type != pin.FrameType.BODY:
        if f.parentFrame in seen or f.parentFrame >= model.nframes:
            return None
        seen.add(f.parentFrame)
        nxt = model.frames[f.parentFrame]
        if nxt.parentJoint != f.parentJoint:  # not rigidly attached
            return None
        f = nxt
    return f.name


def _write_loop_frames(root, model: pin.Model) -> None:
    """Each ``<kincal:frame>`` of each loop gets the calibrated placement of its loop frame
    (``kincal_loop_<name>_a`` / ``_b``), relative to its link as the description writes it."""
    from .loops.closure import loop_frame_name
    from .loops.definition import NS
    for el in root.iter(f"{{{NS}}}loop"):
        frames = [c for c in el if isinstance(c.tag, str) and c.tag == f"{{{NS}}}frame"]
        for side, fr in zip("ab", frames):
            name = loop_frame_name(el.get("name"), side)
            if not model.existFrame(name) or not model.existFrame(fr.get("link"), pin.FrameType.BODY):
                continue
            body = model.frames[model.getFrameId(fr.get("link"), pin.FrameType.BODY)]
            M = body.placement.inverse() * model.frames[model.getFrameId(name)].placement
            fr.set("xyz", _fmt(M.translation))
            fr.set("rpy", _fmt(matrix_to_rpy(M.rotation)))


def _rewrite_mesh_paths(root, robot, out: Path, notes: list) -> None:
    """Relative and ``file://`` mesh paths, rewritten relative to the exported file's folder
    so that it finds the same meshes; ``package://`` URIs are kept as they are."""
    out_dir = Path(os.path.realpath(out.parent if str(out.parent) else "."))
    lost = []
    for mesh in root.iter("mesh"):
        fn = mesh.get("filename", "")
        if not fn or fn.startswith("package://"):
            continue
        resolved, _ = robot.resources.resolve(fn)
        if resolved is None or not resolved.is_file():
            lost.append(fn)
            continue
        mesh.set("filename", os.path.relpath(resolved, out_dir))
    if lost:
        notes.append(f"export: {len(lost)} mesh path(s) could not be resolved and were kept as "
                     f"written (e.g. {lost[0]}); copy the meshes beside the exported file or use "
                     "package:// URIs")


def _add_fixed(root, name: str, parent: str, M: pin.SE3) -> None:
    for tag in ("link", "joint"):
        for e in root.findall(tag):
            if e.get("name") in (name, f"{name}_joint"):
                root.remove(e)
    root.append(etree.Element("link", name=name))
    j = etree.SubElement(root, "joint", name=f"{name}_joint", type="fixed")
    etree.SubElement(j, "parent", link=parent)
    etree.SubElement(j, "child", link=name)
    etree.SubElement(j, "origin", xyz=_fmt(M.translation), rpy=_fmt(matrix_to_rpy(M.rotation)))
