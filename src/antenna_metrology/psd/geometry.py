"""Beam and detector geometry: where a laser line meets a detector plane.

A beam is a line ``o + s d`` in the antenna frame. A detector's active surface
is the z = 0 plane of its own frame; a spot is reported as ``(u_mm, v_mm)``, its
x and y in that frame (docs/conventions.md).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..config.models import PsdSection
from ..frames import compose, rt_from_pose

__all__ = ["beam_lines", "intersect_lines_with_plane", "spots_on_detector"]

FloatArray = NDArray[np.float64]

#: |cos| of the angle between a beam and a detector plane below which the beam
#: is taken as parallel to it (an 89.9 deg grazing incidence).
_GRAZING_COS = np.cos(np.deg2rad(89.9))


def beam_lines(psd: PsdSection) -> tuple[list[str], FloatArray, FloatArray]:
    """Beam names, origins ``(B, 3)`` in mm and unit directions ``(B, 3)``."""
    names = [b.name for b in psd.beams]
    origins = np.array([b.origin_mm for b in psd.beams], dtype=float)
    dirs = np.array([b.unit_direction() for b in psd.beams])
    return names, origins, dirs


def intersect_lines_with_plane(
    origin_mm: ArrayLike, direction: ArrayLike, plane2world: ArrayLike
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Intersect lines with the z = 0 plane of a frame.

    Parameters
    ----------
    origin_mm, direction : array_like, shape (..., 3)
        Lines in the world frame (direction need not be unit).
    plane2world : array_like, shape (..., 6)
        Pose of the plane's frame; broadcasts against the lines.

    Returns
    -------
    point_world_mm : ndarray, shape (..., 3)
    uv_mm : ndarray, shape (..., 2)
        The intersection in the plane's own x, y.
    hit : ndarray of bool, shape (...)
        False where the line is (nearly) parallel to the plane, or meets it
        behind its origin; those points are NaN.
    """
    o = np.asarray(origin_mm, dtype=float)
    d = np.asarray(direction, dtype=float)
    r, c = rt_from_pose(plane2world)
    n = r[..., :, 2]
    nd = np.sum(n * d, axis=-1)
    dn = np.linalg.norm(d, axis=-1)
    hit = np.abs(nd) > _GRAZING_COS * dn
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(hit, np.sum(n * (c - o), axis=-1) / np.where(hit, nd, 1.0), np.nan)
    hit &= s > 0
    s = np.where(hit, s, np.nan)
    p = o + s[..., None] * d
    local = np.einsum("...ji,...j->...i", r, p - c)
    return p, local[..., :2], hit


def spots_on_detector(
    psd: PsdSection, detector: str, body2antenna: ArrayLike
) -> tuple[list[str], FloatArray, NDArray[np.bool_]]:
    """Exact spots of every beam on one detector for body poses ``(..., 6)``.

    Returns
    -------
    beams : list of str
    uv_mm : ndarray, shape (..., B, 2)
    inside : ndarray of bool, shape (..., B)
        The spot falls on the active area (and the beam meets the plane).
    """
    det = next((d for d in psd.detectors if d.name == detector), None)
    if det is None:
        raise KeyError(
            f"no detector {detector!r}; expected one of {[d.name for d in psd.detectors]}"
        )
    names, o, dirs = beam_lines(psd)
    det2ant = compose(np.asarray(body2antenna, dtype=float), det.mount.as_array())
    _, uv, hit = intersect_lines_with_plane(o, dirs, det2ant[..., None, :])
    half = np.asarray(det.size_mm) / 2.0
    with np.errstate(invalid="ignore"):
        inside = hit & np.all(np.abs(uv) <= half, axis=-1)
    return names, uv, inside
