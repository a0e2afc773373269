"""The robot zoo, reduced (benchmarks/bench_zoo.py has the whole table): every fixed-base arm
example-robot-data ships, robots/'s serial arm and its PUS platform, calibrated with the
default model choice, must predict poses it never saw within 1.10x the noise floor. The truth
is written with plain Pinocchio (every joint placement times exp6 of 1 mm / 0.1 deg), or for
the platform as its perturbed description (every joint origin and loop frame), not with
kincal_pin's error models; the floor is the noise actually drawn on the validation poses.

hybrid5dof is not here: its full-model fit reaches the noise on the training poses (reduced
chi-square 1.01) but predicts new ones with three position markers at 1.31x the floor where
a correctly specified fit expects 1.04x (one held-out pose the training poses leave open),
and its auto run takes minutes; bench_zoo.py reports it, and the closing note of issue 20
says it is open. Its worst case is here for what the result says about it, and its pose
marker's case for the representation that took its bias away."""

import sys
import warnings

import numpy as np
import pytest
from conftest import ROOT

sys.path.insert(0, str(ROOT / "benchmarks"))
import bench_zoo as zoo

ROBOTS: dict = {}


def _keeping_results(monkeypatch) -> dict:
    """bench_zoo's calibrate calls, their result kept in the returned dict ("res")."""
    cap, calibrate = {}, zoo.kp.calibrate

    def keep(robot, train, **kw):
        cap["res"] = res = calibrate(robot, train, **kw)
        return res
    monkeypatch.setattr(zoo.kp, "calibrate", keep)
    return cap


@pytest.mark.parametrize("setup", ["pose", "3pos"])
@pytest.mark.parametrize("robot", zoo.ERD_ARMS + ["cmm3dof", "docking_pus"])
def test_every_robot_reaches_the_noise_floor_with_the_default_model(robot, setup):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # (example-robot-data's mapping notes)
        row = zoo.run(zoo.Case(robot, "auto", setup, n_train=80, n_val=80), ROBOTS)
    assert row["ratio"] <= 1.10, row
    assert row["ratio_o"] is None or row["ratio_o"] <= 1.10, row
    assert row["converged"] and not row["implausible"], row
    assert row["u_max"] < 1.0, row  # no held-out pose the training poses leave open


def test_hybrid5dofs_worst_case_says_why(monkeypatch):
    """hybrid5dof, full model, three position markers (bench_zoo's draw 0): 1.31x the floor,
    and the result says why: one held-out pose where the model's own uncertainty is 2.85
    noise sigmas (no training pose above 1.36, even left out of the fit), named by its row."""
    cap = _keeping_results(monkeypatch)
    row = zoo.run(zoo.Case("hybrid5dof", "full", "3pos"), ROBOTS)
    assert row["ratio"] > 1.10 and row["u_max"] > 1.0, row
    d = next(d for d in cap["res"].diagnostics if d.code == "validation_extrapolates")
    assert d.message.startswith("1 of the 100 validation poses lies") and " 31 (" in d.message


@pytest.mark.parametrize("model, setup", [("full", "3pos"), ("mdh", "3pos"), ("full", "pose")])
def test_the_xarm7_regression_of_issue_20(model, setup):
    """xarm7, 1 mm / 0.1 deg on every joint, 100 + 100 poses, 50 um noise: the solver traded
    metres between near-duplicate parameters (rpy 1.5708 is 3.7e-6 off pi/2) and ended 3.6x
    the floor after 1659 evaluations, reported as converged."""
    row = zoo.run(zoo.Case("xarm7", model, setup), ROBOTS)
    assert row["ratio"] <= 1.05, row
    assert row["ratio_o"] is None or row["ratio_o"] <= 1.05, row
    assert row["evaluations"] <= 30, row
    assert row["converged"] and not row["implausible"], row
    assert row["condition"] < 1e3, row


