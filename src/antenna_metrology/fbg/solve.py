"""Strains -> leg end nodes -> fixed-platform shift (Eq. 18) and 6-DOF pose, batched.

For a frame whose strains are all present the map is one constant matrix per
leg (precomputed). A NaN strain (broken or flagged sensor) selects that leg's
operator rebuilt without it, if the remaining sensors still condition the
strain model (``COND_UNOBSERVABLE``); otherwise the leg, and the platform pose,
get status ``unobservable`` and NaN values, never a silent number.

The platform's displacement is the rigid motion ``(dU, R1)`` in the global
(antenna) frame that carries the end nodes from their initial to their
displaced positions (Umeyama over the end nodes), the form Zhao et al. Eq. A1
uses: ``platform2antenna = (dU, R1) o platform2antenna_nominal``. The paper's
own figure is the mean of the end-node shifts (Eq. 18), returned too under a
distinct name (``mean_end_shift_mm``): it is not the rigid motion's translation.

Batch entry points: :func:`solve_platform` (a strain matrix),
:func:`solve_strain_table` (the long ``strains`` table with statuses and
optional elevations, what ``antmet fbg solve`` runs) and :func:`solve_readings`
(wavelengths and temperatures straight to the platform).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError, ShapeError
from ..frames import POSE_FIELDS, compose, pose_from_rt, umeyama
from ..results import Result
from .model import COND_UNOBSERVABLE, PlatformModel
from .sensors import SensorModel, strains_from_wavelengths, temperature_histories

__all__ = [
    "LEG_STATUSES",
    "PLATFORM_STATUSES",
    "LegDeflection",
    "NoisePropagation",
    "PlatformResult",
    "leg_deflection",
    "pivot_strains",
    "propagate_noise",
    "solve_platform",
    "solve_readings",
    "solve_strain_table",
]

LEG_STATUSES = ("ok", "degraded", "unobservable")
PLATFORM_STATUSES = ("ok", "unobservable")
FloatArray = NDArray[np.float64]


@dataclass
class PlatformResult(Result):
    """Per-frame results of :func:`solve_platform` (F frames, J legs, m sensors).

    Attributes
    ----------
    t_s : ndarray, shape (F,)
        Frame times (s); the frame index when none were given.
    end_shift_mm : ndarray, shape (F, J, 3)
        Each leg's end-node displacement, global frame (mm) (Eq. 14-15).
    end_rotation_deg : ndarray, shape (F, J, 3)
        Each leg's end-node rotation, small-rotation vector components about
        the global x, y, z (deg).
    leg_status : ndarray of str, shape (F, J)
        ``ok``, ``degraded`` (solved without a lost sensor) or ``unobservable``.
    mean_end_shift_mm : ndarray, shape (F, 3)
        Eq. 18: the mean of the end-node shifts (mm); NaN unless every leg is solved.
    platform_displacement : ndarray, shape (F, 6)
        The fixed platform's rigid motion ``(dU, R1)`` in the global (antenna)
        frame as a pose ``(x_mm, y_mm, z_mm, rx_deg, ry_deg, rz_deg)`` (Eq. A1):
        ``platform2antenna = compose(platform_displacement, platform2antenna_nominal)``.
    platform2antenna : ndarray, shape (F, 6)
        The displaced platform frame's pose in the antenna frame (mm, deg).
    platform2antenna_nominal : ndarray, shape (6,)
        The platform frame at rest (centroid of the end nodes, antenna axes).
    status : ndarray of str, shape (F,)
        ``ok`` or ``unobservable`` (then the platform values are NaN).
    sensors_used : ndarray of int, shape (F,)
        Finite strains per frame.
    leg_names : tuple of str, length J
    sensor_names : tuple of str, length m
    strain : ndarray, shape (F, m)
        The input strains (dimensionless; NaN where missing).
    gravity_change_m_s2 : ndarray, shape (F, 3), or None
        The self-weight term's input, if given.
    """

    t_s: FloatArray
    end_shift_mm: FloatArray
    end_rotation_deg: FloatArray
    leg_status: NDArray[np.object_]
    mean_end_shift_mm: FloatArray
    platform_displacement: FloatArray
    platform2antenna: FloatArray
    platform2antenna_nominal: FloatArray
    status: NDArray[np.object_]
    sensors_used: NDArray[np.int64]
    leg_names: tuple[str, ...]
    sensor_names: tuple[str, ...]
    strain: FloatArray
    gravity_change_m_s2: FloatArray | None = None

    @property
    def n_frames(self) -> int:
        """F."""
        return int(self.t_s.size)

    def status_counts(self) -> dict[str, int]:
        """Frames per platform status (sorted by status)."""
        return {k: int((self.status == k).sum()) for k in sorted(set(self.status.tolist()))}

    def poses_table(self) -> dict[str, np.ndarray]:
        """The ``poses`` table (docs/formats.md): ``frame, t_s, x_mm..rz_deg, status``
        holding :attr:`platform_displacement` (what ``antmet fbg solve -o`` writes)."""
        cols: dict[str, np.ndarray] = {"frame": np.arange(self.n_frames), "t_s": self.t_s}
        for i, k in enumerate(POSE_FIELDS):
            cols[k] = self.platform_displacement[:, i]
        cols["status"] = self.status
        return cols

    def legs_table(self) -> dict[str, np.ndarray]:
        """The ``legs`` table (docs/formats.md): one row per frame and leg with the
        end node's shift (mm) and rotation (deg) and the leg status."""
        n_l = len(self.leg_names)
        cols: dict[str, np.ndarray] = {
            "t_s": np.repeat(self.t_s, n_l),
            "leg": np.tile(np.array(self.leg_names, dtype=object), self.n_frames),
        }
        end = np.concatenate([self.end_shift_mm, self.end_rotation_deg], axis=-1)
        for i, k in enumerate(POSE_FIELDS):
            cols[k] = end[:, :, i].ravel()
        cols["status"] = self.leg_status.ravel()
        return cols

    def frame_summary(self, i: int) -> dict:
        """One frame as a JSON-ready dictionary.

        Parameters
        ----------
        i : int
            Frame index (negative counts from the end).

        Returns
        -------
        dict
            ``t_s``, ``status``, ``mean_end_shift_mm`` and the platform
            displacement's ``x_mm..rz_deg``.
        """
        if not -self.n_frames <= i < self.n_frames:
            raise InputError(f"frame {i}: expected 0 <= frame < {self.n_frames}")
        return {
            "t_s": float(self.t_s[i]),
            "status": str(self.status[i]),
            "mean_end_shift_mm": self.mean_end_shift_mm[i].tolist(),
            **{k: float(self.platform_displacement[i, j]) for j, k in enumerate(POSE_FIELDS)},
        }


