"""Issue 15 for psd / hexapod / pointing / twin poses / compare: what an engineer reads.

The printed numbers are checked against values computed here (not by the code that
prints them): a µm value is the JSON's mm times 1000 with 4 significant digits, a
strut excess is the requested length minus the limit, and so on.
"""

from __future__ import annotations

import csv
import hashlib
import json
import re
import tomllib

import numpy as np
import pytest
import tomli_w

from antenna_metrology.config import load_config
from antenna_metrology.frames import POSE_FIELDS
from antenna_metrology.hexapod import Hexapod
from antenna_metrology.psd import Layout, unit_direction


@pytest.fixture
def cfg(run, tmp_path):
    run("twin", "init", tmp_path / "cfg")
    return tmp_path / "cfg"


def _g4(v: float) -> str:
    """4 significant digits, trailing zeros kept (0.3005, 4.530, 1.000)."""
    return f"{v:#.4g}".rstrip(".")


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _poses(path) -> np.ndarray:
    return np.array([[float(r[k]) for k in POSE_FIELDS] for r in _rows(path)])


# ------------------------------------------------------------------ item 1: --relative


def test_round_trip_simulate_solve_relative_compare(run, cfg, tmp_path):
    tel = cfg / "telescope-110m.toml"
    truth, spots, est = tmp_path / "t.csv", tmp_path / "s.csv", tmp_path / "e.csv"
    run("twin", "poses", "--random", "40", "--range",
        "x_mm=-0.5:0.5,y_mm=-0.5:0.5,z_mm=-0.5:0.5,rx_deg=-0.005:0.005", "-o", truth)  # fmt: skip
    run("psd", "simulate", tel, "--poses", truth, "--relative", "-o", spots, "--seed", "3")
    run("psd", "solve", tel, spots, "--relative", "-o", est)
    # the written poses are displacements (z near 0, not the 6000 mm of body_nominal)
    got, want = _poses(est), _poses(truth)
    assert np.abs(got[:, 2]).max() < 1.0
    # ... within a few sigma of the truth: sigma x 0.3 µm, z 4.5 µm, rx 2.2 arcsec
    # (the crlb test below); 6 sigma bounds a 40-frame max (observed < 4 sigma)
    tol = np.array([0.3e-3, 0.3e-3, 4.5e-3, 2.2 / 3600, 2.2 / 3600, 0.1 / 3600]) * 6
    assert np.all(np.abs(got - want) <= tol)
    r = run("compare", truth, est, "--truth-relative", "--estimate-relative", "--json")
    doc = json.loads(r.stdout)
    assert doc["n"] == 40
    dofs = {d["column"]: d for d in doc["dofs"]}
    # an honest sigma covers 68 % of the errors; 40 frames: +- 3 x 7.4 % (observed 58-76 %)
    for d in dofs.values():
        assert 0.45 <= d["coverage"] <= 0.92, d
    # the printed table: µm and arcsec, 4 significant digits, from the JSON's values
    text = run("compare", truth, est, "--truth-relative", "--estimate-relative").stdout
    x = dofs["x_mm"]  # compare's numbers are in µm and arcsec
    assert f"{_g4(x['rms'])} µm" in text.splitlines()[2]


def test_crlb_prints_micrometres_and_arcsec(run, cfg):
    tel = cfg / "telescope-110m.toml"
    doc = json.loads(run("psd", "crlb", tel, "--pose", "0,0,0,0,0,0", "--relative",
                         "--json").stdout)  # fmt: skip
    text = run("psd", "crlb", tel, "--pose", "0,0,0,0,0,0", "--relative").stdout
    s = doc["sigma"]
    # the example: 3.005e-04 mm must read 0.3005 µm
    assert f"x   {_g4(s['x_mm'] * 1e3)} µm" in text and _g4(s["x_mm"] * 1e3) == "0.3005"
    assert f"z   {_g4(s['z_mm'] * 1e3)} µm" in text
    assert f"rx  {_g4(s['rx_deg'] * 3600)} arcsec" in text
    assert "e-0" not in text  # no scientific notation on screen


# ------------------------------------------------------------------ item 4: quiet failures


