"""Encoder faults (issue 10, item 8): each class on a small seeded case, listed with its
samples and times, and the statistics right (re-referenced) or excluded.

Tolerances: a statistic is computed from counts of two channels, so "right" is
within one count of the pair, ``hypot(count_D, count_X)`` (9.6e-4 deg for D - A,
8.0e-4 deg for D - C); observed: re-referenced slips leave 0.1-0.3 count (the
local fit over 50 samples per side), exclusions of a few samples change the
means by < 0.01 count.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib

import numpy as np
import pytest

from antenna_metrology.config import example_text, parse_config
from antenna_metrology.encoders import (
    EncoderSet,
    MechanismTwin,
    analyze_log,
    analyze_stream,
    chunk_columns,
    error_statistics,
    segment_motion,
    simulate_log,
)
from antenna_metrology.encoders.analysis import convert_channels


@pytest.fixture(scope="module")
def enc():
    return EncoderSet.from_config(
        parse_config(tomllib.loads(example_text("seed-elevation-lab"))).encoders
    )


@pytest.fixture(scope="module")
def clean(enc):
    cols, _ = simulate_log(enc, MechanismTwin())
    return cols, analyze_log(cols, enc)


def _copy(cols):
    return {k: v.copy() for k, v in cols.items()}


def _one_count(enc, error):
    ch = {"backlash": "a", "bearing": "c"}[error]
    return math.hypot(enc.d.count_deg, enc.channel(ch).count_deg)


def _assert_stats_right(an, ref, enc, tol_counts=1.0):
    st, st0 = an.statistics(), ref.statistics()
    for name in st0:
        tol = tol_counts * _one_count(enc, name)
        for kind in ("up", "down", "cycle"):
            a, b = getattr(st[name], kind), getattr(st0[name], kind)
            assert a.mean_deg == pytest.approx(b.mean_deg, abs=tol), (name, kind)
            assert a.max_deg == pytest.approx(b.max_deg, abs=tol), (name, kind)


def test_clean_log_has_no_issue(clean):
    assert clean[1].issues == []


@pytest.mark.parametrize("length", [1, 2, 3, 4, 5])
def test_short_glitches_on_c_are_excluded(enc, clean, length):
    cols, ref = clean
    bad = _copy(cols)
    bad["c_counts"][7000 : 7000 + length] += 200_000  # 8.6 deg for 1-5 samples
    an = analyze_log(bad, enc)
    (iss,) = an.issues
    assert (iss.kind, iss.channel, iss.first_sample, iss.last_sample) == (
        "glitch",
        "c",
        7000,
        7000 + length - 1,
    )
    assert iss.start_s == pytest.approx(70.0) and iss.size_counts == pytest.approx(200_000, abs=30)
    assert np.isnan(an.error("bearing")[7000 : 7000 + length]).all()
    _assert_stats_right(an, ref, enc)


def test_small_glitch_below_the_rate_limit_found_in_the_error(enc, clean):
    cols, ref = clean
    bad = _copy(cols)
    bad["c_counts"][7000:7003] += 500  # 0.02 deg: under C's rate limit of 1752 counts
    assert 500 < enc.rate_limit_counts("c", [enc.period_s])[0]
    an = analyze_log(bad, enc)
    assert [(i.kind, i.channel, i.first_sample, i.last_sample) for i in an.issues] == [
        ("glitch", "c", 7000, 7002)
    ]
    _assert_stats_right(an, ref, enc)


@pytest.mark.parametrize("length", [1, 3])
def test_top_bit_flip_on_d(enc, clean, length):
    cols, ref = clean
    bad = _copy(cols)
    bad["d_counts"][5000 : 5000 + length] ^= np.int64(1) << np.int64(31)
    an = analyze_log(bad, enc)
    (iss,) = an.issues
    assert (iss.kind, iss.channel, iss.first_sample, iss.last_sample) == (
        "bit-flip",
        "d",
        5000,
        5000 + length - 1,
    )
    assert abs(iss.size_counts) == pytest.approx(2**31, abs=20)
    _assert_stats_right(an, ref, enc)
    # before issue 10 the statistics were 2.5e6 deg with no issue listed


@pytest.mark.parametrize(
    "ch, counts",
    [("a", 5000), ("a", -40), ("d", 5000), ("d", 10), ("d", -3), ("c", 100)],
)
def test_count_steps_are_slips_re_referenced(enc, clean, ch, counts):
    cols, ref = clean
    bad = _copy(cols)
    bad[f"{ch}_counts"][6000:] += counts
    an = analyze_log(bad, enc)
    slips = [i for i in an.issues if i.kind == "slip"]
    assert len(slips) == 1 and len(an.issues) == 1
    (s,) = slips
    assert s.channel == ch and abs(s.first_sample - 6000) <= 1
    assert s.action == "re-referenced"
    # the step in the channel's own counts, to the local fit's noise: 0.23 count of
    # D one sigma (50 samples a side), 4 sigma = about one count of D (18.7 counts of
    # C, 1.5 of A); observed at most 0.75 count of D (the C step of 100 read as 114)
    tol = enc.d.count_deg / enc.channel(ch).count_deg + 0.5
    assert s.size_counts == pytest.approx(counts, abs=tol)
    _assert_stats_right(an, ref, enc)


def test_stuck_readout_excluded_not_a_slip(enc, clean):
    cols, ref = clean
    for n_held in (30, 150):  # 0.3 s (under find_stuck's 0.5 s) and 1.5 s
        bad = _copy(cols)
        bad["c_counts"][3001 : 3001 + n_held] = bad["c_counts"][3000]
        an = analyze_log(bad, enc)
        assert [(i.kind, i.channel) for i in an.issues] == [("stuck", "c")]
        i = an.issues[0]
        assert i.first_sample == 3000 and i.last_sample == 3000 + n_held
        assert np.isnan(an.error("bearing")[3001 : 3001 + n_held]).all()
        # excluding 1.5 s of the up ramp moves the up mean by (e_excluded - mean) x
        # fraction: 0.03 x 150 / 8500 = 5e-4 deg, under one count
        _assert_stats_right(an, ref, enc)


def test_lost_samples_are_a_gap(enc, clean):
    cols, ref = clean
    keep = np.ones(cols["t_s"].size, bool)
    keep[9000:9100] = False
    an = analyze_log({k: v[keep] for k, v in cols.items()}, enc)
    assert [(i.kind, i.channel, i.samples) for i in an.issues] == [("gap", "t_s", 100)]
    # the statistics are those of the samples that remain: the clean run's errors
    # without the 100 lost samples (with them the down mean is 2 counts higher:
    # 100 samples of 0.39 deg in 8500)
    st = an.statistics()
    kept = error_statistics(
        {k: v[keep] for k, v in ref.errors_deg.items()},
        ref.valid[keep],
        ref.segment[keep],
        [(ref.cycles[0][0], ref.cycles[0][1] - 100)],
    )
    for name in st:
        tol = _one_count(enc, name)
        for kind in ("up", "down", "cycle"):
            a, b = getattr(st[name], kind), getattr(kept[name], kind)
            assert a.mean_deg == pytest.approx(b.mean_deg, abs=tol), (name, kind)
            assert a.max_deg == pytest.approx(b.max_deg, abs=tol), (name, kind)


def test_unconfigured_delay_found_and_compensated(enc, clean):
    _, ref = clean
    late = dataclasses.replace(enc, c=dataclasses.replace(enc.c, delay_s=0.005))
    cols, _ = simulate_log(late, MechanismTwin())
    an = analyze_log(cols, enc)  # configured without C's 5 ms
    (iss,) = an.issues
    assert iss.kind == "delay" and iss.channel == "c or d" and iss.action == "compensated"
    note = next(n for n in an.notes if "lags D by" in n)
    tau_ms = float(note.split("lags D by ")[1].split()[0])
    # 4 edges, each step fitted to ~2e-4 deg at 1 deg/s: sigma_tau ~ 0.1 ms
    assert tau_ms == pytest.approx(5.0, abs=0.5)
    # 5 ms at 1 deg/s is 0.005 deg (6 counts) up and down: compensated, the means
    # within a count; a maximum can sit on the one sample at a start or stop of the
    # twin's motion (an instant change of speed), where reading the linearly
    # interpolated channel at t + tau misses the corner by up to v tau (1 - tau/dt) / 2
    st, st0 = an.statistics(), ref.statistics()
    corner = 1.0 * 0.005 * (1 - 0.005 / enc.period_s) / 2
    for name in st0:
        for kind in ("up", "down", "cycle"):
            a, b = getattr(st[name], kind), getattr(st0[name], kind)
            assert a.mean_deg == pytest.approx(b.mean_deg, abs=_one_count(enc, name))
            assert a.max_deg == pytest.approx(b.max_deg, abs=_one_count(enc, name) + corner)
    raw = analyze_log(cols, enc, compensate_delays=False)
    assert [i.kind for i in raw.issues] == ["delay"]  # still listed


def test_configured_delay_compensated_or_said(enc, clean):
    cols, an = clean
    assert any("delay_s compensated" in n and "D 0.6 ms" in n for n in an.notes)
    raw = analyze_log(cols, enc, compensate_delays=False)
    # D lags 0.6 ms: going up D reads 6e-4 deg low, so D - X is lower by 6e-4 up
    # and higher down; compensated, the difference up - down of the mean shifts by 1.2e-3
    up = an.statistics()["bearing"].up.mean_deg - raw.statistics()["bearing"].up.mean_deg
    down = an.statistics()["bearing"].down.mean_deg - raw.statistics()["bearing"].down.mean_deg
    assert up == pytest.approx(enc.d.delay_s * 1.0, abs=1e-4)
    assert down == pytest.approx(-enc.d.delay_s * 1.0, abs=1e-4)


def test_segment_edges_are_at_the_rest(enc, clean):
    cols, an = clean
    # the twin rests for 1 s (samples 0-100), ramps up 85 s (samples 101-8599 move),
    # pauses 1 s at 90 deg (8600-8700), ramps down (8701-17199), rests
    starts = [s.first_sample for s in an.segments]
    assert [s.kind for s in an.segments] == ["pause", "up", "pause", "down", "pause"]
    assert starts == [0, 101, 8600, 8701, 17200]
    # the velocity alone (before issue 10) put 7-8 rest samples at each end of
    # each pause into the motion
    deg, _, _ = convert_channels(cols, enc)
    old = segment_motion(cols["t_s"], deg["d"], np.ones(cols["t_s"].size, bool), 100.0)
    assert [s.first_sample for s in old.segments] == [0, 93, 8608, 8693, 17208]


def test_reference_window_not_one_sample(enc, clean):
    cols, an = clean
    bad = _copy(cols)
    bad["d_counts"][0] += 3  # three counts of noise in the first sample
    an2 = analyze_log(bad, enc)
    # one sample of 101 in the window: the reference moves by 3/101 count, not 3
    # (D's 0.6 ms compensation reads sample 0 at 94 % and sample 1 at 6 %)
    w0 = 1 - enc.d.delay_s / enc.period_s
    assert abs(an2.reference_deg["bearing"] - an.reference_deg["bearing"]) == pytest.approx(
        3 * enc.d.count_deg * w0 / 101, rel=1e-6
    )


def test_stream_carries_slips_across_chunks(enc):
    cols, _ = simulate_log(enc, MechanismTwin(), cycles=2)
    bad = _copy(cols)
    bad["a_counts"][10_000:] += 3000
    whole = analyze_log(cols, enc).statistics()
    st = analyze_stream(chunk_columns(bad, 12_000), enc)
    assert [(i.kind, i.channel, i.first_sample) for i in st.issues] == [("slip", "a", 10_000)]
    tol = _one_count(enc, "backlash")
    assert st.errors["backlash"]["up"].mean_deg == pytest.approx(
        whole["backlash"].up.mean_deg, abs=tol
    )
