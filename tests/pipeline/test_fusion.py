"""Covariance fusion of two pose estimates (Bar-Shalom et al. 2001, static case)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from antenna_metrology import _compiled
from antenna_metrology.pipeline.fusion import fuse_poses


def _cov(rng, scale):
    a = rng.normal(size=(6, 6)) * scale
    return a @ a.T + np.diag(np.full(6, 1e-6))


def test_diagonal_case_is_the_inverse_variance_mean():
    x1, x2 = np.zeros(6), np.ones(6)
    p1, p2 = np.diag(np.full(6, 1.0)), np.diag(np.full(6, 3.0))
    f = fuse_poses(x1, p1, x2, p2)
    # closed form per component: (x1/s1 + x2/s2) / (1/s1 + 1/s2) = 0.25, variance 0.75
    np.testing.assert_allclose(f.pose, 0.25, atol=1e-12)
    np.testing.assert_allclose(np.diag(f.covariance), 0.75, atol=1e-12)
    assert f.status == "ok" and f.dof == 6


def test_monte_carlo_error_matches_the_fused_covariance_and_the_test_false_alarm_rate():
    rng = np.random.default_rng(5)
    truth = rng.normal(size=6)
    p1 = _cov(rng, np.array([0.01, 0.01, 0.02, 1e-3, 1e-3, 2e-3]))
    p2 = _cov(rng, np.array([0.03, 0.01, 0.01, 5e-4, 2e-3, 1e-3]))
    n = 4000
    e1 = rng.multivariate_normal(np.zeros(6), p1, size=n)
    e2 = rng.multivariate_normal(np.zeros(6), p2, size=n)
    errs, alarms = [], 0
    for k in range(n):
        f = fuse_poses(truth + e1[k], p1, truth + e2[k], p2, p_min=0.01)
        if f.status == "inconsistent":
            alarms += 1
            continue
        errs.append(f.pose - truth)
        cov = f.covariance
    errs = np.array(errs)
    # the fused covariance is the spread of the fused error (4000 draws: ~2 % on a variance,
    # widened by dropping the 1 % of alarms); and it beats either input
    np.testing.assert_allclose(np.var(errs, axis=0), np.diag(cov), rtol=0.08)
    assert np.all(np.diag(cov) <= np.minimum(np.diag(p1), np.diag(p2)))
    # consistent inputs: alarms at the test's level, 1 % +- 3 sigma of a binomial(4000, 0.01)
    assert abs(alarms / n - 0.01) < 3 * np.sqrt(0.01 * 0.99 / n)


def test_disagreeing_estimates_are_not_fused():
    p = np.eye(6) * 1e-4
    f = fuse_poses(np.zeros(6), p, np.full(6, 0.1), p)  # 10 sigma apart in every component
    assert f.status == "inconsistent" and f.used == ("1",)
    assert np.array_equal(f.pose, np.zeros(6))
    # closed form: each component contributes 0.1**2 / (2e-4) = 50
    assert np.isclose(f.chi2, 300.0) and np.isclose(f.p_value, stats.chi2.sf(300.0, 6))


def test_unmeasured_components_come_from_the_other_estimate():
    p1 = np.eye(6) * 1e-2
    p1[5, 5] = 0.0  # rz held fixed by the first chain: no information
    x1 = np.zeros(6)
    x1[5] = 123.0  # whatever it was held at
    p2 = np.eye(6) * 1e-2
    x2 = np.full(6, 0.05)
    f = fuse_poses(x1, p1, x2, p2)
    assert f.dof == 5 and f.status == "ok"
    assert f.pose[5] == 0.05 and np.isclose(f.covariance[5, 5], 1e-2)
    np.testing.assert_allclose(f.pose[:5], 0.025)


def test_one_or_no_input():
    p = np.eye(6)
    assert fuse_poses(None, None, np.ones(6), p).status == "single"
    assert fuse_poses(np.full(6, np.nan), p, None, None).status == "none"


@pytest.mark.skipif(not _compiled.available(), reason="numba (the fast extra) not installed")
def test_the_compiled_fusion_agrees_with_numpys(monkeypatch):
    # the monitor's frames (every component from both) take one compiled call once numba
    # is loaded: the same algebra (pinv by SVD, rcond 1e-15), so the same values to
    # rounding times the covariances' condition number
    assert _compiled.load()
    rng = np.random.default_rng(11)
    cases = []
    for k in range(300):
        p1 = _cov(rng, np.array([3e-4, 3e-4, 4e-3, 6e-4, 6e-4, 3e-5]) * rng.uniform(0.5, 2))
        p2 = _cov(rng, np.array([1e-3, 1e-3, 1e-3, 1e-4, 1e-4, 1e-4]) * rng.uniform(0.5, 2))
        x1 = rng.normal(size=6) * 1e-3
        x2 = x1 + rng.multivariate_normal(np.zeros(6), p1 + p2) * (1 if k % 3 else 8)
        cases.append((x1, p1, x2, p2))
    got = [fuse_poses(*c) for c in cases]
    monkeypatch.setattr(_compiled, "loaded", lambda: False)
    want = [fuse_poses(*c) for c in cases]
    assert {w.status for w in want} == {"ok", "inconsistent"}  # both outcomes tried
    for c, g, w in zip(cases, got, want, strict=True):
        assert (g.status, g.dof, g.used) == (w.status, w.dof, w.used)
        cond = max(np.linalg.cond(c[1]), np.linalg.cond(c[3]))
        tol = 1e-15 * cond * 10  # seen: 1.4e-12 relative at a median condition of 1e7
        assert abs(g.chi2 - w.chi2) <= tol * w.chi2 and abs(g.p_value - w.p_value) <= 1e-9
        np.testing.assert_allclose(g.pose, w.pose, rtol=0, atol=tol * np.abs(w.pose).max())
        np.testing.assert_allclose(
            g.covariance, w.covariance, rtol=0, atol=tol * np.abs(w.covariance).max()
        )


@pytest.mark.skipif(not _compiled.available(), reason="numba (the fast extra) not installed")
def test_a_misshapen_estimate_is_refused_as_by_numpy(monkeypatch):
    # a (1, 6) estimate took the compiled branch and raised numba's TypingError (not a
    # ValueError) instead of numpy's ValueError (review of issue 13)
    assert _compiled.load()
    x, p = np.zeros(6), np.eye(6) * 1e-6
    for loaded in (True, False):
        monkeypatch.setattr(_compiled, "loaded", lambda v=loaded: v)
        with pytest.raises(ValueError):
            fuse_poses(x[None], p, x, p)
