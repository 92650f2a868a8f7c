"""Review findings: a wrong thermometer is never blamed on a grating; a constant bias is caught."""

from __future__ import annotations

import numpy as np
import pytest

from antenna_metrology import fbg as F
from antenna_metrology.twin.fbg_validation import seed_fbg


@pytest.fixture(scope="module")
def lab():
    sec = seed_fbg()
    st, se = F.StructureModel.from_config(sec), F.SensorModel.from_config(sec)
    pm = F.PlatformModel.from_config(sec)
    truth = F.solve_structure(st, [45.0])
    sim = F.simulate_readings(
        st, se, [45.0], wavelength_noise_pm=1.0, temperature_noise_k=0.1, repeats=20,
        seed=3, truth=truth,
    )  # fmt: skip
    return se, pm, sim


def test_wrong_thermometer_is_suspected_not_a_grating(lab):
    se, pm, sim = lab
    for dk, which in ((5.0, ["leg1-t"]), (10.0, ["leg1-t", "leg2-t", "leg3-t", "leg4-t"])):
        tt = {k: np.array(v, copy=True) for k, v in sim.temperatures.items()}
        tt["temperature_c"][np.isin(tt["sensor"], which)] += dk
        r = F.solve_readings(se, pm, sim.wavelengths, tt, sim.elevations)
        legs = [pm.leg_index(t.split("-")[0]) for t in which]
        # before the fix: leg1-g (healthy) excluded in 20 of 20 frames, the leg
        # "degraded" and the platform ok with a 2-17 sigma bias
        assert (r.excluded_sensor[:, legs] == "").all()
        assert (r.leg_status[:, legs] == "inconsistent").all()
        for j, t in zip(legs, which, strict=True):
            assert all(t in s.split() for s in r.suspect_sensor[:, j])
            assert any(f"temperature sensor {t} suspect" in n for n in r.notes)
        assert "ok" not in set(r.status.tolist())


def test_constant_bias_is_not_silent(lab):
    se, pm, sim = lab
    noise = F.propagate_noise(se, pm)
    for sensor in ("leg1-a", "leg1-b", "leg1-h"):
        w = {k: np.array(v, copy=True) for k, v in sim.wavelengths.items()}
        w["wavelength_nm"][w["sensor"] == sensor] += 0.020  # a 20 pm calibration bias from t = 0
        r = F.solve_readings(se, pm, w, sim.temperatures, sim.elevations, noise=noise)
        j = pm.leg_index(sensor.split("-")[0])
        # the single-frame noncentrality of 20 pm is 19 (a), 28 (b), 129 (h)
        # against a threshold of chi2(2) at 1e-4 = 18.4: before the fix 6 of 20
        # frames had every leg ok and were 5-9 sigma off. Over the run the
        # noncentrality is 20x: every frame is caught (the grating excluded when
        # its residual is distinct, as leg1-h's; else the leg inconsistent)
        bad = r.leg_status[:, j]
        assert ((bad == "inconsistent") | (r.excluded_sensor[:, j] == sensor)).all(), bad
        assert not (r.excluded_sensor[:, j] == "").all() or (bad == "inconsistent").all()
    # clean: the run test adds one test per leg at p = 1e-4; nothing is flagged
    r = F.solve_readings(se, pm, sim.wavelengths, sim.temperatures, sim.elevations, noise=noise)
    assert (r.leg_status == "ok").all()
    w = {k: np.array(v, copy=True) for k, v in sim.wavelengths.items()}
    w["wavelength_nm"][w["sensor"] == "leg1-b"] += 0.020
    off = F.solve_readings(se, pm, w, sim.temperatures, sim.elevations, noise=noise, run_chi2=False)
    assert (off.leg_status[:, 0] == "ok").any()  # the per-frame test alone misses some


def test_placement_names_alike_residuals(lab):
    _se, pm, _sim = lab
    from antenna_metrology.fbg.placement import ALIKE_COS, placement

    leg = placement(pm).legs["leg1"]
    # a wrong thermometer leaves exactly leg1-g's residual (|cos| 1.000 observed):
    # indistinguishable by the layout, so neither is ever blamed alone
    assert leg.alike["leg1-g"][0] == "temperature" and leg.alike["leg1-g"][1] > 0.999
    assert leg.alike["leg1-h"][1] < ALIKE_COS  # the one distinct signature (0.80)
    assert "leg1-g like temperature" in leg.fault_note


def test_slow_drift_frames_that_pass_alone_are_caught(lab):
    se, pm, sim = lab
    w = {k: np.array(v, copy=True) for k, v in sim.wavelengths.items()}
    sel = w["sensor"] == "leg1-a"
    w["wavelength_nm"][sel] += 0.010 * w["t_s"][sel]  # 10 pm/s from t = 0
    r = F.solve_readings(se, pm, w, sim.temperatures, sim.elevations)
    # frame 2 (20 pm, single-frame noncentrality 19) passed alone (chi2 8.9) and
    # was 6.3 sigma off; the run names leg1-a and its removal lowers that
    # frame's chi2 by 8.7 > chi2(1) at 1 % = 6.6: left out there too
    late = r.t_s >= 2
    assert (r.excluded_sensor[late, 0] == "leg1-a").all() or (
        r.leg_status[late, 0] == "inconsistent"
    ).all()
    assert (r.leg_status[~late, 0] == "ok").all()  # 0 and 10 pm: nothing to see
