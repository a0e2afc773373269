"""Issue 19, command-line bounds and CSV reading: every case ends in exactly one
``kincal: error:`` line naming its cause (exit status 2, within seconds), or reads with a
warning / note where the input is legal but suspicious. Every file is written by the test."""

import json
import socket
import threading
import time

import numpy as np
import pytest

import kincal_pin as kp
from kincal_pin.cli import LIMITS, build_parser, main
from kincal_pin.measurements import KincalWarning, read_csv


@pytest.fixture(scope="module")
def d(tmp_path_factory):
    root = tmp_path_factory.mktemp("bounds")
    robot = kp.load_robot("cmm3dof")
    sim = kp.simulate(robot, 15, {1: "tip"}, orientation=False, seed=0)
    good = kp.write_csv(sim.measurements, root / "data.csv")
    res = kp.calibrate(robot, sim.measurements, params="offsets")
    res.to_json(root / "result.json")
    base = json.loads((root / "result.json").read_text())
    for p in base["parameters"]:
        p["value"] = 1e300
    (root / "huge.json").write_text(json.dumps(base))
    fresh = json.loads((root / "result.json").read_text())
    fresh["base_in_sensor"]["matrix"][0][3] = 1e300
    (root / "huge_base.json").write_text(json.dumps(fresh))
    fresh = json.loads((root / "result.json").read_text())
    fresh["data"]["train"]["markers"][0]["position_m"][2][1] = -1e300
    (root / "huge_position.json").write_text(json.dumps(fresh))
    (root / "deep.json").write_text("[" * 100_000 + "]" * 100_000)
    lines = good.read_text().splitlines()
    header, rows = lines[0], lines[1:]

    def csv(name, text):
        (root / name).write_text(text)

    csv("cr.csv", "\r".join(lines) + "\r")
    csv("crlf.csv", "\r\n".join(lines) + "\r\n")
    csv("comment.csv", "# measured 2026-12-16, tracker 7\n#\n" + "\n".join(lines) + "\n")
    csv("comment_after.csv", "\n".join([header, rows[0], "# pause", *rows[1:]]) + "\n")
    cells = rows[3].split(",")
    quoted = ",".join(cells[:2] + ['"1.0\n2.0"'] + cells[3:])
    csv("quoted_newline.csv", "\n".join([header] + rows[:3] + [quoted] + rows[4:]) + "\n")
    stray = ",".join(cells[:2] + ['1.0"'] + cells[3:])
    csv("stray_quote.csv", "\n".join([header] + rows[:3] + [stray] + rows[4:]) + "\n")
    csv("upper_only.csv", "\n".join([header.replace("x1", "X1").replace("y1", "Y1")
                                     .replace("z1", "Z1")] + rows) + "\n")
    big = rows[4].split(",")
    big[1] = "1e300"
    csv("cell_1e300.csv", "\n".join([header] + rows[:4] + [",".join(big)] + rows[5:]) + "\n")
    origin = rows[2].split(",")
    origin[0] = "1e308"
    csv("origin_1e308.csv", "\n".join([header] + rows[:2] + [",".join(origin)] + rows[3:]) + "\n")
    joint = rows[6].split(",")
    joint[4] = "-3e7"
    csv("joint_3e7.csv", "\n".join([header] + rows[:6] + [",".join(joint)] + rows[7:]) + "\n")
    # orientation and position columns, the position ones upper case
    sim6 = kp.simulate(robot, 15, {1: "tip"}, seed=1)
    six = kp.write_csv(sim6.measurements, root / "six.csv").read_text().splitlines()
    six[0] = ",".join(h.upper() if h in ("x1", "y1", "z1") else h for h in six[0].split(","))
    csv("upper_positions.csv", "\n".join(six) + "\n")
    return root


def _one_error(capsys, argv, *culprits):
    t0 = time.perf_counter()
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse's usage errors
        rc = exc.code
    took = time.perf_counter() - t0
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("kincal: error:")]
    assert rc == 2, err
    assert "Traceback" not in err and "unexpected" not in err, err
    assert len(errors) == 1 and lines[-1] == errors[0], err
    for c in culprits:
        assert c in errors[0], errors[0]
    assert took < 10, took
    return errors[0]


# --- seeds ---------------------------------------------------------------------------------

SEEDED = {
    "calibrate": ["calibrate", "cmm3dof", "x.csv", "--marker", "1=tip"],
    "simulate": ["simulate", "cmm3dof", "-o", "x.csv"],
    "demo": ["demo"],
    "sensitivity": ["sensitivity", "cmm3dof", "--marker", "tip"],
    "plan": ["plan", "cmm3dof", "--marker", "1=tip", "-o", "x.csv"],
}


