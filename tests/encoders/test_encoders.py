"""Xu et al. 2023: formulas, the twin's headline figures, data checks, self-errors, correction."""

from __future__ import annotations

import dataclasses
import itertools
import tomllib

import numpy as np
import pytest

import antenna_metrology as am
from antenna_metrology.config import example_text, parse_config
from antenna_metrology.encoders import (
    EncoderSet,
    MechanismTwin,
    analyze_log,
    analyze_stream,
    chunk_columns,
    compare_runs,
    fit_correction,
    fit_correction_arrays,
    simulate_log,
    unwrap_counts,
)
from antenna_metrology.encoders.mechanism import (
    bearing_deviation_angle_deg,
    center_distance_mm,
    dynamic_delay_error_deg,
    eccentricity_error_exact_deg,
    eccentricity_error_small_deg,
    jmin_from_y2_mm,
    minimum_backlash_mm,
)
from antenna_metrology.encoders.selferrors import (
    compensate_delay,
    estimate_delay,
    fit_eccentricity,
)
from antenna_metrology.errors import InputError


@pytest.fixture(scope="module")
def enc():
    return EncoderSet.from_config(
        parse_config(tomllib.loads(example_text("seed-elevation-lab"))).encoders
    )


# ---------------------------------------------------------------- formulas


def test_table1_bearing_deviation_angles():
    # Xu et al. Table 1: y1 = 0, 0.5, 1.0, 1.5 mm -> 0, 0.19, 0.38, 0.57 deg (b = 150 mm)
    np.testing.assert_allclose(
        bearing_deviation_angle_deg([0, 0.5, 1.0, 1.5]), [0, 0.19, 0.38, 0.57], atol=0.005
    )


def test_gear_table_and_minimum_backlash():
    a = center_distance_mm(1.0, 198, 38)
    assert a == 118.0  # Sec. 3.4
    assert minimum_backlash_mm(a, 1.0) == pytest.approx(0.1, abs=0.001)  # Eq. 6: J_min ~ 0.1
    # Table 3: y2 = 0.5, 1.0, 1.5 mm -> J_min 0.42, 0.84, 1.26 mm (Eq. 7, d = 198 mm)
    np.testing.assert_allclose(
        jmin_from_y2_mm([0.5, 1.0, 1.5], a, 198.0), [0.42, 0.84, 1.26], atol=0.005
    )


def test_section_2_2_figures_from_the_formulas():
    # Eq. 4: 0.6 ms at 1 deg/s is 0.6e-3 deg = 2.16 arcsec (the paper prints 2.06")
    assert dynamic_delay_error_deg(0.6e-3, 1.0) * 3600 == pytest.approx(2.16, abs=1e-9)
    # Eq. 3: 10 um on a 71.5 mm radius is 28.8 arcsec at most (the paper prints 0.5")
    peak = eccentricity_error_small_deg(90.0, 0.010, 71.5) * 3600
    assert peak == pytest.approx(28.85, abs=0.01)


def test_exact_and_small_eccentricity_agree_to_second_order():
    b = np.linspace(0, 360, 721)
    exact = eccentricity_error_exact_deg(b, 0.01, 71.5)
    small = eccentricity_error_small_deg(b, 0.01, 71.5)
    # difference ~ (e/R)^2 / 2 rad = 0.0056 arcsec here
    assert np.abs(exact - small).max() * 3600 < 0.01


# ---------------------------------------------------------------- the twin


def _cycle(enc, **kw):
    cols, truth = simulate_log(enc, MechanismTwin(**kw))
    return analyze_log(cols, enc), truth


