"""Inverse frame elements against closed-form Timoshenko cantilevers."""

from __future__ import annotations

import numpy as np
import pytest

from antenna_metrology.fbg.ifem import b_matrix, leg_operator

# A cantilever clamped at x = 0, length L, solid circle of radius R, loaded at
# its tip. Closed forms (Timoshenko beam): tip force P_z gives
# w(L) = P L / (k^2 G A) + P L^3 / (3 E I_MM4); torque T gives tx(L) = T L / (G J);
# tip moment M_y gives ty(L) = M L / (E I_MM4), w(L) = -M L^2 / (2 E I_MM4).
L, E, NU, R, K2 = 1000.0, 73000.0, 0.3, 10.0, 0.887
G = E / (2 * (1 + NU))
A, I_MM4, J = np.pi * R**2, np.pi * R**4 / 4, np.pi * R**4 / 2


def _solve(kind, n_el, fields):
    x, op = leg_operator(L, n_el, kind, radius_mm=R)
    e = np.zeros((x.size, 6))
    for k, f in fields.items():
        e[:, k] = f(x)
    return op @ e.ravel()


def test_higher_order_exact_for_tip_force():
    p = 100.0
    u = _solve(
        "higher-order",
        1,
        {1: lambda x: -(L - x) * p / (E * I_MM4), 3: lambda x: p / (K2 * G * A) + 0 * x},
    )
    w_exact = p * L / (K2 * G * A) + p * L**3 / (3 * E * I_MM4)
    assert u[-4] == pytest.approx(w_exact, rel=1e-12)  # round-off


def test_higher_order_exact_for_torque_and_moment():
    t, m = 5e3, 2e4
    u = _solve(
        "higher-order", 1, {5: lambda x: t / (G * J) + 0 * x, 1: lambda x: m / (E * I_MM4) + 0 * x}
    )
    assert u[-3] == pytest.approx(t * L / (G * J), rel=1e-12)
    assert u[-2] == pytest.approx(m * L / (E * I_MM4), rel=1e-12)
    assert u[-4] == pytest.approx(-m * L**2 / (2 * E * I_MM4), rel=1e-12)


@pytest.mark.parametrize("n_el", [1, 2, 4, 8])
def test_linear_element_converges_quadratically(n_el):
    # the 12-DOF element with constant section strains: tip deflection error
    # 1 / (4 n^2) of the bending part under a tip force (the note's 25 / 6.2 / 1.56 / 0.39 %)
    error = 1 / (4 * n_el**2)
    p = 100.0
    u = _solve("linear", n_el, {1: lambda x: -(L - x) * p / (E * I_MM4)})
    w_bend = p * L**3 / (3 * E * I_MM4)
    assert (w_bend - u[-4]) / w_bend == pytest.approx(error, rel=1e-9)


def test_b_matrix_reproduces_interpolation():
    # e2 of the higher-order element is linear with slope -4 dty / L per xi:
    b_left, b_right = b_matrix(-1.0, 2.0, "higher-order"), b_matrix(1.0, 2.0, "higher-order")
    assert b_left[1, 14] == pytest.approx(2.0) and b_right[1, 14] == pytest.approx(-2.0)
    assert b_left[3, 14] == pytest.approx(2 / 3)
    with pytest.raises(ValueError):
        b_matrix(0.0, 1.0, "cubic")  # type: ignore[arg-type]
