"""The meshcat scene of a calibration: nominal ghost vs calibrated robot, measured and
predicted points, residual vectors, one animation frame per pose.

Everything is drawn in the robot base frame of the calibrated model; measured points are
brought there through the calibrated sensor-to-base transform, the nominal ghost through
its own (frames-only) one, so the picture compares what each model predicts for the same
measurements. Robots with visual meshes are drawn with them; the others from their
kinematics with primitives (joint spheres, axis cylinders, link bars).
"""

from __future__ import annotations

import html
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..rotations import rpy_se3
from .data import ModelState, ResultData

CAL_COLOR = 0x4a78c2
NOM_COLOR = 0xf08a24
MEAS_COLOR = 0x1aa33c


@dataclass
class Legend:
    """What the picture shows, with the residual scales."""

    robot: str
    model: str
    split: str
    n_poses: int
    scale_calibrated: float
    scale_nominal: float
    max_calibrated_m: float
    max_nominal_m: float
    residuals: bool

    def lines(self) -> list[str]:
        out = [f"{self.robot}: {self.model} model vs nominal ({self.split} data, "
               f"{self.n_poses} poses)",
               "blue: calibrated robot and its predicted points; orange: nominal (skeleton ghost)",
               "green: measured points"]
        if self.residuals:
            out += [f"residuals, calibrated: x{self.scale_calibrated:g}, colour blue -> red = 0 -> "
                    f"{1e3 * self.max_calibrated_m:.3f} mm",
                    f"residuals, nominal (orange): x{self.scale_nominal:g}, up to "
                    f"{1e3 * self.max_nominal_m:.3f} mm"]
        out.append("step through the poses: Open Controls > Animations")
        return out

    def html(self) -> str:
        rows = "".join(f"<div>{html.escape(s)}</div>" for s in self.lines())
        return ('<div id="kincal-legend" style="position:fixed;left:8px;top:8px;z-index:10;'
                'background:rgba(255,255,255,0.85);padding:6px 10px;font:13px sans-serif;'
                f'border-radius:4px">{rows}</div>')


def _nice(x: float) -> float:
    """Largest 1-2-5 number not above x."""
    if x <= 0 or not np.isfinite(x):
        return 1.0
    e = 10 ** np.floor(np.log10(x))
    for m in (5, 2, 1):
        if m * e <= x:
            return float(m * e)
    return float(e)


def _ramp(t: np.ndarray) -> np.ndarray:
    """(N,) in [0, 1] -> (N, 3) colours blue -> green -> red."""
    t = np.clip(t, 0, 1)[:, None]
    blue, green, red = np.array([0.1, 0.3, 1.0]), np.array([0.1, 0.8, 0.2]), np.array([1.0, 0.1,
                                                                                       0.1])
    return np.where(t < 0.5, blue + (green - blue) * 2 * t, green + (red - green) * (2 * t - 1))


def _segment(a: np.ndarray, b: np.ndarray) -> np.ndarray | None:
    """4x4 placing meshcat's Y-axis cylinder between points a and b."""
    d = b - a
    L = np.linalg.norm(d)
    if L < 1e-9:
        return None
    y = d / L
    ref = np.array([1.0, 0, 0]) if abs(y[0]) < 0.9 else np.array([0, 0, 1.0])
    x = np.cross(y, ref)
    x /= np.linalg.norm(x)
    z = np.cross(x, y)
    H = np.eye(4)
    H[:3, :3] = np.column_stack([x, y, z])
    H[:3, 3] = (a + b) / 2
    return H


def reach(robot) -> float:
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, pin.neutral(robot.model))
    pts = np.array([data.oMf[f].translation for f in range(robot.model.nframes)])
    return float(max(0.2, np.ptp(pts, axis=0).max()))


def _skeleton(model: pin.Model, size: float):
    """[(joint id, 4x4 placement in joint frame, geometry)] drawing a model's kinematics."""
    import meshcat.geometry as g

    data = model.createData()
    pin.computeJointJacobians(model, data, pin.neutral(model))
    out = []
    r = 0.012 * size
    for j in range(model.njoints):
        if j > 0 and model.joints[j].nv == 1:  # no axis to draw for a free body
            out.append((j, np.eye(4), g.Sphere(1.6 * r)))
            col = pin.getJointJacobian(model, data, j, pin.LOCAL)[:, model.joints[j].idx_v]
            axis = col[3:] if np.linalg.norm(col[3:]) > 1e-9 else col[:3]
            axis = axis / np.linalg.norm(axis)
            H = _segment(-0.05 * size * axis, 0.05 * size * axis)
            out.append((j, H @ np.diag([1, 0.1 * size, 1, 1]), g.Cylinder(1.0, 1.1 * r)))
        targets = [model.jointPlacements[c].translation for c in range(1, model.njoints)
                   if model.parents[c] == j]
        targets += [f.placement.translation for f in model.frames
                    if f.parentJoint == j and f.type != pin.FrameType.JOINT]
        for t in targets:
            H = _segment(np.zeros(3), np.asarray(t))
            if H is not None:
                L = np.linalg.norm(t)
                out.append((j, H @ np.diag([1, L, 1, 1]), g.Cylinder(1.0, 0.6 * r)))
    return out  # cylinders are unit-height, scaled along their y axis by the placement


