"""FBG wavelengths to strain, with temperature compensation (Zhao et al. Eq. 16, 19).

A grating bonded to a leg follows the leg's total surface strain
``eps_total`` (mechanical plus the leg's own thermal expansion, which is real
deformation and stays in):

    dlambda / lambda0 = (1 - p_e) eps_total + xi dT          (model "bonded")

so ``eps_total = (dlambda / lambda0 - xi dT) / (1 - p_e)``. The paper instead
removes the free fibre's response ``(alpha_f + xi) dT lambda0`` (Eq. 16) before
Eq. 19:

    eps_paper = (dlambda / lambda0 - (alpha_f + xi) dT) / (1 - p_e)   (model "paper")

which differs by ``alpha_f dT / (1 - p_e)`` (0.7 microstrain per kelvin for
silica): selectable, and stated in docs/fbg.md.

Every sample gets a status: ``ok``; ``lost`` (NaN peak); ``out-of-band``
(outside the sensor's band); ``jump`` (a change beyond ``max_jump_pm`` from the
previous good sample of that sensor); ``no-temperature`` (compensation asked
for and no temperature at that time). Only ``ok`` samples carry a strain;
the others are NaN.

The configuration is compiled once into a :class:`SensorModel`
(:meth:`SensorModel.from_config`); :func:`strains_from_wavelengths` takes it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError, ShapeError
from ..results import Result

if TYPE_CHECKING:
    from ..config.models import FbgSection

__all__ = [
    "STRAIN_STATUSES",
    "SensorModel",
    "StrainChannel",
    "StrainSamples",
    "TemperatureChannel",
    "strains_from_wavelengths",
    "temperature_histories",
    "temperature_of",
]

STRAIN_STATUSES = ("ok", "lost", "out-of-band", "jump", "no-temperature")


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
    max_jump_pm : float or None
        Largest plausible change from the previous good sample (pm).
    temperature_sensor : str or None
        The temperature reading that compensates this sensor (None: the
        reference temperature is assumed).
    """

    name: str
    wavelength_ref_nm: float
    band_nm: tuple[float, float] | None = None
    max_jump_pm: float | None = None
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
    """

    strain: tuple[StrainChannel, ...]
    temperature: tuple[TemperatureChannel, ...] = ()
    photoelastic_pe: float = 0.22
    fibre_expansion_per_k: float = 0.55e-6
    thermo_optic_per_k: float = 6.7e-6
    reference_temperature_c: float = 20.0

    @classmethod
    def from_config(cls, fbg: FbgSection) -> SensorModel:
        """Compile the ``[fbg]`` section's sensors and fibre constants."""
        fib = fbg.fibre
        return cls(
            tuple(
                StrainChannel(
                    s.name,
                    float(s.wavelength_ref_nm),
                    None if s.band_nm is None else (float(s.band_nm[0]), float(s.band_nm[1])),
                    None if s.max_jump_pm is None else float(s.max_jump_pm),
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
    def strain_per_k(self) -> float:
        """Apparent strain of a 1 K temperature error under the ``bonded`` model,
        ``xi / (1 - p_e)`` (Eq. 19; dimensionless per K)."""
        return self.thermo_optic_per_k / (1.0 - self.photoelastic_pe)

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
            ``lambda0 (1 + (1 - p_e) eps + xi dT)`` (nm).
        """
        eps = np.asarray(strain, dtype=float)
        m = len(self.strain)
        if eps.ndim == 0 or eps.shape[-1] != m:
            raise ShapeError(f"strain: expected shape (..., {m}), got {eps.shape}")
        lam0 = np.array([s.wavelength_ref_nm for s in self.strain])
        return lam0 * (
            1 + (1 - self.photoelastic_pe) * eps + self.thermo_optic_per_k * np.asarray(delta_t_k)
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
    """

    t_s: NDArray[np.float64]
    sensor: NDArray[np.object_]
    strain: NDArray[np.float64]
    delta_t_k: NDArray[np.float64]
    status: NDArray[np.object_]
    is_strain_sensor: NDArray[np.bool_]

    def strain_table(self) -> dict[str, np.ndarray]:
        """The strain sensors' rows as columns of the ``strains`` table
        (docs/formats.md): ``t_s``, ``sensor``, ``strain``, ``status``."""
        k = self.is_strain_sensor
        return {
            "t_s": self.t_s[k],
            "sensor": self.sensor[k],
            "strain": self.strain[k],
            "status": self.status[k],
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
    if reference not in ("config", "first"):
        raise InputError(f"reference: expected 'config' or 'first', got {reference!r}")
    if model not in ("bonded", "paper"):
        raise InputError(f"model: expected 'bonded' or 'paper', got {model!r}")
    t, names, lam = _columns(t_s, sensor, wavelength_nm, names=("t_s", "sensor", "wavelength_nm"))
    t, names, lam = t.astype(float), names.astype(object), lam.astype(float)
    strain_cfg = {s.name: s for s in sensors.strain}
    temp_cfg = {s.name: s for s in sensors.temperature}
    unknown = sorted(set(names.tolist()) - set(strain_cfg) - set(temp_cfg))
    if unknown:
        raise InputError(f"{source}: sensor(s) {unknown} are not in the configuration")
    k = 1.0 - sensors.photoelastic_pe
    status = np.full(t.size, "ok", dtype=object)

    def screen(idx, ref_nm, band, max_jump_pm):
        """Flag lost / out-of-band / jump samples of one sensor (time order)."""
        lam_s = lam[idx]
        st = np.where(np.isnan(lam_s), "lost", "ok").astype(object)
        if band is not None:
            with np.errstate(invalid="ignore"):
                out = (lam_s < band[0]) | (lam_s > band[1])
            st[out & (st == "ok")] = "out-of-band"
        if max_jump_pm is not None:
            prev = np.nan
            for i in np.argsort(t[idx], kind="stable"):
                if st[i] != "ok":
                    continue
                if np.isfinite(prev) and abs(lam_s[i] - prev) * 1e3 > max_jump_pm:
                    st[i] = "jump"
                    continue
                prev = lam_s[i]
        return st

    # temperature sensors first: FBG ones give temperature histories
    temp_hist: dict[str, tuple[np.ndarray, np.ndarray]] = dict(temperatures or {})
    for name, ts in temp_cfg.items():
        idx = np.flatnonzero(names == name)
        if ts.kind == "thermometer":
            if idx.size:
                raise InputError(
                    f"{source}: {name} is a thermometer; its readings belong in "
                    "the temperatures table"
                )
            continue
        st = screen(idx, ts.wavelength_ref_nm, None, None)
        status[idx] = st
        good = st == "ok"
        d_t = (lam[idx] - ts.wavelength_ref_nm) * 1e3 / ts.sensitivity_pm_per_k
        temp_hist[name] = (t[idx][good], sensors.reference_temperature_c + d_t[good])
    strain = np.full(t.size, np.nan)
    delta_t = np.full(t.size, np.nan)
    for name, s in strain_cfg.items():
        idx = np.flatnonzero(names == name)
        if idx.size == 0:
            continue
        st = screen(idx, s.wavelength_ref_nm, s.band_nm, s.max_jump_pm)
        # temperature at each sample
        if s.temperature_sensor is not None:
            hist = temp_hist.get(s.temperature_sensor)
            temp = temperature_of(t[idx], *hist) if hist is not None else np.full(idx.size, np.nan)
            no_t = ~np.isfinite(temp) & (st == "ok")
            st[no_t] = "no-temperature"
        else:
            temp = np.full(idx.size, sensors.reference_temperature_c)
        if reference == "first":
            order = np.argsort(t[idx], kind="stable")
            first = next((i for i in order if st[i] == "ok"), None)
            if first is None:
                status[idx] = st
                continue
            ref_nm, ref_t = lam[idx][first], temp[first]
        else:
            ref_nm, ref_t = s.wavelength_ref_nm, sensors.reference_temperature_c
        d_t = temp - ref_t
        rel = (lam[idx] - ref_nm) / ref_nm
        thermal = sensors.thermo_optic_per_k + (
            sensors.fibre_expansion_per_k if model == "paper" else 0.0
        )
        e = (rel - thermal * d_t) / k
        ok = st == "ok"
        strain[idx[ok]] = e[ok]
        delta_t[idx] = d_t
        status[idx] = st
    is_strain = np.array([n in strain_cfg for n in names.tolist()], dtype=bool)
    return StrainSamples(t, names, strain, delta_t, status, is_strain)