def _strain_matrix(model: PlatformModel, strains: ArrayLike) -> FloatArray:
    eps = np.asarray(strains, dtype=float)
    m = len(model.sensor_names)
    if eps.ndim == 1 and eps.shape == (m,):
        eps = eps[None, :]
    if eps.ndim != 2 or eps.shape[1] != m:
        raise ShapeError(f"strains: expected shape (frames, {m}), got {eps.shape}")
    return eps


def _gravity(gravity_change_m_s2: ArrayLike | None, n: int) -> FloatArray | None:
    if gravity_change_m_s2 is None:
        return None
    dg = np.asarray(gravity_change_m_s2, dtype=float)
    if dg.shape == (3,):
        dg = np.broadcast_to(dg, (n, 3))
    if dg.shape != (n, 3):
        raise ShapeError(f"gravity_change_m_s2: expected shape ({n}, 3), got {dg.shape}")
    return dg


def solve_platform(
    model: PlatformModel,
    strains: ArrayLike,
    gravity_change_m_s2: ArrayLike | None = None,
    *,
    t_s: ArrayLike | None = None,
) -> PlatformResult:
    """Solve every frame of sensor strains (Zhao et al. Eq. 8-15, 18, A1).

    Parameters
    ----------
    model : PlatformModel
    strains : array_like, shape (F, m) or (m,)
        Surface strains (dimensionless, 1e-6 = one microstrain), columns in
        ``model.sensor_names`` order; NaN for a missing or flagged sample.
    gravity_change_m_s2 : array_like, shape (F, 3) or (3,), optional
        Change of the gravity vector in the global frame since the reference
        state (:meth:`PlatformModel.gravity_change` of the elevation). The legs'
        own weight is a distributed load, outside the end-load strain model;
        given this, its known particular solution is accounted for
        (docs/fbg.md). Without it the self-weight shows as model error.
    t_s : array_like, shape (F,), optional
        Frame times (s) carried into the result (default the frame index).

    Returns
    -------
    PlatformResult

    Raises
    ------
    ShapeError
        ``strains``, ``gravity_change_m_s2`` or ``t_s`` of the wrong shape.
    """
    eps = _strain_matrix(model, strains)
    n, n_legs = eps.shape[0], len(model.legs)
    dg = _gravity(gravity_change_m_s2, n)
    times = np.arange(n, dtype=float) if t_s is None else np.asarray(t_s, dtype=float)
    if times.shape != (n,):
        raise ShapeError(f"t_s: expected shape ({n},), got {times.shape}")
    end = np.full((n, n_legs, 6), np.nan)
    leg_status = np.full((n, n_legs), "ok", dtype=object)
    for j, leg in enumerate(model.legs):
        cols = np.flatnonzero(model.sensor_leg == j)
        e = eps[:, cols]
        finite = np.isfinite(e)
        # group frames by their pattern of working sensors: one operator each
        patterns, inv = np.unique(finite, axis=0, return_inverse=True)
        for k, pat in enumerate(patterns):
            rows = np.flatnonzero(inv.ravel() == k)
            full = bool(pat.all())
            mask = None if full else pat
            # every pattern, the full one too: a layout that cannot give the six
            # section strains (the station form with < 6 sensors at a station,
            # all sensors axial, ...) is unobservable, never a least-norm guess
            if pat.sum() < 6 or leg.condition(mask) > COND_UNOBSERVABLE:
                leg_status[rows, j] = "unobservable"
                continue
            op = leg.end_operator(mask)
            end[rows, j] = e[np.ix_(rows, np.flatnonzero(pat))] @ op.T
            if dg is not None:
                end[rows, j] += leg.self_weight_load(dg[rows]) @ leg.load_operator(mask).T
            if not full:
                leg_status[rows, j] = "degraded"
    good = (leg_status != "unobservable").all(1)
    status = np.where(good, "ok", "unobservable").astype(object)
    shift = np.full((n, 3), np.nan)
    shift[good] = end[good, :, :3].mean(axis=1)  # Eq. 18, frames with every leg
    p0 = model.end_points_mm
    disp = np.full((n, 6), np.nan)
    if good.any():
        fit = umeyama(np.broadcast_to(p0, (good.sum(), *p0.shape)), p0 + end[good, :, :3])
        disp[good] = pose_from_rt(fit.rotation, fit.translation_mm)
    nominal = model.platform2antenna_nominal
    return PlatformResult(
        t_s=times,
        end_shift_mm=end[..., :3],
        end_rotation_deg=np.rad2deg(end[..., 3:]),
        leg_status=leg_status,
        mean_end_shift_mm=shift,
        platform_displacement=disp,
        platform2antenna=compose(disp, nominal),
        platform2antenna_nominal=nominal,
        status=status,
        sensors_used=np.isfinite(eps).sum(1),
        leg_names=model.leg_names,
        sensor_names=model.sensor_names,
        strain=eps,
        gravity_change_m_s2=None if dg is None else np.array(dg),
    )


