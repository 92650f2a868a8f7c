"""antmet export: rows of a monitor store over a time range (docs/monitor.md)."""

from __future__ import annotations

import numpy as np

from antenna_metrology.service.monitor import INPUT_STREAMS
from antenna_metrology.service.store import Store

T0 = 1_797_000_000.0


def _store(tmp_path):
    s = Store(tmp_path / "m.db", INPUT_STREAMS)
    n = 4
    t = T0 + np.arange(n) * 0.5
    s.append(
        {
            "wavelengths": {
                "source": np.full(n, "daq", dtype=object),
                "seq": np.arange(n),
                "arrived_s": t + 0.01,
                "t_s": t,
                "sensor": np.array(["L1"] * n, dtype=object),
                "wavelength_nm": 1550.0 + np.arange(n),
            }
        }
    )
    s.close()
    return tmp_path / "m.db"


def test_export_range_and_a_reversed_range_is_refused(run, tmp_path):
    db = _store(tmp_path)
    out = tmp_path / "w.csv"
    args = ["export", str(db), "--stream", "wavelengths", "-o", str(out)]
    r = run(*args, "--since", str(T0 + 0.5), "--until", str(T0 + 1.5))
    assert "wavelengths: 2 rows" in r.output  # [since, until): rows at +0.5 and +1.0 s
    # review of issue 11: since > until wrote an empty file
    out.unlink()
    r = run(*args, "--since", str(T0 + 2), "--until", str(T0), code=2)
    assert "--since" in r.stderr and "must be before --until" in r.stderr
    assert not out.exists()


def test_an_empty_or_foreign_sqlite_file_is_not_a_store(run, tmp_path):
    # review 5: a 0-byte file was opened as a store (export "no rows", dashboard 500s)
    import sqlite3

    empty = tmp_path / "empty.db"
    empty.write_bytes(b"")
    other = tmp_path / "other.db"
    con = sqlite3.connect(other)
    con.execute("CREATE TABLE x (a)")
    con.commit()
    con.close()
    for db in (empty, other):
        r = run("export", str(db), "-o", str(tmp_path / "out"), code=2)
        assert f"{db}: not a monitor store" in r.stderr
    assert not (tmp_path / "out").exists()
