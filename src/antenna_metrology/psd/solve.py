"""Subreflector pose from 2D spots: the paper's solver, a rigid fit, and maximum likelihood.

Methods (all batched over frames):

``paper``
    Lin et al. 2022: 3D spots from Eq. 6-11 (:mod:`.reconstruct`), then the
    linearised seven-parameter fit of Eq. 15-17 (coordinate-frame convention,
    so the reported angles are ``-e``). Small-angle: biased at degrees.
``rigid``
    The same 3D spots, exact rigid fit (Umeyama, scale 1).
``ml`` (default)
    Maximum likelihood: Levenberg-Marquardt on all 2D spot residuals of every
    detector on the body, whitened by each detector's noise, with the analytic
    Jacobian of :class:`.model.Layout` and multiplicative updates on SO(3).
    Started from ``rigid`` (every valid reconstruction, so that alternative
    minima are found), else from a given pose or the nominal one. Optional
    constraints: fixed DOFs and a Gaussian prior.

Every frame gets a pose, its covariance (from the spot noise: the inverse
Fisher information at the solution), the residual RMS, the number of spots and
a status: ``ok``, ``ambiguous`` (alternatives listed), ``underdetermined``,
``outside`` (a measured beam's spot predicted off its detector), ``bad-input``.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError
from ..frames import (
    POSE_FIELDS,
    euler_deg_from_rotation,
    helmert_fit,
    rotation_from_euler_deg,
    so3_exp,
    transform_points,
    umeyama,
)
from . import _kernel
from .model import Layout, euler_rate_matrix
from .reconstruct import reconstruct_three

__all__ = ["METHODS", "PoseResult", "solve_poses"]

log = logging.getLogger(__name__)

Method = Literal["ml", "rigid", "paper"]
METHODS: tuple[str, ...] = ("ml", "rigid", "paper")
FloatArray = NDArray[np.float64]

_DEG = np.pi / 180.0
#: Two solutions closer than this (mm, deg) are the same solution.
_SAME_MM, _SAME_DEG = 1e-6, 1e-6
#: An alternative minimum is kept if its chi^2 exceeds the best by less than this
#: (25 = a 5-sigma difference for one degree of freedom).
_CHI2_ALT = 25.0
#: Whitened-Fisher condition number above which a frame is rank-deficient.
_COND_MAX = 1e12


@dataclass
class PoseResult:
    """Per-frame outcome of :func:`solve_poses` (F frames).

    Attributes
    ----------
    pose : ndarray, shape (F, 6)
        ``body2antenna``; NaN where the status is ``underdetermined`` or
        ``bad-input``.
    covariance : ndarray, shape (F, 6, 6)
        In (mm, mm, mm, deg, deg, deg); zero rows/columns for fixed DOFs.
    rms_mm : ndarray, shape (F,)
        RMS of the 2D spot residuals (per coordinate).
    chi2 : ndarray, shape (F,)
        Sum of squared whitened residuals (spots and prior).
    n_spots : ndarray of int, shape (F,)
    status : ndarray of str, shape (F,)
    iterations : ndarray of int, shape (F,)
    alternatives : dict of int -> ndarray (k, 6)
        Other solutions of ambiguous frames, by frame index.
    message : ndarray of str, shape (F,)
    """

    pose: FloatArray
    covariance: FloatArray
    rms_mm: FloatArray
    chi2: FloatArray
    n_spots: NDArray[np.int64]
    status: NDArray[np.object_]
    iterations: NDArray[np.int64]
    alternatives: dict[int, FloatArray] = field(default_factory=dict)
    message: NDArray[np.object_] | None = None

    @property
    def sigma(self) -> FloatArray:
        """One-sigma per pose component, shape (F, 6)."""
        return np.sqrt(np.clip(np.diagonal(self.covariance, axis1=-2, axis2=-1), 0, None))

    def columns(self) -> dict[str, np.ndarray]:
        """Pose columns and one-sigma columns (``s<name>``) for the poses format."""
        out: dict[str, np.ndarray] = {}
        for i, k in enumerate(POSE_FIELDS):
            out[k] = self.pose[:, i]
        sig = self.sigma
        for i, k in enumerate(POSE_FIELDS):
            out["s" + k] = np.where(np.isfinite(self.pose[:, i]), sig[:, i], np.nan)
        return out


# --------------------------------------------------------------------------- helpers


def _validate_inputs(layout: Layout, slot_det, slot_beam, uv):
    sd = np.asarray(slot_det, dtype=np.int64)
    sb = np.asarray(slot_beam, dtype=np.int64)
    uv = np.asarray(uv, dtype=float)
    if uv.ndim != 3 or uv.shape[1:] != (sd.size, 2) or sb.shape != sd.shape:
        raise InputError(
            f"spots: expected uv of shape (frames, {sd.size}, 2) for {sd.size} slots, "
            f"got {uv.shape}"
        )
    if sd.size and (sd.min() < 0 or sd.max() >= len(layout.detector_names)):
        raise InputError("slot_det: detector index out of range")
    if sb.size and (sb.min() < 0 or sb.max() >= len(layout.beam_names)):
        raise InputError("slot_beam: beam index out of range")
    pairs = set()
    for d, b in zip(sd.tolist(), sb.tolist(), strict=True):
        if (d, b) in pairs:
            raise InputError(
                f"slot ({layout.detector_names[d]}, {layout.beam_names[b]}) given twice"
            )
        pairs.add((d, b))
    return sd, sb, uv


def _body_points(layout: Layout, sd, uv):
    """Spots as 3D points in the body frame, (F, S, 3)."""
    uv0 = np.concatenate([uv, np.zeros((*uv.shape[:-1], 1))], axis=-1)
    return transform_points(layout.mounts[sd], uv0[..., None, :])[..., 0, :]


def _reconstruct_candidates(layout, sd, sb, uv, valid):
    """Per frame, candidate 3D spot sets from Eq. 6-11, one detector at a time.

    Returns a list over detectors of (frames_idx, slots_idx (n,3), points (n,C,3,3),
    ok (n,C)) for frames where that detector has >= 3 valid spots; candidates
    are filtered by facing (the detector's front towards the beams).
    """
    out = []
    for det in range(len(layout.detector_names)):
        cols = np.flatnonzero(sd == det)
        if cols.size < 3:
            continue
        v = valid[:, cols]
        frames = np.flatnonzero(v.sum(1) >= 3)
        if frames.size == 0:
            continue
        # first three valid slots of this detector in each frame
        order = np.argsort(~v[frames], axis=1, kind="stable")[:, :3]
        slots = cols[order]  # (n, 3)
        beams = sb[slots]
        o = layout.origins_mm[beams]
        d = layout.directions[beams]
        q = uv[frames[:, None], slots]  # (n, 3, 2)
        dist = np.stack(
            [
                np.linalg.norm(q[:, 0] - q[:, 1], axis=-1),
                np.linalg.norm(q[:, 0] - q[:, 2], axis=-1),
                np.linalg.norm(q[:, 1] - q[:, 2], axis=-1),
            ],
            axis=-1,
        )
        sol = reconstruct_three(o, d, dist)
        pts = sol.points_mm  # (n, 8, 3, 3)
        ok = np.isfinite(sol.s_mm).all(-1) & (sol.s_mm > 0).all(-1)
        # Facing: the proper rotation taking the detector-plane triangle onto the
        # 3D one fixes the detector normal; beams must arrive against it.
        q3 = np.concatenate([q, np.zeros((*q.shape[:-1], 1))], axis=-1)
        fit = umeyama(np.broadcast_to(q3[:, None], pts.shape), np.nan_to_num(pts))
        normal = fit.rotation[..., :, 2]
        facing = np.einsum("nci,nji->ncj", normal, d).max(-1) < 0
        ok &= facing
        out.append((frames, slots, pts, ok))
    return out


def _wrap_deg(a):
    """Angle differences into [-180, 180) deg."""
    return (a + 180.0) % 360.0 - 180.0


def _within(poses, ref, search_range):
    """Candidates within (mm, deg) of the reference pose (angle differences wrapped)."""
    dmm = np.abs(poses[..., :3] - ref[..., :3]).max(-1)
    ddeg = np.abs(_wrap_deg(poses[..., 3:] - ref[..., 3:])).max(-1)
    with np.errstate(invalid="ignore"):
        return (dmm <= search_range[0]) & (ddeg <= search_range[1])


def _rigid_from_candidates(layout, sd, uv, recon, n_frames, prior_pose, method, search_range):
    """Per-frame candidate poses from the reconstructions, (F, C, 6) and mask."""
    body_pts = _body_points(layout, sd, uv)
    max_c = 8
    cand = np.full((n_frames, max_c, 6), np.nan)
    has = np.zeros((n_frames, max_c), dtype=bool)
    for frames, slots, pts, ok in recon:
        src = body_pts[frames[:, None], slots]  # (n, 3, 3)
        src_c = np.broadcast_to(src[:, None], pts.shape)
        if method == "paper":
            poses = np.full((*pts.shape[:2], 6), np.nan)
            idx = np.argwhere(ok)
            if idx.size:
                hf = helmert_fit(src_c[ok], pts[ok], "coordinate_frame")
                poses[ok] = np.concatenate(
                    [hf.params[:, :3], np.rad2deg(-hf.params[:, 4:])], axis=-1
                )
        else:
            fit = umeyama(src_c, np.nan_to_num(pts))
            poses = np.where(ok[..., None], fit.pose, np.nan)
        # first detector with a reconstruction fills empty frames; more
        # detectors do not multiply candidates (the ML stage joins them)
        ok = ok & _within(poses, prior_pose[frames, None], search_range)
        empty = ~has.any(1)
        f_sel = frames[empty[frames]]
        sel = empty[frames]
        cand[f_sel] = poses[sel]
        has[f_sel] = ok[sel]
    # order candidates by closeness to the prior (nominal or given start)
    dist = np.linalg.norm(cand[..., :3] - prior_pose[:, None, :3], axis=-1) + np.linalg.norm(
        cand[..., 3:] - prior_pose[:, None, 3:], axis=-1
    )
    dist = np.where(has, dist, np.inf)
    order = np.argsort(dist, axis=1)
    cand = np.take_along_axis(cand, order[..., None], axis=1)
    has = np.take_along_axis(has, order, axis=1)
    return cand, has


def _joint_rigid(layout, sd, uv, recon, pose0, frames_mask):
    """Rigid fit over every detector's reconstruction, each detector's solution
    chosen nearest to the points that ``pose0`` predicts. (F, 6), NaN if none."""
    n_frames = uv.shape[0]
    n_det = len(layout.detector_names)
    body_pts = _body_points(layout, sd, uv)
    src = np.zeros((n_frames, 3 * n_det, 3))
    dst = np.zeros_like(src)
    w = np.zeros((n_frames, 3 * n_det))
    for det_i, (frames, slots, pts, ok) in enumerate(recon):
        sel = frames_mask[frames] & np.isfinite(pose0[frames]).all(-1)
        frames, slots, pts, ok = frames[sel], slots[sel], pts[sel], ok[sel]
        if frames.size == 0:
            continue
        s_body = body_pts[frames[:, None], slots]  # (n, 3, 3)
        pred = transform_points(pose0[frames], s_body)
        err = np.where(ok, np.nansum((pts - pred[:, None]) ** 2, axis=(-1, -2)), np.inf)
        c = np.argmin(err, axis=1)
        good = np.isfinite(err[np.arange(frames.size), c])
        cols = slice(3 * det_i, 3 * det_i + 3)
        src[frames[good], cols] = s_body[good]
        dst[frames[good], cols] = pts[np.arange(frames.size), c][good]
        w[frames[good], cols] = 1.0
    out = np.full((n_frames, 6), np.nan)
    some = w.sum(1) >= 3
    if some.any():
        out[some] = umeyama(src[some], dst[some], weights=w[some]).pose
    return out


def _lm(
    layout,
    sd,
    sb,
    uv,
    w_mask,
    sigma,
    start,
    free,
    prior_mean,
    prior_isig,
    max_iter,
    want_pred=False,
):
    """Batched Levenberg-Marquardt over N problems (frames x starts).

    Linearised in the pose vector's components (mm and Euler rad), updated on
    SO(3): ``R <- exp([E de]x) R``; fixed components are re-imposed exactly.
    Only the problems still iterating are evaluated.

    Returns pose (N, 6), chi2 (N,), whitened normal matrix ``J^T J`` (N, 6, 6)
    at the solution (prior rows included), iterations (N,). Uses the compiled
    kernel of :mod:`._kernel` when numba is installed (the ``fast`` extra).
    """
    if _kernel.available():
        return _kernel.lm(
            layout,
            sd,
            sb,
            uv,
            w_mask,
            sigma,
            start,
            free,
            prior_mean,
            prior_isig,
            max_iter,
            want_pred,
        )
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

    all_rows = np.arange(n)
    r, j, chi2 = evaluate(all_rows, pose, r_mat)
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
        with np.errstate(invalid="ignore"):
            dchi = chi2[acc] - chi2_new[better]
        chi2[acc] = chi2_new[better]
        lam[rows] = np.where(better, np.maximum(lam[rows] / 3.0, 1e-9), lam[rows] * 4.0)
        iters[rows] += 1
        # Converged when the step no longer matters statistically: its Newton
        # decrement step^T (J^T J) step (the chi^2 it could still gain, in units
        # of the whitened noise) is below 1e-8, i.e. it moves the pose by 1e-4
        # of its own sigma, or chi^2 changed by less than 1e-8 (taken or not: a
        # rejected step that small is round-off or a flat valley).
        decrement = np.einsum("ni,nij,nj->n", step, jtj, step)
        small = decrement < 1e-8
        with np.errstate(invalid="ignore"):
            flat = np.abs(chi2_new - chi2_old) <= 1e-8 * (1.0 + chi2_old)
        active[rows[small | flat]] = False
        active[rows[~better & (lam[rows] >= 1e12)]] = False
        del dchi
    pose[~ok0] = np.nan
    chi2[~ok0] = np.inf
    jtj_out = np.einsum("nki,nkj->nij", j, j)
    if want_pred:
        pred, _, ins, _ = layout.predict_rt(r_mat, pose[:, :3], sd, sb)
        use = w_mask & ok0[:, None]
        return pose, chi2, jtj_out, iters, (np.where(use[..., None], pred, np.nan), ins & use)
    return pose, chi2, jtj_out, iters


# --------------------------------------------------------------------------- public


def solve_poses(
    layout: Layout,
    slot_det: ArrayLike,
    slot_beam: ArrayLike,
    uv_mm: ArrayLike,
    *,
    method: Method = "ml",
    start: ArrayLike | None = None,
    fixed: Sequence[str] = (),
    prior_mean: ArrayLike | None = None,
    prior_sigma: ArrayLike | None = None,
    bad_input: ArrayLike | None = None,
    search_range: tuple[float, float] = (50.0, 10.0),
    init: Literal["rigid", "start"] = "rigid",
    max_iter: int = 50,
) -> PoseResult:
    """Solve the body pose of every frame.

    Parameters
    ----------
    layout : Layout
    slot_det, slot_beam : array_like of int, shape (S,)
        The (detector, beam) pair of each observation slot.
    uv_mm : array_like, shape (F, S, 2)
        Measured spots; NaN where a slot is not observed in a frame.
    method : {"ml", "rigid", "paper"}
    start : array_like, shape (6,) or (F, 6), optional
        Starting / prior-reference pose (previous frame, a guess); default the
        nominal body pose. ``ml`` also starts from every ``rigid`` candidate.
    fixed : sequence of str
        Pose components held at their ``start`` value (``"z_mm"``, ``"rz_deg"``).
    prior_mean, prior_sigma : array_like, shape (6,), optional
        Gaussian prior on the pose (mm, deg); ``inf`` sigma for none.
    bad_input : array_like of bool, shape (F,), optional
        Frames already known to be bad (from the data conversion).
    search_range : (mm, deg)
        Solutions farther than this from ``start`` (or the nominal pose) are
        not physical for a subreflector and are discarded (beams continue past
        their crossing point, so the spot equations also have solutions far
        behind it).
    init : {"rigid", "start"}
        ``ml`` only. ``"rigid"``: start from every solution of Eq. 9-11 that the
        spots agree with (finds alternative minima: ``ambiguous``); ``"start"``:
        start from ``start`` alone (previous frame; fastest, no ambiguity check).
    max_iter : int

    Returns
    -------
    PoseResult
    """
    if method not in METHODS:
        raise InputError(f"method: expected one of {list(METHODS)}, got {method!r}")
    if init not in ("rigid", "start"):
        raise InputError(f"init: expected 'rigid' or 'start', got {init!r}")
    sd, sb, uv = _validate_inputs(layout, slot_det, slot_beam, uv_mm)
    n_frames = uv.shape[0]
    if n_frames == 0:  # nothing observed at all (every beam missed): an empty result
        empty = np.zeros((0, 6))
        return PoseResult(
            empty,
            np.zeros((0, 6, 6)),
            np.zeros(0),
            np.zeros(0),
            np.zeros(0, np.int64),
            np.zeros(0, object),
            np.zeros(0, np.int64),
            {},
            np.zeros(0, object),
        )
    unknown = [f for f in fixed if f not in POSE_FIELDS]
    if unknown:
        raise InputError(
            f"fixed: unknown pose component(s) {unknown}; expected {list(POSE_FIELDS)}"
        )
    free = np.array([k not in fixed for k in POSE_FIELDS])
    start_pose = np.broadcast_to(
        np.asarray(layout.body_nominal if start is None else start, dtype=float), (n_frames, 6)
    ).copy()
    pm = np.zeros(6) if prior_mean is None else np.asarray(prior_mean, dtype=float)
    ps = np.full(6, np.inf) if prior_sigma is None else np.asarray(prior_sigma, dtype=float)
    if pm.shape != (6,) or ps.shape != (6,) or np.any(ps <= 0):
        raise InputError("prior_mean and prior_sigma: expected 6 values each, sigma > 0")
    prior_isig = np.where(np.isfinite(ps), 1.0 / ps, 0.0)
    has_prior = prior_isig > 0

    infinite = np.isinf(uv).any(axis=(1, 2))
    bad = infinite | (
        np.zeros(n_frames, bool) if bad_input is None else np.asarray(bad_input, dtype=bool)
    )
    finite = np.isfinite(uv).all(-1)
    valid = finite & ~bad[:, None]
    n_spots = finite.sum(1)  # reported as given, also for bad frames
    sigma = np.sqrt(layout.noise_mm[sd] ** 2 + layout.resolution_mm[sd] ** 2 / 12.0)
    sigma = np.where(sigma > 0, sigma, 1e-6)  # noise-free config: weights stay finite

    status = np.full(n_frames, "ok", dtype=object)
    message = np.full(n_frames, "", dtype=object)
    n_info = 2 * valid.sum(1) + has_prior.sum() + (~free).sum()
    no_constraints = int((~free).sum() + has_prior.sum()) == 0
    under = ~bad & ((n_info < 6) | ((valid.sum(1) < 3) & no_constraints))
    status[bad] = "bad-input"
    message[infinite] = "infinite spot coordinate"
    status[under] = "underdetermined"
    message[under] = "fewer than 3 spots (and too few constraints)"
    solvable = ~bad & ~under

    pose = np.full((n_frames, 6), np.nan)
    cov = np.full((n_frames, 6, 6), np.nan)
    chi2 = np.full(n_frames, np.nan)
    iters = np.zeros(n_frames, dtype=np.int64)
    alternatives: dict[int, FloatArray] = {}
    uv_f = np.where(valid[..., None], uv, np.nan)

    def run_lm(frame_idx, starts, n_iter, want_pred=False):
        """LM on chosen (frame, start) pairs; results scattered by pair."""
        return _lm(
            layout,
            sd,
            sb,
            uv_f[frame_idx],
            valid[frame_idx],
            sigma,
            np.where(free, starts, start_pose[frame_idx]),
            free,
            pm,
            prior_isig,
            n_iter,
            want_pred,
        )

    n_c = 1
    predicted = None
    if method in ("rigid", "paper") or init == "rigid":
        recon = _reconstruct_candidates(layout, sd, sb, uv_f, valid & solvable[:, None])
        cand, has = _rigid_from_candidates(
            layout,
            sd,
            uv_f,
            recon,
            n_frames,
            start_pose,
            "paper" if method == "paper" else "rigid",
            search_range,
        )
        n_c = cand.shape[1]
        # keep the candidates that every detector's spots agree with
        pf, pc = np.nonzero(has)
        chi_c = np.full((n_frames, n_c), np.inf)
        if pf.size:
            chi_c[pf, pc] = run_lm(pf, cand[pf, pc], 0)[1]
        with np.errstate(invalid="ignore"):
            best_chi = chi_c.min(1, initial=np.inf)
            has &= chi_c <= best_chi[:, None] + np.maximum(_CHI2_ALT, best_chi[:, None])
    else:
        recon = []
        cand = np.full((n_frames, 1, 6), np.nan)
        has = np.zeros((n_frames, 1), dtype=bool)

    if method in ("rigid", "paper"):
        first = np.argmax(has, axis=1)
        got = solvable & has.any(1)
        pose[got] = cand[got, first[got]]
        if method == "rigid" and len(recon) > 1:
            joint = _joint_rigid(layout, sd, uv_f, recon, pose, got)
            pose = np.where(np.isfinite(joint).all(-1)[:, None], joint, pose)
        nocand = solvable & ~got
        status[nocand] = "underdetermined"
        message[nocand] = "no detector with 3 spots and a real solution of Eq. 9-11"
        for f in np.flatnonzero(got & (has.sum(1) > 1)):
            others = [k for k in np.flatnonzero(has[f]) if k != first[f]]
            alternatives[int(f)] = cand[f, others]
            status[f] = "ambiguous"
            message[f] = f"{has[f].sum()} solutions of Eq. 9-11 fit the spots"
        # covariance from the ML Fisher information at the solution (no iteration)
        at = np.where(got[:, None], pose, layout.body_nominal)
        _, chi2_at, jtj, _ = run_lm(np.arange(n_frames), at, 0)
        chi2[got] = chi2_at[got]
    elif init == "start":
        # the monitoring path: one start per frame (the previous pose), no
        # candidate bookkeeping
        rows = np.flatnonzero(solvable)
        jtj = np.zeros((n_frames, 6, 6))
        predicted = np.full((n_frames, sd.size, 2), np.nan)
        pred_inside = np.zeros((n_frames, sd.size), dtype=bool)
        if rows.size:
            p_r, chi_r, jtj_r, it_r, pred_r = run_lm(rows, start_pose[rows], max_iter, True)
            fine = np.isfinite(chi_r) & _within(p_r, start_pose[rows], search_range)
            keep = rows[fine]
            pose[keep], chi2[keep], iters[keep] = p_r[fine], chi_r[fine], it_r[fine]
            jtj[keep] = jtj_r[fine]
            predicted[keep] = pred_r[0][fine]
            pred_inside[keep] = pred_r[1][fine]
            lost = rows[~fine]
            status[lost] = "outside"
            message[lost] = "no pose near the start puts every measured beam on its detector"
    else:
        # ML from every consistent candidate, or from the start pose
        no_cand = ~has.any(1)
        starts = np.concatenate([cand, start_pose[:, None]], axis=1)  # (F, C+1, 6)
        use = np.concatenate([has, no_cand[:, None]], axis=1) & solvable[:, None]
        c = starts.shape[1]
        pf, pc = np.nonzero(use)
        p_all = np.full((n_frames, c, 6), np.nan)
        chi_all = np.full((n_frames, c), np.inf)
        it_all = np.zeros((n_frames, c), dtype=np.int64)
        jtj = np.zeros((n_frames, 6, 6))
        if pf.size:
            p_r, chi_r, j_r, it_r = run_lm(pf, starts[pf, pc], max_iter)
            p_all[pf, pc], chi_all[pf, pc], it_all[pf, pc] = p_r, chi_r, it_r
        in_range = _within(p_all, start_pose[:, None], search_range)
        chi_all = np.where(in_range, chi_all, np.inf)
        fr = np.arange(n_frames)
        # among minima of equal chi^2 (exactly determined frames: every
        # solution fits), take the one nearest the start pose
        with np.errstate(invalid="ignore"):
            low = chi_all.min(1, initial=np.inf)[:, None]
            tie = chi_all <= low + 1e-6 * (1.0 + low)
        near = np.abs(p_all[..., :3] - start_pose[:, None, :3]).sum(-1) + np.abs(
            _wrap_deg(p_all[..., 3:] - start_pose[:, None, 3:])
        ).sum(-1)
        best = np.argmin(np.where(tie, near, np.inf), axis=1)
        ok_f = solvable & np.isfinite(chi_all[fr, best])
        pose[ok_f] = p_all[fr, best][ok_f]
        chi2[ok_f] = chi_all[fr, best][ok_f]
        iters[ok_f] = it_all[fr, best][ok_f]
        if pf.size:
            sel = (pc == best[pf]) & ok_f[pf]
            jtj[pf[sel]] = j_r[sel]
        failed = solvable & ~ok_f
        status[failed] = "outside"
        message[failed] = "no start pose puts every measured beam on its detector"
        # alternatives: other converged minima with chi^2 close to the best
        with np.errstate(invalid="ignore"):
            close = (chi_all - chi_all[fr, best][:, None] < _CHI2_ALT) & np.isfinite(chi_all)
        for f in np.flatnonzero(ok_f & (close.sum(1) > 1)):
            alts: list[np.ndarray] = []
            for k in np.flatnonzero(close[f]):
                p = p_all[f, k]
                dist_mm = np.abs(p[:3] - pose[f, :3]).max()
                dist_deg = np.abs(_wrap_deg(p[3:] - pose[f, 3:])).max()
                distinct = dist_mm > _SAME_MM * 1e3 or dist_deg > _SAME_DEG * 1e3
                if distinct and all(np.abs(p - a).max() > 1e-3 for a in alts):
                    alts.append(p)
            if alts:
                alternatives[int(f)] = np.array(alts)
                status[f] = "ambiguous"
                message[f] = f"{len(alts) + 1} poses fit the spots equally well"

    # covariance (inverse Fisher information) and rank check
    have = np.isfinite(pose).all(-1)
    jtj_free = jtj[:, free][:, :, free]
    scale = np.sqrt(np.maximum(np.einsum("nii->ni", jtj_free), 1e-300))
    normed = jtj_free / scale[:, :, None] / scale[:, None, :]
    # Invert the normalised (unit-diagonal) Fisher matrix, better conditioned
    # than the raw one, and take its Frobenius condition number
    # ||N|| ||N^-1|| (between the 2-norm condition and sqrt(6) times it: the
    # rank test below needs no more, and it costs no eigenvalue solve).
    k_free = int(free.sum())
    n_inv = np.full_like(normed, np.nan)
    if have.any():
        sub = np.where(have[:, None, None], normed, np.eye(k_free))
        try:
            n_inv[:] = np.linalg.inv(sub)
        except np.linalg.LinAlgError:
            for f in range(n_frames):
                try:
                    n_inv[f] = np.linalg.inv(sub[f])
                except np.linalg.LinAlgError:
                    n_inv[f] = np.inf
    with np.errstate(invalid="ignore", over="ignore"):
        cond = np.sqrt((normed * normed).sum((1, 2)) * (n_inv * n_inv).sum((1, 2)))
    cond = np.where(have & np.isfinite(cond), cond, np.inf)
    deficient = have & (cond > _COND_MAX) & (status != "bad-input")
    status[deficient] = "underdetermined"
    message[deficient] = "rank-deficient: some pose component is not observed"
    good_rank = have & ~deficient
    inv = np.where(good_rank[:, None, None], n_inv / scale[:, :, None] / scale[:, None, :], np.nan)
    units = np.where(np.arange(6) < 3, 1.0, 1.0 / _DEG)[free]
    inv = inv * units[None, :, None] * units[None, None, :]
    if free.all():
        cov_full = inv
    else:
        cov_full = np.zeros((n_frames, 6, 6))
        cov_full[np.ix_(np.arange(n_frames), np.flatnonzero(free), np.flatnonzero(free))] = inv
    cov = np.where(have[:, None, None], cov_full, np.nan)

    # residual RMS and the outside check at the solution
    if predicted is not None:  # from the solver itself (the start path)
        pred, inside = predicted, pred_inside
    else:
        pred, _, inside, _ = layout.predict(
            np.where(have[:, None], pose, layout.body_nominal), sd, sb
        )
    res = np.where(valid[..., None], pred - uv_f, np.nan)
    sq = np.where(valid[..., None], res, 0.0) ** 2
    n_used = valid.sum(1)
    rms = np.sqrt(sq.reshape(n_frames, -1).sum(1) / np.maximum(2 * n_used, 1))
    rms = np.where(have & (n_used > 0), rms, np.nan)
    off = have & (valid & ~inside).any(1)
    status[off] = "outside"
    message[off] = "a measured beam's spot is predicted off its detector"
    pose[status == "underdetermined"] = np.nan
    pose[status == "bad-input"] = np.nan
    return PoseResult(
        pose, cov, rms, chi2, n_spots.astype(np.int64), status, iters, alternatives, message
    )
