"""Encoder self-errors: scale eccentricity (Eq. 1-3) and dynamic delay (Eq. 4).

Eccentricity: against a reference encoder, the scale's error is the first
harmonic ``(e / R) sin(beta - phase)`` (Eq. 3; exact form Eq. 2). Fitted by
linear least squares on ``[sin, cos, 1, beta, ..., beta^k]`` (the polynomial
absorbs smooth mechanism errors); its standard errors are returned, because
over a partial rotation (the 85 deg of an elevation axis) the harmonic and the
polynomial are nearly collinear: over a full turn the fit is exact.

Delay: a channel that reports its angle ``dt`` late errs by ``dt * omega``
(Eq. 4). With runs at two or more speeds, the error against a reference at the
same elevation and direction is ``static(E, dir) + (dt_x - dt_ref) omega``: one
least-squares fit over all (elevation bin, direction) cells gives the relative
delay; :func:`compensate_delay` shifts the channel in time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError, ShapeError
from ..results import Result
from .mechanism import eccentricity_error_exact_deg

__all__ = [
    "DelayFit",
    "EccentricityFit",
    "compensate_delay",
    "estimate_delay",
    "fit_eccentricity",
    "remove_eccentricity",
]


@dataclass(frozen=True)
class EccentricityFit(Result):
    """Fitted scale eccentricity (Xu et al. Eq. 1-3).

    Attributes
    ----------
    e_um : float
        Eccentricity ``e`` (um).
    phase_deg : float
        Direction of the offset (deg).
    sigma_e_um, sigma_phase_deg : float
        Their standard errors (um, deg) from the least-squares covariance.
    rms_residual_deg : float
        RMS of the fit's residual (deg).
    radius_mm : float
        Scale radius ``R`` used (mm).
    """

    e_um: float
    phase_deg: float
    sigma_e_um: float
    sigma_phase_deg: float
    rms_residual_deg: float
    radius_mm: float

    def correction_deg(self, beta_deg: ArrayLike) -> NDArray[np.float64]:
        """The fitted scale error, in the exact form (Xu et al. Eq. 2).

        Parameters
        ----------
        beta_deg : array_like
            Scale angles (deg), any shape.

        Returns
        -------
        ndarray
            The error (deg), the shape of ``beta_deg``.
        """
        return eccentricity_error_exact_deg(
            beta_deg, self.e_um * 1e-3, self.radius_mm, self.phase_deg
        )


def fit_eccentricity(
    beta_deg: ArrayLike, error_deg: ArrayLike, radius_mm: float, *, poly_degree: int = 0
) -> EccentricityFit:
    """Fit ``error = (e/R) sin(beta - phase) + c0 + c1 beta + ...`` (Eq. 3, degrees).

    Parameters
    ----------
    beta_deg : array_like, shape (n,)
        Scale angle (deg).
    error_deg : array_like, shape (n,)
        The scale's error against a reference (deg); NaN ignored.
    radius_mm : float
        Scale radius ``R`` (mm).
    poly_degree : int
        Degree of the polynomial in ``beta`` absorbing smooth mechanism errors.

    Returns
    -------
    EccentricityFit
    """
    b = np.asarray(beta_deg, dtype=float)
    y = np.asarray(error_deg, dtype=float)
    if b.ndim != 1 or y.shape != b.shape:
        raise ShapeError(
            f"beta_deg, error_deg: expected equal shapes (n,), got {b.shape}, {y.shape}"
        )
    ok = np.isfinite(b) & np.isfinite(y)
    b, y = b[ok], y[ok]
    if b.size < 4 + poly_degree:
        raise InputError("eccentricity fit: too few good samples")
    br = np.deg2rad(b)
    cols = [np.sin(br), np.cos(br)] + [((b - b.mean()) / 90.0) ** k for k in range(poly_degree + 1)]
    a = np.column_stack(cols)
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    r = y - a @ coef
    dof = max(b.size - a.shape[1], 1)
    s2 = float(r @ r) / dof
    cov = s2 * np.linalg.pinv(a.T @ a)
    # (e/R) sin(b - phase) = (e/R) cos(phase) sin b - (e/R) sin(phase) cos b
    cs, cc = coef[0], coef[1]
    amp = np.hypot(cs, cc)  # deg
    phase = np.rad2deg(np.arctan2(-cc, cs))
    jac_amp = np.array([cs, cc]) / max(amp, 1e-300)
    var_amp = jac_amp @ cov[:2, :2] @ jac_amp
    jac_ph = np.array([cc, -cs]) / max(amp**2, 1e-300)  # d atan2(-cc, cs)
    var_ph = jac_ph @ cov[:2, :2] @ jac_ph
    to_um = np.deg2rad(1.0) * radius_mm * 1e3
    return EccentricityFit(
        float(amp * to_um),
        float(phase),
        float(np.sqrt(var_amp) * to_um),
        float(np.rad2deg(np.sqrt(var_ph))),
        float(np.sqrt(np.mean(r**2))),
        radius_mm,
    )


def remove_eccentricity(beta_deg: ArrayLike, fit: EccentricityFit) -> NDArray[np.float64]:
    """Scale readings with the fitted eccentricity removed (Eq. 2).

    Parameters
    ----------
    beta_deg : array_like, shape (n,)
        Scale readings (deg).
    fit : EccentricityFit

    Returns
    -------
    ndarray, shape (n,)
        Corrected readings (deg).
    """
    b = np.asarray(beta_deg, dtype=float)
    return b - fit.correction_deg(b)


@dataclass(frozen=True)
class DelayFit(Result):
    """Fitted relative delay of a channel (Xu et al. Eq. 4).

    Attributes
    ----------
    delay_s : float
        ``dt_X - dt_ref`` (s) for an error ``ref - X``.
    sigma_s : float
        Its standard error (s).
    speeds_deg_s : list of float
        Median speed of each run (deg/s).
    cells : int
        (Elevation bin, direction) cells seen at two or more speeds.
    """

    delay_s: float
    sigma_s: float
    speeds_deg_s: list[float]
    cells: int


def estimate_delay(
    runs: list[tuple[ArrayLike, ArrayLike, ArrayLike]], *, bin_deg: float = 1.0
) -> DelayFit:
    """Relative delay from runs ``[(elevation_deg, velocity_deg_s, error_deg), ...]``.

    Each run is binned by (elevation, direction); a cell seen at two or more
    speeds constrains ``error = static_cell + delay * omega``. For an error
    ``D - X`` (the reference minus channel X), with each reading lagging by its
    own ``dt`` (``X = E - dt_X omega``), the slope is ``dt_X - dt_D``: channel
    X's delay relative to D.

    Parameters
    ----------
    runs : list of (elevation_deg, velocity_deg_s, error_deg)
        Each a triple of arrays of shape (n_run,): elevation (deg), velocity (deg/s),
        error (deg).
    bin_deg : float
        Elevation bin (deg).

    Returns
    -------
    DelayFit
    """
    if len(runs) < 2:
        raise InputError("delay estimation needs runs at two or more speeds")
    rows_e, rows_w, rows_cell = [], [], []
    speeds = []
    for el, vel, err in runs:
        el, vel, err = (np.asarray(x, dtype=float) for x in (el, vel, err))
        ok = np.isfinite(el) & np.isfinite(vel) & np.isfinite(err) & (np.abs(vel) > 0)
        speeds.append(float(np.median(np.abs(vel[ok]))) if ok.any() else 0.0)
        cell = np.floor(el[ok] / bin_deg).astype(np.int64) * 2 + (vel[ok] > 0)
        uc, inv = np.unique(cell, return_inverse=True)
        # mean per cell and run (a run's own noise averages out)
        n = np.bincount(inv)
        rows_e.append(np.bincount(inv, err[ok]) / n)
        rows_w.append(np.bincount(inv, vel[ok]) / n)
        rows_cell.append(uc)
    cells = np.concatenate(rows_cell)
    e = np.concatenate(rows_e)
    w = np.concatenate(rows_w)
    uc, inv = np.unique(cells, return_inverse=True)
    counts = np.bincount(inv)
    use = counts[inv] >= 2
    if not use.any():
        raise InputError("delay estimation: no elevation seen at two speeds")
    # remove each cell's mean: e - mean = delay (w - mean_w)
    inv = inv[use]
    e, w = e[use], w[use]
    k = np.bincount(inv)
    e_c = e - (np.bincount(inv, e) / np.maximum(k, 1))[inv]
    w_c = w - (np.bincount(inv, w) / np.maximum(k, 1))[inv]
    sww = float(w_c @ w_c)
    if sww <= 0:
        raise InputError("delay estimation: the runs do not differ in speed")
    delay = float(w_c @ e_c) / sww
    r = e_c - delay * w_c
    dof = max(e.size - np.unique(inv).size - 1, 1)
    sigma = float(np.sqrt((r @ r) / dof / sww))
    return DelayFit(delay, sigma, speeds, int(np.unique(inv).size))


def compensate_delay(t_s: ArrayLike, angle_deg: ArrayLike, delay_s: float) -> NDArray[np.float64]:
    """The channel as it was ``delay_s`` later: ``angle(t + delay)`` by interpolation
    (Eq. 4; the last ``delay_s`` of the record, without a later sample, is NaN).

    Parameters
    ----------
    t_s : array_like, shape (n,)
        Time (s), increasing.
    angle_deg : array_like, shape (n,)
        The channel (deg).
    delay_s : float
        Its delay (s).

    Returns
    -------
    ndarray, shape (n,)
        Angle (deg).
    """
    t = np.asarray(t_s, dtype=float)
    a = np.asarray(angle_deg, dtype=float)
    out = np.interp(t + delay_s, t, a)
    out[(t + delay_s) > t[-1]] = np.nan
    out[(t + delay_s) < t[0]] = np.nan
    return out
