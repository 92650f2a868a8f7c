"""Streaming FBG chain: chunked = whole-file, resume from state() = one stream."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from antenna_metrology import fbg as F
from antenna_metrology.errors import InputError
from antenna_metrology.fbg.sensors import TemperatureChannel
from antenna_metrology.fbg.stream import _concat
from antenna_metrology.twin.fbg_validation import seed_fbg

CHUNKS = (1, 7, 37, 10**6)  # 1, primes (37 splits an instant of 32 or 36 gratings), > file


@pytest.fixture(scope="module")
def sec():
    return seed_fbg()


def _noisy(se, seed, n_t=18, fbg_temps=False):
    """Long wavelength rows, time order, with noise, a step, spikes, lost,
    implausible (micrometres) and missing rows: every screening status."""
    rng = np.random.default_rng(seed)
    names = list(se.strain_names) + [c.name for c in se.temperature if c.kind == "fbg"]
    lam0 = {c.name: c.wavelength_ref_nm for c in se.strain}
    lam0.update({c.name: c.wavelength_ref_nm for c in se.temperature if c.kind == "fbg"})
    t = np.arange(n_t) * 0.5
    T, S = np.repeat(t, len(names)), np.tile(np.array(names, object), n_t)
    L = np.array([lam0[s] for s in S]) + rng.normal(0, 0.001, S.size)
    L += np.where(T > 4, 0.2, 0.0)  # a load step (200 pm) on every grating
    k = rng.random(S.size)
    L[k < 0.03] += 0.5  # spikes
    L[(k >= 0.03) & (k < 0.05)] = np.nan  # lost
    L[(k >= 0.05) & (k < 0.06)] *= 1e-3  # micrometres: implausible
    keep = rng.random(S.size) > 0.05
    return T[keep], S[keep], L[keep]


def _chunked(make, T, S, L, cs):
    st = make(None)
    parts = []
    for i in range(0, T.size, cs):
        parts.append(st.process(T[i : i + cs], S[i : i + cs], L[i : i + cs]))
        if i == (T.size // cs // 2) * cs:  # half way: resume from the state, via JSON
            st = make(json.loads(json.dumps(st.state())))
    parts.append(st.finish())
    return _concat(parts)


def _same_strains(a, b):
    for k in ("t_s", "strain", "delta_t_k"):
        x, y = getattr(a, k), getattr(b, k)
        assert x.shape == y.shape and np.array_equal(x, y, equal_nan=True), k
    for k in ("sensor", "status", "is_strain_sensor"):
        assert (getattr(a, k) == getattr(b, k)).all(), k
    assert a.notes == b.notes


@pytest.mark.parametrize("fbg_temps", [False, True])
@pytest.mark.parametrize("reference", ["config", "first"])
def test_strain_stream_equals_whole_file(sec, fbg_temps, reference):
    se = F.SensorModel.from_config(sec)
    temps = None
    if fbg_temps:  # the thermometers become FBG temperature sensors (in the stream)
        tch = tuple(
            TemperatureChannel(c.name, "fbg", 1560.0 + i, 10.0)
            for i, c in enumerate(se.temperature)
        )
        se = replace(se, temperature=tch)
    else:
        tt = np.arange(0, 20, 0.7)
        temps = {c.name: (tt, 20 + np.sin(tt)) for c in se.temperature}
    T, S, L = _noisy(se, seed=2, fbg_temps=fbg_temps)
    whole = F.strains_from_wavelengths(se, T, S, L, temperatures=temps, reference=reference)
    got = set(whole.status.tolist())
    assert {"ok", "step", "spike", "lost", "implausible"} <= got  # every verdict is exercised

    def make(state):
        return F.StrainStream(se, temperatures=temps, reference=reference, state=state)

    for cs in CHUNKS:
        _same_strains(whole, _chunked(make, T, S, L, cs))


def test_strain_stream_wide_and_order(sec):
    se = F.SensorModel.from_config(sec)
    names = se.strain_names
    t = np.arange(20) * 1.0
    lam = np.array([c.wavelength_ref_nm for c in se.strain]) + np.zeros((t.size, 1))
    temps = {c.name: (t, np.full(t.size, 21.0)) for c in se.temperature}
    s = F.StrainStream(se, temperatures=temps)
    a = _concat([s.process_wide(t[:7], lam[:7], names), s.process_wide(t[7:], lam[7:], names),
                 s.finish()])  # fmt: skip
    b = F.strains_from_wavelengths(
        se, np.repeat(t, len(names)), np.tile(np.array(names, object), t.size), lam.ravel(),
        temperatures=temps,
    )  # fmt: skip
    _same_strains(a, b)
    with pytest.raises(InputError, match="earlier than the previous batch"):
        s2 = F.StrainStream(se, temperatures=temps)
        s2.process_wide(t[5:], lam[5:], names)
        s2.process_wide(t[:5], lam[:5], names)


@pytest.fixture(scope="module")
def drift(sec):
    """Seed lab (8 gratings per leg: the chi2 and the run test apply), a slow drift
    on leg1-a that only the run test catches (tests/fbg/test_fbg_review3.py)."""
    st, se = F.StructureModel.from_config(sec), F.SensorModel.from_config(sec)
    pm = F.PlatformModel.from_config(sec)
    sim = F.simulate_readings(st, se, [45.0], wavelength_noise_pm=1.0, temperature_noise_k=0.1,
                              repeats=20, seed=3)  # fmt: skip
    w = {k: np.array(v, copy=True) for k, v in sim.wavelengths.items()}
    sel = w["sensor"] == "leg1-a"
    w["wavelength_nm"][sel] += 0.010 * w["t_s"][sel]
    temps = F.temperature_histories(
        *(sim.temperatures[k] for k in ("t_s", "sensor", "temperature_c"))
    )
    tab = F.strains_from_wavelengths(se, w["t_s"], w["sensor"], w["wavelength_nm"],
                                     temperatures=temps).strain_table()  # fmt: skip
    return se, pm, sim, tab


def _platform_chunked(pm, kw, tab, cs, resume=True):
    cols = [tab[k] for k in ("t_s", "sensor", "strain", "status", "delta_t_k")]
    n = cols[0].size
    first = F.PlatformStream(pm, stats_only=True, **kw)
    for i in range(0, n, cs):
        first.process(*(c[i : i + cs] for c in cols))
    first.finish()
    dec = first.decision()
    st = F.PlatformStream(pm, run_decision=dec, **kw)
    parts = []
    for i in range(0, n, cs):
        parts.append(st.process(*(c[i : i + cs] for c in cols)))
        if resume and i == (n // cs // 2) * cs:
            st = F.PlatformStream(pm, run_decision=dec, state=json.loads(json.dumps(st.state())),
                                  **kw)  # fmt: skip
    parts.append(st.finish())
    return [p for p in parts if p is not None], dec


def test_platform_stream_equals_whole_file(drift):
    se, pm, sim, tab = drift
    kw = dict(
        noise=F.propagate_noise(se, pm),
        chi2_p_value=se.chi2_p_value,
        elevation_t_s=sim.elevations["t_s"],
        elevation_deg=sim.elevations["elevation_deg"],
    )
    whole = F.solve_strain_table(pm, tab["t_s"], tab["sensor"], tab["strain"], tab["status"],
                                 delta_t_k=tab["delta_t_k"], **kw)  # fmt: skip
    # the run test decides this case (leg1-a excluded late, or leg1 inconsistent)
    assert (whole.excluded_sensor[:, 0] == "leg1-a").any() or (
        whole.leg_status[:, 0] == "inconsistent"
    ).any()
    for cs in (1, 31, 32, 45, 10**6):  # 45 splits an instant of 32 gratings
        parts, _ = _platform_chunked(pm, kw, tab, cs)
        assert sum(p.n_frames for p in parts) == whole.n_frames
        frames = np.concatenate([p.first_frame + np.arange(p.n_frames) for p in parts])
        assert (frames == np.arange(whole.n_frames)).all()
        for k in ("status", "leg_status", "excluded_sensor", "suspect_sensor", "chi2_dof"):
            got = np.concatenate([getattr(p, k) for p in parts])
            assert (got == getattr(whole, k)).all(), (cs, k)
        # per frame the same arithmetic on fewer rows: the matrix products may round
        # differently in the last bits (BLAS blocking), nothing more. A solve rounds
        # relative to its whole solution vector (about cond * eps * |x|), not to each
        # component: a small rz beside 4 mm of y differed by 1.2e-14 deg (2.6e-12 of
        # itself) on one machine, so the 6-DOF rows are held to 1e-12 of the frame's
        # largest component (4e-12 there), the scalars to 1e-12 of themselves
        for k in ("platform_displacement", "platform_displacement_sigma"):
            got = np.concatenate([getattr(p, k) for p in parts])
            want = getattr(whole, k)
            assert (np.isnan(got) == np.isnan(want)).all(), (cs, k)
            scale = np.nanmax(np.abs(want), axis=-1, keepdims=True)
            err = np.where(np.isnan(want), 0.0, np.abs(got - want))
            assert (err <= 1e-12 * scale + 1e-15).all(), (cs, k, float(np.nanmax(err / scale)))
        for k in ("chi2", "mean_end_shift_mm"):
            got = np.concatenate([getattr(p, k) for p in parts])
            np.testing.assert_allclose(got, getattr(whole, k), rtol=1e-12, atol=1e-15,
                                       equal_nan=True, err_msg=f"{cs} {k}")  # fmt: skip


def test_radians_rule_can_be_off_for_computed_elevations():
    """Pitches near the zenith all lie within +-pi/2: the table rule flags them as
    radians; a caller that computed them in degrees (the monitor) turns it off."""
    from antenna_metrology.fbg import elevation_plausibility

    near_zenith = np.array([0.3, 0.7, 1.2])  # deg
    bad, notes = elevation_plausibility(near_zenith)
    assert bad.all() and "radians?" in notes[0]
    bad, notes = elevation_plausibility(near_zenith, unit_check=False)
    assert not bad.any() and notes == []
