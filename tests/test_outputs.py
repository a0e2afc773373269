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
