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


@pytest.fixture
def imports_numba():
    """``imports_numba(code)``: whether running ``code`` in a fresh interpreter leaves
    numba imported (the code must succeed; its stderr is shown if not)."""
    import subprocess
    import sys

    def run(code: str) -> bool:
        probe = code + "\nimport sys\nprint('numba' in sys.modules)\n"
        out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
        assert out.returncode == 0, out.stderr
        return out.stdout.strip().splitlines()[-1] == "True"

    return run


class CountingPipeline:
    """A pipeline for the monitor's tests that counts the readings it is given.

    ``checkpoint_s``: the monitor checkpoints its state that often (0: with every batch,
    as for a pipeline without the attribute, service/monitor.py).
    """

    def __init__(self, state, checkpoint_s: float = 0.0):
        self.output_streams = {}
        self.checkpoint_s = checkpoint_s
        self.seen = int(state.get("counting", {}).get("seen", 0))

    def step(self, readings, *, truth, now_s):
        from antenna_metrology.pipeline.base import Step

        self.seen += sum(len(c["seq"]) for c in readings.values())
        return Step()

    def state(self):
        return {"counting": {"seen": self.seen}}

    def command(self, name, **kw):
        return {"ok": True}


@pytest.fixture
def counting_pipeline():
    """:class:`CountingPipeline`, the class (tests build it with their store's state)."""
    return CountingPipeline


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    """Say loudly when the browser tests did not run (a skip is easy to miss)."""
    skipped = [
        r for r in terminalreporter.stats.get("skipped", []) if "tests/browser" in str(r.nodeid)
    ]
    if skipped:
        reason = str(skipped[0].longrepr[-1]) if isinstance(skipped[0].longrepr, tuple) else ""
        terminalreporter.write_sep(
            "=",
            f"BROWSER TESTS SKIPPED ({len(skipped)}): {reason.removeprefix('Skipped: ')}",
            yellow=True,
        )
