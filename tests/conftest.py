"""Shared fixtures: robots load once per session."""

from pathlib import Path

import pytest

import kincal_pin as kp

SHARED_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


@pytest.fixture(scope="session")
def ur10():
    return kp.load_robot("ur10")


@pytest.fixture(scope="session")
def panda():
    return kp.load_robot("panda")


@pytest.fixture(scope="session")
def cmm():
    return kp.load_robot("cmm3dof")
