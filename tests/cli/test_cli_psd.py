"""antmet psd: the optical chain end to end on the command line."""

from __future__ import annotations

import json

import pytest


@pytest.fixture
def cfg(run, tmp_path):
    run("twin", "init", tmp_path / "cfg")
    return tmp_path / "cfg"


def test_simulate_solve_round_trip(run, cfg, tmp_path):
    poses = tmp_path / "p.csv"
    poses.write_text(
        "frame,t_s,x_mm,y_mm,z_mm,rx_deg,ry_deg,rz_deg,status\n"
        "10,0,1,0.5,1.5,0.01,0.02,0.03,ok\n11,0.1,0,0,0,0,0,0,ok\n"
    )
    spots = tmp_path / "s.csv"
    r = run(
        "psd",
        "simulate",
        cfg / "telescope-110m.toml",
        "--poses",
        poses,
        "--relative",
        "--noise-um",
        "0",
        "-o",
        spots,
    )
    assert r.exit_code == 0, r.output
    out = tmp_path / "out.csv"
    r = run("psd", "solve", cfg / "telescope-110m.toml", spots, "-o", out, "--json")
    assert r.exit_code == 0, r.output
    doc = json.loads(r.output)
    assert doc["statuses"] == {"ok": 2}
    p0 = doc["poses"][0]
    assert p0["frame"] == 10
    assert p0["x_mm"] == pytest.approx(1.0, abs=1e-9) and p0["z_mm"] == pytest.approx(6001.5)
    assert out.read_text().splitlines()[0].endswith("srz_deg")


def test_crlb_json_shape(run, cfg):
    r = run(
        "psd",
        "crlb",
        cfg / "telescope-110m.toml",
        "--pose",
        "0,0,6000,0,0,0",
        "--noise-um",
        "1",
        "--json",
    )
    doc = json.loads(r.output)
    assert set(doc["sigma"]) == {"x_mm", "y_mm", "z_mm", "rx_deg", "ry_deg", "rz_deg"}
    assert doc["condition"] > 0


def test_bad_input_exit_2(run, cfg, tmp_path):
    r = run("psd", "crlb", cfg / "telescope-110m.toml", "--pose", "0,0,6000", code=2)
    assert "expected 6 finite numbers" in r.stderr
    r = run("psd", "solve", cfg / "seed-fbg-lab.toml", tmp_path / "nope.csv", code=2)
    assert "no [psd] section" in r.stderr
    spots = tmp_path / "s.csv"
    spots.write_text("frame,t_s,detector,beam,u_mm,v_mm\n0,0,psdX,b11,0,0\n")
    r = run("psd", "solve", cfg / "telescope-110m.toml", spots, code=2)
    assert "detector 'psdX' is not in the configuration" in r.stderr


def test_fit_beams_writes_loadable_fragment(run, tmp_path):
    cal = tmp_path / "cal.csv"
    rows = ["beam,x_mm,y_mm,z_mm"]
    for i in range(10):
        rows.append(f"l1,{0.01 * i},{-0.02 * i},{1.0 * i}")
        rows.append(f"l2,{1 + 0.03 * i},{0.0},{1.0 * i}")
    cal.write_text("\n".join(rows) + "\n")
    frag = tmp_path / "beams.toml"
    r = run("psd", "fit-beams", cal, "-o", frag, "--json")
    assert r.exit_code == 0, r.output
    doc = json.loads(r.output)
    assert doc["beams"]["l1"]["rms_mm"] < 1e-12
    import tomllib

    beams = tomllib.loads(frag.read_text())["psd"]["beams"]
    assert [b["name"] for b in beams] == ["l1", "l2"]


def test_design_writes_valid_config(run, tmp_path):
    out = tmp_path / "array.toml"
    r = run("psd", "design", "--detectors", "3", "-o", out, "--json")
    assert r.exit_code == 0
    assert json.loads(r.output)["met"] is True
    r = run("config", "check", out)
    assert r.exit_code == 0, r.stderr
