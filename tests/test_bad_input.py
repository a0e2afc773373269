"""A sweep of bad input through the ``kincal`` command: every case ends in exactly one
``kincal: error:`` line naming the culprit, exit status 2, no traceback, and no input file
changed (hashes before and after). Every file is written by the test."""

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

import kincal_pin as kp
from kincal_pin.cli import main

TWO = """<robot name="two">
  <link name="base"/><link name="l1"/><link name="tip"/>
  <joint name="joint1" type="revolute"><parent link="base"/><child link="l1"/>
    <axis xyz="0 0 1"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="joint2" type="revolute"><parent link="l1"/><child link="tip"/>
    <origin xyz="0.3 0 0"/><axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
</robot>"""  # noqa: E501 (description text: one element a line)


def _variant(old, new):
    assert old in TWO
    return TWO.replace(old, new)


URDFS = {
    "malformed.urdf": TWO[:-20],
    "unknown_link.urdf": _variant('<child link="tip"/>', '<child link="tipp"/>'),
    "no_limits.urdf": _variant('<limit lower="-2" upper="2" effort="1" velocity="1"/></joint>\n  '
                               '<joint',
                               '</joint>\n  <joint'),
    "reversed.urdf": _variant('<origin xyz="0.3 0 0"/><axis xyz="0 1 0"/><limit lower="-2" '
                              'upper="2"',
                              '<origin xyz="0.3 0 0"/><axis xyz="0 1 0"/><limit lower="2" '
                              'upper="-2"'),
    "zero_axis.urdf": _variant('<axis xyz="0 1 0"/>', '<axis xyz="0 0 0"/>'),
    "two_parents.urdf": _variant('<parent link="l1"/><child link="tip"/>',
                                 '<parent link="l1"/><child link="l1"/>'),
    "dup_joint.urdf": _variant('name="joint2"', 'name="joint1"'),
    "bad_origin.urdf": _variant('xyz="0.3 0 0"', 'xyz="0.3 0"'),
    "not_robot.urdf": "<model/>",
    "floating.urdf": _variant('type="revolute"><parent link="l1"/>',
                              'type="floating"><parent link="l1"/>'),
    "binary.urdf": "\x00\x01\x02",
    "mesh_dir.urdf": _variant('<link name="l1"/>', '<link name="l1"><visual><geometry><mesh '
                              'filename="meshdir"/></geometry></visual></link>'),
}
XACROS = {
    "eval.urdf.xacro": '<robot name="e" xmlns:xacro="http://www.ros.org/wiki/xacro"><link '
                       'name="$(eval __import__(\'os\').getcwd())"/></robot>',
    "include_out.urdf.xacro": '<robot name="e" '
                              'xmlns:xacro="http://www.ros.org/wiki/xacro"><xacro:include '
                              'filename="../outside.xacro"/><link name="a"/></robot>',
    "find.urdf.xacro": '<robot name="e" '
                       'xmlns:xacro="http://www.ros.org/wiki/xacro"><xacro:include '
                       'filename="$(find nopkg)/a.xacro"/></robot>',
}
YAMLS = {
    "yaml_notlist": "closed_loop: 5\ntype: [6d]\nname_mot: [joint1]\n",
    "yaml_mot": "closed_loop: [[base, tip]]\ntype: [3d]\nname_mot: 7\n",
    "yaml_syntax": "closed_loop: [[base, tip]\n",
    "yaml_type": "closed_loop: [[base, tip]]\ntype: [9d]\nname_mot: [joint1]\n",
}


