"""Closed-form frames: Levenberg–Marquardt starts near the answer, whatever the truth."""

import numpy as np
import pinocchio as pin
import pytest

from kincal_pin.calibrate import calibrate
from kincal_pin.simulate import simulate
from kincal_pin.solvers.frames_init import hand_eye, initial_frames, umeyama


def test_umeyama_exact():
    rng = np.random.default_rng(0)
    T = pin.SE3.Random()
    src = rng.normal(size=(10, 3))
    dst = src @ T.rotation.T + T.translation
    assert np.allclose(umeyama(src, dst).homogeneous, T.homogeneous, atol=1e-12)


@pytest.mark.parametrize("orientation", [True, False], ids=["pose", "position"])
@pytest.mark.parametrize("seed", range(4))
def test_initial_frames_recover_truth_with_nominal_geometry(ur10, orientation, seed):
    rng = np.random.default_rng(seed)
    base = pin.SE3(pin.exp3(rng.normal(size=3) * 2), rng.uniform(-3, 3, 3))  # anywhere
    mk = pin.SE3(pin.exp3(rng.normal(size=3) * 2), rng.uniform(-0.3, 0.3, 3))
    if not orientation:
        mk = pin.SE3(np.eye(3), mk.translation)
    sim = simulate(ur10, 30, {1: "tool0"}, orientation=orientation, errors={}, base=base,
                   marker_placements={1: mk}, noise=(0.0, 0.0), seed=seed)
    B, M = initial_frames(ur10, sim.measurements)
    assert np.allclose(B.homogeneous, base.homogeneous, atol=1e-8)
    assert np.allclose(M[1].translation, mk.translation, atol=1e-8)
    if orientation:
        assert np.allclose(M[1].rotation, mk.rotation, atol=1e-8)


def test_hand_eye_with_noise_close():
    rng = np.random.default_rng(3)
    X, Z = pin.SE3.Random(), pin.SE3.Random()
    A = [pin.SE3.Random() for _ in range(20)]
    C = [Z.inverse() * a * X * pin.exp6(rng.normal(0, 1e-4, 6)) for a in A]
    Xe, Ze = hand_eye(np.array([a.rotation for a in A]), np.array([a.translation for a in A]),
                      np.array([c.rotation for c in C]), np.array([c.translation for c in C]))
    assert np.linalg.norm(pin.log6(Xe.inverse() * X).vector) < 1e-3
    assert np.linalg.norm(pin.log6(Ze.inverse() * Z).vector) < 1e-3


@pytest.mark.parametrize("seed", range(3))
def test_no_local_minimum_from_far_frames(panda, seed):
    """Base 3 m away and turned arbitrarily: the calibration still reaches the noise floor."""
    rng = np.random.default_rng(10 + seed)
    base = pin.SE3(pin.exp3(rng.normal(size=3) * 3), rng.uniform(-3, 3, 3))
    sim = simulate(panda, 60, {1: "panda_hand"}, orientation=False, base=base, seed=seed)
    res = calibrate(panda, sim.measurements, params="full")
    assert res.metrics["calibrated"].train["position_m"]["norm"]["rms"] < 2 * np.sqrt(3) * 50e-6
