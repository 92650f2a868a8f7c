"""The PSD simulator and the spots-table conversion."""

from __future__ import annotations

import numpy as np
import pytest

from antenna_metrology.config.models import PsdSection
from antenna_metrology.errors import InputError
from antenna_metrology.frames import compose
from antenna_metrology.psd import Layout
from antenna_metrology.psd.data import spots_to_frames
from antenna_metrology.psd.simulate import simulate_spots
from antenna_metrology.psd.solve import solve_poses


def test_exact_spots_with_zero_noise(telescope):
    truth = compose(telescope.body_nominal, [0.3, 0.2, 0.1, 0.01, 0.02, 0.03])[None]
    cols = simulate_spots(telescope, truth, [0.0], noise_um=0)
    sd, sb = telescope.all_slots()
    uv, _, inside, _ = telescope.predict(truth, sd, sb)
    assert len(cols["frame"]) == inside.sum() == 12
    np.testing.assert_array_equal(np.sort(cols["u_mm"]), np.sort(uv[0][inside[0], 0]))


def test_noise_quantisation_and_dropouts(telescope):
    n = 400
    truth = np.tile(telescope.body_nominal, (n, 1))
    cols = simulate_spots(telescope, truth, np.arange(n) * 0.1, dropout_probability=0.2, seed=3)
    u = cols["u_mm"]
    lost = np.isnan(u)
    # binomial: 12 readings x 400 frames, p = 0.2; the fraction is p +- 3 sigma
    p, m = 0.2, u.size
    assert m == 12 * n
    assert abs(lost.mean() - p) < 3 * np.sqrt(p * (1 - p) / m)
    q = u[~lost] / 1e-3
    np.testing.assert_allclose(q, np.round(q), atol=1e-6)  # on the 1 um grid
    sd, sb = telescope.all_slots()
    exact = telescope.predict(truth[:1], sd, sb)[0][0]
    # multiplexed: the k-th of the frame's n beams that hit fires k/n period later
    assert np.all(np.diff(cols["t_s"][cols["frame"] == 0]) >= 0)
    fd = spots_to_frames(telescope, cols)
    resid = fd.uv_mm[:, :, 0] - exact[fd.slot_det * len(telescope.beam_names) + fd.slot_beam, 0]
    # noise and the uniform quantisation error add in variance: sigma^2 + q^2/12;
    # the sample std of m values scatters by 1/sqrt(2m) relative, allow 4 of those
    want = np.sqrt(telescope.noise_mm[0] ** 2 + telescope.resolution_mm[0] ** 2 / 12.0)
    m = np.isfinite(resid).sum()
    assert np.nanstd(resid) == pytest.approx(want, rel=4 / np.sqrt(2 * m))


def test_imaging_detectors_ids_assigned(telescope):
    psd = PsdSection.model_validate(
        {
            "body_nominal": {"z_mm": 6000.0},
            "detectors": [{"name": "cam", "mount": {"rx_deg": 180.0}, "readout": "imaging"}],
            "beams": [
                {
                    "name": f"b{i}",
                    "origin_mm": [400 * np.cos(a), 400 * np.sin(a), 0.0],
                    "through_mm": [2 * np.cos(a), 2 * np.sin(a), 6000.0],
                }
                for i, a in enumerate(np.deg2rad([90, 210, 330, 30]))
            ],
        }
    )
    lay = Layout.from_config(psd)
    truth = compose(lay.body_nominal, [[0.2, -0.1, 0.3, 0.01, 0.0, 0.02]] * 3)
    cols = simulate_spots(lay, truth, [0.0, 0.1, 0.2], noise_um=0.5, seed=2)
    assert (cols["beam"] == "").all()
    fd = spots_to_frames(lay, cols)
    assert not fd.bad.any() and fd.uv_mm.shape[1] == 4
    res = solve_poses(lay, fd)
    assert (res.status == "ok").all()
    # the solver's sigma assumes the configured 1 um noise + 1 um quantisation, an
    # upper bound on the 0.5 um simulated: 5 of them (observed: within 0.6 sigma)
    err = np.abs(res.body2antenna[:, :3] - truth[:, :3])
    assert np.all(err < 5 * res.sigma_mm), err / res.sigma_mm


def test_conversion_flags_bad_frames(telescope):
    cols = {
        "frame": np.array([0, 0, 0, 1, 1, 1, 2]),
        "t_s": np.zeros(7),
        "detector": np.array(["psd1"] * 7, dtype=object),
        "beam": np.array(["b11", "b12", "b13", "b11", "zz", "b13", ""], dtype=object),
        "u_mm": np.zeros(7),
        "v_mm": np.zeros(7),
    }
    fd = spots_to_frames(telescope, cols)
    assert fd.bad.tolist() == [False, True, True]
    assert "unknown beam 'zz'" in fd.message[1]
    assert "lateral-effect" in fd.message[2]
    cols["detector"] = np.array(["psd1"] * 6 + ["psd9"], dtype=object)
    with pytest.raises(InputError, match="row 7: detector 'psd9' is not in the configuration"):
        spots_to_frames(telescope, cols)


def test_simultaneous_lateral_effect_gives_one_centroid(telescope):
    import dataclasses

    lay = dataclasses.replace(telescope, multiplexed=False)
    cols = simulate_spots(lay, lay.body_nominal[None], [0.0], noise_um=0)
    assert len(cols["frame"]) == 4 and (cols["beam"] == "").all()  # one centroid per PSD
    fd = spots_to_frames(lay, cols)
    assert fd.bad.all()


def test_a_frame_whose_beams_all_miss_keeps_its_rows():
    # a smoke review found frames vanishing from the spots table (and then from the poses)
    # when every beam missed its detector; multiplexed firing knows which beam it fired
    import antenna_metrology as am
    from antenna_metrology import psd
    from antenna_metrology.frames import compose

    layout = psd.Layout.from_config(am.load_example("telescope-110m").psd)
    d = np.zeros((3, 6))
    d[1, 0] = 8.0  # 8 mm sideways: every spot leaves its 10 mm detector
    spots = psd.simulate_spots(layout, compose(layout.body_nominal, d), [0.0, 0.1, 0.2], seed=1)
    frame = np.asarray(spots["frame"])
    assert sorted(set(frame.tolist())) == [0, 1, 2]
    u = np.asarray(spots["u_mm"], float)
    assert np.isnan(u[frame == 1]).all() and np.isfinite(u[frame != 1]).all()
    assert (frame == 1).sum() == len(layout.beam_names)  # one NaN reading per aimed beam
    res = psd.solve_poses(layout, spots)
    assert res.frame.tolist() == [0, 1, 2]
    assert res.status.tolist() == ["ok", "underdetermined", "ok"]
    assert res.message[1] == "no spot on any detector"
