"""The platform solve (Zhao et al. Eq. 8-15, 18, A1): faults, batch entry points, typed result."""

from __future__ import annotations

import json

import numpy as np
import pytest

from antenna_metrology import fbg as F
from antenna_metrology.errors import InputError, ShapeError
from antenna_metrology.frames import POSE_FIELDS, compose


@pytest.fixture(scope="module")
def truth(structure):
    # pitch 0 is the reference (zero), 45 and 90 deg with the legs' self-weight
    return F.solve_structure(structure, [0.0, 45.0, 90.0])


def test_solve_with_self_weight_matches_the_forward_model(model, truth):
    r = F.solve_platform(model, truth.strain, model.gravity_change(truth.pitch_deg))
    largest = np.abs(truth.end_shift_mm).max()
    # 0.24 % of the largest shift is the documented surface-shear modelling error
    # (docs/fbg.md; observed 0.236 % here); 0.5 % is twice that, never a factor of ten
    assert np.abs(r.end_shift_mm - truth.end_shift_mm).max() < 0.005 * largest
    # end-node rotations: observed 0.41 % of the largest (the same shear modelling)
    rot_largest = np.abs(truth.end_rotation_deg).max()
    assert np.abs(r.end_rotation_deg - truth.end_rotation_deg).max() < 0.01 * rot_largest
    np.testing.assert_allclose(r.end_shift_mm[0], 0.0, atol=1e-12)  # the reference state
    assert r.status.tolist() == ["ok"] * 3 and r.sensors_used.tolist() == [24] * 3


def test_rigid_pose_and_eq18_mean_are_distinct_but_related(model, truth):
    r = F.solve_platform(model, truth.strain, model.gravity_change(truth.pitch_deg))
    np.testing.assert_allclose(r.mean_end_shift_mm, r.end_shift_mm.mean(1), atol=1e-15)
    # Umeyama's translation is mean(dst) - R mean(src): the displaced platform
    # origin (the end nodes' centroid at rest) moves by exactly the Eq. 18 mean
    np.testing.assert_allclose(
        r.platform2antenna[:, :3] - r.platform2antenna_nominal[:3], r.mean_end_shift_mm, atol=1e-9
    )
    np.testing.assert_allclose(
        r.platform2antenna, compose(r.platform_displacement, model.platform2antenna_nominal)
    )
    # the rigid motion about the global origin is not the mean shift: at 90 deg
    # the tilt rx times the platform height adds to y
    height = model.platform2antenna_nominal[2]
    dy = r.platform_displacement[2, 1] - r.mean_end_shift_mm[2, 1]
    assert dy == pytest.approx(np.deg2rad(r.platform_displacement[2, 3]) * height, rel=0.01)


def test_station_form_agrees_without_self_weight(section):
    # Eq. 8 alone at each station needs six independent sensors there: three
    # axial (theta 0, 120, 240) and three at 45 deg (theta 60, 180, 300) at L/5
    # and 4L/5 on every leg; no load assumption, end-loaded legs
    sensors = []
    for leg in section.legs:
        for xf in (0.2, 0.8):
            for k, th in enumerate((0, 60, 120, 180, 240, 300)):
                sensors.append(
                    section.sensors[0].model_copy(
                        update={
                            "name": f"{leg.name}-{xf}-{th}",
                            "leg": leg.name,
                            "x_frac": xf,
                            "theta_deg": float(th),
                            "beta_deg": 45.0 if k % 2 else 0.0,
                        }
                    )
                )
    f2 = section.model_copy(update={"sensors": sensors})
    truth = F.solve_structure(F.StructureModel.from_config(f2), [45.0], self_weight=False)
    largest = np.abs(truth.end_shift_mm).max()
    for form in ("station", "end-load"):
        model = F.PlatformModel.from_config(f2, form)
        assert all(leg.condition() < 100 for leg in model.legs)
        r = F.solve_platform(model, truth.strain)
        err = np.abs(r.end_shift_mm - truth.end_shift_mm).max()
        assert err / largest < 0.005, form


