"""Writing outputs: atomic, named partial files cleaned up, inputs and special files safe."""

import os

import pytest

from kincal_pin.io.files import FileExists, UnsafeOutput, atomic_write_text, check_outputs


def test_partial_file_of_a_killed_run_is_cleaned_by_the_next_write(tmp_path):
    target = tmp_path / "out.json"
    dead = 2 ** 22 + 12345  # above the default pid_max: no such process
    stale = tmp_path / f"out.json.kincal-partial-{dead}.tmp"
    stale.write_text("half a file")
    other = tmp_path / f"other.json.kincal-partial-{dead}.tmp"
    other.write_text("not ours to clean")
    atomic_write_text(target, "{}")
    assert target.read_text() == "{}"
    assert not stale.exists() and other.exists()


def test_failed_write_leaves_no_partial_file(tmp_path):
    class Boom(str):
        def encode(self, *a):
            raise RuntimeError("disk on fire")

    with pytest.raises(RuntimeError):
        atomic_write_text(tmp_path / "x.txt", Boom("data"))
    assert os.listdir(tmp_path) == []


def test_outputs_checked_against_inputs_each_other_and_special_files(tmp_path):
    inp = tmp_path / "in.csv"
    inp.write_text("a")
    link = tmp_path / "alias.csv"
    link.symlink_to(inp)
    with pytest.raises(UnsafeOutput, match="--json .*is an input"):
        check_outputs({"--json": link}, [inp], overwrite=True)  # through a symbolic link too
    with pytest.raises(UnsafeOutput, match="given as both -o and --truth"):
        check_outputs({"-o": tmp_path / "a", "--truth": tmp_path / "." / "a"}, [])
    with pytest.raises(UnsafeOutput, match="not a regular file"):
        check_outputs({"--json": "/dev/null"}, [], overwrite=True)
    with pytest.raises(FileExists):
        check_outputs({"--json": inp}, [])
    check_outputs({"--json": tmp_path / "new.json", "--export-urdf": None}, [inp])
    assert inp.read_text() == "a"


def test_planted_links_at_the_partial_names_are_never_written_through(tmp_path):
    # the names of earlier versions (<name>.kincal-partial-<pid>.tmp) planted as symbolic
    # links to an unrelated file, for this process and a dead one
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    target = tmp_path / "out.json"
    dead = 2 ** 22 + 12345
    links = [tmp_path / f"out.json.kincal-partial-{pid}.tmp" for pid in (os.getpid(), dead)]
    links.append(tmp_path / f"out.json.kincal-partial-{dead}-abc123.tmp")  # today's pattern
    for link in links:
        link.symlink_to(victim)
    atomic_write_text(target, "{}")
    atomic_write_text(target, '{"a": 1}', overwrite=True)
    assert victim.read_text() == "precious"
    assert target.read_text() == '{"a": 1}' and not target.is_symlink()
    assert all(link.is_symlink() for link in links)  # neither followed nor removed
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["victim.txt", "out.json"] + [link.name for link in links])


def test_stale_partial_files_cleaned_only_when_regular_and_of_a_dead_run(tmp_path):
    dead = 2 ** 22 + 12345
    stale = tmp_path / f"out.json.kincal-partial-{dead}-x1y2z3.tmp"
    stale.write_text("half a file")
    alive = tmp_path / f"out.json.kincal-partial-{os.getppid()}-q9.tmp"  # a live process
    alive.write_text("being written")
    atomic_write_text(tmp_path / "out.json", "{}")
    assert not stale.exists() and alive.read_text() == "being written"


def test_written_file_has_the_mode_of_a_new_file(tmp_path):
    old = os.umask(0o022)
    try:
        p = atomic_write_text(tmp_path / "x.json", "{}")
    finally:
        os.umask(old)
    assert (p.stat().st_mode & 0o777) == 0o644  # not mkstemp's 0600


def test_a_file_appearing_after_the_checks_is_not_replaced(tmp_path):
    from kincal_pin.io import files
    tmp = tmp_path / "t.tmp"
    tmp.write_text("new")
    target = tmp_path / "out.json"
    target.write_text("someone else's")  # created between the checks and the rename
    with pytest.raises(FileExists):
        files._publish_new(str(tmp), target)
    assert target.read_text() == "someone else's"


