"""Hexapod kinematics: IK/FK round trip, Jacobian, limits, compensation (Zhao et al. App. A)."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from antenna_metrology.config import example_text, parse_config
from antenna_metrology.errors import ShapeError
from antenna_metrology.frames import (
    compose,
    pose_difference,
    rotation_angle_deg,
    rotation_from_euler_deg,
)
from antenna_metrology.hexapod import (
    Hexapod,
    command_from_measured_subreflector,
    compensation_command,
    workspace,
)


def _hx(name):
    return Hexapod.from_config(parse_config(tomllib.loads(example_text(name))).hexapod)


LAB = _hx("seed-hexapod-lab")
TEL = _hx("telescope-110m")


def _close(a, b, tol_mm=1e-9, tol_deg=1e-9):
    d = pose_difference(a, b)
    assert np.abs(d[..., :3]).max() < tol_mm
    ang = rotation_angle_deg(rotation_from_euler_deg(d[..., 3:]))
    assert np.max(ang) < tol_deg


def test_ik_closed_form_at_nominal():
    # the lab preset is symmetric: all six struts equal, and the length is
    # sqrt(h^2 + |P_i - B_i|^2) with h = 200 mm
    lengths = LAB.lengths(LAB.nominal)
    chord = np.linalg.norm(LAB.platform_mm[0, :2] - LAB.base_mm[0, :2])
    np.testing.assert_allclose(lengths, np.hypot(200.0, chord), atol=1e-4)  # 4-decimal joints


disp = st.tuples(*[st.floats(-20, 20)] * 3, *[st.floats(-8, 8)] * 3).map(np.array)


@settings(max_examples=300)
@given(disp)
def test_ik_fk_round_trip_over_workspace(delta):
    pose = LAB.pose_from_displacement(delta)
    fk = LAB.forward(LAB.lengths(pose))
    assert fk.converged and fk.iterations <= 12
    _close(fk.pose, pose)


def test_fk_batched_and_warm_start(rng):
    d = np.column_stack([rng.uniform(-50, 50, (500, 3)), rng.uniform(-3, 3, (500, 3))])
    poses = TEL.pose_from_displacement(d)
    fk = TEL.forward(TEL.lengths(poses))
    assert fk.converged.all()
    _close(fk.pose, poses)
    warm = TEL.forward(TEL.lengths(poses), start=poses + 1e-3)
    assert warm.iterations.max() <= 3


def test_jacobian_matches_finite_differences(rng):
    from antenna_metrology.frames import so3_exp

    pose = LAB.pose_from_displacement([3.0, -2.0, 5.0, 2.0, -1.0, 3.0])
    jac = LAB.jacobian(pose)
    h = 1e-6
    r0 = rotation_from_euler_deg(pose[3:])
    from antenna_metrology.frames import pose_from_rt

    for k in range(6):
        dv = np.zeros(6)
        dv[k] = h
        plus = pose_from_rt(so3_exp(dv[3:]) @ r0, pose[:3] + dv[:3])
        minus = pose_from_rt(so3_exp(-dv[3:]) @ r0, pose[:3] - dv[:3])
        fd = (LAB.lengths(plus) - LAB.lengths(minus)) / (2 * h)
        np.testing.assert_allclose(jac[:, k], fd, atol=1e-7)


def test_limits_report_which_and_by_how_much():
    pose = LAB.pose_from_displacement([0, 0, 40.0, 0, 0, 0])
    chk = LAB.check(pose)
    assert not chk.ok
    v = chk.violations()
    excess_max = [x["excess"] for x in v if x["limit"] == "strut_max_mm"]
    assert len(excess_max) == 6
    np.testing.assert_allclose(excess_max, LAB.lengths(pose) - LAB.strut_max_mm)
    # nearest reachable along the same direction lies on the boundary
    near, frac = LAB.nearest_reachable(LAB.nominal, pose)
    assert 0 < frac < 1 and LAB.check(near).ok
    # the stroke (+-20 mm) binds before strut_max (nominal + 25 mm)
    stroke = np.abs(LAB.lengths(near) - LAB.nominal_lengths).max()
    assert stroke == pytest.approx(LAB.stroke_mm, abs=1e-6)


def test_joint_angle_limit():
    # 60 deg about z tilts the struts 40.4 deg at the platform joints (limit 30)
    pose = LAB.pose_from_displacement([0, 0, 0, 0, 0, 60.0])
    chk = LAB.check(pose)
    assert chk.excess["platform_joint_deg"].max() == pytest.approx(40.41 - 30.0, abs=0.01)
    assert chk.excess["base_joint_deg"].max() == 0.0  # 26.5 deg, within 30


def test_singular_pose_flagged():
    # platform pulled down into the base plane: every strut horizontal, no
    # stiffness along z -- the Jacobian loses rank
    flat = LAB.nominal.copy()
    flat[2] = 0.0
    assert LAB.check(flat).near_singular
    assert not LAB.check(LAB.nominal).near_singular


def test_workspace_bounds_are_limits():
    ranges = workspace(LAB)
    for k, (lo, hi) in ranges.items():
        assert lo < 0 < hi
        i = ["x_mm", "y_mm", "z_mm", "rx_deg", "ry_deg", "rz_deg"].index(k)
        d = np.zeros(6)
        d[i] = hi * (1 - 1e-9)
        assert LAB.check(LAB.pose_from_displacement(d)).ok
        d[i] = hi * (1 + 1e-6) + 1e-9
        assert not LAB.check(LAB.pose_from_displacement(d)).ok


def test_compensation_restores_nominal_pose(rng):
    # Eq. A1: the fixed platform moved rigidly by (dU, R1) in the antenna
    # frame. The command must put the subreflector back where it was.
    f2a0 = np.array([0.0, 0.0, 5000.0, 0.0, 0.0, 0.0])
    s2a0 = compose(f2a0, TEL.nominal)
    for _ in range(20):
        moved = np.concatenate([rng.normal(scale=2.0, size=3), rng.normal(scale=0.02, size=3)])
        cmd = compensation_command(TEL, f2a0, moved)
        s2a = compose(compose(moved, f2a0), cmd)
        _close(s2a, s2a0, 1e-9, 1e-9)
        # the same command from a PSD measurement of the uncorrected subreflector
        measured = compose(compose(moved, f2a0), TEL.nominal)
        cmd2 = command_from_measured_subreflector(TEL, f2a0, measured, TEL.nominal)
        _close(cmd2, cmd)


def test_eq_a2_strut_changes():
    # Eq. A2 with the platform translated by dU only (R1 = I): the subreflector
    # must move by -dU relative to the platform, so dL_i = |P_i + U0 - dU - B_i| - L0_i
    f2a0 = np.zeros(6)
    du = np.array([0.5, -1.0, 2.0])
    cmd = compensation_command(LAB, f2a0, np.concatenate([du, np.zeros(3)]))
    d_l = LAB.lengths(cmd) - LAB.nominal_lengths
    u0 = LAB.nominal[:3]
    expect = np.linalg.norm(LAB.platform_mm + u0 - du - LAB.base_mm, axis=1) - LAB.nominal_lengths
    np.testing.assert_allclose(d_l, expect, atol=1e-12)


def test_shape_errors():
    with pytest.raises(ShapeError, match=r"\(\.\.\., 6\)"):
        LAB.lengths(np.zeros(5))
    with pytest.raises(ShapeError, match="lengths_mm"):
        LAB.forward(np.zeros(4))


def test_compiled_fk_matches_numpy_path(rng, monkeypatch):
    from antenna_metrology import _compiled

    if not _compiled.available():
        pytest.skip("numba not installed (the 'fast' extra)")
    d = np.column_stack([rng.uniform(-50, 50, (300, 3)), rng.uniform(-3, 3, (300, 3))])
    lengths = TEL.lengths(TEL.pose_from_displacement(d))
    fast = TEL.forward(lengths)
    monkeypatch.setattr(_compiled, "_HAVE", False)
    slow = TEL.forward(lengths)
    assert fast.converged.all() and slow.converged.all()
    _close(fast.pose, slow.pose, 1e-9, 1e-9)
    # the 1e-12 mm stop can fall one iteration apart by round-off
    assert np.abs(fast.iterations - slow.iterations).max() <= 1
