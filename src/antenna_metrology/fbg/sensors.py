"""FBG wavelengths to strain, with temperature compensation (Zhao et al. Eq. 16, 19).

A grating bonded to a leg follows the leg's total surface strain
``eps_total = eps_mech + alpha_s dT`` (mechanical plus the leg's own isotropic
thermal expansion). The free fibre's own expansion ``alpha_f dT`` changes the
grating period without stress, so the photo-elastic reduction applies only to
the strain the leg imposes beyond it, ``eps_total - alpha_f dT``:

    dlambda / lambda0 = (1 - p_e) eps_total + (xi + p_e alpha_f) dT      (model "bonded")

(the free-fibre relation ``dlambda/lambda0 = (1 - p_e) eps + (alpha_f + xi) dT``
of Kersey et al. 1997, J. Lightwave Technol. 15, 1442, Eq. 3, with the bonded
fibre's strain ``eps = eps_total - alpha_f dT``; the ``p_e alpha_f`` term is
0.15 microstrain per kelvin of apparent strain for silica, 0.22 x 0.55e-6 / 0.78).
So ``eps_total = (dlambda / lambda0 - (xi + p_e alpha_f) dT) / (1 - p_e)``. The
paper instead removes the free fibre's whole response ``(alpha_f + xi) dT`` (Eq. 16):

    eps_paper = (dlambda / lambda0 - (alpha_f + xi) dT) / (1 - p_e)   (model "paper")

which is ``alpha_f dT`` lower (0.55 microstrain per kelvin): selectable, stated in
docs/fbg.md. The leg's thermal strain ``alpha_s dT`` stays in ``eps_total``; the
solve removes it before the mechanical strain map when the temperature is known
(the ``delta_t_k`` column of the strains table; :func:`~.solve.solve_platform`).

Every sample gets a status: ``ok``; ``lost`` (NaN peak); ``implausible`` (a
wavelength, temperature or strain outside the physical bounds of
``[fbg.plausibility]``, with a hint at the likely unit mistake in ``notes``);
``out-of-band`` (outside the sensor's band); ``spike`` (a single sample away
from the median of its neighbours: the Hampel filter of ``[fbg.screening]``);
``step`` (the first sample after a persistent change: a real load change, kept
and used); ``no-temperature`` (compensation asked for and no temperature at that
time). Only ``ok`` and ``step`` samples carry a strain; the others are NaN. The
screening never lets one bad sample poison later ones: it compares each sample
with the median of its neighbours, not with "the previous good sample".

The configuration is compiled once into a :class:`SensorModel`
(:meth:`SensorModel.from_config`); :func:`strains_from_wavelengths` takes it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError, ShapeError
from ..results import Result

if TYPE_CHECKING:
    from ..config.models import FbgSection

__all__ = [
    "STRAIN_STATUSES",
    "USABLE_STATUSES",
    "SensorModel",
    "StrainChannel",
    "StrainSamples",
    "TemperatureChannel",
    "screen_series",
    "strain_unit_hint",
    "strains_from_wavelengths",
    "temperature_histories",
    "temperature_of",
    "temperature_unit_hint",
    "wavelength_unit_hint",
]

STRAIN_STATUSES = ("ok", "step", "lost", "implausible", "out-of-band", "spike", "no-temperature")
#: Statuses whose strain is used by the solve.
USABLE_STATUSES = ("ok", "step")


@dataclass(frozen=True)
class StrainChannel:
    """One FBG strain sensor's read-out constants.

    Attributes
    ----------
    name : str
    wavelength_ref_nm : float
        Bragg wavelength at zero strain and the reference temperature (nm).
    band_nm : tuple of float or None
        ``(low, high)`` band (nm); outside it a sample is ``out-of-band``.
    temperature_sensor : str or None
        The temperature reading that compensates this sensor (None: the
        reference temperature is assumed).
    """

    name: str
    wavelength_ref_nm: float
    band_nm: tuple[float, float] | None = None
    temperature_sensor: str | None = None


@dataclass(frozen=True)
class TemperatureChannel:
    """A temperature reading: an FBG temperature sensor or a thermometer.

    Attributes
    ----------
    name : str
    kind : {"fbg", "thermometer"}
    wavelength_ref_nm : float or None
        FBG: Bragg wavelength at the reference temperature (nm).
    sensitivity_pm_per_k : float or None
        FBG: wavelength change per kelvin (pm/K).
    """

    name: str
    kind: Literal["fbg", "thermometer"]
    wavelength_ref_nm: float | None = None
    sensitivity_pm_per_k: float | None = None


@dataclass(frozen=True)
class SensorModel:
    """Everything wavelength-to-strain needs (Eq. 16, 19), compiled from ``[fbg]``.

    Attributes
    ----------
    strain : tuple of StrainChannel
    temperature : tuple of TemperatureChannel
    photoelastic_pe : float
        ``p_e``; ``K = 1 - p_e`` (Eq. 19).
    fibre_expansion_per_k : float
        ``alpha_f`` of the free fibre (1/K), used by the ``paper`` model only.
    thermo_optic_per_k : float
        ``xi`` (1/K).
    reference_temperature_c : float
        Temperature of the reference wavelengths (deg C).
    wavelength_noise_pm, temperature_noise_k : float
        Configured read-out noise (pm, K): the reported one-sigma and the
        spike detector's noise floor.
    window_samples, threshold_sigma, step_pm : int, float, float
        The spike detector (``[fbg.screening]``).
    strain_abs_max : float
        Largest plausible strain magnitude (dimensionless).
    chi2_p_value : float
        False-alarm probability of the per-leg chi2 test (``[fbg.screening]``).
    temperature_range_c, wavelength_range_nm : tuple of float
        Plausible temperature (deg C) and wavelength (nm) bounds.
    model_error_fraction : float
        The strain model's own error, a fraction of the platform displacement
        (``[fbg.noise]``; :func:`~.solve.propagate_noise`).
    """

    strain: tuple[StrainChannel, ...]
    temperature: tuple[TemperatureChannel, ...] = ()
    photoelastic_pe: float = 0.22
    fibre_expansion_per_k: float = 0.55e-6
    thermo_optic_per_k: float = 6.7e-6
    reference_temperature_c: float = 20.0
    wavelength_noise_pm: float = 1.0
    temperature_noise_k: float = 0.1
    window_samples: int = 7
    threshold_sigma: float = 6.0
    step_pm: float = 50.0
    strain_abs_max: float = 5e-3
    chi2_p_value: float = 1e-4
    temperature_range_c: tuple[float, float] = (-60.0, 80.0)
    wavelength_range_nm: tuple[float, float] = (800.0, 1700.0)
    model_error_fraction: float = 0.0

    @classmethod
    def from_config(cls, fbg: FbgSection | None) -> SensorModel:
        """Compile the ``[fbg]`` section's sensors, fibre constants, noise and screening.

        Parameters
        ----------
        fbg : FbgSection
            ``cfg.fbg``.

        Returns
        -------
        SensorModel

        Raises
        ------
        InputError
            ``fbg`` is None (the configuration has no ``[fbg]`` section).
        """
        if fbg is None:
            raise InputError(
                "SensorModel.from_config: the configuration has no [fbg] section "
                "(expected cfg.fbg of a configuration with one, e.g. seed-fbg-lab)"
            )
        fib, scr, pl = fbg.fibre, fbg.screening, fbg.plausibility
        return cls(
            tuple(
                StrainChannel(
                    s.name,
                    float(s.wavelength_ref_nm),
                    None if s.band_nm is None else (float(s.band_nm[0]), float(s.band_nm[1])),
                    s.temperature_sensor,
                )
                for s in fbg.sensors
            ),
            tuple(
                TemperatureChannel(t.name, t.kind, t.wavelength_ref_nm, t.sensitivity_pm_per_k)
                for t in fbg.temperature_sensors
            ),
            float(fib.photoelastic_pe),
            float(fib.thermal_expansion_per_k),
            float(fib.thermo_optic_per_k),
            float(fbg.reference_temperature_c),
            float(fbg.noise.wavelength_pm),
            float(fbg.noise.temperature_k),
            int(scr.window_samples),
            float(scr.threshold_sigma),
            float(scr.step_pm),
            float(pl.strain_abs_max),
            float(scr.chi2_p_value),
            (float(pl.temperature_c[0]), float(pl.temperature_c[1])),
            (float(pl.wavelength_nm[0]), float(pl.wavelength_nm[1])),
            model_error_fraction=float(fbg.noise.model_error_fraction),
        )

    @property
    def strain_names(self) -> tuple[str, ...]:
        """The strain sensors' names, configuration order."""
        return tuple(s.name for s in self.strain)

    def channel(self, name: str) -> StrainChannel:
        """A strain sensor by name.

        Parameters
        ----------
        name : str
            The sensor's name.

        Returns
        -------
        StrainChannel

        Raises
        ------
        InputError
            An unknown name.
        """
        for s in self.strain:
            if s.name == name:
                return s
        raise InputError(f"sensor {name!r} is not a strain sensor of the configuration")

    @property
    def bonded_thermal_per_k(self) -> float:
        """Relative wavelength change per kelvin of a bonded grating beyond its
        strain, ``xi + p_e alpha_f`` (1/K; module docstring)."""
        return self.thermo_optic_per_k + self.photoelastic_pe * self.fibre_expansion_per_k

    @property
    def strain_per_k(self) -> float:
        """Apparent strain of a 1 K temperature error under the ``bonded`` model,
        ``(xi + p_e alpha_f) / (1 - p_e)`` (Eq. 19; dimensionless per K)."""
        return self.bonded_thermal_per_k / (1.0 - self.photoelastic_pe)

    def wavelength_nm(self, strain: ArrayLike, delta_t_k: ArrayLike = 0.0) -> NDArray[np.float64]:
        """Bragg wavelengths of the strain sensors (the ``bonded`` model, inverse of Eq. 19).

        Parameters
        ----------
        strain : array_like, shape (..., m)
            Total surface strain at each sensor (dimensionless), configuration order.
        delta_t_k : array_like, broadcast against (..., m)
            Temperature above the reference (K).

        Returns
        -------
        ndarray, shape (..., m)
            ``lambda0 (1 + (1 - p_e) eps + (xi + p_e alpha_f) dT)`` (nm).
        """
        eps = np.asarray(strain, dtype=float)
        m = len(self.strain)
        if eps.ndim == 0 or eps.shape[-1] != m:
            raise ShapeError(f"strain: expected shape (..., {m}), got {eps.shape}")
        lam0 = np.array([s.wavelength_ref_nm for s in self.strain])
        return lam0 * (
            1 + (1 - self.photoelastic_pe) * eps + self.bonded_thermal_per_k * np.asarray(delta_t_k)
        )


