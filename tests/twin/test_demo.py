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


def test_round_trip(demo):
    assert demo["roundtrip"] == {**demo["roundtrip"], "rows": 3, "identical": True}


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
