"""Beam/detector geometry of the one forward model (Layout) against closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from antenna_metrology.errors import InputError, ShapeError
from antenna_metrology.psd import Layout


def _one_beam_layout(origin, direction) -> Layout:
    """A detector at the antenna origin facing +z, one beam."""
    return Layout(
        beam_names=("b",),
        detector_names=("d",),
        origins_mm=np.array([origin], dtype=float),
        directions=np.array([direction], dtype=float) / np.linalg.norm(direction),
        mounts=np.zeros((1, 6)),
        half_size_mm=np.array([[5.0, 5.0]]),
        noise_mm=np.array([1e-3]),
        resolution_mm=np.zeros(1),
        imaging=np.zeros(1, dtype=bool),
        body_nominal=np.zeros(6),
    )


def test_table2_nominal_spots_closed_form(table2):
    # Lin et al. 2022 Table 2: beams from (+-300, -200, 6000) and (0, 200, 6000)
    # through the origin meet z = 50 at 50/6000 of their exit coordinates.
    names, uv, inside = table2.spots_on_detector("psd1", table2.body_nominal)
    assert names == ("l1", "l2", "l3") and inside.all()
    np.testing.assert_allclose(
        uv, np.array([[-300, -200], [300, -200], [0, 200]]) * 50 / 6000, atol=1e-12
    )


def test_spot_off_detector_is_not_inside(table2):
    far = table2.body_nominal + np.array([8.0, 0, 0, 0, 0, 0])
    _, uv, inside = table2.spots_on_detector("psd1", far)
    # u = (-300, 300, 0) * 50 / 6000 - 8 = -10.5, -5.5, -8 mm: all past the
    # -5 mm edge of the 10 mm detector
    np.testing.assert_allclose(uv[:, 0], np.array([-300, 300, 0]) * 50 / 6000 - 8.0, atol=1e-12)
    assert not inside.any()
    _, _, inside = table2.spots_on_detector(
        "psd1", table2.body_nominal + np.array([6.0, 0, 0, 0, 0, 0])
    )
    assert inside.tolist() == [False, True, False]  # u = -8.5, -3.5, -6 mm


def test_parallel_and_behind_are_misses():
    sd, sb = np.zeros(1, int), np.zeros(1, int)
    parallel = _one_beam_layout([0, 0, 10.0], [1.0, 0, 0])
    uv, hit, inside, _ = parallel.predict(np.zeros(6), sd, sb)
    assert not hit.any() and not inside.any() and np.isnan(uv).all()
    away = _one_beam_layout([0, 0, 10.0], [0, 0, 1.0])  # the plane is behind the origin
    uv, hit, _, _ = away.predict(np.zeros(6), sd, sb)
    assert not hit.any() and np.isnan(uv).all()
    towards = _one_beam_layout([1.0, 2.0, 10.0], [0, 0, -1.0])
    uv, hit, inside, _ = towards.predict(np.zeros(6), sd, sb)
    assert hit.all() and inside.all()
    np.testing.assert_allclose(uv[0], [1.0, 2.0], atol=1e-15)


def test_bad_names_and_shapes(table2):
    with pytest.raises(InputError, match="unknown detector 'nope'"):
        table2.spots_on_detector("nope", table2.body_nominal)
    with pytest.raises(InputError, match="unknown beam 'zz'"):
        table2.beam_index("zz")
    with pytest.raises(ShapeError, match=r"expected shape \(\.\.\., 6\)"):
        table2.predict(np.zeros(5), *table2.all_slots())


def test_to_config_round_trip(telescope):
    from antenna_metrology.config.models import PsdSection

    back = Layout.from_config(PsdSection.model_validate(telescope.to_config()))
    assert back.beam_names == telescope.beam_names
    assert back.beam_detectors == telescope.beam_detectors
    for name in ("origins_mm", "directions", "mounts", "half_size_mm", "noise_mm"):
        np.testing.assert_allclose(getattr(back, name), getattr(telescope, name), rtol=1e-15)
    np.testing.assert_array_equal(back.body_nominal, telescope.body_nominal)