@dataclass
class StrainSamples(Result):
    """Long-format result: one row per input wavelength sample, in input order.

    Attributes
    ----------
    t_s : ndarray, shape (n,)
    sensor : ndarray of str, shape (n,)
    strain : ndarray, shape (n,)
        Dimensionless; NaN unless ``status`` is ``ok`` (and for temperature sensors).
    delta_t_k : ndarray, shape (n,)
        Temperature above the reference used for the compensation (K).
    status : ndarray of str, shape (n,)
        One of :data:`STRAIN_STATUSES`.
    is_strain_sensor : ndarray of bool, shape (n,)
        False for the rows of FBG temperature sensors.
    notes : list of str
        One line per kind of implausible input, with the likely unit mistake.
    """

    t_s: NDArray[np.float64]
    sensor: NDArray[np.object_]
    strain: NDArray[np.float64]
    delta_t_k: NDArray[np.float64]
    status: NDArray[np.object_]
    is_strain_sensor: NDArray[np.bool_]
    notes: list[str] = field(default_factory=list)

    def strain_table(self) -> dict[str, np.ndarray]:
        """The strain sensors' rows as columns of the ``strains`` table
        (docs/formats.md): ``t_s``, ``sensor``, ``strain``, ``status``, ``delta_t_k``
        (the compensating temperature above the reference, K; NaN when unknown)."""
        k = self.is_strain_sensor
        return {
            "t_s": self.t_s[k],
            "sensor": self.sensor[k],
            "strain": self.strain[k],
            "status": self.status[k],
            "delta_t_k": self.delta_t_k[k],
        }

    def status_counts(self) -> dict[str, int]:
        """Number of strain-sensor samples per status (sorted by status)."""
        st = self.status[self.is_strain_sensor]
        return {k: int((st == k).sum()) for k in sorted(set(st.tolist()))}


