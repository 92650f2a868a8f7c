"""antmet encoders: simulate -> analyze JSON -> model TOML."""

from __future__ import annotations

import json
import tomllib


def test_chain(run, tmp_path):
    run("twin", "init", tmp_path)
    cfg = tmp_path / "seed-elevation-lab.toml"
    log = tmp_path / "log.csv"
    assert (
        run("encoders", "simulate", "--preset", "seed-lab", "--drive", "dual", "-o", log).exit_code
        == 0
    )
    r = run("encoders", "analyze", log, "--config", cfg, "--json", "--report", tmp_path / "r.html")
    doc = json.loads(r.output)
    for err in ("backlash", "bearing", "motor_b"):
        for seg in ("up", "down", "cycle"):
            assert set(doc[err][seg]) >= {"mean_deg", "std_deg", "max_deg"}
    assert (tmp_path / "r.html").read_text().count("data:image/png;base64") == 3
    out = tmp_path / "corr.toml"
    assert run("encoders", "model", log, "--config", cfg, "-o", out).exit_code == 0
    corr = tomllib.loads(out.read_text())["correction"]
    assert set(corr["tpoint_arcsec"]) == {"IE", "ECEC", "ECES"}
    assert len(corr["table"]["up_deg"]) == len(corr["table"]["elevation_deg"])


def test_bad_log_exit_2(run, tmp_path):
    run("twin", "init", tmp_path)
    log = tmp_path / "bad.csv"
    log.write_text("t_s,d_counts\n0,1\n0.01,1.5\n")
    r = run("encoders", "analyze", log, "--config", tmp_path / "seed-elevation-lab.toml", code=2)
    assert "expected an integer" in r.stderr
