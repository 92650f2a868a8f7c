"""3D spots from 2D spots and their beams: Lin et al. 2022, Eq. 6-11, all solutions.

Three spots lie on three known lines, ``P_i = o_i + s_i d_i`` (unit ``d_i``), and
their mutual distances equal those measured on the detector plane (Eq. 9-11).
That is three quadratics in ``(s1, s2, s3)``: by Bezout up to eight real
solutions, and the paper's figure of one is a choice, not a fact.

All real solutions are found without a starting guess (docs/psd.md):

1. ``f12(s1, s2) = 0`` is an ellipse in the (s1, s2) plane (its quadratic part
   ``s1^2 + s2^2 - 2 k12 s1 s2`` is positive definite for non-parallel beams);
   parametrise it by an angle ``phi``.
2. ``f13 - f23`` is *linear* in ``s3``: ``s3 = -M(s1, s2) / L(s1, s2)``.
3. Substituted into ``f13`` and multiplied by ``L^2``, the remaining condition is
   ``h(phi) = 0`` with ``h`` a trigonometric polynomial of degree 4 (at most
   eight roots, matching Bezout). Its Fourier coefficients come exactly from
   16 samples (FFT); the roots are the unit-modulus eigenvalues of the
   companion matrix of ``z^4 h``, polished by Newton on ``h``.

Every candidate is then checked against all three equations. Solutions can be
filtered by the detector facing the beams (the triangle's mirror image is a
solution too) and ranked by closeness to a prior.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ShapeError

__all__ = ["SpotSolutions", "reconstruct_three"]

FloatArray = NDArray[np.float64]

#: Residual |f_ij| relative to the equations' largest terms for a candidate to count.
_ACCEPT_REL = 1e-11


@dataclass(frozen=True)
class SpotSolutions:
    """All real solutions of Lin et al. 2022, Eq. 9-11, for each frame.

    Attributes
    ----------
    s_mm : ndarray, shape (F, 8, 3)
        Line parameters of the solutions, NaN-padded.
    points_mm : ndarray, shape (F, 8, 3, 3)
        The three 3D spots of each solution.
    count : ndarray of int, shape (F,)
        Number of real solutions found.
    """

    s_mm: FloatArray
    points_mm: FloatArray
    count: NDArray[np.int64]


def _fij(si, sj, k, di_dot, dj_dot, c0):
    return si * si + sj * sj - 2 * k * si * sj + 2 * di_dot * si - 2 * dj_dot * sj + c0


def reconstruct_three(
    origins_mm: ArrayLike, directions: ArrayLike, distances_mm: ArrayLike
) -> SpotSolutions:
    """Solve Eq. 9-11 for three spots on three lines, batched over frames.

    Parameters
    ----------
    origins_mm, directions : array_like, shape (..., 3, 3)
        Beam ``i`` is ``origins_mm[..., i, :] + s * directions[..., i, :]``;
        directions are normalised here.
    distances_mm : array_like, shape (..., 3)
        ``(D12, D13, D23)``: the spot distances measured on the detector.

    Returns
    -------
    SpotSolutions
        Batch flattened to F frames in C order.
    """
    o = np.asarray(origins_mm, dtype=float)
    d = np.asarray(directions, dtype=float)
    dist = np.asarray(distances_mm, dtype=float)
    if o.shape[-2:] != (3, 3) or d.shape[-2:] != (3, 3) or dist.shape[-1:] != (3,):
        raise ShapeError(
            "reconstruct_three: expected origins and directions (..., 3, 3) and distances "
            f"(..., 3), got {o.shape}, {d.shape}, {dist.shape}"
        )
    try:
        batch = np.broadcast_shapes(o.shape[:-2], d.shape[:-2], dist.shape[:-1])
    except ValueError:
        raise ShapeError(
            f"reconstruct_three: batch shapes {o.shape[:-2]}, {d.shape[:-2]}, "
            f"{dist.shape[:-1]} do not broadcast"
        ) from None
    o = np.broadcast_to(o, (*batch, 3, 3)).reshape(-1, 3, 3)
    d = np.broadcast_to(d, (*batch, 3, 3)).reshape(-1, 3, 3)
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    dist = np.broadcast_to(dist, (*batch, 3)).reshape(-1, 3)
    n = o.shape[0]
    d12, d13, d23 = dist[:, 0], dist[:, 1], dist[:, 2]
    # Precondition: move each line's origin to its point nearest the lines'
    # least-squares meeting point, so that the s values (and the round-off of
    # their squares) are of the size of the spot pattern, not of the 6 m beam
    # length. Lines that do not nearly meet keep their origins.
    proj = np.eye(3) - d[..., :, None] * d[..., None, :]  # (F, 3, 3, 3)
    a_m = proj.sum(1)
    b_m = np.einsum("fkij,fkj->fi", proj, o)
    meet_ok = np.linalg.cond(a_m) < 1e8
    meet = np.linalg.solve(
        np.where(meet_ok[:, None, None], a_m, np.eye(3)),
        np.where(meet_ok[:, None], b_m, 0.0)[..., None],
    )[..., 0]
    s0 = np.where(meet_ok[:, None], np.einsum("fki,fki->fk", meet[:, None] - o, d), 0.0)
    o = o + s0[..., None] * d

    def coeffs(i, j, dij):
        delta = o[:, i] - o[:, j]
        k = np.sum(d[:, i] * d[:, j], axis=-1)
        return (
            k,
            np.sum(delta * d[:, i], -1),
            np.sum(delta * d[:, j], -1),
            np.sum(delta * delta, -1) - dij**2,
        )

    k12, a12, b12, c12 = coeffs(0, 1, d12)
    k13, a13, b13, c13 = coeffs(0, 2, d13)
    k23, a23, b23, c23 = coeffs(1, 2, d23)

    # --- ellipse f12(s1, s2) = 0: s^T Q s + 2 g^T s + c = 0 with Q = [[1,-k],[-k,1]]
    g = np.stack([a12, -b12], axis=-1)
    det_q = 1.0 - k12**2
    ok = det_q > 1e-14  # parallel beams 1 and 2: no ellipse (handled as no solution)
    inv_q = np.stack([np.stack([np.ones(n), k12], -1), np.stack([k12, np.ones(n)], -1)], -2)
    inv_q = inv_q / np.where(ok, det_q, 1.0)[:, None, None]
    m = -np.einsum("fij,fj->fi", inv_q, g)
    f0 = np.einsum("fi,fi->f", g, m) + c12  # value at the centre
    ok &= f0 < 0
    # Q = V diag(lam) V^T; lam = 1 -+ k along (1, 1)/sqrt2 and (1, -1)/sqrt2
    lam = np.stack([1.0 - k12, 1.0 + k12], axis=-1)
    v = np.array([[1.0, 1.0], [1.0, -1.0]]) / np.sqrt(2.0)  # columns
    with np.errstate(divide="ignore", invalid="ignore"):  # parallel beams: masked by ok
        radii = np.sqrt(np.where(ok[:, None], -f0[:, None] / lam, 0.0))
    axes = v[None] * radii[:, None, :]  # (F, 2, 2): s = m + axes @ (cos, sin)

    def curve(phi):
        """s1, s2, L, M and h on the ellipse at angles phi (F, K)."""
        cs = np.stack([np.cos(phi), np.sin(phi)], axis=-1)
        s = m[:, None, :] + np.einsum("fij,fkj->fki", axes, cs)
        s1, s2 = s[..., 0], s[..., 1]
        # f13 - f23 = s3 * L + M (the s3^2 terms cancel)
        lin = 2.0 * (k23[:, None] * s2 - k13[:, None] * s1 + (-b13 + b23)[:, None])
        mm = (
            s1 * s1 - s2 * s2 + 2 * a13[:, None] * s1 - 2 * a23[:, None] * s2 + (c13 - c23)[:, None]
        )
        # h = L^2 f13(s1, -M/L)
        h = (
            lin**2 * (s1 * s1 + 2 * a13[:, None] * s1 + c13[:, None])
            + mm**2
            + 2 * k13[:, None] * s1 * mm * lin
            + 2 * b13[:, None] * mm * lin
        )
        return s1, s2, lin, mm, h

    # --- Fourier coefficients of the degree-4 trigonometric polynomial h
    n_s = 16
    phi_s = 2 * np.pi * np.arange(n_s) / n_s
    _, _, _, _, h_s = curve(np.broadcast_to(phi_s, (n, n_s)))
    c = np.fft.fft(h_s, axis=-1) / n_s  # c[k] ~ coefficient of e^{i k phi}
    # z^4 h(z) = sum_{k=-4}^{4} c_k z^{k+4}: polynomial coefficients, highest first
    poly = np.stack([c[:, k % n_s] for k in range(4, -5, -1)], axis=-1)
    scale = np.max(np.abs(poly), axis=-1, keepdims=True)
    poly = poly / np.where(scale > 0, scale, 1.0)
    lead = poly[:, 0]
    ok &= np.abs(lead) > 1e-13
    comp = np.zeros((n, 8, 8), dtype=complex)
    comp[:, 0, :] = -poly[:, 1:] / np.where(ok, lead, 1.0)[:, None]
    comp[:, np.arange(1, 8), np.arange(7)] = 1.0
    comp[~ok] = np.eye(8)
    z = np.linalg.eigvals(comp)  # (F, 8)
    on_circle = np.abs(np.abs(z) - 1.0) < 1e-3
    phi = np.angle(z)
    # --- Newton on h(phi), using the exact Fourier series for h'
    kk = np.arange(-4, 5)
    ck = np.stack([c[:, k % n_s] for k in kk], axis=-1)  # (F, 9)
    for _ in range(6):
        e = np.exp(1j * phi[..., None] * kk)
        hv = np.real(np.sum(ck[:, None, :] * e, -1))
        dh = np.real(np.sum(1j * kk * ck[:, None, :] * e, -1))
        step = np.where(np.abs(dh) > 0, hv / np.where(dh == 0, 1.0, dh), 0.0)
        phi = phi - np.clip(step, -0.1, 0.1)
    s1, s2, lin, mm, _ = curve(phi)
    with np.errstate(divide="ignore", invalid="ignore"):
        s3 = -mm / lin
    sol = np.stack([s1, s2, s3], axis=-1)  # (F, 8, 3)
    # --- polish on the full system (f12, f13, f23): the trigonometric form loses
    # digits when beams are nearly parallel (an elongated ellipse), Newton on
    # the three quadratics restores them (quadratic convergence, 3x3 solves).
    pairs = ((0, 1, k12, a12, b12, c12), (0, 2, k13, a13, b13, c13), (1, 2, k23, a23, b23, c23))
    for _ in range(8):
        fv = np.zeros(sol.shape)
        jm = np.zeros((*sol.shape, 3))
        for row, (i, j, k, a, b, c0) in enumerate(pairs):
            si, sj = sol[..., i], sol[..., j]
            fv[..., row] = _fij(si, sj, k[:, None], a[:, None], b[:, None], c0[:, None])
            jm[..., row, i] = 2 * si - 2 * k[:, None] * sj + 2 * a[:, None]
            jm[..., row, j] = 2 * sj - 2 * k[:, None] * si - 2 * b[:, None]
        finite = np.isfinite(fv).all(-1) & np.isfinite(jm).all((-1, -2))
        jm = np.where(finite[..., None, None], jm, np.eye(3))
        fv = np.where(finite[..., None], fv, 0.0)
        det = np.abs(np.linalg.det(jm))
        jm = np.where((det > 1e-300)[..., None, None], jm, np.eye(3))
        sol = sol - np.linalg.solve(jm, fv[..., None])[..., 0]
    s1, s2, s3 = sol[..., 0], sol[..., 1], sol[..., 2]
    # --- accept a candidate only if all three equations hold
    f12 = _fij(s1, s2, k12[:, None], a12[:, None], b12[:, None], c12[:, None])
    f13 = _fij(s1, s3, k13[:, None], a13[:, None], b13[:, None], c13[:, None])
    f23 = _fij(s2, s3, k23[:, None], a23[:, None], b23[:, None], c23[:, None])
    # round-off of f is relative to its largest terms, the s^2 ones
    ref = (dist**2).max(-1, keepdims=True) + np.nanmax(sol**2, axis=-1, initial=0.0) + 1.0
    resid = np.maximum.reduce([np.abs(f12), np.abs(f13), np.abs(f23)]) / ref
    good = ok[:, None] & on_circle & np.isfinite(resid) & (resid < _ACCEPT_REL)
    # remove duplicates (a double root, or two eigenvalues polished to one root)
    sol = np.where(good[..., None], sol, np.nan)
    order = np.argsort(~good, axis=1, kind="stable")
    sol = np.take_along_axis(sol, order[..., None], axis=1)
    good = np.take_along_axis(good, order, axis=1)
    tol = 1e-7 * (1.0 + np.abs(sol).max(-1))
    for i in range(8):
        for j in range(i):
            same = good[:, i] & good[:, j] & (np.abs(sol[:, i] - sol[:, j]).max(-1) < tol[:, i])
            good[:, i] &= ~same
    sol = np.where(good[..., None], sol, np.nan)
    order = np.argsort(~good, axis=1, kind="stable")
    sol = np.take_along_axis(sol, order[..., None], axis=1)
    count = good.sum(axis=1)
    pts = o[:, None, :, :] + sol[..., :, None] * d[:, None, :, :]
    s_user = sol + s0[:, None, :]  # back to the caller's origins
    return SpotSolutions(s_user, pts, count.astype(np.int64))
