"""The closed loop in the twin (FBG forward model -> iFEM -> hexapod)."""

from __future__ import annotations

import tomllib

import pytest

from antenna_metrology.config import example_text, parse_config
from antenna_metrology.errors import ConfigError
from antenna_metrology.twin.closed_loop import closed_loop


@pytest.fixture(scope="module")
def lab():
    return parse_config(tomllib.loads(example_text("seed-lab-compensation")))


def test_noise_free_correction_removes_most_of_the_sag(lab):
    res = closed_loop(lab, [0.0, 45.0, 90.0])
    rows = {r["pitch_deg"]: r for r in res["rows"]}
    assert rows[0.0]["fbg"]["translation_mm"] == pytest.approx(0.0, abs=1e-9)
    for p in (45.0, 90.0):
        u, f = rows[p]["uncorrected"], rows[p]["fbg"]
        assert u["translation_mm"] > 0.1
        # what is left is the iFEM's model error (0.24 % of the end shifts) and
        # the linear strain model: < 1 % of the sag, a few arcsec
        assert f["translation_mm"] < 0.01 * u["translation_mm"]
        assert f["rotation_arcsec"] < 0.01 * u["rotation_arcsec"]
        assert f["in_range"]


def test_noisy_correction_bounded_by_measurement_noise(lab):
    res = closed_loop(lab, [60.0], noise=True, repeats=30)
    f = res["rows"][0]["fbg"]
    assert 0.001 < f["translation_mm"] < 0.05  # 1 pm noise: some micrometres
    assert res["repeats"] == 30


def test_needs_both_sections():
    psd_only = parse_config(tomllib.loads(example_text("seed-psd-table2")))
    with pytest.raises(ConfigError, match=r"\[fbg\] and \[hexapod\]"):
        closed_loop(psd_only, [0.0])


def test_fbg_then_psd_reaches_the_psd_accuracy():
    # telescope scale: a 40 mm sag at 90 deg is far outside the PSDs' +-5 mm, the
    # FBG correction leaves a few tenths of a mm, the PSDs then see that and the
    # hexapod trims it to the PSD's own noise (CRLB: 0.3 / 0.3 / 4.5 um, 2.2")
    cfg = parse_config(tomllib.loads(example_text("telescope-110m")))
    res = closed_loop(cfg, [90.0], noise=True, repeats=10)
    row = res["rows"][0]
    assert row["psd"]["translation_mm"] is None  # PSD alone cannot see the sag
    assert row["fbg"]["translation_mm"] > 0.1
    assert row["fbg+psd"]["translation_mm"] < 0.015
    assert row["fbg+psd"]["rotation_arcsec"] < 8.0
