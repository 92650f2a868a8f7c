"""``antmet twin poses`` and ``antmet compare`` end to end (issue 15, item 1)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from antenna_metrology.twin.compare import GAUSS_1SIGMA


def test_cli_twin_poses_simulate_solve_compare(run, tmp_path, examples_dir):
    cfg = examples_dir / "telescope-110m.toml"
    truth, spots, est = tmp_path / "truth.csv", tmp_path / "spots.csv", tmp_path / "est.csv"
    spec = "x_mm=-1:1,y_mm=-1:1,z_mm=-1:1,rx_deg=-0.01:0.01,ry_deg=-0.01:0.01,rz_deg=-0.01:0.01"
    run("twin", "poses", "--random", 200, "--range", spec, "-o", truth)
    run("psd", "simulate", cfg, "--poses", truth, "--relative", "-o", spots, "--seed", 3)
    run("psd", "solve", cfg, spots, "-o", est)
    r = run("compare", truth, est, "--truth-relative", "--config", cfg, "--json")
    doc = json.loads(r.stdout)
    assert doc["n"] == 200
    for d in doc["dofs"]:
        # the ML solver's sigma is the CRLB and it reaches it: 68 % +- 4 SE (3.3 % each)
        assert abs(d["coverage"] - GAUSS_1SIGMA) < 4 * d["coverage_se"], d
        assert d["rms"] < 2 * d["mean_sigma"]
    # review 5: a key never names another unit than the numbers' ("x_mm" beside "um")
    assert [(d["name"], d["column"], d["unit"]) for d in doc["dofs"][:4]] == [
        ("x", "x_mm", "um"), ("y", "y_mm", "um"), ("z", "z_mm", "um"), ("rx", "rx_deg", "arcsec")
    ]  # fmt: skip
    # relative truth against absolute estimates, not said: the nominal 6 m shows, with a hint
    r = run("compare", truth, est)
    assert "is one table relative to nominal" in r.stderr
    r = run("compare", truth, est, "--truth-relative", code=2)
    assert "give --config" in r.stderr
    r = run("twin", "poses", "--grid", "x_mm=0:1:0.5", "--random", 3, "-o", truth, code=2)
    assert "exactly one of" in r.stderr


def test_elevation_profile_has_no_sag_at_pitch_zero_and_grows(run, tmp_path, examples_dir):
    pytest.importorskip("Pynite")
    cfg = examples_dir / "telescope-110m.toml"
    out = tmp_path / "el.csv"
    r = run("twin", "poses", "--pitch-deg", "0:90:30", "--config", cfg, "-o", out, "--json")
    assert json.loads(r.stdout)["pitch_deg"] == [0, 30, 60, 90]
    from antenna_metrology.io import read_table
    from antenna_metrology.io.formats import SCHEMAS

    t = read_table(out, SCHEMAS["poses"]).columns
    sag = np.hypot(t["y_mm"], t["z_mm"])
    assert sag[0] < 1e-9  # docs/conventions.md: the twin's sag is zero at pitch 0
    assert np.all(np.diff(sag) > 0)  # and grows with the pitch


def test_a_unit_slip_is_warned_whichever_sign_and_statuses_are_checked(run, tmp_path):
    # review 5: the relative/absolute warning fired only for +6000 mm, and --status bogus
    # was "every matched estimate was left out"
    from antenna_metrology.config import example_text

    cfg = tmp_path / "t.toml"
    cfg.write_text(example_text("telescope-110m"))
    truth, spots, est = tmp_path / "truth.csv", tmp_path / "spots.csv", tmp_path / "est.csv"
    run("twin", "poses", "--random", 5, "--range", "x_mm=-1:1", "-o", truth)
    run("psd", "simulate", cfg, "--poses", truth, "--relative", "-o", spots)
    run("psd", "solve", cfg, spots, "-o", est, "--relative")  # both relative ...
    # ... but the estimate declared absolute: z bias -6000 mm
    r = run("compare", truth, est, "--truth-relative", "--config", cfg)
    assert "a bias of" in r.stderr and "(given: --truth-relative)" in r.stderr
    r = run("compare", truth, est, "--status", "ok,bogus", code=2)
    assert "unknown: ['bogus']" in r.stderr


def test_frames_whose_times_disagree_are_warned_about(run, tmp_path):
    # review 5: an estimate with every t_s shifted by 100 s was compared silently
    import csv

    truth, est = tmp_path / "truth.csv", tmp_path / "est.csv"
    run("twin", "poses", "--random", 4, "--range", "x_mm=-1:1", "-o", truth)
    with truth.open() as fh:
        rows = list(csv.reader(fh))
    for r in rows[1:]:
        r[1] = str(float(r[1]) + 100.0)
    with est.open("w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    r = run("compare", truth, est, "--truth-relative", "--estimate-relative")
    assert "differs by up to 100 s" in r.stderr
    r = run("compare", truth, truth, "--truth-relative", "--estimate-relative")
    assert "differs" not in r.stderr
