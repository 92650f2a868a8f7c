"""antmet encoders: simulate -> analyze JSON -> model TOML -> compare, against the library."""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest

import antenna_metrology as am
from antenna_metrology.encoders import (
    EncoderSet,
    MechanismTwin,
    analyze_log,
    compare_runs,
    fit_correction,
    minimum_backlash_mm,
)
from antenna_metrology.io import ENCODER_LOG, read_table


@pytest.fixture
def lab(run, tmp_path):
    run("twin", "init", tmp_path)
    cfg = tmp_path / "seed-elevation-lab.toml"
    return cfg, EncoderSet.from_config(am.load_config(cfg).encoders)


def _analysis(log, enc):
    return analyze_log(read_table(log, ENCODER_LOG).columns, enc, source=str(log))


def test_chain(run, lab, tmp_path):
    cfg, enc = lab
    log = tmp_path / "log.csv"
    r = run("encoders", "simulate", "--preset", "seed-lab", "--drive", "dual", "-o", log, "--json")
    sim = json.loads(r.output)
    # 1 s rest, 85 s up at 1 deg/s, 1 s pause, 85 s down, 1 s rest, both ends sampled
    lo, hi = enc.elevation_range_deg
    assert sim["samples"] == round((1 + (hi - lo) + 1 + (hi - lo) + 1) * enc.sample_rate_hz) + 1
    assert sim["channels"] == ["a", "b", "c", "d"]
    g = enc.gears
    assert sim["backlash_jmin_mm"] == pytest.approx(
        minimum_backlash_mm(g.center_distance_mm, g.module_mm), rel=1e-12
    )
    assert sim["backlash_jmin_mm"] == MechanismTwin(drive="dual").backlash_mm(enc)

    r = run("encoders", "analyze", log, "--config", cfg, "--json", "--report", tmp_path / "r.html")
    doc = json.loads(r.output)
    an = _analysis(log, enc)
    # the JSON is the library's result (through a JSON round trip), value by value
    assert doc == json.loads(json.dumps(an.as_dict()))
    st = an.statistics()
    for err in ("backlash", "bearing", "motor_b"):
        for seg in ("up", "down", "cycle"):
            assert doc[err][seg]["mean_deg"] == pytest.approx(getattr(st[err], seg).mean_deg)
    # calibration pin (tests/encoders): dual drive backlash 0.060 / 0.130 deg at 1 %
    assert doc["backlash"]["cycle"]["mean_deg"] == pytest.approx(0.05953524, rel=0.01)
    assert doc["backlash"]["cycle"]["max_deg"] == pytest.approx(0.12941238, rel=0.01)
    assert doc["samples"] == sim["samples"] and doc["excluded_samples"] == 0
    assert [s["kind"] for s in doc["segments"]] == ["pause", "up", "pause", "down", "pause"]
    assert (tmp_path / "r.html").read_text().count("data:image/png;base64") == 3

    out = tmp_path / "corr.toml"
    r = run("encoders", "model", log, "--config", cfg, "-o", out, "--json")
    corr = tomllib.loads(out.read_text())["correction"]
    cm = fit_correction(an, "bearing")
    assert corr["tpoint_arcsec"] == pytest.approx(cm.tpoint_arcsec, rel=1e-12)
    assert corr["table"]["up_deg"] == pytest.approx(cm.table_deg["up"], rel=1e-12)
    # one bin per degree over the moving samples' elevations
    assert len(corr["table"]["elevation_deg"]) == len(cm.elevation_deg)
    # (D reads the elevation with its eccentricity and noise: the lowest moving
    # sample lies a little below 5 deg, in the bin 4-5 deg)
    moving = an.segment != 0
    first_bin = np.floor(an.elevation_deg[moving].min()) + 0.5
    assert corr["table"]["elevation_deg"][0] == pytest.approx(first_bin)
    printed = json.loads(r.stdout)
    assert "does not separate IE and ECEC" in r.stderr  # the 5-90 deg arc
    assert printed["output"] == str(out)
    assert printed["residual_rms_deg"] == pytest.approx(cm.residual_rms_deg, rel=1e-12)
    # the round trip: the exported file's own formula (its header) with its own
    # values, applied to the log, leaves a smaller residual than no correction
    header = [ln for ln in out.read_text().splitlines() if ln.startswith("#")]
    assert any("el_encoder = el - IE - ECEC cos(el) - ECES sin(el)" in ln for ln in header)
    tp = corr["tpoint_arcsec"]
    ok = np.isfinite(an.error("bearing")) & (an.segment != 0)
    d = an.elevation_deg[ok]
    c = d - an.error("bearing")[ok] - an.reference_deg["bearing"]  # the raw C
    rad = np.deg2rad(d)
    pred = d - (tp["IE"] + tp["ECEC"] * np.cos(rad) + tp["ECES"] * np.sin(rad)) / 3600
    after = np.sqrt(np.mean((c - pred) ** 2))
    assert after < 0.1 * np.sqrt(np.mean((c - d) ** 2))
    assert corr["round_trip_rms_arcsec"]["tpoint_applied"] == pytest.approx(after * 3600)
    # labelled arrays, standard errors and correlation in the file
    assert corr["tpoint_terms"] == ["IE", "ECEC", "ECES"]
    assert set(corr["tpoint_sigma_arcsec"]) == {"IE", "ECEC", "ECES"}
    assert len(corr["tpoint_correlation"]) == 3
    assert corr["coefficient_terms"][:3] == ["a0", "a1", "b1"]
    assert {"coefficients_deg", "table.up_deg", "tpoint_arcsec"} <= set(corr["labels"])
    assert printed["warnings"] == cm.warnings and cm.warnings


