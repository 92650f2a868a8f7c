"""The speed paths of issue 12 give the reference results bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from antenna_metrology.fbg import PlatformModel, SensorModel, propagate_noise, solve_platform
from antenna_metrology.fbg import sensors as fbg_sensors
from antenna_metrology.fbg import solve as fbg_solve
from antenna_metrology.twin.fbg_validation import seed_fbg


@pytest.mark.parametrize(("before", "after"), [(0, 0), (0, 1), (2, 3), (6, 7)])
def test_window_max_is_nanmax_of_windows(before, after):
    rng = np.random.default_rng(before * 10 + after)
    for n in (1, 2, 5, 40):
        x = np.abs(rng.normal(size=n))
        ref = np.nanmax(fbg_sensors._windows(x, before, after), axis=1)
        assert np.array_equal(fbg_sensors._window_max(x, before, after), ref)


@pytest.mark.parametrize("width", [1, 2, 6, 7])
def test_median_some_is_row_median(width):
    rng = np.random.default_rng(width)
    x = rng.normal(size=50)
    win = fbg_sensors._windows(x, width // 2, width - 1 - width // 2)  # NaN padding at both ends
    rows = rng.permutation(50)[:30]
    got = fbg_sensors._median_some(win[rows])
    assert np.array_equal(got, fbg_sensors._row_median(win[rows]), equal_nan=True)


def test_threaded_svd_is_the_same_bits():
    cov = np.random.default_rng(0).normal(size=(fbg_solve.SVD_THREAD_MIN + 11, 3, 3))
    u, vt = fbg_solve._svd_uv(cov)
    u_ref, _, vt_ref = np.linalg.svd(cov)
    assert np.array_equal(u, u_ref) and np.array_equal(vt, vt_ref)


def test_det3_sign_of_orthogonal_matrices():
    q = np.linalg.qr(np.random.default_rng(1).normal(size=(500, 3, 3)))[0]
    d = fbg_solve._det3(q)
    # orthogonal: |det| = 1 to round-off (observed 4e-16), so the sign is certain
    assert np.allclose(np.abs(d), 1.0, atol=1e-12)
    assert np.array_equal(np.sign(d), np.sign(np.linalg.det(q)))


def test_solve_with_and_without_threads_is_identical(monkeypatch):
    """Clean frames and faulty ones (lost gratings, a dead leg, spikes) through the noise
    model: every field the same whether the chunk's SVD is split over threads or not."""
    sec = seed_fbg(redundant=True)
    model, se = PlatformModel.from_config(sec), SensorModel.from_config(sec)
    noise = propagate_noise(se, model)
    rng = np.random.default_rng(2)
    n, m = fbg_solve.SVD_THREAD_MIN + 500, len(model.sensor_names)
    eps = 5e-5 + rng.normal(scale=2e-9, size=(n, m))
    eps[rng.random((n, m)) < 0.01] = np.nan
    eps[10:20, :6] = np.nan
    k = rng.integers(0, n, 40)
    eps[k, rng.integers(0, m, 40)] += 3e-4
    a = solve_platform(model, eps, noise=noise)
    monkeypatch.setattr(fbg_solve, "SVD_THREAD_MIN", 1 << 62)
    b = solve_platform(model, eps, noise=noise)
    assert set(a.status.tolist()) != {"ok"}  # the faults show
    for name in ("platform_displacement", "platform_displacement_covariance", "end_shift_mm"):
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
    assert (a.leg_status == b.leg_status).all() and (a.status == b.status).all()