def test_broken_sensor_resolved_or_unobservable(model):
    eps = np.random.default_rng(0).normal(size=(3, 24)) * 1e-5
    eps[1, 0] = np.nan  # one sensor of leg 1 lost: 5 left < 6 parameters
    eps[2, 6:8] = np.nan
    eps[2, 0] = np.nan  # and leg 1 too: two legs left, which cannot fix 6 DOF
    r = F.solve_platform(model, eps)
    # leg 1 unobservable: the pose from the three other legs (they fix the 6 DOF)
    assert r.status.tolist() == ["ok", "degraded", "unobservable"]
    assert r.leg_status[1].tolist() == ["unobservable", "ok", "ok", "ok"]
    assert np.isfinite(r.platform_displacement[1]).all() and np.isnan(r.mean_end_shift_mm[1]).all()
    assert np.isnan(r.platform_displacement[2]).all()
    assert np.isnan(r.end_shift_mm[1, 0]).all() and np.isfinite(r.end_shift_mm[1, 1:]).all()
    # used strains: an unobservable leg's remaining ones are not used
    assert r.sensors_used.tolist() == [24, 18, 12]


def test_redundant_leg_survives_a_broken_sensor(section):
    # seven sensors on leg 1: losing one keeps it observable ("degraded")
    extra = section.sensors[0].model_copy(
        update={"name": "leg1-g", "theta_deg": 60.0, "beta_deg": -45.0, "x_frac": 0.5}
    )
    f2 = section.model_copy(update={"sensors": [*section.sensors, extra]})
    model = F.PlatformModel.from_config(f2)
    truth = F.solve_structure(F.StructureModel.from_config(f2), [60.0], self_weight=False)
    eps = np.repeat(truth.strain, 2, axis=0)
    eps[1, model.sensor_index("leg1-d")] = np.nan
    r = F.solve_platform(model, eps)
    assert r.status.tolist() == ["ok", "ok"] and r.leg_status[1, 0] == "degraded"
    # the end-load model is exact without self-weight up to the 0.24 % surface-shear
    # modelling error; losing one of seven sensors must stay within 1 %
    np.testing.assert_allclose(
        r.end_shift_mm[1, 0], truth.end_shift_mm[0, 0], atol=0.01 * np.abs(truth.end_shift_mm).max()
    )


def test_station_form_with_three_sensors_per_station_is_unobservable(section):
    # Table 1 has three sensors per station: Eq. 8 alone cannot give six section
    # strains there, so the station form must refuse, not return a guess
    model = F.PlatformModel.from_config(section, "station")
    r = F.solve_platform(model, np.full((1, 24), 1e-5))
    assert r.status.tolist() == ["unobservable"]
    assert (r.leg_status == "unobservable").all()
    axial = F.PlatformModel.from_config(
        section.model_copy(
            update={"sensors": [s.model_copy(update={"beta_deg": 0.0}) for s in section.sensors]}
        )
    )
    assert F.solve_platform(axial, np.full((1, 24), 1e-5)).status.tolist() == ["unobservable"]


def test_shapes_are_checked(model):
    with pytest.raises(ShapeError, match=r"expected shape \(frames, 24\), got \(2, 5\)"):
        F.solve_platform(model, np.zeros((2, 5)))
    with pytest.raises(ShapeError, match="gravity_change_m_s2"):
        F.solve_platform(model, np.zeros((2, 24)), np.zeros((3, 3)))
    with pytest.raises(ShapeError, match="t_s"):
        F.solve_platform(model, np.zeros((2, 24)), t_s=[0.0])
    assert F.solve_platform(model, np.zeros(24)).n_frames == 1


def test_strain_table_equals_the_matrix_solve(model, truth):
    # long rows in shuffled order, one row flagged: the same as the matrix form
    f, m = truth.strain.shape
    t = np.repeat([10.0, 20.0, 30.0], m)
    names = np.tile(np.array(model.sensor_names, dtype=object), f)
    vals = truth.strain.ravel()
    status = np.full(t.size, "ok", dtype=object)
    status[m + 3] = "spike"
    order = np.random.default_rng(1).permutation(t.size)
    r = F.solve_strain_table(
        model,
        t[order],
        names[order],
        vals[order],
        status[order],
        elevation_t_s=[30.0, 10.0, 20.0],
        elevation_deg=[90.0, 0.0, 45.0],
    )
    eps = truth.strain.copy()
    eps[1, 3] = np.nan
    want = F.solve_platform(model, eps, model.gravity_change([0.0, 45.0, 90.0]))
    np.testing.assert_array_equal(r.t_s, [10.0, 20.0, 30.0])
    np.testing.assert_allclose(r.platform_displacement, want.platform_displacement, atol=1e-12)
    # leg 1 lost a sensor at t = 20: the pose from the other three legs
    assert r.status.tolist() == ["ok", "degraded", "ok"]
    with pytest.raises(InputError, match=r"legX-a"):
        F.solve_strain_table(model, [0.0], ["legX-a"], [0.0])
    with pytest.raises(InputError, match="no elevation at t_s = 20"):
        F.solve_strain_table(
            model, t, names, vals, elevation_t_s=[10.0, 30.0], elevation_deg=[0, 0]
        )


