"""Roll-pitch-yaw conversions (kincal_pin/rotations.py, on SciPy's Rotation) keep URDF's
convention: fixed axes x, y, z, R = Rz(yaw) Ry(pitch) Rx(roll). Oracles: matrices built by
hand from the three elementary rotations, and Pinocchio's own URDF parser."""

import numpy as np
import pinocchio as pin

from kincal_pin.rotations import matrix_to_rpy, rpy_se3, rpy_to_matrix

from oracle import rx, ry, rz


def _hand(r, p, y):
    return rz(y) @ ry(p) @ rx(r)


def _angles(n, seed=0):
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-np.pi, np.pi, n), rng.uniform(-np.pi / 2, np.pi / 2, n),
                            rng.uniform(-np.pi, np.pi, n)])


def test_rpy_to_matrix_is_fixed_axis_xyz_batched_and_single():
    rpy = _angles(200)
    R = rpy_to_matrix(rpy)
    assert R.shape == (200, 3, 3)
    for a, M in zip(rpy, R, strict=True):
        assert np.allclose(M, _hand(*a), atol=1e-14)
    # one angle triple gives one matrix; a (2, 5, 3) block gives (2, 5, 3, 3)
    assert rpy_to_matrix(rpy[0]).shape == (3, 3)
    assert np.allclose(rpy_to_matrix(rpy[:10].reshape(2, 5, 3)).reshape(10, 3, 3), R[:10])
    # each angle about its own axis alone
    assert np.allclose(rpy_to_matrix([0.4, 0, 0]), rx(0.4))
    assert np.allclose(rpy_to_matrix([0, 0.4, 0]), ry(0.4))
    assert np.allclose(rpy_to_matrix([0, 0, 0.4]), rz(0.4))


def test_matrix_to_rpy_inverts_and_stays_in_range():
    rpy = _angles(500, seed=1)
    back = matrix_to_rpy(np.array([_hand(*a) for a in rpy]))
    assert np.allclose(back, rpy, atol=1e-12)
    assert np.all(np.abs(back[:, 1]) <= np.pi / 2 + 1e-15)
    assert matrix_to_rpy(_hand(0.1, 0.2, 0.3)).shape == (3,)


def test_gimbal_lock_gives_the_same_rotation_without_a_warning(recwarn):
    rpy = np.array([[0.3, np.pi / 2, 0.2], [-1.1, -np.pi / 2, 2.0],
                    [0.5, np.pi / 2 - 1e-8, -0.4], [0.5, np.pi / 2 - 1e-5, -0.4]])
    R = np.array([_hand(*a) for a in rpy])
    back = matrix_to_rpy(R)
    assert not [w for w in recwarn if "imbal" in str(w.message)]
    assert np.allclose(np.array([_hand(*a) for a in back]), R, atol=1e-9)
    assert np.allclose(back[3], rpy[3], atol=1e-9)  # near but not at the lock: the angles


def test_urdf_origin_rpy_is_read_by_pinocchio_as_rpy_to_matrix():
    """The convention of a URDF <origin rpy>, by Pinocchio's URDF parser (not our code)."""
    rpy = _angles(4, seed=2)
    joints = "".join(
        f'<link name="l{i + 1}"/><joint name="j{i}" type="fixed"><parent link="l0"/>'
        f'<child link="l{i + 1}"/><origin xyz="0.1 {i} -0.3" '
        f'rpy="{" ".join(repr(float(x)) for x in a)}"/>'
        "</joint>" for i, a in enumerate(rpy))
    model = pin.buildModelFromXML(f'<robot name="r"><link name="l0"/>{joints}</robot>')
    for i, a in enumerate(rpy):
        f = model.frames[model.getFrameId(f"j{i}")]
        assert np.allclose(f.placement.rotation, rpy_to_matrix(a), atol=1e-14)
        M = rpy_se3([0.1, i, -0.3], a)
        assert np.allclose(f.placement.homogeneous, M.homogeneous, atol=1e-14)
