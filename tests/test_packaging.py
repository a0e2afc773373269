"""What a user installs: the wheel holds every module and every robot file, and works."""

import json
import os
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import pytest
from conftest import ROOT

import kincal_pin

INSTALLED = os.environ.get("KINCAL_TEST_INSTALLED") == "1"
needs_install = pytest.mark.skipif(
    not INSTALLED, reason="the package is tested from the source tree (KINCAL_TEST_SOURCE=1); "
    "scripts/dev.py test installs the wheel and runs these")


def _installed_files() -> set[str]:
    return {str(f).replace("\\", "/") for f in metadata.files("kincal_pin") or []}


@needs_install
def test_imported_from_the_installed_wheel_not_the_sources():
    here = Path(kincal_pin.__file__).resolve()
    assert not here.is_relative_to(ROOT / "kincal_pin"), here
    assert "site-packages" in here.parts
    dist = metadata.distribution("kincal_pin")
    # a non-editable install: no direct_url pointing back at the source tree as editable
    direct = json.loads(dist.read_text("direct_url.json") or "{}")
    assert not direct.get("dir_info", {}).get("editable"), direct
    assert direct.get("url", "").endswith(".whl"), direct


@needs_install
def test_wheel_has_every_module_and_every_robot_file():
    files = _installed_files()
    modules = {f"kincal_pin/{p.relative_to(ROOT / 'kincal_pin').as_posix()}"
               for p in (ROOT / "kincal_pin").rglob("*.py")}
    robots = {f"kincal_pin/robots_data/{p.relative_to(ROOT / 'robots').as_posix()}"
              for p in (ROOT / "robots").rglob("*") if p.is_file() and "__pycache__" not in p.parts}
    assert modules and robots
    assert not modules - files, f"modules missing from the wheel: {sorted(modules - files)}"
    assert not robots - files, f"robot files missing from the wheel: {sorted(robots - files)}"


@needs_install
def test_installed_cli_runs_every_subcommand_help_and_loads_robots(tmp_path):
    exe = Path(sys.executable).with_name("kincal")
    assert exe.exists()
    for sub in ("calibrate", "simulate", "view", "report", "demo", "robots", "experiment"):
        r = subprocess.run([str(exe), sub, "--help"], capture_output=True, text=True, cwd=tmp_path)
        assert r.returncode == 0, (sub, r.stderr)
    code = ("import kincal_pin as kp, kincal_pin.loops.closure, kincal_pin.view.scene, "
            "kincal_pin.view.report\n"
            "for n in ('ur10', 'cmm3dof', 'hybrid5dof', 'docking_pus'): kp.load_robot(n)\n"
            "print(kp.__file__)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "site-packages" in r.stdout


@needs_install
def test_one_version_string_and_a_changelog_that_names_it():
    """The wheel's version is kincal_pin.__version__ (pyproject reads it); the CHANGELOG keeps
    an Unreleased section on top and dated releases below, newest first, none newer than it."""
    import re

    from packaging.version import Version
    assert metadata.version("kincal_pin") == kincal_pin.__version__
    text = (ROOT / "CHANGELOG.md").read_text()
    heads = re.findall(r"^## \[([^\]]+)\](?: - (\d{4}-\d{2}-\d{2}))?$", text, re.M)
    assert heads[0] == ("Unreleased", "")
    released = [(Version(v), d) for v, d in heads[1:]]
    assert released and all(d for _, d in released)
    assert [v for v, _ in released] == sorted((v for v, _ in released), reverse=True)
    assert released[0][0] < Version(kincal_pin.__version__)


def test_the_dependencies_are_ranges_and_the_constraints_pin_each_one():
    """Every dependency has a lower bound (an upper bound only with a comment saying why);
    constraints.txt pins every one of them, and the dask extra, to an exact version within
    its range."""
    import tomllib

    from packaging.requirements import Requirement
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    pins = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        if line and not line.startswith("#"):
            name, _, version = line.partition("==")
            pins[name.lower().replace("_", "-")] = version
    lines = (ROOT / "pyproject.toml").read_text().splitlines()
    for text in project["dependencies"] + project["optional-dependencies"]["dask"]:
        req = Requirement(text)
        ops = {s.operator for s in req.specifier}
        assert ">=" in ops and "==" not in ops, text
        if "<" in ops:  # the reason is on the comment lines just above
            at = next(i for i, x in enumerate(lines) if f'"{text}"' in x)
            assert lines[at - 1].strip().startswith("#") and "Upper bound" in " ".join(
                lines[at - 3:at]), text
        name = req.name.lower().replace("_", "-")
        assert name in pins and req.specifier.contains(pins[name]), (text, pins.get(name))
