"""Shared fixtures for the worlds tests: the shipped missions and a minimal valid mission text."""

from __future__ import annotations

import pytest
from worlds_testdata import MISSIONS_DIR  # noqa: E402


@pytest.fixture(scope="session")
def window_mission():
    from flightsamp.worlds import load_mission

    return load_mission(MISSIONS_DIR / "window.toml")


@pytest.fixture(scope="session")
def window_checker(window_mission):
    from flightsamp.worlds.feasibility import FeasibilityChecker

    fc = FeasibilityChecker.from_mission(window_mission)
    yield fc
    fc.close()
