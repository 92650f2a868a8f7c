"""FBG chain: sensors, strain maps, the forward model, the platform solve and faults."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from antenna_metrology.errors import InputError
from antenna_metrology.fbg.forward import gravity_vector, solve_structure
from antenna_metrology.fbg.model import PlatformModel, surface_row
from antenna_metrology.fbg.placement import propose, report
from antenna_metrology.fbg.sensors import strains_from_wavelengths
from antenna_metrology.fbg.solve import solve_platform
from antenna_metrology.twin.fbg_validation import (
    monte_carlo,
    noise_free,
    paper_table2,
    seed_fbg,
    wrong_temperature,
)


@pytest.fixture(scope="module")
def fbg():
    return seed_fbg()


@pytest.fixture(scope="module")
def model(fbg):
    return PlatformModel.from_config(fbg)


def test_surface_row_special_cases():
    # axial sensor on top (theta 90 deg): axial strain plus R * e2 (bending about y)
    np.testing.assert_allclose(surface_row(90.0, 0.0, 10.0, 0.3), [1, 10, 0, 0, 0, 0], atol=1e-12)
    # a 45 deg sensor at theta 0: (1 - nu)/2 of the axial terms, half the shear and torsion
    np.testing.assert_allclose(
        surface_row(0.0, 45.0, 10.0, 0.3), [0.35, 0, 3.5, 0.5, 0, 5.0], atol=1e-12
    )


def test_forward_model_cantilever_closed_form():
    # one leg along z from the origin, tip load only (no platform stiffness
    # problem: a single leg, the platform node is its end): the exact surface
    # strain at the root fibre is M c / (E I) with M = P L
    from antenna_metrology.config.models import FbgSection

    fbg = FbgSection.model_validate(
        {
            "material": {"youngs_modulus_mpa": 73000.0, "poisson_ratio": 0.3, "density_kg_m3": 1.0},
            "twin": {"payload_mass_kg": 10.0, "elevation_axis": [1.0, 0.0, 0.0]},
            "legs": [
                {
                    "name": "a",
                    "base_mm": [0, 0, 0],
                    "end_mm": [0, 0, 1000.0],
                    "y_axis": [1.0, 0.0, 0.0],
                    "radius_mm": 10.0,
                }
            ],
            "sensors": [
                {
                    "name": "s",
                    "leg": "a",
                    "x_frac": 0.25,
                    "theta_deg": 90.0,
                    "beta_deg": 0.0,
                    "wavelength_ref_nm": 1550.0,
                }
            ],
        }
    )
    truth = solve_structure(fbg, [90.0], self_weight=False)
    p = 10.0 * 9.80665  # N, along -y at pitch 90 deg
    inertia = np.pi * 10.0**4 / 4
    tip = p * 1000.0**3 / (3 * 73000.0 * inertia)
    np.testing.assert_allclose(truth.end_displacement[0, 0, 1], -tip, rtol=1e-9)
    # at x = 250 mm the moment is P (L - x) (theta 90 deg: the fibre in tension);
    # strains are relative to pitch 0, where the same load compressed the leg
    # axially by P / (E A)
    bending = p * 750.0 * 10.0 / (73000.0 * inertia)
    axial_at_reference = -p / (73000.0 * np.pi * 10.0**2)
    assert truth.strain[0, 0] == pytest.approx(bending - axial_at_reference, rel=1e-9)


def test_noise_free_within_one_percent(fbg):
    nf = noise_free(fbg, (30, 60, 90))
    assert nf["with self-weight term"]["relative_to_largest"] < 0.01
    # without the self-weight term the legs' own weight breaks the end-load model
    assert nf["end-load model"]["relative_to_largest"] > 0.01


def test_station_form_agrees_without_self_weight(fbg):
    # Eq. 8 alone at each station needs six independent sensors there: three
    # axial (theta 0, 120, 240) and three at 45 deg (theta 60, 180, 300) at L/5
    # and 4L/5 on every leg; no load assumption, end-loaded legs
    sensors = []
    for leg in fbg.legs:
        for xf in (0.2, 0.8):
            for k, th in enumerate((0, 60, 120, 180, 240, 300)):
                sensors.append(
                    fbg.sensors[0].model_copy(
                        update={
                            "name": f"{leg.name}-{xf}-{th}",
                            "leg": leg.name,
                            "x_frac": xf,
                            "theta_deg": float(th),
                            "beta_deg": 45.0 if k % 2 else 0.0,
                        }
                    )
                )
    f2 = fbg.model_copy(update={"sensors": sensors})
    truth = solve_structure(f2, [45.0], self_weight=False)
    largest = np.abs(truth.end_displacement[..., :3]).max()
    for form in ("station", "end-load"):
        model = PlatformModel.from_config(f2, form)
        assert all(leg.condition() < 100 for leg in model.legs)
        r = solve_platform(model, truth.strain)
        err = np.abs(r.end_displacement[..., :3] - truth.end_displacement[..., :3]).max()
        assert err / largest < 0.005, form


def test_broken_sensor_resolved_or_unobservable(model):
    eps = np.random.default_rng(0).normal(size=(3, 24)) * 1e-5
    eps[1, 0] = np.nan  # one sensor of leg 1 lost: 5 left < 6 parameters
    eps[2, 6:8] = np.nan
    r = solve_platform(model, eps)
    assert r.status.tolist() == ["ok", "unobservable", "unobservable"]
    assert r.leg_status[1].tolist() == ["unobservable", "ok", "ok", "ok"]
    assert np.isnan(r.pose[1]).all() and np.isnan(r.mean_shift_mm[1]).all()


def test_redundant_leg_survives_a_broken_sensor(fbg):
    # seven sensors on leg 1: losing one keeps it observable ("degraded")
    extra = fbg.sensors[0].model_copy(
        update={"name": "leg1-g", "theta_deg": 60.0, "beta_deg": -45.0, "x_frac": 0.5}
    )
    f2 = fbg.model_copy(update={"sensors": [*fbg.sensors, extra]})
    model = PlatformModel.from_config(f2)
    truth = solve_structure(f2, [60.0], self_weight=False)
    eps = np.repeat(truth.strain, 2, axis=0)
    eps[1, model.sensor_names.index("leg1-d")] = np.nan
    r = solve_platform(model, eps)
    assert r.status.tolist() == ["ok", "ok"] and r.leg_status[1, 0] == "degraded"
    np.testing.assert_allclose(
        r.end_displacement[1, 0, :3],
        truth.end_displacement[0, 0, :3],
        atol=0.01 * np.abs(truth.end_displacement).max(),
    )


def test_wavelength_conversion_round_trip_and_statuses(fbg):
    s = fbg.sensors[0]
    lam0 = s.wavelength_ref_nm
    k = 1 - fbg.fibre.photoelastic_pe
    xi = fbg.fibre.thermo_optic_per_k
    eps_true, d_t = 100e-6, 2.0
    lam = lam0 * (1 + k * eps_true + xi * d_t)
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    wl = np.array([lam, np.nan, lam0 + 5.0, lam + 0.6, lam])  # ok, lost, band, jump, no-temp
    temps = {
        "leg1-t": (np.array([0.0, 1.0, 2.0, 3.0]), np.full(4, fbg.reference_temperature_c + d_t))
    }
    res = strains_from_wavelengths(fbg, t, [s.name] * 5, wl, temperatures=temps)
    assert res.status.tolist() == ["ok", "lost", "out-of-band", "jump", "no-temperature"]
    assert res.strain[0] == pytest.approx(eps_true, rel=1e-9)
    assert np.isnan(res.strain[1:]).all()
    # the paper's compensation removes the fibre's expansion too (Eq. 16):
    paper = strains_from_wavelengths(
        fbg, t[:1], [s.name], wl[:1], temperatures=temps, model="paper"
    )
    diff = eps_true - paper.strain[0]
    assert diff == pytest.approx(fbg.fibre.thermal_expansion_per_k * d_t / k, rel=1e-9)
    with pytest.raises(InputError, match="not in the configuration"):
        strains_from_wavelengths(fbg, [0.0], ["nope"], [1550.0])


def test_placement(model):
    leg = model.legs[0]
    assert not report(leg).singular and report(leg).condition < 10  # Table 1: well conditioned
    axial_only = replace(leg, beta_deg=np.zeros(6), _ops={})
    assert report(axial_only).singular  # the paper's own counter-example
    assert propose(leg).condition <= report(leg).condition


def test_monte_carlo_and_temperature(fbg):
    mc = monte_carlo(fbg, (45,), repeats=200)
    v = mc["per_pitch"][45.0]
    # 1 pm ~ 0.83 microstrain against ~160 microstrain peaks: micrometre shifts
    assert max(v["shift_error_std_mm"]) < 0.03
    assert max(abs(m) for m in v["shift_error_mean_mm"]) < 0.01
    wt = wrong_temperature(fbg)
    # a 1 K error reads as -8.6 microstrain everywhere: the legs seem shorter
    assert wt["strain_error_per_k_microstrain"] == pytest.approx(8.59, abs=0.01)
    assert wt["all legs"]["mean_shift_mm"][2] < 0


def test_paper_table2_layout_labels_are_singular(fbg):
    t2 = paper_table2(fbg)
    assert max(t2["table1 placement"]["condition"]) < 10
    assert min(t2["table2 labels"]["condition"]) > 1e10  # (0, 45) at both stations: singular


def test_gravity_vector():
    np.testing.assert_allclose(gravity_vector(0, (1, 0, 0), 9.8), [0, 0, -9.8], atol=1e-12)
    np.testing.assert_allclose(gravity_vector(90, (1, 0, 0), 9.8), [0, -9.8, 0], atol=1e-12)


def test_linear_operator_matches_rigid_fit_to_second_order(fbg, model):
    truth = solve_structure(fbg, [30.0, 90.0], self_weight=False)
    r = solve_platform(model, truth.strain)
    lin = truth.strain @ model.linear_operator().T
    theta = np.deg2rad(np.abs(r.pose[:, 3:]).max(1))
    bound = theta**2 * np.linalg.norm(model.end_points_mm, axis=1).max()  # theta^2 |p|
    assert np.all(np.abs(lin[:, :3] - r.pose[:, :3]).max(1) <= bound)
    np.testing.assert_allclose(lin[:, 3:], r.pose[:, 3:], atol=1e-3)


def test_station_form_with_three_sensors_per_station_is_unobservable(fbg):
    # Table 1 has three sensors per station: Eq. 8 alone cannot give six section
    # strains there, so the station form must refuse, not return a guess
    model = PlatformModel.from_config(fbg, "station")
    r = solve_platform(model, np.full((1, 24), 1e-5))
    assert r.status.tolist() == ["unobservable"]
    assert (r.leg_status == "unobservable").all()
    axial = PlatformModel.from_config(
        fbg.model_copy(
            update={"sensors": [s.model_copy(update={"beta_deg": 0.0}) for s in fbg.sensors]}
        )
    )
    assert solve_platform(axial, np.full((1, 24), 1e-5)).status.tolist() == ["unobservable"]