@pytest.mark.parametrize("command", sorted(SEEDED))
@pytest.mark.parametrize("seed", ["-1", str(2**32), "1.5"])
def test_a_seed_out_of_range_is_refused_at_parse_time(capsys, command, seed):
    _one_error(capsys, SEEDED[command] + ["--seed", seed], "argument --seed", repr(seed),
               "from 0 to 4294967295")


def test_the_largest_seed_is_accepted():
    args = build_parser().parse_args(SEEDED["simulate"] + ["--seed", str(2**32 - 1)])
    assert args.seed == 2**32 - 1


# --- Dask scheduler address ----------------------------------------------------------------

@pytest.mark.parametrize("address", ["bogus", "tcp://host", "tcp://host:0", "tcp://host:70000",
                                     "http://127.0.0.1:8786", "tcp://:8786"])
def test_a_malformed_scheduler_address_is_refused_at_parse_time(capsys, address):
    _one_error(capsys, SEEDED["sensitivity"] + ["--scheduler", address], "argument --scheduler",
               repr(address), "tcp://HOST:PORT (port 1 to 65535)")


def test_an_unreachable_scheduler_is_one_line_naming_it(capsys, monkeypatch):
    from kincal_pin import parallel
    monkeypatch.setattr(parallel, "CONNECT_TIMEOUT", 1.0)
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    addr = f"tcp://127.0.0.1:{port}"
    _one_error(capsys, SEEDED["sensitivity"] + ["-M", "10", "--quiet", "--scheduler", addr],
               f"cannot reach the Dask scheduler at {addr}: ")


def test_a_scheduler_address_where_something_else_answers(capsys, monkeypatch):
    """What listens there sends bytes that are no Dask frame (it gave a MemoryError of EiB)."""
    from kincal_pin import parallel
    monkeypatch.setattr(parallel, "CONNECT_TIMEOUT", 2.0)
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(4)
    port = srv.getsockname()[1]

    def answer():
        while True:
            try:
                c, _ = srv.accept()
            except OSError:
                return
            c.sendall(b"\xff" * 64 + b"HTTP/1.0 200 OK\r\n\r\n" * 8)
            c.close()

    threading.Thread(target=answer, daemon=True).start()
    addr = f"tcp://127.0.0.1:{port}"
    try:
        _one_error(capsys, SEEDED["sensitivity"] + ["-M", "10", "--quiet", "--scheduler", addr],
                   f"cannot reach the Dask scheduler at {addr}: ")
    finally:
        srv.close()


# --- the viewer's address ------------------------------------------------------------------

@pytest.mark.parametrize("host,why", [("0.0.0.0", "loopback address only"), ("::", "loopback"),
                                      ("192.0.2.7", "loopback"), ("example.org", "loopback"),
                                      ("::1", "IPv6")])
def test_view_refuses_a_host_that_is_not_loopback_saying_why(capsys, host, why):
    _one_error(capsys, ["view", "cmm3dof", "--host", host], "argument --host", repr(host), why)


def test_view_names_the_real_cause_of_a_bind_failure(monkeypatch):
    import errno

    from kincal_pin.view import server

    def refuse(self, address):
        raise OSError(errno.EADDRNOTAVAIL, "Cannot assign requested address")
    monkeypatch.setattr(socket.socket, "bind", refuse)
    with pytest.raises(kp.KincalError, match="cannot listen on 127.0.0.9: Cannot assign"):
        server.start("127.0.0.9")


def test_loopback_hosts_are_accepted():
    for host in ("127.0.0.1", "localhost", "127.0.0.2"):
        assert build_parser().parse_args(["view", "cmm3dof", "--host", host]).host == host


# --- limits on counts ----------------------------------------------------------------------

OVER = [
    ("simulate -n", ["simulate", "cmm3dof", "-o", "x.csv", "-n", "1000000000"], "-n", "poses"),
    ("simulate --n-validation", ["simulate", "cmm3dof", "-o", "x.csv", "--n-validation",
                                 "2000000"], "--n-validation", "poses"),
    ("demo -n", ["demo", "-n", "2000000"], "-n", "poses"),
    ("sensitivity -M", SEEDED["sensitivity"] + ["-M", "1e9"], "-M/--samples", "samples"),
    ("sensitivity --workers", SEEDED["sensitivity"] + ["--scheduler", "local", "--workers",
                                                       "100000"], "--workers", "workers"),
    ("calibrate --population", SEEDED["calibrate"] + ["--solver", "de", "--population", "100000"],
     "--population", "population"),
    ("calibrate --generations", SEEDED["calibrate"] + ["--generations", "1000000"],
     "--generations", "generations"),
    ("calibrate --folds", SEEDED["calibrate"] + ["--folds", "100000"], "--folds", "folds"),
    ("plan -n", SEEDED["plan"] + ["-n", "2000000"], "-n", "poses"),
    ("plan --candidates", SEEDED["plan"] + ["--candidates", "2000000"], "--candidates",
     "candidates"),
]