@pytest.fixture(scope="module")
def d(tmp_path_factory):
    root = tmp_path_factory.mktemp("inputs")
    rob = root / "robot"
    rob.mkdir()
    (rob / "two.urdf").write_text(TWO)
    for name, text in {**URDFS, **XACROS}.items():
        (rob / name).write_text(text)
    (rob / "meshdir").mkdir()
    (root / "outside.xacro").write_text('<robot xmlns:xacro="http://www.ros.org/wiki/xacro"/>')
    for name, text in YAMLS.items():
        (root / name).mkdir()
        (root / name / "two.urdf").write_text(TWO)
        (root / name / "robot.yaml").write_text(text)
    shutil.copy(kp.registry.robot_path("cmm3dof"), rob / "cmm3dof.urdf.xacro")
    robot = kp.load_robot("cmm3dof")
    sim = kp.simulate(robot, 15, {1: "tip"}, orientation=False, seed=0)
    good = kp.write_csv(sim.measurements, root / "data.csv")
    lines = good.read_text().splitlines()
    header, rows = lines[0], lines[1:]

    def csv(name, head=header, body=rows, text=None):
        (root / name).write_text(text if text is not None else "\n".join([head] + body) + "\n")

    def cell(i, j, v):
        b = list(rows)
        c = b[i].split(",")
        c[j] = v
        b[i] = ",".join(c)
        return b

    csv("empty.csv", text="")
    csv("header_only.csv", body=[])
    csv("nonnum.csv", body=cell(2, 4, "abc"))
    csv("nan.csv", body=cell(3, 0, "nan"))
    csv("inf.csv", body=cell(3, 1, "-inf"))
    csv("ragged.csv", body=[rows[0], rows[1] + ",1.0"] + rows[2:])
    csv("dupcol.csv", head=header.replace("joint3", "joint2"))
    csv("x01.csv", head=header.replace("x1", "x01"))
    csv("underscore.csv", body=cell(1, 3, "1_0"))
    csv("arabic.csv", body=cell(1, 3, "\u0661"))
    csv("unknown_joint.csv", head=header.replace("joint3", "joint9"))
    csv("extra_marker.csv", head=header + ",x2,y2,z2", body=[r + ",0,0,0" for r in rows])
    csv("partial_phi.csv", head=header + ",phix1", body=[r + ",0.1" for r in rows])
    csv("two_rows.csv", body=rows[:2])
    csv("one_row.csv", body=rows[:1])
    csv("empty_cell.csv", body=cell(5, 2, ""))
    (root / "latin1.csv").write_bytes((header + "\n" + rows[0] + ",\xe9\n").encode("latin-1"))
    (root / "binary.csv").write_bytes(b"\x00\xff\x00\x12" * 10)
    (root / "folder.csv").mkdir()

    res = kp.calibrate(robot, sim.measurements, params="offsets")
    res.to_json(root / "result.json")
    base = json.loads((root / "result.json").read_text())

    def result(name, edit):
        dd = json.loads(json.dumps(base))
        edit(dd)
        (root / name).write_text(json.dumps(dd))

    (root / "notjson.json").write_text("{ not json")
    (root / "bin.json").write_bytes(b"\xff\xfe\x00")
    result("empty.json", lambda x: x.clear())
    result("version.json", lambda x: x.update(schema_version=99))
    result("params_type.json", lambda x: x.update(parameters={"a": 1}))
    result("rotation.json", lambda x: x["base_in_sensor"]["matrix"][0].__setitem__(0, 5.0))
    result("q_ragged.json", lambda x: x["data"]["train"]["q_rad"][3].pop())
    result("sigma.json", lambda x: x["sigmas"].update(position_m=-1.0))
    result("metrics.json", lambda x: x["metrics"]["calibrated"]["train"]["position_m"].pop("norm"))
    result("markers.json", lambda x: x["marker_on_link"].update({"7": x["marker_on_link"]["1"]}))
    result("per_pose.json", lambda x: x["metrics"]["nominal"]["train_per_pose"]["position_m"].pop())
    result("param_name.json", lambda x: x["parameters"][0].update(name="joint9.offset"))
    (root / "data_copy.csv").write_text(good.read_text())
    return root


def _hashes(root: Path) -> dict:
    return {p: hashlib.sha256(p.read_bytes()).hexdigest()
            for p in root.rglob("*") if p.is_file()}


CAL = ["calibrate", "{d}/robot/cmm3dof.urdf.xacro", "{d}/data.csv", "--marker", "1=tip", "--quiet",
       "--params", "frames"]


