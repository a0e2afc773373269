"""Hostile input: descriptions that try to run code or read files outside the robot, a viewer
that must stay on this machine and die with its parent. Every file is written by the test."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import kincal_pin as kp
from kincal_pin.errors import RobotLoadError
from kincal_pin.io.xacro_safe import UnsafeExpression, evaluate

HEAD = ('<?xml version="1.0"?>\n<robot name="r" xmlns:xacro="http://www.ros.org/wiki/xacro">\n'
        '<xacro:arg name="len" default="0.3"/>\n')
BODY = ('<link name="base"/><link name="l1"/>\n'
        '<joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>'
        '<origin xyz="0 0 LENGTH"/><axis xyz="0 0 1"/>'
        '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>\n</robot>\n')


def _xacro(tmp_path, props: str, length="0.1", name="r.urdf.xacro"):
    d = tmp_path / "robot"
    d.mkdir(exist_ok=True)
    p = d / name
    p.write_text(HEAD + props + BODY.replace("LENGTH", length))
    return p


def _escapes(flag):
    cmd = f"import os; open('{flag}', 'w').write('pwned')"
    return [
        # the issue's example: code in a property, run by $(eval)
        (f'<xacro:property name="code" value="exec(&quot;{cmd}&quot;, {{}})"/>', "0.1",
         '<xacro:property name="x" value="$(eval ${code})"/><link name="${x}"/>'),
        ("", f"$(eval __import__('os').system('touch {flag}'))", ""),
        ("", f"${{__import__('os').system('touch {flag}')}}", ""),
        ("", "${().__class__.__bases__[0].__subclasses__()}", ""),
        ("", "${python.type(1).mro()[-1].__subclasses__()}", ""),
        ("", "${'{0.__class__}'.format(1)}", ""),
        ("", f"${{open('{flag}', 'w').write('x')}}", ""),
        ("", "${python.vars(python)}", ""),
        ("", "${(lambda: 1)()}", ""),
        ("", "${[c for c in ().__class__.__base__.__subclasses__()]}", ""),
        ("", "${9 ** 9 ** 9 ** 9}", ""),
        ("", "${'a' * 10 ** 10}", ""),
        ("", "$(eval exec('import os'))", ""),
        ("", "$(eval open('/etc/hostname').read())", ""),
    ]


@pytest.mark.parametrize("case", range(14))
def test_xacro_cannot_execute_code(tmp_path, case):
    flag = tmp_path / "pwned"
    props, length, extra = _escapes(flag)[case]
    p = _xacro(tmp_path, props + extra, length)
    t0 = time.perf_counter()
    with pytest.raises(RobotLoadError) as e:
        kp.load_robot(p)
    assert time.perf_counter() - t0 < 5  # refused, not computed
    assert str(p) in str(e.value)
    assert "refused" in str(e.value) or "not defined" in str(e.value)
    assert not flag.exists()


def test_xacro_safe_subset_still_evaluates_what_descriptions_use(tmp_path):
    props = ('<xacro:property name="a" value="${pi / 4}"/>'
             '<xacro:property name="b" value="${radians(90) if a > 0.5 else 0}"/>'
             '<xacro:property name="c" value="${python.sum([i * 2 for i in python.range(3)]) + '
             'len([1, 2])}"/>'
             '<xacro:property name="d" value="$(eval 1 + 2 * 3)"/>'
             '<xacro:property name="ee" value="${max(1, 2) - fabs(-1) + '
             'float(xacro.arg(\'len\'))}"/>'
             '<xacro:property name="f" value="${\'%s_%d\' % (\'l\', 2)}"/>'
             '<xacro:property name="g" value="${math.sqrt(16)}"/>')
    p = _xacro(tmp_path, props, "${a + b + c + d + ee + g}")
    r = kp.load_robot(p, len="0.5")
    expected = np.pi / 4 + np.pi / 2 + 8 + 7 + 1.5 + 4
    assert np.isclose(r.model.jointPlacements[1].translation[2], expected)


@pytest.mark.parametrize("expr", ["open", "getattr(1, 'real')", "().__class__", "eval('1')",
                                  "x.__dict__", "'{}'.format(1)", "python.type(1)"])
def test_evaluator_refuses(expr):
    import xacro
    with pytest.raises((UnsafeExpression, NameError)):
        evaluate(expr, lambda n: {"x": 1, "python": xacro._global_symbols["python"],
                                  "open": open, "getattr": getattr, "eval": eval}[n])


def test_xacro_include_and_yaml_outside_the_robot_are_refused(tmp_path):
    secret = tmp_path / "secret.xacro"
    secret.write_text('<robot xmlns:xacro="http://www.ros.org/wiki/xacro">'
                      '<xacro:property name="L" value="0.2"/></robot>')
    (tmp_path / "secret.yaml").write_text("a: 1\n")
    for body in (f'<xacro:include filename="{secret}"/>',
                 '<xacro:include filename="../secret.xacro"/>',
                 f'<xacro:property name="y" '
                 f'value="${{xacro.load_yaml(\'{tmp_path}/secret.yaml\')}}"/>'
                 '<link name="y${y[\'a\']}"/>'):
        p = _xacro(tmp_path, body)
        with pytest.raises(RobotLoadError, match="outside the robot's folders"):
            kp.load_robot(p)
    # inside the robot's folder, includes work and are counted as inputs
    inc = tmp_path / "robot" / "part.xacro"
    inc.write_text(secret.read_text())
    p = _xacro(tmp_path, '<xacro:include filename="part.xacro"/>', "${L}")
    r = kp.load_robot(p)
    assert inc.resolve() in r.input_files


def test_result_file_naming_a_malicious_robot_cannot_run_it(tmp_path, capsys):
    import json

    from kincal_pin.cli import main
    robot = kp.load_robot("cmm3dof")
    sim = kp.simulate(robot, 12, {1: "tip"}, orientation=False, seed=0)
    res = kp.calibrate(robot, sim.measurements, params="frames")
    path = res.to_json(tmp_path / "r.json")
    flag = tmp_path / "pwned"
    evil = _xacro(tmp_path, "", f"$(eval __import__('os').system('touch {flag}'))")
    d = json.loads(path.read_text())
    d["robot"]["load"]["source"] = str(evil)
    path.write_text(json.dumps(d))
    assert main(["view", str(path), "--static", str(tmp_path / "s.html")]) == 2
    assert "refused" in capsys.readouterr().err
    assert not flag.exists() and not (tmp_path / "s.html").exists()


MESH_URDF = """<robot name="m">
  <link name="base"><visual><geometry><mesh filename="{0}"/></geometry></visual></link>
  <link name="l1"><visual><geometry><mesh filename="{1}"/></geometry></visual></link>
  <link name="l2"><visual><geometry><mesh filename="{2}"/></geometry></visual></link>
  <link name="l3"><visual><geometry><mesh filename="{3}"/></geometry></visual></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.2"/>
    <axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="j3" type="fixed"><parent link="l2"/><child link="l3"/></joint>
