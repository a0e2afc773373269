#!/usr/bin/env python3
"""One-command set-up and run, on a machine with only Python.

    python3 scripts/dev.py demo    # venv + install, then simulate, calibrate, report, export
    python3 scripts/dev.py test    # venv + install, then the test suite (pytest)
    python3 scripts/dev.py lint    # venv + install, then ruff and mypy on the sources

The dependencies are installed at the exact versions the tests were run with
(``constraints.txt``, from ``scripts/check_versions.py --freeze``); the other ends of the
ranges in ``pyproject.toml`` are tested by ``scripts/check_versions.py --lowest`` and
``--highest``.

What gets tested is what a user gets: each run builds the wheel from a clean copy of the
source tree (no in-tree ``build/`` can leak into it), installs it non-editable into the
virtual environment ``.venv/`` at the top of the repository, and runs the tests against the
installed package (``tests/conftest.py`` refuses to run against the source tree). The venv
is created on first use; the dependencies are reinstalled when ``pyproject.toml`` changes.
Extra arguments after the command are passed on (to ``kincal demo`` or to ``pytest``).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
VENV = ROOT / ".venv"
BIN = VENV / ("Scripts" if os.name == "nt" else "bin")
PY = BIN / ("python.exe" if os.name == "nt" else "python")
STAMP = VENV / ".kincal-installed"
#: the exact versions of every dependency the tests ran with
CONSTRAINTS = ROOT / "constraints.txt"
#: never copied into the build: local environments, earlier builds, outputs
IGNORED = (".git", ".venv", ".venv-*", "build", "dist", "*.egg-info", "__pycache__",
           ".pytest_cache",
           ".hypothesis", "demo_output", "out")


def pip(*args: str, py: Path = PY) -> None:
    subprocess.run([str(py), "-m", "pip", "--disable-pip-version-check", "--quiet", *args],
                   check=True)


def build_wheel(dest: Path, py: Path = PY) -> Path:
    """The wheel of a clean copy of the source tree, written into ``dest`` (by the
    interpreter ``py``, which has setuptools)."""
    with tempfile.TemporaryDirectory(prefix="kincal-build-") as tmp:
        src = Path(tmp) / "src"
        shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(*IGNORED))
        pip("wheel", "--no-deps", "--no-build-isolation", "-w", str(dest), str(src), py=py)
    wheels = sorted(dest.glob("kincal_pin-*.whl"), key=lambda p: p.stat().st_mtime)
    return wheels[-1]


def ensure_env() -> None:
    digest = hashlib.sha256((ROOT / "pyproject.toml").read_bytes()
                            + CONSTRAINTS.read_bytes()).hexdigest()
    fresh = not PY.exists()
    if fresh:
        print(f"[setup] creating {VENV}", flush=True)
        venv.EnvBuilder(with_pip=True).create(VENV)
    deps = fresh or not STAMP.exists() or STAMP.read_text() != digest
    if deps:
        print("[setup] installing the build tools", flush=True)
        pip("install", "setuptools>=68", "wheel")
    wheelhouse = VENV / "wheelhouse"
    shutil.rmtree(wheelhouse, ignore_errors=True)
    print("[setup] building the kincal_pin wheel from a clean copy of the source", flush=True)
    wheel = build_wheel(wheelhouse)
    if deps:
        print("[setup] installing kincal_pin and its dependencies (first run takes a minute)",
              flush=True)
        pip("install", "--force-reinstall", "--no-deps", str(wheel))
        pip("install", "-c", str(CONSTRAINTS), f"{wheel}[test]")
        STAMP.write_text(digest)
    else:
        pip("install", "--force-reinstall", "--no-deps", str(wheel))
    print(f"[setup] installed {wheel.name} (non-editable)", flush=True)


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in ("demo", "test", "lint"):
        print(__doc__)
        return 2
    ensure_env()
    env = dict(os.environ, KINCAL_TEST_INSTALLED="1")
    if argv[0] == "demo":
        cmd = [str(BIN / "kincal"), "demo", *argv[1:]]
    elif argv[0] == "lint":
        # ruff (the rule sets of pyproject's [tool.ruff.lint]) on the whole tree, then mypy
        # (mypy.ini) on the package's sources
        ruff = subprocess.run([str(BIN / "ruff"), "check", "kincal_pin", "tests", "scripts",
                               "benchmarks", *argv[1:]], cwd=ROOT)
        mypy = subprocess.run([str(BIN / "mypy")], cwd=ROOT)
        return ruff.returncode or mypy.returncode
    else:
        # the pytest script, not ``python -m pytest``: the latter puts the working directory
        # (the source tree) first on sys.path and would test the sources, not the install
        cmd = [str(BIN / "pytest"), "-q", *argv[1:]]
    return subprocess.run(cmd, cwd=ROOT, env=env).returncode


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
