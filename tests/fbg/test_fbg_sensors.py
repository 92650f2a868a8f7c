"""Wavelength to strain (Zhao et al. Eq. 16, 19): the compiled sensor model and statuses."""

from __future__ import annotations

import numpy as np
import pytest

from antenna_metrology import fbg as F
from antenna_metrology.errors import InputError, ShapeError


def test_sensor_model_compiles_the_section(section, sensors):
    assert sensors.strain_names == tuple(s.name for s in section.sensors)
    assert sensors.photoelastic_pe == section.fibre.photoelastic_pe
    assert sensors.thermo_optic_per_k == section.fibre.thermo_optic_per_k
    assert sensors.channel("leg2-c").wavelength_ref_nm == 1540.0
    assert {t.name: t.kind for t in sensors.temperature} == {
        t.name: t.kind for t in section.temperature_sensors
    }
    with pytest.raises(InputError, match="nope"):
        sensors.channel("nope")


def test_wavelength_conversion_round_trip_and_statuses(sensors):
    s = sensors.strain[0]
    lam0 = s.wavelength_ref_nm
    k = 1 - sensors.photoelastic_pe
    thermal = sensors.bonded_thermal_per_k
    eps_true, d_t = 100e-6, 2.0
    lam = lam0 * (1 + k * eps_true + thermal * d_t)
    t = np.arange(6.0)
    # ok, lost, out of band (5 nm > the 2 nm half band), implausible (micrometres),
    # ok, and a sample after the last thermometer reading (never extrapolated)
    assert s.band_nm[1] < lam0 + 5.0
    wl = np.array([lam, np.nan, lam0 + 5.0, lam0 * 1e-3, lam, lam])
    temps = {
        s.temperature_sensor: (
            np.array([0.0, 1.0, 2.0, 3.0, 4.0]),
            np.full(5, sensors.reference_temperature_c + d_t),
        )
    }
    res = F.strains_from_wavelengths(sensors, t, [s.name] * 6, wl, temperatures=temps)
    assert res.status.tolist() == [
        "ok",
        "lost",
        "out-of-band",
        "implausible",
        "ok",
        "no-temperature",
    ]
    assert any("micrometres" in n for n in res.notes)
    assert res.strain[0] == pytest.approx(eps_true, rel=1e-9)
    assert np.isnan(res.strain[1:4]).all() and np.isnan(res.strain[5])
    assert res.status_counts() == {
        "implausible": 1,
        "lost": 1,
        "no-temperature": 1,
        "ok": 2,
        "out-of-band": 1,
    }
    tab = res.strain_table()
    assert tab["sensor"].tolist() == [s.name] * 6 and tab["status"][0] == "ok"
    np.testing.assert_allclose(tab["delta_t_k"][0], d_t)
    # the paper's compensation removes the fibre's whole expansion (Eq. 16), the
    # bonded grating only p_e alpha_f of it: alpha_f dT lower
    paper = F.strains_from_wavelengths(
        sensors, t[:1], [s.name], wl[:1], temperatures=temps, model="paper"
    )
    diff = eps_true - paper.strain[0]
    assert diff == pytest.approx(sensors.fibre_expansion_per_k * d_t, rel=1e-9)


def test_reference_first_sample(sensors):
    s = sensors.strain[1]
    lam = np.array([1535.1, 1535.1 * (1 + (1 - sensors.photoelastic_pe) * 50e-6)])
    temps = {s.temperature_sensor: (np.array([0.0, 1.0]), np.array([25.0, 25.0]))}
    res = F.strains_from_wavelengths(
        sensors, [0.0, 1.0], [s.name] * 2, lam, temperatures=temps, reference="first"
    )
    # the first good sample is the reference, its temperature the reference temperature
    np.testing.assert_allclose(res.strain, [0.0, 50e-6], rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(res.delta_t_k, [0.0, 0.0])


def test_wavelength_nm_inverts_the_conversion(sensors):
    eps = np.linspace(-100e-6, 100e-6, len(sensors.strain))
    lam = sensors.wavelength_nm(eps)
    names = list(sensors.strain_names)
    res = F.strains_from_wavelengths(sensors, np.zeros(len(names)), names, lam)
    # no thermometer rows: every sensor with a temperature sensor says so
    assert set(res.status.tolist()) == {"no-temperature"}
    res = F.strains_from_wavelengths(
        sensors,
        np.zeros(len(names)),
        names,
        lam,
        temperatures={t.name: (np.array([0.0]), np.array([20.0])) for t in sensors.temperature},
    )
    np.testing.assert_allclose(res.strain, eps, rtol=1e-9, atol=1e-15)
    with pytest.raises(ShapeError, match=r"\(\.\.\., 24\)"):
        sensors.wavelength_nm(np.zeros(3))


def test_strain_per_k_is_the_bonded_thermal_ratio(sensors):
    # Eq. 19 with dlambda/lambda0 = (xi + p_e alpha_f) dT: a 1 K error reads as
    # (xi + p_e alpha_f) / (1 - p_e); the p_e alpha_f term is 0.155 microstrain/K
    pe, af = sensors.photoelastic_pe, sensors.fibre_expansion_per_k
    expected = (sensors.thermo_optic_per_k + pe * af) / (1 - pe)
    assert sensors.strain_per_k == pytest.approx(expected, rel=1e-15)
    assert expected * 1e6 == pytest.approx((6.7 + 0.22 * 0.55) / 0.78, rel=1e-12)
    assert pe * af / (1 - pe) * 1e6 == pytest.approx(0.155, abs=1e-3)


def test_bad_inputs(sensors):
    with pytest.raises(InputError, match="not in the configuration"):
        F.strains_from_wavelengths(sensors, [0.0], ["nope"], [1550.0])
    with pytest.raises(ShapeError, match="wavelength_nm"):
        F.strains_from_wavelengths(sensors, [0.0, 1.0], ["leg1-a"] * 2, [1530.0])
    with pytest.raises(InputError, match="reference"):
        F.strains_from_wavelengths(sensors, [0.0], ["leg1-a"], [1530.0], reference="last")
    with pytest.raises(InputError, match="thermometer"):
        F.strains_from_wavelengths(sensors, [0.0], ["leg1-t"], [1530.0])


def test_temperature_histories_and_interpolation():
    h = F.temperature_histories([0.0, 0.0, 2.0], ["a", "b", "a"], [20.0, 5.0, 22.0])
    assert list(h) == ["a", "b"]
    out = F.temperature_of(np.array([-1.0, 1.0, 3.0]), *h["a"])
    np.testing.assert_allclose(out[1], 21.0)
    assert np.isnan(out[[0, 2]]).all()  # never extrapolated
