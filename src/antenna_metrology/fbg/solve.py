"""Strains -> leg end nodes -> fixed-platform shift (Eq. 18) and 6-DOF pose, batched.

For a frame whose strains are all present the map is one constant matrix per
leg (precomputed). A NaN strain (broken or flagged sensor) selects that leg's
operator rebuilt without it, if the remaining sensors still condition the
strain model (``COND_UNOBSERVABLE``); otherwise the leg, and the platform pose,
get status ``unobservable`` and NaN values, never a silent number.

The platform pose is the rigid motion ``(dU, R1)`` in the global (antenna)
frame that carries the end nodes from their initial to their displaced
positions (Umeyama over the end nodes), the form Zhao et al. Eq. A1 uses; the
paper's own figure is the mean of the end-node shifts (Eq. 18), returned too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError
from ..frames import pose_from_rt, umeyama
from .model import COND_UNOBSERVABLE, PlatformModel

__all__ = ["PlatformResult", "pivot_strains", "solve_platform"]


@dataclass
class PlatformResult:
    """Per-frame results (F frames, J legs).

    Attributes
    ----------
    end_displacement : ndarray, shape (F, J, 6)
        Each leg's end node: ``dx, dy, dz`` (mm) and rotations (rad), global.
    leg_status : ndarray of str, shape (F, J)
    mean_shift_mm : ndarray, shape (F, 3)
        Eq. 18: the mean of the end-node shifts.
    pose : ndarray, shape (F, 6)
        Platform displacement ``(dU, R1)`` in the global frame (mm, deg).
    status : ndarray of str, shape (F,)
    sensors_used : ndarray of int, shape (F,)
    """

    end_displacement: NDArray[np.float64]
    leg_status: NDArray[np.object_]
    mean_shift_mm: NDArray[np.float64]
    pose: NDArray[np.float64]
    status: NDArray[np.object_]
    sensors_used: NDArray[np.int64]


def solve_platform(
    model: PlatformModel, strains: ArrayLike, gravity_change_m_s2: ArrayLike | None = None
) -> PlatformResult:
    """Solve every frame of sensor strains ``(F, m)`` (columns in ``model.sensor_names`` order).

    Strains are dimensionless (1e-6 = one microstrain).

    ``gravity_change_m_s2`` (F, 3), optional: the change of the gravity vector
    in the global frame since the reference state (known from the elevation
    angle). The legs' own weight is a distributed load, outside the end-load
    strain model; given this, its known particular solution is accounted for
    (docs/fbg.md). Without it the self-weight shows as model error.
    """
    eps = np.asarray(strains, dtype=float)
    if eps.ndim != 2 or eps.shape[1] != len(model.sensor_names):
        raise InputError(
            f"strains: expected shape (frames, {len(model.sensor_names)}), got {eps.shape}"
        )
    n, n_legs = eps.shape[0], len(model.legs)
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
            if gravity_change_m_s2 is not None:
                area = np.pi * leg.leg.radius_mm**2
                q = (
                    model.density_kg_m3
                    * 1e-9
                    * area
                    * np.asarray(gravity_change_m_s2, dtype=float).reshape(-1, 3)[rows]
                )  # N/mm
                end[rows, j] += q @ leg.load_operator(mask).T
            if not full:
                leg_status[rows, j] = "degraded"
    good = (leg_status != "unobservable").all(1)
    status = np.where(good, "ok", "unobservable").astype(object)
    shift = np.full((n, 3), np.nan)
    shift[good] = end[good, :, :3].mean(axis=1)  # Eq. 18, frames with every leg
    p0 = model.end_points_mm
    pose = np.full((n, 6), np.nan)
    if good.any():
        fit = umeyama(np.broadcast_to(p0, (good.sum(), *p0.shape)), p0 + end[good, :, :3])
        pose[good] = pose_from_rt(fit.rotation, fit.translation_mm)
    used = np.isfinite(eps).sum(1)
    return PlatformResult(end, leg_status, shift, pose, status, used)


def pivot_strains(model: PlatformModel, t_s, sensor, strain) -> tuple[np.ndarray, np.ndarray]:
    """Long strain rows -> (times (F,), strains (F, m)) in the model's sensor order;
    a missing sample is NaN."""
    t = np.asarray(t_s, dtype=float)
    times, ti = np.unique(t, return_inverse=True)
    col = {n: i for i, n in enumerate(model.sensor_names)}
    out = np.full((times.size, len(col)), np.nan)
    names = np.asarray(sensor, dtype=object)
    known = np.array([n in col for n in names], dtype=bool)
    out[ti[known], [col[n] for n in names[known]]] = np.asarray(strain, dtype=float)[known]
    return times, out
