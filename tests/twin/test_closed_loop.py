"""The closed loop in the twin (FBG forward model -> iFEM -> hexapod)."""

from __future__ import annotations

import tomllib

import pytest

from antenna_metrology.config import example_text, parse_config
from antenna_metrology.errors import ConfigError
from antenna_metrology.twin.closed_loop import closed_loop


@pytest.fixture(scope="module")
def lab():
    return parse_config(tomllib.loads(example_text("seed-lab-compensation")))


def test_noise_free_correction_removes_most_of_the_sag(lab):
    res = closed_loop(lab, [0.0, 45.0, 90.0])
    assert [r.pitch_deg for r in res.rows] == [0.0, 45.0, 90.0]
    assert res.row(0.0).chains["fbg"].translation_mm == pytest.approx(0.0, abs=1e-9)
    for p in (45.0, 90.0):
        u, f = res.row(p).uncorrected, res.row(p).chains["fbg"]
        assert u.translation_mm > 0.1 and f.status == "ok"
        # what is left is the iFEM's model error (0.24 % of the end shifts) and
        # the linear strain model: < 1 % of the sag, a few arcsec
        assert f.translation_mm < 0.01 * u.translation_mm
        assert f.rotation_arcsec < 0.01 * u.rotation_arcsec
        assert f.in_range


def _predicted_residual(cfg, pitch_deg):
    """RMS translation (mm) and rotation (arcsec) of the subreflector after the FBG
    correction, by linear noise propagation, independent of the noisy simulation:
    strain covariance (1 pm, 0.1 K) -> platform displacement (the linear operator)
    -> subreflector residual (central differences through the hexapod command),
    plus the noise-free residual (the iFEM's model error) as a bias."""
    import numpy as np

    from antenna_metrology import fbg
    from antenna_metrology.frames import compose, pose_difference
    from antenna_metrology.hexapod import Hexapod, compensation_command

    sensors = fbg.SensorModel.from_config(cfg.fbg)
    structure = fbg.StructureModel.from_config(cfg.fbg)
    model = structure.platform
    hx = Hexapod.from_config(cfg.hexapod)
    noise = fbg.propagate_noise(sensors, model, wavelength_noise_pm=1.0, temperature_noise_k=0.1)
    g = model.linear_operator()
    cov_p = g @ noise.strain_covariance @ g.T  # (6, 6): mm, deg
    sim = fbg.simulate_readings(structure, sensors, [pitch_deg])
    true = sim.truth.platform_displacement[0]
    meas = fbg.solve_readings(
        sensors, model, sim.wavelengths, sim.temperatures, sim.elevations
    ).platform_displacement[0]
    f2a0 = model.platform2antenna_nominal
    s2a0 = compose(f2a0, hx.subreflector2platform_nominal)

    def residual(p):  # subreflector error (mm, deg) for a measured platform displacement p
        cmd = compensation_command(hx, f2a0, p)
        return pose_difference(s2a0, compose(compose(true, f2a0), cmd))

    bias = residual(meas)
    h = 1e-6
    jac = np.column_stack(
        [(residual(meas + h * e) - residual(meas - h * e)) / (2 * h) for e in np.eye(6)]
    )
    cov_r = jac @ cov_p @ jac.T
    t = np.sqrt(bias[:3] @ bias[:3] + np.trace(cov_r[:3, :3]))
    # small angles: the rotation angle's square is the sum of the three Euler squares
    r = np.sqrt(bias[3:] @ bias[3:] + np.trace(cov_r[3:, 3:])) * 3600.0
    return t, r


def test_noisy_correction_matches_linear_noise_propagation(lab):
    n = 40
    res = closed_loop(lab, [60.0], noise=True, repeats=n, seed=5)
    f = res.rows[0].chains["fbg"]
    t_pred, r_pred = _predicted_residual(lab, 60.0)
    # an RMS over n repeats of a 3-D error scatters by about 1 / sqrt(2 * 3 n) = 6.5 %
    # relative; 25 % is about 4 of those (observed 0.92-1.02 over seeds 1, 2, 5)
    assert f.translation_mm == pytest.approx(t_pred, rel=0.25)
    assert f.rotation_arcsec == pytest.approx(r_pred, rel=0.25)
    assert res.repeats == n and res.noise


def test_needs_both_sections():
    psd_only = parse_config(tomllib.loads(example_text("seed-psd-table2")))
    with pytest.raises(ConfigError, match=r"\[fbg\] and \[hexapod\]"):
        closed_loop(psd_only, [0.0])


def test_fbg_then_psd_reaches_the_psd_accuracy():
    # telescope scale: a 40 mm sag at 90 deg is far outside the PSDs' +-5 mm, the
    # FBG correction leaves a few tenths of a mm, the PSDs then see that and the
    # hexapod trims it to the PSD's own noise (CRLB: 0.3 / 0.3 / 4.5 um, 2.2")
    cfg = parse_config(tomllib.loads(example_text("telescope-110m")))
    res = closed_loop(cfg, [90.0], noise=True, repeats=10)
    row = res.rows[0].chains
    assert row["psd"].status == "not measured"  # PSD alone cannot see the sag
    assert row["psd"].translation_mm is None
    assert row["fbg"].translation_mm > 0.1
    assert row["fbg+psd"].translation_mm < 0.015
    assert row["fbg+psd"].rotation_arcsec < 8.0


def test_as_dict_is_the_cli_json(lab):
    import json

    doc = closed_loop(lab, [0.0, 90.0]).as_dict()
    assert json.loads(json.dumps(doc, allow_nan=False)) == doc
    assert doc["noise"] is False and doc["repeats"] == 1
    row = doc["rows"][1]
    assert set(row) == {"pitch_deg", "uncorrected", "fbg"}
    assert set(row["fbg"]) == {
        "status",
        "translation_mm",
        "rotation_arcsec",
        "in_range",
        "max_strut_change_mm",
        "lengths_mm",
        "violations",
    }
    assert row["pitch_deg"] == 90.0 and row["fbg"]["status"] == "ok"
    assert row["uncorrected"]["translation_mm"] > 100 * row["fbg"]["translation_mm"]


def test_a_command_beyond_the_limits_is_refused_not_scored_as_applied():
    # review 5: with a 1 mm stroke every strut command at pitch 90 is out of range; the
    # commander never sends it, so the residual is the uncorrected error (not 1e-12 mm)
    import tomllib

    from antenna_metrology.config import example_text, parse_config

    doc = tomllib.loads(example_text("telescope-110m"))
    doc["hexapod"]["limits"]["stroke_mm"] = 1.0
    cfg = parse_config(doc)
    row = closed_loop(cfg, [90.0], noise=False).rows[0]
    for name in ("fbg", "fbg+psd"):
        r = row.chains[name]
        assert r.status == "refused (out of range)" and r.in_range is False
        assert r.translation_mm == pytest.approx(row.uncorrected.translation_mm, rel=1e-12)