def test_a_description_with_rounded_angles():
    """xarm7 with its 1.5708 angles written 1.57 (8e-4 rad off pi/2), mdh, three position
    markers (condition 1.2e5): the cost-only settle rule stopped the dogleg after 251
    Jacobians at 2.89x the floor with a reduced chi-square of 6.5; asked of the Gauss-Newton
    model too (``solvers.lm.gn_decrement``), the fit goes on to the optimum (1.04x)."""
    row = zoo.run(zoo.Case("xarm7_rounded", "mdh", "3pos"), ROBOTS)
    assert row["condition"] > 1e4, row  # the regime the rule is for
    assert row["ratio"] <= 1.10, row
    assert row["converged"] and not row["implausible"], row


def test_a_planned_design_changes_the_training_poses_only(monkeypatch):
    """bench_zoo --design planned: the training readings are the planner's (D-optimal for the
    full model), while the truth, the validation poses and their noise are the random
    design's, so the two designs' held-out figures compare on the same data."""
    monkeypatch.setattr(zoo, "PLAN_CANDIDATES", 300)
    cap, calibrate = {}, zoo.kp.calibrate

    def keep(robot, train, **kw):
        cap.setdefault("train", []).append(train.q.copy())
        cap.setdefault("val", []).append(kw["validation"].q.copy())
        return calibrate(robot, train, **kw)
    monkeypatch.setattr(zoo.kp, "calibrate", keep)
    rows = [zoo.run(zoo.Case("cmm3dof", "full", "pose", n_train=40, n_val=30, design=d), ROBOTS)
            for d in ("random", "planned")]
    assert rows[0]["floor_mm"] == rows[1]["floor_mm"]  # the same validation noise
    assert (cap["val"][0] == cap["val"][1]).all()
    robot = ROBOTS["cmm3dof"]
    planned = zoo.planned_configurations(robot, 40, {1: zoo.tip_link(robot)}, True, 0)
    assert (cap["train"][1] == planned).all() and not (cap["train"][0] == planned).all()
    assert rows[1]["ratio"] <= 1.10 and rows[1]["ratio_o"] <= 1.10, rows[1]  # (measured 1.03)
    with pytest.raises(ValueError, match="design 'grid'"):
        zoo.run(zoo.Case("cmm3dof", "full", "pose", n_train=40, n_val=30, design="grid"),
                ROBOTS)


def test_hybrid5dofs_full_model_takes_the_minimum_norm_representation(monkeypatch):
    """hybrid5dof, full model, pose marker (bench_zoo's draw 0; the truth its perturbed
    description, closed by plain Pinocchio constraints): held at nominal, the dropped
    parameters' effects were carried by kept ones at 70x the truth's size, and the curvature
    there left 1.14x the floor in orientation; the minimum-norm share fits the training poses
    better (32 chi-square) and predicts the validation poses at 1.08x."""
    cap = _keeping_results(monkeypatch)
    row = zoo.run(zoo.Case("hybrid5dof", "full", "pose"), ROBOTS)
    fit = cap["res"].fit
    assert fit.representation == "minimum-norm" and fit.representation_gain > 10, row
    assert row["ratio"] <= 1.10 and row["ratio_o"] <= 1.10, row
    assert row["converged"] and not row["implausible"], row
    shares = fit.x[~fit.identifiability.free]
    assert np.count_nonzero(shares) > 0
    values = cap["res"].to_dict()  # (the result file's models validate it)
    assert values["identifiability"]["representation"] == "minimum-norm"
    # held at nominal instead, the same data: the bias is back
    import kincal_pin.fit as fit_module
    monkeypatch.setattr(fit_module, "MIN_GAIN", np.inf)
    base = zoo.run(zoo.Case("hybrid5dof", "full", "pose"), ROBOTS)
    assert cap["res"].fit.representation == "base"
    assert base["ratio_o"] > 1.10 and base["ratio_o"] > row["ratio_o"] + 0.03, (base, row)