def _columns(*arrays: ArrayLike, names: tuple[str, ...]) -> list[np.ndarray]:
    out = [np.asarray(a) for a in arrays]
    n = out[0].shape
    for name, a in zip(names, out, strict=True):
        if a.ndim != 1 or a.shape != n:
            raise ShapeError(f"{name}: expected shape ({n[0] if n else 'n'},), got {a.shape}")
    return out


def temperature_histories(
    t_s: ArrayLike, sensor: ArrayLike, temperature_c: ArrayLike
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Rows of a temperatures table -> one history per sensor.

    Parameters
    ----------
    t_s, sensor, temperature_c : array_like, shape (n,)
        The ``temperatures`` table's columns (docs/formats.md; s, name, deg C).

    Returns
    -------
    dict
        ``{sensor: (t_s (k,), temperature_c (k,))}`` in first-seen order.
    """
    t, names, temp = _columns(t_s, sensor, temperature_c, names=("t_s", "sensor", "temperature_c"))
    t, names, temp = t.astype(float), names.astype(object), temp.astype(float)
    return {n: (t[names == n], temp[names == n]) for n in dict.fromkeys(names.tolist())}


def temperature_of(
    t_query: NDArray[np.float64], t_s: NDArray[np.float64], temp_c: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Temperature at query times by linear interpolation inside the sampled span.

    Parameters
    ----------
    t_query : ndarray, shape (q,)
        Query times (s).
    t_s, temp_c : ndarray, shape (k,)
        One sensor's history (s, deg C); NaN readings are skipped.

    Returns
    -------
    ndarray, shape (q,)
        deg C; NaN outside the sampled span (never extrapolated).
    """
    ok = np.isfinite(temp_c)
    t, v = t_s[ok], temp_c[ok]
    order = np.argsort(t, kind="stable")
    t, v = t[order], v[order]
    if t.size == 0:
        return np.full(t_query.shape, np.nan)
    out = np.interp(t_query, t, v)
    out[(t_query < t[0]) | (t_query > t[-1])] = np.nan
    return out


def strains_from_wavelengths(
    sensors: SensorModel,
    t_s: ArrayLike,
    sensor: ArrayLike,
    wavelength_nm: ArrayLike,
    *,
    temperatures: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None,
    reference: Literal["config", "first"] = "config",
    model: Literal["bonded", "paper"] = "bonded",
    source: str = "wavelengths",
) -> StrainSamples:
    """Convert wavelength samples to strains with temperature compensation (Eq. 16, 19).

    Parameters
    ----------
    sensors : SensorModel
        Compiled with :meth:`SensorModel.from_config`.
    t_s, sensor, wavelength_nm : array_like, shape (n,)
        The wavelengths table (docs/formats.md; s, name, nm), FBG strain
        sensors and FBG temperature sensors mixed.
    temperatures : mapping, optional
        Thermometer readings: ``name -> (t_s (k,), temperature_c (k,))``
        (:func:`temperature_histories`).
    reference : {"config", "first"}
        Reference wavelengths: the configured ``wavelength_ref_nm`` (taken at
        ``reference_temperature_c``), or each sensor's first good sample
        (then the reference temperature is that sample's temperature).
    model : {"bonded", "paper"}
        ``bonded``: ``eps = (dlambda/lambda0 - xi dT) / (1 - p_e)``; ``paper``:
        Eq. 16 also removes the free fibre's expansion ``alpha_f dT``.
    source : str
        Named in error messages.

    Returns
    -------
    StrainSamples
        One row per input sample, with a status each.

    Raises
    ------
    InputError
        A sensor not in the configuration, a thermometer in the wavelengths
        table, or a bad ``reference`` / ``model``.
    ShapeError
        Columns of different lengths.
    """
    from .stream import StrainStream, _concat

    t, names, lam = _columns(t_s, sensor, wavelength_nm, names=("t_s", "sensor", "wavelength_nm"))
    stream = StrainStream(
        sensors, temperatures=temperatures, reference=reference, model=model, source=source
    )
    return _concat([stream.process(t, names, lam), stream.finish()])


def screen_series(
    values_pm: ArrayLike,
    *,
    noise: float,
    window: int = 7,
    threshold_sigma: float = 6.0,
    step: float = 50.0,
) -> NDArray[np.object_]:
    """Spike and step screening of one sensor's good samples in time order (Hampel).

    A sample is a ``spike`` when it differs from the median of the other samples
    of the ``window`` centred on it (truncated at the ends) by more than
    ``threshold_sigma`` times the larger of the window's robust scale
    (1.4826 MAD) and ``noise``, and neither neighbour agrees with it within that
    threshold (a persistent change is corroborated by the next sample: it is not
    a spike). A sample is a ``step`` when the medians of the half windows before
    and from it differ by more than ``step`` and it is the largest change there
    (kept: a real load change). Medians only: one bad sample, the first one too,
    never changes the verdict on the others. Fewer than 3 samples: not screened.

    Parameters
    ----------
    values_pm : array_like, shape (n,)
        Finite readings in time order (pm, or any unit of ``noise`` and ``step``).
    noise : float
        Read-out noise, one sigma (same unit), > 0.
    window : int
        Samples in the window (>= 3).
    threshold_sigma : float
    step : float
        Smallest change flagged ``step`` (same unit).

    Returns
    -------
    ndarray of str, shape (n,)
        ``ok``, ``spike`` or ``step``.
    """
    codes, _ = _screen_codes(
        np.asarray(values_pm, dtype=float),
        noise=noise,
        window=window,
        threshold_sigma=threshold_sigma,
        step=step,
    )
    return np.array(STRAIN_STATUSES, dtype=object)[codes]


_S_OK, _S_STEP, _S_SPIKE = 0, 1, 5  # indices into STRAIN_STATUSES


def _screen_codes(
    v: NDArray[np.float64],
    *,
    noise: float,
    window: int,
    threshold_sigma: float,
    step: float,
    origin: bool = True,
    eof: bool = True,
) -> tuple[NDArray[np.int8], NDArray[np.bool_]]:
    """:func:`screen_series` as status codes, and which verdicts are final.

    ``v`` may be a stretch of a longer series: ``origin`` says it starts at the
    series' first sample, ``eof`` that it ends at the last. A spike verdict
    needs the ``h = window // 2`` samples on either side, a step verdict the
    ``h`` non-spike samples on either side whose own spike verdicts are final;
    near a stretch end that is not the series' end the verdict may still change
    (``final`` False), everywhere else it is the whole series' verdict.
    """
    n = v.size
    out = np.zeros(n, dtype=np.int8)
    if n < 3:
        return out, np.full(n, bool(eof and origin))
    h = max(1, window // 2)
    left = np.r_[np.inf, np.abs(np.diff(v))]  # |v_i - v_{i-1}|
    right = np.r_[np.abs(np.diff(v)), np.inf]  # |v_i - v_{i+1}|
    # a sample within the noise floor's threshold of a neighbour is corroborated
    # whatever its window (thr >= threshold_sigma * noise): the medians only where
    # it is not (few samples on clean data; the same verdicts, bit for bit)
    floor = threshold_sigma * noise
    if np.isfinite(floor) and threshold_sigma >= 0 and noise >= 0:
        cand = np.flatnonzero((left > floor) & (right > floor))
    else:
        cand = np.arange(n)
    if cand.size:
        win = _windows(v, h, h)[cand]  # (k, 2h+1), NaN outside the series
        # v is finite: NaN only in the padding of the first and last h windows
        spike = _hampel_spikes(win, v[cand], left[cand], right[cand], h, threshold_sigma, noise)
        out[cand[spike]] = _S_SPIKE
    good = np.flatnonzero(out == _S_OK)
    g = v[good]
    m = g.size
    if m >= 2:
        d = np.r_[0.0, np.abs(np.diff(g))]  # d[k] = |g_k - g_{k-1}|
        local = _window_max(d, h - 1, h)
        # a step is a local maximum of the change: the half-window medians only there
        ks = np.flatnonzero(d >= local)
        ks = ks[ks > 0]
        if ks.size:
            before = _median_some(_windows(g, h, -1)[ks])  # g[k-h : k]
            after = _median_some(_windows(g, 0, h - 1)[ks])  # g[k : k+h]
            out[good[ks[np.abs(after - before) > step]]] = _S_STEP
    pos = np.arange(n)
    a, b = (0 if origin else h), (n - 1 if eof else n - 1 - h)
    final = (pos >= a) & (pos <= b)
    valid = final[good]
    vk = np.flatnonzero(valid)
    if vk.size == 0:
        final[good] = False
    else:
        k = np.arange(m)
        final[good] = valid & (origin | (k - h >= vk[0])) & (eof | (k + h <= vk[-1]))
    return out, final


def _row_median(win: NDArray[np.float64]) -> NDArray[np.float64]:
    """Median of each row ignoring NaN (NaN for a row of NaN): a sort of the short
    rows (NaN sort last), the middle one or the mean of the middle two; exactly
    ``np.nanmedian(win, axis=1)`` up to the last bit of the mean of two, 20x faster."""
    s = np.sort(win, axis=1)
    c = win.shape[1] - np.isnan(win).sum(axis=1)
    r = np.arange(win.shape[0])
    hi = s[r, np.minimum(c // 2, win.shape[1] - 1)]
    lo = s[r, np.maximum(c // 2 - 1, 0)]
    out = np.where(c % 2 == 1, hi, (lo + hi) / 2)
    out[c == 0] = np.nan
    return out


def _window_max(x: NDArray[np.float64], before: int, after: int) -> NDArray[np.float64]:
    """``np.nanmax(_windows(x, before, after), axis=1)`` for a finite ``x``: the
    maximum of ``x[i - before : i + after + 1]`` within the series, by one
    ``np.maximum`` per window position (exact, the same values; 5x faster)."""
    n = x.size
    padded = np.concatenate([np.full(before, -np.inf), x, np.full(after, -np.inf)])
    out = padded[:n].copy()
    for j in range(1, before + after + 1):
        np.maximum(out, padded[j : j + n], out=out)
    return out


def _median_some(win: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`_row_median` of some windows: the rows without NaN by one partition at
    a fixed rank (the same order statistics, the same values bit for bit)."""
    n, w = win.shape
    out = np.empty(n)
    pad = np.isnan(win).any(axis=1)
    if pad.any():
        out[pad] = _row_median(win[pad])
    mid = win[~pad] if pad.any() else win
    if mid.shape[0]:
        if w % 2:
            res = np.partition(mid, w // 2, axis=1)[:, w // 2]
        else:
            part = np.partition(mid, (w // 2 - 1, w // 2), axis=1)
            res = (part[:, w // 2 - 1] + part[:, w // 2]) / 2
        if pad.any():
            out[~pad] = res
        else:
            out = res
    return out


def _hampel_spikes(
    win: np.ndarray,
    vc: np.ndarray,
    left: np.ndarray,
    right: np.ndarray,
    h: int,
    threshold_sigma: float,
    noise: float,
) -> np.ndarray:
    """The Hampel verdict of candidate samples from their windows.

    ``win`` (k, 2h+1) holds each candidate's window (NaN outside its series), ``vc``
    (k,) the candidates, ``left`` / ``right`` (k,) their steps to the neighbours. A
    spike: farther from the median of the others than ``threshold_sigma`` times the
    larger of the robust scale (1.4826 MAD) and ``noise``, and not corroborated by a
    neighbour within that threshold. Returns bool (k,).
    """
    med_all = _median_some(win)
    mad = _median_some(np.abs(win - med_all[:, None]))
    med = _median_some(np.delete(win, h, axis=1))  # the others of each window
    thr = threshold_sigma * np.maximum(1.4826 * mad, noise)
    dev = np.abs(vc - med)
    corroborated = (left <= thr) | (right <= thr)
    return (dev > thr) & ~corroborated


def _median_rows(win: NDArray[np.float64], lo: int, hi: int) -> NDArray[np.float64]:
    """:func:`_row_median` where only the first ``lo`` and last ``hi`` rows may hold
    NaN (the windows' padding): the others by one partition at a fixed rank."""
    n, w = win.shape
    lo, hi = min(lo, n), min(hi, max(n - lo, 0))
    out = np.empty(n)
    if lo:
        out[:lo] = _row_median(win[:lo])
    if hi:
        out[n - hi :] = _row_median(win[n - hi :])
    mid = win[lo : n - hi]
    if mid.shape[0]:
        if w % 2:
            out[lo : n - hi] = np.partition(mid, w // 2, axis=1)[:, w // 2]
        else:
            part = np.partition(mid, (w // 2 - 1, w // 2), axis=1)
            out[lo : n - hi] = (part[:, w // 2 - 1] + part[:, w // 2]) / 2
    return out


def _windows(x: NDArray[np.float64], before: int, after: int) -> NDArray[np.float64]:
    """Rows ``x[i - before : i + after + 1]`` (NaN beyond the ends), shape (n, before + after + 1).

    ``after`` may be negative (a window ending before ``i``).
    """
    n = x.size
    pad_lo, pad_hi = max(before, 0), max(after, 0)
    padded = np.concatenate([np.full(pad_lo, np.nan), x, np.full(pad_hi, np.nan)])
    width = before + after + 1
    view = np.lib.stride_tricks.sliding_window_view(padded, width)
    start = pad_lo - before
    return view[start : start + n]


def wavelength_unit_hint(value_nm: float) -> str:
    """A hint at the unit mistake behind an implausible wavelength (nm expected).

    Parameters
    ----------
    value_nm : float
        The reading as given.

    Returns
    -------
    str
        ``" (looks like micrometres: x 1000)"`` etc., or ``""``.
    """
    v = abs(float(value_nm))
    for scale, unit in ((1e-9, "metres"), (1e-3, "micrometres"), (1e3, "picometres")):
        if 800 <= v / scale <= 1700:
            return f" (looks like {unit}; wavelength_nm is in nanometres)"
    return ""


def temperature_unit_hint(value_c: float) -> str:
    """A hint at the unit mistake behind an implausible temperature (deg C expected).

    Parameters
    ----------
    value_c : float

    Returns
    -------
    str
        ``" (looks like kelvin: subtract 273.15)"`` or ``""``.
    """
    v = float(value_c)
    if 200 <= v <= 360:
        return " (looks like kelvin: temperature_c is in deg C, subtract 273.15)"
    return ""


def strain_unit_hint(value: float) -> str:
    """A hint at the unit mistake behind an implausible strain (dimensionless expected).

    Parameters
    ----------
    value : float

    Returns
    -------
    str
        ``" (looks like microstrain: x 1e-6)"``, ``" (looks like percent: x 0.01)"`` or ``""``.
    """
    v = abs(float(value))
    if v >= 1.0:
        return " (looks like microstrain; the strain column is dimensionless, x 1e-6)"
    if v > 5e-3:
        return " (looks like percent; the strain column is dimensionless, x 0.01)"
    return ""
