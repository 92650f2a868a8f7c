"""``antmet dashboard`` and the monitor's --http / --fault options: bad arguments exit 2."""

from __future__ import annotations

import pytest

pytest.importorskip("fastapi")


def test_a_token_file_readable_by_others_or_too_short_is_refused(run, tmp_path):
    from antenna_metrology.service.monitor import INPUT_STREAMS
    from antenna_metrology.service.store import Store

    Store(tmp_path / "m.db", INPUT_STREAMS).close()  # a store (the token is checked after it)
    tok = tmp_path / "token"
    tok.write_text("a-long-enough-token-here\n")
    tok.chmod(0o644)
    r = run("dashboard", tmp_path / "m.db", "--http-token-file", tok, code=2)
    assert "readable by others" in r.stderr and "chmod 600" in r.stderr
    tok.write_text("short\n")
    tok.chmod(0o600)
    r = run("dashboard", tmp_path / "m.db", "--http-token-file", tok, code=2)
    assert "at least 16 characters" in r.stderr
    r = run("dashboard", tmp_path / "m.db", "--http-token-file", tmp_path / "none", code=2)
    assert "cannot read" in r.stderr


def test_bad_addresses_and_faults_are_refused_before_anything_starts(run, tmp_path, examples_dir):
    cfg = examples_dir / "telescope-110m.toml"
    r = run("dashboard", tmp_path / "m.db", "--http", "localhost", code=2)
    assert "HOST:PORT" in r.stderr
    r = run("dashboard", tmp_path / "none.db", code=2)
    assert "no such store" in r.stderr
    store = tmp_path / "s.db"
    for bad in ("stuck:leg1-a", "melt:leg1-a@3", "stuck:@3", "stuck:leg1-a@-1", "spike:a@1+0"):
        r = run("monitor", cfg, "--store", store, "--fault", bad, code=2)
        assert "KIND:SENSOR@START_S" in r.stderr, bad
    r = run("monitor", cfg, "--store", store, "--source", "tcp", "--fault", "stuck:a@1", code=2)
    assert "--fault is for --source twin" in r.stderr
    r = run("monitor", cfg, "--store", store, "--http-token-file", tmp_path / "t", code=2)
    assert "needs --http" in r.stderr
    r = run("monitor", cfg, "--store", store, "--fault", "stuck:nope@5", code=2)
    assert "no sensor 'nope'" in r.stderr and "leg1-a" in r.stderr
    for bad in ("700", "62.5"):  # not a whole divisor of the hour
        r = run("monitor", cfg, "--store", store, "--roll-over-every", bad, code=2)
        assert "divisor of 3600 s" in r.stderr and bad in r.stderr
    r = run("monitor", cfg, "--store", store, "--roll-over-every", "30", code=2)
    assert "--roll-over-every" in r.stderr
    assert not store.exists()  # refused before the store was made


def test_a_refused_store_leaves_no_lock_file(run, tmp_path, examples_dir):
    # review 5: "monitor --store truth.csv" was refused but left truth.csv.lock behind
    bad = tmp_path / "truth.csv"
    bad.write_text("frame,t_s\n0,0\n")
    r = run("monitor", examples_dir / "telescope-110m.toml", "--store", bad, code=2)
    assert "not a usable store" in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["truth.csv"]