def test_simulate_counts_spots_off_the_detector_apart_from_lost(run, cfg, tmp_path):
    tel = cfg / "telescope-110m.toml"
    poses = tmp_path / "p.csv"
    poses.write_text(
        "frame,t_s,x_mm,y_mm,z_mm,rx_deg,ry_deg,rz_deg,status\n"
        "0,0,0,0,0,0,0,0,ok\n1,0.1,30,0,0,0,0,0,ok\n2,0.2,0,30,0,0,0,0,ok\n"
    )
    r = run("psd", "simulate", tel, "--poses", poses, "--relative", "-o", tmp_path / "s.csv",
            "--json")  # fmt: skip
    doc = json.loads(r.stdout)
    # independent count: slots on the active area at the nominal pose but not at the pose
    lay = Layout.from_config(load_config(tel).psd)
    sd, sb = lay.all_slots()
    from antenna_metrology.frames import compose

    p = compose(lay.body_nominal, _poses(poses))
    inside = lay.predict(p, sd, sb)[2]
    off = int((inside[0][None, :] & ~inside).sum())
    assert off > 0 and doc["off_detector"] == off and doc["lost"] == 0
    assert doc["frames_off_detector"] == 2
    text = run("psd", "simulate", tel, "--poses", poses, "--relative", "-o",
               tmp_path / "s.csv")  # fmt: skip
    assert f"0 lost (dropout), {off} spots off their detector in 2 frames" in text.stdout
    assert "(0 lost)" not in text.stdout
    assert "fell off the active area in 2 of 3 frames" in text.stderr


def test_config_with_beams_on_the_back_of_every_detector_is_not_valid(run, cfg, tmp_path):
    text = (cfg / "seed-psd-experiment.toml").read_text()
    assert "mount = { rx_deg = 180.0 }" in text
    back = tmp_path / "back.toml"
    back.write_text(text.replace("mount = { rx_deg = 180.0 }", "mount = { rx_deg = 0.0 }"))
    r = run("config", "check", back, code=2)
    assert "arrives on its back face" in r.stderr and "rx_deg = 180" in r.stderr
    run("psd", "crlb", back, "--pose", "0,0,0,0,0,0", code=2)


def test_fit_beams_refuses_degenerate_and_overflowing_points(run, tmp_path):
    same = tmp_path / "same.csv"
    same.write_text("beam,x_mm,y_mm,z_mm\nb1,1,2,3\nb1,1,2,3\nb1,1,2,3\n")
    r = run("psd", "fit-beams", same, "-o", tmp_path / "f.toml", code=2)
    assert "all 3 calibration points are the same point" in r.stderr
    assert not (tmp_path / "f.toml").exists()
    huge = tmp_path / "huge.csv"
    huge.write_text("beam,x_mm,y_mm,z_mm\nb1,1,2,3\nb1,1,2,4\nb1,1,2,1e300\n")
    with _no_warnings():
        r = run("psd", "fit-beams", huge, code=2)
    assert "column 'z_mm': number 1e+300 is out of range" in r.stderr  # the reader (1e100)
    assert "RuntimeWarning" not in r.stderr and "inf" not in r.stdout


class _no_warnings:
    def __enter__(self):
        import warnings

        self._cm = warnings.catch_warnings()
        self._cm.__enter__()
        warnings.simplefilter("error")  # a numpy overflow warning fails the test

    def __exit__(self, *exc):
        return self._cm.__exit__(*exc)


def test_unit_direction_does_not_overflow():
    # |(1e200, 0, 1e200)| overflows a plain sum of squares (1e400)
    np.testing.assert_allclose(
        unit_direction([0, 0, 0], [1e200, 0.0, 1e200]), [2**-0.5, 0.0, 2**-0.5], rtol=1e-15
    )
    np.testing.assert_allclose(unit_direction([0, 0, 0], [0, 3e-200, 4e-200]), [0, 0.6, 0.8])


def test_pointing_budget_at_pitches_near_the_zenith(run, cfg):
    # each of 0.1, 0.2, 0.3 worked alone; together they read as radians ("pose not finite")
    r = run("pointing", "budget", cfg / "telescope-110m.toml", "--pitch-deg", "0.1,0.2,0.3",
            "--json")  # fmt: skip
    doc = json.loads(r.stdout)
    fbg = [row for row in doc["rows"] if row["name"] == "platform pose (fbg)"]
    assert len(fbg) == 3 and all(np.isfinite(row["el_arcsec"]) for row in fbg)
    assert [row["elevation_deg"] for row in fbg] == pytest.approx([89.9, 89.8, 89.7])


# ------------------------------------------------------------------ item 5: actionable


