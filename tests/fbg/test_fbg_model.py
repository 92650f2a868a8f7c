"""Compiled leg and platform models (Zhao et al. Eq. 8, 11-15) and the layering."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from antenna_metrology import fbg as F
from antenna_metrology.errors import InputError, ShapeError

FBG_DIR = Path(F.__file__).parent


def test_surface_row_special_cases():
    # axial sensor on top (theta 90 deg): axial strain plus R * e2 (bending about y)
    np.testing.assert_allclose(F.surface_row(90.0, 0.0, 10.0, 0.3), [1, 10, 0, 0, 0, 0], atol=1e-12)
    # a 45 deg sensor at theta 0: (1 - nu)/2 of the axial terms, half the shear and torsion
    nu, r = 0.3, 10.0
    np.testing.assert_allclose(
        F.surface_row(0.0, 45.0, r, nu),
        [(1 - nu) / 2, 0, (1 - nu) / 2 * r, 0.5, 0, 0.5 * r],
        atol=1e-12,
    )


def test_leg_frame_is_right_handed(section):
    for leg in section.legs:
        geo = F.LegGeometry.from_config(leg)
        r = geo.local2global
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-9)
        assert np.linalg.det(r) == pytest.approx(1.0)
        np.testing.assert_allclose(
            r[:, 0] * geo.length_mm, np.subtract(leg.end_mm, leg.base_mm), atol=1e-6
        )
        np.testing.assert_allclose(r[:, 1] @ np.asarray(leg.y_axis), np.linalg.norm(leg.y_axis))
    with pytest.raises(ShapeError, match=r"\(3,\)"):
        F.leg_frame([0, 0], [0, 0, 1], [1, 0, 0])


def test_leg_frame_is_scale_free_to_the_float_range():
    # np.linalg.norm squares: above ~1.3e154 mm it overflowed (a NaN frame), below
    # ~1e-162 it underflowed (refused as "base equals end"). The frame of a leg
    # depends only on directions: the same at any scale, exactly as at 1 mm.
    want = F.leg_frame([0, 0, 0], [3.0, 4.0, 0.0], [0.0, 0.0, 2.0])
    # independent: x = (3, 4, 0) / 5, y = e_z, z = x cross y = (0.8, -0.6, 0)
    np.testing.assert_allclose(want, [[0.6, 0, 0.8], [0.8, 0, -0.6], [0, 1, 0]], atol=1e-15)
    for scale in (1e-300, 1e-170, 1e160, 1e300):
        got = F.leg_frame([0, 0, 0], [3.0 * scale, 4.0 * scale, 0.0], [0.0, 0.0, 2.0 * scale])
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-15)
    with pytest.raises(InputError, match="finite"):
        F.leg_frame([-1e308, 0, 0], [1e308, 0, 0], [0, 0, 1])  # the difference overflows
    with pytest.raises(InputError, match="differ"):
        F.leg_frame([1, 2, 3], [1, 2, 3], [0, 0, 1])


def test_platform_model_compiles_the_section(section, model):
    assert model.sensor_names == tuple(s.name for s in section.sensors)
    assert model.leg_names == ("leg1", "leg2", "leg3", "leg4")
    assert model.sensor_leg.tolist() == [j for j in range(4) for _ in range(6)]
    leg = model.legs[0]
    assert leg.length_mm == pytest.approx(1000.0, abs=1e-3)
    np.testing.assert_allclose(leg.x_mm, [200, 200, 200, 800, 800, 800], atol=1e-3)
    # m = E I / (k^2 G A) of Eq. 12 from the material
    mat = section.material
    g = mat.youngs_modulus_mpa / (2 * (1 + mat.poisson_ratio))
    r = leg.radius_mm
    m = mat.youngs_modulus_mpa * (np.pi * r**4 / 4) / (mat.shear_correction * g * np.pi * r**2)
    assert leg.m_mm2 == pytest.approx(m, rel=1e-12)
    np.testing.assert_allclose(
        model.platform2antenna_nominal[:3], model.end_points_mm.mean(0), atol=1e-12
    )
    assert model.sensor_index("leg2-a") == 6
    with pytest.raises(InputError, match="nope"):
        model.sensor_index("nope")
    with pytest.raises(InputError, match="legX"):
        model.leg_index("legX")
    with pytest.raises(InputError, match="strain model"):
        F.PlatformModel.from_config(section, "cubic")  # type: ignore[arg-type]


def test_sensor_matrix_is_eq8_times_eq12(model):
    # written out once more by hand for one sensor: eps = (c^2 - nu s^2)(a1 +
    # R sin(th) (a2 x + a4) + R cos(th) (a3 x + a5)) + s c (cos(th) m a2 - sin(th) m a3 + R a6)
    leg = model.legs[0]
    i = 4  # 4L/5, theta 0, beta 45
    x, th, be = leg.x_mm[i], np.deg2rad(leg.theta_deg[i]), np.deg2rad(leg.beta_deg[i])
    c, s, r, nu, m = np.cos(be), np.sin(be), leg.radius_mm, leg.poisson, leg.m_mm2
    ax, sc = c * c - nu * s * s, s * c
    row = [
        ax,
        ax * r * np.sin(th) * x + sc * np.cos(th) * m,
        ax * r * np.cos(th) * x - sc * np.sin(th) * m,
        ax * r * np.sin(th),
        ax * r * np.cos(th),
        sc * r,
    ]
    np.testing.assert_allclose(leg.sensor_matrix()[i], row, rtol=1e-12, atol=1e-12)


def test_linear_operator_matches_rigid_fit_to_second_order(structure, model):
    truth = F.solve_structure(structure, [30.0, 90.0], self_weight=False)
    r = F.solve_platform(model, truth.strain)
    lin = truth.strain @ model.linear_operator().T
    theta = np.deg2rad(np.abs(r.platform_displacement[:, 3:]).max(1))
    bound = theta**2 * np.linalg.norm(model.end_points_mm, axis=1).max()  # theta^2 |p|
    assert np.all(np.abs(lin[:, :3] - r.platform_displacement[:, :3]).max(1) <= bound)
    # rotations: the small-angle map against the exact one, second order in theta (deg)
    np.testing.assert_allclose(
        lin[:, 3:], r.platform_displacement[:, 3:], atol=np.rad2deg(theta.max() ** 2)
    )


def test_fbg_does_not_import_the_schema_at_run_time():
    # AST: antenna_metrology.config and pydantic only under `if TYPE_CHECKING:`
    bad = []
    for path in sorted(FBG_DIR.glob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        typing_only = {
            id(n)
            for node in ast.walk(tree)
            if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)
            for b in node.body
            for n in ast.walk(b)
        }
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom | ast.Import) and id(node) not in typing_only:
                mod = getattr(node, "module", None) or ""
                names = [a.name for a in node.names]
                text = f"{'.' * getattr(node, 'level', 0)}{mod} {names}"
                if "config" in mod or "pydantic" in text:
                    bad.append(f"{path.name}:{node.lineno}: {text}")
    assert not bad, bad
    code = (
        "import sys, antenna_metrology.fbg\n"
        "print([m for m in sys.modules if m.startswith(('pydantic', 'antenna_metrology.config'))])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
