from __future__ import annotations

import tomllib

import pytest

from antenna_metrology.config import example_text, parse_config
from antenna_metrology.psd import Layout


def layout_of(name: str) -> Layout:
    return Layout.from_config(parse_config(tomllib.loads(example_text(name))).psd)


@pytest.fixture(scope="session")
def table2() -> Layout:
    return layout_of("seed-psd-table2")


@pytest.fixture(scope="session")
def experiment() -> Layout:
    return layout_of("seed-psd-experiment")


@pytest.fixture(scope="session")
def telescope() -> Layout:
    return layout_of("telescope-110m")