def test_fit_beams_fragment_merges_into_the_config(run, cfg, tmp_path):
    exp = cfg / "seed-psd-experiment.toml"
    doc = tomllib.loads(exp.read_text())
    rng = np.random.default_rng(1)
    rows = ["beam,x_mm,y_mm,z_mm"]
    for b in doc["psd"]["beams"]:
        o, d = np.array(b["origin_mm"]), np.array(b["direction"], float)
        d /= np.linalg.norm(d)
        for t in np.linspace(200.0, 2000.0, 12):
            p = o + t * d + rng.normal(0, 1e-3, 3)
            rows.append(f"{b['name']},{float(p[0])!r},{float(p[1])!r},{float(p[2])!r}")
    cal = tmp_path / "cal.csv"
    cal.write_text("\n".join(rows) + "\n")
    frag = tmp_path / "beams.toml"
    r = run("psd", "fit-beams", cal, "--config", exp, "-o", frag)
    assert r.stderr == ""
    new = tomllib.loads(frag.read_text())["psd"]["beams"]
    assert [b["detector"] for b in new] == [b["detector"] for b in doc["psd"]["beams"]]
    # merge without editing: the fragment's tables replace the configuration's
    doc["psd"]["beams"] = new
    merged = tmp_path / "merged.toml"
    merged.write_text(tomli_w.dumps(doc))
    run("config", "check", merged)
    lay = Layout.from_config(load_config(merged).psd)
    assert lay.beam_detectors == ("psd1", "psd1", "psd1")
    # the fitted lines are the configured ones to the 1 µm calibration noise
    old = Layout.from_config(load_config(exp).psd)
    assert np.abs(lay.directions - old.directions).max() < 1e-5
    # the printed rms is the JSON's, in µm
    j = json.loads(run("psd", "fit-beams", cal, "--config", exp, "--json").stdout)
    assert f"rms {_g4(j['beams']['L1']['rms_mm'] * 1e3)} µm over 12 points" in r.stdout


def test_design_prints_targets_next_to_what_it_achieved(run, tmp_path):
    out = tmp_path / "a.toml"
    args = ("psd", "design", "--detectors", "4", "--samples", "300", "--resolution-um", "1")
    doc = json.loads(run(*args, "-o", out, "--json").stdout)
    r = run(*args)
    c = doc["chosen"]
    assert doc["targets"]["sigma_mm"] == 0.005 and doc["met"]
    for k, unit, f in (("x_mm", "µm", 1e3), ("rx_deg", "arcsec", 3600.0)):
        want = f"<= {_g4(doc['targets']['sigma_mm' if unit == 'µm' else 'sigma_deg'] * f)} {unit}"
        line = next(
            ln for ln in r.stdout.splitlines() if f"worst one-sigma {k.split('_')[0]} " in ln
        )
        assert want in line and f"{_g4(c['worst_sigma'][k] * f)} {unit}" in line, line
        assert line.rstrip().endswith("ok")
    assert "checked at 301 poses" in r.stdout and "--samples 300" in r.stderr
    # the layout carries the resolution the bound used (not 0.0)
    det = tomllib.loads(out.read_text())["psd"]["detectors"]
    assert {d["resolution_um"] for d in det} == {1.0}


# ------------------------------------------------------------------ item 3: struts L1-L6


def test_ik_violations_name_struts_l1_l6_with_units(run, cfg):
    lab = cfg / "seed-hexapod-lab.toml"
    hx = Hexapod.from_config(load_config(lab).hexapod)
    r = run("hexapod", "ik", lab, "--pose", "0,0,30,0,0,0", "--relative", code=3)
    d = np.zeros(6)
    d[2] = 30.0
    excess = hx.lengths(hx.pose_from_displacement(d)) - hx.strut_max_mm
    for i in np.flatnonzero(excess > 0):
        assert f"strut L{i + 1}: {_g4(excess[i])} mm beyond strut_max_mm" in r.stdout
    assert "strut 0" not in r.stdout + r.stderr and "L0" not in r.stdout


# ------------------------------------------------------------------ items 6-8: reports


def _self_contained(text: str) -> None:
    assert text.startswith("<!doctype html>")
    assert "http://" not in text and "https://" not in text
    for src in re.findall(r'src="([^"]*)"', text):
        assert src.startswith("data:image/png;base64,")