def _visual_meshes(robot):
    """[(joint id, 4x4 placement in the joint frame, meshcat geometry)] from the URDF
    ``<visual><mesh>`` elements (read with lxml: no collision structures are built), or None
    when the robot has no mesh that can be found."""
    import meshcat.geometry as g
    from lxml import etree

    loaders = {"dae": g.DaeMeshGeometry, "stl": g.StlMeshGeometry, "obj": g.ObjMeshGeometry}
    root = etree.fromstring(robot.urdf_xml.encode())
    model = robot.model
    out = []
    for link in root.findall("link"):
        name = link.get("name")
        if not model.existFrame(name, pin.FrameType.BODY):
            continue
        frame = model.frames[model.getFrameId(name, pin.FrameType.BODY)]
        for vis in link.findall("visual"):
            mesh = vis.find("geometry/mesh")
            if mesh is None:
                continue
            # only files inside the robot's folders are read (and embedded in static pages)
            path, _ = robot.resources.resolve(mesh.get("filename", ""))
            loader = loaders.get(str(path).lower().rsplit(".", 1)[-1]) if path else None
            if loader is None or not path.is_file():
                continue
            o = vis.find("origin")
            xyz = [float(v) for v in (o.get("xyz", "0 0 0") if o is not None else "0 0 0").split()]
            rpy = [float(v) for v in (o.get("rpy", "0 0 0") if o is not None else "0 0 0").split()]
            scale = [float(v) for v in mesh.get("scale", "1 1 1").split()]
            M = frame.placement * rpy_se3(xyz, rpy)
            out.append((frame.parentJoint, M.homogeneous @ np.diag([*scale, 1.0]),
                        loader.from_file(str(path))))
    return out or None


