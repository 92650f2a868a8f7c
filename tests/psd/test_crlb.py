"""The Cramer-Rao bound against closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from antenna_metrology.config.models import PsdSection
from antenna_metrology.psd import Layout
from antenna_metrology.psd.crlb import crlb


def _normal_beams_layout(n_beams=4):
    # beams exactly along -z onto a detector facing +z: a body shift (dx, dy)
    # moves every spot by (-dx, -dy); z is invisible.
    beams = [
        {"name": f"b{i}", "origin_mm": [x, y, 1000.0], "direction": [0, 0, -1.0]}
        for i, (x, y) in enumerate([(1, 1), (-1, 1), (-1, -1), (1, -1)][:n_beams])
    ]
    psd = PsdSection.model_validate(
        {"detectors": [{"name": "d", "noise_um": 2.0, "resolution_um": 0.0}], "beams": beams}
    )
    return Layout.from_config(psd)


def test_translation_bound_is_sigma_over_sqrt_n():
    lay = _normal_beams_layout()
    b = crlb(lay, np.zeros(6), fixed=["z_mm", "rx_deg", "ry_deg"])
    np.testing.assert_allclose(b.sigma[:2], 2e-3 / np.sqrt(4), rtol=1e-12)
    # rz from four spots at radius sqrt(2) mm: sigma / sqrt(sum r^2) rad
    np.testing.assert_allclose(b.sigma[5], np.rad2deg(2e-3 / np.sqrt(4 * 2.0)), rtol=1e-12)


def test_unobservable_dof_is_infinite():
    lay = _normal_beams_layout()
    b = crlb(lay, np.zeros(6))
    assert np.isinf(b.sigma[2]) and np.isinf(b.condition)


def test_prior_bounds_unobservable_dof():
    lay = _normal_beams_layout()
    b = crlb(lay, np.zeros(6), prior_sigma=[np.inf, np.inf, 0.5, 0.1, 0.1, np.inf])
    assert b.sigma[2] == pytest.approx(0.5, rel=1e-9)


def test_batched(telescope):
    poses = np.tile(telescope.body_nominal, (5, 1))
    poses[:, 0] += np.linspace(-1, 1, 5)
    b = crlb(telescope, poses, noise_um=1.0)
    assert b.sigma.shape == (5, 6) and b.n_spots.tolist() == [12] * 5
    one = crlb(telescope, poses[2], noise_um=1.0)
    np.testing.assert_allclose(b.sigma[2], one.sigma)