def test_compare_and_plots(run, lab, tmp_path):
    cfg, enc = lab
    logs = []
    for drive in ("single", "dual"):
        logs.append(tmp_path / f"{drive}.csv")
        run("encoders", "simulate", "--drive", drive, "-o", logs[-1])
    r = run("encoders", "compare", *logs, "--config", cfg, "--json", "--plot", tmp_path / "r.png")
    assert (tmp_path / "r.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = json.loads(r.output)["rows"]
    lib = compare_runs({str(p): _analysis(p, enc) for p in logs}, str(logs[0]))
    assert rows == json.loads(json.dumps(lib.as_dict()["rows"]))
    dual = rows[1]
    assert dual["run"] == str(logs[1])
    assert dual["backlash_mean_change_pct"] == pytest.approx(
        100 * (dual["backlash_mean_deg"] / rows[0]["backlash_mean_deg"] - 1)
    )
    png = tmp_path / "h.png"
    run("encoders", "analyze", logs[0], "--config", cfg, "--plot", png)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # --plot into folders that do not exist yet: created, like -o and --report
    png = tmp_path / "new" / "dir" / "h.png"
    run("encoders", "analyze", logs[0], "--config", cfg, "--plot", png)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    png = tmp_path / "new2" / "r.png"
    run("encoders", "compare", *logs, "--config", cfg, "--plot", png)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    png = tmp_path / "new3" / "c.png"
    run(
        "encoders",
        "model",
        logs[0],
        "--config",
        cfg,
        "-o",
        tmp_path / "n4" / "m.toml",
        "--plot",
        png,
    )
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    png2 = tmp_path / "c.png"
    run("encoders", "model", logs[0], "--config", cfg, "-o", tmp_path / "m.toml", "--plot", png2)
    assert png2.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bad_log_exit_2(run, lab, tmp_path):
    cfg, _ = lab
    log = tmp_path / "bad.csv"
    log.write_text("t_s,d_counts\n0,1\n0.01,1.5\n")
    r = run("encoders", "analyze", log, "--config", cfg, code=2)
    assert "expected an integer" in r.stderr


def test_model_of_a_missing_error_exit_2(run, lab, tmp_path):
    cfg, _ = lab
    log = tmp_path / "single.csv"
    run("encoders", "simulate", "-o", log)  # one motor: no B, so no motor_b error
    r = run(
        "encoders",
        "model",
        log,
        "--config",
        cfg,
        "--error",
        "motor_b",
        "-o",
        tmp_path / "m.toml",
        code=2,
    )
    assert "no motor_b error" in r.stderr


def test_simulate_refuses_non_finite_offsets_exit_2(run, tmp_path):
    # review 10: --y1-mm nan wrote c_counts = 0 and exited 0
    for opt in (("--y1-mm", "nan"), ("--y2-mm", "1e308")):
        r = run("encoders", "simulate", *opt, "-o", tmp_path / "x.csv", code=2)
        # the option as the user typed it, and what was expected of it
        assert f"Invalid value for '{opt[0]}'" in r.stderr
        assert "expected a number" in r.stderr
    assert not (tmp_path / "x.csv").exists()


def _write_log(path, cols):
    from antenna_metrology.io import write_table

    write_table(path, ENCODER_LOG, cols)
    return path


def test_analyze_text_without_a_cycle_and_without_c(run, lab, tmp_path):
    # review 5 (the 'cycle' headline of a way-up-only log) and 23 (bearing silently
    # left out when C is not in the log)
    from antenna_metrology.encoders import simulate_log

    cfg, enc = lab
    cols, _ = simulate_log(enc, MechanismTwin(drive="dual"), seed=1)
    up = _write_log(tmp_path / "up.csv", {k: v[:8600] for k, v in cols.items() if k != "c_counts"})
    r = run("encoders", "analyze", up, "--config", cfg)
    doc = json.loads(run("encoders", "analyze", up, "--config", cfg, "--json").stdout)
    # the way-up mean (about 0.058 deg = 208 arcsec) in arcsec, 4 significant digits
    mean_up = doc["backlash"]["up"]["mean_deg"]
    assert 0.05 < mean_up < 0.1  # (below 0.1 deg: shown in arcsec)
    assert f"backlash  no complete cycle: up mean {mean_up * 3600:#.4g} arcsec" in r.stdout
    assert "bearing   not separated (c_counts not in the log" in r.stdout
    assert doc["backlash"]["cycle"]["mean_deg"] is None


def test_analyze_stuck_reference_exits_refused(run, lab, tmp_path):
    # review 22: D stuck over the whole log exited 0 with nothing separated
    from antenna_metrology.encoders import simulate_log

    cfg, enc = lab
    cols, _ = simulate_log(enc, MechanismTwin(drive="dual"), seed=1)
    cols["d_counts"][:] = cols["d_counts"][0]
    log = _write_log(tmp_path / "stuck.csv", cols)
    r = run("encoders", "analyze", log, "--config", cfg, code=3)
    assert "stuck on d" in r.stdout and "no error separated" in r.stderr


def test_compare_refuses_bad_baselines_and_repeated_logs(run, lab, tmp_path):
    # review 21: --baseline 5 silently dropped the change columns, -1 was accepted and
    # the same file twice collapsed to one row
    cfg, _ = lab
    log = tmp_path / "log.csv"
    run("encoders", "simulate", "-o", log)
    for b in ("5", "-1"):
        r = run("encoders", "compare", log, "--config", cfg, "--baseline", b, code=2)
        assert "--baseline: expected a run index 0..0" in r.stderr
    r = run("encoders", "compare", log, log, "--config", cfg, code=2)
    assert "more than once" in r.stderr


def test_preset_takes_the_example_name_and_report_is_readable(run, lab, tmp_path):
    # review 30: --preset seed-lab only, while the example is seed-elevation-lab; the HTML
    # report printed 17-digit numbers and a raw "Data issues []"
    cfg, _ = lab
    log = tmp_path / "log.csv"
    run("encoders", "simulate", "--preset", "seed-elevation-lab", "-o", log)
    html_path = tmp_path / "r.html"
    run("encoders", "analyze", log, "--config", cfg, "--report", html_path)
    text = html_path.read_text()
    assert '<h2>Data issues</h2><p class="none">None found.</p>' in text and "[]" not in text
    import re

    # every statistic with its unit and 4 significant digits (issue 15)
    cells = re.findall(r'<td class="num">(-?[0-9.e+-]+) (deg|arcsec)</td>', text)
    assert len(cells) == 2 * 3 * 3  # backlash, bearing x up, down, cycle x mean, std, max
    assert all(len(c.lstrip("-").replace(".", "").lstrip("0")) <= 4 for c, _ in cells)
    assert "<td>configuration SHA-256</td>" in text and str(cfg) in text


def test_simulate_warns_of_a_large_log(run, tmp_path, monkeypatch):
    # review 30: --speed-deg-s 0.001 wrote 17 M rows without a word; the threshold is
    # lowered here so that the test writes a normal log
    import antenna_metrology.cli.encoders as cli_enc

    monkeypatch.setattr(cli_enc, "LARGE_LOG_SAMPLES", 1000)
    r = run("encoders", "simulate", "-o", tmp_path / "x.csv")
    assert "antmet: warning: 17,301 samples written (1 deg/s" in r.stderr
    monkeypatch.setattr(cli_enc, "LARGE_LOG_SAMPLES", 5_000_000)
    assert "warning" not in run("encoders", "simulate", "-o", tmp_path / "y.csv").stderr


# ---------------------------------------------------------------- issue 12: chunked


def _sorted_issues(doc):
    doc = dict(doc)
    doc["issues"] = sorted(doc["issues"], key=lambda i: (i["first_sample"], i["kind"]))
    return doc


@pytest.fixture
def long_log(run, lab, tmp_path):
    # 4 cycles at 100 Hz: 689 s, longer than the stream's 600 s block (two blocks)
    log = tmp_path / "long.csv"
    run("encoders", "simulate", "--preset", "seed-lab", "--cycles", 4, "--drive", "dual", "-o", log)
    return log


@pytest.mark.parametrize("chunk_rows", [7, 8650, 100_000])
def test_analyze_reads_in_chunks_with_the_whole_log_result(run, lab, long_log, chunk_rows):
    cfg, enc = lab
    r = run("encoders", "analyze", long_log, "--config", cfg, "--json", "--chunk-rows", chunk_rows)
    doc = json.loads(r.output)
    want = json.loads(json.dumps(_analysis(long_log, enc).as_dict()))
    assert doc["samples"] == want["samples"] == 68_901
    # the statistics to rounding (per-segment sums combined; observed <= 1e-16 deg),
    # everything else exactly
    for err in ("backlash", "bearing", "motor_b"):
        for kind in ("up", "down", "cycle"):
            for f in ("mean_deg", "std_deg", "max_deg"):
                assert doc[err][kind][f] == pytest.approx(want[err][kind][f], abs=1e-12)
            assert doc[err][kind]["samples"] == want[err][kind]["samples"]
        assert len(doc[err]["cycles"]) == 4
    for k in ("segments", "excluded_samples", "excluded_samples_by_error", "notes", "reference"):
        assert doc[k] == want[k], k
    assert _sorted_issues(doc)["issues"] == _sorted_issues(want)["issues"]


def test_model_accumulates_in_chunks_with_the_whole_log_result(run, lab, long_log, tmp_path):
    cfg, enc = lab
    out = tmp_path / "c.toml"
    run("encoders", "model", long_log, "--config", cfg, "-o", out, "--chunk-rows", 5000)
    got = tomllib.loads(out.read_text())["correction"]
    want = fit_correction(_analysis(long_log, enc), "bearing").as_dict()
    # QR accumulated block by block against one lstsq: observed 1e-12 relative
    for key in (
        "tpoint_arcsec",
        "tpoint_sigma_arcsec",
        "round_trip_rms_arcsec",
        "residual_rms_deg",
    ):
        for k, v in want[key].items():
            assert got[key][k] == pytest.approx(v, rel=1e-9), (key, k)
    np.testing.assert_allclose(
        got["coefficients_deg"]["up"], want["coefficients_deg"]["up"], rtol=1e-9
    )
    np.testing.assert_allclose(got["table"]["down_deg"], want["table"]["down_deg"], rtol=1e-9)
    assert got["warnings"] == want["warnings"]


def test_model_on_the_way_up_only_says_what_is_missing(run, lab, tmp_path):
    # issue 11 leftover: a log of the way up only must not crash writing TOML
    cfg, _ = lab
    log = tmp_path / "log.csv"
    run("encoders", "simulate", "--preset", "seed-lab", "-o", log)
    cols = read_table(log, ENCODER_LOG).columns
    up = tmp_path / "up.csv"
    from antenna_metrology.io import write_table

    write_table(up, ENCODER_LOG, {k: v[:8650] for k, v in cols.items()})
    out = tmp_path / "c.toml"
    r = run("encoders", "model", up, "--config", cfg, "-o", out, code=2)
    assert "too few good pitch-down samples" in r.stderr
    assert not out.exists()


def test_model_refuses_non_finite_terms_before_writing(run, lab, tmp_path, monkeypatch):
    # a model with a term the log does not determine (NaN) is refused, naming it, and
    # no file is written (before: "not TOML serializable" from tomli_w)
    cfg, _ = lab
    log = tmp_path / "log.csv"
    run("encoders", "simulate", "--preset", "seed-lab", "-o", log)
    from antenna_metrology.encoders import CorrectionAccumulator

    real = CorrectionAccumulator.result

    def nan_sigma(self, *a, **kw):
        cm = real(self, *a, **kw)
        cm.tpoint_sigma_arcsec["ECES"] = float("nan")
        return cm

    monkeypatch.setattr(CorrectionAccumulator, "result", nan_sigma)
    out = tmp_path / "c.toml"
    r = run("encoders", "model", log, "--config", cfg, "-o", out, code=2)
    assert "does not determine tpoint_sigma_arcsec.ECES" in r.stderr
    assert not out.exists()


def test_analyze_names_issue_times_and_why_samples_are_excluded(run, lab, tmp_path):
    import re

    from antenna_metrology.encoders import simulate_log

    cfg, enc = lab
    cols, _ = simulate_log(enc, MechanismTwin(), seed=2)
    first, last = 3000, 3199  # a 200-sample glitch of C: its times from the log itself
    cols["c_counts"] = cols["c_counts"].copy()
    cols["c_counts"][first : last + 1] += 50_000
    log = _write_log(tmp_path / "glitch.csv", cols)
    html_path = tmp_path / "r.html"
    r = run("encoders", "analyze", log, "--config", cfg, "--report", html_path)
    t0, t1 = cols["t_s"][first], cols["t_s"][last]
    # at 100 Hz a time to the sample has two decimals
    assert enc.sample_rate_hz == 100.0
    want = f"glitch on c: {t0:.2f} s - {t1:.2f} s (200 samples, "
    m = re.search(re.escape(want) + r"\+(\d+) counts\), excluded", r.stdout)
    # the jump's size in counts: 50000 plus the count noise of two samples (0.5 counts each)
    assert m and abs(int(m.group(1)) - 50_000) <= 3, r.stdout
    n = cols["t_s"].size
    assert f"{n} samples, 200 ({200 / n * 100:#.4g} %) excluded from the statistics" in r.stdout
    assert (
        "(by error: bearing 200)" in r.stdout
        and "why (samples per issue): glitch on c 200" in r.stdout
    )
    text = html_path.read_text()
    assert "200 excluded from the statistics (by error: bearing 200); why (samples per " in text
    row = re.search(r"<tr><td class=\"num\">([0-9.]+)</td><td class=\"num\">([0-9.]+)</td>"
                    r"<td>glitch</td><td>c</td><td class=\"num\">200</td>", text)  # fmt: skip
    assert row and (float(row.group(1)), float(row.group(2))) == (round(t0, 2), round(t1, 2))