class SceneBuilder:
    """Draws one ResultData into a meshcat Visualizer."""

    def __init__(self, data: ResultData, split: str = "train"):
        if split not in data.splits:
            raise KeyError(f"no {split!r} data in this result (have: {', '.join(data.splits)})")
        self.data, self.split = data, split
        self.size = reach(data.robot)
        self.meshes = _visual_meshes(data.robot)

    def _models(self):
        s = self.data.splits[self.split]
        return s["calibrated"], s["nominal"]

    def _joint_poses(self, st: ModelState, root: pin.SE3) -> np.ndarray:
        """(N, njoints, 4, 4) joint placements in the display frame per pose."""
        model, _ = st.problem.model_at(st.x)
        data = model.createData()
        qs = st.configurations()
        out = np.empty((len(qs), model.njoints, 4, 4))
        for i, q in enumerate(qs):
            pin.forwardKinematics(model, data, q)
            for j in range(model.njoints):
                out[i, j] = (root * data.oMi[j]).homogeneous
        return out

    def draw(self, vis, residuals: bool = True, pose: int = 0) -> Legend:
        import meshcat.animation as ma
        import meshcat.geometry as g

        cal, nom = self._models()
        D = cal.base.inverse()  # sensor -> display (calibrated robot base)
        roots = {"calibrated": pin.SE3.Identity(), "nominal": D * nom.base}
        vis["kincal"].delete()
        poses = {}
        for name, st, color, opacity in (("nominal", nom, NOM_COLOR, 0.35),
                                          ("calibrated", cal, CAL_COLOR, 1.0)):
            model, _ = st.problem.model_at(st.x)
            # the calibrated robot with its meshes where it has them; the nominal ghost always
            # as its kinematic skeleton (light, and legible through the meshes)
            parts = self.meshes if (self.meshes and name == "calibrated") else _skeleton(model,
                                                                                         self.size)
            mat = g.MeshLambertMaterial(color=color, opacity=opacity, transparent=opacity < 1)
            for k, (j, H, geom) in enumerate(parts):
                vis["kincal"][name][f"j{j}"][f"g{k}"].set_object(geom, mat)
                vis["kincal"][name][f"j{j}"][f"g{k}"].set_transform(H)
            poses[name] = self._joint_poses(st, roots[name])
            for j in range(model.njoints):
                vis["kincal"][name][f"j{j}"].set_transform(poses[name][pose, j])

        meas = self.data.splits[self.split]["calibrated"].problem.meas
        pc, pn = cal.problem.predict(cal.x), nom.problem.predict(nom.x)
        # an orientation-only marker has no measured point: drawn at its calibrated prediction;
        # a tool point against a target (plane, point, pivot) at the target's point its
        # calibrated rows measure (the prediction minus its error vector)
        ec = (cal.problem.errors(cal.x) if any(m.contact is not None for m in meas.markers)
              else {})
        measured = np.vstack([m.position if m.position is not None else
                              pc.p[m.index] - ec[m.index][0] if m.contact is not None else
                              pc.p[m.index]
                              for m in meas.markers]) @ D.rotation.T + D.translation
        pred_c = np.vstack([pc.p[m.index] for m in meas.markers]) @ D.rotation.T + D.translation
        pred_n = np.vstack([pn.p[m.index] for m in meas.markers]) @ D.rotation.T + D.translation
        ps = 0.03 * self.size
        for name, pts, col in (("measured", measured, MEAS_COLOR), ("calibrated", pred_c,
                                                                    CAL_COLOR),
                               ("nominal", pred_n, NOM_COLOR)):
            rgb = np.array([(col >> 16) & 255, (col >> 8) & 255, col & 255]) / 255.0
            vis["kincal"]["points"][name].set_object(
                g.PointsGeometry(pts.T, color=np.tile(rgb, (len(pts), 1)).T),
                g.PointsMaterial(size=ps))
        res_c, res_n = measured - pred_c, measured - pred_n
        mc, mn = np.linalg.norm(res_c, axis=1).max(), np.linalg.norm(res_n, axis=1).max()
        sc, sn = _nice(0.15 * self.size / max(mc, 1e-12)), _nice(0.15 * self.size / max(mn, 1e-12))
        if residuals:
            for name, pred, res, s, colors in (
                    ("calibrated", pred_c, res_c, sc,
                     _ramp(np.linalg.norm(res_c, axis=1) / max(mc, 1e-12))),
                    ("nominal", pred_n, res_n, sn, np.tile([0.94, 0.54, 0.14], (len(pred_n), 1)))):
                seg = np.empty((2 * len(pred), 3))
                seg[0::2], seg[1::2] = pred, pred + s * res
                seg_colors = np.repeat(colors, 2, axis=0)
                vis["kincal"]["residuals"][name].set_object(g.LineSegments(
                    g.PointsGeometry(seg.T, color=seg_colors.T),
                    g.LineBasicMaterial(vertexColors=True, linewidth=2)))
        # one animation frame per pose: both robots move through the measured poses
        anim = ma.Animation(default_framerate=2)
        for i in range(len(poses["calibrated"])):
            with anim.at_frame(vis, i) as frame:
                for name in ("nominal", "calibrated"):
                    for j in range(poses[name].shape[1]):
                        frame["kincal"][name][f"j{j}"].set_transform(poses[name][i, j])
        vis.set_animation(anim, play=False)
        frame_camera(vis, np.vstack([measured, poses["calibrated"][pose, :, :3, 3]]))
        return Legend(self.data.robot.name, self.data.params, self.split,
                      len(measured) // len(meas.markers),
                      sc, sn, float(mc), float(mn), residuals)

def frame_camera(vis, pts: np.ndarray) -> None:
    """Point meshcat's camera at the points ``pts`` (N, 3) [m]."""
    import meshcat.transformations as tf

    # meshcat's camera orbits the origin: bring the middle of the scene there
    center = (pts.min(0) + pts.max(0)) / 2
    span = max(float(np.ptp(pts, axis=0).max()), 0.2)
    vis["kincal"].set_transform(tf.translation_matrix(-center))
    # camera offset in three.js coordinates (y up): front-right, above
    vis["/Cameras/default/rotated/<object>"].set_property("position", [0.8 * span, 0.6 * span,
                                                                       0.8 * span])


def new_visualizer(host: str = "127.0.0.1"):
    """A meshcat Visualizer whose server (``kincal_pin.view.server``) listens on ``host``
    only and is stopped when this process exits, however it exits."""
    import meshcat
    from meshcat.visualizer import ViewerWindow

    from .server import start

    proc, zmq_url, _ = start(host)
    window = ViewerWindow(zmq_url=zmq_url, start_server=False, server_args=[])
    window.server_proc = proc
    return meshcat.Visualizer(window=window)


