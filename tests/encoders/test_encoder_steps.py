"""The steps of analyze_log on their own, the compiled EncoderSet, typed results and errors."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import antenna_metrology as am
from antenna_metrology import encoders
from antenna_metrology.encoders import (
    Analysis,
    EncoderChannel,
    EncoderSet,
    MechanismTwin,
    analyze_log,
    channel_degrees,
    check_channels,
    check_time,
    compensate_channel_delays,
    convert_channels,
    error_events,
    error_statistics,
    find_glitches,
    find_stuck,
    fit_correction,
    fit_correction_arrays,
    hysteresis_loops,
    reference_window,
    screen_counts,
    segment_motion,
    separate_errors,
    simulate_log,
)
from antenna_metrology.errors import ConfigError, InputError, ShapeError


@pytest.fixture(scope="module")
def section():
    return am.load_example("seed-elevation-lab").encoders


@pytest.fixture(scope="module")
def enc(section):
    return EncoderSet.from_config(section)


@pytest.fixture(scope="module")
def run(enc):
    cols, truth = simulate_log(enc, MechanismTwin(drive="dual"))
    return cols, truth, analyze_log(cols, enc)


# ---------------------------------------------------------------- compiled model


def test_encoder_set_compiles_the_section(section, enc):
    g = section.gears
    assert enc.gears.ratio == g.elevation_teeth / g.driving_teeth == 198 / 38
    assert enc.gears.center_distance_mm == g.module_mm * (198 + 38) / 2  # 118 mm, Sec. 3.4
    assert enc.gears.reference_diameter_mm == g.module_mm * 198
    # a rotary encoder: counts_per_rev as given; the ring scale D: 2 pi R / pitch
    assert enc.a.counts_per_rev == section.a.counts_per_rev
    assert enc.d.counts_per_rev == pytest.approx(
        2 * math.pi * section.d.scale_radius_mm * 1e3 / section.d.line_pitch_um
    )
    # the motors are referred to the axis through the gear ratio, C and D are on it
    assert (enc.a.ratio, enc.b.ratio, enc.c.ratio, enc.d.ratio) == (198 / 38,) * 2 + (1.0, 1.0)
    assert enc.a.count_deg == 360 / section.a.counts_per_rev / (198 / 38)
    assert enc.b.sign == section.b.sign == -1
    assert enc.d.delay_s == section.d.delay_s and enc.d.scale_radius_mm == 71.5
    assert enc.sample_rate_hz == section.sample_rate_hz and enc.period_s == 1 / 100.0
    assert list(enc.channels) == ["a", "b", "c", "d"]
    with pytest.raises(dataclasses.FrozenInstanceError):
        enc.sample_rate_hz = 1.0  # type: ignore[misc]


def test_channel_lookup_errors(enc):
    with pytest.raises(InputError, match="'e' is not one of"):
        enc.channel("e")
    with pytest.raises(InputError, match="not configured"):
        dataclasses.replace(enc, b=None).channel("b")


def test_lab_values_are_required_in_the_schema(tmp_path):
    # no hidden lab defaults: a section without the gear teeth or the sample rate fails
    text = am.config.example_text("seed-elevation-lab")
    for line in ("elevation_teeth = 198", "sample_rate_hz = 100.0"):
        assert line in text
        p = tmp_path / "e.toml"
        p.write_text(text.replace(line, ""), encoding="utf-8")
        with pytest.raises(ConfigError, match="required key is missing"):
            am.load_config(p)


def test_channel_degrees_formula():
    ch = EncoderChannel("a", 1000.0, sign=-1, zero_offset_counts=100, counter_bits=None, ratio=2.0)
    # sign (u - zero) 360 / cpr / ratio
    np.testing.assert_allclose(
        channel_degrees(np.array([100, 600, 1100]), ch), [0.0, -90.0, -180.0], atol=1e-12
    )


# ---------------------------------------------------------------- steps


def test_check_time_finds_repeats_and_gaps():
    t = np.arange(20) / 100.0
    t[5] = t[4]  # repeated
    t = np.delete(t, [10, 11, 12])  # three missing samples after index 9
    chk = check_time(t, 100.0)
    assert chk.valid.tolist().count(False) == 1 and not chk.valid[5]
    kinds = [(i.kind, i.first_sample, i.last_sample, i.samples) for i in chk.issues]
    assert ("non-monotonic-time", 5, 5, 1) in kinds
    assert ("gap", 9, 10, 3) in kinds
    with pytest.raises(ShapeError, match=r"expected shape \(n,\)"):
        check_time(np.zeros((3, 2)), 100.0)


def test_convert_channels_notes_unconfigured_and_checks_shapes(enc, run):
    cols = dict(run[0])
    deg, issues, notes = convert_channels(cols, dataclasses.replace(enc, b=None))
    assert set(deg) == {"a", "c", "d"}
    assert [(i.kind, i.channel, i.samples) for i in issues] == [
        ("unconfigured", "b", cols["t_s"].size)
    ]
    assert "b_counts is in the log" in notes[0]
    np.testing.assert_array_equal(deg["d"], channel_degrees(cols["d_counts"], enc.d))
    bad = {**cols, "c_counts": cols["c_counts"][:-1]}
    with pytest.raises(ShapeError, match="c_counts"):
        convert_channels(bad, enc)


def test_find_glitches_and_stuck():
    x = np.linspace(0.0, 1.0, 200)
    x[50] += 10.0  # out and back
    x[120] += 10.0  # a step that stays: not a glitch
    x[121:] += 10.0
    g = find_glitches(x, 1.0)
    assert np.flatnonzero(g).tolist() == [50]
    y = np.linspace(0.0, 1.0, 200)
    y[100:160] = y[100]
    stuck, runs = find_stuck(y, np.ones(200, bool), window=50)
    assert runs == [(101, 159)] and stuck[100:160].all() and stuck.sum() == 60
    # the same run while the reference rests is not stuck
    assert find_stuck(y, np.zeros(200, bool), window=50)[1] == []


def test_check_channels_on_a_clean_log_finds_nothing(enc, run):
    deg, _, _ = convert_channels(run[0], enc)
    chk = check_channels(deg, enc)
    assert chk.issues == [] and not any(m.any() for m in chk.bad.values())


def test_segment_motion_of_the_seed_profile(enc, run):
    cols = run[0]
    deg, _, _ = convert_channels(cols, enc)
    seg = segment_motion(cols["t_s"], deg["d"], np.ones(cols["t_s"].size, bool), enc.sample_rate_hz)
    assert [s.kind for s in seg.segments] == ["pause", "up", "pause", "down", "pause"]
    up = seg.segments[1]
    # the ramp starts after 1 s of rest and takes (90 - 5) / 1 deg/s = 85 s; the
    # 0.1 s velocity window and the 10 % threshold move the edges by < 0.2 s
    lo, hi = enc.elevation_range_deg
    assert up.start_s == pytest.approx(1.0, abs=0.2)
    assert up.end_s - up.start_s == pytest.approx((hi - lo) / 1.0, abs=0.4)
    assert seg.cycles == [(up.first_sample, seg.segments[3].last_sample)]
    # velocity: 1 deg/s on the ramps; a 0.2 s central difference of whole counts
    # takes discrete values one D count / 0.2 s apart (observed median 1.0017 deg/s)
    quantum = enc.d.count_deg / 0.2
    assert np.median(seg.velocity_deg_s[seg.segment == 1]) == pytest.approx(1.0, abs=quantum)
    with pytest.raises(ShapeError):
        segment_motion(cols["t_s"], deg["d"][:-1], np.ones(cols["t_s"].size, bool), 100.0)


def test_separate_errors_references_and_masks(enc, run):
    cols = run[0]
    deg, _, _ = convert_channels(cols, enc)
    n = cols["t_s"].size
    valid = np.ones(n, bool)
    valid[0] = False
    bad = {ch: np.zeros(n, bool) for ch in deg}
    bad["c"][100] = True
    sep = separate_errors(deg, valid, bad, enc)
    assert set(sep.errors_deg) == {"backlash", "bearing", "motor_b"}
    assert sep.errors_deg["backlash"][1] == 0.0  # referenced at the first good sample
    assert sep.reference_deg["backlash"] == pytest.approx(deg["d"][1] - deg["a"][1], abs=1e-12)
    assert np.isnan(sep.errors_deg["bearing"][100]) and np.isnan(sep.errors_deg["bearing"][0])
    sep2 = separate_errors({k: deg[k] for k in "cd"}, valid, bad, enc)
    assert "backlash: a_counts not in the log" in sep2.notes


def test_error_statistics_formulas():
    e = np.array([np.nan, 1.0, -3.0, 2.0, 4.0, 0.5])
    seg = np.array([0, 1, 1, -1, -1, 0], np.int8)
    valid = np.array([True, True, True, True, True, False])
    st = error_statistics({"x": e}, valid, seg, [(1, 4)])["x"]
    assert (st.up.mean_deg, st.up.max_deg, st.up.samples) == (-1.0, 3.0, 2)
    assert st.up.std_deg == pytest.approx(np.std([1.0, -3.0]))
    assert (st.down.mean_deg, st.down.samples) == (3.0, 2)
    assert st.cycle.mean_deg == pytest.approx(1.0) and st.cycle.samples == 4
    assert len(st.cycles) == 1 and st.cycles[0] == st.cycle
    none = error_statistics({"x": np.full(6, np.nan)}, valid, seg, [])["x"]
    assert none.cycle.as_dict() == {
        "mean_deg": None,
        "std_deg": None,
        "max_deg": None,
        "samples": 0,
        "peak_deg": None,  # the signed extreme (review 27)
    }


def test_hysteresis_loops_bin_means():
    el = np.array([0.2, 0.7, 1.5, 0.4, 1.6])
    e = np.array([1.0, 3.0, 5.0, -1.0, -2.0])
    seg = np.array([1, 1, 1, -1, -1], np.int8)
    h = hysteresis_loops(el, {"x": e}, np.ones(5, bool), seg)
    np.testing.assert_allclose(h.elevation_deg, [0.5, 1.5])
    np.testing.assert_allclose(h.up_deg["x"], [2.0, 5.0])
    np.testing.assert_allclose(h.down_deg["x"], [-1.0, -2.0])
    assert h.as_dict() == {
        "elevation_deg": [0.5, 1.5],
        "x": {"up": [2.0, 5.0], "down": [-1.0, -2.0]},
    }


# ---------------------------------------------------------------- composition, results


def test_analyze_log_is_the_composition_of_the_steps(enc, run):
    cols, _, an = run
    assert isinstance(an, Analysis) and isinstance(an, am.results.Result)
    t = cols["t_s"]
    time = check_time(t, enc.sample_rate_hz)
    scr = screen_counts(cols, enc)
    chk = check_channels(scr.degrees, enc, glitches=False)
    bad = {ch: scr.bad[ch] | chk.bad[ch] for ch in scr.degrees}
    deg, bad, notes = compensate_channel_delays(t, scr.degrees, bad, time.valid, enc)
    assert notes == [
        "delay_s compensated (each channel read at t + delay_s, Xu et al. Eq. 4): D 0.6 ms"
    ]
    valid = time.valid & ~bad["d"]
    seg = segment_motion(
        t, deg["d"], valid, enc.sample_rate_hz, rest_tolerance_deg=4 * enc.d.count_deg
    )
    win = reference_window(t, seg, valid, enc.reference_window_s)
    sep = separate_errors(deg, valid, bad, enc, win)
    ev = error_events(sep.errors_deg, deg, enc, t)
    assert ev.issues == [] and an.issues == []  # a clean log
    np.testing.assert_array_equal(an.segment, seg.segment)
    for k in sep.errors_deg:
        np.testing.assert_array_equal(an.errors_deg[k], ev.errors_deg[k])
    st = error_statistics(ev.errors_deg, valid, seg.segment, seg.cycles)
    assert an.statistics() == st
    # the reference window: the first 1 s of the first rest (samples 0-100 at 100 Hz)
    assert an.reference_samples == (0, 100)
    h = an.hysteresis(bin_deg=5.0)
    ref = hysteresis_loops(an.elevation_deg, an.errors_deg, an.valid, an.segment, bin_deg=5.0)
    np.testing.assert_array_equal(h.up_deg["backlash"], ref.up_deg["backlash"])
    assert np.diff(h.elevation_deg).tolist() == [5.0] * (h.elevation_deg.size - 1)


def test_twin_truth(run):
    _, truth, _ = run
    with pytest.raises(InputError, match="no truth for error 'tilt'"):
        truth.error_deg("tilt")
    # D - B: the second motor's law plus D's eccentricity, zero at the start
    e = truth.error_deg("motor_b")
    assert e[0] == 0.0
    np.testing.assert_allclose(
        e, truth.motor_b_deg + truth.eccentricity_deg - truth.eccentricity_deg[0], atol=1e-15
    )


def test_as_dict_is_the_cli_json(run):
    an = run[2]
    doc = an.as_dict()
    st = an.statistics()
    assert set(doc) == {"backlash", "bearing", "motor_b", "samples", "excluded_samples"} | {
        "issues",
        "segments",
        "notes",
        "reference",
        "excluded_samples_by_error",
    }
    # the reference window: the first 1 s of the first rest, its mean subtracted
    assert doc["reference"]["first_sample"] == 0 and doc["reference"]["end_s"] == 1.0
    assert doc["reference"]["reference_deg"] == an.reference_deg
    for name in ("backlash", "bearing", "motor_b"):
        # one cycle: the per-cycle list is left out (it repeats "cycle")
        assert set(doc[name]) == {"up", "down", "cycle"}
        for kind in ("up", "down", "cycle"):
            assert doc[name][kind] == getattr(st[name], kind).as_dict()
    assert doc["samples"] == an.t_s.size and doc["excluded_samples"] == 0
    assert doc["segments"][1] == {**dataclasses.asdict(an.segments[1])}


def test_bad_inputs_raise_input_errors(enc, run):
    cols, _, an = run
    with pytest.raises(InputError, match="t_s column"):
        analyze_log({"d_counts": cols["d_counts"]}, enc)
    # twice the 0.1 s velocity window plus one at 100 Hz (was 3, which crashed
    # segment_motion with an IndexError on 4-11 samples: review 14)
    with pytest.raises(InputError, match="at least 21 samples"):
        analyze_log({k: v[:2] for k, v in cols.items()}, enc)
    with pytest.raises(InputError, match="no 'tilt' error"):
        an.error("tilt")
    single = analyze_log({k: v for k, v in cols.items() if k != "a_counts"}, enc)
    with pytest.raises(InputError, match="no 'backlash' error"):
        fit_correction(single, "backlash")
    with pytest.raises(ShapeError):
        fit_correction_arrays(an.elevation_deg, an.error("bearing")[:-1], an.segment)
    with pytest.raises(InputError, match="kind"):
        fit_correction(an).predict_deg([10.0], [True], kind="spline")


def test_correction_model_is_a_result(run):
    cm = fit_correction(run[2], "bearing", harmonics=2)
    doc = cm.as_dict()
    assert doc["harmonics"] == 2 and len(doc["coefficients_deg"]["up"]) == 2 * 2 + 1
    assert doc["table"]["up_deg"] == cm.table_deg["up"]
    same = fit_correction_arrays(
        run[2].elevation_deg,
        run[2].error("bearing"),
        run[2].segment,
        harmonics=2,
        reference_deg=run[2].reference_deg["bearing"],
    )
    assert same.as_dict() == doc


def test_public_api_names():
    for name in encoders.__all__:
        assert getattr(encoders, name) is not None, name
    assert {"EncoderSet", "analyze_log", "Analysis", "fit_correction", "CorrectionModel"} <= set(
        encoders.__all__
    )
    assert {"MechanismTwin", "simulate_log", "compare_runs", "fit_eccentricity"} <= set(
        encoders.__all__
    )