def _cal_data(name):
    return ["calibrate", "cmm3dof", f"{{d}}/{name}", "--marker", "1=tip", "--quiet", "--params",
            "frames"]


def _cal_robot(name, marker="tip"):
    return ["calibrate", f"{{d}}/robot/{name}", "{d}/data.csv", "--marker", f"1={marker}",
            "--quiet"]


CASES = [
    # --- CSV
    ("csv empty", _cal_data("empty.csv"), "empty.csv: empty file"),
    ("csv header only", _cal_data("header_only.csv"), "no data rows"),
    ("csv non-number", _cal_data("nonnum.csv"), "row 4, column"),
    ("csv nan", _cal_data("nan.csv"), "row 5, column 'x1': 'nan' is not a finite number"),
    ("csv inf", _cal_data("inf.csv"), "column 'y1': '-inf' is not a finite number"),
    ("csv ragged", _cal_data("ragged.csv"), "row 3: 7 cells for 6 header columns"),
    ("csv duplicate column", _cal_data("dupcol.csv"), "column 'joint2' appears twice"),
    ("csv x01", _cal_data("x01.csv"), "column 'x01'"),
    ("csv 1_0", _cal_data("underscore.csv"), "row 3, column 'joint1': '1_0' is not a number"),
    ("csv arabic digit", _cal_data("arabic.csv"), "row 3, column 'joint1'"),
    ("csv unknown joint", _cal_data("unknown_joint.csv"), "unknown joint 'joint9'"),
    ("csv marker without link", _cal_data("extra_marker.csv"), "marker 2 has columns but no link"),
    ("csv link without columns", _cal_data("data.csv")[:-2] + ["--marker", "2=tip"],
     "marker 2 was given a link but the file has no x2"),
    ("csv partial orientation", _cal_data("partial_phi.csv"),
     "orientation needs phix1, phiy1, phiz1"),
    ("csv two rows", _cal_data("two_rows.csv"), "2 measurement rows"),
    ("csv one row", _cal_data("one_row.csv"), "1 measurement rows"),
    ("csv empty cell", _cal_data("empty_cell.csv"),
     "row 7, column 'z1': an empty cell is not a number"),
    ("csv latin-1", _cal_data("latin1.csv"), "latin1.csv: not a UTF-8 text file"),
    ("csv binary", _cal_data("binary.csv"), "binary.csv: not"),
    ("csv missing", _cal_data("nope.csv"), "nope.csv: cannot read"),
    ("csv folder", _cal_data("folder.csv"), "folder.csv: is a folder"),
    ("validation csv bad", CAL + ["--validate", "{d}/nan.csv"], "nan.csv, row 5"),
    # --- URDF / xacro
    ("urdf malformed", _cal_robot("malformed.urdf"), "malformed.urdf"),
    ("urdf unknown link", _cal_robot("unknown_link.urdf"), "'tipp' is not a <link>"),
    ("urdf no limits", _cal_robot("no_limits.urdf"), "revolute joint 'joint1' needs <limit"),
    ("urdf reversed limits", _cal_robot("reversed.urdf"),
     "joint 'joint2': <limit lower=2 upper=-2> is reversed"),
    ("urdf zero axis", _cal_robot("zero_axis.urdf"), "joint 'joint2': <axis xyz='0 0 0'> is zero"),
    ("urdf two parents", _cal_robot("two_parents.urdf"), "link 'l1' is the child of two joints"),
    ("urdf duplicate joint", _cal_robot("dup_joint.urdf"), "joint 'joint1' defined twice"),
    ("urdf bad origin", _cal_robot("bad_origin.urdf"), "needs three numbers"),
    ("urdf not robot", _cal_robot("not_robot.urdf"), "root element is <model>"),
    ("urdf floating joint", _cal_robot("floating.urdf"), "several degrees of freedom"),
    ("urdf binary", _cal_robot("binary.urdf"), "binary.urdf"),
    ("xacro eval", _cal_robot("eval.urdf.xacro"), "refused"),
    ("xacro include outside", _cal_robot("include_out.urdf.xacro"), "outside the robot's folders"),
    ("xacro find", _cal_robot("find.urdf.xacro"), "$(find nopkg)"),
    ("xacro misspelled arg", CAL + ["--xacro-arg", "a4=0.2"], "xacro argument(s) a4 not declared"),
    ("mesh is a folder", ["view", "{d}/robot/mesh_dir.urdf", "--actuated", "0.1", "--static",
                          "{t}/s.html"], "1 value(s) for the 2 joints"),
    ("robot unknown name", ["calibrate", "ur99", "{d}/data.csv", "--marker", "1=tip"],
     "ur99: unknown robot"),
    ("robot missing file", _cal_robot("nope.urdf"), "nope.urdf: file not found"),
    ("unknown marker link", CAL[:4] + ["1=tipp"] + CAL[5:], "unknown link or frame 'tipp'"),
    ("negative payload", CAL + ["--payload-kg", "-2"], "--payload-kg: '-2': must be >= 0"),
    # --- loop sidecar
    *[(f"yaml {n}", ["calibrate", f"{{d}}/{n}/two.urdf", "{d}/data.csv", "--marker", "1=tip"],
       f"{n}/robot.yaml") for n in YAMLS],
    # --- result files
    *[(f"result {n}", ["report", f"{{d}}/{n}", "-o", "{t}/r.html"], f"{n}: ")
      for n in ("nope.json", "notjson.json", "bin.json", "empty.json")],
    ("result version", ["report", "{d}/version.json", "-o", "{t}/r.html"], "schema_version 99"),
    ("result parameters type", ["report", "{d}/params_type.json", "-o", "{t}/r.html"],
     "key 'parameters'"),
    ("result rotation", ["report", "{d}/rotation.json", "-o", "{t}/r.html"],
     "key 'base_in_sensor.matrix'"),
    ("result q ragged", ["report", "{d}/q_ragged.json", "-o", "{t}/r.html"],
     "key 'data.train.q_rad'"),
    ("result sigma", ["report", "{d}/sigma.json", "-o", "{t}/r.html"], "key 'sigmas.position_m'"),
    ("result metrics", ["report", "{d}/metrics.json", "-o", "{t}/r.html"],
     "metrics.calibrated.train.position_m.norm"),
    ("result markers", ["report", "{d}/markers.json", "-o", "{t}/r.html"], "key 'marker_on_link'"),
    ("result per pose", ["report", "{d}/per_pose.json", "-o", "{t}/r.html"],
     "nominal.train_per_pose.position_m"),
    ("result parameter name", ["view", "{d}/param_name.json", "--static", "{t}/s.html"],
     "'joint9.offset' is not a parameter"),
    # --- arguments
    ("arg marker syntax", CAL[:4] + ["1tip"] + CAL[5:], "expected K=LINK"),
    ("arg marker repeated", CAL + ["--marker", "1=link3"], "marker 1 was already given"),
    ("arg folds 0", CAL + ["--folds", "1"], "--folds"),
    ("arg sigma 0", CAL + ["--sigma-position", "0"], "--sigma-position"),
    ("arg sigma negative", CAL + ["--sigma-position", "-1e-3"], "--sigma-position"),
    ("arg sigma nan", CAL + ["--sigma-orientation", "nan"], "--sigma-orientation"),
    ("arg simulate n 0", ["simulate", "cmm3dof", "-n", "0", "-o", "{t}/s.csv"], "argument -n"),
    ("arg pose out of range",
     ["view", "{d}/result.json", "--pose", "999", "--static", "{t}/s.html"], "--pose 999"),
    ("arg split without validation",
     ["view", "{d}/result.json", "--split", "validation", "--static", "{t}/s.html"],
     "no 'validation' data"),
    ("arg actuated not numbers",
     ["view", "hybrid5dof", "--actuated", "a,b", "--static", "{t}/s.html"],
     "--actuated 'a,b'"),
    ("arg actuated count",
     ["view", "hybrid5dof", "--actuated", "0.1,0.2", "--static", "{t}/s.html"],
     "2 value(s) for the 5 actuated joints"),
    ("arg params", CAL[:-1] + ["bogus"], "--params"),
    ("arg command", ["calibrat"], "invalid choice"),
    ("arg xacro-arg syntax", CAL + ["--xacro-arg", "a3"], "expected NAME=VALUE"),
    ("arg base", CAL + ["--base", "1,2,3"], "--base '1,2,3': expected 6 numbers"),
    ("arg marker-pose", CAL + ["--marker-pose", "2=0,0,0"], "for a marker K given with --marker"),
    # --- planning
    ("plan box", ["plan", "cmm3dof", "--marker", "1=tip", "-o", "{t}/p.csv", "--box", "0,0,1"],
     "--box '0,0,1': expected 6 numbers"),
    ("plan cone", ["plan", "cmm3dof", "--marker", "1=tip", "-o", "{t}/p.csv", "--cone", "a"],
     "--cone 'a': expected 7 or 8 numbers"),
    ("plan too many", ["plan", "cmm3dof", "--marker", "1=tip", "-o", "{t}/p.csv", "-n", "50",
                       "--candidates", "20"], "cannot plan 50 poses from 20 candidates"),
    ("plan candidates csv", ["plan", "cmm3dof", "--marker", "1=tip", "-o", "{t}/p.csv",
                             "--candidates-csv", "{d}/unknown_joint.csv"],
     "missing joint column(s) joint3"),
    ("plan too few poses",
     ["plan", "hybrid5dof", "--marker", "1=tool", "-o", "{t}/p.csv", "-n", "3",
                            "--candidates", "30"], "3 poses give 18 equations"),
    ("closed-loop other robot's data",
     ["calibrate", "hybrid5dof", "{d}/data.csv", "--marker", "1=tool",
                                        "--params", "full"], "unknown joint 'joint1'"),
    ("plan over input", ["plan", "cmm3dof", "--marker", "1=tip", "-o", "{d}/data_copy.csv",
                         "--candidates-csv", "{d}/data_copy.csv", "--overwrite"], "is an input"),
    # --- outputs that would destroy an input or are not files
    ("out json over csv", CAL + ["--json", "{d}/data.csv", "--overwrite"],
     "is an input of this run"),
    ("out urdf over csv", CAL + ["--export-urdf", "{d}/data.csv", "--overwrite"], "is an input"),
    ("out urdf over xacro", CAL + ["--export-urdf", "{d}/robot/cmm3dof.urdf.xacro", "--overwrite"],
     "is an input"),
    ("out simulate over robot", ["simulate", "{d}/robot/two.urdf", "--marker", "1=tip", "-o",
                                 "{d}/robot/two.urdf", "--overwrite"], "is an input"),
    ("out same twice",
     ["simulate", "cmm3dof", "-o", "{t}/x.csv", "--validation-output", "{t}/x.csv"],
     "given as both -o and --validation-output"),
    ("out device", CAL + ["--json", "/dev/null", "--overwrite"], "not a regular file"),
    ("out folder", CAL + ["--json", "{t}"], "is a folder"),
    ("out exists", CAL + ["--json", "{d}/data_copy.csv"], "exists"),
    ("out report over result",
     ["report", "{d}/result.json", "-o", "{d}/result.json", "--overwrite"], "is an input"),
    ("out static over result",
     ["view", "{d}/result.json", "--static", "{d}/result.json", "--overwrite"], "is an input"),
    ("out parent is a file", CAL + ["--json", "{d}/data_copy.csv/out.json"], "is not a folder"),
    ("out markdown same as html",
     ["report", "{d}/result.json", "-o", "{t}/r.html", "--markdown", "{t}/r.html"],
     "given as both"),
]


