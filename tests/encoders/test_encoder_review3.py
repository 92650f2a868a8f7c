"""Faulty-data review 3 (encoders): slips at the motion edges, configuration slips,
the exported TPOINT terms, their standard errors, bookkeeping of the issues."""

from __future__ import annotations

import numpy as np
import pytest

import antenna_metrology as am
from antenna_metrology.encoders import EncoderSet, analyze_log, simulate_log
from antenna_metrology.errors import InputError

# one count of each channel of the pair in quadrature (docs/encoders.md, fault matrix)
SIGMA_BACKLASH_DEG = 9.6e-4
SIGMA_BEARING_DEG = 8.0e-4


@pytest.fixture(scope="module")
def enc():
    return EncoderSet.from_config(am.load_example("seed-elevation-lab").encoders)


@pytest.fixture(scope="module")
def log(enc):
    return simulate_log(enc)[0]


@pytest.fixture(scope="module")
def clean(enc, log):
    return analyze_log(log, enc)


def _copy(cols):
    return {k: np.array(v, copy=True) for k, v in cols.items()}


def _cycle(an, name):
    return an.statistics()[name].cycle


@pytest.mark.parametrize(
    ("col", "first", "size", "name", "sigma"),
    [
        # finding 1: at the 90 deg turnaround (the up segment ends at 8600), under
        # A's rate limit: was taken for a 13.7 ms delay, backlash mean -12.6 %
        ("a_counts", 8600, 100, "backlash", SIGMA_BACKLASH_DEG),
        # at the start of the way down (8701) and a few samples into the motion
        ("a_counts", 8701, -80, "backlash", SIGMA_BACKLASH_DEG),
        ("a_counts", 8606, 60, "backlash", SIGMA_BACKLASH_DEG),
        # finding 2: at motion start (sample 100 is the last of the first rest),
        # beyond C's rate limit: was a "glitch 87-99" and the bearing mean -0.139 deg
        ("c_counts", 100, 4000, "bearing", SIGMA_BEARING_DEG),
        ("c_counts", 101, -4000, "bearing", SIGMA_BEARING_DEG),
        # 16 samples into the motion, under D's rate limit (25 sigma left undetected
        # before: the edge's separate slopes absorbed it, the step detectors skip edges)
        ("d_counts", 117, -25, "backlash", SIGMA_BACKLASH_DEG),
        ("d_counts", 117, -25, "bearing", SIGMA_BEARING_DEG),
    ],
)
def test_slip_at_a_motion_edge_is_a_slip_re_referenced(
    enc, log, clean, col, first, size, name, sigma
):
    bad = _copy(log)
    bad[col][first:] += size
    an = analyze_log(bad, enc)
    ch = col[0]
    slips = [i for i in an.issues if i.kind == "slip"]
    assert [i.channel for i in slips] == [ch]
    # where it is: within the 2 samples the step fit resolves at one count of noise
    assert abs(slips[0].first_sample - first) <= 2
    # its size within a count of the pair (the statistics' resolution)
    count_deg = enc.channel(ch).count_deg
    assert slips[0].size_counts * count_deg == pytest.approx(size * count_deg, abs=sigma)
    assert not [i for i in an.issues if i.kind in ("delay", "glitch")]
    # the statistics are the clean run's within a count of the pair (the step's fit
    # leaves a fraction of a count; observed <= 0.4 sigma)
    for key in ("up", "down", "cycle"):
        got, ref = an.statistics()[name], clean.statistics()[name]
        for part in ("mean_deg", "max_deg"):
            assert getattr(getattr(got, key), part) == pytest.approx(
                getattr(getattr(ref, key), part), abs=sigma
            )


def test_a_real_delay_is_still_found_with_its_value(enc, log):
    # finding 11: the delay issue carries the delay (s), not a meaningless count size
    bad = _copy(log)
    bad["a_counts"] = np.concatenate([bad["a_counts"][:2], bad["a_counts"][:-2]])
    an = analyze_log(bad, enc)
    (dly,) = [i for i in an.issues if i.kind == "delay"]
    # two samples at 100 Hz: 20 ms; sigma about 0.1 ms, the 0.5 count noise and the
    # mechanism near the edges leave ~1 ms of bias (observed 19.6 ms)
    assert dly.delay_s == pytest.approx(0.020, abs=0.002)
    assert dly.size_counts is None and dly.action == "compensated"
    assert an.as_dict()["issues"][0]["delay_s"] == dly.delay_s
    assert not [i for i in an.issues if i.kind == "slip"]


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (lambda x: -x, "channel A moves against D.*sign in \\[encoders.a\\]"),
        (lambda x: 2 * x, "channel A moves 1.99\\d* x D's range.*counts_per_rev or ratio"),
        (lambda x: x // 2, "channel A moves 0.49\\d* x D's range.*counts_per_rev or ratio"),
    ],
)
def test_configuration_slip_on_a_channel_is_refused(enc, log, change, match):
    # finding 3: a negated A gave a backlash mean of 85.3 deg with a "delay" only
    bad = _copy(log)
    bad["a_counts"] = change(bad["a_counts"])
    with pytest.raises(InputError, match=match):
        analyze_log(bad, enc)


def test_clean_log_is_plausible_and_unchanged(clean):
    assert clean.issues == []
    # the calibration pins (tests/encoders/test_encoders.py), here at the count
    assert _cycle(clean, "backlash").mean_deg == pytest.approx(0.2104, abs=1e-4)
    assert _cycle(clean, "bearing").mean_deg == pytest.approx(0.0305, abs=1e-4)


