"""Xu et al. 2023: formulas, the twin's headline figures, data checks, self-errors, correction."""

from __future__ import annotations

import dataclasses
import itertools
import tomllib

import numpy as np
import pytest

from antenna_metrology.config import example_text, parse_config
from antenna_metrology.encoders import (
    MechanismTwin,
    analyze_log,
    compare_runs,
    fit_correction,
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
    return parse_config(tomllib.loads(example_text("seed-elevation-lab"))).encoders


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


@pytest.mark.parametrize(
    "kw, err, mean, mx",
    [
        ({}, "backlash", 0.21, 0.40),  # single motor (Sec. 4.1, Fig. 15)
        ({"drive": "dual"}, "backlash", 0.06, 0.13),  # dual motor
        ({}, "bearing", 0.03, 0.063),  # y1 = 0 (Sec. 3.1, 4.2)
        ({"y1_mm": 1.5}, "bearing", 0.15, 0.257),  # y1 = 1.5 mm (Sec. 3.3, 4.2)
    ],
)
def test_seed_lab_headline_figures(enc, kw, err, mean, mx):
    an, _ = _cycle(enc, **kw)
    st = an.statistics()[err]["cycle"]
    assert st["mean_deg"] == pytest.approx(mean, rel=0.10)
    assert st["max_deg"] == pytest.approx(mx, rel=0.10)


def test_backlash_mean_grows_1_9_times(enc):
    # Sec. 4.3: J_min 0.1 -> 1.26 mm (y2 = 0 -> 1.5 mm): mean x 1.9
    a0 = _cycle(enc)[0].statistics()["backlash"]["cycle"]["mean_deg"]
    a1 = _cycle(enc, y2_mm=1.5)[0].statistics()["backlash"]["cycle"]["mean_deg"]
    assert a1 / a0 == pytest.approx(1.9, rel=0.10)


def test_separated_errors_match_the_twins_truth(enc):
    an, truth = _cycle(enc)
    ok = an.valid
    # D - A is the backlash law plus D's own eccentricity (referenced to the start)
    expect = truth["backlash_deg"] + truth["eccentricity_deg"] - truth["eccentricity_deg"][0]
    # tolerance: 3 counts of D and 3 of A (0.5 count noise, 5 sigma, plus rounding)
    # and D's 0.6 ms delay at 1 deg/s (6e-4 deg), which D - A also carries
    d_count = 360 / enc.d.counts_per_revolution()
    a_count = 360 / enc.a.counts_per_revolution() / enc.gears.ratio
    tol = 3 * d_count + 3 * a_count + enc.d.delay_s * 1.0
    np.testing.assert_allclose(an.errors_deg["backlash"][ok], expect[ok], atol=tol)
    kinds = [s["kind"] for s in an.segments]
    assert kinds == ["pause", "up", "pause", "down", "pause"]
    assert len(an.cycles) == 1


def test_dual_drive_reduction_and_comparison_table(enc):
    runs = {
        "single": _cycle(enc)[0].statistics(),
        "dual": _cycle(enc, drive="dual")[0].statistics(),
    }
    rows = compare_runs(runs, "single")
    dual = rows[1]
    assert dual["backlash_mean_change_pct"] == pytest.approx(-71.4, abs=5)  # "decreasing by 71.4%"
    assert abs(dual["bearing_mean_change_pct"]) < 10  # the drive hardly affects the bearing error


# ---------------------------------------------------------------- bad data


def test_counter_wrap_is_unwrapped(enc):
    d_cfg = enc.d.model_copy(update={"zero_offset_counts": (1 << 32) - 50_000})
    e2 = enc.model_copy(update={"d": d_cfg})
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
    e2 = enc.model_copy(update={"b": None})
    an = analyze_log(cols, e2)
    kinds = {(i["kind"], i["channel"]) for i in an.issues}
    assert {
        ("glitch", "a"),
        ("stuck", "c"),
        ("non-monotonic-time", "t_s"),
        ("gap", "t_s"),
        ("unconfigured", "b"),
    } <= kinds
    gap = next(i for i in an.issues if i["kind"] == "gap" and i["first_sample"] > 10000)
    assert gap["samples"] == 50
    glitch = next(i for i in an.issues if i["kind"] == "glitch")
    assert glitch["first_sample"] == 3000
    assert not np.isfinite(an.errors_deg["backlash"][3000])  # excluded, not averaged in
    assert np.isnan(an.errors_deg["bearing"][6050])
    st = an.statistics()["backlash"]["cycle"]
    assert st["max_deg"] < 0.45  # the glitch's 5e6 counts never reach the statistics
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
    runs = []
    for sp in (0.5, 1.0, 2.0):
        cols, _ = simulate_log(enc, MechanismTwin(speed_deg_s=sp), seed=int(sp * 10))
        an = analyze_log(cols, enc)
        v = np.gradient(an.elevation_deg, an.t_s)
        runs.append((an.elevation_deg, v, an.errors_deg["bearing"]))
    fit = estimate_delay(runs)
    # D lags 0.6 ms (config delay_s), C none: relative delay of C vs D = -0.6 ms
    assert fit.delay_s == pytest.approx(-enc.d.delay_s, abs=5 * fit.sigma_s + 2e-5)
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
    cm = fit_correction("bearing", an.elevation_deg, an.errors_deg["bearing"], an.segment)
    r = cm.residual_rms_deg
    assert r["uncorrected_up"] > 0.05
    assert r["harmonic_up"] < 0.05 * r["uncorrected_up"]
    assert r["table_down"] < 0.05 * r["uncorrected_down"]
    # TPOINT form reproduces the direction-averaged curve: e = -IE - ECEC cos - ECES sin
    tp = cm.tpoint_arcsec
    el = np.array([10.0, 50.0, 85.0])
    model = (
        -(tp["IE"] + tp["ECEC"] * np.cos(np.deg2rad(el)) + tp["ECES"] * np.sin(np.deg2rad(el)))
        / 3600
    )
    both = 0.5 * (cm.predict_deg(el, np.ones(3, bool)) + cm.predict_deg(el, np.zeros(3, bool)))
    assert np.abs(model - both).max() < 3 * r["tpoint_terms_both"]


def test_twin_is_reproducible(enc):
    a = simulate_log(enc, MechanismTwin(), seed=3)[0]
    b = simulate_log(enc, dataclasses.replace(MechanismTwin()), seed=3)[0]
    assert all(np.array_equal(a[k], b[k]) for k in a)


def test_streaming_matches_whole_log(enc):
    from antenna_metrology.encoders.analysis import analyze_stream

    cols, _ = simulate_log(enc, MechanismTwin(), cycles=3)
    whole = analyze_log(cols, enc).statistics()
    n = cols["t_s"].size
    cuts = [0, n // 3, 2 * n // 3 + 17, n]
    chunks = ({k: v[a:b] for k, v in cols.items()} for a, b in itertools.pairwise(cuts))
    st = analyze_stream(chunks, enc)
    assert st["samples"] == n
    for err in ("backlash", "bearing"):
        for kind in ("up", "down"):
            # chunk edges move a segment boundary by at most the 0.1 s velocity
            # window: a few samples of 17000 at the segments' ends
            assert st[err][kind]["mean_deg"] == pytest.approx(
                whole[err][kind]["mean_deg"], rel=0.01
            )
            assert st[err][kind]["max_deg"] == pytest.approx(whole[err][kind]["max_deg"], rel=0.01)