</robot>"""

STL = ("solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\n"
       "endloop\nendfacet\nendsolid t\n")


def test_mesh_paths_outside_the_robot_are_not_read(tmp_path):
    from kincal_pin.view.scene import _visual_meshes
    (tmp_path / "secret").mkdir()
    for name in ("secret.stl", "secret/x.dae", "secret.obj"):
        (tmp_path / name).write_text(STL)
    pkg = tmp_path / "ws" / "pkg"
    (pkg / "urdf").mkdir(parents=True)
    (pkg / "meshes").mkdir()
    (pkg / "package.xml").write_text("<package><name>pkg</name></package>")
    (pkg / "meshes" / "ok.stl").write_text(STL)
    urdf = pkg / "urdf" / "m.urdf"
    urdf.write_text(MESH_URDF.format(f"file://{tmp_path}/secret.stl", "../../../secret.obj",
                                     "package://pkg/../../secret/x.dae",
                                     "package://pkg/meshes/ok.stl"))
    robot = kp.load_robot(urdf)
    assert any("3 mesh file(s) refused" in n for n in robot.notes), robot.notes
    for uri in (f"file://{tmp_path}/secret.stl", "../../../secret.obj",
                "package://pkg/../../secret/x.dae"):
        path, why = robot.resources.resolve(uri)
        assert path is None and ("outside" in why or "leaves" in why)
    meshes = _visual_meshes(robot)
    assert meshes is not None and len(meshes) == 1  # only ok.stl, inside the package


def _start_live_view(tmp_path):
    robot = kp.load_robot("cmm3dof")
    sim = kp.simulate(robot, 12, {1: "tip"}, orientation=False, seed=0)
    path = kp.calibrate(robot, sim.measurements, params="frames").to_json(tmp_path / "r.json")
    proc = subprocess.Popen([sys.executable, "-P", "-m", "kincal_pin.cli", "view", str(path)],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                            cwd=tmp_path)
    t0 = time.time()
    url = None
    while time.time() - t0 < 60:
        line = proc.stdout.readline()
        if line.startswith("meshcat viewer: "):
            url = line.split()[2]
            break
    assert url, "the viewer did not start"
    return proc, url


def test_live_viewer_sockets_are_local_and_die_with_a_killed_parent(tmp_path):
    import psutil  # a test dependency (pyproject [test]): never skipped
    proc, url = _start_live_view(tmp_path)
    try:
        children = psutil.Process(proc.pid).children(recursive=True)
        assert children, "no meshcat server process"
        listening = [c.laddr for ch in children for c in ch.net_connections(kind="inet")
                     if c.status == psutil.CONN_LISTEN]
        assert len(listening) >= 2  # the web server and the ZeroMQ socket
        assert all(a.ip in ("127.0.0.1", "::1") for a in listening), listening
    finally:
        os.kill(proc.pid, signal.SIGKILL)  # no handler runs: the server must notice by itself
        proc.wait(timeout=30)
    deadline = time.time() + 15
    while time.time() < deadline and any(c.is_running() and c.status() != psutil.STATUS_ZOMBIE
                                         for c in children):
        time.sleep(0.2)
    alive = [c.pid for c in children if c.is_running() and c.status() != psutil.STATUS_ZOMBIE]
    assert not alive, f"meshcat server outlived its killed parent: {alive}"


# --------------------------------------------------------------------------- issue 19's payloads
def _issue_payload(flag):
    from test_safe_eval import ISSUE_PAYLOAD
    return ISSUE_PAYLOAD.replace("touch X", f"touch {flag}")


def _variants(flag, secret):
    payload = _issue_payload(flag)
    via_get = (payload.replace("python['vars']", "python.get('vars')")
               .replace("python['type']", "python.get('type')")
               .replace("python['tuple']", "python.get('tuple')"))
    return {
        "subscript of python": (f'<link name="x${{{payload}}}"/>', None, "namespace"),
        "python.get": (f'<link name="x${{{via_get}}}"/>', None, "not an allowed function"),
        "!degrees in YAML": ('<xacro:property name="y" value="${xacro.load_yaml(\'p.yaml\')}"/>'
                             '<link name="x${y[\'a\']}"/>', f'a: !degrees "{payload}"\n',
                             "namespace"),
        "load_yaml through map": (
            f"<link name=\"x${{list(map(xacro.load_yaml, ['{secret}']))[0]}}\"/>",
            None, "outside the robot's folders"),
        "load_yaml as a sort key": (
            f"<link name=\"x${{sorted(['{secret}'], key=xacro.load_yaml)}}\"/>",
            None, "is a function"),
        "load_yaml by its direct name": (
            f"<link name=\"x${{list(map(load_yaml, ['{secret}']))}}\"/>",
            None, "outside the robot's folders"),
        "$(env)": ('<link name="x$(env HOME)"/>', None, "may not read environment variables"),
        "$(eval) with env": ('<link name="x$(eval env)"/>', None, "'env' is not defined"),
    }


@pytest.mark.parametrize("case", ["subscript of python", "python.get", "!degrees in YAML",
                                  "load_yaml through map", "load_yaml as a sort key",
                                  "load_yaml by its direct name", "$(env)", "$(eval) with env"])
def test_issue_19_payloads_run_nothing_and_read_nothing_outside(tmp_path, case, capsys):
    """Each payload of the issue in a link name, on `kincal simulate`: one error line, no
    command run, no outside file's content anywhere, nothing written."""
    from kincal_pin.cli import main
    flag = tmp_path / "pwned"
    secret = tmp_path / "secret.yaml"
    secret.write_text("TOPSECRET: 1\n")
    body, yaml_text, reason = _variants(flag, secret)[case]
    p = _xacro(tmp_path, body)
    if yaml_text is not None:
        (p.parent / "p.yaml").write_text(yaml_text)
    out = tmp_path / "out.csv"
    t0 = time.perf_counter()
    code = main(["simulate", str(p), "-n", "5", "--marker", "1=l1", "-o", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and time.perf_counter() - t0 < 10
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("kincal: error:"), err
    assert reason in err, err
    assert "TOPSECRET" not in err and os.environ.get("HOME", "@@") not in err.split("$(")[0]
    assert not flag.exists() and not out.exists()


def test_the_sidecar_yaml_never_evaluates_tags_even_after_xacro_loaded_yaml(tmp_path):
    """xacro.load_yaml registers !degrees on PyYAML's global SafeLoader; a robot.yaml read
    afterwards in the same process is parsed by our own loader, which refuses the payload."""
    import yaml

    from kincal_pin.loops.definition import LoopDefinitionError, loops_from_yaml
    flag = tmp_path / "pwned"
    import xacro
    (tmp_path / "u.yaml").write_text("a: !degrees 90\n")
    xacro.load_yaml(str(tmp_path / "u.yaml"))  # as any other library in the process might
    assert "!degrees" in yaml.SafeLoader.yaml_constructors  # the global loader is extended
    side = tmp_path / "robot.yaml"
    side.write_text(f'closed_loop: !degrees "{_issue_payload(flag)}"\n'
                    "type: ['3d']\nname_mot: [m]\n")
    with pytest.raises(LoopDefinitionError, match="robot.yaml") as e:
        loops_from_yaml(side, {"a", "b"}, {"m": "revolute"})
    assert "refused" in str(e.value) or "namespace" in str(e.value)
    assert not flag.exists()
    side.write_text("closed_loop: !!python/object/apply:os.system ['touch x']\n")
    with pytest.raises(LoopDefinitionError, match="not allowed"):
        loops_from_yaml(side, {"a", "b"}, {"m": "revolute"})


def test_yaml_alias_bomb_and_huge_documents_are_refused_quickly(tmp_path):
    from kincal_pin.io.safe_yaml import YamlError, loads
    bomb = "a: &a [x, x, x, x, x, x, x, x, x, x]\n"
    for k in "bcdefghi":
        prev = chr(ord(k) - 1)
        bomb += f"{k}: &{k} [" + ", ".join([f"*{prev}"] * 10) + "]\n"
    t0 = time.perf_counter()
    with pytest.raises(YamlError, match="too large"):
        loads(bomb)
    assert time.perf_counter() - t0 < 5
    p = _xacro(tmp_path, '<xacro:property name="y" value="${xacro.load_yaml(\'b.yaml\')}"/>'
                         '<link name="x${len(str(y))}"/>')
    (p.parent / "b.yaml").write_text(bomb)
    with pytest.raises(RobotLoadError, match="too large"):
        kp.load_robot(p)
    assert time.perf_counter() - t0 < 10
    assert loads("a: !degrees 180\nb: !millimeters 2 * 3\nc: [1, 2]\n") == {
        "a": pytest.approx(np.pi), "b": pytest.approx(0.006), "c": [1, 2]}


def test_hangs_of_the_issue_end_within_seconds_with_a_short_message(tmp_path):
    """Each of the issue's slow payloads as a xacro property: refused in < 10 s, the error
    line short (a 10^5-deep unary minus used to print a 100 KB line)."""
    doubling = '<xacro:property name="p0" value="ab"/>' + "".join(
        f'<xacro:property name="p{k}" value="${{p{k - 1} + p{k - 1}}}"/>' for k in range(1, 40))
    cases = ["${'a'.ljust(10**10)}", "${'%0999999999d' % 1}", "${python.sum(python.range(10**12))}",
             "${math.factorial(10**7)}", "${math.comb(10**6, 5 * 10**5)}",
             "${len([1 for i in range(999999) for j in range(999999)])}",
             "${" + "-" * 100_000 + "1}", None]
    for expr in cases:
        props = (doubling + '<link name="x${len(p39)}"/>' if expr is None else
                 f'<link name="x{expr}"/>')
        p = _xacro(tmp_path, props)
        t0 = time.perf_counter()
        with pytest.raises(RobotLoadError) as e:
            kp.load_robot(p)
        assert time.perf_counter() - t0 < 10, expr
        assert len(str(e.value)) < 1000, (expr, len(str(e.value)))
        assert any(w in str(e.value) for w in ("too large", "too long", "budget", "not allowed"))


def test_includes_must_be_regular_files_inside_and_globs_stay_inside(tmp_path):
    d = tmp_path / "robot"
    d.mkdir()
    os.mkfifo(d / "fifo.xacro")
    p = _xacro(tmp_path, '<xacro:include filename="fifo.xacro"/>')
    t0 = time.perf_counter()
    with pytest.raises(RobotLoadError, match="not a regular file"):
        kp.load_robot(p)
    assert time.perf_counter() - t0 < 5
    p = _xacro(tmp_path, f'<xacro:include filename="{tmp_path}/*.xacro"/>')
    with pytest.raises(RobotLoadError, match="outside the robot's folders"):
        kp.load_robot(p)
    p = _xacro(tmp_path, "", length="$(optenv HOME 0.25)")  # the default, never the variable
    assert np.isclose(kp.load_robot(p).model.jointPlacements[1].translation[2], 0.25)
def _embedded(page: str, needle: bytes) -> bool:
    """Whether ``needle`` is in the page, as text or inside one of its base64 blobs (meshcat's
    static export packs the scene, meshes included, as base64 msgpack)."""
    import base64
    import re
    if needle.decode() in page:
        return True
    for blob in re.findall(r"[A-Za-z0-9+/]{64,}={0,2}", page):
        try:
            if needle in base64.b64decode(blob + "=" * (-len(blob) % 4)):
                return True
        except ValueError:
            continue
    return False


def _mesh_result(tmp_path):
    """A calibration of a robot whose meshes are one inside its folder and one outside, its
    result file edited to claim ``package_dirs: ["/"]``."""
    import json
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "secret.stl").write_text(STL.replace("solid t", "solid kincalsecretmesh"))
    rob = tmp_path / "robot"
    rob.mkdir()
    (rob / "ok.stl").write_text(STL.replace("solid t", "solid kincalokmesh"))
    urdf = rob / "m.urdf"
    secret = f"file://{outside}/secret.stl"
    urdf.write_text(MESH_URDF.format("ok.stl", secret, secret, "ok.stl"))
    robot = kp.load_robot(urdf)
    sim = kp.simulate(robot, 12, {1: "l3"}, orientation=False, seed=0)
    path = kp.calibrate(robot, sim.measurements, params="frames").to_json(tmp_path / "r.json")
    d = json.loads(path.read_text())
    d["robot"]["load"]["package_dirs"] = ["/"]
    path.write_text(json.dumps(d))
    return path, outside


def test_result_file_cannot_widen_the_folders_its_robot_reads(tmp_path, capsys):
    from kincal_pin.cli import main
    from kincal_pin.view.data import ResultData
    path, outside = _mesh_result(tmp_path)
    data = ResultData.from_json(path)  # the Python API: the file's package folders unused
    assert data.ignored_package_dirs == ["/"]
    assert not data.robot.resources.allows(outside / "secret.stl")
    page = tmp_path / "s.html"
    assert main(["view", str(path), "--static", str(page)]) == 0
    err = capsys.readouterr().err
    assert "a result file cannot grant them" in err
    text = page.read_text()
    assert _embedded(text, b"kincalokmesh")  # the mesh inside the robot's folder is drawn
    assert not _embedded(text, b"kincalsecretmesh")
    # the test can see an embedded mesh: the folder given on the command line is honoured
    page2 = tmp_path / "s2.html"
    assert main(["view", str(path), "--static", str(page2), "--package-dir", str(outside)]) == 0
    assert _embedded(page2.read_text(), b"kincalsecretmesh")


def test_result_file_robot_is_loaded_only_with_the_command_line_folders(tmp_path, capsys):
    """A result naming a xacro that includes a file outside its folder, with package_dirs
    ["/"] recorded: the include is refused, and the error says how to grant a folder."""
    import json

    from kincal_pin.cli import main
    path, outside = _mesh_result(tmp_path)
    (outside / "part.xacro").write_text('<robot xmlns:xacro="http://www.ros.org/wiki/xacro">'
                                        '<xacro:property name="L" value="0.2"/></robot>')
    evil = _xacro(tmp_path, f'<xacro:include filename="{outside}/part.xacro"/>', "${L}",
                  name="inc.urdf.xacro")
    d = json.loads(path.read_text())
    d["robot"]["load"]["source"] = str(evil)
    path.write_text(json.dumps(d))
    assert main(["view", str(path), "--static", str(tmp_path / "s.html")]) == 2
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("kincal: error:")]
    assert len(lines) == 1 and str(evil) in lines[0] and "--package-dir" in lines[0], err
    assert not (tmp_path / "s.html").exists()
