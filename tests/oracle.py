"""Independent-oracle helpers for the tests: a "true" robot as a perturbed URDF text, and a
measurement CSV written by hand (Python's csv, scipy's Euler angles), so that nothing of
kincal_pin's own simulator, writer or perturbation convention is involved."""

import csv

import numpy as np
from lxml import etree
from scipy.spatial.transform import Rotation


def perturbed_urdf(text: str, rng, mm: float = 1.0, deg: float = 0.1,
                   loop_frames: bool = False, joints=None) -> str:
    """``text`` with every joint origin moved by N(0, mm [mm]) and turned by N(0, deg [deg])
    per component (roll-pitch-yaw added); with ``loop_frames`` every ``<kincal:frame>`` of
    the loops too (coupler lengths, S joint positions); ``joints``: a predicate on the joint
    names, only those perturbed (default every joint); everything else kept."""
    root = etree.fromstring(text.encode())
    origins = [j for j in root.findall("joint") if joints is None or joints(j.get("name"))]
    if loop_frames:
        origins += list(root.iter("{https://kincal-pin.org/loops}frame"))
    for j in origins:
        o = j.find("origin") if j.tag == "joint" else j
        if o is None:
            o = etree.SubElement(j, "origin")
        xyz = np.array([float(v) for v in o.get("xyz", "0 0 0").split()])
        rpy = np.array([float(v) for v in o.get("rpy", "0 0 0").split()])
        o.set("xyz", " ".join(repr(float(v)) for v in xyz + rng.normal(0, mm * 1e-3, 3)))
        o.set("rpy", " ".join(repr(float(v)) for v in rpy + rng.normal(0, np.deg2rad(deg), 3)))
    return etree.tostring(root).decode()


def write_pose_csv(path, joints, q, P, R) -> None:
    """Marker 1 positions P (N, 3) [m] and orientations R (N, 3, 3) with joint readings q
    (N, J): phix, phiy, phiz such that R = Rz(phiz) Ry(phiy) Rx(phix) (scipy's intrinsic ZYX)."""
    zyx = Rotation.from_matrix(np.asarray(R)).as_euler("ZYX")
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["x1", "y1", "z1", "phix1", "phiy1", "phiz1", *joints])
        for p, (yaw, pitch, roll), qi in zip(P, zyx, q, strict=True):
            w.writerow([repr(float(v)) for v in (*p, roll, pitch, yaw, *qi)])


def finite_difference_jacobian(prob, x, eps=1e-7):
    """Central differences of ``prob.residuals`` at ``x``: the oracle every analytic Jacobian
    is held to (no derivative code of kincal_pin involved)."""
    J = np.zeros((prob.n_residuals, prob.n))
    for i in range(prob.n):
        xp, xm = x.copy(), x.copy()
        xp[i] += eps
        xm[i] -= eps
        J[:, i] = (prob.residuals(xp, False)[0] - prob.residuals(xm, False)[0]) / (2 * eps)
    return J


def rx(a):
    """The rotation by ``a`` [rad] about x, written out."""
    return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])


def ry(a):
    """The rotation by ``a`` [rad] about y, written out."""
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])


def rz(a):
    """The rotation by ``a`` [rad] about z, written out."""
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])


def second_parser_mismatch(path, pinocchio_path=None, n: int = 5, seed: int = 0) -> float:
    """The largest difference between the link placements yourdfpy computes from the URDF
    ``path`` and those plain Pinocchio computes from ``pinocchio_path`` (default: the same
    file), over every link, at ``n`` random configurations within the joint limits (+-3 rad
    or m where there are none): homogeneous-matrix entries [m and unitless]. yourdfpy is a
    second URDF parser with forward kinematics of its own (trimesh's transforms), sharing
    nothing with Pinocchio or kincal_pin; mimic joints follow their leader in both."""
    import pinocchio as pin
    import yourdfpy

    model = pin.buildModelFromUrdf(str(pinocchio_path or path))
    data = model.createData()
    urdf = yourdfpy.URDF.load(str(path), load_meshes=False, build_collision_scene_graph=False,
                              load_collision_meshes=False)
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(n):
        cfg, q = {}, pin.neutral(model)
        for name in urdf.actuated_joint_names:
            j = urdf.joint_map[name]
            lim = j.limit
            bounded = (j.type != "continuous" and lim is not None and lim.lower is not None
                       and lim.upper is not None and lim.upper > lim.lower)
            cfg[name] = float(rng.uniform(lim.lower, lim.upper) if bounded else rng.uniform(-3, 3))
        values = dict(cfg)
        for j in urdf.robot.joints:
            if j.mimic is not None:
                values[j.name] = j.mimic.multiplier * values[j.mimic.joint] + j.mimic.offset
        for name, v in values.items():
            jm = model.joints[model.getJointId(name)]
            if jm.nq == 1:
                q[jm.idx_q] = v
            elif jm.nq == 2:  # continuous: (cos, sin)
                q[jm.idx_q:jm.idx_q + 2] = np.cos(v), np.sin(v)
            else:
                raise ValueError(f"{path}: joint {name!r} with {jm.nq} configuration variables")
        urdf.update_cfg(cfg)
        pin.framesForwardKinematics(model, data, q)
        for link in urdf.link_map:
            T = urdf.get_transform(link, urdf.base_link)
            M = data.oMf[model.getFrameId(link, pin.FrameType.BODY)].homogeneous
            worst = max(worst, float(np.abs(T - M).max()))
    return worst
