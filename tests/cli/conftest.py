"""The CLI tests' runner: click's, errors not caught so that a crash fails loudly.

``run(*args)`` asserts the exit code (0 unless ``code=`` says otherwise) and shows
the command's stdout and stderr when it differs, so no test can ignore a failed
command.
"""

from __future__ import annotations

import pytest
from click.testing import CliRunner

from antenna_metrology.cli.main import cli


@pytest.fixture
def run():
    runner = CliRunner()

    def _run(*args, code: int = 0):
        r = runner.invoke(cli, [str(x) for x in args], catch_exceptions=False)
        assert r.exit_code == code, (
            f"antmet {' '.join(map(str, args))}: exit {r.exit_code}, expected {code}\n"
            f"stdout: {r.stdout[-2000:]}\nstderr: {r.stderr[-2000:]}"
        )
        return r

    return _run
