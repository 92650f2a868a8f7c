"""Run-level checks of the noise model, rigid/paper without sigma, the units hint."""

from __future__ import annotations

import numpy as np
import pytest

import antenna_metrology as am
from antenna_metrology import psd
from antenna_metrology.frames import compose


@pytest.fixture(scope="module")
def layout():
    return psd.Layout.from_config(am.load_example("telescope-110m").psd)


def _run(layout, n, noise_um, seed=0):
    rng = np.random.default_rng(seed)
    d = np.c_[rng.normal(0, 0.3, (n, 3)), rng.normal(0, 0.005, (n, 3))]
    truth = compose(layout.body_nominal, d)
    spots = psd.simulate_spots(layout, truth, np.arange(n) * 0.01, noise_um=noise_um, seed=seed)
    return psd.solve_poses(layout, spots), truth


def test_clean_run_has_no_warning(layout):
    # the configured noise is 1 um (plus 1 um quantisation): median chi2/dof near 1
    res, _ = _run(layout, 200, None)
    assert res.fit_warnings() == []
    assert res.as_dict()["warnings"] == []


def test_noise_twice_the_configured_is_said_with_its_factor(layout):
    # a reviewer found 2 um spots (configured 1 um): 142 of 200 frames ok, 122 of those with a
    # spot rejected, errors up to 5 sigma; each frame alone cannot tell, the run can
    res, _ = _run(layout, 200, 2.0)
    w = res.fit_warnings()
    assert any("larger than the configured noise" in x for x in w), w
    factor = float(w[0].split("as if the noise were at least ")[1].split("x")[0])
    # configured sigma^2 = 1 + 1/12 um^2; injected 4 + 1/12: the true factor is
    # sqrt(4.08 / 1.08) = 1.94; the robust re-solve drops the worst spot of most frames,
    # which lowers chi2 (observed 1.51): a lower bound, between 1.3 and the true 1.94
    assert 1.3 < factor < 1.94, factor
    assert any("needed a spot rejected" in x for x in w), w


def test_too_few_frames_no_verdict(layout):
    res, _ = _run(layout, 10, 2.0)
    assert res.fit_warnings() == []


def test_rigid_without_propagation_has_no_sigma_and_the_same_pose(layout):
    rng = np.random.default_rng(1)
    truth = compose(layout.body_nominal, np.c_[rng.normal(0, 0.3, (5, 3)), np.zeros((5, 3))])
    spots = psd.simulate_spots(layout, truth, np.arange(5) * 0.01, seed=1)
    full = psd.solve_poses(layout, spots, method="rigid")
    bare = psd.solve_poses(layout, spots, method="rigid", propagate_sigma=False)
    np.testing.assert_array_equal(full.body2antenna, bare.body2antenna)
    assert full.sigma_source == "propagated" and bare.sigma_source == "none"
    assert np.isnan(bare.sigma_mm).all() and np.isfinite(full.sigma_mm[full.status == "ok"]).all()


def test_spot_just_outside_is_not_called_a_unit_slip(layout):
    truth = compose(layout.body_nominal, [[0, 0, 0, 0, 0, 0]])
    spots = psd.simulate_spots(layout, truth, [0.0], seed=1)
    u = np.asarray(spots["u_mm"], float).copy()
    u[0] = 6.0  # 1 mm past a +-5 mm detector
    res = psd.solve_poses(layout, {**spots, "u_mm": u})
    assert res.status[0] == "bad-input"
    assert "outside its active area" in res.message[0] and "micrometres" not in res.message[0]
    um = {**spots, "u_mm": np.asarray(spots["u_mm"]) * 1e3, "v_mm": np.asarray(spots["v_mm"]) * 1e3}
    assert "micrometres written as mm?" in psd.solve_poses(layout, um).message[0]
