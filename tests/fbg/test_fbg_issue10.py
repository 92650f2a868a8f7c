"""Issue 10 for the FBG chain: uncertainty, screening, redundancy, thermal, plausibility."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import antenna_metrology as am
from antenna_metrology import fbg as F
from antenna_metrology.errors import InputError
from antenna_metrology.twin.fbg_validation import seed_fbg


@pytest.fixture(scope="module")
def lab():
    sec = seed_fbg()  # eight gratings per leg
    st = F.StructureModel.from_config(sec)
    return sec, st, F.SensorModel.from_config(sec), F.PlatformModel.from_config(sec)


def test_sigma_against_monte_carlo_and_coverage(lab):
    _sec, st, se, pm = lab
    truth = F.solve_structure(st, [30.0])
    sim = F.simulate_readings(
        st, se, [30.0], wavelength_noise_pm=1.0, temperature_noise_k=0.1, repeats=300,
        seed=3, truth=truth,
    )  # fmt: skip
    # the read-out noise alone (the default adds the strain model's error: a bias)
    se0 = dataclasses.replace(se, model_error_fraction=0.0)
    r = F.solve_readings(se0, pm, sim.wavelengths, sim.temperatures, sim.elevations)
    ok = r.status == "ok"
    err = r.platform_displacement[ok] - truth.platform_displacement[0]
    err -= err.mean(0)  # the model error is a bias; this sigma is about the scatter
    sig = r.platform_displacement_sigma[ok]
    # the reported sigma against the scatter: 300 samples give a 4 % std of a std
    np.testing.assert_allclose(err.std(0), sig[0], rtol=0.2)
    cover = (np.abs(err) <= sig).mean(0)
    assert np.all((cover > 0.6) & (cover < 0.76)), cover  # 68.3 % expected
    m_err = r.mean_end_shift_mm[ok] - r.mean_end_shift_mm[ok].mean(0)
    np.testing.assert_allclose(m_err.std(0), r.mean_end_shift_sigma_mm[ok][0], rtol=0.2)


def test_hampel_spike_step_and_first_sample_glitch():
    rng = np.random.default_rng(0)
    v = rng.normal(scale=1.0, size=40)
    v[0] += 400.0  # glitch in the first sample
    v[10] += 400.0  # a 400 pm spike
    v[20:] += 520.0  # the paper's 0 -> 30 deg load step
    st = F.screen_series(v, noise=1.0)
    assert st[0] == "spike" and st[10] == "spike" and st[20] == "step"
    # nothing else flagged: no poisoning of later samples
    assert set(np.delete(st, [0, 10, 20]).tolist()) == {"ok"}


def test_lost_sensor_with_redundancy_leaves_the_leg_degraded(lab):
    _sec, st, _se, pm = lab
    eps = F.solve_structure(st, [45.0]).strain
    eps[0, 2] = np.nan
    r = F.solve_platform(pm, eps)
    assert r.leg_status[0].tolist() == ["degraded", "ok", "ok", "ok"] and r.status[0] == "ok"


def test_stuck_grating_identified_by_leave_one_out(lab):
    _sec, st, se, pm = lab
    truth = F.solve_structure(st, [45.0])
    noise = F.propagate_noise(se, pm)
    eps = truth.strain.copy()
    eps[0, 3] += 100e-6  # a grating 100 microstrain off
    r = F.solve_platform(pm, eps, pm.gravity_change([45.0]), noise=noise)
    assert r.leg_status[0, 0] == "degraded" and r.excluded_sensor[0, 0] == pm.sensor_names[3]
    assert np.abs(r.end_shift_mm[0, 0] - truth.end_shift_mm[0, 0]).max() < 0.01


def test_uniform_10_k_gives_the_elongation_and_no_twist(lab):
    _sec, st, se, pm = lab
    sim = F.simulate_readings(st, se, [0.0], temperature_c=se.reference_temperature_c + 10)
    r = F.solve_readings(se, pm, sim.wavelengths, sim.temperatures, sim.elevations)
    assert r.thermal == "removed"
    for j, leg in enumerate(pm.legs):
        # alpha_s dT L along the axis: 23e-6 x 10 x 1000 mm = 0.23 mm
        axial = r.end_shift_mm[0, j] @ leg.local2global[:, 0]
        assert axial == pytest.approx(23e-6 * 10 * leg.length_mm, rel=1e-6)
        assert np.abs(r.end_rotation_deg[0, j]).max() < 1e-9  # no twist, no bending
    np.testing.assert_allclose(r.platform_displacement, sim.truth.platform_displacement, atol=1e-9)


def test_self_weight_not_modelled_is_visible(lab):
    _sec, st, se, pm = lab
    sim = F.simulate_readings(st, se, [90.0])
    r = F.solve_readings(se, pm, sim.wavelengths, sim.temperatures)
    assert r.self_weight == "not modelled" and any("self-weight" in n for n in r.notes)
    r2 = F.solve_readings(se, pm, sim.wavelengths, sim.temperatures, sim.elevations)
    assert r2.self_weight == "modelled"


def test_implausible_inputs_with_hints(lab):
    _sec, st, se, pm = lab
    sim = F.simulate_readings(st, se, [0.0, 30.0, 60.0])
    el = dict(sim.elevations)
    el["elevation_deg"] = np.deg2rad(el["elevation_deg"])
    r = F.solve_readings(se, pm, sim.wavelengths, sim.temperatures, el)
    assert set(r.status.tolist()) == {"implausible"} and any("radians" in n for n in r.notes)
    tt = dict(sim.temperatures)
    tt["temperature_c"] = tt["temperature_c"] + 273.15
    ss = F.strains_from_wavelengths(
        se, sim.wavelengths["t_s"], sim.wavelengths["sensor"], sim.wavelengths["wavelength_nm"],
        temperatures=F.temperature_histories(tt["t_s"], tt["sensor"], tt["temperature_c"]),
    )  # fmt: skip
    assert set(ss.status.tolist()) == {"implausible"} and any("kelvin" in n for n in ss.notes)
    r3 = F.solve_strain_table(pm, [0.0] * 32, list(pm.sensor_names), [120.0] * 32)
    assert r3.status[0] == "unobservable" and any("microstrain" in n for n in r3.notes)


def test_input_errors(lab):
    _sec, st, se, pm = lab
    with pytest.raises(InputError, match="finite"):
        F.simulate_readings(st, se, [np.nan])
    with pytest.raises(InputError, match="wavelength_noise_pm"):
        F.simulate_readings(st, se, [0.0], wavelength_noise_pm=-1)
    with pytest.raises(InputError, match="frame 1"):
        F.solve_platform(pm, np.zeros((2, 32)), [[0, 0, 0], [np.nan, 0, 0]])
    cfg = am.load_example("seed-psd-experiment")
    for cls in (F.PlatformModel, F.SensorModel, F.StructureModel):
        with pytest.raises(InputError, match=r"no \[fbg\]"):
            cls.from_config(cfg.fbg)
    with pytest.raises(InputError, match="nope"):
        F.pivot_strains(pm, [0.0], ["nope"], [1e-6])
    assert "NoisePropagation(32 strains" in repr(F.propagate_noise(se, pm))
    assert "annotations" not in dir(F) and "solve_platform" in dir(F)


def test_drift_and_wrong_thermometer_show_in_the_chi2(lab):
    _sec, st, se, pm = lab
    truth = F.solve_structure(st, [45.0])
    sim = F.simulate_readings(
        st, se, [45.0], wavelength_noise_pm=1.0, temperature_noise_k=0.1, repeats=12,
        seed=5, truth=truth,
    )  # fmt: skip
    w = {k: np.array(v, copy=True) for k, v in sim.wavelengths.items()}
    sel = np.flatnonzero((w["sensor"] == "leg2-d") & (w["t_s"] >= 6))
    w["wavelength_nm"][sel] += 0.03 * (w["t_s"][sel] - 5)  # 30 pm per sample drift
    r = F.solve_readings(se, pm, w, sim.temperatures, sim.elevations)
    # before the drift every leg is ok; from 60 pm on the leg is refused: a fault of
    # a 0.8 L grating has nearly the residual signature of its station neighbours
    # (|cos| 0.99 for two redundant gratings), so leave-one-out finds several
    # candidates and the leg is "inconsistent" (not a wrong number), the pose
    # degraded from the other three legs
    assert (r.leg_status[:6] == "ok").all()
    late = r.leg_status[7:, 1]
    assert np.all((late == "inconsistent") | (r.excluded_sensor[7:, 1] == "leg2-d")), late
    assert set(r.status[7:].tolist()) <= {"degraded", "ok"}
    tt = {k: np.array(v, copy=True) for k, v in sim.temperatures.items()}
    tt["temperature_c"][tt["sensor"] == "leg3-t"] += 8.0  # a wrong thermometer on leg 3
    r = F.solve_readings(se, pm, sim.wavelengths, tt, sim.elevations)
    assert (r.leg_status[:, 2] != "ok").all() and (r.leg_status[:, [0, 1, 3]] == "ok").all()


def test_telescope_without_elevations_is_not_silent():
    cfg = am.load_example("telescope-110m")
    st, se = F.StructureModel.from_config(cfg.fbg), F.SensorModel.from_config(cfg.fbg)
    pm = F.PlatformModel.from_config(cfg.fbg)
    sim = F.simulate_readings(st, se, [90.0], wavelength_noise_pm=1.0, seed=0)
    r = F.solve_readings(se, pm, sim.wavelengths, sim.temperatures)
    # the legs' self-weight (28 % of the 53 mm shift) is model error: flagged, and
    # with the redundant gratings the chi2 refuses the legs instead of a wrong number
    assert r.self_weight == "not modelled" and r.notes
    assert r.status[0] != "ok" or np.allclose(
        r.mean_end_shift_mm[0], sim.truth.mean_end_shift_mm[0], atol=1.0
    )
    good = F.solve_readings(se, pm, sim.wavelengths, sim.temperatures, sim.elevations)
    assert good.status[0] == "ok" and good.self_weight == "modelled"


def test_load_step_0_to_30_deg_is_a_step_not_a_fault(lab):
    _sec, st, se, pm = lab
    truth = F.solve_structure(st, [0.0, 30.0])
    sim = F.simulate_readings(
        st, se, [0.0, 30.0], wavelength_noise_pm=1.0, temperature_noise_k=0.1, repeats=10,
        seed=2, truth=truth,
    )  # fmt: skip
    w = sim.wavelengths
    temps = F.temperature_histories(
        sim.temperatures["t_s"], sim.temperatures["sensor"], sim.temperatures["temperature_c"]
    )
    ss = F.strains_from_wavelengths(
        se, w["t_s"], w["sensor"], w["wavelength_nm"], temperatures=temps
    )
    # the gratings whose change exceeds step_pm (50 pm) are flagged step once, at t = 10
    assert set(ss.status.tolist()) <= {"ok", "step"}
    assert set(ss.t_s[ss.status == "step"].tolist()) == {10.0}
    r = F.solve_readings(se, pm, sim.wavelengths, sim.temperatures, sim.elevations)
    assert (r.status == "ok").all() and (r.leg_status == "ok").all()


def test_microstrain_matrix_and_missing_temperatures_say_so(lab):
    _sec, st, se, pm = lab
    r = F.solve_platform(pm, np.full((1, 32), 120.0))  # microstrain given as strain
    assert r.status[0] == "unobservable" and "microstrain" in r.notes[0]
    sim = F.simulate_readings(st, se, [0.0])
    r = F.solve_readings(se, pm, sim.wavelengths, None, sim.elevations)
    assert r.status[0] == "unobservable"
    assert any("without a temperature" in n for n in r.notes)


def test_covariance_per_frame_grows_with_a_lost_grating(lab):
    _sec, st, se, pm = lab
    noise = F.propagate_noise(se, pm, thermal=False, model_error_fraction=0.0)
    eps = np.repeat(F.solve_structure(st, [30.0]).strain, 2, axis=0)
    eps[1, 0] = np.nan  # frame 1 lost leg1-a
    r = F.solve_platform(pm, eps, pm.gravity_change([30.0, 30.0]), noise=noise)
    # frame 0: the all-sensor prediction exactly (linear map)
    np.testing.assert_allclose(r.platform_displacement_sigma[0], noise.platform_displacement_sigma)
    np.testing.assert_allclose(
        np.sqrt(np.diag(r.platform_displacement_covariance[0])), r.platform_displacement_sigma[0]
    )
    np.testing.assert_allclose(r.mean_end_shift_sigma_mm[0], noise.mean_end_shift_sigma_mm)
    # losing leg1-a adds variance (observed on every component; the fit is unweighted
    # least squares, so this is a property of this layout, not a theorem)
    assert np.all(
        r.platform_displacement_sigma[1] >= r.platform_displacement_sigma[0] * (1 - 1e-12)
    )
    assert r.platform_displacement_sigma[1].max() > r.platform_displacement_sigma[0].max()