def pivot_strains(
    model: PlatformModel,
    t_s: ArrayLike,
    sensor: ArrayLike,
    strain: ArrayLike,
    status: ArrayLike | None = None,
    *,
    strict: bool = False,
    source: str = "strains",
) -> tuple[FloatArray, FloatArray]:
    """Long strain rows -> one strain frame per time, in the model's sensor order.

    Parameters
    ----------
    model : PlatformModel
    t_s, sensor, strain : array_like, shape (n,)
        The ``strains`` table's columns (s, name, dimensionless).
    status : array_like of str, shape (n,), optional
        Rows whose status is not ``ok`` count as missing.
    strict : bool
        Raise ``InputError`` for a sensor the model does not know (else such
        rows are ignored, e.g. FBG temperature sensors).
    source : str
        Named in error messages.

    Returns
    -------
    times : ndarray, shape (F,)
        The distinct times, sorted (s).
    strains : ndarray, shape (F, m)
        NaN where a sample is missing or not ``ok``.
    """
    t = np.asarray(t_s, dtype=float)
    names = np.asarray(sensor, dtype=object)
    vals = np.asarray(strain, dtype=float)
    for k, a in (("sensor", names), ("strain", vals)):
        if a.shape != t.shape or t.ndim != 1:
            raise ShapeError(f"{k}: expected shape {t.shape} like t_s, got {a.shape}")
    if status is not None:
        st = np.asarray(status, dtype=object)
        if st.shape != t.shape:
            raise ShapeError(f"status: expected shape {t.shape} like t_s, got {st.shape}")
        vals = np.where(st == "ok", vals, np.nan)
    col = {n: i for i, n in enumerate(model.sensor_names)}
    known = np.array([n in col for n in names.tolist()], dtype=bool)
    if strict and not known.all():
        unknown = sorted(set(names[~known].tolist()))
        raise InputError(
            f"{source}: sensor(s) {unknown} are not strain sensors of the configuration"
        )
    times, ti = np.unique(t, return_inverse=True)
    out = np.full((times.size, len(col)), np.nan)
    out[ti[known], [col[n] for n in names[known]]] = vals[known]
    return times, out


