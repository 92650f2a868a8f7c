"""The strain stream's vectorised screening equals the per-series screening, segment by segment."""

from __future__ import annotations

import numpy as np
import pytest

from antenna_metrology import _compiled
from antenna_metrology.fbg.sensors import _screen_codes, screen_series
from antenna_metrology.fbg.stream import _screen_segments

#: both paths of the stream's screening: numpy's passes and the compiled kernel
PATHS = [
    False,
    pytest.param(
        True, marks=pytest.mark.skipif(not _compiled.available(), reason="numba not installed")
    ),
]


def _series(rng, n, base_pm):
    """Noisy readings (pm) with spikes (also first and last), steps (also near the
    start) and flat stretches (ties in the medians). Each grating has its own
    wavelength, as in a real array: a window reaching into the next segment would show."""
    v = base_pm + rng.normal(0, 1.0, n)
    v[rng.random(n) < 0.08] += rng.choice([-40.0, 40.0, 400.0])  # spikes
    if n and rng.random() < 0.5:
        v[0] += 300.0
    if n and rng.random() < 0.5:
        v[-1] -= 300.0
    if n > 6:
        v[rng.integers(1, min(n, 4) if rng.random() < 0.5 else n) :] += 120.0  # a step
    if n > 10 and rng.random() < 0.3:
        v[3:9] = v[3]  # a stuck stretch: equal values in the windows
    return v


