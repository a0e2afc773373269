"""The kincal command end to end: simulate, calibrate, export, JSON; readable help."""

import json
import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest

import kincal_pin as kp
from kincal_pin.cli import main


def test_help_is_readable(capsys):
    for argv in (["--help"], ["calibrate", "--help"], ["simulate", "--help"], ["demo", "--help"]):
        with pytest.raises(SystemExit) as e:
            main(argv)
        assert e.value.code == 0
    out = capsys.readouterr().out
    assert "--marker K=LINK" in out and "[rad]" in out and "--export-urdf" in out


def test_a_bad_option_is_one_error_line_without_the_usage_block(capsys):
    for argv, culprit in ((["calibrate", "ur10", "x.csv", "--payload-kg", "-2"], "--payload-kg"),
                          (["simulate", "ur10", "-n", "many"], "-n"), (["bogus"], "bogus")):
        with pytest.raises(SystemExit) as e:
            main(argv)
        assert e.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("kincal: error:"), err
        assert culprit in err[0] and "--help)" in err[0], err


def test_simulate_then_calibrate(tmp_path, capsys):
    train, val, truth = tmp_path / "t.csv", tmp_path / "v.csv", tmp_path / "truth.json"
    assert main(["simulate", "ur10", "-n", "60", "--marker", "1=tool0", "-o", str(train),
                 "--validation-output", str(val), "--n-validation", "40", "--truth",
                 str(truth)]) == 0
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
    r = subprocess.run([sys.executable, "-P", "-m", "kincal_pin.cli", "robots"],
                       capture_output=True, text=True)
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


def test_calibrate_limits_the_blas_pool_during_the_job_and_restores_it(monkeypatch):
    """blas_threads=1 (the default): the BLAS pool has one thread while the fits run, its own
    size again afterwards; the result is the one of an unlimited pool."""
    from threadpoolctl import threadpool_info

    cal = sys.modules["kincal_pin.calibrate"]  # the module (the package exports the function)
    robot = kp.load_robot("ur10")
    sim = kp.simulate(robot, 12, {1: "tool0"}, seed=3)
    before = [i["num_threads"] for i in threadpool_info()]
    seen = []
    real_fit = cal.fit

    def spy(*a, **k):
        seen.append(max(i["num_threads"] for i in threadpool_info()))
        return real_fit(*a, **k)
    monkeypatch.setattr(cal, "fit", spy)
    a = kp.calibrate(robot, sim.measurements, params="full")
    assert seen and set(seen) == {1}
    assert [i["num_threads"] for i in threadpool_info()] == before
    seen.clear()
    b = kp.calibrate(robot, sim.measurements, params="full", blas_threads=None)
    assert seen and max(seen) == max(before)
    assert np.allclose(a.fit.x, b.fit.x, rtol=1e-7, atol=1e-12)


def test_demo_prints_the_exports_notes(tmp_path, capsys):
    """A marker on a joint's frame is exported on the joint's child link, with a note: the
    demo prints it as calibrate does (it wrote the URDF silently before)."""
    assert main(["demo", "--robot", "ur10", "--link", "wrist_3_joint", "-n", "20",
                 "--out", str(tmp_path)]) == 0
    err = capsys.readouterr().err
    assert "note:" in err and "wrist_3_joint" in err.split("note:", 1)[1]


def test_version_is_the_package_version(capsys):
    import kincal_pin
    from kincal_pin.cli import main
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"kincal {kincal_pin.__version__}"
