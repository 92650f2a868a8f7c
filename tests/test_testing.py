"""antenna_metrology.testing.assert_pose_close against hand-made cases."""

from __future__ import annotations

import numpy as np
import pytest

from antenna_metrology.errors import ShapeError
from antenna_metrology.testing import assert_pose_close


def test_passes_within_and_fails_outside_tolerance():
    p = np.array([1.0, 2.0, 3.0, 0.1, 0.2, 0.3])
    assert_pose_close(p + np.array([6e-4, 8e-4, 0, 0, 0, 0]), p, atol_mm=1.0001e-3, atol_deg=1e-9)
    # 0.6 and 0.8 um: the Euclidean norm, 1.0 um, is what is compared
    with pytest.raises(AssertionError, match=r"translation 0.001 mm"):
        assert_pose_close(p + np.array([6e-4, 8e-4, 0, 0, 0, 0]), p, atol_mm=0.99e-3, atol_deg=1.0)


def test_rotation_compared_as_relative_angle_across_the_wrap():
    # rz = +179.9 and -179.9 deg are 0.2 deg apart, not 359.8 deg
    a = np.array([0, 0, 0, 0, 0, 179.9])
    b = np.array([0, 0, 0, 0, 0, -179.9])
    assert_pose_close(a, b, atol_mm=0, atol_deg=0.2 + 1e-9)
    with pytest.raises(AssertionError, match=r"rotation 0\.2 deg"):
        assert_pose_close(a, b, atol_mm=0, atol_deg=0.19)


def test_batch_reports_the_worst_index_and_nan_fails():
    d = np.zeros((3, 6))
    a = d.copy()
    a[2, 0] = 5.0
    with pytest.raises(AssertionError, match=r"1 of 3 poses differ; worst at index \(2,\)"):
        assert_pose_close(a, d, atol_mm=1.0, atol_deg=1.0)
    a = d.copy()
    a[1, 4] = np.nan
    with pytest.raises(AssertionError, match=r"index \(1,\)"):
        assert_pose_close(a, d, atol_mm=1.0, atol_deg=1.0)


def test_shape_error_names_expected_and_received():
    with pytest.raises(ShapeError, match=r"expected shape \(\.\.\., 6\), got \(5,\)"):
        assert_pose_close(np.zeros(5), np.zeros(6), atol_mm=1, atol_deg=1)
