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
    assert 0.17 < lost.mean() < 0.23  # 4800 readings: 0.2 +- 0.017 at 3 sigma
    q = u[~lost] / 1e-3
    np.testing.assert_allclose(q, np.round(q), atol=1e-6)  # on the 1 um grid
    sd, sb = telescope.all_slots()
    exact = telescope.predict(truth[:1], sd, sb)[0][0]
    # multiplexed: the k-th of a detector's 12 candidate beams fires k/12 period later
    assert np.all(np.diff(cols["t_s"][cols["frame"] == 0]) >= 0)
    fd = spots_to_frames(telescope, cols)
    resid = fd.uv_mm[:, :, 0] - exact[fd.slot_det * 12 + fd.slot_beam, 0]
    assert np.nanstd(resid) == pytest.approx(np.sqrt(1e-6 + 1e-6 / 12), rel=0.05)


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
    res = solve_poses(lay, fd.slot_det, fd.slot_beam, fd.uv_mm)
    assert (res.status == "ok").all()
    np.testing.assert_allclose(res.body2antenna[:, :2], truth[:, :2], atol=0.01)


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
