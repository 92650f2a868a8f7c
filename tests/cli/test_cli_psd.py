"""antmet psd: the optical chain end to end on the command line."""

from __future__ import annotations

import csv
import json
import tomllib

import numpy as np
import pytest

from antenna_metrology.config import load_config
from antenna_metrology.frames import POSE_FIELDS, compose
from antenna_metrology.psd import Layout, crlb

POSES_CSV = (
    "frame,t_s,x_mm,y_mm,z_mm,rx_deg,ry_deg,rz_deg,status\n"
    "10,0,1,0.5,1.5,0.01,0.02,0.03,ok\n11,0.1,0,0,0,0,0,0,ok\n"
)
DISPLACEMENTS = np.array([[1, 0.5, 1.5, 0.01, 0.02, 0.03], [0, 0, 0, 0, 0, 0]])


@pytest.fixture
def cfg(run, tmp_path):
    run("twin", "init", tmp_path / "cfg")
    return tmp_path / "cfg"


@pytest.fixture
def telescope(cfg):
    return Layout.from_config(load_config(cfg / "telescope-110m.toml").psd)


def _read_csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _simulate(run, cfg, tmp_path, *extra):
    poses = tmp_path / "p.csv"
    poses.write_text(POSES_CSV)
    spots = tmp_path / "s.csv"
    r = run(
        "psd", "simulate", cfg / "telescope-110m.toml", "--poses", poses, "--relative",
        "--noise-um", "0", "-o", spots, "--json", *extra,
    )  # fmt: skip
    return spots, json.loads(r.output)


def test_simulate_solve_round_trip(run, cfg, tmp_path, telescope):
    spots, sim = _simulate(run, cfg, tmp_path)
    # telescope-110m: 4 detectors see 3 beams each at these poses, exact spots
    assert sim == {
        "output": str(spots),
        "frames": 2,
        "readings": 24,
        "lost": 0,
        "off_detector": 0,
        "frames_off_detector": 0,
        "spots_at_nominal": 12,
        "plot": None,
    }
    out = tmp_path / "out.csv"
    r = run("psd", "solve", cfg / "telescope-110m.toml", spots, "-o", out, "--json")
    doc = json.loads(r.output)
    assert doc["frames"] == 2 and doc["method"] == "ml" and doc["statuses"] == {"ok": 2}
    assert doc["alternatives"] == {} and doc["problems"] == {}
    truth = compose(telescope.body_nominal, DISPLACEMENTS)
    # exact spots: the pose to round-off (test_end_to_end.py bounds it at 1e-4 sigma)
    for row, frame, want in zip(doc["poses"], (10, 11), truth, strict=True):
        assert row["frame"] == frame and row["status"] == "ok"
        np.testing.assert_allclose([row[k] for k in POSE_FIELDS], want, atol=1e-8)
    rows = _read_csv(out)
    sig_cols = ["s" + k for k in POSE_FIELDS]
    fit_cols = ["chi2", "dof", "p_value", "rejected"]
    assert list(rows[0]) == ["frame", "t_s", *POSE_FIELDS, "status", *fit_cols, *sig_cols]
    # exact spots: chi2 ~ 0 on 2 x 12 - 6 degrees of freedom, p = 1
    assert [int(r["dof"]) for r in rows] == [18, 18]
    assert all(float(r["chi2"]) < 1e-9 and float(r["p_value"]) == 1.0 for r in rows)
    assert [int(r["frame"]) for r in rows] == [10, 11]
    # the one-sigma columns are the Cramer-Rao bound at the solution (configured noise)
    bound = crlb(telescope, truth)
    got = np.array([[float(r["s" + k]) for k in POSE_FIELDS] for r in rows])
    np.testing.assert_allclose(got, bound.sigma, rtol=1e-6)


