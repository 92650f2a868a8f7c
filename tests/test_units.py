"""antenna_metrology.units: engineering units on screen (issue 15 item 2).

The expected strings are written out by hand from the rules in the module's
docstring (unit by magnitude, 4 significant digits), not computed with its code.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from antenna_metrology import units as u


@pytest.mark.parametrize(
    ("value", "text"),
    [
        (1.5, "1.500"),
        (-0.35, "-0.3500"),
        (9.99996, "10.00"),  # rounding carries into a new decade
        (123456.0, "123500"),
        (1e-5, "1.000e-05"),
        (2.5e7, "2.500e+07"),
        (0.0, "0"),
        (float("nan"), "nan"),
        (None, "nan"),
        (float("inf"), "inf"),
        (-float("inf"), "-inf"),
        (np.float32(0.25), "0.2500"),
    ],
)
def test_number_has_four_significant_digits(value, text):
    assert u.number(value) == text


@pytest.mark.parametrize(
    ("mm", "text"),
    [
        (3.005e-4, "0.3005 µm"),  # the example: not "3.005e-04 mm"
        (-0.35, "-350.0 µm"),
        (1.56, "1.560 mm"),
        (6000.0, "6000 mm"),  # a subreflector offset stays in mm
        (12_000.0, "12.00 m"),
        (4.2e-6, "4.200 nm"),
        (0.0, "0 µm"),
    ],
)
def test_length_unit_by_magnitude(mm, text):
    assert u.length_mm(mm) == text


@pytest.mark.parametrize(
    ("deg", "text"),
    [
        (2.1e-5, "0.07560 arcsec"),  # 2.1e-5 * 3600 = 0.0756
        (1.0 / 3600.0, "1.000 arcsec"),
        (0.0123, "44.28 arcsec"),
        (0.1, "0.1000 deg"),  # 360 arcsec and above in degrees
        (15.0, "15.00 deg"),
    ],
)
def test_angle_unit_by_magnitude(deg, text):
    assert u.angle_deg(deg) == text


def test_sigma_takes_its_own_unit():
    assert u.length_mm(1.56, 2.1e-3) == "1.560 mm ± 2.100 µm"
    assert u.angle_deg(15.0, 1.0 / 3600.0) == "15.00 deg ± 1.000 arcsec"


def test_quantity_reads_the_unit_from_the_name():
    assert u.quantity("x_mm", 3e-4) == "0.3000 µm"
    assert u.quantity("err_um", 1500.0) == "1.500 mm"
    assert u.quantity("rx_deg", 5.7e-4) == "2.052 arcsec"  # 5.7e-4 * 3600
    assert u.quantity("e_arcsec", 720.0) == "0.2000 deg"
    assert u.quantity("tilt_rad", math.pi / 180.0) == "1.000 deg"
    assert u.quantity("t_s", 12.3456) == "12.35 s"
    assert u.quantity("strain_ue", 3.0, 0.5) == "3.000 µε ± 0.5000 µε"
    assert u.quantity("count", 17) == "17.00"


def test_a_column_shares_one_unit():
    s = u.scale_for("mm", [3e-4, -0.02, np.nan])  # the largest is 20 µm
    assert (s.unit, s.factor) == ("µm", 1000.0)
    assert s(3e-4) == "0.3000 µm"
    np.testing.assert_allclose(s.values([1e-3, 2e-3]), [1.0, 2.0], rtol=1e-15)
    s = u.scale_for("deg", [0.5, 1e-4])
    assert s.unit == "deg"
    s = u.scale_for("um", [0.5, 3.0])  # stored in µm, largest 3 µm
    assert (s.unit, s.factor) == ("µm", pytest.approx(1.0))
    assert u.scale_for("pct", [1.0]).unit == "%"
    assert u.axis_label("x", s.unit) == "x (µm)"


def test_pose_labels_every_component():
    text = u.pose([0.0, 1e-3, 6000.0, 1e-4, 0.2, 0.0])
    assert text == "x 0 µm, y 1.000 µm, z 6000 mm, rx 0.3600 arcsec, ry 0.2000 deg, rz 0 arcsec"
    with pytest.raises(ValueError):
        u.pose([1.0, 2.0])  # five components missing: not silently cut


def test_durations():
    assert u.duration_s(0.0123) == "12.3 ms"
    assert u.duration_s(13.5) == "13.5 s"
    assert u.duration_s(400.0) == "6.67 min"
    assert u.duration_s(7200.0) == "2.00 h"
    assert u.duration_s(2e-6) == "2.00 µs"


def test_struts_are_numbered_from_one():
    assert u.strut_names() == ["L1", "L2", "L3", "L4", "L5", "L6"]
    assert u.strut_name(0) == "L1"


def test_limited_says_how_many_more():
    lines = [f"issue {i}" for i in range(25)]
    out = u.limited(lines, 10, what="more issues")
    assert out[:10] == lines[:10]
    assert out[10] == "... 15 more issues"
    assert len(out) == 11
    assert u.limited(lines[:11], 10) == lines[:11]  # one more is shown, not summarised
    # a stream keeps only its first 11 lines and says how many there were in all
    assert u.limited(lines[:11], 10, what="more issues", total=25) == out
    assert u.limited(lines[:11], 10, total=11) == lines[:11]


def test_round_off_is_said_so():
    # review 5: "7.120e-09 nm, 1.462e-10 arcsec (round-off)" on screen
    assert u.length_mm(7.12e-15) == "< 1 pm"
    assert u.angle_deg(1.462e-10 / 3600) == "< 1 µas"
    assert u.length_mm(-2e-12, 3e-13) == "< 1 pm ± < 1 pm"
    assert u.length_mm(2e-9) == "0.002000 nm"  # 2 pm is a number
    assert u.length_mm(0.0) == "0 µm"
