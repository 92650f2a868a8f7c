"""Subreflector pose from 2D spots: the paper's solver, a rigid fit, and maximum likelihood.

Methods (all batched over frames), one function each behind :func:`solve_poses`:

``paper``
    Lin et al. 2022: 3D spots from Eq. 6-11 (:mod:`.reconstruct`), then the
    linearised seven-parameter fit of Eq. 15-17 (coordinate-frame convention,
    so the reported angles are ``-e``). Small-angle: biased at degrees.
``rigid``
    The same 3D spots, exact rigid fit (Umeyama, scale 1), joint over detectors.
``ml`` (default)
    Maximum likelihood: Levenberg-Marquardt (:mod:`.lm`) on all 2D spot
    residuals of every detector on the body, whitened by each detector's noise,
    with the analytic Jacobian of :class:`.model.Layout` and multiplicative
    updates on SO(3). Started from every consistent ``rigid`` candidate
    (:mod:`.candidates`; ``init="rigid"``, finds alternative minima), or from a
    given pose (``init="start"``, the monitoring path). Optional constraints:
    fixed DOFs and a Gaussian prior.

Every frame gets a pose, its covariance (the inverse Fisher information at the
solution, from the spot noise), the residual RMS, the number of spots and a
status: ``ok``, ``ambiguous`` (alternatives listed), ``underdetermined``,
``outside`` (a measured beam's spot predicted off its detector), ``bad-input``.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError, ShapeError
from ..frames import POSE_FIELDS
from ..results import Result
from .candidates import candidate_poses, joint_rigid, reconstruct_candidates, within, wrap_deg
from .data import SpotFrames, spots_to_frames
from .lm import LmProblem, LmSolution, lm
from .model import Layout, check_slots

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
class PoseResult(Result):
    """Per-frame outcome of :func:`solve_poses` (F frames).

    Attributes
    ----------
    body2antenna : ndarray, shape (F, 6)
        The body pose (mm, deg); NaN where the status is ``underdetermined`` or
        ``bad-input``.
    covariance_mm_deg : ndarray, shape (F, 6, 6)
        Covariance of ``body2antenna`` in (mm, mm, mm, deg, deg, deg): the
        inverse Fisher information at the solution; zero rows/columns for fixed
        DOFs.
    rms_mm : ndarray, shape (F,)
        RMS of the 2D spot residuals (per coordinate, mm).
    chi2 : ndarray, shape (F,)
        Sum of squared whitened residuals (spots and prior).
    n_spots : ndarray of int, shape (F,)
        Finite spots given.
    status : ndarray of str, shape (F,)
        ``ok``, ``ambiguous``, ``underdetermined``, ``outside``, ``bad-input``.
    iterations : ndarray of int, shape (F,)
    alternatives : dict of int -> ndarray (k, 6)
        Other ``body2antenna`` solutions of ambiguous frames, by row index.
    message : ndarray of str, shape (F,)
        Why a frame is not ``ok`` (empty if it is).
    frame : ndarray of int, shape (F,)
        Frame numbers (those of the :class:`.data.SpotFrames`; else 0..F-1).
    t_s : ndarray, shape (F,)
        Frame times (s); NaN when solved from bare arrays.
    method : str
        The method used.
    """

    body2antenna: FloatArray
    covariance_mm_deg: FloatArray
    rms_mm: FloatArray
    chi2: FloatArray
    n_spots: NDArray[np.int64]
    status: NDArray[np.object_]
    iterations: NDArray[np.int64]
    alternatives: dict[int, FloatArray] = field(default_factory=dict)
    message: NDArray[np.object_] | None = None
    frame: NDArray[np.int64] | None = None
    t_s: FloatArray | None = None
    method: str = "ml"

    def __post_init__(self) -> None:
        n = len(self.body2antenna)
        if self.message is None:
            self.message = np.full(n, "", dtype=object)
        if self.frame is None:
            self.frame = np.arange(n, dtype=np.int64)
        if self.t_s is None:
            self.t_s = np.full(n, np.nan)

    def __len__(self) -> int:
        return len(self.body2antenna)

    @property
    def sigma_mm(self) -> FloatArray:
        """One-sigma of ``x, y, z`` (mm), shape (F, 3)."""
        return self._sigma()[:, :3]

    @property
    def sigma_deg(self) -> FloatArray:
        """One-sigma of ``rx, ry, rz`` (deg), shape (F, 3)."""
        return self._sigma()[:, 3:]

    def _sigma(self) -> FloatArray:
        return np.sqrt(np.clip(np.diagonal(self.covariance_mm_deg, axis1=-2, axis2=-1), 0, None))

    def columns(self) -> dict[str, np.ndarray]:
        """The poses table's columns (docs/formats.md): ``frame, t_s``, the pose,
        its one-sigma columns (``s<name>``) and ``status``."""
        out: dict[str, np.ndarray] = {"frame": self.frame, "t_s": self.t_s}
        for i, k in enumerate(POSE_FIELDS):
            out[k] = self.body2antenna[:, i]
        sig = self._sigma()
        for i, k in enumerate(POSE_FIELDS):
            out["s" + k] = np.where(np.isfinite(self.body2antenna[:, i]), sig[:, i], np.nan)
        out["status"] = self.status
        return out

    def status_counts(self) -> dict[str, int]:
        """Frames per status, statuses sorted by name."""
        return {s: int((self.status == s).sum()) for s in sorted(set(self.status.tolist()))}

    def as_dict(self, max_poses: int = 100) -> dict[str, Any]:
        """Summary for JSON (``antmet psd solve --json``).

        Parameters
        ----------
        max_poses : int
            The per-frame ``poses`` list is included only for at most this many
            frames.

        Returns
        -------
        dict
            ``frames``, ``method``, ``statuses`` (counts), ``alternatives`` (by
            frame number), ``problems`` (messages by frame number), and
            ``poses`` (frame, status, pose) for short results.
        """
        n = len(self)
        doc: dict[str, Any] = {
            "frames": n,
            "method": self.method,
            "statuses": self.status_counts(),
            "alternatives": {
                int(self.frame[f]): np.asarray(a).tolist() for f, a in self.alternatives.items()
            },
            "problems": {
                int(f): str(m) for f, m in zip(self.frame, self.message, strict=True) if m
            },
        }
        if n <= max_poses:
            doc["poses"] = [
                {
                    "frame": int(self.frame[i]),
                    "status": str(self.status[i]),
                    **{
                        k: (float(v) if np.isfinite(v) else None)
                        for k, v in zip(POSE_FIELDS, self.body2antenna[i], strict=True)
                    },
                }
                for i in range(n)
            ]
        return doc

    @classmethod
    def concatenate(cls, results: Sequence[PoseResult]) -> PoseResult:
        """Join results of consecutive chunks into one (alternatives re-indexed).

        Parameters
        ----------
        results : sequence of PoseResult
            At least one; the method is taken from the first.

        Returns
        -------
        PoseResult
        """
        if not results:
            raise InputError("PoseResult.concatenate: no results to join")
        alternatives: dict[int, FloatArray] = {}
        offset = 0
        for r in results:
            for f, alts in r.alternatives.items():
                alternatives[offset + int(f)] = alts
            offset += len(r)

        def cat(name: str) -> np.ndarray:
            return np.concatenate([getattr(r, name) for r in results])

        return cls(
            body2antenna=cat("body2antenna"),
            covariance_mm_deg=cat("covariance_mm_deg"),
            rms_mm=cat("rms_mm"),
            chi2=cat("chi2"),
            n_spots=cat("n_spots"),
            status=cat("status"),
            iterations=cat("iterations"),
            alternatives=alternatives,
            message=cat("message"),
            frame=cat("frame"),
            t_s=cat("t_s"),
            method=results[0].method,
        )


def _empty_result(method: str) -> PoseResult:
    return PoseResult(
        np.zeros((0, 6)),
        np.zeros((0, 6, 6)),
        np.zeros(0),
        np.zeros(0),
        np.zeros(0, np.int64),
        np.zeros(0, object),
        np.zeros(0, np.int64),
        {},
        np.zeros(0, object),
        method=method,
    )


# --------------------------------------------------------------------------- set-up


@dataclass
class _Frames:
    """Validated inputs of one solve and the per-frame bookkeeping the methods fill."""

    layout: Layout
    sd: NDArray[np.int64]
    sb: NDArray[np.int64]
    uv: FloatArray  # (F, S, 2), NaN where not valid
    valid: NDArray[np.bool_]  # (F, S)
    sigma: FloatArray  # (S,)
    start: FloatArray  # (F, 6)
    free: NDArray[np.bool_]
    prior_mean: FloatArray
    prior_isig: FloatArray
    search_range: tuple[float, float]
    max_iter: int
    solvable: NDArray[np.bool_]
    status: NDArray[np.object_]
    message: NDArray[np.object_]

    @property
    def n(self) -> int:
        return self.uv.shape[0]

    def lm(self, rows, starts, n_iter: int, want_pred: bool = False) -> LmSolution:
        """LM on chosen (frame, start) pairs: frames ``rows``, starts ``(len(rows), 6)``."""
        problem = LmProblem(
            self.layout,
            self.sd,
            self.sb,
            self.uv[rows],
            self.valid[rows],
            self.sigma,
            np.where(self.free, starts, self.start[rows]),
            self.free,
            self.prior_mean,
            self.prior_isig,
            n_iter,
        )
        return lm(problem, want_pred=want_pred)


@dataclass
class _Solved:
    """What a method hands to :func:`_finish`."""

    pose: FloatArray
    chi2: FloatArray
    iterations: NDArray[np.int64]
    jtj: FloatArray
    alternatives: dict[int, FloatArray]
    predicted: tuple[FloatArray, NDArray[np.bool_]] | None = None


def _validate_slots(layout: Layout, slot_det, slot_beam, uv):
    sd, sb = check_slots(layout, slot_det, slot_beam)
    uv = np.asarray(uv, dtype=float)
    if uv.ndim != 3 or uv.shape[1:] != (sd.size, 2):
        raise ShapeError(
            f"spots: expected uv of shape (frames, {sd.size}, 2) for {sd.size} slots, "
            f"got {uv.shape}"
        )
    pairs = set()
    for d, b in zip(sd.tolist(), sb.tolist(), strict=True):
        if (d, b) in pairs:
            raise InputError(
                f"slot ({layout.detector_names[d]}, {layout.beam_names[b]}) given twice"
            )
        pairs.add((d, b))
    return sd, sb, uv


def _prepare(
    layout, sd, sb, uv, *, start, fixed, prior_mean, prior_sigma, bad_input, search_range, max_iter
) -> tuple[_Frames, NDArray[np.int64]]:
    n_frames = uv.shape[0]
    unknown = [f for f in fixed if f not in POSE_FIELDS]
    if unknown:
        raise InputError(
            f"fixed: unknown pose component(s) {unknown}; expected {list(POSE_FIELDS)}"
        )
    free = np.array([k not in fixed for k in POSE_FIELDS])
    start_arr = np.asarray(layout.body_nominal if start is None else start, dtype=float)
    if start_arr.shape not in ((6,), (n_frames, 6)):
        raise ShapeError(f"start: expected shape (6,) or ({n_frames}, 6), got {start_arr.shape}")
    start_pose = np.broadcast_to(start_arr, (n_frames, 6)).copy()
    pm = np.zeros(6) if prior_mean is None else np.asarray(prior_mean, dtype=float)
    ps = np.full(6, np.inf) if prior_sigma is None else np.asarray(prior_sigma, dtype=float)
    if pm.shape != (6,) or ps.shape != (6,):
        raise ShapeError(
            f"prior_mean and prior_sigma: expected shape (6,) each, got {pm.shape}, {ps.shape}"
        )
    if np.any(ps <= 0):
        raise InputError("prior_sigma: expected 6 values > 0 (inf for no prior)")
    prior_isig = np.where(np.isfinite(ps), 1.0 / ps, 0.0)
    has_prior = prior_isig > 0

    infinite = np.isinf(uv).any(axis=(1, 2))
    given_bad = np.zeros(n_frames, bool) if bad_input is None else np.asarray(bad_input, bool)
    if given_bad.shape != (n_frames,):
        raise ShapeError(f"bad_input: expected shape ({n_frames},), got {given_bad.shape}")
    bad = infinite | given_bad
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
    frames = _Frames(
        layout=layout,
        sd=sd,
        sb=sb,
        uv=np.where(valid[..., None], uv, np.nan),
        valid=valid,
        sigma=sigma,
        start=start_pose,
        free=free,
        prior_mean=pm,
        prior_isig=prior_isig,
        search_range=search_range,
        max_iter=max_iter,
        solvable=~bad & ~under,
        status=status,
        message=message,
    )
    return frames, n_spots.astype(np.int64)


# --------------------------------------------------------------------------- methods


def _consistent_candidates(p: _Frames, kind: str):
    """Candidate poses of Eq. 6-11 (:mod:`.candidates`) that every detector's
    spots agree with (chi^2 within the best's + max(25, best))."""
    recon = reconstruct_candidates(p.layout, p.sd, p.sb, p.uv, p.valid & p.solvable[:, None])
    cand, has = candidate_poses(p.layout, p.sd, p.uv, recon, p.n, p.start, kind, p.search_range)
    pf, pc = np.nonzero(has)
    chi_c = np.full(has.shape, np.inf)
    if pf.size:
        chi_c[pf, pc] = p.lm(pf, cand[pf, pc], 0).chi2
    with np.errstate(invalid="ignore"):
        best_chi = chi_c.min(1, initial=np.inf)
        has &= chi_c <= best_chi[:, None] + np.maximum(_CHI2_ALT, best_chi[:, None])
    return recon, cand, has


def _solve_closed_form(p: _Frames, kind: str) -> _Solved:
    """``rigid`` and ``paper``: the first consistent candidate (the nearest the
    start); ``rigid`` then refits jointly over all detectors. The covariance is
    the ML Fisher information at that pose (no iteration)."""
    recon, cand, has = _consistent_candidates(p, kind)
    pose = np.full((p.n, 6), np.nan)
    alternatives: dict[int, FloatArray] = {}
    first = np.argmax(has, axis=1)
    got = p.solvable & has.any(1)
    pose[got] = cand[got, first[got]]
    if kind == "rigid" and len(recon) > 1:
        joint = joint_rigid(p.layout, p.sd, p.uv, recon, pose, got)
        pose = np.where(np.isfinite(joint).all(-1)[:, None], joint, pose)
    nocand = p.solvable & ~got
    p.status[nocand] = "underdetermined"
    p.message[nocand] = "no detector with 3 spots and a real solution of Eq. 9-11"
    for f in np.flatnonzero(got & (has.sum(1) > 1)):
        others = [k for k in np.flatnonzero(has[f]) if k != first[f]]
        alternatives[int(f)] = cand[f, others]
        p.status[f] = "ambiguous"
        p.message[f] = f"{has[f].sum()} solutions of Eq. 9-11 fit the spots"
    at = np.where(got[:, None], pose, p.layout.body_nominal)
    sol = p.lm(np.arange(p.n), at, 0)
    chi2 = np.full(p.n, np.nan)
    chi2[got] = sol.chi2[got]
    return _Solved(pose, chi2, np.zeros(p.n, dtype=np.int64), sol.jtj, alternatives)


def _solve_rigid(p: _Frames, init: str) -> _Solved:
    return _solve_closed_form(p, "rigid")


def _solve_paper(p: _Frames, init: str) -> _Solved:
    return _solve_closed_form(p, "paper")


def _solve_ml(p: _Frames, init: str) -> _Solved:
    return _ml_from_start(p) if init == "start" else _ml_from_candidates(p)


def _ml_from_start(p: _Frames) -> _Solved:
    """The monitoring path: one start per frame (the previous pose), no
    candidate bookkeeping; the predicted spots come from the solver itself."""
    pose = np.full((p.n, 6), np.nan)
    chi2 = np.full(p.n, np.nan)
    iters = np.zeros(p.n, dtype=np.int64)
    rows = np.flatnonzero(p.solvable)
    jtj = np.zeros((p.n, 6, 6))
    predicted = np.full((p.n, p.sd.size, 2), np.nan)
    pred_inside = np.zeros((p.n, p.sd.size), dtype=bool)
    if rows.size:
        sol = p.lm(rows, p.start[rows], p.max_iter, want_pred=True)
        fine = np.isfinite(sol.chi2) & within(sol.body2antenna, p.start[rows], p.search_range)
        keep = rows[fine]
        pose[keep], chi2[keep] = sol.body2antenna[fine], sol.chi2[fine]
        iters[keep], jtj[keep] = sol.iterations[fine], sol.jtj[fine]
        predicted[keep] = sol.uv_mm[fine]
        pred_inside[keep] = sol.inside[fine]
        lost = rows[~fine]
        p.status[lost] = "outside"
        p.message[lost] = "no pose near the start puts every measured beam on its detector"
    return _Solved(pose, chi2, iters, jtj, {}, (predicted, pred_inside))


def _ml_from_candidates(p: _Frames) -> _Solved:
    """ML from every consistent candidate of Eq. 6-11, or from the start pose
    where there is none; the lowest chi^2 wins (ties: nearest the start), the
    other minima within chi^2 + 25 are the alternatives."""
    _, cand, has = _consistent_candidates(p, "rigid")
    n_frames = p.n
    pose = np.full((n_frames, 6), np.nan)
    chi2 = np.full(n_frames, np.nan)
    iters = np.zeros(n_frames, dtype=np.int64)
    alternatives: dict[int, FloatArray] = {}
    no_cand = ~has.any(1)
    starts = np.concatenate([cand, p.start[:, None]], axis=1)  # (F, C+1, 6)
    use = np.concatenate([has, no_cand[:, None]], axis=1) & p.solvable[:, None]
    c = starts.shape[1]
    pf, pc = np.nonzero(use)
    p_all = np.full((n_frames, c, 6), np.nan)
    chi_all = np.full((n_frames, c), np.inf)
    it_all = np.zeros((n_frames, c), dtype=np.int64)
    jtj = np.zeros((n_frames, 6, 6))
    if pf.size:
        sol = p.lm(pf, starts[pf, pc], p.max_iter)
        p_all[pf, pc], chi_all[pf, pc], it_all[pf, pc] = sol.body2antenna, sol.chi2, sol.iterations
    in_range = within(p_all, p.start[:, None], p.search_range)
    chi_all = np.where(in_range, chi_all, np.inf)
    fr = np.arange(n_frames)
    # among minima of equal chi^2 (exactly determined frames: every
    # solution fits), take the one nearest the start pose
    with np.errstate(invalid="ignore"):
        low = chi_all.min(1, initial=np.inf)[:, None]
        tie = chi_all <= low + 1e-6 * (1.0 + low)
    near = np.abs(p_all[..., :3] - p.start[:, None, :3]).sum(-1) + np.abs(
        wrap_deg(p_all[..., 3:] - p.start[:, None, 3:])
    ).sum(-1)
    best = np.argmin(np.where(tie, near, np.inf), axis=1)
    ok_f = p.solvable & np.isfinite(chi_all[fr, best])
    pose[ok_f] = p_all[fr, best][ok_f]
    chi2[ok_f] = chi_all[fr, best][ok_f]
    iters[ok_f] = it_all[fr, best][ok_f]
    if pf.size:
        sel = (pc == best[pf]) & ok_f[pf]
        jtj[pf[sel]] = sol.jtj[sel]
    failed = p.solvable & ~ok_f
    p.status[failed] = "outside"
    p.message[failed] = "no start pose puts every measured beam on its detector"
    with np.errstate(invalid="ignore"):
        close = (chi_all - chi_all[fr, best][:, None] < _CHI2_ALT) & np.isfinite(chi_all)
    for f in np.flatnonzero(ok_f & (close.sum(1) > 1)):
        alts: list[np.ndarray] = []
        for k in np.flatnonzero(close[f]):
            q = p_all[f, k]
            dist_mm = np.abs(q[:3] - pose[f, :3]).max()
            dist_deg = np.abs(wrap_deg(q[3:] - pose[f, 3:])).max()
            distinct = dist_mm > _SAME_MM * 1e3 or dist_deg > _SAME_DEG * 1e3
            if distinct and all(np.abs(q - a).max() > 1e-3 for a in alts):
                alts.append(q)
        if alts:
            alternatives[int(f)] = np.array(alts)
            p.status[f] = "ambiguous"
            p.message[f] = f"{len(alts) + 1} poses fit the spots equally well"
    return _Solved(pose, chi2, iters, jtj, alternatives)


_METHODS = {"ml": _solve_ml, "rigid": _solve_rigid, "paper": _solve_paper}


def _covariance(p: _Frames, pose: FloatArray, jtj: FloatArray) -> FloatArray:
    """Inverse Fisher information in (mm, deg); marks rank-deficient frames."""
    n_frames, free = p.n, p.free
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
    deficient = have & (cond > _COND_MAX) & (p.status != "bad-input")
    p.status[deficient] = "underdetermined"
    p.message[deficient] = "rank-deficient: some pose component is not observed"
    good_rank = have & ~deficient
    inv = np.where(good_rank[:, None, None], n_inv / scale[:, :, None] / scale[:, None, :], np.nan)
    units = np.where(np.arange(6) < 3, 1.0, 1.0 / _DEG)[free]
    inv = inv * units[None, :, None] * units[None, None, :]
    if free.all():
        cov_full = inv
    else:
        cov_full = np.zeros((n_frames, 6, 6))
        cov_full[np.ix_(np.arange(n_frames), np.flatnonzero(free), np.flatnonzero(free))] = inv
    return np.where(have[:, None, None], cov_full, np.nan)


def _finish(p: _Frames, s: _Solved, n_spots, method: str) -> PoseResult:
    """Covariance and rank check, residual RMS and the outside check at the solution."""
    pose = s.pose
    have = np.isfinite(pose).all(-1)
    cov = _covariance(p, pose, s.jtj)
    if s.predicted is not None:  # from the solver itself (the start path)
        pred, inside = s.predicted
    else:
        pred, _, inside, _ = p.layout.predict(
            np.where(have[:, None], pose, p.layout.body_nominal), p.sd, p.sb
        )
    valid = p.valid
    res = np.where(valid[..., None], pred - p.uv, np.nan)
    sq = np.where(valid[..., None], res, 0.0) ** 2
    n_used = valid.sum(1)
    rms = np.sqrt(sq.reshape(p.n, -1).sum(1) / np.maximum(2 * n_used, 1))
    rms = np.where(have & (n_used > 0), rms, np.nan)
    off = have & (valid & ~inside).any(1)
    p.status[off] = "outside"
    p.message[off] = "a measured beam's spot is predicted off its detector"
    pose[p.status == "underdetermined"] = np.nan
    pose[p.status == "bad-input"] = np.nan
    return PoseResult(
        pose,
        cov,
        rms,
        s.chi2,
        n_spots,
        p.status,
        s.iterations,
        s.alternatives,
        p.message,
        method=method,
    )


# --------------------------------------------------------------------------- public


def solve_poses(
    layout: Layout,
    spots: SpotFrames | Mapping[str, ArrayLike] | ArrayLike,
    slot_beam: ArrayLike | None = None,
    uv_mm: ArrayLike | None = None,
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
    """Solve the body pose ``body2antenna`` of every frame.

    Three forms of the spots::

        solve_poses(layout, frames)                  # a SpotFrames
        solve_poses(layout, columns)                 # spots-table columns (simulate_spots)
        solve_poses(layout, slot_det, slot_beam, uv) # bare arrays

    Parameters
    ----------
    layout : Layout
    spots : SpotFrames, mapping of columns, or array_like of int, shape (S,)
        The frames (their ``bad`` frames become ``bad-input`` with their
        message), the columns of a spots table (docs/formats.md, converted with
        :func:`.data.spots_to_frames`), or the detector index of each slot.
    slot_beam : array_like of int, shape (S,), optional
        Array form only: the beam index of each slot.
    uv_mm : array_like, shape (F, S, 2), optional
        Array form only: measured spots (mm); NaN where a slot is not observed.
    method : {"ml", "rigid", "paper"}
        ``paper``: Eq. 6-11 then the linearised fit of Eq. 15-17; ``rigid``:
        Eq. 6-11 then an exact rigid fit; ``ml``: maximum likelihood on the 2D
        spots (module docstring).
    start : array_like, shape (6,) or (F, 6), optional
        Starting / reference pose (mm, deg: previous frame, a guess); default
        the nominal body pose. ``ml`` with ``init="rigid"`` also starts from
        every ``rigid`` candidate.
    fixed : sequence of str
        Pose components held at their ``start`` value (``"z_mm"``, ``"rz_deg"``).
    prior_mean, prior_sigma : array_like, shape (6,), optional
        Gaussian prior on the pose (mm, deg); ``inf`` sigma for none.
    bad_input : array_like of bool, shape (F,), optional
        Array form: frames already known to be bad (from the data conversion).
    search_range : (float, float)
        (mm, deg). Solutions farther than this from ``start`` (or the nominal
        pose) are not physical for a subreflector and are discarded (beams
        continue past their crossing point, so the spot equations also have
        solutions far behind it).
    init : {"rigid", "start"}
        ``ml`` only. ``"rigid"``: start from every solution of Eq. 9-11 that the
        spots agree with (finds alternative minima: ``ambiguous``); ``"start"``:
        start from ``start`` alone (previous frame; fastest, no ambiguity check).
    max_iter : int
        Levenberg-Marquardt iterations at most (3-5 are typical).

    Returns
    -------
    PoseResult
        F frames: pose, covariance, residual, status (module docstring).

    Raises
    ------
    InputError
        An unknown method, init, fixed component or slot index.
    ShapeError
        Arrays of the wrong shape.
    """
    if method not in METHODS:
        raise InputError(f"method: expected one of {list(METHODS)}, got {method!r}")
    if init not in ("rigid", "start"):
        raise InputError(f"init: expected 'rigid' or 'start', got {init!r}")
    frames: SpotFrames | None = None
    if isinstance(spots, Mapping):
        spots = spots_to_frames(layout, spots)
    if isinstance(spots, SpotFrames):
        if slot_beam is not None or uv_mm is not None or bad_input is not None:
            raise InputError(
                "solve_poses: give a SpotFrames alone, without slot_beam/uv_mm/bad_input"
            )
        frames = spots
        slot_det, slot_beam, uv_mm, bad_input = (
            frames.slot_det,
            frames.slot_beam,
            frames.uv_mm,
            frames.bad,
        )
    else:
        if slot_beam is None or uv_mm is None:
            raise InputError("solve_poses: the array form needs slot_det, slot_beam and uv_mm")
        slot_det = spots
    sd, sb, uv = _validate_slots(layout, slot_det, slot_beam, uv_mm)
    if uv.shape[0] == 0:  # nothing observed at all (every beam missed): an empty result
        return _empty_result(method)
    p, n_spots = _prepare(
        layout,
        sd,
        sb,
        uv,
        start=start,
        fixed=fixed,
        prior_mean=prior_mean,
        prior_sigma=prior_sigma,
        bad_input=bad_input,
        search_range=search_range,
        max_iter=max_iter,
    )
    result = _finish(p, _METHODS[method](p, init), n_spots, method)
    if frames is not None:
        result.frame = frames.frame
        result.t_s = frames.t_s
        result.message = np.where(frames.bad, frames.message, result.message)
    return result
