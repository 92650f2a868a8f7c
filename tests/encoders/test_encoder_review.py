"""Defects of the new-user review (encoders): bad logs refused or named, never
statistics that mislead (review items 4, 5, 7, 8, 10, 11, 12, 14)."""

from __future__ import annotations

import numpy as np
import pytest

import antenna_metrology as am
from antenna_metrology.encoders import (
    EncoderSet,
    MechanismTwin,
    analyze_log,
    check_time,
    fit_correction,
    min_samples,
    simulate_log,
)
from antenna_metrology.errors import InputError


@pytest.fixture(scope="module")
def enc():
    return EncoderSet.from_config(am.load_example("seed-elevation-lab").encoders)


@pytest.fixture(scope="module")
def log(enc):
    cols, _ = simulate_log(enc, MechanismTwin(drive="dual"), seed=1)
    return cols


@pytest.fixture(scope="module")
def clean(enc, log):
    return analyze_log(log, enc)


def _copy(cols):
    return {k: np.array(v, copy=True) for k, v in cols.items()}


def test_nan_time_stamp_is_refused(enc, log):
    # review 4: one NaN in t_s gave no issue and cycle statistics
    bad = _copy(log)
    bad["t_s"][100] = np.nan
    with pytest.raises(InputError, match=r"not finite, at samples \[100\]"):
        analyze_log(bad, enc)


def test_reversed_log_is_refused(enc, log):
    # review 5: a time-reversed log printed mean 0 std 0 with 17300 samples excluded
    rev = {k: v[::-1].copy() for k, v in log.items()}
    with pytest.raises(InputError, match="reversed"):
        analyze_log(rev, enc)


@pytest.mark.parametrize("rows", [slice(0, 8600), slice(0, 80)])
def test_no_cycle_no_cycle_statistics(enc, log, rows):
    # review 5: the way up only (8600 rows) and the first pause (80 rows) reported a
    # 'cycle' made of every good sample
    an = analyze_log({k: v[rows] for k, v in log.items()}, enc)
    assert an.cycles == []
    st = an.statistics()["backlash"]
    assert st.cycle.mean_deg is None and st.cycle.samples == 0
    assert any("no complete cycle" in n for n in an.notes)
    assert an.as_dict()["backlash"]["cycle"]["mean_deg"] is None


def test_clean_cycle_statistics_unchanged(clean):
    # calibration pin (docs/encoders.md, dual drive): the clean log keeps its cycle and
    # no 'no complete cycle' note
    st = clean.statistics()["backlash"].cycle
    assert st.mean_deg == pytest.approx(0.0595, abs=5e-4) and st.samples > 17000
    assert not any("no complete cycle" in n for n in clean.notes)
    assert clean.issues == []


def test_sample_rate_mismatch_is_named_once(enc, log):
    # review 7: a log at a tenth of the configured rate gave one 'gap' issue per sample
    slow = {k: v[::10] for k, v in log.items()}
    with pytest.raises(InputError, match="log sampled at about 10 Hz, configuration says 100 Hz"):
        analyze_log(slow, enc)
    with pytest.raises(InputError, match="about 1000 Hz, configuration says 100 Hz"):
        check_time(np.arange(100) / 1000.0, 100.0)


def test_repeated_and_swapped_stamps_make_no_gap(enc, log):
    # review 8: ten repeated stamps made a 9-sample gap; two swapped stamps two gaps
    t = log["t_s"].copy()
    t[1001:1010] = t[1000]
    chk = check_time(t, enc.sample_rate_hz)
    assert [(i.kind, i.first_sample, i.last_sample) for i in chk.issues] == [
        ("non-monotonic-time", 1001, 1009)
    ]
    t = log["t_s"].copy()
    t[[1000, 1001]] = t[[1001, 1000]]
    chk = check_time(t, enc.sample_rate_hz)
    assert [(i.kind, i.first_sample, i.last_sample) for i in chk.issues] == [
        ("non-monotonic-time", 1000, 1001)
    ]
    # a real gap is still one, with its missing samples
    t = np.delete(log["t_s"], [500, 501, 502])
    chk = check_time(t, enc.sample_rate_hz)
    assert [(i.kind, i.first_sample, i.last_sample, i.samples) for i in chk.issues] == [
        ("gap", 499, 500, 3)
    ]


def test_nan_or_fractional_counts_are_refused(enc, log):
    # review 10: NaN cast to int64 (RuntimeWarning) and reported as a glitch
    bad = _copy(log)
    a = bad["a_counts"].astype(float)
    a[500] = np.nan
    bad["a_counts"] = a
    with pytest.raises(InputError, match=r"a_counts: 1 value\(s\) not finite integer counts"):
        analyze_log(bad, enc)
    # whole floats are counts
    ok = _copy(log)
    ok["a_counts"] = ok["a_counts"].astype(float)
    assert analyze_log(ok, enc).issues == []


def test_twin_refuses_bad_parameters(enc):
    # review 10
    with pytest.raises(InputError, match="drive"):
        MechanismTwin(drive="triple")
    with pytest.raises(InputError, match="y1_mm must be a finite"):
        MechanismTwin(y1_mm=np.nan)
    with pytest.raises(InputError, match="y2_mm"):
        MechanismTwin(y2_mm=1e308)
    with pytest.raises(InputError, match="cycles"):
        simulate_log(enc, MechanismTwin(), cycles=0)
    import dataclasses

    with pytest.raises(InputError, match=r"\[encoders.b\]"):
        simulate_log(dataclasses.replace(enc, b=None), MechanismTwin(drive="dual"))