# CALIBRATION PINS, not validation. The twin's law parameters (MechanismTwin's
# amp_* / p_* / q_* fields) were fitted, by six fixed-point rounds of simulate ->
# analyse, so that this chain returns the seed's reported figures (Xu et al.
# Sec. 4.1-4.3: backlash 0.21 / 0.40 deg single drive, 0.06 / 0.13 dual; bearing
# 0.03 / 0.063 deg, 0.15 / 0.257 at y1 = 1.5 mm; backlash mean x 1.9 from
# J_min 0.1 to 1.26 mm; -71.4 % with two motors). That they come back says the
# chain (counts, unwrap, referencing, segmentation, statistics) is unchanged,
# nothing about the physics. Pinned at rel 1 % to what the twin produces today
# (seed 0), so a change of the chain or of the twin fails here.
# Re-derived in issue 10: the errors are referenced to the mean of the first 1 s
# of rest (101 samples) instead of one noisy sample, the segments end where the
# rest begins and D's 0.6 ms delay is compensated. The cycle means moved by
# -0.00046 ... +0.00055 deg (0.6-0.7 count of D: the old single-sample
# reference's noise), towards the twin's noise-free truth over the same samples
# (0.210460, 0.059522, 0.030591, 0.030591, 0.150704 deg; now within 4e-5 deg,
# before within 6e-4); bearing y1 = 0 now reads 0.03055 (+1.8 % on the old pin,
# the law was fitted through the old reference), the maxima moved by < 0.8 %.
CALIBRATION_PINS = [
    # (twin parameters, error, cycle mean deg, cycle max deg): produced today
    ({}, "backlash", 0.21042314, 0.39960959),  # seed: 0.21 / 0.40 (single motor)
    ({"drive": "dual"}, "backlash", 0.05953524, 0.12941238),  # seed: 0.06 / 0.13
    ({}, "bearing", 0.03054919, 0.06299083),  # seed: 0.03 / 0.063 (y1 = 0)
    ({"drive": "dual"}, "bearing", 0.03060249, 0.06308569),  # seed: 0.03 / 0.063
    ({"y1_mm": 1.5}, "bearing", 0.15066188, 0.25709693),  # seed: 0.15 / 0.257
]


@pytest.mark.parametrize("kw, err, mean, mx", CALIBRATION_PINS)
def test_calibration_pin_seed_lab_headline_figures(enc, kw, err, mean, mx):
    st = _cycle(enc, **kw)[0].statistics()[err].cycle
    assert st.mean_deg == pytest.approx(mean, rel=0.01)
    assert st.max_deg == pytest.approx(mx, rel=0.01)


def test_calibration_pin_backlash_mean_grows_1_9_times(enc):
    # calibration pin (see CALIBRATION_PINS): Sec. 4.3, J_min 0.1 -> 1.26 mm
    # (y2 = 0 -> 1.5 mm) makes the mean x 1.9; the twin gives 1.8990 today (1.9000
    # with the single-sample reference before issue 10)
    a0 = _cycle(enc)[0].statistics()["backlash"].cycle.mean_deg
    a1 = _cycle(enc, y2_mm=1.5)[0].statistics()["backlash"].cycle.mean_deg
    assert a1 / a0 == pytest.approx(1.8990, rel=0.01)


def test_separated_errors_match_the_twins_truth(enc):
    an, truth = _cycle(enc)
    ok = an.valid
    # D - A is the backlash law plus D's own eccentricity (referenced to the start)
    expect = truth.backlash_deg + truth.eccentricity_deg - truth.eccentricity_deg[0]
    np.testing.assert_allclose(truth.error_deg("backlash"), expect, atol=1e-15)
    # tolerance: 3 counts of D and 3 of A (0.5 count noise, 5 sigma, plus rounding)
    # and D's 0.6 ms delay at 1 deg/s (6e-4 deg), which D - A also carries
    d_count = 360 / enc.d.counts_per_rev
    a_count = 360 / enc.a.counts_per_rev / enc.gears.ratio
    assert (d_count, a_count) == (enc.d.count_deg, enc.a.count_deg)
    tol = 3 * d_count + 3 * a_count + enc.d.delay_s * 1.0
    np.testing.assert_allclose(an.errors_deg["backlash"][ok], expect[ok], atol=tol)
    kinds = [s.kind for s in an.segments]
    assert kinds == ["pause", "up", "pause", "down", "pause"]
    assert len(an.cycles) == 1


