"""Observability: the Cramer-Rao lower bound of the pose for a layout.

Lin et al. 2022 give no bound; this is the standard Gaussian-noise Fisher
information of their measurement model (Eq. 6-8).

For Gaussian spot noise the Fisher information of the pose is ``J^T W J`` with
``J`` the Jacobian of :meth:`.model.Layout.predict` (exact for the pose vector
of docs/conventions.md) and ``W`` the inverse spot variances (noise plus the
uniform quantisation variance ``q^2 / 12`` of the detector resolution). Its
inverse bounds the covariance of any unbiased estimator; the ML solver reaches
it in the linear regime (tests/psd/test_solve.py, Monte Carlo).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError, ShapeError
from ..frames import POSE_FIELDS
from ..results import Result
from .model import Layout, check_slots

__all__ = ["Bound", "crlb"]

_DEG = np.pi / 180.0


@dataclass(frozen=True)
class Bound(Result):
    """Cramer-Rao bound at one pose (or a batch of poses, leading dims ``...``).

    Attributes
    ----------
    sigma : ndarray, shape (..., 6)
        One-sigma lower bound per pose component (mm, mm, mm, deg, deg, deg);
        inf if unobservable. Also as :attr:`sigma_mm` and :attr:`sigma_deg`.
    covariance : ndarray, shape (..., 6, 6)
        In (mm, deg) of the pose vector.
    condition : float or ndarray, shape (...)
        Condition number of the Fisher matrix after scaling it to unit
        diagonal: independent of units, it measures how nearly some DOFs are
        confused with others (1 = independent); a float for a single pose.
    n_spots : int or ndarray of int, shape (...)
    """

    sigma: NDArray[np.float64]
    covariance: NDArray[np.float64]
    condition: NDArray[np.float64] | float
    n_spots: NDArray[np.int64] | int

    @property
    def sigma_mm(self) -> NDArray[np.float64]:
        """One-sigma bound of ``x, y, z`` (mm), shape (..., 3)."""
        return self.sigma[..., :3]

    @property
    def sigma_deg(self) -> NDArray[np.float64]:
        """One-sigma bound of ``rx, ry, rz`` (deg), shape (..., 3)."""
        return self.sigma[..., 3:]

    @property
    def status(self) -> str:
        """``ok``, or ``unobservable`` when some component has no bound (a single pose)."""
        return "ok" if np.all(np.isfinite(self.sigma)) else "unobservable"

    @property
    def reason(self) -> str:
        """Why the pose is unobservable (empty when it is observable)."""
        bad = [
            k for k, v in zip(POSE_FIELDS, np.ravel(self.sigma), strict=False) if not np.isfinite(v)
        ]
        if not bad:
            return ""
        return (
            f"{int(np.ravel(self.n_spots)[0])} spot(s) on the detectors: "
            f"{', '.join(bad)} not determined (singular Fisher information)"
        )

    def as_dict(self) -> dict:
        """JSON form of a single bound (strict JSON: no NaN or inf).

        Returns
        -------
        dict
            ``status`` (``ok`` / ``unobservable``), ``reason``, ``sigma`` by pose
            component (None where unobservable), ``condition`` (None if
            infinite) and ``n_spots``.
        """
        return {
            "status": self.status,
            "reason": self.reason,
            "sigma": {
                k: (float(v) if np.isfinite(v) else None)
                for k, v in zip(POSE_FIELDS, np.ravel(self.sigma), strict=True)
            },
            "condition": float(self.condition) if np.isfinite(self.condition) else None,
            "n_spots": int(np.ravel(self.n_spots)[0]),
        }


def crlb(
    layout: Layout,
    body2antenna: ArrayLike,
    *,
    noise_um: float | ArrayLike | None = None,
    quantisation: bool = True,
    slots: tuple[ArrayLike, ArrayLike] | None = None,
    fixed: Sequence[str] = (),
    prior_sigma: ArrayLike | None = None,
    _observed: NDArray[np.bool_] | None = None,
) -> Bound:
    """Cramer-Rao lower bound of the pose.

    Parameters
    ----------
    layout : Layout
    body2antenna : array_like, shape (..., 6)
    noise_um : float or array_like (D,), optional
        Spot noise per coordinate (um, > 0); default the detectors' configured
        noise. When given, **no quantisation is added** (a pure noise figure,
        so ``noise_um=1`` on a 1 um resolution is about 4 % below the solvers'
        sigma, which always include ``q^2/12``).
    quantisation : bool
        Add the resolution's ``q^2/12`` when using the configured noise
        (what the solvers use).
    slots : (slot_det, slot_beam), optional
        Observations to count; default every beam that lands on a detector's
        active area at that pose.
    fixed : sequence of str
        Pose components known exactly (removed from the information).
    prior_sigma : array_like, shape (6,), optional
        Gaussian prior one-sigma per component (mm, deg), ``inf`` for none.

    Returns
    -------
    Bound
        Leading dims those of ``body2antenna``.

    Raises
    ------
    ShapeError
        ``body2antenna`` not (..., 6), ``prior_sigma`` not (6,).
    InputError
        A non-finite pose, zero or negative noise, an unknown fixed component.
    """
    pose = np.asarray(body2antenna, dtype=float)
    if pose.ndim == 0 or pose.shape[-1] != 6:
        raise ShapeError(f"body2antenna: expected shape (..., 6), got {pose.shape}")
    if not np.isfinite(pose).all():
        raise InputError("crlb: body2antenna must be finite (got NaN/inf)")
    sd, sb = layout.all_slots() if slots is None else check_slots(layout, *slots)
    _, _, inside, jac = layout.predict(pose, sd, sb, jacobian=True)
    if slots is not None:
        inside = np.isfinite(jac).all((-1, -2))
    if _observed is not None:  # the design's spots a spot radius inside the edge
        inside = inside & _observed
    if noise_um is None:
        var = layout.noise_mm**2 + (layout.resolution_mm**2 / 12.0 if quantisation else 0.0)
    else:
        nz = np.asarray(noise_um, dtype=float)
        if not (np.isfinite(nz).all() and np.all(nz > 0)):
            raise InputError(f"crlb: noise_um must be > 0, got {noise_um}")
        var = np.broadcast_to(nz * 1e-3, (len(layout.detector_names),)) ** 2
    if np.any(var <= 0):
        raise InputError("crlb: spot noise must be > 0 (zero noise has no bound)")
    w = np.where(inside, 1.0 / var[sd], 0.0)
    j = np.where(inside[..., None, None], jac, 0.0)
    fisher = np.einsum("...s,...sai,...saj->...ij", w, j, j)
    units = np.where(np.arange(6) < 3, 1.0, _DEG)  # to (mm, deg) parameters
    fisher = fisher * units[:, None] * units[None, :]
    if prior_sigma is not None:
        ps = np.asarray(prior_sigma, dtype=float)
        if ps.shape != (6,):
            raise ShapeError(f"prior_sigma: expected shape (6,), got {ps.shape}")
        fisher = fisher + np.diag(np.where(np.isfinite(ps), 1.0 / ps**2, 0.0))
    from .solve import free_mask

    free = free_mask(fixed)
    ff = fisher[..., free, :][..., :, free]
    dg = np.sqrt(np.maximum(np.einsum("...ii->...i", ff), 1e-300))
    normed = ff / dg[..., :, None] / dg[..., None, :]
    cond = np.linalg.cond(normed)
    cov = np.zeros((*pose.shape[:-1], 6, 6))
    singular = ~np.isfinite(cond) | (cond > 1e14)
    inv = np.linalg.pinv(ff)
    idx = np.flatnonzero(free)
    cov[..., idx[:, None], idx[None, :]] = inv
    sig = np.sqrt(np.clip(np.einsum("...ii->...i", cov), 0.0, None))
    sig = np.where(singular[..., None] & free, np.inf, sig)
    cond = np.where(singular, np.inf, cond)
    n_spots = inside.sum(-1)
    if pose.ndim == 1:
        return Bound(sig, cov, float(cond), int(n_spots))
    return Bound(sig, cov, cond, n_spots)