def test_unwritable_output_folder_refused_by_the_checks(tmp_path):
    target = "/sys/kincal-test-output.json"  # sysfs: no new files, even for root
    if os.access("/sys", os.W_OK):
        try:
            open(target, "x").close()
        except OSError:
            pass
        else:  # pragma: no cover - not this machine
            os.unlink(target)
            pytest.skip("/sys accepts files here")
    with pytest.raises(UnsafeOutput, match=r"--json /sys/kincal-test-output.json: cannot write in"):
        check_outputs({"--json": target}, [])
    # a folder yet to be created is checked where it would be created; nothing is left behind
    check_outputs({"--json": tmp_path / "new" / "sub" / "r.json"}, [])
    assert os.listdir(tmp_path) == []


_READ_ONLY_CHECK = """
import sys
from kincal_pin.io.files import UnsafeOutput, check_outputs
try:
    check_outputs({"-o": sys.argv[1]}, [])
except UnsafeOutput as exc:
    print(exc)
    sys.exit(0 if "cannot write in its folder" in str(exc) else 1)
sys.exit(1)
"""


def test_read_only_output_folder_refused_by_the_checks():
    """A folder the user may not write (mode 0555, not theirs) is refused by the checks. Root
    writes anywhere, so under root the check runs as the unprivileged user 65534."""
    import subprocess
    import sys
    import tempfile
    top = tempfile.mkdtemp(prefix="kincal-ro-")  # (pytest's tmp_path is root's alone)
    try:
        os.chmod(top, 0o755)
        ro = os.path.join(top, "ro")
        os.mkdir(ro)
        os.chmod(ro, 0o555)

        def drop():  # the child gives up root before it runs anything
            if os.geteuid() == 0:
                os.setgid(65534)
                os.setuid(65534)
        r = subprocess.run([sys.executable, "-c", _READ_ONLY_CHECK, os.path.join(ro, "out.csv")],
                           preexec_fn=drop, capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, (r.stdout, r.stderr)
        assert not os.listdir(ro)
    finally:
        os.chmod(os.path.join(top, "ro"), 0o755)
        import shutil
        shutil.rmtree(top)


def test_unwritable_output_found_before_the_calibration(tmp_path, capsys):
    import time

    from kincal_pin.cli import main
    data = tmp_path / "d.csv"
    assert main(["simulate", "cmm3dof", "-n", "12", "--marker", "1=tip", "-o", str(data)]) == 0
    capsys.readouterr()
    t0 = time.perf_counter()
    assert main(["calibrate", "cmm3dof", str(data), "--marker", "1=tip", "--params", "frames",
                 "--quiet", "--json", str(tmp_path / "r.json"),
                 "--export-urdf", "/sys/kincal-test.urdf"]) == 2
    out, err = capsys.readouterr()
    assert err.count("kincal: error:") == 1 and "--export-urdf" in err and "cannot write" in err
    assert out == "" and not (tmp_path / "r.json").exists()  # no report: nothing was fitted
    assert time.perf_counter() - t0 < 10


def test_cli_write_through_a_planted_link_to_its_own_input(tmp_path, capsys):
    from kincal_pin.cli import main
    data = tmp_path / "d.csv"
    assert main(["simulate", "cmm3dof", "-n", "12", "--marker", "1=tip", "-o", str(data)]) == 0
    before = data.read_bytes()
    out = tmp_path / "r.json"
    for pid in range(os.getpid() - 3, os.getpid() + 4):  # the names earlier versions used
        (tmp_path / f"r.json.kincal-partial-{pid}.tmp").symlink_to(data)
    assert main(["calibrate", "cmm3dof", str(data), "--marker", "1=tip", "--params", "frames",
                 "--quiet", "--json", str(out)]) == 0
    assert data.read_bytes() == before
    import json
    assert json.loads(out.read_text())["params"] == "frames"


def test_view_checks_its_outputs_before_loading_anything(capsys):
    from kincal_pin.cli import main
    assert main(["view", "cmm3dof", "--static", "/sys/kincal-test.html"]) == 2
    err = capsys.readouterr().err
    assert "[view] loading" not in err and err.count("kincal: error:") == 1
    assert "--static /sys/kincal-test.html: cannot write" in err


def test_a_name_too_long_for_the_temporary_file_is_found_by_the_checks(tmp_path):
    with pytest.raises(UnsafeOutput, match="--json .*cannot write in its folder"):
        check_outputs({"--json": tmp_path / ("r" * 240 + ".json")}, [])
    assert os.listdir(tmp_path) == []
