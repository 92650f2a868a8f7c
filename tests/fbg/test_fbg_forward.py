"""The PyNite forward model against closed forms; gravity."""

from __future__ import annotations

import numpy as np
import pytest

from antenna_metrology import fbg as F
from antenna_metrology.config.models import FbgSection

E_MPA, R_MM, L_MM, MASS_KG = 73000.0, 10.0, 1000.0, 10.0


def _cantilever() -> F.StructureModel:
    # one leg along z from the origin, tip load only (a single leg: the platform
    # node is its end)
    fbg = FbgSection.model_validate(
        {
            "material": {"youngs_modulus_mpa": E_MPA, "poisson_ratio": 0.3, "density_kg_m3": 1.0},
            "twin": {"payload_mass_kg": MASS_KG, "elevation_axis": [1.0, 0.0, 0.0]},
            "legs": [
                {
                    "name": "a",
                    "base_mm": [0, 0, 0],
                    "end_mm": [0, 0, L_MM],
                    "y_axis": [1.0, 0.0, 0.0],
                    "radius_mm": R_MM,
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
    return F.StructureModel.from_config(fbg)


def test_forward_model_cantilever_closed_form():
    structure = _cantilever()
    truth = F.solve_structure(structure, [90.0], self_weight=False)
    p = MASS_KG * F.STANDARD_GRAVITY_M_S2  # N, along -y at pitch 90 deg
    inertia = np.pi * R_MM**4 / 4
    tip = p * L_MM**3 / (3 * E_MPA * inertia)
    np.testing.assert_allclose(truth.end_shift_mm[0, 0, 1], -tip, rtol=1e-9)
    # tip rotation of a cantilever under a tip force: P L^2 / (2 E I) about x (y towards -y: -rx)
    assert abs(truth.end_rotation_deg[0, 0, 0]) == pytest.approx(
        np.rad2deg(p * L_MM**2 / (2 * E_MPA * inertia)), rel=1e-9
    )
    # at x = 250 mm the moment is P (L - x) (theta 90 deg: the fibre in tension);
    # strains are relative to pitch 0, where the same load compressed the leg
    # axially by P / (E A)
    x = 0.25 * L_MM
    bending = p * (L_MM - x) * R_MM / (E_MPA * inertia)
    axial_at_reference = -p / (E_MPA * np.pi * R_MM**2)
    assert truth.strain[0, 0] == pytest.approx(bending - axial_at_reference, rel=1e-9)
    np.testing.assert_allclose(truth.mean_end_shift_mm, truth.end_shift_mm.mean(1))


def test_gravity_vector():
    g = 9.8
    np.testing.assert_allclose(F.gravity_vector(0, (1, 0, 0), g), [0, 0, -g], atol=1e-12)
    np.testing.assert_allclose(F.gravity_vector(90, (1, 0, 0), g), [0, -g, 0], atol=1e-12)
    a = np.deg2rad(30.0)
    np.testing.assert_allclose(
        F.gravity_change([0.0, 30.0], (1, 0, 0), g),
        [[0, 0, 0], [0, -g * np.sin(a), g - g * np.cos(a)]],
        atol=1e-12,
    )
    assert F.gravity_vector(np.zeros((2, 3))).shape == (2, 3, 3)
