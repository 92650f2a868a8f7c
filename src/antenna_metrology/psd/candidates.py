"""Candidate poses without a starting guess: Lin et al. 2022, Eq. 6-11 and 15-17.

For every detector with at least three spots in a frame, the three-line
reconstruction of Eq. 6-11 (:func:`.reconstruct.reconstruct_three`) gives up to
eight 3D spot sets; those whose detector faces the beams become candidate body
poses by an exact rigid fit (Umeyama) or the paper's linearised
seven-parameter fit (Eq. 15-17). The ML solver starts from every candidate the
spots agree with, so alternative minima are found (``ambiguous``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..frames import helmert_fit, transform_points, umeyama
from .model import Layout
from .reconstruct import reconstruct_three

__all__ = [
    "Reconstruction",
    "candidate_poses",
    "joint_fit",
    "joint_rigid",
    "reconstruct_candidates",
    "within",
    "wrap_deg",
]


class Reconstruction(NamedTuple):
    """Eq. 6-11 solutions of one detector, for the n frames where it has 3 spots.

    Attributes
    ----------
    frames : ndarray of int, shape (n,)
    slots : ndarray of int, shape (n, 3)
        The three slots used.
    points_mm : ndarray, shape (n, 8, 3, 3)
        Candidate 3D spots (antenna frame, mm), NaN beyond the solutions found.
    ok : ndarray of bool, shape (n, 8)
        Real, ahead of the beam origins and facing the beams.
    """

    frames: NDArray[np.int64]
    slots: NDArray[np.int64]
    points_mm: NDArray[np.float64]
    ok: NDArray[np.bool_]


def reconstruct_candidates(layout: Layout, sd, sb, uv, valid) -> list[Reconstruction]:
    """Per frame, candidate 3D spot sets from Eq. 6-11, one detector at a time.

    Parameters
    ----------
    layout : Layout
    sd, sb : ndarray of int, shape (S,)
        Slots.
    uv : ndarray, shape (F, S, 2)
        Spots (mm), NaN where not valid.
    valid : ndarray of bool, shape (F, S)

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
        out.append(Reconstruction(frames, slots, pts, ok))
    return out


def wrap_deg(a):
    """Angle differences into [-180, 180) deg."""
    return (a + 180.0) % 360.0 - 180.0


def within(poses, ref, search_range):
    """Poses within ``search_range`` (mm, deg) of ``ref`` (angle differences wrapped).

    Parameters
    ----------
    poses, ref : ndarray, shape (..., 6)
        Broadcast against each other.
    search_range : (float, float)
        Largest translation (mm) and angle (deg) difference, per component.

    Returns
    -------
    ndarray of bool, shape (...)
    """
    dmm = np.abs(poses[..., :3] - ref[..., :3]).max(-1)
    ddeg = np.abs(wrap_deg(poses[..., 3:] - ref[..., 3:])).max(-1)
    with np.errstate(invalid="ignore"):
        return (dmm <= search_range[0]) & (ddeg <= search_range[1])


def candidate_poses(layout: Layout, sd, uv, recon, n_frames, prior_pose, method, search_range):
    """Per-frame candidate poses from the reconstructions.

    ``method="rigid"`` fits each candidate spot set exactly (Umeyama, scale 1);
    ``"paper"`` with the linearised seven-parameter fit of Eq. 15-17
    (coordinate-frame convention, so the angles are ``-e``).

    Parameters
    ----------
    layout : Layout
    sd : ndarray of int, shape (S,)
    uv : ndarray, shape (F, S, 2)
    recon : list of Reconstruction
        From :func:`reconstruct_candidates`.
    n_frames : int
    prior_pose : ndarray, shape (F, 6)
        Reference pose of each frame (mm, deg); candidates are ordered by their
        distance to it.
    method : {"rigid", "paper"}
    search_range : (float, float)
        (mm, deg): candidates farther from ``prior_pose`` are dropped.

    Returns
    -------
    cand : ndarray, shape (F, 8, 6)
        Candidate ``body2antenna`` poses, nearest first.
    has : ndarray of bool, shape (F, 8)
        Which candidates exist.
    """
    body_pts = layout.spot_points_body(sd, uv)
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
        ok = ok & within(poses, prior_pose[frames, None], search_range)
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


def joint_rigid(layout: Layout, sd, uv, recon, pose0, frames_mask):
    """:func:`joint_fit` with ``kind="rigid"`` (same parameters)."""
    return joint_fit(layout, sd, uv, recon, pose0, frames_mask, "rigid")


def joint_fit(layout: Layout, sd, uv, recon, pose0, frames_mask, kind: str = "rigid"):
    """One fit over every detector's reconstruction, each detector's solution
    chosen nearest to the points that ``pose0`` predicts.

    ``kind="rigid"``: exact rigid fit (Umeyama); ``"paper"``: the paper's
    linearised seven-parameter fit of Eq. 15-17 on all the points at once.

    Parameters
    ----------
    layout : Layout
    sd : ndarray of int, shape (S,)
    uv : ndarray, shape (F, S, 2)
    recon : list of Reconstruction
    pose0 : ndarray, shape (F, 6)
        Reference poses (mm, deg).
    frames_mask : ndarray of bool, shape (F,)
        Frames to fit.
    kind : {"rigid", "paper"}

    Returns
    -------
    ndarray, shape (F, 6)
        ``body2antenna`` (mm, deg); NaN where fewer than 3 points.
    """
    n_frames = uv.shape[0]
    n_det = len(layout.detector_names)
    body_pts = layout.spot_points_body(sd, uv)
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
    if kind == "rigid":
        if some.any():
            out[some] = umeyama(src[some], dst[some], weights=w[some]).pose
        return out
    # paper: Eq. 15-17 has no weights; frames are grouped by which detectors took part
    keys = np.packbits(w > 0, axis=1)
    for key in np.unique(keys[some], axis=0):
        rows = np.flatnonzero(some & (keys == key).all(1))
        cols = np.flatnonzero(w[rows[0]] > 0)
        hf = helmert_fit(src[rows][:, cols], dst[rows][:, cols], "coordinate_frame")
        out[rows] = np.concatenate([hf.params[:, :3], np.rad2deg(-hf.params[:, 4:])], axis=-1)
    return out