def test_solve_and_simulate_plots(run, cfg, tmp_path):
    pytest.importorskip("matplotlib")
    spots_png = tmp_path / "spots.png"
    spots, sim = _simulate(run, cfg, tmp_path, "--plot", spots_png)
    assert sim["plot"] == str(spots_png) and spots_png.read_bytes()[:4] == b"\x89PNG"
    truth = tmp_path / "truth.csv"
    lay = Layout.from_config(load_config(cfg / "telescope-110m.toml").psd)
    poses = compose(lay.body_nominal, DISPLACEMENTS)
    truth.write_text(
        "frame,t_s," + ",".join(POSE_FIELDS) + ",status\n"
        + "".join(
            f"{f},{t},{','.join(repr(float(v)) for v in p)},ok\n"
            for f, t, p in zip((10, 11), (0.0, 0.1), poses, strict=True)
        )
    )  # fmt: skip
    png = tmp_path / "err.png"
    r = run("psd", "solve", cfg / "telescope-110m.toml", spots, "--plot", png, "--truth", truth,
            "--json")  # fmt: skip
    assert json.loads(r.output)["plot"] == str(png) and png.read_bytes()[:4] == b"\x89PNG"
    truth.write_text("frame,t_s," + ",".join(POSE_FIELDS) + ",status\n10,0,0,0,0,0,0,0,ok\n")
    r = run("psd", "solve", cfg / "telescope-110m.toml", spots, "--plot", png, "--truth", truth,
            code=2)  # fmt: skip
    assert "no truth for frame(s) [11]" in r.stderr


def test_crlb_json_values(run, cfg, telescope):
    r = run(
        "psd", "crlb", cfg / "telescope-110m.toml", "--pose", "0,0,6000,0,0,0",
        "--noise-um", "1", "--json",
    )  # fmt: skip
    doc = json.loads(r.output)
    want = crlb(telescope, [0, 0, 6000.0, 0, 0, 0], noise_um=1.0)
    assert list(doc["sigma"]) == list(POSE_FIELDS)
    np.testing.assert_allclose([doc["sigma"][k] for k in POSE_FIELDS], want.sigma, rtol=1e-12)
    assert doc["condition"] == pytest.approx(float(want.condition), rel=1e-12)
    assert doc["n_spots"] == 12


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
    r = run("psd", "fit-beams", cal, "-o", frag, "--json", "--upstream-mm", "100")
    doc = json.loads(r.stdout)
    # without --config the beams' detectors are unknown: said on stderr
    assert "has no 'detector' keys" in r.stderr and "--config" in r.stderr
    assert doc["method"] == "tls"
    for name, d in (("l1", [0.01, -0.02, 1.0]), ("l2", [0.03, 0.0, 1.0])):
        b = doc["beams"][name]
        # points exactly on the lines: the direction to round-off, no residual
        np.testing.assert_allclose(b["direction"], np.array(d) / np.linalg.norm(d), atol=1e-12)
        assert b["rms_mm"] < 1e-12 and b["points"] == 10 and b["outliers"] == 0
    # TLS origin: the centroid of the points (i = 4.5)
    np.testing.assert_allclose(doc["beams"]["l2"]["origin_mm"], [1.135, 0.0, 4.5], atol=1e-12)
    beams = tomllib.loads(frag.read_text())["psd"]["beams"]
    assert [b["name"] for b in beams] == ["l1", "l2"]
    # written origins lie 100 mm upstream of the centroid
    d2 = np.array([0.03, 0.0, 1.0]) / np.linalg.norm([0.03, 0.0, 1.0])
    np.testing.assert_allclose(beams[1]["origin_mm"], [1.135, 0.0, 4.5] - 100 * d2, atol=1e-9)


def test_design_writes_valid_config(run, tmp_path):
    out = tmp_path / "array.toml"
    # fewer samples than the default 10 064 to keep the test short
    r = run("psd", "design", "--detectors", "4", "--samples", "2000", "-o", out, "--json")
    doc = json.loads(r.stdout)
    # fewer samples than the default weaken the claim: said, not silent
    assert "--samples 2000: the claim is checked at 2001 poses only" in r.stderr
    assert doc["met"] is True and doc["output"] == str(out)
    c = doc["chosen"]
    # docs/psd.md: 4 detectors, 196 beams at 5 deg; 2 deg was tried first and missed
    assert (c["n_detectors"], c["beams"], c["inclination_deg"]) == (4, 196, 5.0)
    assert [t["inclination_deg"] for t in doc["tried"]] == [2.0, 5.0]
    assert not doc["tried"][0]["meets_target"] and c["min_spots_per_detector"] >= 3
    assert max(c["worst_sigma"][k] for k in ("x_mm", "y_mm", "z_mm")) <= 0.005
    assert c["covered_fraction"] == 1.0 and c["samples"] == 2001 and c["spot_radius_mm"] == 1.0
    assert c["readings_per_psd_per_pose"] == 9 and c["pose_rate_hz"] >= 100.0
    run("config", "check", out)
    lay = Layout.from_config(load_config(out).psd)
    assert len(lay.beam_names) == 196 and lay.detector_names == ("psd1", "psd2", "psd3", "psd4")


