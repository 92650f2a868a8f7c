"""Beam calibration: TLS and the paper's Eq. 1-5."""

from __future__ import annotations

import numpy as np
import pytest

from antenna_metrology.errors import InputError
from antenna_metrology.psd.calibration import fit_beam, fit_beams


def _line_points(rng, n=31, noise=0.0, origin=(1.0, -2.0, 0.0), direction=(0.05, -0.03, 1.0)):
    d = np.asarray(direction) / np.linalg.norm(direction)
    s = np.linspace(-20, 20, n)
    return np.asarray(origin) + s[:, None] * d + rng.normal(scale=noise, size=(n, 3)), d


@pytest.mark.parametrize("method", ["tls", "paper"])
def test_exact_line_recovered(rng, method):
    p, d = _line_points(rng)
    fit = fit_beam(p, method=method)
    np.testing.assert_allclose(fit.direction, d, atol=1e-13)
    # the origin lies on the true line
    rel = fit.origin_mm - np.array([1.0, -2.0, 0.0])
    np.testing.assert_allclose(rel - (rel @ d) * d, 0, atol=1e-12)
    assert fit.rms_mm < 1e-12 and not fit.outliers.any()


def test_paper_fit_equals_ordinary_least_squares_in_z(rng):
    # Eq. 5 is ordinary least squares of x and y on z: numpy.polyfit is the
    # independent reference.
    p, _ = _line_points(rng, noise=0.01)
    fit = fit_beam(p, method="paper")
    a1, a2 = np.polyfit(p[:, 2], p[:, 0], 1)
    b1, b2 = np.polyfit(p[:, 2], p[:, 1], 1)
    np.testing.assert_allclose(fit.paper_coefficients, [a1, a2, b1, b2], rtol=1e-10, atol=1e-12)


def test_tls_covariance_matches_monte_carlo(rng):
    sigma = 0.002
    fits = [fit_beam(_line_points(rng, noise=sigma)[0]) for _ in range(2000)]
    dirs = np.array([f.direction for f in fits])
    spread = np.std(dirs[:, 0])
    predicted = np.sqrt(np.mean([f.cov_direction[0, 0] for f in fits]))
    assert spread == pytest.approx(predicted, rel=0.06)  # 2000 fits: ~1.6 % per sigma
    assert np.mean([f.sigma_mm for f in fits]) == pytest.approx(sigma, rel=0.03)


def test_outlier_flagged_and_excluded(rng):
    p, d = _line_points(rng, noise=0.001)
    p[7] += [0.5, 0.0, 0.0]
    fit = fit_beam(p)
    assert fit.outliers.tolist().count(True) == 1 and fit.outliers[7]
    assert np.degrees(np.arccos(abs(fit.direction @ d))) < 0.01
    assert fit.rms_mm < 0.002


def test_orientation_and_grouping(rng):
    p, _ = _line_points(rng)
    names = np.array(["b"] * len(p) + ["a"] * len(p), dtype=object)
    both = np.concatenate([p, p[::-1] + 5.0])
    fits = fit_beams(names, both, reference_direction=(0, 0, -1))
    assert list(fits) == ["b", "a"]  # file order kept
    assert fits["a"].direction[2] < 0 and fits["b"].direction[2] < 0


def test_bad_calibration_input():
    with pytest.raises(InputError, match="at least 3 calibration points"):
        fit_beam(np.zeros((2, 3)), name="l1")
    with pytest.raises(InputError, match="not lie along a line"):
        fit_beam(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.0]]), name="l1")
    with pytest.raises(InputError, match="same z"):
        fit_beam(np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0.0]]), method="paper")
