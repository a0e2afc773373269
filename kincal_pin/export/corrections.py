"""What a calibration corrects, in the description's own terms: each joint's ``<origin>``
before and after (joint offsets folded in), each marker's placement on the URDF link that
carries it, and the sensor frame on the root link. The URDF, YAML and xacro exports all
write these same placements."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin
from lxml import etree

from ..errors import ExportError
from ..rotations import matrix_to_rpy, rpy_se3


class WrittenFile:
    """A mixin for what an export returns: usable as the path it wrote (``os.fspath``,
    ``str``)."""
    path: Path

    def __fspath__(self) -> str:
        return os.fspath(self.path)

    def __str__(self) -> str:
        return str(self.path)


@dataclass(frozen=True)
class JointOrigin:
    """One joint's ``<origin>``: as the description gives it and as calibrated."""
    name: str
    parent: str
    child: str
    nominal: pin.SE3
    corrected: pin.SE3
    #: the nominal ``rpy`` as the description writes it [rad] (the corrected rpy is chosen
    #: nearest to it, so that an unchanged angle reads unchanged)
    nominal_rpy: np.ndarray

    def corrected_rpy(self) -> np.ndarray:
        return nearest_rpy(self.corrected.rotation, self.nominal_rpy)


@dataclass(frozen=True)
class AddedFrame:
    """A marker or the sensor frame, as a fixed link on the URDF link ``parent``."""
    name: str
    parent: str
    placement: pin.SE3


@dataclass(frozen=True)
class Corrections:
    joints: tuple[JointOrigin, ...]
    #: the markers (``kincal_marker<k>``) and the sensor (``kincal_sensor``)
    frames: tuple[AddedFrame, ...]
    notes: tuple[str, ...] = ()
    #: marker index -> its AddedFrame name
    marker_names: dict = field(default_factory=dict)


def nearest_rpy(R: np.ndarray, reference) -> np.ndarray:
    """The roll-pitch-yaw [rad] of ``R`` nearest to ``reference``: of the two decompositions
    (r, p, y) and (r + pi, pi - p, y + pi), each angle wrapped to the reference's turn."""
    ref = np.asarray(reference, float)
    a = matrix_to_rpy(R)
    candidates = [a, a + np.array([np.pi, np.pi - 2 * a[1], np.pi])]
    best = None
    for c in candidates:
        c = ref + (c - ref + np.pi) % (2 * np.pi) - np.pi
        if best is None or np.abs(c - ref).sum() < np.abs(best - ref).sum() - 1e-15:
            best = c
    assert best is not None  # two candidates
    return best


def origin_of(joint) -> tuple[np.ndarray, np.ndarray]:
    """A URDF ``<joint>``'s origin: xyz [m], rpy [rad] (zeros where absent)."""
    o = joint.find("origin")
    vals = []
    for attr in ("xyz", "rpy"):
        text = "0 0 0" if o is None else o.get(attr, "0 0 0")
        vals.append(np.array([float(v) for v in text.split()]))
    return vals[0], vals[1]


def corrections(result, add_frames: bool = True) -> Corrections:
    """The corrected placements of ``result`` (a CalibrationResult); the result unchanged."""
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

    root = etree.fromstring(robot.urdf_xml.encode())
    joints = []
    for j in root.findall("joint"):
        parent, child = j.find("parent").get("link"), j.find("child").get("link")
        xyz, rpy = origin_of(j)
        joints.append(JointOrigin(j.get("name"), parent, child, rpy_se3(xyz, rpy),
                                  link_pose(parent).inverse() * link_pose(child), rpy))
    frames, names = [], {}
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
            # marker placement is relative to the frame the user named; express it in the link
            rel = link_pose(link).inverse() * data.oMf[robot.frame_id(frame)] * Mk
            frames.append(AddedFrame(f"kincal_marker{k}", link, rel))
            names[k] = f"kincal_marker{k}"
        if len(roots) == 1:
            frames.append(AddedFrame("kincal_sensor", roots[0],
                                     link_pose(roots[0]).inverse() * result.base.inverse()))
    return Corrections(tuple(joints), tuple(frames), tuple(notes), names)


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


def fmt(v) -> str:
    """Numbers for an XML attribute: shortest round-trip form, tiny values as 0."""
    return " ".join(repr(float(x)) if abs(x) > 1e-300 else "0" for x in v)


def add_fixed(root, name: str, parent: str, M: pin.SE3) -> None:
    """Append (replacing one of the same name) a fixed link ``name`` on ``parent`` at ``M``."""
    for tag in ("link", "joint"):
        for e in root.findall(tag):
            if e.get("name") in (name, f"{name}_joint"):
                root.remove(e)
    root.append(etree.Element("link", name=name))
    j = etree.SubElement(root, "joint", name=f"{name}_joint", type="fixed")
    etree.SubElement(j, "parent", link=parent)
    etree.SubElement(j, "child", link=name)
    etree.SubElement(j, "origin", xyz=fmt(M.translation), rpy=fmt(matrix_to_rpy(M.rotation)))
