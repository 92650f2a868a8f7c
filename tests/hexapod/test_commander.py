"""StrutCommander: dead band, rate limit, limits, hold on a doubtful measurement."""

from __future__ import annotations

import numpy as np
import pytest

import antenna_metrology as am
from antenna_metrology.hexapod import Hexapod, StrutCommander


@pytest.fixture(scope="module")
def hx():
    return Hexapod.from_config(am.load_example("seed-hexapod-lab").hexapod)


def _target(hx, dx_mm=0.0, drx_deg=0.0):
    t = np.array(hx.subreflector2platform_nominal, dtype=float)
    t[0] += dx_mm
    t[3] += drx_deg
    return t


def test_dead_band_holds_small_targets(hx):
    c = StrutCommander(hx, dead_band_mm=0.01)
    c.update(0.0, _target(hx))
    s = c.update(0.1, _target(hx, dx_mm=0.002))  # 2 um in x: every strut < 10 um
    assert s.status == "dead-band"
    assert np.array_equal(s.command_pose, hx.subreflector2platform_nominal)
    assert np.abs(s.target_correction_mm).max() < 0.01


def test_rate_limit_moves_every_strut_at_most_rate_dt_then_reaches_the_target(hx):
    c = StrutCommander(hx, dead_band_mm=0.001, rate_mm_s=0.5)
    c.update(0.0, _target(hx))
    target = _target(hx, dx_mm=2.0, drx_deg=0.05)
    prev = c.correction_mm()
    statuses = []
    for k in range(1, 200):
        s = c.update(0.1 * k, target)
        step = np.abs(s.correction_mm - prev).max()
        # the cut is linear in pose space: strut changes are second order off the limit
        assert step <= 0.05 * (1 + 1e-3)
        prev = s.correction_mm
        statuses.append(s.status)
        if s.status == "moved":
            break
    assert statuses[0] == "rate-limited" and statuses[-1] == "moved"
    np.testing.assert_allclose(c.pose, target, atol=1e-12)
    np.testing.assert_allclose(s.correction_mm, s.target_correction_mm, atol=1e-12)


def test_out_of_range_not_ok_and_disabled_hold(hx):
    c = StrutCommander(hx)
    c.update(0.0, _target(hx))
    assert c.update(1.0, _target(hx, dx_mm=500.0)).status == "out-of-range"
    assert c.update(2.0, _target(hx, dx_mm=0.5), ok=False).status == "hold"
    assert c.update(3.0, None).status == "hold"
    assert c.update(4.0, np.full(6, np.nan)).status == "hold"
    c.enabled = False
    s = c.update(5.0, _target(hx, dx_mm=0.5))
    assert s.status == "disabled" and not s.applied
    assert np.array_equal(c.pose, hx.subreflector2platform_nominal)


def test_sigma_is_the_covariance_through_the_jacobian(hx):
    """Independent check: the spread of the strut lengths of poses drawn from the covariance."""
    rng = np.random.default_rng(0)
    a = rng.normal(size=(6, 6)) * np.array([0.01, 0.01, 0.01, 1e-4, 1e-4, 1e-4])
    cov = a @ a.T
    target = _target(hx, dx_mm=0.3)
    s = StrutCommander(hx).update(0.0, target, cov)
    draws = rng.multivariate_normal(target, cov, size=20000)
    spread = (hx.lengths(draws) - hx.nominal_lengths).std(axis=0)
    # 20000 draws: a standard deviation to 1/sqrt(2 N) = 0.5 %; 2 % is four of those
    np.testing.assert_allclose(s.sigma_mm, spread, rtol=0.02)


def test_state_round_trip(hx):
    c = StrutCommander(hx, dead_band_mm=0.0)
    c.update(0.0, _target(hx))
    c.update(10.0, _target(hx, dx_mm=0.3))
    d = StrutCommander(hx, state=c.state())
    assert np.array_equal(d.pose, c.pose) and d.t_s == c.t_s and d.enabled
