"""The robot zoo, reduced (benchmarks/bench_zoo.py has the whole table): every fixed-base arm
example-robot-data ships, robots/'s serial arm and its PUS platform, calibrated with the
default model choice, must predict poses it never saw within 1.10x the noise floor. The truth
is written with plain Pinocchio (every joint placement times exp6 of 1 mm / 0.1 deg), or for
the platform as its perturbed description (every joint origin and loop frame), not with
kincal_pin's error models; the floor is the noise actually drawn on the validation poses.

hybrid5dof is not here: its full-model fit reaches the noise on the training poses (reduced
chi-square 1.01) but predicts new ones at 1.08x / 1.21x the floor (pose marker / three
position markers) where a correctly specified fit expects 1.05x / 1.04x, and its auto run
takes minutes; bench_zoo.py reports it, and the closing note of issue 20 says it is open. Its
worst case is here for what the result says about it."""

import sys
import warnings

import pytest
from conftest import ROOT

sys.path.insert(0, str(ROOT / "benchmarks"))
import bench_zoo as zoo

ROBOTS: dict = {}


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
    """hybrid5dof, full model, three position markers (bench_zoo's draw 0): 1.21x the floor,
    and the result says why: one held-out pose where the model's own uncertainty is 2.0
    noise sigmas (no training pose above 1.20, even left out of the fit), named by its row."""
    cap, calibrate = {}, zoo.kp.calibrate

    def keep(robot, train, **kw):
        cap["res"] = res = calibrate(robot, train, **kw)
        return res
    monkeypatch.setattr(zoo.kp, "calibrate", keep)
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