@pytest.mark.parametrize("name,argv,option,limit", OVER, ids=[o[0] for o in OVER])
def test_a_count_beyond_its_limit_is_refused_naming_the_limit(capsys, name, argv, option, limit):
    _one_error(capsys, argv, f"argument {option}", f"at most {LIMITS[limit]}",
               f"limit on {limit}", "KINCAL_LIMITS=off")


def test_the_limits_are_far_above_the_defaults_and_kincal_limits_off_lifts_them(monkeypatch):
    assert LIMITS["poses"] == LIMITS["samples"] == 10**6 and LIMITS["population"] == 10**4
    assert LIMITS["generations"] == 10**5
    for _name, argv, _option, _limit in OVER:
        with pytest.raises(SystemExit):
            build_parser().parse_args(argv)
    monkeypatch.setenv("KINCAL_LIMITS", "off")
    for _name, argv, _option, _limit in OVER:
        build_parser().parse_args(argv)  # no error


def test_the_help_states_the_limits(capsys):
    for argv in (["--help"], ["sensitivity", "--help"], ["simulate", "--help"]):
        with pytest.raises(SystemExit):
            main(argv)
        out = " ".join(capsys.readouterr().out.split())
        assert "KINCAL_LIMITS=off lifts these limits" in out, out


# --- result files ----------------------------------------------------------------------------

def test_absurd_parameter_values_are_refused_by_view_and_report(d, tmp_path, capsys):
    for argv in (["view", str(d / "huge.json"), "--static", str(tmp_path / "s.html")],
                 ["report", str(d / "huge.json"), "-o", str(tmp_path / "r.html")]):
        _one_error(capsys, argv, "huge.json", "parameters[0].value", "1e+300",
                   "no physical correction")
    assert not (tmp_path / "r.html").exists()


@pytest.mark.parametrize("name,key", [
    ("huge_base.json", "key 'base_in_sensor.matrix[0]': 1e+300 is beyond any physical value"),
    ("huge_position.json", "key 'data.train.markers[0].position_m[2]': -1e+300 is beyond"),
])
def test_absurd_translations_and_data_are_refused_by_view_and_report(d, tmp_path, capsys, name,
                                                                     key):
    """They gave overflow warnings and a scene or report of nonsense (exit 0)."""
    for argv in (["view", str(d / name), "--static", str(tmp_path / "s.html")],
                 ["report", str(d / name), "-o", str(tmp_path / "r.html")]):
        _one_error(capsys, argv, name, key)


def test_a_deeply_nested_result_is_named(d, tmp_path, capsys):
    for argv in (["view", str(d / "deep.json"), "--static", str(tmp_path / "s.html")],
                 ["report", str(d / "deep.json"), "-o", str(tmp_path / "r.html")]):
        _one_error(capsys, argv, "deep.json", "nested too deeply")


# --- the planner's sensor volume -----------------------------------------------------------

@pytest.mark.parametrize("option,value,culprit", [
    ("--box", "1,0,0,0,1,1", "xmin 1 is not below xmax 0"),
    ("--box", "0,0,0,1,1,0", "zmin 0 is not below zmax 0"),
    ("--cone", "0,0,1,0,0,0,30", "the axis (0, 0, 0) must be a non-zero direction"),
    ("--cone", "0,0,1,0,0,-1,0", "half angle 0 deg"),
    ("--cone", "0,0,1,0,0,-1,30,-2", "range -2 m"),
])
def test_an_empty_sensor_volume_is_named(capsys, tmp_path, option, value, culprit):
    _one_error(capsys, ["plan", "cmm3dof", "--marker", "1=tip", "-o", str(tmp_path / "p.csv"),
                        "--candidates", "50", "-n", "5", option, value],
               f"{option} {value!r}", culprit)