def test_design_infeasible_pose_rate_exits_3(run):
    r = run(
        "psd", "design", "--detectors", "4", "--samples", "300", "--pose-rate-hz", "5000",
        code=3,
    )  # fmt: skip
    assert "refused" in r.stderr and "does NOT meet" in r.stdout


def test_plots_create_their_folder_and_truth_relative(run, cfg, tmp_path):
    pytest.importorskip("matplotlib")
    spots_png = tmp_path / "new" / "deeper" / "spots.png"
    spots, _ = _simulate(run, cfg, tmp_path, "--plot", spots_png)
    assert spots_png.read_bytes()[:4] == b"\x89PNG"
    truth = tmp_path / "truth_rel.csv"
    truth.write_text(POSES_CSV)  # displacements from body_nominal
    png = tmp_path / "other" / "err.png"
    r = run("psd", "solve", cfg / "telescope-110m.toml", spots, "--plot", png, "--truth", truth,
            "--relative", "--json")  # fmt: skip
    assert json.loads(r.output)["plot"] == str(png) and png.read_bytes()[:4] == b"\x89PNG"
    assert not any("--relative" in w for w in json.loads(r.output)["warnings"])
    # the same relative truth without --relative: the whole 6 m offset reads as an error
    r = run("psd", "solve", cfg / "telescope-110m.toml", spots, "--truth", truth)
    assert "is the truth relative to nominal (give --relative)?" in r.stderr
    # --relative alone: the written poses are displacements (simulate's input back)
    out = tmp_path / "rel.csv"
    run("psd", "solve", cfg / "telescope-110m.toml", spots, "--relative", "-o", out)
    got = np.array([[float(r[k]) for k in POSE_FIELDS] for r in _read_csv(out)])
    # exact spots: the displacements to the solver's round-off (observed ~1e-9)
    np.testing.assert_allclose(got, DISPLACEMENTS, atol=1e-7)


def test_header_only_files_exit_2(run, cfg, tmp_path):
    spots = tmp_path / "s.csv"
    spots.write_text("frame,t_s,detector,beam,u_mm,v_mm\n")
    r = run("psd", "solve", cfg / "telescope-110m.toml", spots, code=2)
    assert f"no frames in {spots}" in r.stderr
    poses = tmp_path / "p.csv"
    poses.write_text(POSES_CSV.splitlines()[0] + "\n")
    r = run("psd", "simulate", cfg / "telescope-110m.toml", "--poses", poses, "-o",
            tmp_path / "o.csv", code=2)  # fmt: skip
    assert f"no frames in {poses}" in r.stderr and not (tmp_path / "o.csv").exists()


