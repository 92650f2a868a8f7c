"""antmet fbg: simulate -> strain -> solve on the command line, values checked."""

from __future__ import annotations

import csv
import json
import re
import tomllib

import numpy as np
import pytest

from antenna_metrology import fbg as F
from antenna_metrology.config import parse_config
from antenna_metrology.twin.fbg_validation import seed_fbg


def _rows(path):
    with path.open() as fh:
        return list(csv.DictReader(fh))


def test_chain(run, tmp_path):
    run("twin", "init", tmp_path)
    cfg = tmp_path / "seed-fbg-lab.toml"
    w, t, e, truth = (tmp_path / n for n in ("w.csv", "t.csv", "e.csv", "truth.csv"))
    r = run(
        "fbg", "simulate", cfg, "--pitch-deg", "0:60:30", "-o", w,
        "--temperatures-out", t, "--elevations-out", e, "--truth-out", truth,
        "--temperature-c", "23", "--json",
    )  # fmt: skip
    sim = json.loads(r.output)
    section = seed_fbg()  # the bundled example: 8 gratings per leg
    structure = F.StructureModel.from_config(section)
    # at 23 deg C, 3 K above the reference: the legs' free thermal expansion is in the truth
    want = F.thermal_truth(F.solve_structure(structure, [0.0, 30.0, 60.0]), structure, 3.0)
    assert sim["pitch_deg"] == [0.0, 30.0, 60.0]
    np.testing.assert_allclose(sim["mean_end_shift_mm"], want.mean_end_shift_mm, rtol=1e-9)
    assert sim["peak_strain_microstrain"] == pytest.approx(np.abs(want.strain).max() * 1e6)
    s = tmp_path / "s.csv"
    r = run("fbg", "strain", cfg, w, "--temperatures", t, "-o", s, "--json")
    doc = json.loads(r.output)
    # 0 -> 30 -> 60 deg are load changes: flagged "step" (kept and used), never lost
    assert doc["samples"] == 96 and set(doc["statuses"]) <= {"ok", "step"}
    assert sum(doc["statuses"].values()) == 96
    # noise-free and temperature-compensated: the strains are the forward model's
    strains = _rows(s)
    got = np.array([float(x["strain"]) for x in strains]).reshape(3, 32)
    np.testing.assert_allclose(got, want.strain, atol=1e-12)
    p, legs = tmp_path / "p.csv", tmp_path / "legs.csv"
    r = run("fbg", "solve", cfg, s, "--elevations", e, "-o", p, "--legs", legs, "--json")
    doc = json.loads(r.output)
    assert doc["frames"] == 3 and doc["statuses"] == {"ok": 3}
    model = F.PlatformModel.from_config(section)
    for name, entry in doc["legs"].items():
        assert entry["condition"] == pytest.approx(model.legs[model.leg_index(name)].condition())
    # against the truth the simulator wrote: end nodes within 0.5 % of the largest
    # shift (0.24 % documented modelling error, docs/fbg.md), rotations within
    # rot_tol; the rigid motion is about the global origin, so its translation
    # also carries the rotation error times the platform's height (observed
    # 0.012 mm at 60 deg against a bound of 0.022 mm)
    rows = _rows(truth)
    largest = np.abs(want.end_shift_mm).max()
    rot_tol = 1e-3  # deg; observed 7e-4
    height = model.platform2antenna_nominal[2]
    t_tol = 0.005 * largest + np.deg2rad(rot_tol) * height
    for got_row, want_row, file_row in zip(doc["platform"], rows, _rows(p), strict=True):
        for k in ("x_mm", "y_mm", "z_mm"):
            assert got_row[k] == pytest.approx(float(want_row[k]), abs=t_tol)
            assert float(file_row[k]) == pytest.approx(got_row[k], rel=1e-12, abs=1e-15)
        for k in ("rx_deg", "ry_deg", "rz_deg"):
            assert got_row[k] == pytest.approx(float(want_row[k]), abs=rot_tol)
        assert got_row["status"] == "ok" == file_row["status"]
    np.testing.assert_allclose(
        [row["mean_end_shift_mm"] for row in doc["platform"]],
        want.mean_end_shift_mm,
        atol=0.005 * largest,
    )
    leg_rows = _rows(legs)
    assert len(leg_rows) == 12 and [x["leg"] for x in leg_rows[:4]] == list(model.leg_names)
    np.testing.assert_allclose(
        [float(x["y_mm"]) for x in leg_rows],
        want.end_shift_mm[..., 1].ravel(),
        atol=0.005 * largest,
    )
    r = run("fbg", "placement", cfg, "--json")
    pl = json.loads(r.output)["legs"]
    assert all(not v["singular"] for v in pl.values())
    # the bundled example has two redundant gratings per leg: 3.85 (Table 1 alone: 4.32)
    assert [round(v["condition"], 2) for v in pl.values()] == [3.85] * 4