def test_sweep_is_large_enough():
    assert len(CASES) >= 60
    assert len({c[0] for c in CASES}) == len(CASES)


@pytest.mark.parametrize("name,argv,culprit", CASES, ids=[c[0] for c in CASES])
def test_bad_input_ends_in_one_error_line(d, tmp_path, capsys, name, argv, culprit):
    before = _hashes(d)
    args = [a.replace("{d}", str(d)).replace("{t}", str(tmp_path)) for a in argv]
    try:
        rc = main(args)
    except SystemExit as exc:  # argparse's usage errors
        rc = exc.code
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2, err
    assert "Traceback" not in err
    errors = [ln for ln in lines if ln.startswith("kincal: error:")]
    assert len(errors) == 1 and lines[-1] == errors[0], err
    assert culprit.replace("{d}", str(d)) in errors[0], errors[0]
    assert _hashes(d) == before, "an input file changed"
    assert not list(d.rglob("*.kincal-partial-*")), "a partial file was left behind"


def test_a_mesh_that_is_a_folder_is_skipped_with_a_note(d, tmp_path):
    robot = kp.load_robot(d / "robot" / "mesh_dir.urdf")
    assert any("1 mesh file(s) not found" in n for n in robot.notes)
    assert main(["view", str(d / "robot" / "mesh_dir.urdf"), "--static",
                 str(tmp_path / "s.html")]) == 0