def test_dual_drive_reduction_and_comparison_table(enc):
    single, dual_an = _cycle(enc)[0], _cycle(enc, drive="dual")[0]
    table = compare_runs({"single": single, "dual": dual_an.statistics()}, "single")
    dual = table.row("dual")
    # the change is its formula on the two runs' statistics
    s_mean = single.statistics()["backlash"].cycle.mean_deg
    d_mean = dual_an.statistics()["backlash"].cycle.mean_deg
    assert dual["backlash_mean_change_pct"] == pytest.approx(100 * (d_mean / s_mean - 1), rel=1e-12)
    # calibration pin (see CALIBRATION_PINS): the seed's "decreasing by 71.4%";
    # -71.707 % today (-71.428 % with the single-sample reference before issue 10)
    assert dual["backlash_mean_change_pct"] == pytest.approx(-71.707, rel=0.01)
    assert abs(dual["bearing_mean_change_pct"]) < 10  # the drive hardly affects the bearing error
    assert table.row("single")["backlash_mean_change_pct"] == 0.0  # the baseline itself
    assert table.as_dict()["rows"][1] == dual
    with pytest.raises(InputError, match="baseline 'triple'"):
        compare_runs({"single": single}, "triple")
    with pytest.raises(InputError, match="no run 'x'"):
        table.row("x")


# ---------------------------------------------------------------- bad data


def test_counter_wrap_is_unwrapped(enc):
    e2 = dataclasses.replace(
        enc, d=dataclasses.replace(enc.d, zero_offset_counts=(1 << 32) - 50_000)
    )
    cols, _ = simulate_log(e2, MechanismTwin())
    assert cols["d_counts"].min() < 1000 and cols["d_counts"].max() > (1 << 32) - 60_000
    an = analyze_log(cols, e2)
    ref = analyze_log(simulate_log(enc, MechanismTwin())[0], enc)
    np.testing.assert_allclose(an.elevation_deg, ref.elevation_deg, atol=1e-9)
    # an 8-bit counter: 250 -> 5 is +11 counts; the first sample sits within half a
    # range of the zero offset (250 is -6 from 0, or +50 from 200)
    assert unwrap_counts(np.array([250, 5, 10]), 8).tolist() == [-6, 5, 10]
    assert unwrap_counts(np.array([250, 5, 10]), 8, 200).tolist() == [250, 261, 266]


def test_bad_data_detected_reported_and_excluded(enc):
    cols, _ = simulate_log(enc, MechanismTwin())
    n = cols["t_s"].size
    cols = {k: v.copy() for k, v in cols.items()}
    cols["a_counts"][3000] += 5_000_000  # a counter glitch
    cols["c_counts"][6000:6200] = cols["c_counts"][6000]  # C stuck for 2 s while moving
    cols["t_s"][9000] = cols["t_s"][8999]  # repeated time stamp
    keep = np.ones(n, dtype=bool)
    keep[12000:12050] = False  # 50 missing samples
    cols = {k: v[keep] for k, v in cols.items()}
    cols["b_counts"] = np.zeros(keep.sum(), dtype=np.int64)  # present but unconfigured?
    e2 = dataclasses.replace(enc, b=None)
    an = analyze_log(cols, e2)
    kinds = {(i.kind, i.channel) for i in an.issues}
    assert {
        ("glitch", "a"),
        ("stuck", "c"),
        ("non-monotonic-time", "t_s"),
        ("gap", "t_s"),
        ("unconfigured", "b"),
    } <= kinds
    gap = next(i for i in an.issues if i.kind == "gap" and i.first_sample > 10000)
    assert gap.samples == 50
    glitch = next(i for i in an.issues if i.kind == "glitch")
    assert glitch.first_sample == 3000
    assert not np.isfinite(an.errors_deg["backlash"][3000])  # excluded, not averaged in
    assert np.isnan(an.errors_deg["bearing"][6050])
    st = an.statistics()["backlash"].cycle
    # the glitch's 5e6 counts (5e6 * a count = 2.6 deg) never reach the statistics:
    # the maximum stays the clean run's (calibration pin above) within a count
    assert 5e6 * enc.a.count_deg > 1.0
    assert st.max_deg == pytest.approx(CALIBRATION_PINS[0][3], abs=3 * enc.d.count_deg)
    assert "not configured" in " ".join(an.notes)


