"""The twin's FBG readings from the forward model: wavelengths and thermometers.

Bragg wavelength of a bonded grating (the ``bonded`` model of :mod:`.sensors`):
``lambda = lambda0 (1 + (1 - p_e) eps_total + xi dT)``; an FBG temperature
sensor reads ``lambda0 + S dT``; a thermometer reads the leg temperature.
Noise: Gaussian on every wavelength (pm) and thermometer (K), seeded.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..config.models import FbgSection
from .forward import ForwardResult, gravity_change, solve_structure
from .model import PlatformModel

__all__ = ["FbgSimulation", "simulate_readings"]


@dataclass
class FbgSimulation:
    truth: ForwardResult
    wavelengths: dict[str, np.ndarray]  # t_s, sensor, wavelength_nm
    temperatures: dict[str, np.ndarray]  # t_s, sensor, temperature_c
    elevations: dict[str, np.ndarray]  # t_s, elevation_deg
    gravity_change_m_s2: np.ndarray  # (A, 3)


def simulate_readings(
    fbg: FbgSection,
    pitch_deg: ArrayLike,
    *,
    temperature_c: ArrayLike | None = None,
    wavelength_noise_pm: float = 0.0,
    temperature_noise_k: float = 0.0,
    repeats: int = 1,
    seed: int | None = 0,
    truth: ForwardResult | None = None,
) -> FbgSimulation:
    """Readings at each pitch angle (``repeats`` noisy samples each; t_s = sample index).

    ``temperature_c``: true leg temperature per pitch (default the reference).
    """
    angles = np.atleast_1d(np.asarray(pitch_deg, dtype=float))
    truth = solve_structure(fbg, angles) if truth is None else truth
    model = PlatformModel.from_config(fbg)
    temp = (
        np.full(angles.size, fbg.reference_temperature_c)
        if temperature_c is None
        else np.broadcast_to(np.asarray(temperature_c, float), angles.shape)
    )
    rng = np.random.default_rng(seed)
    cfg = {s.name: s for s in fbg.sensors}
    fib = fbg.fibre
    n_s = len(model.sensor_names)
    t_rows, s_rows, w_rows = [], [], []
    tt_rows, ts_rows, tv_rows = [], [], []
    el_t, el_v = [], []
    sample = 0
    for a in range(angles.size):
        d_t = temp[a] - fbg.reference_temperature_c
        for _ in range(repeats):
            lam0 = np.array([cfg[n].wavelength_ref_nm for n in model.sensor_names])
            lam = lam0 * (
                1 + (1 - fib.photoelastic_pe) * truth.strain[a] + fib.thermo_optic_per_k * d_t
            )
            lam = lam + rng.normal(scale=wavelength_noise_pm * 1e-3, size=n_s)
            t_rows += [float(sample)] * n_s
            s_rows += model.sensor_names
            w_rows += lam.tolist()
            for ts in fbg.temperature_sensors:
                if ts.kind == "fbg":
                    t_rows.append(float(sample))
                    s_rows.append(ts.name)
                    w_rows.append(
                        ts.wavelength_ref_nm
                        + ts.sensitivity_pm_per_k * d_t * 1e-3
                        + rng.normal(scale=wavelength_noise_pm * 1e-3)
                    )
                else:
                    tt_rows.append(float(sample))
                    ts_rows.append(ts.name)
                    tv_rows.append(temp[a] + rng.normal(scale=temperature_noise_k))
            el_t.append(float(sample))
            el_v.append(float(angles[a]))
            sample += 1
    dg = gravity_change(fbg.twin, el_v)
    return FbgSimulation(
        truth,
        {
            "t_s": np.array(t_rows),
            "sensor": np.array(s_rows, dtype=object),
            "wavelength_nm": np.array(w_rows),
        },
        {
            "t_s": np.array(tt_rows),
            "sensor": np.array(ts_rows, dtype=object),
            "temperature_c": np.array(tv_rows),
        },
        {"t_s": np.array(el_t), "elevation_deg": np.array(el_v)},
        dg,
    )