def stop(vis) -> None:
    proc = getattr(getattr(vis, "window", None), "server_proc", None)
    if proc is not None and proc.poll() is None:
        proc.kill()
        proc.wait()


def static_html(data: ResultData, residuals: bool = True, split: str = "train",
                pose: int = 0) -> str:
    """A self-contained HTML page of the scene (meshcat's static export) with the legend."""
    vis = new_visualizer()
    try:
        legend = SceneBuilder(data, split).draw(vis, residuals=residuals, pose=pose)
        page = vis.static_html()
    finally:
        stop(vis)
    return page.replace("</body>", legend.html() + "</body>", 1)


def show(result, residuals: bool = True, split: str = "train", package_dirs=()):
    """Start the live viewer on a CalibrationResult, ResultData or result-file path.

    ``package_dirs``: the package folders the robot of a result file may read from, besides
    its own (those the file records are not used: a result file is data, not authority).
    Returns (visualizer, url, legend); the meshcat server (bound to 127.0.0.1) stops when
    this process exits, or with ``stop(visualizer)``.
    """
    data = as_data(result, package_dirs)
    vis = new_visualizer()
    legend = SceneBuilder(data, split).draw(vis, residuals=residuals)
    return vis, vis.url(), legend


def as_data(result, package_dirs=()) -> ResultData:
    if isinstance(result, ResultData):
        return result
    if hasattr(result, "to_dict") and hasattr(result, "robot"):
        return ResultData.from_result(result)
    return ResultData.from_json(result, package_dirs=package_dirs)


def draw_robot(vis, robot, q_act=None, loops: bool = True) -> list[str]:
    """Draw a robot alone from its kinematics, its loops closed (at the reference assembly or
    at actuated values ``q_act``), each loop's two closure frames marked and joined.

    Returns the legend lines.
    """
    import meshcat.geometry as g
    import meshcat.transformations as tf

    size = reach(robot)
    kin = robot.kinematics
    model, q = kin.at(q_act)
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    vis["kincal"].delete()
    mat = g.MeshLambertMaterial(color=CAL_COLOR)
    for k, (j, H, geom) in enumerate(_skeleton(model, size)):
        vis["kincal"]["robot"][f"j{j}"][f"g{k}"].set_object(geom, mat)
        vis["kincal"]["robot"][f"j{j}"][f"g{k}"].set_transform(H)
    for j in range(model.njoints):
        vis["kincal"]["robot"][f"j{j}"].set_transform(data.oMi[j].homogeneous)
    lines = [f"{robot.name}: {model.njoints - 1} joints" + kin.describe()]
    pts = [data.oMi[j].translation for j in range(model.njoints)]
    closures = kin.closures() if loops else []  # (a tree has none)
    if closures:
        worst = kin.closure_residual(q)
        seg = []
        for loop, fa, fb in closures:
            a, b = data.oMf[fa].translation, data.oMf[fb].translation
            for name, p, col in (("a", a, 0xd62728), ("b", b, MEAS_COLOR)):
                node = vis["kincal"]["loops"][loop][name]
                node.set_object(g.Sphere(0.012 * size), g.MeshLambertMaterial(color=col))
                node.set_transform(tf.translation_matrix(p))
            seg += [a, b]
        vis["kincal"]["loops"]["cuts"].set_object(g.LineSegments(
            g.PointsGeometry(np.array(seg).T), g.LineBasicMaterial(color=0xd62728)))
        lines.append(f"red / green spheres: the two closure frames of each loop "
                     f"(largest closure residual {worst:.1e} m)")
        lines.append("actuated: " + ", ".join(kin.actuated))
    frame_camera(vis, np.array(pts))
    return lines


def robot_static_html(robot, q_act=None, loops: bool = True) -> str:
    vis = new_visualizer()
    try:
        lines = draw_robot(vis, robot, q_act, loops)
        page = vis.static_html()
    finally:
        stop(vis)
    rows = "".join(f"<div>{html.escape(s)}</div>" for s in lines)
    return page.replace("</body>", '<div id="kincal-legend" style="position:fixed;left:8px;top:8px;'
                        'z-index:10;background:rgba(255,255,255,0.85);padding:6px 10px;'
                        f'font:13px sans-serif;border-radius:4px">{rows}</div></body>', 1)
