"""The real UR10 camera data set (23 poses, copied into tests/data/real): the CLI end to end."""

import json

import numpy as np
from conftest import REAL_DATA

from kincal_pin.cli import main

CSV = REAL_DATA / "ur10_camera" / "calibration.csv"


def test_real_ur10_camera_cli(tmp_path, capsys):
    out = tmp_path / "real.json"
    assert main(["calibrate", "ur10", str(CSV), "--marker", "1=wrist_3_link", "--json", str(out),
                 "--export-urdf", str(tmp_path / "ur10_cal.urdf"), "--quiet"]) == 0
    d = json.loads(out.read_text())
    sel = d["selection"]
    assert sel["scheme"] == "leave-one-out"
    cands = {c["kind"]: c for c in sel["candidates"]}
    assert set(cands) == {"frames", "offsets", "full", "dh", "mdh", "compliant", "shrunk"}
    chosen = cands[sel["chosen"]]
    # the chosen model has the lowest held-out score of all fitted candidates
    assert chosen["score"] == min(c["score"] for c in cands.values() if c["score"] is not None)
    # and it predicts held-out poses better than registering the frames alone
    assert chosen["position_rms_m"] < cands["frames"]["position_rms_m"]
    train = d["metrics"]["calibrated"]["train"]
    print("\nLOO held-out:", {k: (round(1e3 * c["position_rms_m"], 3),
                                  round(np.rad2deg(c["orientation_rms_rad"]), 4)) for k,
                              c in cands.items()},
          "chosen", sel["chosen"], "train", 1e3 * train["position_m"]["norm"]["rms"],
          np.rad2deg(train["orientation_rad"]["norm"]["rms"]))
    # full and mdh have the same span (mdh not cross-validated again); the shrunk model, its
    # prior 3 mm / 0.3 deg chosen by the same folds, predicts the left-out poses better in
    # both position and orientation (measured 4.051 mm / 0.4222 deg against 4.098 / 0.4243)
    assert sel["chosen"] == "shrunk" and "x3 of 1 mm / 0.1 deg" in chosen["note"]
    assert cands["mdh"]["note"].startswith("same parameter span as full")
    assert chosen["position_rms_m"] < cands["full"]["position_rms_m"]
    assert chosen["orientation_rms_rad"] < cands["full"]["orientation_rms_rad"]
    assert "fewest effective parameters" in sel["rule"]
    # the full model alone reproduces FIGAROH's published figure on these data: 2.95 mm, 0.333 deg
    assert main(["calibrate", "ur10", str(CSV), "--marker", "1=wrist_3_link", "--params", "full",
                 "--json", str(tmp_path / "full.json"), "--quiet"]) == 0
    train = json.loads((tmp_path / "full.json").read_text())["metrics"]["calibrated"]["train"]
    assert abs(1e3 * train["position_m"]["norm"]["rms"] - 2.95) < 0.05
    assert abs(np.rad2deg(train["orientation_rad"]["norm"]["rms"]) - 0.333) < 0.005


def test_talos_time_series_is_cross_validated_by_acquisition_order(tmp_path):
    """TALOS rows carry a time column: the model choice holds out contiguous blocks; the
    last third by time, held out from everything, is predicted by the chosen model."""
    import kincal_pin as kp
    from kincal_pin.measurements import read_csv
    robot = kp.load_robot(REAL_DATA / "talos_left_arm" / "talos_full_v2.urdf")
    m = read_csv(REAL_DATA / "talos_left_arm" / "talos_left_arm_02_10_contact.csv",
                 {1: "gripper_left_base_link"}, robot.joint_names)
    assert m.ordered and any("time series" in n for n in m.notes)
    n = len(m)
    cut = int(round(2 * n / 3))
    train, held = m.subset(np.arange(cut)), m.subset(np.arange(cut, n))
    res = kp.calibrate(robot, train, validation=held)
    assert res.selection.scheme.startswith("5-fold cross-validation by acquisition order")
    got = {s.kind: s for s in res.selection.scores}
    assert got["dh"].note.startswith("same parameter span as full")
    assert got["mdh"].note.startswith("same parameter span as full")
    held_rms = res.metrics["calibrated"].validation["position_m"]["norm"]["rms"]
    frames = res.metrics["frames"].validation["position_m"]["norm"]["rms"]
    assert held_rms < 0.2 * frames
    # the compliant humanoid: the folds (weights re-estimated in each, as in the final fit)
    # choose joint compliance, and no single candidate predicts the last third better
    # (measured: compliant 0.887, full 0.914, dh 0.914, mdh 0.920, shrunk 1.12, offsets 3.15 mm)
    assert res.params == "compliant"
    alone, cost = {}, {}
    for kind in ("offsets", "full", "dh", "mdh", "shrunk"):
        # (shrunk with the prior width the folds chose for it: 10 mm / 1 deg)
        r = kp.calibrate(robot, train, params=kind, validation=held,
                         prior=res.selection.shrunk_prior)
        alone[kind] = r.metrics["calibrated"].validation["position_m"]["norm"]["rms"]
        cost[kind] = r.fit.solution.cost
    # full, dh and mdh span the same space: their fits reach the same optimum (the arm's
    # Jacobian has condition 9e4; LM's crawl stopped them 0.6-2 % of the cost apart, and 0.05 mm
    # apart held out, before the dogleg took over there)
    assert abs(cost["dh"] / cost["full"] - 1) < 1e-6 and abs(cost["mdh"] / cost["full"] - 1) < 1e-3
    print("TALOS last third: auto", res.params, 1e3 * held_rms, "mm; alone",
          {k: round(1e3 * v, 4) for k, v in alone.items()}, "frames-only", 1e3 * frames)
    assert all(held_rms <= v for v in alone.values())