@pytest.mark.parametrize("sig",
                         [(-1e-3, 1e-2), (float("nan"), 1e-2), (1e-3, 0.0), (float("inf"), 1)])
def test_api_rejects_bad_sigmas_with_a_kincal_error(sig):
    robot = kp.load_robot("cmm3dof")
    sim = kp.simulate(robot, 12, {1: "tip"}, orientation=False, seed=0)
    with pytest.raises(kp.KincalError, match="sigmas must be positive and finite"):
        kp.calibrate(robot, sim.measurements, params="frames", sigmas=sig)


def test_closed_loop_data_carry_actuated_joints_only(tmp_path, capsys):
    """A passive-joint column is an error that says so; a missing actuated one too."""
    r = kp.load_robot("hybrid5dof")
    q = np.zeros((5, len(r.joint_names)))
    meas = kp.measurements.from_arrays(r.joint_names, q,
                                       {1: {"frame": "tool", "position": np.zeros((5, 3))}})
    with pytest.raises(kp.MeasurementError, match="are passive joints of the closed-loop robot"):
        meas.bind(r)
    meas = kp.measurements.from_arrays(["theta1", "theta2"], np.zeros((5, 2)),
                                       {1: {"frame": "tool", "position": np.zeros((5, 3))}})
    with pytest.raises(kp.MeasurementError, match="missing actuated joint column.*motor3"):
        meas.bind(r)

