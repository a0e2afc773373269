#!/usr/bin/env python3
"""The tests at the two ends of the dependency ranges, and the constraints file.

    python3 scripts/check_versions.py --lowest  [PYTEST ARGS]   # every lower bound, exactly
    python3 scripts/check_versions.py --highest [PYTEST ARGS]   # the newest within the ranges
    python3 scripts/check_versions.py --freeze                  # constraints.txt from .venv

``--lowest`` and ``--highest`` create a virtual environment of their own (``.venv-lowest``,
``.venv-highest`` at the top of the repository, reused when the requirements are the same),
install there the wheel of a clean copy of the source tree with its dependencies and the
test extra (lowest: each dependency's lower bound pinned, ``name==X`` for ``name>=X``, and
what they need, and the test tools, at whatever version pip resolves for them; highest: the
newest release within each range, ``--upgrade``), print the versions of the direct
dependencies, and run
pytest against the installed package. Without pytest arguments, the whole suite.

``--freeze`` writes ``constraints.txt``: the exact version of every package that
kincal_pin and its ``test`` and ``dask`` extras need, as installed in ``.venv`` (the one
``scripts/dev.py test`` uses), walked through their requirements; ``scripts/dev.py`` and CI
install with it.
"""

from __future__ import annotations

import hashlib
import os
import re
import subprocess
import sys
import tomllib
import venv
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import dev  # noqa: E402  (scripts/dev.py: the wheel build and pip, shared)

ROOT = dev.ROOT
#: name[extras] op version — the form of every requirement in pyproject.toml
_REQ = re.compile(r"^\s*([A-Za-z0-9_.-]+)(\[[^\]]*\])?\s*(.*?)\s*(;.*)?$")


def requirements() -> tuple[list[str], list[str]]:
    """The dependencies and the test extra of pyproject.toml, as written."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    return list(project["dependencies"]), list(project["optional-dependencies"]["test"])


def lowest(reqs: list[str]) -> list[str]:
    """Each requirement with its lower bound pinned: ``pin>=4.0,<5`` -> ``pin==4.0``."""
    out = []
    for r in reqs:
        m = _REQ.match(r)
        name, extras, spec = m.group(1), m.group(2) or "", m.group(3)
        low = re.search(r">=\s*([^,\s]+)", spec)
        out.append(f"{name}{extras}=={low.group(1)}" if low else r)
    return out


def _name(req: str) -> str:
    return re.sub(r"[-_.]+", "-", _REQ.match(req).group(1)).lower()


def run(which: str, pytest_args: list[str]) -> int:
    env_dir = ROOT / f".venv-{which}"
    py = env_dir / "bin" / "python"
    reqs, test = requirements()
    wanted = (lowest(reqs) if which == "lowest" else reqs) + test
    stamp = env_dir / ".kincal-requirements"
    digest = hashlib.sha256("\n".join(wanted).encode()).hexdigest()
    if not py.exists():
        print(f"[versions] creating {env_dir}", flush=True)
        venv.EnvBuilder(with_pip=True, clear=True).create(env_dir)
    if not stamp.exists() or stamp.read_text() != digest or which == "highest":
        print(f"[versions] installing the {which} versions: {' '.join(wanted)}", flush=True)
        dev.pip("install", "setuptools>=68", "wheel", py=py)
        dev.pip("install", *(["--upgrade", "--upgrade-strategy", "eager"]
                             if which == "highest" else []), *wanted, py=py)
        stamp.write_text(digest)
    wheelhouse = env_dir / "wheelhouse"
    for old in wheelhouse.glob("*.whl"):
        old.unlink()
    wheel = dev.build_wheel(wheelhouse, py=py)
    dev.pip("install", "--force-reinstall", "--no-deps", str(wheel), py=py)
    names = sorted({_name(r) for r in reqs})
    shown = subprocess.run([str(py), "-c", (
        "import importlib.metadata as m, sys\n"
        "print(' '.join(f'{n}=={m.version(n)}' for n in sys.argv[1:]))"), *names],
        capture_output=True, text=True, check=True).stdout.strip()
    print(f"[versions] {which}: {shown}", flush=True)
    env = dict(os.environ, KINCAL_TEST_INSTALLED="1")
    return subprocess.run([str(env_dir / "bin" / "pytest"), "-q", *pytest_args],
                          cwd=ROOT, env=env).returncode


def freeze() -> int:
    """constraints.txt from the packages .venv has, walked from kincal_pin[test,dask]."""
    code = r"""
import importlib.metadata as m, re, sys
from packaging.requirements import Requirement
from packaging.markers import default_environment
def norm(n): return re.sub(r"[-_.]+", "-", n).lower()
seen, todo = {}, [("kincal_pin", {"test", "dask"})]
while todo:
    name, extras = todo.pop()
    dist = m.distribution(name)
    key = norm(dist.metadata["Name"])
    if key != "kincal-pin":
        seen[key] = dist.version
    for text in dist.requires or []:
        r = Requirement(text)
        env = dict(default_environment())
        if r.marker is not None and not any(r.marker.evaluate({**env, "extra": e})
                                             for e in (extras or {""})):
            continue
        if norm(r.name) not in seen:
            todo.append((r.name, set(r.extras)))
print("\n".join(f"{k}=={v}" for k, v in sorted(seen.items())))
"""
    out = subprocess.run([str(dev.PY), "-c", code], capture_output=True, text=True, check=True)
    text = ("# The exact versions the tests ran with (scripts/dev.py test and CI install them).\n"
            "# Written by: python3 scripts/check_versions.py --freeze (from .venv); the ranges\n"
            "# are in pyproject.toml, their two ends tested by check_versions.py\n"
            "# --lowest/--highest.\n"
            + out.stdout)
    (ROOT / "constraints.txt").write_text(text)
    print(f"[versions] wrote constraints.txt ({len(out.stdout.splitlines())} packages)")
    return 0


def main(argv: list[str]) -> int:
    if argv[:1] == ["--freeze"]:
        return freeze()
    if argv[:1] not in (["--lowest"], ["--highest"]):
        print(__doc__)
        return 2
    return run(argv[0][2:], argv[1:])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