def test_log_without_reference_channel(enc):
    with pytest.raises(InputError, match="channel D"):
        analyze_log({"t_s": np.arange(10.0), "a_counts": np.zeros(10, np.int64)}, enc)


# ---------------------------------------------------------------- self-errors


def test_eccentricity_fit_full_turn_and_partial_arc(rng):
    b = np.linspace(0, 360, 3601)
    err = eccentricity_error_exact_deg(b, 0.010, 71.5, 30.0)
    noisy = err + rng.normal(scale=1e-5, size=b.size)
    f = fit_eccentricity(b, noisy, 71.5)
    assert f.e_um == pytest.approx(10.0, abs=5 * f.sigma_e_um + 1e-3)
    assert f.phase_deg == pytest.approx(30.0, abs=5 * f.sigma_phase_deg + 1e-3)
    # over the 5-90 deg arc with a smooth mechanism error absorbed by a
    # polynomial, the harmonic is poorly separated: the fit says so
    arc = (b >= 5) & (b <= 90)
    f2 = fit_eccentricity(b[arc], noisy[arc] + 0.001 * (b[arc] / 90) ** 2, 71.5, poly_degree=2)
    assert f2.sigma_e_um > 10 * f.sigma_e_um


def test_delay_estimated_from_three_speeds_and_compensated(enc):
    runs, runs_comp = [], []
    for sp in (0.5, 1.0, 2.0):
        cols, _ = simulate_log(enc, MechanismTwin(speed_deg_s=sp), seed=int(sp * 10))
        for comp, out in ((False, runs), (True, runs_comp)):
            an = analyze_log(cols, enc, compensate_delays=comp)
            v = np.gradient(an.elevation_deg, an.t_s)
            out.append((an.elevation_deg, v, an.error("bearing")))
    fit = estimate_delay(runs)
    # as logged: D lags 0.6 ms (config delay_s), C none: relative delay of C vs D = -0.6 ms
    assert fit.delay_s == pytest.approx(-enc.d.delay_s, abs=5 * fit.sigma_s + 2e-5)
    # analyze_log compensates the configured delay: none is left (5 sigma + 2e-5 s)
    fit_c = estimate_delay(runs_comp)
    assert fit_c.delay_s == pytest.approx(0.0, abs=5 * fit_c.sigma_s + 2e-5)
    assert abs(fit_c.delay_s) < 0.1 * enc.d.delay_s
    t = np.arange(0, 10, 0.01)
    late = np.interp(t - 0.05, t, np.sin(t))
    np.testing.assert_allclose(
        compensate_delay(t, late, 0.05)[10:-10], np.sin(t[10:-10]), atol=1e-4
    )
    with pytest.raises(InputError, match="two or more speeds"):
        estimate_delay(runs[:1])


# ---------------------------------------------------------------- correction


def test_correction_model_residuals_and_tpoint_terms(enc):
    an, _ = _cycle(enc, y1_mm=1.0)
    cm = fit_correction(an, "bearing")
    r = cm.residual_rms_deg
    assert r["uncorrected_up"] > 0.05
    assert r["harmonic_up"] < 0.05 * r["uncorrected_up"]
    assert r["table_down"] < 0.05 * r["uncorrected_down"]
    # TPOINT form reproduces the direction-averaged curve: the file's formula
    # el_encoder = el - IE - ECEC cos(el) - ECES sin(el) with C = D - e gives
    # e = IE + ECEC cos + ECES sin (the sign was flipped before issue 10)
    tp = cm.tpoint_arcsec
    el = np.array([10.0, 50.0, 85.0])
    # IE includes the reference offset (review 3: the terms apply to the raw readings)
    ref = an.reference_deg["bearing"]
    assert cm.reference_deg == ref
    model = (
        tp["IE"] + tp["ECEC"] * np.cos(np.deg2rad(el)) + tp["ECES"] * np.sin(np.deg2rad(el))
    ) / 3600 - ref
    both = 0.5 * (cm.predict_deg(el, np.ones(3, bool)) + cm.predict_deg(el, np.zeros(3, bool)))
    assert np.abs(model - both).max() < 3 * r["tpoint_terms_both"]
    # the round trip on the log: the formula applied to D predicts C; the residual
    # drops from 426" to 12" (with the old signs it doubled, to 851")
    ok = np.isfinite(an.error("bearing")) & (an.segment != 0)
    d = an.elevation_deg[ok]
    c = d - an.error("bearing")[ok] - ref  # the raw reading of C
    rad = np.deg2rad(d)

    def applied(sign):
        pred = d - sign * (tp["IE"] + tp["ECEC"] * np.cos(rad) + tp["ECES"] * np.sin(rad)) / 3600
        return np.sqrt(np.mean((c - pred) ** 2)) * 3600

    before = np.sqrt(np.mean((c - d) ** 2)) * 3600
    assert cm.round_trip_rms_arcsec["uncorrected"] == pytest.approx(before, rel=1e-12)
    assert cm.round_trip_rms_arcsec["tpoint_applied"] == pytest.approx(applied(1), rel=1e-12)
    assert applied(1) < 0.05 * before
    assert applied(-1) == pytest.approx(2 * before, rel=0.05)  # the old sign doubles it