def test_a_bad_prior_is_named_not_used():
    """The shrunk model's prior through the API: two finite positive numbers, else one
    InvalidArgument naming it (a negative or zero width was accepted, a short tuple raised
    IndexError)."""
    import kincal_pin as kp
    from kincal_pin.errors import InvalidArgument
    robot = kp.load_robot("ur10")
    sim = kp.simulate(robot, 12, {1: "tool0"}, seed=0)
    for prior in [(-1e-3, 1e-3), (0.0, 1e-3), (float("nan"), 1e-3), (1e-3,), "1 mm"]:
        with pytest.raises(InvalidArgument, match="prior="):
            kp.calibrate(robot, sim.measurements, params="shrunk", prior=prior)


class _Hang(BaseException):
    """Raised by the watchdog: not an Exception, so that main() does not turn it into a line."""


def _special_inputs(d, t):
    """(name, argv, culprit) of inputs that are pipes, devices or folders: each refused
    before anything is read (a FIFO blocked forever, /dev/zero never ended)."""
    import os
    for name in ("pipe.csv", "pipe.json", "pipe.urdf", "pipe.srdf"):
        os.mkfifo(t / name)
    (t / "folder.json").mkdir()
    plan = ["plan", "cmm3dof", "--marker", "1=tip", "-n", "5", "--quiet", "-o", f"{t}/p.csv"]
    return [
        ("csv fifo", _cal_data("x")[:2] + [f"{t}/pipe.csv"] + _cal_data("x")[3:],
         f"{t}/pipe.csv: is a named pipe (FIFO), not a CSV file"),
        ("csv /dev/zero", _cal_data("x")[:2] + ["/dev/zero"] + _cal_data("x")[3:],
         "/dev/zero: is a character device, not a CSV file"),
        ("validate fifo", CAL + ["--validate", f"{t}/pipe.csv"],
         f"--validate {t}/pipe.csv: is a named pipe"),
        ("candidates fifo", plan + ["--candidates-csv", f"{t}/pipe.csv"],
         f"--candidates-csv {t}/pipe.csv: is a named pipe"),
        ("srdf fifo", plan + ["--srdf", f"{t}/pipe.srdf"],
         f"--srdf {t}/pipe.srdf: is a named pipe"),
        ("srdf /dev/zero", plan + ["--srdf", "/dev/zero"],
         "--srdf /dev/zero: is a character device"),
        ("result fifo view", ["view", f"{t}/pipe.json", "--static", f"{t}/s.html"],
         f"{t}/pipe.json: is a named pipe (FIFO), not a result file"),
        ("result fifo report", ["report", f"{t}/pipe.json", "-o", f"{t}/r.html"],
         f"{t}/pipe.json: is a named pipe (FIFO), not a result file"),
        ("result folder report", ["report", f"{t}/folder.json", "-o", f"{t}/r.html"],
         "is a folder"),
        ("robot fifo", ["simulate", f"{t}/pipe.urdf", "-o", f"{t}/s.csv"],
         f"{t}/pipe.urdf: is a named pipe (FIFO), not a robot file"),
        ("robot /dev/zero view", ["view", "/dev/zero", "--static", f"{t}/s.html"],
         "/dev/zero: is a character device, not a robot file"),
    ]


