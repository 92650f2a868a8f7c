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
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..config.models import FbgSection
from ..errors import InputError

__all__ = [
    "STRAIN_STATUSES",
    "StrainSamples",
    "strains_from_wavelengths",
    "temperature_histories",
    "temperature_of",
]

STRAIN_STATUSES = ("ok", "lost", "out-of-band", "jump", "no-temperature")


@dataclass
class StrainSamples:
    """Long-format result: one row per input wavelength sample, in input order."""

    t_s: NDArray[np.float64]
    sensor: NDArray[np.object_]
    strain: NDArray[np.float64]
    delta_t_k: NDArray[np.float64]
    status: NDArray[np.object_]


def temperature_histories(
    t_s: ArrayLike, sensor: ArrayLike, temperature_c: ArrayLike
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Rows of a temperatures table -> ``{sensor: (t_s, temperature_c)}`` (first-seen order)."""
    t = np.asarray(t_s, dtype=float)
    names = np.asarray(sensor, dtype=object)
    temp = np.asarray(temperature_c, dtype=float)
    return {n: (t[names == n], temp[names == n]) for n in dict.fromkeys(names.tolist())}


def temperature_of(
    t_query: NDArray[np.float64], t_s: NDArray[np.float64], temp_c: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Temperature at query times by linear interpolation inside the sampled span
    (NaN outside it, or where a bracketing sample is NaN)."""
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
    fbg: FbgSection,
    t_s: ArrayLike,
    sensor: ArrayLike,
    wavelength_nm: ArrayLike,
    *,
    temperatures: dict[str, tuple[np.ndarray, np.ndarray]] | None = None,
    reference: Literal["config", "first"] = "config",
    model: Literal["bonded", "paper"] = "bonded",
    source: str = "wavelengths",
) -> StrainSamples:
    """Convert wavelength samples to strains.

    Parameters
    ----------
    fbg : FbgSection
    t_s, sensor, wavelength_nm : array_like, shape (n,)
        The wavelengths table (docs/formats.md), FBG strain sensors and FBG
        temperature sensors mixed.
    temperatures : dict, optional
        Thermometer readings: name -> (t_s, temperature_c).
    reference : {"config", "first"}
        Reference wavelengths: the configured ``wavelength_ref_nm`` (taken at
        ``reference_temperature_c``), or each sensor's first good sample
        (then the reference temperature is that sample's temperature).
    model : {"bonded", "paper"}
    """
    t = np.asarray(t_s, dtype=float)
    names = np.asarray(sensor, dtype=object)
    lam = np.asarray(wavelength_nm, dtype=float)
    strain_cfg = {s.name: s for s in fbg.sensors}
    temp_cfg = {s.name: s for s in fbg.temperature_sensors}
    unknown = sorted(set(names.tolist()) - set(strain_cfg) - set(temp_cfg))
    if unknown:
        raise InputError(f"{source}: sensor(s) {unknown} are not in the configuration")
    fib = fbg.fibre
    k = 1.0 - fib.photoelastic_pe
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
        temp_hist[name] = (t[idx][good], fbg.reference_temperature_c + d_t[good])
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
            temp = np.full(idx.size, fbg.reference_temperature_c)
        if reference == "first":
            order = np.argsort(t[idx], kind="stable")
            first = next((i for i in order if st[i] == "ok"), None)
            if first is None:
                status[idx] = st
                continue
            ref_nm, ref_t = lam[idx][first], temp[first]
        else:
            ref_nm, ref_t = s.wavelength_ref_nm, fbg.reference_temperature_c
        d_t = temp - ref_t
        rel = (lam[idx] - ref_nm) / ref_nm
        thermal = fib.thermo_optic_per_k + (
            fib.thermal_expansion_per_k if model == "paper" else 0.0
        )
        e = (rel - thermal * d_t) / k
        ok = st == "ok"
        strain[idx[ok]] = e[ok]
        delta_t[idx] = d_t
        status[idx] = st
    return StrainSamples(t, names, strain, delta_t, status)
