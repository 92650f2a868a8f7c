"""Levenberg-Marquardt of the ML pose solver: one problem object, two paths.

An :class:`LmProblem` holds N independent pose problems (frames, or frames x
starting poses) on the same observation slots. :func:`lm` solves them with the
compiled kernel of :mod:`._kernel` when numba is installed (the ``fast`` extra)
and with :func:`lm_numpy` otherwise; both are the same algorithm and are tested
against each other (tests/psd/test_solve.py).

The residuals are the whitened 2D spot residuals of Lin et al. 2022's
measurement model (Eq. 6-8, :meth:`.model.Layout.predict`) plus the rows of an
optional Gaussian prior; the model is linearised in the pose vector's
components (mm and Euler rad) and updated on SO(3): ``R <- exp([E de]x) R``.
Fixed components are re-imposed exactly. Gauss-Newton is tried first; damping
grows only when a step fails. A problem stops when the Newton decrement
``step^T (J^T J) step`` (the chi^2 the step could still gain, in units of the
whitened noise) is below 1e-8, i.e. the step moves the pose by 1e-4 of its own
sigma, or chi^2 changes by less than 1e-8 relative (a rejected step that small
is round-off or a flat valley).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..frames import euler_deg_from_rotation, rotation_from_euler_deg, so3_exp
from . import _kernel
from .model import Layout, euler_rate_matrix

__all__ = ["LmProblem", "LmSolution", "lm", "lm_numpy"]

FloatArray = NDArray[np.float64]
_DEG = np.pi / 180.0
#: Newton decrement (whitened chi^2) below which a problem has converged.
DECREMENT_TOL = 1e-8


class LmProblem(NamedTuple):
    """N pose problems on the same slots.

    Attributes
    ----------
    layout : Layout
    slot_det, slot_beam : ndarray of int, shape (S,)
    uv_mm : ndarray, shape (N, S, 2)
        Measured spots (mm); ignored where ``mask`` is False.
    mask : ndarray of bool, shape (N, S)
        The slots observed in each problem.
    sigma_mm : ndarray, shape (S,)
        One-sigma spot noise per coordinate (mm), > 0.
    start : ndarray, shape (N, 6)
        Starting poses ``body2antenna`` (mm, deg); NaN rows are not solved.
    free : ndarray of bool, shape (6,)
        Pose components that are estimated (the others stay at ``start``).
    prior_mean : ndarray, shape (6,)
        Prior mean (mm, deg).
    prior_isig : ndarray, shape (6,)
        Inverse prior one-sigma (1/mm, 1/deg); 0 for no prior on a component.
    max_iter : int
        Iterations at most; 0 evaluates chi^2 and ``J^T J`` at ``start``.
    """

    layout: Layout
    slot_det: NDArray[np.int64]
    slot_beam: NDArray[np.int64]
    uv_mm: FloatArray
    mask: NDArray[np.bool_]
    sigma_mm: FloatArray
    start: FloatArray
    free: NDArray[np.bool_]
    prior_mean: FloatArray
    prior_isig: FloatArray
    max_iter: int


class LmSolution(NamedTuple):
    """What :func:`lm` returns for N problems.

    Attributes
    ----------
    body2antenna : ndarray, shape (N, 6)
        Solutions (mm, deg); NaN where the start was not finite.
    chi2 : ndarray, shape (N,)
        Whitened chi^2 (spots and prior); inf where a measured beam misses its
        detector plane or the start was not finite.
    jtj : ndarray, shape (N, 6, 6)
        Whitened normal matrix ``J^T J`` at the solution (prior rows included),
        in units of (mm, mm, mm, rad, rad, rad) of the Euler angles.
    iterations : ndarray of int, shape (N,)
    uv_mm : ndarray, shape (N, S, 2) or None
        Predicted spots at the solution (NaN where not masked), if asked for.
    inside : ndarray of bool, shape (N, S) or None
        The predicted spot is on its detector's active area, front face.
    """

    body2antenna: FloatArray
    chi2: FloatArray
    jtj: FloatArray
    iterations: NDArray[np.int64]
    uv_mm: FloatArray | None = None
    inside: NDArray[np.bool_] | None = None


def lm(problem: LmProblem, *, want_pred: bool = False) -> LmSolution:
    """Solve every problem: the compiled kernel if available, else :func:`lm_numpy`.

    Parameters
    ----------
    problem : LmProblem
    want_pred : bool
        Also return the predicted spots at the solution.

    Returns
    -------
    LmSolution
    """
    if _kernel.available():
        return LmSolution(*_kernel.lm(problem, want_pred=want_pred))
    return lm_numpy(problem, want_pred=want_pred)


def lm_numpy(problem: LmProblem, *, want_pred: bool = False) -> LmSolution:
    """Batched Levenberg-Marquardt in numpy (the reference path of :func:`lm`).

    Only the problems still iterating are evaluated in each pass.

    Parameters
    ----------
    problem : LmProblem
    want_pred : bool

    Returns
    -------
    LmSolution
    """
    layout, sd, sb, uv, w_mask, sigma, start, free, prior_mean, prior_isig, max_iter = problem
    n = start.shape[0]
    s_n = sd.size
    pose = start.copy()
    ok0 = np.isfinite(pose).all(-1)
    pose[~ok0] = layout.body_nominal
    r_mat = rotation_from_euler_deg(pose[:, 3:])
    fixed = ~free
    inv_sig = 1.0 / sigma
    idx6 = np.arange(6)
    prior_j = prior_isig * np.where(idx6 < 3, 1.0, 1.0 / _DEG)

    def evaluate(rows, p, rm):
        pred, _, _, jac = layout.predict_rt(rm, p[:, :3], sd, sb, jacobian=True)
        jac[..., 3:] = jac[..., 3:] @ euler_rate_matrix(p[:, 3:])[:, None]
        m = w_mask[rows]
        r = np.where(m[..., None], (pred - uv[rows]) * inv_sig[None, :, None], 0.0)
        j = np.where(m[..., None, None], jac * inv_sig[None, :, None, None], 0.0)
        r = r.reshape(rows.size, 2 * s_n)
        j = j.reshape(rows.size, 2 * s_n, 6)
        bad = ~(np.isfinite(r).all(-1) & np.isfinite(j).all((-1, -2)))
        r = np.concatenate([np.nan_to_num(r), (p - prior_mean) * prior_isig], axis=1)
        pj = np.zeros((rows.size, 6, 6))
        pj[:, idx6, idx6] = prior_j
        j = np.concatenate([np.nan_to_num(j), pj], axis=1)
        chi2 = np.where(bad, np.inf, np.einsum("nk,nk->n", r, r))
        return r, j, chi2

    r, j, chi2 = evaluate(np.arange(n), pose, r_mat)
    lam = np.full(n, 1e-9)  # Gauss-Newton first; damping only when a step fails
    iters = np.zeros(n, dtype=np.int64)
    active = ok0 & np.isfinite(chi2)
    for _ in range(max_iter):
        rows = np.flatnonzero(active)
        if rows.size == 0:
            break
        ja, ra = j[rows], r[rows]
        jtj = np.einsum("nki,nkj->nij", ja, ja)
        jtr = np.einsum("nki,nk->ni", ja, ra)
        jtj[:, fixed, :] = 0.0
        jtj[:, :, fixed] = 0.0
        jtj[:, fixed, fixed] = 1.0
        jtr[:, fixed] = 0.0
        diag = np.maximum(np.einsum("nii->ni", jtj), 1e-30)
        a = jtj + lam[rows, None, None] * (np.eye(6) * diag[:, :, None])
        try:
            step = -np.linalg.solve(a, jtr[..., None])[..., 0]
        except np.linalg.LinAlgError:
            step = -(np.linalg.pinv(a) @ jtr[..., None])[..., 0]
        new = pose[rows].copy()
        new[:, :3] += step[:, :3]
        omega = np.einsum("nij,nj->ni", euler_rate_matrix(new[:, 3:]), step[:, 3:])
        r_new = so3_exp(omega) @ r_mat[rows]
        new[:, 3:] = euler_deg_from_rotation(r_new)
        if fixed[3:].any():
            new[:, 3:] = np.where(fixed[3:], pose[rows, 3:], new[:, 3:])
            r_new = rotation_from_euler_deg(new[:, 3:])
        r2, j2, chi2_new = evaluate(rows, new, r_new)
        chi2_old = chi2[rows].copy()
        better = chi2_new <= chi2_old
        acc = rows[better]
        pose[acc], r_mat[acc] = new[better], r_new[better]
        r[acc], j[acc] = r2[better], j2[better]
        chi2[acc] = chi2_new[better]
        lam[rows] = np.where(better, np.maximum(lam[rows] / 3.0, 1e-9), lam[rows] * 4.0)
        iters[rows] += 1
        decrement = np.einsum("ni,nij,nj->n", step, jtj, step)
        small = decrement < DECREMENT_TOL
        with np.errstate(invalid="ignore"):
            flat = np.abs(chi2_new - chi2_old) <= DECREMENT_TOL * (1.0 + chi2_old)
        active[rows[small | flat]] = False
        active[rows[~better & (lam[rows] >= 1e12)]] = False
    pose[~ok0] = np.nan
    chi2[~ok0] = np.inf
    jtj_out = np.einsum("nki,nkj->nij", j, j)
    if want_pred:
        pred, _, ins, _ = layout.predict_rt(r_mat, pose[:, :3], sd, sb)
        use = w_mask & ok0[:, None]
        return LmSolution(
            pose, chi2, jtj_out, iters, np.where(use[..., None], pred, np.nan), ins & use
        )
    return LmSolution(pose, chi2, jtj_out, iters)
