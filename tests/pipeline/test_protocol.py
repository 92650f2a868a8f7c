"""The line protocol (docs/monitor.md): every kind round-trips; every malformed line is refused."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from antenna_metrology.pipeline.protocol import (
    MAX_LINE_BYTES,
    ProtocolError,
    Reading,
    Vocabulary,
    format_reading,
    parse_line,
)

VOC = Vocabulary.from_names(
    detectors=["D1", "D2"],
    beams=["B1"],
    gratings=["L1_0", "L1_90"],
    temperature_sensors=["T1"],
    encoder_channels="acd",
    actuators=True,
)
T = 1_765_000_000.0


@pytest.mark.parametrize(
    "line,expect",
    [
        (f"spot 0 {T} 12 D1 B1 0.5 -1.25\n", Reading("spot", 0, T, (12, "D1", "B1", 0.5, -1.25))),
        (f"spot 1 {T} 12 D2 - nan nan\r\n", None),
        (f"wl 7 {T} L1_0 1550.125\n", Reading("wl", 7, T, ("L1_0", 1550.125))),
        (f"temp 8 {T} T1 -3.5", Reading("temp", 8, T, ("T1", -3.5))),
        (f"enc 9 {T} 100 - -5 7\n", Reading("enc", 9, T, (100, None, -5, 7))),
        (
            f"act 3 {T} 0.5 -0.25 0 1e-3 0 -2\n",
            Reading("act", 3, T, (0.5, -0.25, 0.0, 1e-3, 0.0, -2.0)),
        ),
    ],
)
def test_valid_lines_parse_and_round_trip(line, expect):
    r = parse_line(line.encode(), VOC)
    if expect is not None:
        assert r == expect
    else:
        assert r.values[2] == "" and math.isnan(r.values[3])
    back = parse_line(format_reading(r), VOC)
    assert format_reading(back) == format_reading(r)


def test_hello_names_the_client():
    assert parse_line(b"hello daq-1\n", VOC) == "daq-1"


@pytest.mark.parametrize(
    "line,reason,seq",
    [
        (f"wl 7 {T} L9 1550.0", "unknown grating 'L9'", 7),
        (f"wl 7 {T} L1_0 inf", "wavelength_nm: expected a number", 7),
        (f"wl 7 {T} L1_0 -1", "wavelength_nm: expected > 0", 7),
        (f"wl 7 {T} L1_0 1_550", "expected a number", 7),
        (f"wl 7 {T} L1_0 \u0661", "expected a number", 7),
        (f"wl 7 {T} L1_0", "expected 5 space-separated fields, got 4", 7),
        (f"wl -1 {T} L1_0 1550", "seq", None),
        (f"wl x {T} L1_0 1550", "seq", None),
        ("wl 7 12.5 L1_0 1550", "t_s: expected Unix seconds", 7),
        ("wl 7 nan L1_0 1550", "t_s: NaN not allowed", 7),
        (f"temp 3 {T} T1 -300", "below absolute zero", 3),
        (f"enc 9 {T} 100 5 -5 7", "b_counts: the channel is not configured", 9),
        (f"enc 9 {T} - - -5 7", "a_counts: missing", 9),
        (f"enc 9 {T} 1.0 - -5 7", "a_counts: expected an integer", 9),
        (f"enc 9 {T} {'9' * 20} - -5 7", "a_counts: expected an integer", 9),
        (f"spot 1 {T} -2 D1 B1 0 0", "frame: expected >= 0", 1),
        (f"spot 1 {T} 2 D1 B7 0 0", "unknown beam 'B7'", 1),
        (f"act 4 {T} 0.5 0 0 0 0 nan", "l6_mm: NaN not allowed", 4),
        (f"act 4 {T} 1e200 0 0 0 0 0", "l1_mm: out of range (at most 1e+100)", 4),
        (f"act 4 {T} 1e-400 0 0 0 0 0", "l1_mm: non-zero number underflows to 0", 4),
        (f"wl 7 {T} L1_0 1e101", "wavelength_nm: out of range", 7),
        (f"act 4 {T} 0.5 0 0 0 0 inf", "l6_mm: expected a number", 4),
        (f"act 4 {T} 0.5 0 0 0 0", "act: expected 9 space-separated fields, got 8", 4),
        (f"act 4 {T} 0.5 0 0 0 0 0,1", "l6_mm: expected a number", 4),
        ("pose 1 2 3", "unknown reading kind", None),
        ("", "unknown reading kind", None),
        ("hello", "hello: expected", None),
    ],
)
def test_malformed_lines_are_refused_with_a_reason(line, reason, seq):
    with pytest.raises(ProtocolError) as e:
        parse_line(line.encode(), VOC)
    assert reason in e.value.reason
    assert e.value.seq == seq


def test_actuator_lines_need_a_hexapod():
    """Without a [hexapod] in the configuration an ``act`` line has nothing to go to."""
    no_hex = Vocabulary.from_names(gratings=["L1_0"])
    with pytest.raises(ProtocolError, match="no \\[hexapod\\]") as e:
        parse_line(f"act 1 {T} 0 0 0 0 0 0\n".encode(), no_hex)
    assert e.value.seq == 1
    assert parse_line(f"act 1 {T} 0 0 0 0 0 0\n".encode(), VOC).stream == "actuators"


def test_long_and_non_utf8_lines_are_refused():
    with pytest.raises(ProtocolError, match="longer than"):
        parse_line(b"wl 1 " + b"9" * MAX_LINE_BYTES, VOC)
    with pytest.raises(ProtocolError, match="not UTF-8"):
        parse_line(b"wl 1 \xff\n", VOC)


@settings(max_examples=3000, deadline=None)
@given(st.binary(max_size=80) | st.text(max_size=80).map(str.encode))
def test_random_bytes_never_crash_the_parser(raw):
    try:
        r = parse_line(raw, VOC)
    except ProtocolError:
        return
    # whatever parses is a well-formed reading of a known name
    assert isinstance(r, str) or r.kind in ("spot", "wl", "temp", "enc")
