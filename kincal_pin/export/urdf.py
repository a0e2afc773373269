"""The corrected URDF, written into a copy of the original with lxml (lossless).

Each joint's ``<origin>`` is recomputed from the calibrated Pinocchio model: the placement
of its child link relative to its parent link, evaluated with the calibrated joint offsets
folded in (so a consumer feeding raw readings gets the calibrated poses; ``<calibration>``
tags, which consumers ignore, are not used). A closed-loop robot's ``<kincal:frame>``
elements get their calibrated placements (coupler lengths, S/U joint positions). Meshes,
inertias, comments and unknown elements are kept. Markers and the sensor frame are added as
fixed links (``kincal_marker<k>``, ``kincal_sensor``) so the whole measurement chain is in the
file.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import pinocchio as pin
from lxml import etree

from ..io.files import atomic_write_text
from ..rotations import matrix_to_rpy
from .corrections import WrittenFile, add_fixed, corrections, fmt


@dataclass(frozen=True)
class ExportedURDF(WrittenFile):
    """What ``export_urdf`` wrote: the file and the notes of the export (a marker moved to
    the link that carries it or not exported, mesh paths kept as written). The result it was
    made from is left as it was. Usable as the path (``os.fspath``, ``str``)."""
    path: Path
    notes: tuple[str, ...] = ()


def export_urdf(result, path: str | os.PathLike, overwrite: bool = False,
                add_frames: bool = True) -> ExportedURDF:
    """Write the corrected URDF of ``result`` to ``path``; returns the path written and the
    export's notes (``ExportedURDF``).

    Args:
        overwrite: replace an existing ``path`` (never the input URDF itself).
        add_frames: add ``kincal_marker<k>`` and ``kincal_sensor`` fixed links.
    """
    robot = result.robot
    cor = corrections(result, add_frames)
    notes = list(cor.notes)
    model, _ = result.calibrated_model()
    parser = etree.XMLParser(remove_blank_text=False, remove_comments=False)
    root = etree.fromstring(robot.urdf_xml.encode(), parser)
    by_name = {jo.name: jo for jo in cor.joints}
    for j in root.findall("joint"):
        jo = by_name[j.get("name")]
        origin = j.find("origin")
        if origin is None:
            origin = etree.Element("origin")
            j.insert(0, origin)
        origin.set("xyz", fmt(jo.corrected.translation))
        origin.set("rpy", fmt(jo.corrected_rpy()))
    _write_loop_frames(root, model)  # (a description without loops has none to write)
    for f in cor.frames:
        add_fixed(root, f.name, f.parent, f.placement)
    _rewrite_mesh_paths(root, robot, Path(path), notes)
    comment = etree.Comment(
        f" corrected by kincal_pin {__import__('kincal_pin').__version__}: model "
        f"'{result.params}', {result.n_train} poses; joint offsets folded into <origin> ")
    root.insert(0, comment)
    text = etree.tostring(root, xml_declaration=True, encoding="utf-8").decode()
    written = atomic_write_text(path, text, overwrite=overwrite, protect=result.input_files())
    return ExportedURDF(Path(written), tuple(notes))


def _write_loop_frames(root, model: pin.Model) -> None:
    """Each ``<kincal:frame>`` of each loop gets the calibrated placement of its loop frame
    (``kincal_loop_<name>_a`` / ``_b``), relative to its link as the description writes it."""
    from ..loops.closure import loop_frame_name
    from ..loops.definition import NS
    for el in root.iter(f"{{{NS}}}loop"):
        frames = [c for c in el if isinstance(c.tag, str) and c.tag == f"{{{NS}}}frame"]
        for side, fr in zip("ab", frames, strict=False):
            name = loop_frame_name(el.get("name"), side)
            if not model.existFrame(name) or not model.existFrame(fr.get("link"),
                                                                  pin.FrameType.BODY):
                continue
            body = model.frames[model.getFrameId(fr.get("link"), pin.FrameType.BODY)]
            M = body.placement.inverse() * model.frames[model.getFrameId(name)].placement
            fr.set("xyz", fmt(M.translation))
            fr.set("rpy", fmt(matrix_to_rpy(M.rotation)))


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
