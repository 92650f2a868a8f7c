"""Fusion of two independent estimates of one pose by their covariances, with a test of
whether they agree.

For estimates ``x1, x2`` (6-vectors: mm, deg) with covariances ``P1, P2`` of the
same pose, the minimum-variance combination is (information form, e.g. Bar-Shalom,
Li & Kirubarajan, *Estimation with Applications to Tracking and Navigation*, 2001,
Eq. 2.4.2-3 for the static case)::

    P = (P1^-1 + P2^-1)^-1,    x = P (P1^-1 x1 + P2^-1 x2)

and, if both are right, ``d = x1 - x2`` has covariance ``P1 + P2`` so that
``chi2 = d' (P1 + P2)^-1 d`` follows a chi-square law with as many degrees of
freedom as components both measure. A p-value below ``p_min`` means they do not
measure the same thing (a fault, a bias, a frame error): then nothing is fused,
the status is ``inconsistent`` and the caller keeps both.

A component one estimate does not measure (its variance zero for a component
held fixed, or NaN) carries no information from it: pseudo-inverses of the
measured blocks do that.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy import special

from .. import _compiled
from ..results import Result

__all__ = ["FusedPose", "fuse_poses"]


@dataclass
class FusedPose(Result):
    """The combination of two pose estimates.

    Attributes
    ----------
    pose : ndarray, shape (6,)
        Fused (mm, deg); the PSD's (``x1``) when ``inconsistent``; NaN with no input.
    covariance : ndarray, shape (6, 6)
    chi2 : float
        Of the difference (NaN when only one estimate).
    dof : int
        Components both measure.
    p_value : float
    status : {"ok", "inconsistent", "single", "none"}
        ``single``: one estimate only (passed through).
    used : tuple of str
        Which inputs went in (``"1"``, ``"2"``).
    """

    pose: np.ndarray
    covariance: np.ndarray
    chi2: float
    dof: int
    p_value: float
    status: str
    used: tuple[str, ...]


def _measured(x: np.ndarray | None, p: np.ndarray | None) -> np.ndarray:
    if x is None or p is None:
        return np.zeros(6, dtype=bool)
    d = np.diag(p)
    return np.isfinite(x) & np.isfinite(d) & (d > 0)


def _info(p: np.ndarray, m: np.ndarray) -> np.ndarray:
    out = np.zeros((6, 6))
    if m.any():
        out[np.ix_(m, m)] = np.linalg.pinv(p[np.ix_(m, m)])
    return out


def fuse_poses(
    x1: ArrayLike | None,
    cov1: ArrayLike | None,
    x2: ArrayLike | None,
    cov2: ArrayLike | None,
    *,
    p_min: float = 1e-3,
) -> FusedPose:
    """Fuse two independent estimates of the same pose.

    Parameters
    ----------
    x1, x2 : array_like, shape (6,), or None
        The estimates (mm, deg); ``x1`` is kept when they disagree.
    cov1, cov2 : array_like, shape (6, 6), or None
        Their covariances (mm, deg).
    p_min : float
        Below this p-value of the agreement test the status is ``inconsistent``.

    Returns
    -------
    FusedPose
    """
    a = None if x1 is None else np.asarray(x1, dtype=float)
    b = None if x2 is None else np.asarray(x2, dtype=float)
    pa = None if cov1 is None else np.asarray(cov1, dtype=float)
    pb = None if cov2 is None else np.asarray(cov2, dtype=float)
    ma, mb = _measured(a, pa), _measured(b, pb)
    nan6, nan66 = np.full(6, np.nan), np.full((6, 6), np.nan)
    if not ma.any() and not mb.any():
        return FusedPose(nan6, nan66, np.nan, 0, np.nan, "none", ())
    if not mb.any() or not ma.any():
        x, p, tag = (a, pa, "1") if ma.any() else (b, pb, "2")
        return FusedPose(x.copy(), p.copy(), np.nan, 0, np.nan, "single", (tag,))
    both = ma & mb
    dof = int(both.sum())
    if dof == 6 and a.shape == b.shape == (6,) and _compiled.loaded():
        # every component from both (the monitor's usual frame): the same algebra in
        # one compiled call, 4x less time than numpy's small-array calls
        x, p = np.empty(6), np.empty((6, 6))
        chi2 = float(_compiled.fuse_full(a, pa, b, pb, x, p))
        pval = float(special.chdtrc(dof, chi2))
        if pval < p_min:
            return FusedPose(a.copy(), pa.copy(), chi2, dof, pval, "inconsistent", ("1",))
        return FusedPose(x, p, chi2, dof, pval, "ok", ("1", "2"))
    chi2, pval = np.nan, np.nan
    if dof:
        d = (a - b)[both]
        s = (pa + pb)[np.ix_(both, both)]
        chi2 = float(d @ np.linalg.pinv(s) @ d)
        # chi2.sf is chdtrc underneath, the same value without stats' 0.2 ms of
        # argument handling per call (10 frames a second)
        pval = float(special.chdtrc(dof, chi2))
        if pval < p_min:
            return FusedPose(a.copy(), pa.copy(), chi2, dof, pval, "inconsistent", ("1",))
    ia, ib = _info(pa, ma), _info(pb, mb)
    p = np.linalg.pinv(ia + ib)
    za = np.where(ma, a, 0.0)
    zb = np.where(mb, b, 0.0)
    x = p @ (ia @ za + ib @ zb)
    either = ma | mb
    x[~either] = np.nan
    return FusedPose(x, p, chi2, dof, pval, "ok", ("1", "2"))
