"""Gravity in the global frame as the antenna pitches (the legs' self-weight term).

At pitch ``a`` gravity is ``-g Rot(axis, -a) e_z``: it points down -z at
``a = 0`` and turns about ``elevation_axis`` as the antenna tips (Zhao et al.
2019, Sec. 4: the lab structure is pitched from 0 to 90 deg). The pitch is
measured from the zenith, ``elevation = 90 - pitch`` (docs/conventions.md).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ShapeError

__all__ = ["STANDARD_GRAVITY_M_S2", "gravity_change", "gravity_vector"]

#: Standard gravity (m/s^2), the configuration's default.
STANDARD_GRAVITY_M_S2 = 9.80665


def _axis(elevation_axis: ArrayLike) -> NDArray[np.float64]:
    a = np.asarray(elevation_axis, dtype=float)
    if a.shape != (3,):
        raise ShapeError(f"elevation_axis: expected shape (3,), got {a.shape}")
    n = np.linalg.norm(a)
    if n == 0:
        raise ShapeError("elevation_axis: expected a non-zero vector")
    return a / n


def gravity_vector(
    pitch_deg: ArrayLike,
    elevation_axis: ArrayLike = (1.0, 0.0, 0.0),
    gravity_m_s2: float = STANDARD_GRAVITY_M_S2,
) -> NDArray[np.float64]:
    """Gravity acceleration in the global frame at pitch angles.

    Parameters
    ----------
    pitch_deg : array_like, shape (...)
        Pitch angles (deg) from the zenith: 0 = antenna pointing at the zenith,
        ``elevation = 90 - pitch`` (docs/conventions.md).
    elevation_axis : array_like, shape (3,)
        Axis the structure pitches about, global frame (any length).
    gravity_m_s2 : float
        Magnitude of gravity (m/s^2).

    Returns
    -------
    ndarray, shape (..., 3)
        Gravity (m/s^2), global frame: ``-g Rot(axis, -pitch) e_z``.
    """
    from scipy.spatial.transform import Rotation

    a = _axis(elevation_axis)
    p = np.asarray(pitch_deg, dtype=float)
    rot = Rotation.from_rotvec(-np.deg2rad(p.reshape(-1))[:, None] * a[None, :])
    return (-gravity_m_s2 * rot.apply([0.0, 0.0, 1.0])).reshape(*p.shape, 3)


def gravity_change(
    pitch_deg: ArrayLike,
    elevation_axis: ArrayLike = (1.0, 0.0, 0.0),
    gravity_m_s2: float = STANDARD_GRAVITY_M_S2,
) -> NDArray[np.float64]:
    """Change of the gravity vector since pitch 0 (the reference state).

    What the legs' self-weight term of :func:`~antenna_metrology.fbg.solve_platform`
    needs (docs/fbg.md).

    Parameters
    ----------
    pitch_deg : array_like, shape (A,) or scalar
        Pitch angles (deg).
    elevation_axis : array_like, shape (3,)
    gravity_m_s2 : float

    Returns
    -------
    ndarray, shape (A, 3)
        ``g(pitch) - g(0)`` in the global frame (m/s^2).
    """
    p = np.atleast_1d(np.asarray(pitch_deg, dtype=float)).reshape(-1)
    return gravity_vector(p, elevation_axis, gravity_m_s2) - gravity_vector(
        0.0, elevation_axis, gravity_m_s2
    )
