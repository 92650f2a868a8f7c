"""Pose conventions, Umeyama and the seven-parameter transforms (antenna_metrology.frames)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from antenna_metrology import frames as F
from antenna_metrology.errors import InputError, ShapeError

# Round-off budget: a pose composed of a few 3x3 products and an arctan2 carries
# ~1e-15 relative error; translations up to 1e4 mm then err by ~1e-11 mm, angles
# by ~1e-13 deg. Tolerances below sit a decade or two above that.
ATOL_MM = 1e-9
ATOL_DEG = 1e-9

finite = st.floats(-1e4, 1e4, allow_nan=False, allow_infinity=False)
angle = st.floats(-179.0, 179.0)
tilt = st.floats(-89.0, 89.0)  # keep off the ry = +-90 deg gimbal lock
pose_st = st.tuples(finite, finite, finite, angle, tilt, angle).map(np.array)


def assert_pose_close(a, b):
    a, b = np.asarray(a), np.asarray(b)
    np.testing.assert_allclose(a[..., :3], b[..., :3], atol=ATOL_MM, rtol=0)
    # compare rotations, not angle triples (which wrap at +-180)
    ra, rb = F.rotation_from_euler_deg(a[..., 3:]), F.rotation_from_euler_deg(b[..., 3:])
    np.testing.assert_array_less(F.rotation_angle_deg(np.swapaxes(ra, -1, -2) @ rb), ATOL_DEG)


class TestRotation:
    def test_matches_scipy_extrinsic_xyz(self, rng):
        e = rng.uniform(-180, 180, size=(500, 3))
        ref = Rotation.from_euler("xyz", e, degrees=True).as_matrix()
        np.testing.assert_allclose(F.rotation_from_euler_deg(e), ref, atol=1e-14)

    def test_is_rz_ry_rx(self):
        def rx(a):
            c, s = np.cos(a), np.sin(a)
            return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])

        def ry(a):
            c, s = np.cos(a), np.sin(a)
            return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])

        def rz(a):
            c, s = np.cos(a), np.sin(a)
            return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])

        a, b, c = np.deg2rad([10.0, -20.0, 30.0])
        np.testing.assert_allclose(
            F.rotation_from_euler_deg([10, -20, 30]), rz(c) @ ry(b) @ rx(a), atol=1e-15
        )

    def test_active_right_handed(self):
        # +90 deg about z takes x to y (active, right-handed)
        np.testing.assert_allclose(
            F.rotation_from_euler_deg([0, 0, 90]) @ [1, 0, 0], [0, 1, 0], atol=1e-15
        )

    @given(st.tuples(angle, tilt, angle).map(np.array))
    def test_euler_round_trip(self, e):
        back = F.euler_deg_from_rotation(F.rotation_from_euler_deg(e))
        np.testing.assert_allclose(
            F.rotation_from_euler_deg(back), F.rotation_from_euler_deg(e), atol=1e-12
        )

    def test_euler_matches_scipy_inverse(self, rng):
        e = np.column_stack(
            [rng.uniform(-179, 179, 200), rng.uniform(-89, 89, 200), rng.uniform(-179, 179, 200)]
        )
        m = F.rotation_from_euler_deg(e)
        ref = Rotation.from_matrix(m).as_euler("xyz", degrees=True)
        np.testing.assert_allclose(F.euler_deg_from_rotation(m), ref, atol=1e-9)

    def test_gimbal_lock_still_reproduces_matrix(self):
        m = F.rotation_from_euler_deg([25.0, 90.0, -10.0])
        back = F.euler_deg_from_rotation(m)
        assert back[2] == 0.0
        np.testing.assert_allclose(F.rotation_from_euler_deg(back), m, atol=1e-12)

    def test_small_angle_precision(self):
        # arccos-based formulas lose ~1e-8 rad here; arctan2 keeps it.
        m = F.rotation_from_euler_deg([1e-9, 0, 0])
        np.testing.assert_allclose(F.rotation_angle_deg(m), 1e-9, rtol=1e-6)

    def test_shape_error_names_expected_and_received(self):
        with pytest.raises(ShapeError, match=r"expected shape \(\.\.\., 3\), got \(2, 4\)"):
            F.rotation_from_euler_deg(np.zeros((2, 4)))
        with pytest.raises(ShapeError, match=r"\(\.\.\., 6\)"):
            F.compose(np.zeros(5), np.zeros(6))
        assert issubclass(ShapeError, ValueError)


class TestPoses:
    @given(pose_st, pose_st)
    def test_compose_matches_matrix_product(self, b2c, a2b):
        t = F.matrix_from_pose(b2c) @ F.matrix_from_pose(a2b)
        assert_pose_close(F.compose(b2c, a2b), F.pose_from_matrix(t))

    @given(pose_st)
    def test_invert_round_trip(self, a2b):
        assert_pose_close(F.compose(a2b, F.invert(a2b)), np.zeros(6))
        assert_pose_close(F.compose(F.invert(a2b), a2b), np.zeros(6))
        assert_pose_close(F.invert(F.invert(a2b)), a2b)

    @given(pose_st, pose_st)
    def test_difference_round_trip(self, a2w, b2w):
        d = F.pose_difference(a2w, b2w)
        assert_pose_close(F.compose(a2w, d), b2w)

    @given(pose_st, pose_st, pose_st)
    def test_compose_associative(self, a, b, c):
        assert_pose_close(F.compose(F.compose(a, b), c), F.compose(a, F.compose(b, c)))

    def test_transform_points_definition(self, rng):
        # p_parent = t + R p_child
        pose = np.array([10.0, -5.0, 2.0, 5.0, -3.0, 40.0])
        p = rng.normal(size=(7, 3))
        r = Rotation.from_euler("xyz", pose[3:], degrees=True).as_matrix()
        np.testing.assert_allclose(F.transform_points(pose, p), pose[:3] + p @ r.T, atol=1e-12)

    def test_batched_broadcast(self, rng):
        poses = np.column_stack(
            [rng.normal(size=(4, 5, 3)).reshape(-1, 3), rng.uniform(-30, 30, (20, 3))]
        ).reshape(4, 5, 6)
        one = np.array([1.0, 2, 3, 4, 5, 6])
        c = F.compose(poses, one)
        assert c.shape == (4, 5, 6)
        assert_pose_close(c[2, 3], F.compose(poses[2, 3], one))
        pts = rng.normal(size=(5, 3))
        out = F.transform_points(poses, pts)
        assert out.shape == (4, 5, 5, 3)
        np.testing.assert_allclose(out[1, 2], F.transform_points(poses[1, 2], pts))

    def test_known_composition(self):
        # body 100 mm above the antenna origin, rotated 90 deg about z; a point
        # 1 mm along body x is 1 mm along antenna y.
        body2ant = np.array([0, 0, 100.0, 0, 0, 90.0])
        np.testing.assert_allclose(
            F.transform_points(body2ant, [[1.0, 0, 0]]), [[0, 1, 100.0]], atol=1e-12
        )
        det2body = np.array([5.0, 0, 0, 0, 0, 0])
        det2ant = F.compose(body2ant, det2body)
        np.testing.assert_allclose(det2ant, [0, 5, 100, 0, 0, 90], atol=1e-12)

    def test_pose_dict_round_trip_and_errors(self):
        p = np.array([1.0, 2, 3, 4, 5, 6])
        assert np.array_equal(F.pose_from_dict(F.pose_to_dict(p)), p)
        with pytest.raises(InputError, match="missing key"):
            F.pose_from_dict({"x_mm": 1.0})
        with pytest.raises(InputError, match="unknown key"):
            F.pose_from_dict({**F.pose_to_dict(p), "w_mm": 0.0})


def _random_rotation(rng, n=None):
    return Rotation.random(n, random_state=rng.integers(1 << 31)).as_matrix()


class TestUmeyama:
    def test_recovers_similarity_exactly(self, rng):
        src = rng.normal(scale=100.0, size=(10, 3))
        r = _random_rotation(rng)
        t, s = np.array([5.0, -3.0, 1000.0]), 1.7
        dst = s * src @ r.T + t
        fit = F.umeyama(src, dst, with_scale=True)
        np.testing.assert_allclose(fit.rotation, r, atol=1e-13)
        np.testing.assert_allclose(fit.translation_mm, t, atol=1e-10)
        assert fit.scale == pytest.approx(s, rel=1e-13)
        assert fit.rms_mm < 1e-10 and fit.well_posed

    def test_rigid_keeps_scale_one(self, rng):
        src = rng.normal(scale=50.0, size=(6, 3))
        r = _random_rotation(rng)
        dst = src @ r.T + [1.0, 2.0, 3.0]
        fit = F.umeyama(src, dst)
        assert fit.scale == 1.0
        np.testing.assert_allclose(fit.rotation, r, atol=1e-13)

    def test_batched_over_frames(self, rng):
        src = rng.normal(scale=10.0, size=(4, 3))
        r = _random_rotation(rng, 1000)
        t = rng.normal(size=(1000, 3))
        dst = np.einsum("fij,nj->fni", r, src) + t[:, None]
        fit = F.umeyama(src, dst)
        np.testing.assert_allclose(fit.rotation, r, atol=1e-12)
        np.testing.assert_allclose(fit.translation_mm, t, atol=1e-11)
        assert fit.pose.shape == (1000, 6)

    def test_three_points_minimum_and_reflection_excluded(self, rng):
        src = rng.normal(size=(3, 3))
        r = _random_rotation(rng)
        dst = src @ r.T
        fit = F.umeyama(src, dst)
        assert np.linalg.det(fit.rotation) == pytest.approx(1.0)
        np.testing.assert_allclose(fit.rotation, r, atol=1e-12)
        # a mirrored target has no proper-rotation fit: det stays +1, residual > 0
        mirrored = dst * [1, 1, -1]
        fit_m = F.umeyama(src, mirrored)
        assert np.linalg.det(fit_m.rotation) == pytest.approx(1.0)

    def test_noise_sensitivity_matches_linear_theory(self, rng):
        # For isotropic noise sigma on n points with spread s, the rotation
        # error about an axis is ~ sigma / sqrt(sum of squared distances);
        # check the translation part exactly: sigma / sqrt(n) per axis.
        n, sigma = 8, 1e-3
        src = rng.normal(scale=100.0, size=(n, 3))
        src -= src.mean(0)
        dst = src + rng.normal(scale=sigma, size=(20000, n, 3))
        fit = F.umeyama(src, dst)
        rms_t = np.sqrt(np.mean(fit.translation_mm**2, axis=0))
        np.testing.assert_allclose(rms_t, sigma / np.sqrt(n), rtol=0.05)  # 20000 draws: ~1 %

    def test_collinear_flagged(self):
        src = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]])
        fit = F.umeyama(src, src + 1.0)
        assert not fit.well_posed

    def test_weights(self, rng):
        src = rng.normal(size=(5, 3))
        dst = src.copy()
        dst[4] += 10.0  # an outlier with zero weight does not move the fit
        fit = F.umeyama(src, dst, weights=[1, 1, 1, 1, 0])
        np.testing.assert_allclose(fit.rotation, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(fit.translation_mm, 0, atol=1e-12)
        with pytest.raises(InputError, match="weights"):
            F.umeyama(src, dst, weights=[-1, 1, 1, 1, 1])

    def test_shape_mismatch(self):
        with pytest.raises(ShapeError, match="same number of points"):
            F.umeyama(np.zeros((3, 3)), np.zeros((4, 3)))


# EPSG Guidance Note 7-2, section 2.4.3.2 (methods 1033 / 1032), WGS 72 -> WGS 84:
# tZ = +4.5 m, rZ = +0.554" (position vector) or -0.554" (coordinate frame),
# dS = +0.219 ppm. The note prints results to 0.01 m; its X (3657660.78) is 6 mm
# off the exact 3657660.774 of its own formula, hence the 1 cm tolerance.
EPSG_IN_M = np.array([3657660.66, 255768.55, 5201382.11])
EPSG_OUT_M = np.array([3657660.78, 255778.43, 5201387.75])
RZ_RAD = 0.000002685868


class TestHelmert:
    @pytest.mark.parametrize(
        "convention, rz", [("position_vector", RZ_RAD), ("coordinate_frame", -RZ_RAD)]
    )
    def test_epsg_worked_example(self, convention, rz):
        params = np.array([0.0, 0.0, 4.5, 0.219e-6, 0.0, 0.0, rz])
        out = F.helmert_transform(params, EPSG_IN_M[None], convention)[0]
        np.testing.assert_allclose(out, EPSG_OUT_M, atol=0.01, rtol=0)

    def test_hand_computed_point(self):
        # point (1, 0, 0), ez = 1e-3 rad, k = 0, no translation
        p = np.array([[1.0, 0.0, 0.0]])
        b = np.array([0, 0, 0, 0, 0, 0, 1e-3])
        np.testing.assert_allclose(F.helmert_transform(b, p, "position_vector"), [[1, 1e-3, 0]])
        np.testing.assert_allclose(F.helmert_transform(b, p, "coordinate_frame"), [[1, -1e-3, 0]])
        # point (0, 0, 2), ex = 1e-3: position vector takes +z towards -y
        q = np.array([[0.0, 0.0, 2.0]])
        bx = np.array([1.0, 0, 0, 0.5, 1e-3, 0, 0])
        np.testing.assert_allclose(
            F.helmert_transform(bx, q, "position_vector"), [[1.0, -3e-3, 3.0]]
        )

    def test_paper_eq13_is_coordinate_frame(self):
        ex, ey, ez = 1e-3, -2e-3, 3e-3
        # Lin et al. 2022, Eq. 13, entry by entry
        eq13 = np.array([[1, ez, -ey], [-ez, 1, ex], [ey, -ex, 1]])
        np.testing.assert_array_equal(F.helmert_matrix([ex, ey, ez], "coordinate_frame"), eq13)
        assert not np.allclose(F.helmert_matrix([ex, ey, ez], "position_vector"), eq13)

    def test_position_vector_is_linearised_active_rotation(self):
        e_rad = np.array([1e-4, -2e-4, 3e-4])
        r = F.rotation_from_euler_deg(np.rad2deg(e_rad))
        m_pv = F.helmert_matrix(e_rad, "position_vector")
        m_cf = F.helmert_matrix(e_rad, "coordinate_frame")
        # second-order agreement: |R - M| ~ |e|^2 ~ 1e-7
        assert np.abs(r - m_pv).max() < 2e-7
        assert np.abs(r.T - m_cf).max() < 2e-7
        assert np.abs(r - m_cf).max() > 1e-4

    def test_design_matrix_is_paper_eq15(self):
        x, y, z = 3.0, -4.0, 5.0
        m = F.helmert_design_matrix(np.array([[x, y, z]]), "coordinate_frame")
        eq15 = np.array([[1, 0, 0, x, 0, -z, y], [0, 1, 0, y, z, 0, -x], [0, 0, 1, z, -y, x, 0]])
        np.testing.assert_array_equal(m, eq15)

    @pytest.mark.parametrize("convention", F.HELMERT_CONVENTIONS)
    def test_fit_recovers_linear_model_exactly(self, rng, convention):
        src = rng.normal(scale=100.0, size=(6, 3))
        b = np.array([1.0, -2.0, 0.5, 3e-6, 1e-5, -2e-5, 3e-5])
        # data from the linearised model itself (Eq. 15): recovered to round-off
        dst = src + (F.helmert_design_matrix(src, convention) @ b).reshape(-1, 3)
        fit = F.helmert_fit(src, dst, convention)
        np.testing.assert_allclose(fit.params, b, rtol=1e-9, atol=1e-12)
        assert fit.dof == 11

    def test_fit_covariance_with_apriori_sigma(self, rng):
        src = rng.normal(scale=100.0, size=(5, 3))
        b = np.array([1.0, 2.0, 3.0, 1e-6, 1e-5, 2e-5, -1e-5])
        clean = src + (F.helmert_design_matrix(src, "position_vector") @ b).reshape(-1, 3)
        sigma = 1e-3
        noisy = clean + rng.normal(scale=sigma, size=(4000, *clean.shape))
        fit = F.helmert_fit(src, noisy, "position_vector", sigma_mm=sigma)
        spread = np.std(fit.params, axis=0)
        np.testing.assert_allclose(spread, fit.sigma[0], rtol=0.06)  # 4000 draws: ~1.1 % each

    def test_fit_needs_three_points_and_rejects_collinear(self):
        with pytest.raises(ShapeError, match="at least 3"):
            F.helmert_fit(np.zeros((2, 3)), np.zeros((2, 3)), "position_vector")
        line = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]])
        with pytest.raises(InputError, match="collinear"):
            F.helmert_fit(line, line, "position_vector")

    def test_unknown_convention(self):
        with pytest.raises(InputError, match="position_vector"):
            F.helmert_matrix([0, 0, 0], "bursa")  # type: ignore[arg-type]


@given(arrays(np.float64, (3, 3), elements=st.floats(-1e3, 1e3)))
def test_skew_is_cross_product(m):
    np.testing.assert_allclose(F.skew(m[0]) @ m[1], np.cross(m[0], m[1]), atol=1e-9)


# ------------------------------------------------------------------ compiled pose algebra

needs_numba = pytest.mark.skipif(
    not __import__("antenna_metrology._compiled", fromlist=["x"]).available(),
    reason="numba (the fast extra) is not installed",
)


def _random_poses(shape, rng):
    p = rng.normal(size=(*shape, 6)) * np.array([800.0, 800.0, 3000.0, 40.0, 25.0, 60.0])
    return p


def _numpy_path(monkeypatch):
    from antenna_metrology import _compiled

    monkeypatch.setattr(_compiled, "loaded", lambda: False)


@needs_numba
@pytest.mark.parametrize(
    "shape_b, shape_a",
    [((6,), (6,)), ((13, 6), (13, 6)), ((1, 6), (5, 6)), ((6,), (4, 6)), ((4, 6), (6,)),
     ((0, 6), (6,)), ((0, 6), (1, 6))],
)  # fmt: skip
def test_compiled_compose_and_invert_agree_with_numpy(shape_b, shape_a, monkeypatch):
    from antenna_metrology import _compiled

    assert _compiled.load()
    rng = np.random.default_rng(7)
    b, a = _random_poses(shape_b[:-1], rng), _random_poses(shape_a[:-1], rng)
    assert F._compiled_compose(b, a) is not None  # this shape takes the kernel
    got, got_inv = F.compose(b, a), F.invert(b)
    _numpy_path(monkeypatch)
    want, want_inv = F.compose(b, a), F.invert(b)
    assert got.shape == want.shape and got_inv.shape == want_inv.shape
    # the same arithmetic, the products summed in another order: translations of a few
    # metres agree to ~1e-12 mm (seen: 9e-13), angles to ~1e-13 deg (seen: 3e-14)
    np.testing.assert_allclose(got[..., :3], want[..., :3], rtol=0, atol=1e-11)
    np.testing.assert_allclose(got[..., 3:], want[..., 3:], rtol=0, atol=1e-12)
    np.testing.assert_allclose(got_inv[..., :3], want_inv[..., :3], rtol=0, atol=1e-11)
    np.testing.assert_allclose(got_inv[..., 3:], want_inv[..., 3:], rtol=0, atol=1e-12)


@needs_numba
def test_compiled_compose_keeps_numpys_gimbal_lock_nan_and_errors(monkeypatch):
    from antenna_metrology import _compiled

    assert _compiled.load()
    locked = np.array([[1.0, 2.0, 3.0, 10.0, 90.0, 0.0], [0.0, 0.0, 0.0, 0.0, -90.0, 30.0]])
    a = np.array([[5.0, 0.0, 0.0, 0.0, 0.0, 20.0], [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]])
    nan = np.array([[np.nan, 0, 0, 1.0, 2.0, 3.0], [0, 0, 0, np.nan, 0, 0]])
    got = F.compose(locked, np.zeros(6)), F.compose(nan, a), F.invert(nan), F.compose(locked, a)
    with pytest.raises(ValueError):  # rows that do not broadcast: numpy's error
        F.compose(locked, np.zeros((3, 6)))
    with pytest.raises(ShapeError, match=r"expected shape \(\.\.\., 6\)"):
        F.compose(np.zeros(5), np.zeros(6))
    _numpy_path(monkeypatch)
    want = F.compose(locked, np.zeros(6)), F.compose(nan, a), F.invert(nan), F.compose(locked, a)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(np.isnan(g), np.isnan(w))  # NaN where numpy's
        np.testing.assert_allclose(g, w, rtol=0, atol=1e-12, equal_nan=True)
    # at the lock (ry = +-90 deg) all of rx and rz is put in rx, as numpy's path does
    np.testing.assert_array_equal(got[0][:, 5], 0.0)
    np.testing.assert_allclose(np.abs(got[0][:, 4]), 90.0, rtol=0, atol=1e-12)