def test_solve_report(run, cfg, tmp_path):
    tel = cfg / "telescope-110m.toml"
    truth, spots, est = tmp_path / "t.csv", tmp_path / "s.csv", tmp_path / "e.csv"
    run("twin", "poses", "--random", "12", "--range", "x_mm=-0.2:0.2", "-o", truth)
    run("psd", "simulate", tel, "--poses", truth, "--relative", "-o", spots)
    page = tmp_path / "r.html"
    run("psd", "solve", tel, spots, "--relative", "--truth", truth, "-o", est, "--report", page)
    text = page.read_text(encoding="utf-8")
    _self_contained(text)
    assert str(tel) in text and hashlib.sha256(tel.read_bytes()).hexdigest() in text
    assert '<td>ok</td><td class="num">12</td>' in text
    # the mean one-sigma of x, from the written table (mm -> µm)
    sx = np.mean([float(r["sx_mm"]) for r in _rows(est)])
    assert '<td>x</td><td class="num">' in text and f"{_g4(sx * 1e3)} µm" in text
    # the RMS error of x against the truth, computed here
    err = _poses(est)[:, 0] - _poses(truth)[:, 0]
    assert f"{_g4(float(np.sqrt(np.mean(err**2))) * 1e3)} µm" in text
    assert text.count("<img") == 1 and "Data issues" in text
    with pytest.raises(AssertionError):
        run("psd", "solve", tel, spots, "--report", tmp_path / "r.txt")


def test_compensate_report_and_the_growth_note(run, cfg, tmp_path):
    comp = cfg / "seed-lab-compensation.toml"
    hx = Hexapod.from_config(load_config(comp).hexapod)
    page = tmp_path / "h.html"
    r = run("hexapod", "compensate", comp, "--pitch-deg", "0,60", "--repeats", "3",
            "--report", page)  # fmt: skip
    doc = json.loads(run("hexapod", "compensate", comp, "--pitch-deg", "0,60", "--repeats",
                         "3", "--json").stdout)  # fmt: skip
    noisy = doc["noisy"]["rows"][0]["fbg"]
    # pitch 0: the twin's sag is zero, so the noisy correction only adds the noise: said
    assert doc["noisy"]["rows"][0]["uncorrected"]["translation_mm"] == 0.0
    note = next(ln for ln in r.stdout.splitlines() if "note: fbg:" in ln)
    assert f"-> {_g4(noisy['translation_mm'] * 1e3)} µm / {_g4(noisy['rotation_arcsec'])} " in note
    assert "sag is zero at pitch 0" in note and "noise" in note
    text = page.read_text(encoding="utf-8")
    _self_contained(text)
    assert hashlib.sha256(comp.read_bytes()).hexdigest() in text
    assert "<th>L1</th>" in text and "<th>L6</th>" in text and "strut 0" not in text
    # noise-free at pitch 0 commands the nominal lengths (computed here), 7 digits
    nominal = hx.lengths(hx.subreflector2platform_nominal)
    assert f"{nominal[0]:#.7g} mm" in text
    assert f"{hx.strut_max_mm:#.7g} mm" in text
    assert "sag is zero at pitch 0" in text and text.count("<img") >= 2


def test_progress_only_on_a_terminal_and_never_with_json(monkeypatch, capsys):
    import sys

    from antenna_metrology.cli.common import progress

    assert list(progress(True)([1, 2], "x")) == [1, 2]
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    assert not progress(False).show  # --json
    p = progress(True)
    assert p.show
    with p.stage("long step"):
        pass
    assert list(p(iter([1, 2, 3]), "chunks", stream=True)) == [1, 2, 3]
    err = capsys.readouterr().err
    assert "long step ... done in " in err and "chunks: 3 done" in err


