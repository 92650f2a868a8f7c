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

from .. import _compiled
from ..frames import euler_deg_from_rotation, rotation_from_euler_deg, so3_exp
from .model import Layout, euler_rate_matrix

__all__ = [
    "COMPILED_MIN_PROBLEMS",
    "COMPILED_MIN_TRACKED",
    "LmProblem",
    "LmSolution",
    "Tracker",
    "inverse",
    "lm",
    "lm_numpy",
    "prefer_compiled",
]

FloatArray = NDArray[np.float64]
_DEG = np.pi / 180.0
#: Newton decrement (whitened chi^2) below which a problem has converged.
DECREMENT_TOL = 1e-8

#: Smallest batch for which the compiled kernel is loaded (once loaded it
#: serves every batch): problems of one batched :func:`lm` call, and frames of
#: one tracking run (:class:`Tracker`, frame by frame: no numpy batching).
#: Measured crossover (2-core shared machine, 2026-12-13, telescope-110m, 12
#: spots): loading numba and the cached kernels costs 0.35-0.45 s in a fresh
#: process; the numpy path costs about 90 us per problem batched and 1.8 ms per
#: tracked frame more than the kernel, so they break even near 4500 problems
#: and 200 tracked frames (100 frames: 0.37 s numpy, 0.40 s compiled; 1000:
#: 2.07 s against 0.50 s).
COMPILED_MIN_PROBLEMS = 4096
COMPILED_MIN_TRACKED = 200

_KERNEL = None


def prefer_compiled(n_problems: int, tracked: bool = False) -> bool:
    """Whether a batch of ``n_problems`` runs compiled, loading the kernel if worth it.

    The kernel (numba) is used when it is available and either already loaded
    or the batch reaches ``COMPILED_MIN_PROBLEMS`` (``COMPILED_MIN_TRACKED``
    frames when ``tracked``). A caller that knows its total work in advance
    (the CLI: the file's frames) calls this once first, so that every chunk of
    a run takes the same path (the two paths agree to 1e-3 sigma, not bitwise).

    Parameters
    ----------
    n_problems : int
    tracked : bool
        The batch is a tracking run (frame by frame).

    Returns
    -------
    bool
        True: the compiled kernel is loaded and will be used.
    """
    global _KERNEL
    if not _compiled.available():
        return False
    if _KERNEL is None:
        if n_problems < (COMPILED_MIN_TRACKED if tracked else COMPILED_MIN_PROBLEMS):
            return False
        from . import _kernel

        _KERNEL = _kernel
    return True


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


def inverse(a: FloatArray) -> FloatArray:
    """Inverse of each matrix of a batch; inf for a singular one.

    The compiled kernel's LU when it is loaded (:func:`prefer_compiled`), else
    ``numpy.linalg.inv`` (frame by frame after a singular one).

    Parameters
    ----------
    a : ndarray, shape (N, k, k)

    Returns
    -------
    ndarray, shape (N, k, k)
    """
    if _KERNEL is not None and _compiled.available():
        return _KERNEL.inverse(a)
    try:
        return np.linalg.inv(a)
    except np.linalg.LinAlgError:
        out = np.empty_like(a)
        for f in range(a.shape[0]):
            try:
                out[f] = np.linalg.inv(a[f])
            except np.linalg.LinAlgError:
                out[f] = np.inf
        return out


def lm(problem: LmProblem, *, want_pred: bool = False) -> LmSolution:
    """Solve every problem: the compiled kernel (:func:`prefer_compiled`), else :func:`lm_numpy`.

    Parameters
    ----------
    problem : LmProblem
    want_pred : bool
        Also return the predicted spots at the solution.

    Returns
    -------
    LmSolution
    """
    if prefer_compiled(problem.start.shape[0]):
        return LmSolution(*_KERNEL.lm(problem, want_pred=want_pred))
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


