"""The seed reproductions of scripts/reproduce/ (run here small, for their structure and the
verdicts they measure)."""

import importlib.util
from pathlib import Path

import numpy as np
import pinocchio as pin

import kincal_pin as kp

ROOT = Path(__file__).resolve().parents[1]


def _script(name):
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / "reproduce" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _mdh(alpha, a, theta, d):
    """Craig's modified DH transform Rx(alpha) Tx(a) Rz(theta) Tz(d), by hand."""
    ca, sa, ct, st = np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta)
    return np.array([[ct, -st, 0, a], [st * ca, ct * ca, -sa, -sa * d],
                     [st * sa, ct * sa, ca, ca * d], [0, 0, 0, 1]])


def test_seed003_truth_is_table_7_and_least_squares_wins_on_its_own_cost():
    s3 = _script("seed003")
    model = pin.buildModelFromXML(s3.truth_urdf())
    data = model.createData()
    q = np.array([0.3, -1.1, 0.7])
    pin.framesForwardKinematics(model, data, q)
    T = np.eye(4)
    for k, (alpha, a, d) in enumerate(s3.TRUTH):
        T = T @ _mdh(alpha * s3.DEG, a, q[k] if k < 3 else 0.0, d)
    assert np.allclose(data.oMf[model.getFrameId("tip")].homogeneous, T, atol=1e-12)
    out = s3.run(0, population=12, generations=8)
    for k in ("pso", "ga", "qpso", "sapso"):
        assert out["lm"]["cost"] <= out[k]["cost"] * (1 + 1e-9)
        assert out[k]["train"].sum() < out["nominal"]["train"].sum()
    text = s3.table([out], 12, 8)
    assert "Not reproduced" in text and "paper RMS" in text
    assert out["lm"]["rank"] < 12  # fewer than the paper's 12 are identifiable from positions


def test_seed004_separation_and_one_shot_both_calibrate():
    s4 = _script("seed004")
    r = s4.run(0)
    for k in ("separated", "one-shot"):
        improvement = 1 - r[k][:3] / r["before"][:3]
        assert np.all(improvement > 0.9), (k, improvement)
        assert np.all(r[k] < 3 * r["floor"])
    # Table IV: the commanded poses reached by the true robot under the calibrated IK
    assert np.abs(r["table_iv"]["separated"][:, :3]).max() < 0.25e-3
    assert np.abs(r["table_iv"]["before"][:, :3]).max() > 1e-3
    pos, par = s4.verdict_ratio([r])
    assert pos > 0 and par > 0


def test_seed002_main_arm_models_and_their_verdicts():
    s2 = _script("seed002")
    robot, train, val = s2.data(0)
    lm15, _, rank15 = s2.fit(robot, train, val, s2.MDH + s2.FOURBAR, "lm")
    lm13, _, rank13 = s2.fit(robot, train, val, s2.MDH, "lm")
    ga15, _, _ = s2.fit(robot, train, val, s2.MDH + s2.FOURBAR, "ga", population=8, generations=3)
    vp = kp.build_problem(robot, val.measurements, "physical")
    before = np.mean(np.linalg.norm(vp.errors(np.zeros(vp.n))[1][0], axis=1))
    assert lm15 < 0.2 * before and lm13 > lm15 and rank13 < rank15
    assert ga15 >= lm15  # a small GA budget: far from the least-squares optimum