def test_solve_plot(run, tmp_path):
    run("twin", "init", tmp_path)
    cfg = tmp_path / "seed-fbg-lab.toml"
    w, t, s, png = (tmp_path / n for n in ("w.csv", "t.csv", "s.csv", "solve.png"))
    run("fbg", "simulate", cfg, "--pitch-deg", "0,45", "-o", w, "--temperatures-out", t)
    run("fbg", "strain", cfg, w, "--temperatures", t, "-o", s)
    r = run("fbg", "solve", cfg, s, "--plot", png)
    assert f"plot: {png}" in r.output
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bad_inputs(run, tmp_path):
    run("twin", "init", tmp_path)
    cfg = tmp_path / "seed-fbg-lab.toml"
    r = run("fbg", "simulate", cfg, "--pitch-deg", "a:b", "-o", tmp_path / "x.csv", code=2)
    assert "START:STOP:STEP" in r.stderr
    bad = tmp_path / "s.csv"
    bad.write_text("t_s,sensor,strain,status\n0,legX-a,0.0,ok\n")
    r = run("fbg", "solve", cfg, bad, code=2)
    assert "legX-a" in r.stderr
    good = tmp_path / "g.csv"
    good.write_text("t_s,sensor,strain,status\n5,leg1-a,0.0,ok\n")
    el = tmp_path / "e.csv"
    el.write_text("t_s,elevation_deg\n0,10\n")
    r = run("fbg", "solve", cfg, good, "--elevations", el, code=2)
    assert "no elevation at t_s = 5" in r.stderr


def test_elevations_in_any_order(run, tmp_path):
    # the elevation is looked up by t_s: a file not sorted by time solves the
    # same (it was refused with "no elevation at t_s = ..." before)
    run("twin", "init", tmp_path)
    cfg = tmp_path / "seed-fbg-lab.toml"
    w, t, e, s = (tmp_path / n for n in ("w.csv", "t.csv", "e.csv", "s.csv"))
    run("fbg", "simulate", cfg, "--pitch-deg", "0,45,90", "-o", w, "--temperatures-out", t,
        "--elevations-out", e)  # fmt: skip
    run("fbg", "strain", cfg, w, "--temperatures", t, "-o", s)
    lines = e.read_text().splitlines()
    shuffled = tmp_path / "e2.csv"
    shuffled.write_text("\n".join([lines[0], *reversed(lines[1:])]) + "\n")
    a = json.loads(run("fbg", "solve", cfg, s, "--elevations", e, "--json").output)
    b = json.loads(run("fbg", "solve", cfg, s, "--elevations", shuffled, "--json").output)
    assert a["platform"] == b["platform"] and b["statuses"] == {"ok": 3}