def _elevation_at(
    times: FloatArray, elevation_t_s: ArrayLike, elevation_deg: ArrayLike, source: str
) -> FloatArray:
    et = np.asarray(elevation_t_s, dtype=float)
    ev = np.asarray(elevation_deg, dtype=float)
    if et.ndim != 1 or ev.shape != et.shape:
        raise ShapeError(f"{source}: elevation_deg: expected shape {et.shape}, got {ev.shape}")
    order = np.argsort(et, kind="stable")
    et, ev = et[order], ev[order]
    idx = np.searchsorted(et, times)
    clip = np.minimum(idx, max(len(et) - 1, 0))
    match = (idx < len(et)) & (et[clip] == times) if len(et) else np.zeros(times.shape, bool)
    if not match.all():
        raise InputError(f"{source}: no elevation at t_s = {times[~match][0]}")
    return ev[clip]


def solve_strain_table(
    model: PlatformModel,
    t_s: ArrayLike,
    sensor: ArrayLike,
    strain: ArrayLike,
    status: ArrayLike | None = None,
    *,
    elevation_t_s: ArrayLike | None = None,
    elevation_deg: ArrayLike | None = None,
    source: str = "strains",
    elevation_source: str = "elevations",
) -> PlatformResult:
    """The ``strains`` table (long rows) to the platform, one frame per time.

    What ``antmet fbg solve`` runs: rows of unknown sensors are refused, rows
    whose status is not ``ok`` count as missing, and with elevations the legs'
    self-weight term is applied (the elevation is looked up at every strain time).

    Parameters
    ----------
    model : PlatformModel
    t_s, sensor, strain : array_like, shape (n,)
    status : array_like of str, shape (n,), optional
    elevation_t_s, elevation_deg : array_like, shape (k,), optional
        The ``elevations`` table (s, deg); every strain time must appear in it.
    source, elevation_source : str
        Named in error messages.

    Returns
    -------
    PlatformResult
        With ``t_s`` the distinct strain times, sorted.

    Raises
    ------
    InputError
        An unknown sensor, or a strain time without an elevation.
    """
    times, eps = pivot_strains(model, t_s, sensor, strain, status, strict=True, source=source)
    dg = None
    if elevation_t_s is not None or elevation_deg is not None:
        if elevation_t_s is None or elevation_deg is None:
            raise InputError("elevations: give both elevation_t_s and elevation_deg")
        dg = model.gravity_change(
            _elevation_at(times, elevation_t_s, elevation_deg, elevation_source)
        )
    return solve_platform(model, eps, dg, t_s=times)


