"""antmet hexapod: ik / fk JSON and limits."""

from __future__ import annotations

import json

import pytest


@pytest.fixture
def lab(run, tmp_path):
    run("twin", "init", tmp_path)
    return tmp_path / "seed-hexapod-lab.toml"


def test_ik_fk_round_trip(run, lab):
    r = run("hexapod", "ik", lab, "--pose", "1,2,203,0.5,0.2,0.1", "--json")
    doc = json.loads(r.output)
    assert doc["status"] == "ok" and len(doc["lengths_mm"]) == 6
    lengths = ",".join(repr(v) for v in doc["lengths_mm"])
    r = run("hexapod", "fk", lab, "--lengths", lengths, "--json")
    doc = json.loads(r.output)
    assert doc["status"] == "ok"
    assert doc["pose"]["z_mm"] == pytest.approx(203.0, abs=1e-9)
    assert doc["pose"]["rx_deg"] == pytest.approx(0.5, abs=1e-9)
    assert set(doc) >= {"pose", "iterations", "status"}


def test_ik_out_of_range_not_sent(run, lab):
    r = run("hexapod", "ik", lab, "--pose", "0,0,40,0,0,0", "--relative", "--json")
    doc = json.loads(r.output)
    assert doc["status"] == "out-of-range"
    assert doc["lengths_mm"] is None
    assert {v["limit"] for v in doc["violations"]} == {"strut_max_mm", "stroke_mm"}
    assert 0 < doc["nearest_reachable"]["fraction"] < 1


def test_workspace_plot(run, lab, tmp_path):
    png = tmp_path / "ws.png"
    r = run("hexapod", "workspace", lab, "--plot", png, "--json")
    assert r.exit_code == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads(r.output)["ranges"]["z_mm"]["max"] > 0


def test_bad_lengths(run, lab):
    r = run("hexapod", "fk", lab, "--lengths", "1,2,3", code=2)
    assert "expected 6 finite numbers" in r.stderr