def test_issue10_cli_outcomes(run, tmp_path):
    run("twin", "init", tmp_path)
    cfg = tmp_path / "seed-fbg-lab.toml"
    w, t, e, s = (tmp_path / n for n in ("w.csv", "t.csv", "e.csv", "s.csv"))
    for bad in ("nan", "0:nan:5", "0:90:0"):
        r = run("fbg", "simulate", cfg, "--pitch-deg", bad, "-o", w, code=2)
        assert "--pitch-deg" in r.stderr and "Traceback" not in r.stderr
    # a descending range runs downwards
    r = run("fbg", "simulate", cfg, "--pitch-deg", "90:0:45", "-o", w, "--json",
            "--temperatures-out", t, "--elevations-out", e, "--noise-pm", "1")  # fmt: skip
    assert json.loads(r.output)["pitch_deg"] == [90.0, 45.0, 0.0]
    # no temperatures for thermometer-compensated gratings: exit 2 with the fix
    r = run("fbg", "strain", cfg, w, "-o", s, code=2)
    assert "--temperatures" in r.stderr and "FBG temperature sensors" in r.stderr
    header = tmp_path / "h.csv"
    header.write_text("t_s,sensor,wavelength_nm\n")
    r = run("fbg", "strain", cfg, header, "--temperatures", t, "-o", s, code=2)
    assert "no rows" in r.stderr
    header.write_text("t_s,sensor,strain,status\n")
    r = run("fbg", "solve", cfg, header, code=2)
    assert "no rows" in r.stderr
    # a NaN strain with status ok is refused by the schema
    nan_ok = tmp_path / "n.csv"
    nan_ok.write_text("t_s,sensor,strain,status\n0,leg1-a,nan,ok\n")
    run("data", "check", "strains", nan_ok, code=2)
    run("fbg", "solve", cfg, nan_ok, code=2)
    # the chain: sigma columns and the Eq. 18 mean in the poses file, the
    # self-weight warning on stderr without elevations, the plot folder created
    run("fbg", "strain", cfg, w, "--temperatures", t, "-o", s)
    p = tmp_path / "p.csv"
    r = run("fbg", "solve", cfg, s, "-o", p, "--plot", tmp_path / "new" / "dir" / "x.png")
    assert "self-weight not modelled" in r.stderr
    assert (tmp_path / "new" / "dir" / "x.png").exists()
    r = run("fbg", "solve", cfg, s, "--elevations", e, "-o", p, "--json")
    assert "self-weight" not in r.stderr
    doc = json.loads(r.output)
    assert doc["self_weight"] == "modelled" and doc["thermal"] == "removed"
    row = _rows(p)[0]
    assert float(row["sx_mm"]) > 0 and float(row["smean_end_shift_z_mm"]) > 0
    assert "mean_end_shift_y_mm" in row and "Eq. 18" in run("fbg", "solve", cfg, s).output
    r = run("fbg", "placement", cfg)
    assert "identified (leave-one-out)" in r.output


def test_placement_without_redundancy(run, tmp_path):
    run("twin", "init", tmp_path)
    src = (tmp_path / "seed-fbg-lab.toml").read_text()
    # drop the redundant gratings (-g, -h): the paper's six per leg
    six = re.sub(r'\[\[fbg\.sensors\]\]\nname = "leg\d-[gh]"\n(?:.+\n)*\n?', "", src)
    assert six.count("[[fbg.sensors]]") == 24
    cfg = tmp_path / "six.toml"
    cfg.write_text(six)
    r = run("fbg", "placement", cfg)
    assert r.output.count("no redundancy: faults on this leg cannot be detected") == 4
    r = run("fbg", "placement", cfg, "--propose", "--add-redundant", "2", "--json")
    legs = json.loads(r.output)["legs"]
    assert all(len(v["proposed"]["layout"]) == 8 for v in legs.values())
    # the proposal as a configuration fragment: overlaid on the configuration without
    # editing, it loads, and its legs' condition numbers are the printed ones
    frag = tmp_path / "layout.toml"
    r = run("fbg", "placement", cfg, "--propose", "--add-redundant", "2", "-o", frag)
    merged = _overlay(tomllib.loads(six), tomllib.loads(frag.read_text()))
    model = F.PlatformModel.from_config(parse_config(merged).fbg)
    printed = dict(
        re.findall(r"^(leg\d):.*\n(?:  .*\n)*?  proposed: condition (\S+)", r.output, re.M)
    )
    assert sorted(printed) == ["leg1", "leg2", "leg3", "leg4"]
    for leg in model.legs:
        assert len(leg.sensor_names) == 8
        # 4 significant digits printed: equal to half a unit of the last digit
        assert leg.condition() == pytest.approx(float(printed[leg.name]), rel=5e-4)
        assert leg.condition() == pytest.approx(legs[leg.name]["proposed"]["condition"], rel=1e-9)
    # the table: one row per grating with its station in mm and angles in deg
    table = r.output[r.output.index("proposed layout:") :].splitlines()
    assert "station x" in table[1] and "gauge angle beta" in table[1]
    assert len(table) == 2 + 32 + 1 and table[-1].startswith(f"written: {frag}")
    for line, want in zip(table[2:-1], _layout_of(legs), strict=True):
        leg, g, x, x_unit, xf, th, th_unit, be, be_unit = line.split()
        assert (leg, g, x_unit, th_unit, be_unit) == (want[0], want[1], "mm", "deg", "deg")
        assert float(x) == pytest.approx(want[2] * 1000.0, rel=5e-4)  # the legs are 1 m long
        assert float(xf) == pytest.approx(want[2], rel=5e-4)
        assert float(th) == pytest.approx(want[3], abs=5e-4 * max(abs(want[3]), 1))
        assert float(be) == pytest.approx(want[4], abs=5e-4 * max(abs(want[4]), 1))