def test_tpoint_terms_standard_errors_and_correlation(enc):
    an, _ = _cycle(enc, y1_mm=1.0)
    cm = fit_correction(an, "bearing")
    ok = np.isfinite(an.error("bearing")) & (an.segment != 0)
    el = np.deg2rad(an.elevation_deg[ok])
    a = np.column_stack([np.ones(el.size), np.cos(el), np.sin(el)])
    coef, *_ = np.linalg.lstsq(a, an.error("bearing")[ok], rcond=None)
    r = an.error("bearing")[ok] - a @ coef
    cov_white = (r @ r) / (el.size - 3) * np.linalg.inv(a.T @ a) * 3600**2
    got = [cm.tpoint_sigma_white_arcsec[k] for k in ("IE", "ECEC", "ECES")]
    np.testing.assert_allclose(got, np.sqrt(np.diag(cov_white)), rtol=1e-9)
    # the reported ones are block-robust (review 3): 4 contiguous blocks per motion
    # segment, the sandwich (A^T A)^-1 sum g g^T (A^T A)^-1 G / (G - 3)
    seg = an.segment[ok]
    g = []
    for part in np.split(np.arange(el.size), np.flatnonzero(np.diff(seg) != 0) + 1):
        for blk in np.array_split(part, 4):
            g.append(a[blk].T @ r[blk])
    g = np.array(g)
    bread = np.linalg.inv(a.T @ a)
    cov = bread @ (g.T @ g) @ bread * len(g) / (len(g) - 3) * 3600**2
    sig = np.sqrt(np.diag(cov))
    got = [cm.tpoint_sigma_arcsec[k] for k in ("IE", "ECEC", "ECES")]
    np.testing.assert_allclose(got, sig, rtol=1e-9)
    assert min(np.array(got) / np.sqrt(np.diag(cov_white))) > 10  # white: far too small
    corr = np.array(cm.tpoint_correlation)
    # the design's correlation: what the arc separates
    sig_w = np.sqrt(np.diag(cov_white))
    np.testing.assert_allclose(corr, cov_white / np.outer(sig_w, sig_w), atol=1e-9)
    np.testing.assert_allclose(np.diag(corr), 1.0, atol=1e-12)
    # over 5-90 deg, 1 and cos E are nearly collinear: the model says so
    assert corr[0, 1] < -0.95
    assert any("does not separate IE and ECEC" in w for w in cm.warnings)
    # over a full turn the three are uncorrelated and there is no warning
    e_full = np.linspace(0.0, 360.0, 3601)
    full = fit_correction_arrays(
        np.concatenate([e_full, e_full]),
        np.concatenate([0.01 + 0.002 * np.cos(np.deg2rad(e_full))] * 2),
        np.repeat([1, -1], e_full.size),
    )
    assert np.abs(np.array(full.tpoint_correlation) - np.eye(3)).max() < 0.01
    assert full.warnings == []
    assert full.tpoint_arcsec["IE"] == pytest.approx(36.0, abs=1e-6)
    assert full.tpoint_arcsec["ECEC"] == pytest.approx(7.2, abs=1e-6)