def test_inputs_that_are_pipes_devices_or_folders_end_in_one_line_quickly(d, tmp_path, capsys):
    import signal
    import time

    def hang(signum, frame):
        raise _Hang

    old = signal.signal(signal.SIGALRM, hang)
    try:
        for name, argv, culprit in _special_inputs(d, tmp_path):
            args = [a.replace("{d}", str(d)) for a in argv]
            t0 = time.perf_counter()
            signal.alarm(20)
            try:
                rc = main(args)
            except _Hang:
                pytest.fail(f"{name}: still reading after 20 s")
            finally:
                signal.alarm(0)
            err = capsys.readouterr().err
            lines = [ln for ln in err.splitlines() if ln.startswith("kincal: error:")]
            assert rc == 2 and len(lines) == 1 and culprit in lines[0], (name, err)
            assert time.perf_counter() - t0 < 10, name
            assert not (tmp_path / "s.html").exists() and not (tmp_path / "r.html").exists()
    finally:
        signal.signal(signal.SIGALRM, old)


def test_api_readers_refuse_pipes_before_reading(tmp_path):
    import os

    from kincal_pin.measurements.csv_io import read_joint_csv
    from kincal_pin.result_schema import ResultFileError, load_result
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    with pytest.raises(kp.MeasurementError, match="is a named pipe"):
        kp.read_csv(fifo, {1: "tip"}, ["joint1"])
    with pytest.raises(kp.MeasurementError, match="is a named pipe"):
        read_joint_csv(fifo, ["joint1"])
    with pytest.raises(ResultFileError, match="is a named pipe"):
        load_result(fifo)
    with pytest.raises(ResultFileError, match="is a character device"):
        load_result("/dev/zero")


def test_result_file_over_the_size_limit_is_refused_before_reading(d, monkeypatch):
    from kincal_pin import result_schema
    size = (d / "result.json").stat().st_size
    monkeypatch.setattr(result_schema, "MAX_RESULT_BYTES", size - 1)
    with pytest.raises(result_schema.ResultFileError,
                       match="over the limit of .*result_schema.MAX_RESULT_BYTES"):
        result_schema.load_result(d / "result.json")
    monkeypatch.setattr(result_schema, "MAX_RESULT_BYTES", size)
    assert result_schema.load_result(d / "result.json")["params"] == "offsets"
