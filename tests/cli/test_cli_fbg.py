"""antmet fbg: simulate -> strain -> solve on the command line."""

from __future__ import annotations

import json

import numpy as np
import pytest


def test_chain(run, tmp_path):
    run("twin", "init", tmp_path)
    cfg = tmp_path / "seed-fbg-lab.toml"
    w, t, e, truth = (tmp_path / n for n in ("w.csv", "t.csv", "e.csv", "truth.csv"))
    r = run(
        "fbg",
        "simulate",
        cfg,
        "--pitch-deg",
        "0:60:30",
        "-o",
        w,
        "--temperatures-out",
        t,
        "--elevations-out",
        e,
        "--truth-out",
        truth,
        "--temperature-c",
        "23",
    )
    assert r.exit_code == 0, r.output
    s = tmp_path / "s.csv"
    assert run("fbg", "strain", cfg, w, "--temperatures", t, "-o", s).exit_code == 0
    r = run("fbg", "solve", cfg, s, "--elevations", e, "--json")
    doc = json.loads(r.output)
    assert doc["statuses"] == {"ok": 3}
    import csv

    with truth.open() as fh:
        rows = list(csv.DictReader(fh))
    for got, want in zip(doc["platform"], rows, strict=True):
        assert got["y_mm"] == pytest.approx(float(want["y_mm"]), abs=0.02)
    r = run("fbg", "placement", cfg, "--json")
    assert all(not v["singular"] for v in json.loads(r.output)["legs"].values())


def test_bad_inputs(run, tmp_path):
    run("twin", "init", tmp_path)
    cfg = tmp_path / "seed-fbg-lab.toml"
    r = run("fbg", "simulate", cfg, "--pitch-deg", "a:b", "-o", tmp_path / "x.csv", code=2)
    assert "START:STOP:STEP" in r.stderr
    bad = tmp_path / "s.csv"
    bad.write_text("t_s,sensor,strain,status\n0,legX-a,0.0,ok\n")
    r = run("fbg", "solve", cfg, bad, code=2)
    assert "legX-a" in r.stderr
    _ = np  # keep numpy import for the fixtures' style