def test_twin_is_reproducible(enc):
    a = simulate_log(enc, MechanismTwin(), seed=3)[0]
    b = simulate_log(enc, dataclasses.replace(MechanismTwin()), seed=3)[0]
    assert all(np.array_equal(a[k], b[k]) for k in a)


def test_streaming_matches_whole_log(enc):
    cols, _ = simulate_log(enc, MechanismTwin(), cycles=3)
    whole = analyze_log(cols, enc).statistics()
    n = cols["t_s"].size
    cuts = [0, n // 3, 2 * n // 3 + 17, n]
    chunks = ({k: v[a:b] for k, v in cols.items()} for a, b in itertools.pairwise(cuts))
    st = analyze_stream(chunks, enc)
    assert st.samples == n
    for err in ("backlash", "bearing"):
        for kind in ("up", "down"):
            # chunk edges move a segment boundary by at most the 0.1 s velocity
            # window: a few samples of 17000 at the segments' ends
            got, want = st.errors[err][kind], getattr(whole[err], kind)
            assert got.mean_deg == pytest.approx(want.mean_deg, rel=0.01)
            assert got.max_deg == pytest.approx(want.max_deg, rel=0.01)
    doc = st.as_dict()
    assert doc["samples"] == n and doc["excluded_samples"] == st.excluded_samples
    assert doc["bearing"]["down"] == st.errors["bearing"]["down"].as_dict()
    # chunk_columns cuts consecutive pieces that cover every sample once
    pieces = list(chunk_columns(cols, n // 2 + 1))
    assert [p["t_s"].size for p in pieces] == [n // 2 + 1, n - (n // 2 + 1)]
    np.testing.assert_array_equal(np.concatenate([p["t_s"] for p in pieces]), cols["t_s"])
    st2 = analyze_stream(pieces, enc)
    assert st2.samples == n
    assert st2.errors["backlash"]["up"].mean_deg == pytest.approx(
        whole["backlash"].up.mean_deg, rel=0.01
    )


def test_twin_laws_come_from_the_configuration_at_telescope_scale():
    # issue 15: the telescope example's twin used the lab's laws (0.70 deg mean backlash on a
    # 7.5 m bull gear); [encoders.twin] now sets them, an explicit argument still wins
    from antenna_metrology.encoders.twin import LAB_LAWS

    tel = EncoderSet.from_config(am.load_example("telescope-110m").encoders)
    lab = EncoderSet.from_config(am.load_example("seed-elevation-lab").encoders)
    cfg = dict(tel.twin_laws)
    assert MechanismTwin().laws(lab) == LAB_LAWS  # no [encoders.twin]: the lab's calibration
    laws = MechanismTwin().laws(tel)
    assert (
        laws["amp_single_deg"] == cfg["amp_single_deg"] and laws["p_single"] == LAB_LAWS["p_single"]
    )
    assert MechanismTwin(amp_single_deg=0.5).laws(tel)["amp_single_deg"] == 0.5
    cols, _ = simulate_log(tel, MechanismTwin(), seed=4)
    st = analyze_log(cols, tel).statistics()
    # the law's top value amp * 1^p at 90 deg, to D's eccentricity (10 um on the 7 m ring:
    # 0.29 arcsec) and the count noise: 0.5 arcsec (observed 60.45 against 60.00)
    assert st["backlash"].cycle.max_deg * 3600 == pytest.approx(
        cfg["amp_single_deg"] * 3600, abs=0.5
    )
    assert st["bearing"].cycle.max_deg * 3600 == pytest.approx(
        cfg["amp_bearing_deg"] * 3600, abs=0.5
    )
    # tens of arcsec, not the lab law's 0.7 deg mean: the mean of amp s^p over the arc is
    # amp / (1 + p) (30.66 arcsec), plus the way-down hysteresis (observed 31.86)
    mean = st["backlash"].cycle.mean_deg * 3600
    assert cfg["amp_single_deg"] * 3600 / (1 + LAB_LAWS["p_single"]) < mean < 33.0