def test_the_planning_api_checks_the_volume_too():
    from kincal_pin.errors import InvalidArgument
    from kincal_pin.planning import plan
    robot = kp.load_robot("cmm3dof")
    with pytest.raises(InvalidArgument, match="box: ymin 2 is not below ymax 1"):
        plan(robot, 5, {1: "tip"}, candidates=50, box=((0, 2, 0), (1, 1, 1)))


# --- CSV reading ---------------------------------------------------------------------------

def _read(path):
    return read_csv(path, {1: "tip"}, ["joint1", "joint2", "joint3"])


def test_cr_only_and_crlf_line_endings_are_read(d):
    ref = _read(d / "data.csv")
    for name in ("cr.csv", "crlf.csv"):
        m = _read(d / name)
        assert np.array_equal(m.q, ref.q) and np.array_equal(m.rows, ref.rows)
        assert np.array_equal(m.markers[0].position, ref.markers[0].position)


def test_cr_only_csv_calibrates(d, capsys):
    assert main(["calibrate", "cmm3dof", str(d / "cr.csv"), "--marker", "1=tip", "--params",
                 "frames", "--quiet"]) == 0


def test_comment_lines_before_the_header_are_skipped_with_a_note(d):
    ref = _read(d / "data.csv")
    m = _read(d / "comment.csv")
    assert np.array_equal(m.q, ref.q)
    assert list(m.rows) == [r + 2 for r in ref.rows]  # rows are the file's lines
    assert any("skipped 2 comment line(s) starting with '#' before the header" in n
               for n in m.notes), m.notes


def test_a_comment_line_after_the_header_is_named(d, capsys):
    _one_error(capsys, ["calibrate", "cmm3dof", str(d / "comment_after.csv"), "--marker",
                        "1=tip", "--quiet"], "comment_after.csv, row 3",
               "comment lines are allowed only before the header")


def test_a_quoted_newline_is_named_with_its_row_and_column(d, capsys):
    _one_error(capsys, ["calibrate", "cmm3dof", str(d / "quoted_newline.csv"), "--marker",
                        "1=tip", "--quiet"], "quoted_newline.csv, row 5, column 'z1'",
               "a quoted field spans lines")


def test_a_stray_quote_inside_a_cell_is_not_taken_for_a_quoted_newline(d, capsys):
    _one_error(capsys, ["calibrate", "cmm3dof", str(d / "stray_quote.csv"), "--marker",
                        "1=tip", "--quiet"], "stray_quote.csv, row 5, column 'z1'",
               "is not a number")


def test_upper_case_marker_columns_warn(d):
    with pytest.warns(KincalWarning, match=r"marker columns are lower case: column\(s\) X1, Y1, "
                      r"Z1 are not read \(x1, y1, z1 would be\)"):
        m = _read(d / "upper_positions.csv")
    assert m.markers[0].position is None and m.markers[0].rotation is not None


def test_upper_case_marker_columns_warn_on_the_command_line(d, capsys):
    main(["calibrate", "cmm3dof", str(d / "upper_positions.csv"), "--marker", "1=tip",
          "--params", "frames", "--quiet"])
    err = capsys.readouterr().err
    assert "warning: " in err and "marker columns are lower case" in err, err


def test_upper_case_marker_columns_alone_are_an_error_saying_so(d, capsys):
    _one_error(capsys, ["calibrate", "cmm3dof", str(d / "upper_only.csv"), "--marker", "1=tip",
                        "--quiet"], "has no x1, y1, z1 columns",
               "marker columns are lower case: column(s) X1, Y1, Z1")


@pytest.mark.parametrize("name,culprit", [
    ("cell_1e300.csv", "row 6, column 'y1': 1e+300 is beyond any physical value"),
    ("origin_1e308.csv", "row 4, column 'x1': 1e+308 is beyond any physical value"),
    ("joint_3e7.csv", "row 8, column 'joint2': -3e+07 is beyond any physical value"),
])
def test_values_of_no_physical_magnitude_are_refused_where_read(d, capsys, name, culprit):
    _one_error(capsys, ["calibrate", "cmm3dof", str(d / name), "--marker", "1=tip", "--quiet"],
               f"{name}, {culprit}", "|value| <= 1e+06")


def test_from_arrays_refuses_values_of_no_physical_magnitude():
    q = np.zeros((5, 3))
    q[2, 1] = 1e300
    with pytest.raises(kp.MeasurementError, match="row 4, column 'joint2': value 1e\\+300 is "
                       "beyond any physical value"):
        kp.measurements.from_arrays(["joint1", "joint2", "joint3"], q,
                                    {1: {"frame": "tip", "position": np.zeros((5, 3))}})
