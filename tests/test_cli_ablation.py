"""kincal calibrate for a study's reruns: parameter subsets by name or glob (--params NAMES,
--only, --exclude) and registered frames fixed to given values (--known-frames, a global
optimizer's run). The truth is a perturbed URDF measured by plain Pinocchio (tests/oracle.py)
with a base placement chosen here and written by hand into the frames file."""

import json

import numpy as np
import pinocchio as pin
import pytest

import kincal_pin as kp
from kincal_pin.cli import main

NOISE = (20e-6, np.deg2rad(0.005))
B = pin.SE3(pin.rpy.rpyToMatrix(0.1, -0.2, 0.3), np.array([1.0, 0.2, -0.3]))


@pytest.fixture(scope="module")
def ur10_data(tmp_path_factory):
    """A perturbed UR10 (every joint origin, 0.3 mm / 0.03 deg) measured at tool0 through B."""
    from oracle import perturbed_urdf, write_pose_csv
    d = tmp_path_factory.mktemp("ur10")
    nominal = kp.load_robot("ur10")
    rng = np.random.default_rng(21)
    (d / "true.urdf").write_text(perturbed_urdf(nominal.urdf_xml, rng, mm=0.3, deg=0.03))
    model = pin.buildModelFromXML((d / "true.urdf").read_text())
    data = model.createData()
    fid = model.getFrameId("tool0")
    names = [model.names[j] for j in range(1, model.njoints)]
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    q = rng.uniform(np.maximum(lo, -np.pi), np.minimum(hi, np.pi), (70, model.nq))
    for split, rows in (("train", q[:40]), ("val", q[40:])):
        P, R = [], []
        for qi in rows:
            pin.framesForwardKinematics(model, data, qi)
            T = B * data.oMf[fid]
            P.append(T.translation + rng.normal(0, NOISE[0], 3))
            R.append(T.rotation @ pin.exp3(rng.normal(0, NOISE[1], 3)))
        write_pose_csv(d / f"{split}.csv", names, rows, P, R)
    rpy = np.rad2deg(pin.rpy.matrixToRpy(B.rotation))
    (d / "frames.yaml").write_text(
        "# registered by hand: the base the data were measured through\n"
        f"base:\n  xyz_m: [{', '.join(repr(float(v)) for v in B.translation)}]\n"
        f"  rpy_deg: [{', '.join(repr(float(v)) for v in rpy)}]\n")
    return d


def _run(d, *extra, out="r.json"):
    argv = ["calibrate", "ur10", str(d / "train.csv"), "--marker", "1=tool0", "--validate",
            str(d / "val.csv"), "--json", str(d / out), "--quiet", "--overwrite", *extra]
    return main(argv), (json.loads((d / out).read_text()) if (d / out).exists() else None)


def test_registered_frames_stay_fixed_in_a_global_optimizers_run(ur10_data, capsys):
    d = ur10_data
    code, r = _run(d, "--params", "full", "--known-frames", str(d / "frames.yaml"),
                   "--solver", "pso", "--population", "20", "--generations", "15")
    assert code == 0
    # the frames are the file's, to round-off: neither the swarm nor LM moved them
    assert np.abs(np.array(r["base_in_sensor"]["matrix"]) - B.homogeneous).max() < 1e-12
    # (the marker is not registered: the truth's fixed joints after the wrist moved it)
    assert not any(p["identifiable"] for p in r["parameters"] if p["name"].startswith("base."))
    assert all(p["identifiable"] for p in r["parameters"] if p["name"].startswith("marker1."))
    assert any("registered frames" in n and "base" in n for n in r["notes"])
    v = r["metrics"]["calibrated"]["validation"]["position_m"]["norm"]["rms"]
    before = r["metrics"]["nominal"]["validation"]["position_m"]["norm"]["rms"]
    assert before > 10 * v and v < 2.0 * NOISE[0] * np.sqrt(3), (before, v)
    # a frame given twice, a marker the data do not have: one error line each
    bad = d / "frames2.yaml"
    bad.write_text("markers:\n  2: {xyz_m: [0, 0, 0]}\n")
    for extra, culprit in ((("--base", "0,0,0,0,0,0", "--known-frames", str(d / "frames.yaml")),
                            "--base"), (("--known-frames", str(bad)), "marker 2")):
        code, _ = _run(d, "--params", "full", *extra, out="never.json")
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1 and err[0].startswith("kincal: error:"), err
        assert culprit in err[0]
        assert not (d / "never.json").exists()


