"""antmet archive import / query (docs/formats.md, "Archive")."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("duckdb")

from antenna_metrology.io import ENCODER_LOG, write_table
from antenna_metrology.io.archive import parse_time

EPOCH = parse_time("2026-12-12T21:59:30Z")


def _log(tmp_path):
    t = np.arange(6000) / 100.0
    cols = {
        "t_s": t,
        "a_counts": (t * 1000).astype(np.int64),
        "d_counts": (t * 77).astype(np.int64),
    }
    return write_table(tmp_path / "log.csv", ENCODER_LOG, cols)


def test_cli_import_and_query(run, tmp_path):
    log = _log(tmp_path)
    arch = tmp_path / "A"
    r = run(
        "archive",
        "import",
        log,
        "--stream",
        "encoders",
        "--to",
        arch,
        "--epoch",
        "2026-12-12T21:59:30Z",
        "--json",
    )
    assert '"parts": 2' in r.output
    out = tmp_path / "q.parquet"
    run(
        "archive",
        "query",
        arch,
        "--stream",
        "encoders",
        "--since",
        "2026-12-12T22:00:00Z",
        "--every",
        "1s",
        "-o",
        out,
    )
    import pyarrow.parquet as pq

    t = pq.read_table(out).to_pydict()
    assert t["n"] == [100] * 30 and t["t_s"][0] == EPOCH + 30.0
    r = run("archive", "query", arch, "--stream", "encoders", "--every", "soon", code=2)
    assert "--every: expected a duration" in r.stderr


def test_query_rows_on_screen_are_dated_and_counted(run, tmp_path):
    arch = tmp_path / "A"
    run("archive", "import", _log(tmp_path), "--stream", "encoders", "--to", arch,
        "--epoch", "2026-12-12T21:59:30Z")  # fmt: skip
    r = run("archive", "query", arch, "--stream", "encoders", "--since", "2026-12-12T22:00:00Z")
    lines = r.output.splitlines()
    assert lines[0].startswith("3000 rows of encoders")  # 30 s of the 60 s log at 100 Hz
    assert lines[1].startswith("  t 2026-12-12T22:00:00.000Z, a_counts=30000")
    assert lines[-1] == "  ... 2995 more (-o FILE writes them all)"
