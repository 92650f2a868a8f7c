"""Mechanism and encoder formulas of Xu et al. 2023, as tested functions.

Numbers of the seed's Sec. 2.2 recomputed from its own formulas are in
docs/encoders.md (two of them differ from the printed ones).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "bearing_deviation_angle_deg",
    "center_distance_mm",
    "dynamic_delay_error_deg",
    "eccentricity_error_exact_deg",
    "eccentricity_error_small_deg",
    "jmin_from_y2_mm",
    "minimum_backlash_mm",
]

FloatArray = NDArray[np.float64]


def eccentricity_error_exact_deg(
    beta_deg: ArrayLike, e_mm: float, radius_mm: float, phase_deg: float = 0.0
) -> FloatArray:
    """Eq. 1-2: reading error of a ring scale whose centre is off by ``e``.

    ``tan(d beta) = e sin(beta') / (R - e cos(beta'))`` with ``beta' = beta - phase``
    (phase: direction of the offset).

    Parameters
    ----------
    beta_deg : array_like, any shape
        Scale angle (deg).
    e_mm : float
        Eccentricity (mm).
    radius_mm : float
        Installation radius ``R`` (mm).
    phase_deg : float
        Direction of the offset (deg).

    Returns
    -------
    ndarray, shape of ``beta_deg``
        ``beta_1 - beta`` (deg).
    """
    b = np.deg2rad(np.asarray(beta_deg, dtype=float) - phase_deg)
    return np.rad2deg(np.arctan2(e_mm * np.sin(b), radius_mm - e_mm * np.cos(b)))


def eccentricity_error_small_deg(
    beta_deg: ArrayLike, e_mm: float, radius_mm: float, phase_deg: float = 0.0
) -> FloatArray:
    """Eq. 3, the small-angle form: ``d beta ~ e sin(beta - phase) / R``.

    Parameters
    ----------
    beta_deg : array_like, any shape
        Scale angle (deg).
    e_mm, radius_mm : float
        Eccentricity and radius (mm).
    phase_deg : float
        Direction of the offset (deg).

    Returns
    -------
    ndarray, shape of ``beta_deg``
        Reading error (deg).
    """
    b = np.deg2rad(np.asarray(beta_deg, dtype=float) - phase_deg)
    return np.rad2deg(e_mm * np.sin(b) / radius_mm)


def dynamic_delay_error_deg(delay_s: ArrayLike, omega_deg_s: ArrayLike) -> FloatArray:
    """Eq. 4: ``e_d = dt omega``.

    Parameters
    ----------
    delay_s : array_like
        Reporting delay (s).
    omega_deg_s : array_like
        Angular speed (deg/s); broadcast with ``delay_s``.

    Returns
    -------
    ndarray
        Dynamic error (deg).
    """
    return np.asarray(delay_s, dtype=float) * np.asarray(omega_deg_s, dtype=float)


def bearing_deviation_angle_deg(y1_mm: ArrayLike, span_mm: float = 150.0) -> FloatArray:
    """Eq. 5: ``theta = arctan(y1 / b)`` (Table 1).

    Parameters
    ----------
    y1_mm : array_like
        Bearing deviation (mm).
    span_mm : float
        The bearings' centre distance ``b`` (mm; ``EncoderSet.bearing_span_mm``).

    Returns
    -------
    ndarray, shape of ``y1_mm``
        Deviation angle (deg).
    """
    return np.rad2deg(np.arctan(np.asarray(y1_mm, dtype=float) / span_mm))


def minimum_backlash_mm(center_distance_mm: float, module_mm: float) -> float:
    """Eq. 6: ``J_min = 2 (0.06 + 0.0005 a + 0.03 m_n) / 3``.

    Parameters
    ----------
    center_distance_mm : float
        Centre distance ``a`` (mm).
    module_mm : float
        Normal module ``m_n`` (mm).

    Returns
    -------
    float
        Minimum backlash (mm).
    """
    return 2.0 * (0.06 + 0.0005 * center_distance_mm + 0.03 * module_mm) / 3.0


def jmin_from_y2_mm(
    y2_mm: ArrayLike, center_distance_mm: float, reference_diameter_mm: float
) -> FloatArray:
    """Eq. 7: ``a / (d/2) = y2 / J_min``, so ``J_min = y2 d / (2 a)``.

    This is the backlash the displacement ``y2`` adds; Table 3 lists it without
    the 0.1 mm of Eq. 6 for y2 > 0 (0.42, 0.84, 1.26 mm) but 0.1 mm at y2 = 0.

    Parameters
    ----------
    y2_mm : array_like
        Motor base shift (mm).
    center_distance_mm : float
        ``a`` (mm).
    reference_diameter_mm : float
        ``d`` of the elevation gear (mm).

    Returns
    -------
    ndarray, shape of ``y2_mm``
        Backlash (mm).
    """
    return np.asarray(y2_mm, dtype=float) * reference_diameter_mm / (2.0 * center_distance_mm)


def center_distance_mm(module_mm: float, teeth_1: int, teeth_2: int) -> float:
    """Standard centre distance ``a = m (z1 + z2) / 2`` (Sec. 3.4: 118 mm).

    Parameters
    ----------
    module_mm : float
        Module (mm).
    teeth_1, teeth_2 : int
        Tooth counts.

    Returns
    -------
    float
        Centre distance (mm).
    """
    return module_mm * (teeth_1 + teeth_2) / 2.0