def test_frames_file_refuses_bad_entries_by_key(tmp_path):
    from kincal_pin.io.frames_file import FramesFileError, read_frames
    for text, culprit in (("base: {xyz_m: [1, 2]}\n", "base.xyz_m"),
                          ("base: {xyz: [1, 2, 3]}\n", r"unknown key\(s\) xyz"),
                          ("markers: {one: {}}\n", "'one' is not a marker number"),
                          ("base: {matrix: [[1, 0, 0, 0], [0, 2, 0, 0], [0, 0, 1, 0], "
                           "[0, 0, 0, 1]]}\n", "not a rotation"),
                          ("base: {rpy_rad: [0, 0, 0], rpy_deg: [0, 0, 0]}\n", "not both"),
                          ("other: 1\n", "no frames"), ("base: !!python/object:os.system {}\n",
                                                        "frames.yaml")):
        (tmp_path / "frames.yaml").write_text(text)
        with pytest.raises(FramesFileError, match=culprit):
            read_frames(tmp_path / "frames.yaml")
    (tmp_path / "frames.yaml").write_text("base: {xyz_m: [1, 2, 3], rpy_deg: [90, 0, 0]}\n")
    f = read_frames(tmp_path / "frames.yaml")
    assert np.allclose(f.base.rotation, [[1, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-15)


def test_parameter_subsets_by_name_and_glob(ur10_data, capsys):
    d = ur10_data
    frames = ("--known-frames", str(d / "frames.yaml"))
    code, full = _run(d, "--params", "full", *frames, out="full.json")
    assert code == 0
    code, r = _run(d, "--params", "full", "--only", "shoulder*,elbow*", "--exclude", "*.rz",
                   *frames)
    assert code == 0
    est = {p["name"] for p in r["parameters"] if p["identifiable"] and p["group"] != "frames"}
    held = [p for p in r["parameters"] if p["group"] != "frames" and p["name"] not in est]
    assert est and all(n.split("_")[0] in ("shoulder", "elbow") and not n.endswith(".rz")
                       for n in est)
    assert {"shoulder_pan_joint.tx", "elbow_joint.tx"} <= est
    assert all(p["value"] == 0.0 for p in held) and len(held) == 36 - len(est)
    assert any("held at nominal" in n and "wrist_1_joint.tx" in n for n in r["notes"])
    # the ablation costs accuracy on held-out poses: the wrists' errors stay in
    rms = lambda res: res["metrics"]["calibrated"]["validation"]["position_m"]["norm"]["rms"]  # noqa: E731
    assert rms(r) > 2 * rms(full), (rms(r), rms(full))
    # names and globs as --params: the model follows from the names (offsets here)
    code, o = _run(d, "--params", "shoulder_pan_joint.offset,elbow_*", *frames, out="o.json")
    assert code == 0 and o["params"] == "offsets"
    assert {p["name"] for p in o["parameters"] if p["group"] != "frames" and p["identifiable"]} \
        == {"shoulder_pan_joint.offset", "elbow_joint.offset"}
    capsys.readouterr()
    # a glob matching nothing: one error line listing the available names, nothing written
    for extra, culprit in ((("--params", "full", "--only", "joint[1-3].*"), "'joint[1-3].*'"),
                           (("--params", "full", "--exclude", "*.rq"), "'*.rq'"),
                           (("--params", "wrist_9.*"), "'wrist_9.*'"),
                           (("--only", "elbow*"), "not auto")):
        code, _ = _run(d, *extra, out="never.json")
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1 and err[0].startswith("kincal: error:"), err
        assert culprit in err[0], err
        if culprit != "not auto":
            assert "available" in err[0] and "shoulder_pan_joint." in err[0], err
        assert not (d / "never.json").exists()
