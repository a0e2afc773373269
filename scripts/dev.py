#!/usr/bin/env python3
"""One-command set-up and run, on a machine with only Python.

    python3 scripts/dev.py demo    # venv + install, then simulate, calibrate, report, export
    python3 scripts/dev.py test    # venv + install, then the test suite (pytest)

The virtual environment lives in ``.venv/`` at the top of the repository; it is created
on first use and reinstalled when ``pyproject.toml`` changes. Extra arguments after the
command are passed on (to ``kincal demo`` or to ``pytest``).
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
VENV = ROOT / ".venv"
BIN = VENV / ("Scripts" if os.name == "nt" else "bin")
PY = BIN / ("python.exe" if os.name == "nt" else "python")
STAMP = VENV / ".kincal-installed"


def ensure_env() -> None:
    digest = hashlib.sha256((ROOT / "pyproject.toml").read_bytes()).hexdigest()
    if STAMP.exists() and STAMP.read_text() == digest and PY.exists():
        return
    if not PY.exists():
        print(f"[setup] creating {VENV}", flush=True)
        venv.EnvBuilder(with_pip=True).create(VENV)
    print("[setup] installing kincal_pin and its dependencies (first run takes a minute)",
          flush=True)
    subprocess.run([str(PY), "-m", "pip", "install", "--quiet", "--disable-pip-version-check",
                    "-e", f"{ROOT}[test,view]"], check=True)
    STAMP.write_text(digest)


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in ("demo", "test"):
        print(__doc__)
        return 2
    ensure_env()
    if argv[0] == "demo":
        cmd = [str(BIN / "kincal"), "demo", *argv[1:]]
    else:
        cmd = [str(PY), "-m", "pytest", "-q", *argv[1:]]
    return subprocess.run(cmd, cwd=ROOT).returncode


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