@pytest.mark.parametrize("name", ["A_counts", "e_counts", "elevation_deg"])
def test_unknown_columns_are_refused_like_the_cli_reader(enc, log, name):
    # review 11: a misspelt column was silently ignored by the API
    bad = dict(log)
    bad[name] = log["a_counts"]
    with pytest.raises(InputError, match=f"unknown column.*{name}"):
        analyze_log(bad, enc)


def test_more_harmonics_than_the_arc_supports_are_refused(clean):
    # review 12: 50 harmonics gave coefficients of 7.8e4 deg; on the 5-90 deg arc the
    # design's condition number passes 1e6 at 5 harmonics (1.3e7; 4: 4.8e5)
    with pytest.raises(InputError, match="supports at most 4 harmonics"):
        fit_correction(clean, "bearing", harmonics=50)
    with pytest.raises(InputError, match="at most 4"):
        fit_correction(clean, "bearing", harmonics=5)
    cm = fit_correction(clean, "bearing", harmonics=4)
    assert np.abs(cm.coefficients_deg["up"]).max() < 1.0  # deg: no cancelling terms


@pytest.mark.parametrize("n", [4, 5, 7, 11, 20])
def test_short_logs_are_refused_not_crashed(enc, log, n):
    # review 14: 4-11 samples raised IndexError in segment_motion
    assert min_samples(enc.sample_rate_hz) == 21
    with pytest.raises(InputError, match="at least 21 samples"):
        analyze_log({k: v[:n] for k, v in log.items()}, enc)
    an = analyze_log({k: v[:21] for k, v in log.items()}, enc)
    assert an.t_s.size == 21


@pytest.mark.parametrize("chunk", [7, 1000, 3001, 5000, 20000])
def test_stream_reports_the_statistics_of_the_whole_log(enc, log, clean, chunk):
    # review 6: analyze_stream had up/down/'all' (pauses included) and no cycle; now
    # the names and values of analyze_log. Observed differences at these chunk sizes:
    # means <= 4e-8 deg (the per-block reference window's count rounding), maxima and
    # sample counts equal; 1e-6 deg is 1/20 of one count of A through the gears
    from antenna_metrology.encoders import analyze_stream, chunk_columns

    st = analyze_stream(chunk_columns(log, chunk), enc)
    whole = clean.statistics()
    assert st.samples == clean.t_s.size
    for err in ("backlash", "bearing", "motor_b"):
        assert set(st.errors[err]) == {"up", "down", "cycle"}
        for kind in ("up", "down", "cycle"):
            got, want = st.errors[err][kind], getattr(whole[err], kind)
            assert got.samples == want.samples
            assert got.mean_deg == pytest.approx(want.mean_deg, abs=1e-6)
            assert got.std_deg == pytest.approx(want.std_deg, abs=1e-6)
            assert got.max_deg == pytest.approx(want.max_deg, abs=1e-6)
    doc, want_doc = st.as_dict(), clean.as_dict()
    assert set(doc["backlash"]) == set(want_doc["backlash"])
    # compare_runs takes a stream like an analysis
    from antenna_metrology.encoders import compare_runs

    rows = compare_runs({"stream": st, "log": clean}, baseline="log").rows
    assert rows[0]["backlash_mean_deg"] == pytest.approx(rows[1]["backlash_mean_deg"], abs=1e-6)


def test_stream_without_a_cycle_says_so(enc, log):
    from antenna_metrology.encoders import analyze_stream, chunk_columns

    up = {k: v[:8600] for k, v in log.items()}
    st = analyze_stream(chunk_columns(up, 2000), enc)
    assert st.errors["backlash"]["cycle"].mean_deg is None
    assert any("no complete cycle" in n for n in st.notes)
    assert st.errors["backlash"]["up"].samples > 8000


def test_statistics_of_a_missing_error_says_why(enc, log, clean):
    # review 17: an.statistics()["foo"] was a bare KeyError
    with pytest.raises(InputError, match=r"no 'foo' error.*have"):
        clean.statistics()["foo"]
    assert "backlash" in clean.statistics() and clean.statistics().get("foo") is None


def test_unconfigured_channel_is_ignored_as_documented(enc, log):
    # review 28: the issue said 'excluded' where docs/encoders.md says 'ignored'
    import dataclasses

    an = analyze_log(log, dataclasses.replace(enc, b=None))
    [iss] = [i for i in an.issues if i.kind == "unconfigured"]
    assert iss.channel == "b" and iss.action == "ignored"
    assert an.as_dict()["excluded_samples"] == 0


def test_dir_lists_public_names_only():
    # review 29: dir() showed np, json, base64, annotations ...
    import antenna_metrology.encoders as encoders_pkg
    import antenna_metrology.hexapod as hexapod_pkg
    import antenna_metrology.report.encoders as report_enc
    import antenna_metrology.report.hexapod as report_hex

    for mod in (encoders_pkg, hexapod_pkg, report_enc, report_hex):
        assert dir(mod) == sorted(mod.__all__)
        assert not {"np", "json", "annotations", "base64"} & set(dir(mod))


def test_compare_gives_the_signed_extreme_beside_the_signed_mean(enc, log, clean):
    # review 27: motor_b mean -0.042 beside max +0.097 (|x|), plot bars of opposite sign
    from antenna_metrology.encoders import compare_runs

    e = clean.error("motor_b")
    x = e[clean.valid & np.isfinite(e) & (clean.segment != 0)]
    st = clean.statistics()["motor_b"].cycle
    assert st.max_deg == pytest.approx(abs(st.peak_deg), abs=0)
    row = compare_runs({"dual": clean}).row("dual")
    assert row["motor_b_peak_deg"] == st.peak_deg
    # the extreme has the sign of the bulk of the error here
    assert np.sign(st.peak_deg) == np.sign(np.median(x))