def _overlay(base: dict, top: dict) -> dict:
    """A TOML overlay: tables merge key by key, anything else (arrays) is replaced."""
    out = dict(base)
    for k, v in top.items():
        out[k] = _overlay(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _layout_of(legs: dict) -> list[tuple]:
    return [
        (name, g, *row)
        for name, v in legs.items()
        for g, row in zip(v["proposed"]["sensors"], v["proposed"]["layout"], strict=True)
    ]


def test_wavelengths_in_micrometres_hint(run, tmp_path):
    # review finding: the "no usable strain sample" error gave no unit hint for
    # wavelengths written in micrometres (or picometres)
    run("twin", "init", tmp_path)
    cfg = tmp_path / "seed-fbg-lab.toml"
    w, t, s = (tmp_path / n for n in ("w.csv", "t.csv", "s.csv"))
    run("fbg", "simulate", cfg, "--pitch-deg", "45", "-o", w, "--temperatures-out", t)
    rows = _rows(w)
    for scale, unit in ((1e-3, "micrometres"), (1e3, "picometres")):
        bad = tmp_path / f"w_{unit}.csv"
        with bad.open("w", newline="") as fh:
            wr = csv.DictWriter(fh, fieldnames=list(rows[0]))
            wr.writeheader()
            wr.writerows(
                [dict(r, wavelength_nm=repr(float(r["wavelength_nm"]) * scale)) for r in rows]
            )
        r = run("fbg", "strain", cfg, bad, "--temperatures", t, "-o", s, code=2)
        assert f"wavelengths look like {unit}" in r.stderr and "expected nm" in r.stderr
        assert "Traceback" not in r.stderr


def test_wrong_thermometer_on_the_command_line(run, tmp_path):
    # review finding 1 through the CLI: leg1-t +5 K used to exclude the healthy
    # leg1-g in every frame, the platform ok and biased
    run("twin", "init", tmp_path)
    cfg = tmp_path / "seed-fbg-lab.toml"
    w, t, e, s = (tmp_path / n for n in ("w.csv", "t.csv", "e.csv", "s.csv"))
    run("fbg", "simulate", cfg, "--pitch-deg", "45", "--repeats", "6", "--noise-pm", "1",
        "--temperature-noise-k", "0.1", "--seed", "3", "-o", w, "--temperatures-out", t,
        "--elevations-out", e)  # fmt: skip
    rows = _rows(t)
    with t.open("w", newline="") as fh:
        wr = csv.DictWriter(fh, fieldnames=list(rows[0]))
        wr.writeheader()
        wr.writerows(
            dict(r, temperature_c=repr(float(r["temperature_c"]) + 5.0))
            if r["sensor"] == "leg1-t"
            else r
            for r in rows
        )
    run("fbg", "strain", cfg, w, "--temperatures", t, "-o", s)
    legs = tmp_path / "legs.csv"
    for extra in ((), ("--no-run-chi2",)):
        r = run("fbg", "solve", cfg, s, "--elevations", e, "--legs", legs, *extra)
        assert "temperature sensor leg1-t suspect" in r.stderr
        leg1 = [x for x in _rows(legs) if x["leg"] == "leg1"]
        assert all(x["status"] == "inconsistent" and x["excluded_sensor"] == "" for x in leg1)
        assert all("leg1-t" in x["suspect_sensor"].split() for x in leg1)


def test_no_frame_with_a_pose_is_refused_naming_the_legs(run, tmp_path):
    # the strains of two legs missing (three legs would still fix the pose: two cannot)
    run("twin", "init", tmp_path)
    cfg = tmp_path / "seed-fbg-lab.toml"
    w, t, s = (tmp_path / n for n in ("w.csv", "t.csv", "s.csv"))
    run("fbg", "simulate", cfg, "--pitch-deg", "0,45", "-o", w, "--temperatures-out", t)
    run("fbg", "strain", cfg, w, "--temperatures", t, "-o", s)
    rows = [r for r in _rows(s) if not r["sensor"].startswith(("leg1-", "leg2-"))]
    with s.open("w", newline="") as fh:
        wr = csv.DictWriter(fh, fieldnames=list(rows[0]))
        wr.writeheader()
        wr.writerows(rows)
    r = run("fbg", "solve", cfg, s, code=3)
    assert "antmet: refused: no frame gave a platform pose" in r.stderr
    assert "leg1: unobservable" in r.stderr and "leg2: unobservable" in r.stderr
    assert "leg3" not in r.stderr


def _pq_rows(path):
    import pyarrow.parquet as pq

    return pq.read_table(path).to_pydict()


def _same_table(a, b):
    """Same rows, same text cells; numbers within 1e-12 relative: each frame is the
    same arithmetic, but matrix products over fewer rows may round differently in
    the last bits (BLAS blocking; observed 1e-16 relative)."""
    ra, rb = _rows(a), _rows(b)
    assert len(ra) == len(rb) and list(ra[0]) == list(rb[0])
    for x, y in zip(ra, rb, strict=True):
        for k in x:
            try:
                fx, fy = float(x[k]), float(y[k])
            except ValueError:
                assert x[k] == y[k], k
                continue
            assert (np.isnan(fx) and np.isnan(fy)) or fx == pytest.approx(fy, rel=1e-12, abs=1e-15)


def test_chunked_and_wide_equal_whole_file(run, tmp_path):
    """fbg strain / fbg solve in chunks (1, a prime, one splitting an instant of 32
    gratings, larger than the file) give the whole-file files exactly; the wide
    wavelengths give the wide strains with the same numbers."""
    run("twin", "init", tmp_path)
    cfg = tmp_path / "seed-fbg-lab.toml"
    w, t, e = (tmp_path / n for n in ("w.csv", "t.csv", "e.csv"))
    run("fbg", "simulate", cfg, "--pitch-deg", "0:60:15", "--repeats", "3", "--noise-pm", "1",
        "--temperature-noise-k", "0.05", "-o", w, "--temperatures-out", t,
        "--elevations-out", e)  # fmt: skip
    ref_s, ref_p, ref_l = tmp_path / "s.csv", tmp_path / "p.csv", tmp_path / "l.csv"
    run("fbg", "strain", cfg, w, "--temperatures", t, "-o", ref_s, "--chunk-rows", "1000000")
    run("fbg", "solve", cfg, ref_s, "--elevations", e, "-o", ref_p, "--legs", ref_l,
        "--chunk-rows", "1000000")  # fmt: skip
    for n in ("1", "7", "45"):
        s, p, legs = (tmp_path / f"{k}{n}.csv" for k in ("s", "p", "l"))
        run("fbg", "strain", cfg, w, "--temperatures", t, "-o", s, "--chunk-rows", n)
        assert s.read_text() == ref_s.read_text()
        run("fbg", "solve", cfg, s, "--elevations", e, "-o", p, "--legs", legs, "--chunk-rows", n)
        _same_table(p, ref_p)
        _same_table(legs, ref_l)
    # the same wavelengths, wide (Parquet)
    import pyarrow as pa
    import pyarrow.parquet as pq

    rows = _rows(w)
    section = seed_fbg()
    names = [s.name for s in section.sensors]
    times = sorted({float(r["t_s"]) for r in rows})
    lam = {(float(r["t_s"]), r["sensor"]): float(r["wavelength_nm"]) for r in rows}
    wide = {"t_s": times, **{f"{g}_nm": [lam[(x, g)] for x in times] for g in names}}
    ww = tmp_path / "w.parquet"
    pq.write_table(pa.table(wide), ww)
    ws = tmp_path / "ws.parquet"
    r = run("fbg", "strain", cfg, ww, "--temperatures", t, "-o", ws, "--chunk-rows", "7", "--json")
    long = _rows(ref_s)
    got = _pq_rows(ws)
    for g in names:
        want = [float(x["strain"]) for x in long if x["sensor"] == g]
        np.testing.assert_array_equal(np.array(got[f"{g}_strain"], float), want)
        assert got[f"{g}_status"] == [x["status"] for x in long if x["sensor"] == g]
    wp = tmp_path / "wp.csv"
    run("fbg", "solve", cfg, ws, "--elevations", e, "-o", wp, "--chunk-rows", "5")
    a, b = _rows(wp), _rows(ref_p)
    assert [x["status"] for x in a] == [x["status"] for x in b]
    for k in ("x_mm", "rx_deg", "sz_mm"):  # the same frames from the wide strains
        np.testing.assert_allclose([float(x[k]) for x in a], [float(x[k]) for x in b], rtol=1e-12)
    # a wide file missing a grating, or with one the configuration does not know
    del wide["leg1-a_nm"]
    wide["legX-z_nm"] = wide["leg1-b_nm"]
    pq.write_table(pa.table(wide), ww)
    r = run("fbg", "strain", cfg, ww, "--temperatures", t, "-o", ws, code=2)
    assert "legX-z_nm" in r.output or "leg1-a_nm" in r.output


def test_wide_strains_missing_one_delta_t_column_is_bad_input(tmp_path):
    """The <grating>_delta_t_k columns are all or none: one missing is named, exit 2
    (a new user got a KeyError traceback)."""
    from click.testing import CliRunner

    import antenna_metrology as am
    from antenna_metrology.cli.main import cli
    from antenna_metrology.config.examples import example_text
    from antenna_metrology.fbg import PlatformModel

    cfg = tmp_path / "lab.toml"
    cfg.write_text(example_text("seed-fbg-lab"))
    names = PlatformModel.from_config(am.load_example("seed-fbg-lab").fbg).sensor_names
    header = ["t_s"]
    for i, g in enumerate(names):
        header += [f"{g}_strain", f"{g}_status"] + ([f"{g}_delta_t_k"] if i else [])
    row = ["0.0"]
    for i, _ in enumerate(names):
        row += ["1e-6", "ok"] + (["0.0"] if i else [])
    (tmp_path / "w.csv").write_text(",".join(header) + "\n" + ",".join(row) + "\n")
    r = CliRunner().invoke(cli, ["fbg", "solve", str(cfg), str(tmp_path / "w.csv"), "-o",
                                 str(tmp_path / "p.csv")])  # fmt: skip
    assert r.exit_code == 2, r.output
    assert f"{names[0]}_delta_t_k" in r.output and "all or none" in r.output


def test_singular_layout_and_unknown_thermometer_are_named(run, tmp_path):
    run("twin", "init", tmp_path)
    src = (tmp_path / "seed-fbg-lab.toml").read_text()
    axial = tmp_path / "axial.toml"
    axial.write_text(re.sub(r"^beta_deg = .*$", "beta_deg = 0", src, flags=re.M))
    r = run("fbg", "placement", axial)
    # every grating along the axis: the torsion a6 is invisible on all four legs
    assert r.stderr.count("singular layout, the gratings cannot see a6 (torsion)") == 4
    assert r.output.count("(SINGULAR)") == 4
    # a thermometer id the configuration does not know: exit 2 naming it (its rows
    # were dropped and its gratings then had no temperature, with exit 0)
    cfg = tmp_path / "seed-fbg-lab.toml"
    w, t, s = (tmp_path / n for n in ("w.csv", "t.csv", "s.csv"))
    run("fbg", "simulate", cfg, "--pitch-deg", "0", "-o", w, "--temperatures-out", t)
    t.write_text(t.read_text().replace("leg1-t", "leg1-T"))
    r = run("fbg", "strain", cfg, w, "--temperatures", t, "-o", s, code=2)
    assert "thermometer(s) ['leg1-T'] are not in the configuration" in r.stderr
    assert "no readings of ['leg1-t']: misspelt ids?" in r.stderr and not s.exists()


def test_pitches_are_named_pitch_and_the_old_column_name_still_reads(run, tmp_path):
    run("twin", "init", tmp_path)
    cfg = tmp_path / "seed-fbg-lab.toml"
    w, t, p, s = (tmp_path / n for n in ("w.csv", "t.csv", "p.csv", "s.csv"))
    run("fbg", "simulate", cfg, "--pitch-deg", "0,45", "-o", w, "--temperatures-out", t,
        "--pitches-out", p)  # fmt: skip
    rows = _rows(p)
    # the column holds what --pitch-deg gave: the pitch, and says so
    assert list(rows[0]) == ["t_s", "pitch_deg"]
    assert [float(r["pitch_deg"]) for r in rows] == [0.0, 45.0]
    run("fbg", "strain", cfg, w, "--temperatures", t, "-o", s)
    new = run("fbg", "solve", cfg, s, "--pitches", p, "--json")
    assert "deprecated" not in new.stderr and "self-weight" not in new.stderr
    old = tmp_path / "old.csv"
    old.write_text(p.read_text().replace("pitch_deg", "elevation_deg"))
    r = run("fbg", "solve", cfg, s, "--elevations", old, "--json")
    assert "column elevation_deg is read as the pitch" in r.stderr and "deprecated" in r.stderr
    assert json.loads(r.stdout)["platform"] == json.loads(new.stdout)["platform"]


_QTY = r"(-?[0-9.]+(?:e[+-]?\d+)?) (µm|mm|nm|m|arcsec|deg)"
_TO = {"nm": 1e-6, "µm": 1e-3, "mm": 1.0, "m": 1e3, "arcsec": 1 / 3600, "deg": 1.0}


def _value(text: str) -> tuple[float, str]:
    """A printed '<number> <unit>' in mm or deg, and its unit."""
    m = re.fullmatch(_QTY, text.strip())
    assert m, text
    return float(m.group(1)) * _TO[m.group(2)], m.group(2)


def test_solve_prints_both_quantities_named_in_engineering_units(run, tmp_path):
    import hashlib

    run("twin", "init", tmp_path)
    cfg = tmp_path / "seed-fbg-lab.toml"
    w, t, p, s, poses = (tmp_path / n for n in ("w.csv", "t.csv", "p.csv", "s.csv", "o.csv"))
    run("fbg", "simulate", cfg, "--pitch-deg", "0,15", "-o", w, "--temperatures-out", t,
        "--pitches-out", p)  # fmt: skip
    run("fbg", "strain", cfg, w, "--temperatures", t, "-o", s)
    html = tmp_path / "rep" / "solve.html"
    r = run("fbg", "solve", cfg, s, "--pitches", p, "-o", poses, "--report", html)
    row = _rows(poses)[1]  # pitch 15 deg: the file keeps full precision
    out = r.stdout
    m = re.search(r"t 1\.000 s \(ok\): mean end-node shift \(Eq\. 18\) x (.+?) ± (.+?), y (.+?) ± "
                  r"(.+?), z (.+?) ± (.+?)\n\s+platform pose \(6-DOF rigid displacement about the "
                  r"antenna origin\): (.+)\n", out)  # fmt: skip
    assert m, out
    # the Eq. 18 shift: y about -0.34 mm, shown in µm (below 1 mm), 4 significant digits
    y, unit = _value(m.group(3))
    assert unit == "µm" and len(m.group(3).split()[0].lstrip("-").replace(".", "")) == 4
    want = float(row["mean_end_shift_y_mm"])
    assert y == pytest.approx(want, abs=0.05e-3)  # half a unit of the last digit (0.1 µm)
    assert _value(m.group(4))[0] == pytest.approx(float(row["smean_end_shift_y_mm"]), rel=5e-4)
    # the platform pose: all six components with their sigma, y -1.48 mm in mm, rx in arcsec
    parts = dict(c.split(" ", 1) for c in m.group(7).split(", "))
    assert list(parts) == ["x", "y", "z", "rx", "ry", "rz"]
    for k, name in zip(parts, ("x_mm", "y_mm", "z_mm", "rx_deg", "ry_deg", "rz_deg"), strict=True):
        val, sig = parts[k].split(" ± ")
        v, _ = _value(val)
        wv, ws = float(row[name]), float(row["s" + name])
        assert v == pytest.approx(wv, rel=5e-4, abs=1e-12)
        assert _value(sig)[0] == pytest.approx(ws, rel=5e-4)
    assert parts["y"].split(" ± ")[0].endswith(" mm") and -1.6 < float(row["y_mm"]) < -1.4
    rx_arcsec = float(row["rx_deg"]) * 3600.0  # about -252 arcsec: below 0.1 deg
    assert parts["rx"].startswith(f"{rx_arcsec:.4g} arcsec")
    # the report: self-contained, the run's metadata, one row per frame, the plots
    text = html.read_text()
    assert hashlib.sha256(cfg.read_bytes()).hexdigest() in text
    # (the command row is sys.argv: the test runner's here, the shell's in use)
    assert "<td>command</td>" in text and "<th>status</th><th>frames</th>" in text
    assert text.count("data:image/png;base64,") == 1 and "http" not in text.split("<body>")[1]
    assert text.count('<td class="num">1.000 s</td>') == 1
    assert f"{float(row['y_mm']):.4g} mm ± " in text and "None found." in text
    assert "<th>pitch (deg)</th>" in text and '<td class="num">15.00</td>' in text


def test_validate_prints_engineering_units(run):
    doc = json.loads(run("fbg", "validate", "--repeats", "20", "--json").stdout)
    out = run("fbg", "validate", "--repeats", "20").stdout  # seeded: the same numbers
    z_um = doc["wrong_temperature"]["all_legs"]["mean_end_shift_mm"][2] * 1e3
    assert f"z shift error {z_um:#.4g} µm" in out  # about -8.2 µm: µm below 1 mm
    big = doc["noise_free"]["largest_end_shift_mm"]
    assert f"largest end-node shift {big:#.4g} mm" in out  # 1.31 mm: mm above 1 mm
    rows = [ln for ln in out.splitlines() if ln.startswith("  pitch ")]
    assert len(rows) == len(doc["monte_carlo"]["per_pitch"])
    for line, v in zip(rows, doc["monte_carlo"]["per_pitch"], strict=True):
        shifts = [f"{s * 1e3:#.4g} µm" for s in v["mean_end_shift_error_std_mm"]]
        rots = [
            f"{v['displacement_error_std'][k] * 3600:#.4g} arcsec"
            for k in ("rx_deg", "ry_deg", "rz_deg")
        ]
        assert ", ".join(shifts) in line and ", ".join(rots) in line, line
    # review 5: all four cases are printed (one leg's thermometer, the paper's Table 2)
    lo = doc["wrong_temperature"]["leg1_only"]["platform_displacement"]
    assert f"wrong on leg1 only: platform shift x {lo['x_mm'] * 1e3:#.4g} µm" in out
    t1 = doc["paper_table2"]["table1_placement"]["mean_end_shift_mm"]
    assert f"mean end-node shift (Eq. 18) {t1[0] * 1e3:#.4g} µm" in out  # -745.3 µm


def test_simulate_in_forward_blocks_gives_the_same_truth(run, tmp_path):
    # more pitch angles than one forward block: solved block by block (a progress bar on a
    # terminal), bit for bit the one-call solve (each angle's solve is independent)
    from antenna_metrology.cli.fbg import FORWARD_BLOCK

    run("twin", "init", tmp_path)
    cfg = tmp_path / "seed-fbg-lab.toml"
    angles = np.arange(0.0, 91.0, 6.0)
    assert angles.size > FORWARD_BLOCK
    r = run("fbg", "simulate", cfg, "--pitch-deg", "0:90:6", "-o", tmp_path / "w.csv", "--json")
    want = F.solve_structure(F.StructureModel.from_config(seed_fbg()), angles)
    np.testing.assert_array_equal(json.loads(r.stdout)["mean_end_shift_mm"], want.mean_end_shift_mm)


def test_rows_are_counted_ahead_for_the_progress_bar(tmp_path):
    from antenna_metrology.cli.common import progress_steps, table_rows
    from antenna_metrology.io import ELEVATIONS, write_table

    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    a.write_text("t_s,pitch_deg\n0,1\n1,2\n2,3\n")
    b.write_text("t_s,pitch_deg\n0,1\n1,2\n2,3")  # no newline at the end
    assert table_rows(a) == table_rows(b) == 3
    pq = tmp_path / "c.parquet"
    write_table(pq, ELEVATIONS, {"t_s": np.arange(7.0), "elevation_deg": np.zeros(7)})
    assert table_rows(pq) == 7 and table_rows(tmp_path / "missing.csv") == 0
    with progress_steps(True, 10, "x") as bar:  # not a terminal here: a no-op
        bar.update(3)
