"""End to end against a forward model that shares no code with Layout.

The spots here come from a ray-plane intersection written out in this file with
scipy's rotations (not ``antenna_metrology.frames``, not ``Layout.predict``):
the beam ``p(s) = o + s d``, the detector plane through ``c`` with normal
``n`` (the detector's +z), ``s = n.(c - o) / n.d``, and the spot is
``(u, v) = (R_D^T (p - c))_xy``. The detector pose is ``detector2antenna =
body2antenna o mount``: ``R_D = R_b R_m``, ``c = t_b + R_b t_m``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from antenna_metrology.frames import POSE_FIELDS, compose
from antenna_metrology.psd import SpotFrames, crlb, solve_poses

POSE_COLUMNS = POSE_FIELDS


def _rot(pose_deg):
    """Rotation matrices of poses (..., 6), Rz Ry Rx (docs/conventions.md)."""
    p = np.asarray(pose_deg, dtype=float)
    return Rotation.from_euler("xyz", p.reshape(-1, 6)[:, 3:], degrees=True).as_matrix()


def ray_plane_spots(layout, body2antenna):
    """Independent spots of every (detector, beam) pair at poses (F, 6).

    Returns uv (F, D, B, 2) and on_detector (F, D, B): the plane lies ahead of
    the beam origin, the beam arrives on the front face (n.d < 0) and the spot
    is inside the active rectangle.
    """
    poses = np.atleast_2d(body2antenna)
    r_b = _rot(poses)  # (F, 3, 3)
    t_b = poses[:, :3]
    r_m = _rot(layout.mounts)  # (D, 3, 3)
    t_m = layout.mounts[:, :3]
    n_f, n_d, n_b = len(poses), len(layout.detector_names), len(layout.beam_names)
    uv = np.full((n_f, n_d, n_b, 2), np.nan)
    on = np.zeros((n_f, n_d, n_b), dtype=bool)
    for f in range(n_f):
        for d in range(n_d):
            r_d = r_b[f] @ r_m[d]
            c = t_b[f] + r_b[f] @ t_m[d]
            n = r_d[:, 2]
            for b in range(n_b):
                o, v = layout.origins_mm[b], layout.directions[b]
                nd = float(n @ v)
                if abs(nd) < 1e-9:
                    continue
                s = float(n @ (c - o)) / nd
                if s <= 0:
                    continue
                local = r_d.T @ (o + s * v - c)
                uv[f, d, b] = local[:2]
                on[f, d, b] = nd < 0 and np.all(np.abs(local[:2]) <= layout.half_size_mm[d])
    return uv, on


def _frames(layout, uv, on, t_s):
    """Spots-table columns of the observed spots, then SpotFrames."""
    f, d, b = np.nonzero(on)
    cols = {
        "frame": f,
        "t_s": np.asarray(t_s)[f],
        "detector": np.array([layout.detector_names[i] for i in d], dtype=object),
        "beam": np.array([layout.beam_names[i] for i in b], dtype=object),
        "u_mm": uv[f, d, b, 0],
        "v_mm": uv[f, d, b, 1],
    }
    return SpotFrames.from_columns(layout, cols)


def _truth(layout, rng, n):
    delta = np.column_stack([rng.uniform(-1, 1, (n, 3)), rng.uniform(-0.02, 0.02, (n, 3))])
    return compose(layout.body_nominal, delta)


def test_layout_predict_agrees_with_independent_ray_plane(telescope, rng):
    truth = _truth(telescope, rng, 5)
    uv_ref, on_ref = ray_plane_spots(telescope, truth)
    sd, sb = telescope.all_slots()  # detector-major: slot d * B + b
    uv, _, inside, _ = telescope.predict(truth, sd, sb)
    n_d, n_b = len(telescope.detector_names), len(telescope.beam_names)
    uv = uv.reshape(len(truth), n_d, n_b, 2)
    assert np.array_equal(inside.reshape(on_ref.shape), on_ref)
    # both are exact; round-off of 6 m beams is ~1e-16 * 6000 mm per operation
    np.testing.assert_allclose(uv[on_ref], uv_ref[on_ref], rtol=0, atol=1e-9)
    assert on_ref.sum() == 12 * len(truth)  # each detector sees its own three beams


def test_noise_free_spots_give_the_pose(telescope, rng):
    truth = _truth(telescope, rng, 20)
    uv, on = ray_plane_spots(telescope, truth)
    res = solve_poses(telescope, _frames(telescope, uv, on, np.arange(20) * 0.1))
    assert (res.status == "ok").all()
    np.testing.assert_array_equal(res.frame, np.arange(20))
    err = res.body2antenna - truth
    # Exact spots: the rigid start is exact and the LM step that follows stops at a
    # Newton decrement < 1e-8, i.e. within 1e-4 of a sigma of the minimum; what is
    # left is round-off of the spots (~1e-12 mm) amplified by the geometry
    # (observed: 2e-10 sigma, 9e-13 mm).
    sigma = np.hstack([res.sigma_mm, res.sigma_deg])
    assert np.all(np.abs(err) <= 1e-4 * sigma), np.abs(err / sigma).max()
    assert np.abs(err[:, :3]).max() < 1e-9


def test_noisy_spots_within_the_cramer_rao_bound(telescope, rng):
    n = 300
    truth = _truth(telescope, rng, n)
    uv, on = ray_plane_spots(telescope, truth)
    # Gaussian noise of exactly the variance the solver assumes (noise plus the
    # q^2/12 of the 1 um resolution), so the bound is the right yardstick
    s_eff = np.sqrt(telescope.noise_mm**2 + telescope.resolution_mm**2 / 12.0)
    noisy = uv + rng.normal(size=uv.shape) * s_eff[None, :, None, None]
    res = solve_poses(telescope, _frames(telescope, noisy, on, np.arange(n) * 0.1))
    assert (res.status == "ok").all()
    err = res.body2antenna - truth
    bound = crlb(telescope, truth)
    z = err / bound.sigma
    # 1800 normalised errors: P(|z| > 5) = 5.7e-7 each, 1e-3 for the lot
    assert np.abs(z).max() < 5.0
    # RMS of n = 300 unit normals per DOF: 1 +- 1/sqrt(2n) = +-0.041; 4 of those
    # (observed with another seed: 0.90-1.03, largest |z| 3.2)
    np.testing.assert_allclose(np.sqrt(np.mean(z**2, axis=0)), 1.0, atol=4 / np.sqrt(2 * n))
    # and the reported sigma is the bound at the solution (the same Fisher matrix)
    np.testing.assert_allclose(np.hstack([res.sigma_mm, res.sigma_deg]), bound.sigma, rtol=1e-3)


def test_table2_exact_spots_give_the_pose(table2):
    # Lin et al. 2022 Table 2 displacement; started at the truth (the set-up is
    # genuinely ambiguous: docs/psd.md), the exact solution is the truth
    truth = compose(table2.body_nominal, [1.0, 0.5, 1.5, 3.0, 2.0, 4.0])[None]
    uv, on = ray_plane_spots(table2, truth)
    assert on.all()
    for method in ("ml", "rigid"):
        res = solve_poses(table2, _frames(table2, uv, on, [0.0]), method=method, start=truth[0])
        np.testing.assert_allclose(res.body2antenna, truth, atol=1e-8)
