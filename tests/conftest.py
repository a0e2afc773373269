"""Shared fixtures: robots load once per session.

The suite tests the installed package (``scripts/dev.py test`` builds the wheel and installs
it non-editable): importing kincal_pin from the source tree is refused unless
``KINCAL_TEST_SOURCE=1`` says that is meant (a developer's quick loop).
"""

import os
from pathlib import Path

import pytest

import kincal_pin as kp

ROOT = Path(__file__).resolve().parents[1]
#: real data sets copied into the repository (provenance in tests/data/real/README.md)
REAL_DATA = ROOT / "tests" / "data" / "real"

if (Path(kp.__file__).resolve().is_relative_to(ROOT / "kincal_pin")
        and os.environ.get("KINCAL_TEST_SOURCE") != "1"):
    raise pytest.UsageError(
        f"kincal_pin was imported from the source tree ({kp.__file__}), not from an installed "
        "wheel: run the tests with `python3 scripts/dev.py test` (or set KINCAL_TEST_SOURCE=1 "
        "to test the sources on purpose)")


@pytest.fixture(scope="session")
def ur10():
    return kp.load_robot("ur10")


@pytest.fixture(scope="session")
def panda():
    return kp.load_robot("panda")


@pytest.fixture(scope="session")
def cmm():
    return kp.load_robot("cmm3dof")


@pytest.fixture(autouse=True)
def _exported_urdfs_agree_with_a_second_parser(monkeypatch):
    """Every URDF a test exports (``kincal_pin.export.export_urdf``, which the result's
    ``export_urdf`` and the CLI call) must load in yourdfpy, a second, independent parser, with
    the link placements plain Pinocchio gives at random configurations (``oracle``)."""
    from kincal_pin import export

    from oracle import second_parser_mismatch

    written = []
    real = export.export_urdf

    def recording(*args, **kw):
        out = real(*args, **kw)
        written.append(Path(out.path))
        return out
    monkeypatch.setattr(export, "export_urdf", recording)
    yield
    for path in written:
        if path.exists():  # (a test may remove what it wrote)
            worst = second_parser_mismatch(path)
            assert worst < 1e-9, f"{path}: yourdfpy and Pinocchio differ by {worst:.3g}"


#: a test over this many seconds of its own (call) time belongs under the ``slow`` marker
SLOW_S = 30.0


def pytest_terminal_summary(terminalreporter):
    """Name the tests that ran over SLOW_S without the ``slow`` marker (pyproject.toml
    registers it; CI runs every test, ``-m 'not slow'`` leaves them out)."""
    over = [r for r in terminalreporter.stats.get("passed", []) + terminalreporter.stats.get(
            "failed", []) if r.when == "call" and r.duration > SLOW_S and "slow" not in r.keywords]
    if over:
        terminalreporter.write_line(
            f"tests over {SLOW_S:g} s without the slow marker: " + ", ".join(
                f"{r.nodeid} ({r.duration:.0f} s)" for r in over), yellow=True)