@pytest.mark.parametrize(
    ("col", "rows", "name"),
    [
        ("c_counts", slice(4000, 4200), "bearing"),  # C stuck 2 s while moving
        ("a_counts", slice(4001, None), "backlash"),  # A stuck to the end
    ],
)
def test_excluded_samples_count_what_was_excluded(enc, log, col, rows, name):
    # finding 10: a stuck C or A listed as "excluded" gave excluded_samples = 0
    bad = _copy(log)
    bad[col][rows] = bad[col][rows.start]
    an = analyze_log(bad, enc)
    doc = an.as_dict()
    nan = int((~np.isfinite(an.errors_deg[name])).sum())
    assert nan > 0 and any(i.action == "excluded" for i in an.issues)
    assert doc["excluded_samples_by_error"][name] == nan
    assert doc["excluded_samples"] == nan
    # what the statistics were computed on: every sample less the excluded ones
    st = an.statistics()[name]
    assert st.up.samples + st.down.samples <= an.t_s.size - nan


def test_clean_log_excludes_nothing(clean):
    doc = clean.as_dict()
    assert doc["excluded_samples"] == 0
    assert set(doc["excluded_samples_by_error"].values()) == {0}


@pytest.mark.parametrize(("factor", "unit"), [(1e3, "milliseconds"), (1e6, "microseconds")])
def test_time_in_milliseconds_is_named(enc, log, factor, unit):
    # finding 13: t_s in ms should give one hint, not thousands of gaps
    bad = _copy(log)
    bad["t_s"] = bad["t_s"] * factor
    with pytest.raises(InputError, match=f"t_s looks like {unit}"):
        analyze_log(bad, enc)


def test_exported_tpoint_terms_apply_to_the_raw_readings(enc, log, clean):
    # finding 4: the exported IE was relative to the reference window (12" off on
    # the raw readings): apply the file's own formula to the log's raw counts
    from antenna_metrology.encoders import channel_degrees, fit_correction

    cm = fit_correction(clean)
    doc = cm.as_dict()
    tp = doc["tpoint_arcsec"]
    c_deg = channel_degrees(log["c_counts"], enc.c)
    d_deg = channel_degrees(log["d_counts"], enc.d)
    t = np.asarray(log["t_s"])
    el = np.interp(t + enc.d.delay_s, t, d_deg)  # the true elevation: D read at t + delay_s
    rad = np.deg2rad(el)
    pred = el - (tp["IE"] + tp["ECEC"] * np.cos(rad) + tp["ECES"] * np.sin(rad)) / 3600.0
    moving = clean.segment != 0
    resid_arcsec = (c_deg - pred)[moving] * 3600.0
    # a least-squares fit leaves a zero mean residual: observed 1e-13" (12.0" before)
    assert abs(resid_arcsec.mean()) < 0.01
    rms = float(np.sqrt(np.mean(resid_arcsec**2)))
    raw_rms = float(np.sqrt(np.mean(((c_deg - el)[moving] * 3600.0) ** 2)))
    # the RMS drops as the file reports (118" -> 3.2"; 12.4" before)
    assert rms == pytest.approx(doc["round_trip_rms_arcsec"]["tpoint_applied"], rel=1e-6)
    assert raw_rms == pytest.approx(doc["round_trip_rms_arcsec"]["uncorrected"], rel=1e-6)
    assert rms < 0.05 * raw_rms
    assert doc["reference_deg"] == clean.reference_deg["bearing"]


def test_tpoint_standard_errors_cover_the_two_halves_of_a_log(clean):
    # finding 12: white-residual standard errors (0.28") were 65x too small: the
    # pitch-up and pitch-down halves of one cycle give IE 19" apart. Block-robust:
    # the halves within 3 combined sigma (observed 2.3), the white ones at 62
    from antenna_metrology.encoders import tpoint_terms

    e, el, seg = clean.error("bearing"), clean.elevation_deg, clean.segment
    halves = []
    for sgn in (1, -1):
        ok = np.isfinite(e) & (seg == sgn)
        halves.append(tpoint_terms(el[ok], e[ok], seg[ok]))
    d_ie = halves[0]["terms_arcsec"]["IE"] - halves[1]["terms_arcsec"]["IE"]
    sig = np.hypot(*(h["sigma_arcsec"]["IE"] for h in halves))
    sig_white = np.hypot(*(h["sigma_white_arcsec"]["IE"] for h in halves))
    assert abs(d_ie) > 10.0  # the direction dependence is there to be covered
    assert abs(d_ie) <= 3.0 * sig
    assert abs(d_ie) > 10.0 * sig_white  # what the white assumption claimed
    # the pooled fit's IE sigma covers both halves' IE (observed 9.9")
    from antenna_metrology.encoders import fit_correction

    cm = fit_correction(clean)
    ie0 = cm.tpoint_arcsec["IE"] - cm.reference_deg * 3600.0
    for h in halves:
        assert abs(h["terms_arcsec"]["IE"] - ie0) <= 3.0 * cm.tpoint_sigma_arcsec["IE"]


def test_configuration_slip_on_the_reference_names_d(enc, log):
    bad = _copy(log)
    bad["d_counts"] = -bad["d_counts"]
    with pytest.raises(InputError, match=r"every channel disagrees with D .*\[encoders.d\]"):
        analyze_log(bad, enc)


@pytest.mark.parametrize("change", [lambda x: 2 * x, lambda x: x // 2])
def test_scale_slip_on_the_reference_names_d(enc, log, change):
    bad = _copy(log)
    bad["d_counts"] = change(bad["d_counts"])
    with pytest.raises(InputError, match=r"every channel disagrees with D .*\[encoders.d\]"):
        analyze_log(bad, enc)
