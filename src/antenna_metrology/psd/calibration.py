"""Beam calibration: a 3D line through measured points of each beam.

``method="tls"`` (default): total least squares, the line through the centroid
along the first principal axis (SVD); errors in all three coordinates.

``method="paper"``: Lin et al. 2022, Eq. 1-5: ``x = a1 z + a2``, ``y = b1 z + b2``
by ordinary least squares in z (normal equations of Eq. 4-5). It assumes z is
error-free and fails for a beam perpendicular to z.

Both give per-beam RMS, covariance and iterative outlier flagging (points whose
perpendicular residual exceeds ``outlier_sigma`` robust sigmas are dropped and
the line refitted until nothing changes).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError, ShapeError
from ..results import Result

__all__ = ["BeamFit", "fit_beam", "fit_beams"]

FloatArray = NDArray[np.float64]
#: calibration coordinates beyond this (mm, 1000 km) are refused: a unit or parse error,
#: and their squares would overflow the fit's sums
MAX_COORDINATE_MM = 1e9
#: median of a 2D Rayleigh |r| is sigma * sqrt(2 ln 2)
_RAYLEIGH_MEDIAN = np.sqrt(2.0 * np.log(2.0))


@dataclass(frozen=True)
class BeamFit(Result):
    """A fitted beam.

    Attributes
    ----------
    name : str
    method : {"tls", "paper"}
    origin_mm : ndarray, shape (3,)
        A point on the line (TLS: the centroid of the inliers; paper: z = 0).
    direction : ndarray, shape (3,)
        Unit direction, oriented along ``reference_direction`` (dimensionless).
    rms_mm : float
        RMS perpendicular distance of the inliers to the line.
    sigma_mm : float
        Estimated one-sigma per coordinate of the points (TLS: perpendicular
        residuals over 2 (N - 2) degrees of freedom; paper: x and y residuals).
    cov_origin : ndarray, shape (3, 3)
        Covariance of ``origin_mm`` (mm^2).
    cov_direction : ndarray, shape (3, 3)
        Covariance of ``direction`` (dimensionless).
    outliers : ndarray of bool, shape (N,)
    paper_coefficients : ndarray, shape (4,) or None
        ``(a1, a2, b1, b2)`` of Eq. 1 (paper method).
    """

    name: str
    method: str
    origin_mm: FloatArray
    direction: FloatArray
    rms_mm: float
    sigma_mm: float
    cov_origin: FloatArray
    cov_direction: FloatArray
    outliers: NDArray[np.bool_]
    paper_coefficients: FloatArray | None = None

    @property
    def n_points(self) -> int:
        """Inlier points used in the final fit."""
        return int((~self.outliers).sum())

    def as_dict(self) -> dict:
        """Summary for JSON (``antmet psd fit-beams --json``): line, RMS, sigmas, counts."""
        return {
            "origin_mm": self.origin_mm.tolist(),
            "direction": self.direction.tolist(),
            "rms_mm": self.rms_mm,
            "sigma_mm": self.sigma_mm,
            "points": self.n_points,
            "outliers": int(self.outliers.sum()),
            "sigma_direction": np.sqrt(np.diag(self.cov_direction)).tolist(),
            "sigma_origin_mm": np.sqrt(np.diag(self.cov_origin)).tolist(),
        }

    def emitter_point(self, upstream_mm: float) -> FloatArray:
        """A point ``upstream_mm`` before ``origin_mm`` against the light.

        The measurement model treats a beam's origin as where the light starts
        (spots count only ahead of it); a fitted line's origin lies among the
        calibration points, so give the model a point towards the emitter.

        Parameters
        ----------
        upstream_mm : float
            Distance back along the beam (mm).

        Returns
        -------
        ndarray, shape (3,)
            The point (mm, antenna frame).
        """
        return self.origin_mm - upstream_mm * self.direction


def _perp(points, origin, direction):
    rel = points - origin
    return rel - np.outer(rel @ direction, direction)


def _tls(p: FloatArray):
    c = p.mean(0)
    _, sv, vt = np.linalg.svd(p - c, full_matrices=False)
    v = vt[0]
    if sv.size > 1 and sv[1] > 0.5 * sv[0]:
        raise InputError("points do not lie along a line (their spread is not elongated)")
    n = p.shape[0]
    r = _perp(p, c, v)
    ss = float(np.sum(r * r))
    dof = max(2 * (n - 2), 1)
    s2 = ss / dof
    t = (p - c) @ v
    pperp = np.eye(3) - np.outer(v, v)
    cov_o = s2 / n * pperp
    cov_d = s2 / max(float(np.sum(t * t)), 1e-300) * pperp
    return c, v, ss, s2, cov_o, cov_d, None


def _paper(p: FloatArray):
    z = p[:, 2]
    n = p.shape[0]
    # Eq. 4-5: [a1 a2; b1 b2] = [sum xz, sum x; sum yz, sum y] [sum z^2, sum z; sum z, n]^-1
    nz = np.array([[np.sum(z * z), np.sum(z)], [np.sum(z), n]])
    if np.linalg.cond(nz) > 1e12:
        raise InputError("paper fit: all points at the same z (Eq. 5 is singular)")
    rhs = np.array([[np.sum(p[:, 0] * z), np.sum(p[:, 0])], [np.sum(p[:, 1] * z), np.sum(p[:, 1])]])
    coef = rhs @ np.linalg.inv(nz)
    a1, a2 = coef[0]
    b1, b2 = coef[1]
    rx = p[:, 0] - (a1 * z + a2)
    ry = p[:, 1] - (b1 * z + b2)
    ss = float(np.sum(rx * rx + ry * ry))
    s2 = ss / max(2 * (n - 2), 1)
    inv = np.linalg.inv(nz)  # covariance of (slope, intercept) per axis / s2
    d_raw = np.array([a1, b1, 1.0])
    norm = np.linalg.norm(d_raw)
    v = d_raw / norm
    origin = np.array([a2, b2, 0.0])
    cov_o = np.zeros((3, 3))
    cov_o[0, 0] = cov_o[1, 1] = s2 * inv[1, 1]
    # d v / d (a1, b1) for v = (a1, b1, 1) / |.|
    jac = (np.eye(3) - np.outer(v, v))[:, :2] / norm
    cov_d = jac @ (s2 * inv[0, 0] * np.eye(2)) @ jac.T
    return origin, v, ss, s2, cov_o, cov_d, np.array([a1, a2, b1, b2])


def fit_beam(
    points_mm: ArrayLike,
    *,
    method: Literal["tls", "paper"] = "tls",
    name: str = "",
    reference_direction: ArrayLike = (0.0, 0.0, 1.0),
    outlier_sigma: float = 4.0,
    max_rounds: int = 10,
) -> BeamFit:
    """Fit one beam to its calibration points.

    Parameters
    ----------
    points_mm : array_like, shape (N, 3)
        N >= 3 points on the beam, antenna frame.
    method : {"tls", "paper"}
    name : str
        For messages and the result.
    reference_direction : array_like, shape (3,)
        The fitted direction is oriented to have a positive component along it
        (points alone do not say which way the light travels).
    outlier_sigma : float
        Flag points beyond this many robust sigmas; ``inf`` disables flagging.
    max_rounds : int

    Returns
    -------
    BeamFit

    Raises
    ------
    ShapeError
        Points not of shape (N, 3).
    InputError
        Fewer than 3 points, non-finite points, a coordinate beyond
        :data:`MAX_COORDINATE_MM`, points that all coincide, or points that are not a line.
    """
    p = np.asarray(points_mm, dtype=float)
    what = f"beam {name!r}" if name else "beam"
    if p.ndim != 2 or p.shape[1] != 3:
        raise ShapeError(f"{what}: expected points of shape (N, 3), got {p.shape}")
    if p.shape[0] < 3:
        raise InputError(f"{what}: need at least 3 calibration points, got {p.shape[0]}")
    if not np.isfinite(p).all():
        raise InputError(f"{what}: calibration points must be finite")
    big = float(np.abs(p).max())
    if big > MAX_COORDINATE_MM:
        row = int(np.argmax(np.abs(p).max(1)))
        raise InputError(
            f"{what}: calibration point {row} has a coordinate of {big:.4g} mm, beyond "
            f"{MAX_COORDINATE_MM:.0e} mm (1000 km): not a point on a bench or an antenna; "
            "check the table's units (mm) and that the number was read correctly"
        )
    centre = p.mean(0)
    spread = float(np.max(np.abs(p - centre)))
    if spread <= 1e-9 * max(1.0, float(np.abs(centre).max())):
        raise InputError(
            f"{what}: all {p.shape[0]} calibration points are the same point (spread "
            f"{spread:.3g} mm): a line needs points spread along the beam (measure the "
            "spot at several distances)"
        )
    fit = _tls if method == "tls" else _paper if method == "paper" else None
    if fit is None:
        raise InputError(f"method: expected 'tls' or 'paper', got {method!r}")
    out = np.zeros(p.shape[0], dtype=bool)
    for _ in range(max_rounds):
        try:
            origin, v, ss, s2, cov_o, cov_d, coef = fit(p[~out])
        except InputError as exc:
            raise InputError(f"{what}: {exc}") from None
        r = np.linalg.norm(_perp(p, origin, v), axis=1)
        robust = np.median(r[~out]) / _RAYLEIGH_MEDIAN
        new = r > outlier_sigma * max(robust, 1e-12) if np.isfinite(outlier_sigma) else out
        if (~new).sum() < 3 or np.array_equal(new, out):
            break
        out = new
    ref = np.asarray(reference_direction, dtype=float)
    if v @ ref < 0:
        v = -v
    n_in = int((~out).sum())
    rms = float(np.sqrt(ss / n_in))
    return BeamFit(name, method, origin, v, rms, float(np.sqrt(s2)), cov_o, cov_d, out, coef)


def fit_beams(
    names: ArrayLike,
    points_mm: ArrayLike,
    *,
    method: Literal["tls", "paper"] = "tls",
    reference_direction: ArrayLike = (0.0, 0.0, 1.0),
    outlier_sigma: float = 4.0,
) -> dict[str, BeamFit]:
    """Fit every beam of a calibration table (Lin et al. 2022, Eq. 1-5, or TLS).

    Parameters
    ----------
    names : array_like of str, shape (N,)
        The beam of each point; rows are grouped by name, first-seen order kept.
    points_mm : array_like, shape (N, 3)
        Calibration points (mm, antenna frame).
    method : {"tls", "paper"}
    reference_direction : array_like, shape (3,)
        The direction the light travels, roughly (orients the lines).
    outlier_sigma : float

    Returns
    -------
    dict of str -> BeamFit
        By beam name. Put the fitted lines into a layout with
        ``dataclasses.replace(layout, origins_mm=..., directions=...)``.
    """
    n = np.asarray(names, dtype=object)
    p = np.asarray(points_mm, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or n.shape != (p.shape[0],):
        raise ShapeError(
            f"fit_beams: expected names (N,) and points (N, 3), got {n.shape} and {p.shape}"
        )
    out: dict[str, BeamFit] = {}
    for beam in dict.fromkeys(n.tolist()):
        out[beam] = fit_beam(
            p[n == beam],
            method=method,
            name=beam,
            reference_direction=reference_direction,
            outlier_sigma=outlier_sigma,
        )
    return out