def test_solve_report_lists_rejected_spots_with_their_time(run, cfg, tmp_path):
    tel = cfg / "telescope-110m.toml"
    poses, spots = tmp_path / "p.csv", tmp_path / "s.csv"
    poses.write_text(
        "frame,t_s,x_mm,y_mm,z_mm,rx_deg,ry_deg,rz_deg,status\n"
        "10,2.5,0,0,0,0,0,0,ok\n11,2.6,0.1,0,0,0,0,0,ok\n"
    )
    run("psd", "simulate", tel, "--poses", poses, "--relative", "-o", spots)
    rows = _rows(spots)
    rows[0]["u_mm"] = repr(float(rows[0]["u_mm"]) + 0.02)  # a 20 µm outlier in frame 10
    bad = tmp_path / "bad.csv"
    with open(bad, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    page = tmp_path / "r.html"
    run("psd", "solve", tel, bad, "--report", page)
    text = page.read_text(encoding="utf-8")
    name = f"{rows[0]['detector']}/{rows[0]['beam']}"
    # one row: time 2.5 s, frame 10, what was rejected
    assert '<td class="num">2.5</td><td class="num">10</td><td>rejected spots</td>' in text
    assert name in text and "None found" not in text


def test_fbg_solve_counts_frames_with_a_degraded_leg_and_reports_them(run, tmp_path):
    # review 5: "20 frames: ok 20" while 11 frames had a leg solved without a grating, and
    # the report's data issues had no times; one warning per batch for the same exclusion
    import csv

    from antenna_metrology.config import example_text

    cfg = tmp_path / "lab.toml"
    cfg.write_text(example_text("seed-fbg-lab"))
    wl, t, p = (tmp_path / n for n in ("wl.csv", "t.csv", "p.csv"))
    run("fbg", "simulate", cfg, "--pitch-deg", "30", "--repeats", "20", "--noise-pm", "1",
        "-o", wl, "--temperatures-out", t, "--pitches-out", p)  # fmt: skip
    with wl.open() as fh:
        rows = list(csv.reader(fh))
    for r in rows[1:]:
        if r[1] == "leg1-a" and float(r[0]) >= 10:
            r[2] = str(float(r[2]) + 0.3)  # a 300 pm step: far beyond 1 pm noise
        if r[1] == "leg2-b" and float(r[0]) == 5:
            r[2] = "nan"
    with wl.open("w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    sr = tmp_path / "sr.csv"
    run("fbg", "strain", cfg, wl, "--temperatures", t, "-o", sr)
    r = run("fbg", "solve", cfg, sr, "--pitches", p, "--report", tmp_path / "r.html")
    first = r.stdout.splitlines()[0]
    assert first.startswith("20 frames: ok 20 (11 of them with a leg solved without")
    assert "leg1 10, leg2 1" in first
    assert r.stderr.count("leg1-a excluded in") == 1 and "excluded in 10 frame(s)" in r.stderr
    html = (tmp_path / "r.html").read_text()
    assert html.count("leg degraded") == 11  # one row per frame, with its time
    assert '<td class="num">5</td>' in html or ">5 s<" in html or "<td>5</td>" in html


def test_crlb_warns_of_weakly_observable_components(run, tmp_path):
    # review 5: seed-psd-experiment at its nominal pose: rx 279 deg one-sigma, exit 0, silent.
    # docs/psd.md: that layout's rx, ry are essentially unobservable
    from antenna_metrology.config import example_text

    cfg = tmp_path / "exp.toml"
    cfg.write_text(example_text("seed-psd-experiment"))
    r = run("psd", "crlb", cfg, "--pose", "0,0,0,0,0,0", "--relative")
    assert "weakly observable" in r.stderr and "rx " in r.stderr and "ry " in r.stderr
    cfg2 = tmp_path / "t.toml"
    cfg2.write_text(example_text("telescope-110m"))
    r = run("psd", "crlb", cfg2, "--pose", "0,0,0,0,0,0", "--relative")
    assert "weakly" not in r.stderr  # 0.3 µm / 2.2 arcsec: well observed


def test_solve_relative_warns_of_an_absolute_truth(run, tmp_path):
    # review 5: psd solve --relative --truth <absolute table> reported a -6000 mm bias silently
    from antenna_metrology.config import example_text

    cfg = tmp_path / "t.toml"
    cfg.write_text(example_text("telescope-110m"))
    rel, ab, sp = tmp_path / "rel.csv", tmp_path / "abs.csv", tmp_path / "sp.csv"
    run("twin", "poses", "--random", 5, "--range", "x_mm=-1:1", "-o", rel, "--seed", 4)
    run("twin", "poses", "--random", 5, "--range", "x_mm=-1:1", "-o", ab, "--seed", 4,
        "--absolute", "--config", cfg)  # fmt: skip
    run("psd", "simulate", cfg, "--poses", rel, "--relative", "-o", sp)
    r = run("psd", "solve", cfg, sp, "--relative", "--truth", ab, "-o", tmp_path / "o.csv")
    assert "is the truth absolute (body2antenna)?" in r.stderr
    r = run("psd", "solve", cfg, sp, "--relative", "--truth", rel, "-o", tmp_path / "o2.csv")
    assert "body_nominal" not in r.stderr