def solve_readings(
    sensors: SensorModel,
    model: PlatformModel,
    wavelengths: Mapping[str, ArrayLike],
    temperatures: Mapping[str, ArrayLike] | None = None,
    elevations: Mapping[str, ArrayLike] | None = None,
    *,
    reference: str = "config",
    compensation: str = "bonded",
) -> PlatformResult:
    """Wavelengths (and temperatures, elevations) straight to the platform.

    :func:`~.sensors.strains_from_wavelengths` (Eq. 16, 19) then
    :func:`solve_strain_table`; the tables as column mappings (docs/formats.md,
    the form :class:`~.simulate.FbgSimulation` holds them in).

    Parameters
    ----------
    sensors : SensorModel
    model : PlatformModel
    wavelengths : mapping
        ``t_s`` (n,), ``sensor`` (n,), ``wavelength_nm`` (n,).
    temperatures : mapping, optional
        ``t_s``, ``sensor``, ``temperature_c`` of the thermometers.
    elevations : mapping, optional
        ``t_s``, ``elevation_deg``: applies the self-weight term.
    reference : {"config", "first"}
    compensation : {"bonded", "paper"}
        The ``model`` argument of :func:`~.sensors.strains_from_wavelengths`.

    Returns
    -------
    PlatformResult
    """

    def col(table: Mapping[str, ArrayLike], key: str, what: str):
        try:
            return table[key]
        except KeyError:
            raise InputError(f"{what}: expected a column {key!r}, got {sorted(table)}") from None

    temps = None
    if temperatures is not None and len(col(temperatures, "t_s", "temperatures")):
        temps = temperature_histories(
            col(temperatures, "t_s", "temperatures"),
            col(temperatures, "sensor", "temperatures"),
            col(temperatures, "temperature_c", "temperatures"),
        )
    ss = strains_from_wavelengths(
        sensors,
        col(wavelengths, "t_s", "wavelengths"),
        col(wavelengths, "sensor", "wavelengths"),
        col(wavelengths, "wavelength_nm", "wavelengths"),
        temperatures=temps,
        reference=reference,  # type: ignore[arg-type]
        model=compensation,  # type: ignore[arg-type]
    )
    tab = ss.strain_table()
    kw = {}
    if elevations is not None:
        kw = {
            "elevation_t_s": col(elevations, "t_s", "elevations"),
            "elevation_deg": col(elevations, "elevation_deg", "elevations"),
        }
    return solve_strain_table(model, tab["t_s"], tab["sensor"], tab["strain"], tab["status"], **kw)


@dataclass
class LegDeflection(Result):
    """The iFEM displacement field along every leg (Eq. 1-7 on a fine mesh).

    Attributes
    ----------
    x_mm : ndarray, shape (J, N)
        Node positions along each leg from its base (mm).
    shift_mm : ndarray, shape (F, J, N, 3)
        Node displacements in the leg's local axes ``(u, v, w)`` (mm): ``u``
        axial, ``v`` along local y, ``w`` along local z.
    shift_global_mm : ndarray, shape (F, J, N, 3)
        The same in the global frame (mm).
    leg_names : tuple of str, length J
    t_s : ndarray, shape (F,)
    """

    x_mm: FloatArray
    shift_mm: FloatArray
    shift_global_mm: FloatArray
    leg_names: tuple[str, ...]
    t_s: FloatArray


def leg_deflection(
    model: PlatformModel, result: PlatformResult, *, n_elements: int = 20
) -> LegDeflection:
    """Displacements along every leg for the frames of a :func:`solve_platform` result.

    The same strain model and element as the solve, on ``n_elements`` elements
    per leg; the end node agrees with ``result.end_shift_mm`` for the
    higher-order element (exact for end loads). Frames where a leg is
    unobservable are NaN.

    Parameters
    ----------
    model : PlatformModel
        The model that produced ``result``.
    result : PlatformResult
    n_elements : int
        Elements per leg; ``n_elements + 1`` nodes.

    Returns
    -------
    LegDeflection
    """
    if tuple(result.sensor_names) != tuple(model.sensor_names):
        raise InputError("leg_deflection: the result was not produced by this model")
    eps = result.strain
    n, n_legs = eps.shape[0], len(model.legs)
    x_all = np.zeros((n_legs, n_elements + 1))
    local = np.full((n, n_legs, n_elements + 1, 3), np.nan)
    glob = np.full_like(local, np.nan)
    dg = result.gravity_change_m_s2
    for j, leg in enumerate(model.legs):
        cols = np.flatnonzero(model.sensor_leg == j)
        e = eps[:, cols]
        patterns, inv = np.unique(np.isfinite(e), axis=0, return_inverse=True)
        for k, pat in enumerate(patterns):
            rows = np.flatnonzero((inv.ravel() == k) & (result.leg_status[:, j] != "unobservable"))
            if rows.size == 0:
                continue
            mask = None if pat.all() else pat
            x, op_e, op_q = leg.deflection_operators(n_elements, mask)
            x_all[j] = x
            u = np.einsum("nim,fm->fni", op_e[:, :3], e[np.ix_(rows, np.flatnonzero(pat))])
            if dg is not None:
                q_local = leg.self_weight_load(dg[rows]) @ leg.local2global  # (f, 3) local
                u = u + np.einsum("niq,fq->fni", op_q[:, :3], q_local)
            local[rows, j] = u
            glob[rows, j] = u @ leg.local2global.T
        if not x_all[j].any():
            x_all[j] = np.linspace(0.0, leg.length_mm, n_elements + 1)
    return LegDeflection(x_all, local, glob, model.leg_names, np.array(result.t_s))


