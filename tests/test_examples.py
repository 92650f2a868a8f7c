"""Every worked example under ``examples/`` runs as a user runs it and passes its own checks.

Each example simulates with the twin, solves, compares with the truth against a
bound derived from physics and exits non-zero (``SystemExit`` with a message) if
the comparison fails, so running it is a test of the public API.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = sorted((Path(__file__).resolve().parents[1] / "examples").glob("*.py"))


def test_there_is_an_example_per_chain():
    chains = {p.name.split("_")[0] for p in EXAMPLES}
    assert {"psd", "fbg", "hexapod", "encoders"} <= chains, sorted(chains)


@pytest.mark.parametrize("script", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_example_runs_and_passes_its_checks(script, tmp_path):
    r = subprocess.run(
        [sys.executable, str(script), str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
        cwd=tmp_path,
    )
    assert r.returncode == 0, f"{script.name} failed:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    assert r.stdout.strip(), f"{script.name} printed nothing"
    pngs = list(tmp_path.glob("*.png"))
    assert pngs and all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs), pngs