class Tracker:
    """Frame-by-frame LM: each frame from the previous frame's accepted pose.

    One instance per chunk of F frames (the problem's rows, in time order);
    :meth:`run` tracks from a row until the first row that needs another start
    (no accepted previous frame, a gap in the frame numbers, or its own fit
    rejected) and returns it; the caller solves that row otherwise and resumes.

    Parameters
    ----------
    problem : LmProblem
        F frames; ``start`` is the reference pose of each frame (search range,
        fixed components).
    frame_no : ndarray of int, shape (F,)
    chi2_max : ndarray, shape (F,)
        A tracked fit is accepted if its chi^2 is at most this (inf: always).
    solvable : ndarray of bool, shape (F,)
        Frames that are solved at all (others are skipped and break the track).
    search_range : (float, float)
        (mm, deg) around ``start`` that an accepted pose must lie in.

    Attributes
    ----------
    pose, chi2, jtj, iterations, uv_mm, inside
        The tracked rows' results (as :class:`LmSolution`; NaN / 0 elsewhere).
    """

    def __init__(self, problem, frame_no, chi2_max, solvable, search_range) -> None:
        n, s_n = problem.start.shape[0], problem.slot_det.size
        self.compiled = prefer_compiled(n, tracked=True)
        if self.compiled:
            problem = problem._replace(
                uv_mm=np.nan_to_num(problem.uv_mm),
                mask=np.ascontiguousarray(problem.mask),
                start=np.ascontiguousarray(problem.start, dtype=float),
            )
        self.problem = problem
        self.frame_no = np.ascontiguousarray(frame_no, dtype=np.int64)
        self.chi2_max = np.ascontiguousarray(chi2_max, dtype=float)
        self.solvable = np.ascontiguousarray(solvable, dtype=bool)
        self.search_range = (float(search_range[0]), float(search_range[1]))
        self.pose = np.full((n, 6), np.nan)
        self.chi2 = np.full(n, np.nan)
        self.jtj = np.zeros((n, 6, 6))
        self.iterations = np.zeros(n, dtype=np.int64)
        self.uv_mm = np.full((n, s_n, 2), np.nan)
        self.inside = np.zeros((n, s_n), dtype=bool)

    def run(self, i0: int, seed, seed_frame: int) -> tuple[int, FloatArray, int]:
        """Track rows ``i0..`` from ``seed`` (the accepted pose of frame ``seed_frame``).

        Parameters
        ----------
        i0 : int
        seed : array_like, shape (6,)
            mm, deg.
        seed_frame : int
            Frame number of ``seed``; the row ``i0`` is tracked only if its frame
            number is ``seed_frame + 1``.

        Returns
        -------
        stop : int
            The first row that was not accepted (F if every row was).
        seed : ndarray, shape (6,)
            The last accepted pose (the given one if none).
        seed_frame : int
            Its frame number.
        """
        out = (self.pose, self.chi2, self.jtj, self.iterations, self.uv_mm, self.inside)
        if self.compiled:
            return _KERNEL.track(
                self.problem,
                out,
                i0,
                self.frame_no,
                seed,
                seed_frame,
                self.chi2_max,
                self.solvable,
                self.search_range,
            )
        return self._run_numpy(i0, np.asarray(seed, dtype=float), int(seed_frame))

    def _run_numpy(self, i0, seed, seed_frame):
        pr = self.problem
        free = pr.free
        range_mm, range_deg = self.search_range
        for f in range(i0, pr.start.shape[0]):
            if not self.solvable[f]:
                seed_frame = -(2**62)  # no good pose in this frame: the next one falls back
                continue
            if seed_frame != self.frame_no[f] - 1:
                return f, seed, seed_frame
            start = np.where(free, seed, pr.start[f])[None]
            sol = lm_numpy(
                pr._replace(uv_mm=pr.uv_mm[f : f + 1], mask=pr.mask[f : f + 1], start=start),
                want_pred=True,
            )
            self.pose[f], self.chi2[f], self.jtj[f] = sol.body2antenna[0], sol.chi2[0], sol.jtj[0]
            self.iterations[f] = sol.iterations[0]
            self.uv_mm[f], self.inside[f] = sol.uv_mm[0], sol.inside[0]
            d = sol.body2antenna[0] - pr.start[f]
            d[3:] = (d[3:] + 180.0) % 360.0 - 180.0
            lim = np.where(np.arange(6) < 3, range_mm, range_deg)
            good = bool(np.isfinite(sol.chi2[0]) and sol.chi2[0] <= self.chi2_max[f])
            good = good and bool(np.all(np.abs(d) <= lim))
            if not good:
                return f, seed, seed_frame
            seed, seed_frame = sol.body2antenna[0].copy(), int(self.frame_no[f])
        return pr.start.shape[0], seed, seed_frame