@pytest.mark.parametrize("compiled", PATHS)
@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("window", [3, 7, 8])
def test_segments_equal_one_series_at_a_time(seed, window, compiled):
    rng = np.random.default_rng(seed)
    lengths = [0, 1, 2, 3, 4, 5, 9, 17, 40, 3, 0, 60]
    rng.shuffle(lengths)
    # pairs of neighbouring segments share a wavelength, others differ by 1.5 nm
    vals = [_series(rng, n, 1530e3 + 1500.0 * (i // 2)) for i, n in enumerate(lengths)]
    origin = rng.random(len(lengths)) < 0.5
    kw = dict(noise=1.0, window=window, threshold_sigma=6.0, step=50.0)
    for eof in (False, True):
        seg = np.repeat(np.arange(len(lengths)), lengths)
        codes, final = _screen_segments(
            np.concatenate(vals), seg, len(lengths), origin=origin, eof=eof, compiled=compiled, **kw
        )
        off = np.concatenate([[0], np.cumsum(lengths)])
        seen = set()
        for i, v in enumerate(vals):
            c1, f1 = _screen_codes(v, origin=bool(origin[i]), eof=eof, **kw)
            np.testing.assert_array_equal(codes[off[i] : off[i + 1]], c1)
            np.testing.assert_array_equal(final[off[i] : off[i + 1]], f1)
            seen |= set(c1.tolist())
        if eof:
            # the test data exercise ok, step and spike verdicts (codes 0, 1, 5)
            assert {0, 1, 5} <= seen


def test_stream_statuses_are_the_per_series_screening():
    """One grating's statuses from the stream in 13-row batches = screen_series of its
    whole series (the screening's own reference), on a twin-like clean series."""
    from antenna_metrology import fbg as F
    from antenna_metrology.twin.fbg_validation import seed_fbg

    se = F.SensorModel.from_config(seed_fbg())
    rng = np.random.default_rng(4)
    names = list(se.strain_names)
    n_t = 120
    t = np.arange(n_t) * 0.01
    lam = np.array([c.wavelength_ref_nm for c in se.strain])[None, :] + rng.normal(
        0, se.wavelength_noise_pm * 1e-3, (n_t, len(names))
    )
    lam[50, 2] += 0.4  # a spike on the third grating
    lam[70:, 5] += 0.2  # a step on the sixth
    temps = {c.name: (t, np.full(n_t, 21.0)) for c in se.temperature}
    s = F.StrainStream(se, temperatures=temps)
    T = np.repeat(t, len(names))
    S = np.tile(np.array(names, dtype=object), n_t)
    L = lam.ravel()
    parts = [s.process(T[i : i + 13], S[i : i + 13], L[i : i + 13]) for i in range(0, T.size, 13)]
    parts.append(s.finish())
    status = np.concatenate([p.status for p in parts])
    sensor = np.concatenate([p.sensor for p in parts])
    for j, name in enumerate(names):
        want = screen_series(
            lam[:, j] * 1e3,
            noise=se.wavelength_noise_pm,
            window=se.window_samples,
            threshold_sigma=se.threshold_sigma,
            step=se.step_pm,
        )
        np.testing.assert_array_equal(status[sensor == name], want)
    assert status[sensor == names[2]][50] == "spike"
    assert "step" in set(status[sensor == names[5]].tolist())


@pytest.mark.parametrize("compiled", PATHS)
def test_no_corroboration_across_a_segment_boundary(compiled):
    """The last sample of one grating and the first of the next, both 300 pm off and
    equal: each is a spike of its own series (a neighbour across the boundary is not one)."""
    rng = np.random.default_rng(1)
    a = 1550e3 + rng.normal(0, 1.0, 12)
    b = 1550e3 + rng.normal(0, 1.0, 12)
    a[-1] = b[0] = 1550e3 + 300.0
    kw = dict(noise=1.0, window=7, threshold_sigma=6.0, step=50.0)
    seg = np.repeat([0, 1], 12)
    codes, _ = _screen_segments(
        np.concatenate([a, b]), seg, 2, origin=np.array([True, True]), eof=True,
        compiled=compiled, **kw,
    )  # fmt: skip
    assert codes[11] == codes[12] == 5  # spike, as each series alone says
    assert _screen_codes(a, **kw)[0][-1] == 5 and _screen_codes(b, **kw)[0][0] == 5


@pytest.mark.skipif(not _compiled.available(), reason="numba not installed")
@pytest.mark.parametrize(
    "noise, threshold_sigma, step",
    [(1.0, 6.0, 50.0), (0.0, 6.0, 50.0), (np.nan, 6.0, 50.0), (1.0, -1.0, 50.0),
     (np.inf, 6.0, 50.0), (1.0, 6.0, np.nan), (1.0, 0.0, 0.0), (1e-9, 3.0, 5.0)],
)  # fmt: skip
def test_compiled_screening_equals_numpy_on_edge_settings(noise, threshold_sigma, step):
    """The kernel and numpy's passes agree code for code and flag for flag, also where
    the noise floor is off (NaN, inf, negative threshold: every sample a candidate),
    zero (the windows decide alone) or the step test never or always fires; on long
    segments (2 000 samples, as a replay's batch) as on short ones."""
    rng = np.random.default_rng(11)
    lengths = [2000, 0, 7, 1, 2, 3, 500, 31]
    vals = [_series(rng, n, 1540e3 + 1500.0 * i) for i, n in enumerate(lengths)]
    v = np.concatenate(vals)
    v[100:140] = v[100]  # a long stuck stretch: MAD 0
    seg = np.repeat(np.arange(len(lengths)), lengths)
    origin = np.array([True, False, True, False, True, False, False, True])
    for window in (3, 4, 7):
        for eof in (False, True):
            kw = dict(
                noise=noise, window=window, threshold_sigma=threshold_sigma, step=step,
                origin=origin, eof=eof,
            )  # fmt: skip
            c0, f0 = _screen_segments(v, seg, len(lengths), **kw)
            c1, f1 = _screen_segments(v, seg, len(lengths), compiled=True, **kw)
            np.testing.assert_array_equal(c1, c0)
            np.testing.assert_array_equal(f1, f0)


@pytest.mark.skipif(not _compiled.available(), reason="numba not installed")
def test_stream_rows_equal_with_and_without_the_kernel():
    """The stream's rows and notes, batch by batch, are the same whether it screens with
    the compiled kernel or numpy's passes (a spike, a step and a lost stretch across
    batch boundaries of 0.25 s, as the monitor feeds it)."""
    from antenna_metrology import fbg as F
    from antenna_metrology.twin.fbg_validation import seed_fbg

    se = F.SensorModel.from_config(seed_fbg())
    rng = np.random.default_rng(7)
    names = list(se.strain_names)
    n_t = 1000
    t = np.arange(n_t) * 0.001
    lam = np.array([c.wavelength_ref_nm for c in se.strain])[None, :] + rng.normal(
        0, se.wavelength_noise_pm * 1e-3, (n_t, len(names))
    )
    lam[250, 1] += 0.4  # a spike at a batch boundary
    lam[747, 2] -= 0.4  # and one 3 samples before another
    lam[500:, 3] += 0.2  # a step at one
    lam[600:640, 4] = np.nan  # lost
    temps = {c.name: (t, np.full(n_t, 21.0)) for c in se.temperature}
    T = np.repeat(t, len(names))
    S = np.tile(np.array(names, dtype=object), n_t)
    L = lam.ravel()
    runs = []
    for compiled in (False, True):
        s = F.StrainStream(se, temperatures=temps, compiled=compiled)
        step = 250 * len(names)
        parts = [s.process(T[i : i + step], S[i : i + step], L[i : i + step])
                 for i in range(0, T.size, step)]  # fmt: skip
        parts.append(s.finish())
        runs.append(parts)
    for a, b in zip(*runs, strict=True):
        np.testing.assert_array_equal(a.status, b.status)
        np.testing.assert_array_equal(a.strain, b.strain)
        np.testing.assert_array_equal(a.t_s, b.t_s)
        assert a.notes == b.notes
    status = np.concatenate([p.status for p in runs[0]])
    assert {"spike", "step", "lost"} <= set(status.tolist())


def test_stream_chooses_the_kernel_by_its_rule(monkeypatch):
    """``compiled=None`` screens with numpy until COMPILED_AFTER_SAMPLES samples (numba
    not loaded), then with the kernel; at once when numba is loaded; ``False``: never."""
    from antenna_metrology import fbg as F
    from antenna_metrology.fbg import stream as stream_mod
    from antenna_metrology.twin.fbg_validation import seed_fbg

    se = F.SensorModel.from_config(seed_fbg())
    monkeypatch.setattr(stream_mod._compiled, "available", lambda: True)
    monkeypatch.setattr(stream_mod, "COMPILED_AFTER_SAMPLES", 1000)
    monkeypatch.setattr(stream_mod._compiled, "loaded", lambda: False)  # numba not imported
    s = F.StrainStream(se)
    assert not s._use_compiled(600)
    assert not s._use_compiled(400)
    assert s._use_compiled(1)  # past 1000
    assert not F.StrainStream(se, compiled=False)._use_compiled(10**7)
    assert F.StrainStream(se, compiled=True)._use_compiled(1)
    monkeypatch.setattr(stream_mod._compiled, "loaded", lambda: True)  # numba imported
    assert F.StrainStream(se)._use_compiled(1)
    monkeypatch.setattr(stream_mod._compiled, "available", lambda: False)
    assert not F.StrainStream(se, compiled=True)._use_compiled(1)
