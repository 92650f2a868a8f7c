"""The demo job, and what it shows against Lin et al. 2022 Table 3."""

from __future__ import annotations

import numpy as np
import pytest

from antenna_metrology.twin.demo import run_demo


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    return run_demo(tmp_path_factory.mktemp("demo"), n_frames=4000, seed=3)


def test_rigid_fit_exact_on_noise_free_spots(demo):
    r = demo["table2"]["rigid"]
    assert r["translation_error_mm"] < 1e-9 and r["rotation_error_deg"] < 1e-9


def test_paper_fit_reproduces_table3_rotations(demo):
    # Lin et al. 2022 Table 3, "PSD attitude deflection results": 2.9968,
    # 1.9996, 3.9547 deg for a true (3, 2, 4) deg. The linearised fit of
    # Eq. 15-17 on the exact spots, with the body frame at the PSD centre,
    # gives the same four printed digits: the paper's deviations are the
    # small-angle linearisation, not noise.
    p = demo["table2"]["paper_helmert"]["pose"]
    np.testing.assert_allclose(
        [p["rx_deg"], p["ry_deg"], p["rz_deg"]], [2.9968, 1.9996, 3.9547], atol=0.5e-4
    )


def test_optical_chain_end_to_end_at_the_bound(demo):
    # ML on simulated 2D spots: RMS within 15 % of the Cramer-Rao bound (4000
    # frames: the RMS itself scatters by ~2 %; the bound is taken at the
    # nominal pose, the frames spread over a 2 mm sag)
    m = demo["montecarlo"]
    assert m["statuses"] == {"ok": 4000}
    for k, v in m["rms"].items():
        assert v == pytest.approx(m["crlb"][k], rel=0.15), k


def test_table2_is_ambiguous_four_exact_poses(demo):
    # docs/psd.md: on the paper's Table 2 case four poses facing the beams fit the
    # three spots exactly: the truth and (rx, ry) = (3.15, 2.26), (-6.11, 0.68),
    # (4.24, -5.23) deg (found there by a 400-start fsolve search, an independent method)
    s = demo["table2"]["solutions"]
    assert s["status"] == "ambiguous"
    got = sorted((round(p["rx_deg"], 2), round(p["ry_deg"], 2)) for p in s["poses"])
    assert got == sorted([(3.0, 2.0), (3.15, 2.26), (-6.11, 0.68), (4.24, -5.23)])
    # each reproduces the spots through the forward model to round-off (6 m beams:
    # ~1e-13 mm of round-off per mm of spot; observed 1.3e-10 um)
    assert max(s["spot_error_max_um"]) < 1e-6
    truth = s["poses"][0]
    np.testing.assert_allclose(
        [truth[k] for k in ("x_mm", "y_mm", "z_mm", "rx_deg", "ry_deg", "rz_deg")],
        [1.0, 0.5, 1.5, 3.0, 2.0, 4.0],
        atol=1e-8,  # Newton-polished roots: observed 9e-10 deg
    )


def test_paper_fit_error_measured_on_its_printed_angles(demo):
    # printed (2.9968, 1.9996, 3.9547) against (3, 2, 4) deg: the rotation between them,
    # computed here with scipy (independent of the project's frames), is 0.0453 deg
    from scipy.spatial.transform import Rotation

    h = demo["table2"]["paper_helmert"]
    p = h["pose"]
    est = Rotation.from_euler("xyz", [p["rx_deg"], p["ry_deg"], p["rz_deg"]], degrees=True)
    true = Rotation.from_euler("xyz", [3.0, 2.0, 4.0], degrees=True)
    angle = np.rad2deg((est * true.inv()).magnitude())
    assert h["rotation_error_deg"] == pytest.approx(angle, rel=1e-9)
    assert h["rotation_error_deg"] == pytest.approx(0.0453, abs=5e-5)
    # the re-orthogonalised small-angle matrix is further off (what Eq. 17 fits)
    assert h["matrix_rotation_error_deg"] > 2 * h["rotation_error_deg"]


def test_compensation_step(demo):
    rows = {r["pitch_deg"]: r for r in demo["compensation"]["rows"]}
    assert rows[90.0]["fbg"]["translation_mm"] < 0.2 * rows[90.0]["uncorrected"]["translation_mm"]


def test_encoders_step(demo):
    dual = demo["encoders"]["runs"][1]
    assert dual["run"] == "dual" and dual["backlash_mean_change_pct"] < -60
    assert demo["encoders"]["residual_rms_arcsec"]["harmonic_up"] < 5.0


def test_telescope_two_stage_correction(demo):
    tel = demo["compensation"]["telescope"]
    assert tel["fbg+psd"]["translation_mm"] < 0.1 * tel["fbg"]["translation_mm"]
