"""Shared fixtures of the FBG tests: the seed lab compiled once per module."""

from __future__ import annotations

import pytest

from antenna_metrology import fbg as F
from antenna_metrology.twin.fbg_validation import seed_fbg


@pytest.fixture(scope="module")
def section():
    """The seed-fbg-lab ``[fbg]`` section (pydantic; tests may edit copies of it)."""
    return seed_fbg(redundant=False)  # the paper's Table 1 layout (six per leg)


@pytest.fixture(scope="module")
def model(section):
    return F.PlatformModel.from_config(section)


@pytest.fixture(scope="module")
def sensors(section):
    return F.SensorModel.from_config(section)


@pytest.fixture(scope="module")
def structure(section):
    return F.StructureModel.from_config(section)
