"""The CLI tests' runner: click's, errors not caught so that a crash fails loudly."""

from __future__ import annotations

import pytest
from click.testing import CliRunner

from antenna_metrology.cli.main import cli


@pytest.fixture
def run():
    runner = CliRunner()
    return lambda *a: runner.invoke(cli, [str(x) for x in a], catch_exceptions=False)
