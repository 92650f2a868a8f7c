"""Hexapod kinematics: IK/FK round trip, Jacobian, limits, compensation (Zhao et al. App. A)."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from antenna_metrology.config import example_text, parse_config
from antenna_metrology.errors import InputError, ShapeError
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
    # sqrt(h^2 + |P_i - B_i|^2) with h = the nominal z (200 mm), joints in one plane each
    lengths = LAB.lengths(LAB.subreflector2platform_nominal)
    h = (
        LAB.subreflector2platform_nominal[2]
        + LAB.platform_joints_mm[0, 2]
        - LAB.base_joints_mm[0, 2]
    )
    chord = np.linalg.norm(LAB.platform_joints_mm[0, :2] - LAB.base_joints_mm[0, :2])
    np.testing.assert_allclose(lengths, np.hypot(h, chord), atol=1e-4)  # 4-decimal joints


disp = st.tuples(*[st.floats(-20, 20)] * 3, *[st.floats(-8, 8)] * 3).map(np.array)


@settings(max_examples=300)
@given(disp)
def test_ik_fk_round_trip_over_workspace(delta):
    pose = LAB.pose_from_displacement(delta)
    fk = LAB.forward(LAB.lengths(pose))
    assert fk.converged and fk.iterations <= 12
    _close(fk.subreflector2platform, pose)


def test_fk_batched_and_warm_start(rng):
    d = np.column_stack([rng.uniform(-50, 50, (500, 3)), rng.uniform(-3, 3, (500, 3))])
    poses = TEL.pose_from_displacement(d)
    fk = TEL.forward(TEL.lengths(poses))
    assert fk.converged.all()
    _close(fk.subreflector2platform, poses)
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
    excess_max = [x.excess for x in v if x.limit == "strut_max_mm"]
    assert len(excess_max) == 6
    np.testing.assert_allclose(excess_max, LAB.lengths(pose) - LAB.strut_max_mm)
    # nearest reachable along the same direction lies on the boundary
    near, frac = LAB.nearest_reachable(LAB.subreflector2platform_nominal, pose)
    assert 0 < frac < 1 and LAB.check(near).ok
    # the stroke (+-20 mm) binds before strut_max (nominal + 25 mm)
    stroke = np.abs(LAB.lengths(near) - LAB.nominal_lengths).max()
    assert stroke == pytest.approx(LAB.stroke_mm, abs=1e-6)


def _angle_deg(a, b):
    cos = np.sum(a * b, -1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
    return np.rad2deg(np.arccos(np.clip(cos, -1, 1)))


def test_joint_angle_limit():
    # 60 deg about z (pivot at the platform origin, nominal t = (0, 0, 200) mm): the
    # strut B_i -> t + Rz P_i. Seen from the base its direction turns from
    # t + P_i - B_i to t + Rz P_i - B_i; seen from the platform (R^T, and R^T t = t)
    # to t + P_i - Rz^T B_i. Written out here independently of Hexapod.joint_angles.
    c, s_ = np.cos(np.deg2rad(60.0)), np.sin(np.deg2rad(60.0))
    rz = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
    t = LAB.subreflector2platform_nominal[:3]
    p, b = LAB.platform_joints_mm, LAB.base_joints_mm
    nominal = t + p - b
    platform_deg = _angle_deg(t + p - b @ rz, nominal)  # rows: Rz^T B_i
    base_deg = _angle_deg(t + p @ rz.T - b, nominal)
    assert platform_deg.max() > LAB.platform_joint_max_deg  # about 40.4 deg, limit 30
    assert base_deg.max() < LAB.base_joint_max_deg  # about 26.5 deg, within 30
    chk = LAB.check(LAB.pose_from_displacement([0, 0, 0, 0, 0, 60.0]))
    np.testing.assert_allclose(
        chk.excess["platform_joint_max_deg"], platform_deg - LAB.platform_joint_max_deg, atol=1e-9
    )
    assert chk.excess["base_joint_max_deg"].max() == 0.0


def test_singular_pose_flagged():
    # platform pulled down into the base plane: every strut horizontal, no
    # stiffness along z -- the Jacobian loses rank
    flat = LAB.subreflector2platform_nominal.copy()
    flat[2] = 0.0
    assert LAB.check(flat).near_singular
    assert not LAB.check(LAB.subreflector2platform_nominal).near_singular


def test_workspace_bounds_are_limits():
    ws = workspace(LAB)
    assert ws.as_dict()["ranges"]["z_mm"] == {"min": ws["z_mm"][0], "max": ws["z_mm"][1]}
    with pytest.raises(InputError, match="'w_mm' is not one of"):
        ws["w_mm"]
    ranges = ws.ranges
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
    s2a0 = compose(f2a0, TEL.subreflector2platform_nominal)
    for _ in range(20):
        moved = np.concatenate([rng.normal(scale=2.0, size=3), rng.normal(scale=0.02, size=3)])
        cmd = compensation_command(TEL, f2a0, moved)
        s2a = compose(compose(moved, f2a0), cmd)
        _close(s2a, s2a0, 1e-9, 1e-9)
        # the same command from a PSD measurement of the uncorrected subreflector
        measured = compose(compose(moved, f2a0), TEL.subreflector2platform_nominal)
        cmd2 = command_from_measured_subreflector(
            TEL, f2a0, measured, TEL.subreflector2platform_nominal
        )
        _close(cmd2, cmd)


def test_eq_a2_strut_changes():
    # Eq. A2 with the platform translated by dU only (R1 = I): the subreflector
    # must move by -dU relative to the platform, so dL_i = |P_i + U0 - dU - B_i| - L0_i
    f2a0 = np.zeros(6)
    du = np.array([0.5, -1.0, 2.0])
    cmd = compensation_command(LAB, f2a0, np.concatenate([du, np.zeros(3)]))
    d_l = LAB.lengths(cmd) - LAB.nominal_lengths
    u0 = LAB.subreflector2platform_nominal[:3]
    expect = (
        np.linalg.norm(LAB.platform_joints_mm + u0 - du - LAB.base_joints_mm, axis=1)
        - LAB.nominal_lengths
    )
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
    _close(fast.subreflector2platform, slow.subreflector2platform, 1e-9, 1e-9)
    # the 1e-12 mm stop can fall one iteration apart by round-off
    assert np.abs(fast.iterations - slow.iterations).max() <= 1


@pytest.mark.parametrize("hx", [LAB, TEL], ids=["seed-hexapod-lab", "telescope-110m"])
def test_fk_converges_over_the_whole_workspace_from_distant_starts(hx, rng):
    # every reachable pose (IK round trip) over the workspace box, started from the
    # nominal pose and from another reachable pose far away: the step limit scales
    # with the hexapod, so no reachable pose reports no-convergence (issue 10)
    ws = workspace(hx)
    span = np.array([max(abs(lo), abs(hi)) for lo, hi in ws.ranges.values()])
    d = rng.uniform(-1, 1, (4000, 6)) * span
    poses = hx.pose_from_displacement(d)
    poses = poses[hx.check(poses).ok]
    assert poses.shape[0] > 50
    lengths = hx.lengths(poses)
    for start in (None, poses[rng.permutation(poses.shape[0])]):
        fk = hx.forward(lengths, start)
        assert fk.converged.all()
        _close(fk.subreflector2platform, poses, 1e-9, 1e-9)


def test_fk_converges_for_large_displacements():
    # reachable geometry far beyond the limits: 600 mm / 800 mm on the 110 m
    # telescope's hexapod took 50 capped 10 mm steps and reported no-convergence
    for d in ([600, 0, 0, 0, 0, 0], [0, 0, 800, 0, 0, 0], [300, 300, -300, 10, 10, 30]):
        pose = TEL.pose_from_displacement(np.array(d, float))
        fk = TEL.forward(TEL.lengths(pose))
        assert fk.converged and fk.iterations <= 12
        _close(fk.subreflector2platform, pose, 1e-9, 1e-9)
        sol = TEL.solve_pose(TEL.lengths(pose))
        assert sol.status == "out-of-range"  # converged, beyond the stroke: not no-convergence


@pytest.mark.skipif(
    not __import__("antenna_metrology._compiled", fromlist=["x"]).available(),
    reason="numba (the fast extra) is not installed",
)
@pytest.mark.parametrize("hx", [LAB, TEL], ids=["lab", "telescope"])
def test_compiled_lengths_and_limits_agree_with_numpy(hx, monkeypatch, rng):
    from antenna_metrology import _compiled

    assert _compiled.load()
    # poses within, beyond (stroke, strut and joint limits) and far from the limits,
    # one not finite and one singular (the platform in the base plane: every strut
    # horizontal)
    span = np.array([1.0, 1.0, 1.0, 0.1, 0.1, 0.1]) * np.array([hx.stroke_mm] * 3 + [30.0] * 3)
    poses = hx.subreflector2platform_nominal + rng.uniform(-1, 1, (60, 6)) * span
    poses[3, 4] = np.nan
    poses[4] = hx.subreflector2platform_nominal
    poses[4, 2] = 0.0
    got = hx.lengths(poses), hx.lengths(poses[0]), hx.check(poses), hx.check(poses[0])
    _numpy_path = lambda: False  # noqa: E731
    monkeypatch.setattr(_compiled, "loaded", _numpy_path)
    want = hx.lengths(poses), hx.lengths(poses[0]), hx.check(poses), hx.check(poses[0])
    # the same sums in another order: lengths of metres to 1e-12 mm (seen: 0, the same
    # order), joint angles to 1e-12 deg (seen: 1e-14), condition numbers (SVD of the
    # same Jacobian, LAPACK both) to 1e-12 relative (seen: 1e-15)
    np.testing.assert_allclose(got[0], want[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(got[1], want[1], rtol=0, atol=1e-12)
    assert got[1].shape == (6,) and isinstance(got[3].condition, float)
    for g, w in ((got[2], want[2]), (got[3], want[3])):
        np.testing.assert_array_equal(g.ok, w.ok)
        np.testing.assert_array_equal(g.near_singular, w.near_singular)
        for k in w.excess:
            np.testing.assert_allclose(g.excess[k], w.excess[k], rtol=0, atol=1e-9, err_msg=k)
            np.testing.assert_array_equal(g.excess[k] > 0, w.excess[k] > 0, err_msg=k)
        fin = np.isfinite(w.condition)
        np.testing.assert_array_equal(np.isfinite(g.condition), fin)
        np.testing.assert_allclose(np.asarray(g.condition)[fin], np.asarray(w.condition)[fin],
                                   rtol=1e-12)  # fmt: skip
    assert not want[2].ok.all() and want[2].ok.any()  # both kinds of pose were tried
    assert want[2].near_singular[4] and not want[2].ok[3]


def test_a_strut_of_no_length_is_refused_not_an_error(monkeypatch):
    # the platform joint on its base joint (review of issue 13: the compiled limits
    # divided by the length, and numba raises on / 0.0: `hexapod ik` exit 1, not 3)
    from antenna_metrology import _compiled

    pose = np.r_[TEL.base_joints_mm[0] - TEL.platform_joints_mm[0], 0.0, 0.0, 0.0]
    got = []
    for loaded in (_compiled.load(), False):
        monkeypatch.setattr(_compiled, "loaded", lambda v=loaded: v)
        chk = TEL.check(np.stack([pose, TEL.subreflector2platform_nominal]))
        got.append(chk)
        assert not chk.ok[0] and chk.ok[1]
        assert TEL.lengths(pose)[0] == pytest.approx(0.0, abs=1e-9)
        assert not np.isfinite(chk.condition[0])
    np.testing.assert_array_equal(got[0].ok, got[1].ok)


def test_a_replaced_hexapod_computes_with_its_own_geometry():
    # dataclasses.replace handed the copy the original's cache (nominal lengths, joints,
    # platform radius), and the copy computed with the original's geometry
    import dataclasses

    nom = TEL.subreflector2platform_nominal
    TEL.lengths(nom), TEL.condition(nom), TEL.check(nom), TEL.nominal_lengths  # fill it
    moved = dataclasses.replace(
        TEL, base_joints_mm=TEL.base_joints_mm + np.array([100.0, 0.0, 0.0])
    )
    small = dataclasses.replace(TEL, platform_joints_mm=TEL.platform_joints_mm * 0.5)
    for hx in (moved, small):
        fresh = Hexapod(**{f.name: getattr(hx, f.name) for f in dataclasses.fields(hx) if f.init})
        np.testing.assert_array_equal(hx.lengths(nom), fresh.lengths(nom))
        np.testing.assert_array_equal(hx.nominal_lengths, fresh.nominal_lengths)
        assert hx.condition(nom) == fresh.condition(nom)
    assert moved.lengths(nom)[0] != TEL.lengths(nom)[0]
    assert small.condition(nom) != TEL.condition(nom)


def test_importing_the_hexapod_does_not_import_numba(imports_numba):
    # its kernels compile on first use: a one-pose `antmet hexapod ik` must not pay numba's
    # import and the loading of every compiled path (0.9 -> 1.6 s warm, 5 s cold)
    code = (
        "import antenna_metrology.cli.main, antenna_metrology.hexapod as h\n"
        "import antenna_metrology.pipeline.chains\n"
        "from antenna_metrology import load_example\n"
        "hx = h.Hexapod.from_config(load_example('telescope-110m').hexapod)\n"
        "hx.check(hx.subreflector2platform_nominal)\n"
    )
    assert imports_numba(code) is False