def test_tables_and_json(model, truth):
    r = F.solve_platform(model, truth.strain, t_s=[0.0, 1.0, 2.0])
    poses = r.poses_table()
    assert list(poses)[:9] == ["frame", "t_s", *POSE_FIELDS, "status"]
    assert list(poses)[9:15] == ["s" + k for k in POSE_FIELDS]  # NaN: no noise model given
    assert list(poses)[15:] == [f"{p}mean_end_shift_{c}_mm" for c in "xyz" for p in ("", "s")]
    np.testing.assert_array_equal(poses["ry_deg"], r.platform_displacement[:, 4])
    legs = r.legs_table()
    assert legs["leg"].tolist()[:5] == ["leg1", "leg2", "leg3", "leg4", "leg1"]
    np.testing.assert_array_equal(legs["y_mm"], r.end_shift_mm[..., 1].ravel())
    np.testing.assert_array_equal(legs["rz_deg"], r.end_rotation_deg[..., 2].ravel())
    row = r.frame_summary(2)
    assert row["t_s"] == 2.0 and row["mean_end_shift_mm"] == r.mean_end_shift_mm[2].tolist()
    assert row["x_mm"] == r.platform_displacement[2, 0]
    with pytest.raises(InputError, match="frame 3"):
        r.frame_summary(3)
    doc = json.loads(json.dumps(r.as_dict(), allow_nan=False))
    assert doc["end_shift_mm"][2][0] == r.end_shift_mm[2, 0].tolist()
    assert doc["status"] == ["ok"] * 3


def test_leg_deflection_ends_at_the_end_node(model, truth):
    r = F.solve_platform(model, truth.strain, model.gravity_change(truth.pitch_deg))
    d = F.leg_deflection(model, r, n_elements=10)
    assert d.shift_mm.shape == (3, 4, 11, 3) and d.x_mm.shape == (4, 11)
    np.testing.assert_allclose(d.shift_global_mm[:, :, 0], 0.0, atol=1e-15)  # clamped base
    # the higher-order element is exact for end loads: the fine mesh ends where the
    # one-element solve ends (round-off), the self-weight term included
    np.testing.assert_allclose(d.shift_global_mm[:, :, -1], r.end_shift_mm, atol=1e-9)
    np.testing.assert_allclose(d.x_mm[:, -1], [leg.length_mm for leg in model.legs])
    # local and global agree through each leg's frame
    for j, leg in enumerate(model.legs):
        np.testing.assert_allclose(
            d.shift_global_mm[:, j], d.shift_mm[:, j] @ leg.local2global.T, atol=1e-12
        )


# ---------------------------------------------------------------- the model error term


