"""The twin's FBG readings from the forward model: wavelengths and thermometers.

Bragg wavelength of a bonded grating (the ``bonded`` model of :mod:`.sensors`):
``lambda = lambda0 (1 + (1 - p_e) eps_total + (xi + p_e alpha_f) dT)`` with
``eps_total = eps_mech + alpha_s dT``: the legs' isotropic thermal strain at a
leg temperature ``dT`` above the reference. The twin takes that expansion as
free (the legs lengthen by ``alpha_s dT L`` along their axes, no thermal stress:
the structure expands uniformly) and adds it to the truth's end-node shifts;
the truth's platform displacement is the rigid fit of the displaced end nodes.
An FBG temperature sensor reads ``lambda0 + S dT``; a thermometer reads the leg
temperature. Noise: Gaussian on every wavelength (pm) and thermometer (K), seeded.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError, ShapeError
from ..frames import pose_from_rt, umeyama
from ..results import Result
from .forward import ForwardResult, StructureModel, solve_structure
from .sensors import SensorModel

__all__ = ["FbgSimulation", "simulate_readings", "thermal_truth"]


@dataclass
class FbgSimulation(Result):
    """The twin's readings and their truth (A pitch angles, ``repeats`` samples each).

    Attributes
    ----------
    truth : ForwardResult
        The forward model at each pitch angle, shape (A, ...).
    wavelengths : dict of ndarray
        The ``wavelengths`` table (docs/formats.md): ``t_s``, ``sensor``,
        ``wavelength_nm``; strain sensors then FBG temperature sensors per sample.
    temperatures : dict of ndarray
        The ``temperatures`` table: ``t_s``, ``sensor``, ``temperature_c`` (thermometers).
    elevations : dict of ndarray
        ``t_s`` and ``elevation_deg`` (one row per sample): the key
        :func:`~.solve.solve_readings` reads, but it holds the **pitch** (deg from
        the zenith, docs/conventions.md); :attr:`pitches` names it for what it is.
    gravity_change_m_s2 : ndarray, shape (A * repeats, 3)
        Gravity change since pitch 0 at each sample (m/s^2).
    """

    truth: ForwardResult
    wavelengths: dict[str, np.ndarray]
    temperatures: dict[str, np.ndarray]
    elevations: dict[str, np.ndarray]
    gravity_change_m_s2: NDArray[np.float64]

    @property
    def pitches(self) -> dict[str, np.ndarray]:
        """The ``pitches`` table (docs/formats.md): ``t_s``, ``pitch_deg`` per sample.

        Returns
        -------
        dict of ndarray
            ``pitch_deg`` from the zenith (``elevation = 90 - pitch``).
        """
        return {"t_s": self.elevations["t_s"], "pitch_deg": self.elevations["elevation_deg"]}


def simulate_readings(
    structure: StructureModel,
    sensors: SensorModel,
    pitch_deg: ArrayLike,
    *,
    temperature_c: ArrayLike | None = None,
    wavelength_noise_pm: float = 0.0,
    temperature_noise_k: float = 0.0,
    repeats: int = 1,
    seed: int | None = 0,
    truth: ForwardResult | None = None,
) -> FbgSimulation:
    """Readings at each pitch angle; ``t_s`` is the sample index.

    Parameters
    ----------
    structure : StructureModel
        The forward model (:meth:`StructureModel.from_config`).
    sensors : SensorModel
        Reference wavelengths and fibre constants (:meth:`SensorModel.from_config`).
    pitch_deg : array_like, shape (A,) or scalar
        Pitch angles (deg).
    temperature_c : array_like, shape (A,) or scalar, optional
        True leg temperature per pitch (deg C; default the reference).
    wavelength_noise_pm : float
        Standard deviation of the Gaussian noise on every wavelength (pm).
    temperature_noise_k : float
        Standard deviation of the thermometers' noise (K).
    repeats : int
        Noisy samples per pitch angle.
    seed : int or None
    truth : ForwardResult, optional
        A forward solution at ``pitch_deg`` to reuse (skips PyNite).

    Returns
    -------
    FbgSimulation
    """
    try:
        angles = np.atleast_1d(np.asarray(pitch_deg, dtype=float)).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"pitch_deg: expected numbers (deg), got {pitch_deg!r}") from None
    if angles.size == 0:
        raise InputError("pitch_deg: expected at least one angle, got none")
    if not np.isfinite(angles).all():
        raise InputError(f"pitch_deg: expected finite angles (deg), got {angles.tolist()}")
    for name, v in (
        ("wavelength_noise_pm", wavelength_noise_pm),
        ("temperature_noise_k", temperature_noise_k),
    ):
        if not (np.isfinite(v) and v >= 0):
            raise InputError(f"{name}: expected a finite value >= 0, got {v}")
    if repeats < 1:
        raise InputError(f"repeats: expected >= 1, got {repeats}")
    names = structure.platform.sensor_names
    missing = sorted(set(names) - set(sensors.strain_names))
    if missing:
        raise InputError(f"sensor(s) {missing} of the structure have no read-out constants")
    truth = solve_structure(structure, angles) if truth is None else truth
    if truth.strain.shape != (angles.size, len(names)):
        raise ShapeError(
            f"truth.strain: expected shape ({angles.size}, {len(names)}), got {truth.strain.shape}"
        )
    t_ref = sensors.reference_temperature_c
    temp = (
        np.full(angles.size, t_ref)
        if temperature_c is None
        else np.broadcast_to(np.asarray(temperature_c, float), angles.shape)
    )
    if not np.isfinite(temp).all():
        raise InputError(f"temperature_c: expected finite values (deg C), got {temp.tolist()}")
    truth = thermal_truth(truth, structure, temp - t_ref)
    rng = np.random.default_rng(seed)
    cfg = {s.name: s for s in sensors.strain}
    lam0 = np.array([cfg[n].wavelength_ref_nm for n in names])
    k = 1 - sensors.photoelastic_pe
    n_s = len(names)
    t_rows, s_rows, w_rows = [], [], []
    tt_rows, ts_rows, tv_rows = [], [], []
    el_t, el_v = [], []
    sample = 0
    for a in range(angles.size):
        d_t = temp[a] - t_ref
        for _ in range(repeats):
            lam = lam0 * (1 + k * truth.strain[a] + sensors.bonded_thermal_per_k * d_t)
            lam = lam + rng.normal(scale=wavelength_noise_pm * 1e-3, size=n_s)
            t_rows += [float(sample)] * n_s
            s_rows += list(names)
            w_rows += lam.tolist()
            for ts in sensors.temperature:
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
    dg = structure.gravity_change(el_v)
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


def thermal_truth(
    truth: ForwardResult, structure: StructureModel, delta_t_k: ArrayLike
) -> ForwardResult:
    """The forward truth with the legs' free thermal expansion added.

    Parameters
    ----------
    truth : ForwardResult
        Mechanical truth at A pitch angles (:func:`~.forward.solve_structure`).
    structure : StructureModel
        Its ``thermal_expansion_per_k`` (``alpha_s``, 1/K) and the legs.
    delta_t_k : array_like, shape (A,) or scalar
        Leg temperature above the reference at each pitch (K), the same on every leg.

    Returns
    -------
    ForwardResult
        ``strain + alpha_s dT`` (isotropic: the same at any grating angle), end
        shifts ``+ alpha_s dT L`` along each leg's axis, rotations unchanged, the
        platform displacement refitted (rigid fit of the end nodes). ``truth``
        itself when every ``dT`` is 0.
    """
    d_t = np.broadcast_to(np.asarray(delta_t_k, dtype=float), truth.pitch_deg.shape)
    alpha = float(structure.thermal_expansion_per_k)
    if alpha == 0 or not d_t.any():
        return truth
    pm = structure.platform
    axes = np.array([leg.local2global[:, 0] * leg.length_mm for leg in pm.legs])  # (J, 3)
    shift = truth.end_shift_mm + alpha * d_t[:, None, None] * axes[None]
    p0 = pm.end_points_mm
    fit = umeyama(np.broadcast_to(p0, (d_t.size, *p0.shape)), p0 + shift)
    return ForwardResult(
        truth.pitch_deg,
        shift,
        truth.end_rotation_deg,
        truth.strain + alpha * d_t[:, None],
        pose_from_rt(fit.rotation, fit.translation_mm),
    )
