"""Beam/detector geometry (antenna_metrology.psd.geometry) against closed forms."""

from __future__ import annotations

import tomllib

import numpy as np

from antenna_metrology.config import example_text, parse_config
from antenna_metrology.frames import transform_points
from antenna_metrology.psd.geometry import intersect_lines_with_plane, spots_on_detector


def test_line_meets_tilted_plane(rng):
    # plane through c with normal n: the intersection satisfies n.(p - c) = 0
    # and lies on the line; its local z is 0.
    poses = np.column_stack(
        [rng.normal(scale=10, size=(100, 3)), rng.uniform(-20, 20, size=(100, 3))]
    )
    o = rng.normal(scale=5, size=(100, 3)) + np.array([0, 0, 1000.0])
    d = np.array([0.0, 0.0, -1.0]) + rng.normal(scale=0.05, size=(100, 3))
    p, uv, hit = intersect_lines_with_plane(o, d, poses)
    assert hit.all()
    back = transform_points(poses, np.concatenate([uv, np.zeros((100, 1))], -1)[:, None])[:, 0]
    np.testing.assert_allclose(back, p, atol=1e-9)
    cross = np.cross(p - o, d)
    np.testing.assert_allclose(cross, 0, atol=1e-9)


def test_parallel_and_behind_are_misses():
    plane = np.zeros(6)
    _, uv, hit = intersect_lines_with_plane([0, 0, 10.0], [1.0, 0, 0], plane)
    assert not hit and np.isnan(uv).all()
    _, _, hit = intersect_lines_with_plane([0, 0, 10.0], [0, 0, 1.0], plane)  # points away
    assert not hit


def test_table2_nominal_spots_closed_form():
    # Lin et al. 2022 Table 2: beams from (+-300, -200, 6000) and (0, 200, 6000)
    # through the origin meet z = 50 at 50/6000 of their exit coordinates.
    psd = parse_config(tomllib.loads(example_text("seed-psd-table2"))).psd
    names, uv, inside = spots_on_detector(psd, "psd1", psd.body_nominal.as_array())
    assert names == ["l1", "l2", "l3"] and inside.all()
    np.testing.assert_allclose(
        uv, np.array([[-300, -200], [300, -200], [0, 200]]) * 50 / 6000, atol=1e-12
    )


def test_spot_off_detector_is_not_inside():
    psd = parse_config(tomllib.loads(example_text("seed-psd-table2"))).psd
    far = psd.body_nominal.as_array() + np.array([8.0, 0, 0, 0, 0, 0])
    _, uv, inside = spots_on_detector(psd, "psd1", far)
    assert not inside[1]  # l2 lands at u = 2.5 - 8 = -5.5 mm, off the 10 mm detector
    np.testing.assert_allclose(uv[1, 0], 2.5 - 8.0, atol=1e-12)