@dataclass
class NoisePropagation(Result):
    """Read-out noise through the linear chain (wavelength -> strain -> legs -> platform).

    Attributes
    ----------
    strain_covariance : ndarray, shape (m, m)
        Covariance of the strains (dimensionless^2), ``model.sensor_names`` order.
    end_shift_sigma_mm : ndarray, shape (J, 3)
        Standard deviation of each end node's shift, global (mm).
    mean_end_shift_sigma_mm : ndarray, shape (3,)
        Of the Eq. 18 mean shift (mm); exact, the map is linear.
    platform_displacement_sigma : ndarray, shape (6,)
        Of ``platform_displacement`` (mm, deg), to first order
        (:meth:`PlatformModel.linear_operator`).
    """

    strain_covariance: FloatArray
    end_shift_sigma_mm: FloatArray
    mean_end_shift_sigma_mm: FloatArray
    platform_displacement_sigma: FloatArray


def propagate_noise(
    sensors: SensorModel,
    model: PlatformModel,
    *,
    wavelength_noise_pm: float,
    temperature_noise_k: float = 0.0,
) -> NoisePropagation:
    """Predicted scatter of the solve from independent Gaussian read-out noise.

    A wavelength error ``d lambda`` is a strain error ``d lambda / (lambda0 (1 - p_e))``
    (Eq. 19); a temperature error ``dT`` of a leg's compensating sensor is
    ``-xi dT / (1 - p_e)`` on every strain it compensates (correlated). The
    strain covariance goes through every leg's end operator (Eq. 8-15) and the
    platform's linear operator. Frames with all sensors working, the
    ``bonded`` model and the configured reference wavelengths.

    Parameters
    ----------
    sensors : SensorModel
    model : PlatformModel
    wavelength_noise_pm : float
        Standard deviation of every wavelength (pm), FBG temperature sensors too.
    temperature_noise_k : float
        Standard deviation of every thermometer reading (K).

    Returns
    -------
    NoisePropagation
    """
    k = 1.0 - sensors.photoelastic_pe
    chan = {s.name: s for s in sensors.strain}
    temp = {t.name: t for t in sensors.temperature}
    names = model.sensor_names
    m = len(names)
    cov = np.zeros((m, m))
    # wavelength noise: independent per sensor
    lam0 = np.array([chan[n].wavelength_ref_nm for n in names])
    cov[np.diag_indices(m)] = (wavelength_noise_pm * 1e-3 / (lam0 * k)) ** 2
    # temperature noise: shared by the strains one temperature sensor compensates
    per_k = sensors.thermo_optic_per_k / k
    groups: dict[str, list[int]] = {}
    for i, n in enumerate(names):
        if chan[n].temperature_sensor is not None:
            groups.setdefault(chan[n].temperature_sensor, []).append(i)
    for tname, idx in groups.items():
        t = temp[tname]
        sigma_t = (
            temperature_noise_k
            if t.kind == "thermometer"
            else wavelength_noise_pm / float(t.sensitivity_pm_per_k)
        )
        cov[np.ix_(idx, idx)] += (per_k * sigma_t) ** 2
    n_legs = len(model.legs)
    ends = np.zeros((n_legs, 3, m))
    for j, leg in enumerate(model.legs):
        ends[j][:, model.sensor_leg == j] = leg.end_operator()[:3]
    end_var = np.einsum("jam,mn,jan->ja", ends, cov, ends)
    mean_op = ends.mean(axis=0)  # (3, m): Eq. 18
    g = model.linear_operator()
    return NoisePropagation(
        cov,
        np.sqrt(end_var),
        np.sqrt(np.diag(mean_op @ cov @ mean_op.T)),
        np.sqrt(np.diag(g @ cov @ g.T)),
    )
