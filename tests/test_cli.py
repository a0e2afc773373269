"""The kincal command end to end: simulate, calibrate, export, JSON; readable help."""

import json
import subprocess
import sys

import pinocchio as pin
import pytest

from kincal_pin.cli import main


def test_help_is_readable(capsys):
    for argv in (["--help"], ["calibrate", "--help"], ["simulate", "--help"], ["demo", "--help"]):
        with pytest.raises(SystemExit) as e:
            main(argv)
        assert e.value.code == 0
    out = capsys.readouterr().out
    assert "--marker K=LINK" in out and "[rad]" in out and "--export-urdf" in out


def test_simulate_then_calibrate(tmp_path, capsys):
    train, val, truth = tmp_path / "t.csv", tmp_path / "v.csv", tmp_path / "truth.json"
    assert main(["simulate", "ur10", "-n", "60", "--marker", "1=tool0", "-o", str(train),
                 "--validation-output", str(val), "--n-validation", "40", "--truth", str(truth)]) == 0
    out_urdf, out_json = tmp_path / "cal.urdf", tmp_path / "res.json"
    assert main(["calibrate", "ur10", str(train), "--marker", "1=tool0", "--validate", str(val),
                 "--params", "full", "--export-urdf", str(out_urdf), "--json", str(out_json),
                 "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "validation calibrated" in text
    d = json.loads(out_json.read_text())
    assert d["params"] == "full" and d["identifiability"]["rank"] == 30
    assert d["metrics"]["calibrated"]["validation"]["position_m"]["norm"]["rms"] < 2e-4
    assert len(d["base_in_sensor"]["matrix"]) == 4
    pin.buildModelFromUrdf(str(out_urdf))
    # a second run refuses to overwrite
    assert main(["calibrate", "ur10", str(train), "--marker", "1=tool0", "--params", "frames",
                 "--json", str(out_json), "--quiet"]) == 2
    assert "exists; pass overwrite=True (CLI: --overwrite)" in capsys.readouterr().err


def test_bad_input_exits_2_with_message(tmp_path, capsys):
    bad = tmp_path / "b.csv"
    bad.write_text("x1,y1,z1,joint1,joint2,joint3\n0,0,0,0,zero,0\n")
    assert main(["calibrate", "cmm3dof", str(bad), "--marker", "1=tip"]) == 2
    err = capsys.readouterr().err
    assert "b.csv, row 2, column 'joint2': 'zero' is not a number" in err
    assert main(["calibrate", "cmm3dof", str(bad), "--marker", "1tip"]) == 2
    assert "expected K=LINK" in capsys.readouterr().err


def test_console_script_installed():
    r = subprocess.run([sys.executable, "-P", "-m", "kincal_pin.cli", "robots"], capture_output=True, text=True)
    assert r.returncode == 0 and "cmm3dof" in r.stdout


def test_report_states_the_total_work(tmp_path, capsys):
    """Not just the final fit's evaluations: every fit, fold and figure of the calibration."""
    import kincal_pin as kp
    from kincal_pin.problem import Problem
    robot = kp.load_robot("cmm3dof")
    sim = kp.simulate(robot, 15, {1: "tip"}, orientation=False, seed=0)
    before = Problem.evaluations
    res = kp.calibrate(robot, sim.measurements, params="auto")
    total = Problem.evaluations - before
    assert res.totals["residual_evaluations"] == total > 10 * res.fit.solution.nfev
    assert f"the whole calibration: {total} residual evaluations" in res.report()
    assert res.to_dict()["solver"]["total_residual_evaluations"] == total


def test_known_base_from_the_command_line(tmp_path):
    train, truth, out = tmp_path / "t.csv", tmp_path / "truth.json", tmp_path / "r.json"
    assert main(["simulate", "cmm3dof", "-n", "20", "--marker", "1=tip", "--position-only",
                 "-o", str(train), "--truth", str(truth)]) == 0
    t = json.loads(truth.read_text())
    base = t["base_in_sensor"]["xyz_m"] + t["base_in_sensor"]["rpy_rad"]
    assert main(["calibrate", "cmm3dof", str(train), "--marker", "1=tip", "--params", "frames",
                 "--base", ",".join(repr(v) for v in base), "--json", str(out), "--quiet"]) == 0
    d = json.loads(out.read_text())
    import numpy as np
    assert np.allclose(d["base_in_sensor"]["matrix"], t["base_in_sensor"]["matrix"], atol=1e-12)
    assert not any(p["identifiable"] for p in d["parameters"] if p["name"].startswith("base."))
