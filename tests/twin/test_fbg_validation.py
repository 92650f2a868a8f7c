"""The FBG chain against its forward model (twin/fbg_validation.py, docs/fbg.md)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import stats

from antenna_metrology import fbg as F
from antenna_metrology.frames import POSE_FIELDS
from antenna_metrology.twin.fbg_validation import (
    PAPER_TABLE2,
    monte_carlo,
    noise_free,
    paper_table2,
    seed_fbg,
    wrong_temperature,
)


@pytest.fixture(scope="module")
def fbg():
    return seed_fbg(redundant=False)  # the paper's Table 1 layout (six per leg)


def test_noise_free_within_one_percent(fbg):
    nf = noise_free(fbg, (30, 60, 90))
    # with the self-weight term: surface-shear modelling only (0.24 % documented)
    assert nf.with_self_weight.relative_to_largest < 0.01
    # without it the legs' own weight breaks the end-load model (2.45 % documented)
    assert nf.end_load_model.relative_to_largest > 0.01
    assert nf.largest_end_shift_mm == pytest.approx(
        np.abs(F.solve_structure(F.StructureModel.from_config(fbg), [90.0]).end_shift_mm).max(),
        rel=1e-12,
    )
    doc = json.loads(json.dumps(nf.as_dict(), allow_nan=False))
    assert doc["pitch_deg"] == [30.0, 60.0, 90.0]
    assert set(doc["with_self_weight"]["max_displacement_error"]) == set(POSE_FIELDS)


def test_monte_carlo_spread_is_the_linear_noise_propagation(fbg):
    """The wavelength and thermometer noise through the linear chain predicts
    the spread: wavelength -> strain (Eq. 19) -> end nodes (Eq. 8-15) is linear,
    the Eq. 18 mean exactly so, the rigid pose to first order. The sample
    variance s^2 of N draws (population form, ddof 0) has N s^2 / sigma^2 ~
    chi^2(N - 1); the band is that distribution's two-sided quantiles at a
    family-wise 1e-3 (Bonferroni over the 9 checked spreads): for N = 200 about
    +-20 % on sigma. The sample mean minus the noise-free bias (the model error
    the noise rides on) is within the normal quantile of sigma / sqrt(N).
    Observed: spreads at 0.89-1.02 sigma, means within 1.5 sigma / sqrt(N)."""
    n, pitch = 200, 45.0
    noise_pm, noise_k = 1.0, 0.1
    mc = monte_carlo(
        fbg, (pitch,), wavelength_noise_pm=noise_pm, temperature_noise_k=noise_k, repeats=n
    )
    row = mc.at(pitch)
    sensors, model = F.SensorModel.from_config(fbg), F.PlatformModel.from_config(fbg)
    pred = F.propagate_noise(
        sensors, model, wavelength_noise_pm=noise_pm, temperature_noise_k=noise_k
    )
    alpha = 1e-3 / 9
    lo = np.sqrt(stats.chi2.ppf(alpha / 2, n - 1) / n)
    hi = np.sqrt(stats.chi2.ppf(1 - alpha / 2, n - 1) / n)
    z = stats.norm.ppf(1 - alpha / 2)
    ratio_shift = row.mean_end_shift_error_std_mm / pred.mean_end_shift_sigma_mm
    ratio_pose = np.array([row.displacement_error_std[k] for k in POSE_FIELDS]) / (
        pred.platform_displacement_sigma
    )
    assert np.all((lo <= ratio_shift) & (ratio_shift <= hi)), (lo, ratio_shift, hi)
    assert np.all((lo <= ratio_pose) & (ratio_pose <= hi)), (lo, ratio_pose, hi)
    # the noise-free bias: exact strains through the same solve
    structure = F.StructureModel.from_config(fbg)
    truth = F.solve_structure(structure, [pitch])
    nf = F.solve_platform(model, truth.strain, model.gravity_change([pitch]))
    bias = nf.mean_end_shift_mm[0] - truth.mean_end_shift_mm[0]
    assert np.all(
        np.abs(row.mean_end_shift_error_mean_mm - bias)
        <= z * pred.mean_end_shift_sigma_mm / np.sqrt(n)
    )
    # 1 pm on a 1530-1560 nm grating is 1e-3 / (1550 * 0.78) = 0.83 microstrain
    lam0 = np.array([s.wavelength_ref_nm for s in sensors.strain])
    np.testing.assert_allclose(
        np.sqrt(np.diag(pred.strain_covariance) - (sensors.strain_per_k * noise_k) ** 2),
        noise_pm * 1e-3 / (lam0 * (1 - sensors.photoelastic_pe)),
        rtol=1e-12,
    )


def test_wrong_temperature(fbg):
    wt = wrong_temperature(fbg)
    # a 1 K error reads as -(xi + p_e alpha_f) / (1 - p_e) on every strain (the bonded
    # grating, sensors module): -8.74 microstrain
    fib = fbg.fibre
    per_k = (fib.thermo_optic_per_k + fib.photoelastic_pe * fib.thermal_expansion_per_k) / (
        1 - fib.photoelastic_pe
    )
    assert wt.strain_error_per_k_microstrain == pytest.approx(per_k * 1e6, rel=1e-12)
    # on all legs the legs seem shorter: the platform sinks, by the axial strain
    # times the legs' height (the end-load axial mode), with no tilt
    assert wt.all_legs.mean_end_shift_mm[2] < 0
    height = np.mean(
        [leg.end_mm[2] - leg.base_mm[2] for leg in F.PlatformModel.from_config(fbg).legs]
    )
    assert wt.all_legs.mean_end_shift_mm[2] == pytest.approx(-per_k * height, rel=0.01)
    assert max(abs(wt.all_legs.platform_displacement[k]) for k in ("rx_deg", "ry_deg")) < 1e-9
    # one leg only: a tilt
    assert abs(wt.leg1_only.platform_displacement["rx_deg"]) > 1e-4
    json.dumps(wt.as_dict(), allow_nan=False)


def test_paper_table2_layout_labels_are_singular(fbg):
    t2 = paper_table2(fbg)
    assert max(t2.table1_placement.condition) < 10
    assert min(t2.table2_labels.condition) > 1e10  # (0, 45) at both stations: singular
    # the Table 2 strains through Table 1's layout: the documented mean shift
    np.testing.assert_allclose(
        t2.table1_placement.mean_end_shift_mm, [-0.75, -1.59, -0.07], atol=0.01
    )
    assert PAPER_TABLE2.shape == (6, 4)
    doc = t2.as_dict()
    assert doc["paper_table3_ifem_30deg_mm"] == [0.03, -0.59, 0.0]
