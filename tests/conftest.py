"""Shared test fixtures. Every random generator is seeded."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import settings

settings.register_profile("default", max_examples=200, deadline=None, derandomize=True)
settings.load_profile("default")

EXAMPLES_DIR = (
    Path(__file__).resolve().parents[1] / "src" / "antenna_metrology" / "config" / "examples"
)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261212)


@pytest.fixture
def examples_dir() -> Path:
    return EXAMPLES_DIR