def test_solve_reports_poor_fit_and_rejections(run, cfg, tmp_path):
    spots, _ = _simulate(run, cfg, tmp_path)
    rows = _read_csv(spots)
    rows[0]["u_mm"] = repr(float(rows[0]["u_mm"]) + 0.02)  # a 20 um outlier in frame 10
    bad = tmp_path / "bad.csv"
    with open(bad, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    out = tmp_path / "poses.csv"
    doc = json.loads(run("psd", "solve", cfg / "telescope-110m.toml", bad, "-o", out,
                         "--json").output)  # fmt: skip
    name = f"{rows[0]['detector']}/{rows[0]['beam']}"
    assert doc["statuses"] == {"ok": 2} and doc["rejected"] == {"10": name}
    assert doc["poses"][0]["rejected"] == name and doc["poses"][0]["dof"] == 16
    assert [r["rejected"] for r in _read_csv(out)] == [name, ""]
    # rigid has no robust re-solve: the frame is poor-fit, with the p-value
    doc = json.loads(run("psd", "solve", cfg / "telescope-110m.toml", bad, "--method", "rigid",
                         "--json").output)  # fmt: skip
    assert doc["statuses"] == {"ok": 1, "poor-fit": 1} and doc["sigma_source"] == "propagated"
    assert "p = " in doc["problems"]["10"]


def test_crlb_relative_and_unobservable(run, cfg, telescope):
    a = json.loads(run("psd", "crlb", cfg / "telescope-110m.toml", "--pose", "0,0,0,0,0,0",
                       "--relative", "--json").output)  # fmt: skip
    nominal = ",".join(str(v) for v in telescope.body_nominal)
    b = json.loads(run("psd", "crlb", cfg / "telescope-110m.toml", "--pose", nominal,
                       "--json").output)  # fmt: skip
    # body_nominal does not rotate: the displacement's bound is the absolute one
    assert a.pop("relative") is True and b.pop("relative") is False
    assert a == b and a["status"] == "ok"
    # 100 mm off: no spot on any detector, nothing observable -> exit 2 with the reason
    r = run("psd", "crlb", cfg / "telescope-110m.toml", "--pose", "100,0,6000,0,0,0", code=2)
    assert "no pose component is observable: 0 spot(s)" in r.stderr


def test_every_frame_bad_input_exits_2(run, tmp_path):
    # spots written in micrometres: no frame is a reading of these detectors
    from antenna_metrology.config import write_examples
    from antenna_metrology.io import SPOTS, read_table, write_table

    write_examples(tmp_path / "c")
    cfg = tmp_path / "c" / "telescope-110m.toml"
    poses = tmp_path / "p.csv"
    poses.write_text(
        "frame,t_s,x_mm,y_mm,z_mm,rx_deg,ry_deg,rz_deg,status\n0,0,0,0,0,0,0,0,ok\n1,0.1,0,0,0,0,0,0,ok\n"
    )
    spots = tmp_path / "s.csv"
    run("psd", "simulate", cfg, "--poses", poses, "--relative", "-o", spots)
    t = read_table(spots, SPOTS)
    cols = {**t.columns, "u_mm": t["u_mm"] * 1e3, "v_mm": t["v_mm"] * 1e3}
    write_table(spots, SPOTS, cols)
    r = run("psd", "solve", cfg, spots, code=2)
    assert "every frame is bad input" in r.stderr and "micrometres written as mm?" in r.stderr


def test_refused_design_writes_no_file_and_fix_is_for_ml_only(run, tmp_path):
    out = tmp_path / "design.toml"
    r = run("psd", "design", "--detectors", "1", "--samples", "65", "-o", out, code=3)
    assert f"{out} not written" in r.stderr and not out.exists()
    from antenna_metrology.config import write_examples

    write_examples(tmp_path / "c")
    r = run(
        "psd",
        "solve",
        tmp_path / "c" / "telescope-110m.toml",
        tmp_path / "none.csv",
        "--method",
        "rigid",
        "--fix",
        "rx_deg",
        code=2,
    )
    assert "--fix applies to --method ml only" in r.stderr
    cal = tmp_path / "cal.csv"
    cal.write_text("beam,x_mm,y_mm,z_mm\nl1,0,0,0\nl1,0,0,1\nl1,0,0,2\n")
    r = run("psd", "fit-beams", cal, "--towards", "0,0,0", "-o", tmp_path / "b.toml", code=2)
    assert "--towards: expected the direction the light travels" in r.stderr


def _table_bytes(path):
    """A CSV's bytes; a Parquet file's contents (its row groups follow the chunks)."""
    if path.suffix == ".csv":
        return path.read_bytes()
    from antenna_metrology.io import POSES, read_table

    table = read_table(path, POSES)
    return {k: np.asarray(v).tobytes() if np.asarray(v).dtype != object else list(v)
            for k, v in table.columns.items()}  # fmt: skip


def _spots_file(tmp_path, telescope, suffix):
    """30 frames of a slow walk with noise and dropouts, a gap (frames 15-19
    missing) and a frame with an unknown beam: 12 rows a frame."""
    from antenna_metrology.io import SPOTS, write_table
    from antenna_metrology.psd import simulate_spots

    rng = np.random.default_rng(5)
    n = 30
    steps = np.column_stack([rng.normal(0, 0.05, (n, 3)), rng.normal(0, 5e-4, (n, 3))])
    truth = compose(telescope.body_nominal, np.cumsum(steps, 0))
    cols = simulate_spots(telescope, truth, np.arange(n) * 0.1, dropout_probability=0.02, seed=2)
    cols["frame"] = np.where(cols["frame"] >= 15, cols["frame"] + 5, cols["frame"])
    cols["beam"] = np.where((cols["frame"] == 7) & (cols["beam"] == "b11"), "nope", cols["beam"])
    path = tmp_path / f"walk{suffix}"
    write_table(path, SPOTS, cols)
    return path


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_solve_in_chunks_equals_the_whole_file(run, cfg, tmp_path, telescope, suffix):
    spots = _spots_file(tmp_path, telescope, suffix)
    outs = {}
    # 1 row, a prime, one frame exactly (12 rows), a size that splits frames,
    # larger than the file
    for rows in (1, 7, 12, 13, 10**6):
        out = tmp_path / f"poses-{rows}{suffix}"
        r = run("psd", "solve", cfg / "telescope-110m.toml", spots, "-o", out,
                "--chunk-rows", rows, "--chunk", 4, "--json")  # fmt: skip
        outs[rows] = (_table_bytes(out), json.loads(r.output))
    whole_bytes, whole_doc = outs[10**6]
    assert whole_doc["frames"] == 30 and whole_doc["statuses"]["bad-input"] == 1
    assert whole_doc["problems"]["7"].startswith("unknown beam")
    for rows, (data, doc) in outs.items():
        assert data == whole_bytes, rows
        doc["output"] = whole_doc["output"]
        assert doc == whole_doc, rows


def test_solve_track_default_matches_rigid_init(run, cfg, tmp_path, telescope):
    spots = _spots_file(tmp_path, telescope, ".csv")
    docs = {}
    for init in ("track", "rigid"):
        r = run("psd", "solve", cfg / "telescope-110m.toml", spots, "--init", init, "--json")
        docs[init] = json.loads(r.output)
    track, rigid = docs["track"], docs["rigid"]
    assert track["statuses"] == rigid["statuses"]
    for a, b in zip(track["poses"], rigid["poses"], strict=True):
        assert a["status"] == b["status"]
        if a["status"] != "ok":
            continue
        # both converge to a Newton decrement of 1e-8: within 1e-3 sigma of each other
        for k in POSE_FIELDS:
            assert abs(a[k] - b[k]) <= 1e-3 * b["s" + k] + 1e-12, (a["frame"], k)


def test_solve_rows_out_of_frame_order_exit_2(run, cfg, tmp_path, telescope):
    spots = _spots_file(tmp_path, telescope, ".csv")
    lines = spots.read_text().splitlines()
    spots.write_text("\n".join([lines[0], *lines[13:25], *lines[1:13], *lines[25:]]) + "\n")
    r = run("psd", "solve", cfg / "telescope-110m.toml", spots, code=2)
    assert "order" in r.stderr or "decreas" in r.stderr, r.stderr


def test_solve_bad_row_late_in_the_file_exit_2_and_no_output(run, cfg, tmp_path, telescope):
    # the error comes from the read-ahead thread after chunks were solved: still exit 2
    # with the file's line, and the poses file does not appear (atomic)
    spots = _spots_file(tmp_path, telescope, ".csv")
    lines = spots.read_text().splitlines()
    cells = lines[300].split(",")
    cells[4] = "abc"  # u_mm
    lines[300] = ",".join(cells)
    spots.write_text("\n".join(lines) + "\n")
    out = tmp_path / "poses.csv"
    r = run("psd", "solve", cfg / "telescope-110m.toml", spots, "-o", out,
            "--chunk-rows", 13, code=2)  # fmt: skip
    assert "line 301" in r.stderr and "u_mm" in r.stderr, r.stderr
    assert not out.exists()