def test_the_model_error_goes_into_every_frames_covariance(model, sensors, truth):
    """``model_error_fraction`` f adds (f |t|)^2 / 3 to each translation's variance and
    (f |r|)^2 / 3 to each rotation's (t, r: the frame's solved displacement), and
    nothing off the diagonal; the mean end shift likewise; f = 0 is the noise alone."""
    g = model.gravity_change(truth.pitch_deg)
    n0 = F.propagate_noise(sensors, model, thermal=False, model_error_fraction=0.0)
    n1 = F.propagate_noise(sensors, model, thermal=False, model_error_fraction=0.004)
    assert n1.model_error_fraction == 0.004
    # the summary sigmas stay the read-out noise's (the Monte Carlo checks use them)
    np.testing.assert_array_equal(n1.platform_displacement_sigma, n0.platform_displacement_sigma)
    r0 = F.solve_platform(model, truth.strain, g, noise=n0)
    r1 = F.solve_platform(model, truth.strain, g, noise=n1)
    np.testing.assert_array_equal(r1.platform_displacement, r0.platform_displacement)
    d = r0.platform_displacement
    want = np.repeat(
        np.stack([np.linalg.norm(d[:, :3], axis=1) ** 2, np.linalg.norm(d[:, 3:], axis=1) ** 2], 1),
        3,
        axis=1,
    ) * (0.004**2 / 3)
    added = r1.platform_displacement_covariance - r0.platform_displacement_covariance
    np.testing.assert_allclose(np.diagonal(added, axis1=1, axis2=2), want, rtol=1e-9, atol=1e-18)
    off = ~np.eye(6, dtype=bool)
    np.testing.assert_allclose(added[:, off], 0.0, atol=1e-18)
    np.testing.assert_allclose(
        r1.platform_displacement_sigma**2, np.diagonal(r1.platform_displacement_covariance, 0, 1, 2)
    )
    m = r0.mean_end_shift_mm
    np.testing.assert_allclose(
        r1.mean_end_shift_sigma_mm**2 - r0.mean_end_shift_sigma_mm**2,
        np.repeat(np.linalg.norm(m, axis=1)[:, None] ** 2 * (0.004**2 / 3), 3, axis=1),
        rtol=1e-9, atol=1e-18,
    )  # fmt: skip
    # the reference state (pitch 0): no displacement, no model error (to rounding)
    np.testing.assert_allclose(
        r1.platform_displacement_sigma[0], r0.platform_displacement_sigma[0], rtol=1e-12
    )
    # no noise model: no sigma at all, the term does not invent one
    assert np.isnan(F.solve_platform(model, truth.strain, g).platform_displacement_sigma).all()


@pytest.mark.parametrize("bad", [-0.001, float("nan"), float("inf")])
def test_a_bad_model_error_fraction_is_refused_by_name(model, sensors, bad):
    with pytest.raises(InputError, match="model_error_fraction"):
        F.propagate_noise(sensors, model, model_error_fraction=bad)


@pytest.mark.parametrize("example", ["lab", "telescope-110m"])
def test_the_default_model_error_covers_the_inverse_models_own_error(example):
    """Against the forward model (PyNiteFEA with the Saint-Venant surface shear, which the
    iFEM's Timoshenko kinematics do not share), noise-free: the inverse element's error
    vector is proportional to the displacement, and the configured default fraction
    (0.4 %) is its size. Observed |e_t|/|t| 0.268 % (lab) and 0.369 % (telescope) at every
    pitch, |e_r|/|r| 0.280 % and 0.385-0.435 % (the telescope's grows towards the
    horizon, 9 % past the default at pitch 85 deg)."""
    from antenna_metrology.config import load_example
    from antenna_metrology.twin.fbg_validation import seed_fbg

    sec = seed_fbg() if example == "lab" else load_example(example).fbg
    f = F.SensorModel.from_config(sec).model_error_fraction
    assert f == 0.004  # the schema's default (docs/fbg.md, "Model error")
    st, pm = F.StructureModel.from_config(sec), F.PlatformModel.from_config(sec)
    pitch = np.array([10.0, 30.0, 45.0, 60.0, 85.0])
    tr = F.solve_structure(st, pitch)
    r = F.solve_platform(pm, tr.strain, pm.gravity_change(pitch))
    e = r.platform_displacement - tr.platform_displacement
    d = tr.platform_displacement
    rel_t = np.linalg.norm(e[:, :3], axis=1) / np.linalg.norm(d[:, :3], axis=1)
    rel_r = np.linalg.norm(e[:, 3:], axis=1) / np.linalg.norm(d[:, 3:], axis=1)
    # within 0.5x-1.1x of the default: stated, not inflated tenfold, nor a tenth of it
    assert np.all((rel_t > 0.5 * f) & (rel_t < 1.1 * f)), rel_t
    assert np.all((rel_r > 0.5 * f) & (rel_r < 1.1 * f)), rel_r


@pytest.mark.parametrize("bad", [0.5, 0.7, True, "0.1", [0.01], None])
def test_the_api_takes_the_model_error_fraction_as_the_configuration_does(model, sensors, bad):
    # 0.5 and up, booleans, strings and lists are refused by the configuration: by the
    # function too, naming the parameter (a list had raised numpy's TypeError, 0.7 had
    # given a sigma 26x the read-out noise's)
    if bad is None:  # None: the configured value (0.004)
        assert F.propagate_noise(sensors, model, model_error_fraction=bad).model_error_fraction
        return
    with pytest.raises(InputError, match="model_error_fraction: expected a finite number"):
        F.propagate_noise(sensors, model, model_error_fraction=bad)
