"""Simulated PSD readings: exact spots, noise, quantisation, dropouts, multiplexing.

The twin's sensor model, from known body poses:

* every beam that lands on a detector's active area (on its front face) gives a
  spot. Under multiplexed firing a beam aimed at a detector (its ``detector``
  key) that misses it gives a NaN reading for that (detector, beam): the
  acquisition fired it and saw nothing, so no frame vanishes from the table
  (a frame whose beams all miss keeps its rows and is solved as
  ``underdetermined``, "no spot on any detector"); beams aimed nowhere give no
  reading when they miss;
* noise: Gaussian per coordinate, the detector's ``noise_um`` unless overridden;
* quantisation: rounded to the detector's ``resolution_um``;
* dropouts: a reading lost with probability ``dropout_probability`` is written
  as NaN (kept, never silently removed);
* lateral-effect detectors with ``firing = "multiplexed"``: one beam per reading,
  beam id known, the readings of a frame spread over the frame period;
  imaging detectors: all spots of a frame at once, beam ids unknown (empty) and
  in arbitrary order.

``noise_um = 0`` gives exact spots (no noise, no quantisation).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ..errors import InputError, ShapeError
from ..units import limited
from .model import Layout

__all__ = ["simulate_spots"]


def _listed(items) -> str:
    """At most 10 items, then how many more (``units.limited``)."""
    return "[" + ", ".join(limited([str(int(i)) for i in items], 10)) + "]"


def _quantise(x: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``x`` rounded to a multiple of ``q``, written cleanly: the multiple is
    rounded to the decimal digits of ``q`` (0.001 mm: 3 digits), so a CSV shows
    ``-0.102``, not ``-0.10200000000000001``."""
    out = np.round(x / q) * q
    digits = np.clip(np.ceil(-np.log10(q)).astype(int) + 3, 0, 15)
    for dg in np.unique(digits):
        m = np.broadcast_to(digits == dg, out.shape)
        out[m] = np.round(out[m], int(dg))
    return out


def simulate_spots(
    layout: Layout,
    body2antenna: ArrayLike,
    t_s: ArrayLike,
    *,
    noise_um: float | None = None,
    dropout_probability: float = 0.0,
    frame_period_s: float | None = None,
    seed: int | None = 0,
) -> dict[str, np.ndarray]:
    """Spot table columns (docs/formats.md, ``spots``) for poses ``(F, 6)``.

    The exact spots are those of the one forward model,
    :meth:`.model.Layout.predict` (Lin et al. 2022, Eq. 6-8).

    Parameters
    ----------
    layout : Layout
    body2antenna : array_like, shape (F, 6) or (6,)
        True body poses (mm, deg), finite; a single pose (6,) is one frame.
    t_s : array_like, shape (F,)
        Frame times (s), finite, any order (a scalar for a single pose).
    noise_um : float, optional
        Override every detector's noise (um, >= 0); 0 turns noise and quantisation off.
    dropout_probability : float
        Probability in [0, 1) that a reading is lost (kept as a NaN row).
    frame_period_s : float, optional
        Time over which a multiplexed frame's readings are spread (default: the
        median spacing of the sorted frame times, or 0.1 s for a single frame).
        A frame's readings never reach the next frame's time: each frame uses
        at most its gap to the next frame in time.
    seed : int, optional

    Returns
    -------
    dict of str -> ndarray, each shape (R,)
        ``frame`` (row index into ``body2antenna``), ``t_s``, ``detector``,
        ``beam`` (empty where unknown), ``u_mm``, ``v_mm``: the input of
        :meth:`.data.SpotFrames.from_columns` and of :func:`.solve.solve_poses`.
    """
    pose = np.asarray(body2antenna, dtype=float)
    t = np.asarray(t_s, dtype=float)
    if pose.shape == (6,):
        pose = pose[None]
        t = t.reshape(-1)
    if pose.ndim != 2 or pose.shape[1] != 6 or t.shape != (pose.shape[0],):
        raise ShapeError(
            f"simulate: expected poses (F, 6) and times (F,), got {pose.shape} and {t.shape}"
        )
    bad_pose = ~np.isfinite(pose).all(-1)
    if bad_pose.any():
        raise InputError(
            f"simulate: pose of frame(s) {_listed(np.flatnonzero(bad_pose))} is not finite "
            "(NaN/inf): every pose to simulate needs six numbers"
        )
    if not np.isfinite(t).all():
        raise InputError(
            f"simulate: t_s of frame(s) {_listed(np.flatnonzero(~np.isfinite(t)))} is not finite"
        )
    if noise_um is not None and not (np.isfinite(noise_um) and noise_um >= 0):
        raise InputError(f"simulate: noise_um must be >= 0, got {noise_um}")
    if not 0.0 <= dropout_probability < 1.0:
        raise InputError("dropout_probability must be in [0, 1)")
    if frame_period_s is not None and not (np.isfinite(frame_period_s) and frame_period_s >= 0):
        raise InputError(f"simulate: frame_period_s must be >= 0, got {frame_period_s}")
    rng = np.random.default_rng(seed)
    sd, sb = layout.all_slots()
    uv, _, inside, _ = layout.predict(pose, sd, sb)
    exact = noise_um is not None and noise_um == 0
    if not exact:
        sig = layout.noise_mm[sd] if noise_um is None else np.full(sd.size, noise_um * 1e-3)
        uv = uv + rng.normal(size=uv.shape) * sig[None, :, None]
        q = layout.resolution_mm[sd]
        quant = q > 0
        uv[:, quant] = _quantise(uv[:, quant], q[quant, None])
    lost = rng.random(inside.shape) < dropout_probability
    uv = np.where(lost[..., None], np.nan, uv)
    missed = np.zeros_like(inside)
    if layout.multiplexed and layout.beam_detectors:
        index = {n: i for i, n in enumerate(layout.detector_names)}
        aim = np.array([index.get(name, -1) for name in layout.beam_detectors])
        aimed = (aim[sb] == sd) & ~layout.imaging[sd]  # (S,)
        missed = aimed[None, :] & ~inside
        uv = np.where(missed[..., None], np.nan, uv)
    ts = np.sort(t)
    gaps = np.diff(ts)
    if frame_period_s is None:
        positive = gaps[gaps > 0]
        frame_period_s = float(np.median(positive)) if positive.size else 0.1
    # each frame's readings stay within its own frame: at most its gap to the
    # next frame in time (the last frame: the period)
    nxt = np.searchsorted(ts, t, side="right")
    gap = np.where(nxt < t.size, ts[np.minimum(nxt, t.size - 1)] - t, np.inf)
    period = np.minimum(frame_period_s, gap)  # (F,)
    rows_f, rows_s = np.nonzero(inside | missed)
    imaging = layout.imaging[sd[rows_s]]
    # multiplexed firing: one beam at a time, only the n beams that reach a
    # detector in this frame, in beam order; the k-th fires k/n of the frame's
    # period after the frame time (the first at the frame time itself)
    n_b = len(layout.beam_names)
    fb, fb_inv = np.unique(rows_f * n_b + sb[rows_s], return_inverse=True)
    frame_of = fb // n_b
    first = np.searchsorted(frame_of, frame_of, side="left")
    n_fire = np.bincount(frame_of, minlength=t.size)
    rank = (np.arange(fb.size) - first)[fb_inv]
    offset = np.where(
        imaging | (not layout.multiplexed),
        0.0,
        rank / np.maximum(n_fire[rows_f], 1) * period[rows_f],
    )
    order = np.lexsort((rng.random(rows_f.size) * imaging, rows_s * ~imaging, rows_f))
    rows_f, rows_s, offset, imaging = rows_f[order], rows_s[order], offset[order], imaging[order]
    beam = np.array([layout.beam_names[b] for b in sb[rows_s]], dtype=object)
    beam[imaging] = ""
    u, v = uv[rows_f, rows_s, 0], uv[rows_f, rows_s, 1]
    det_names = np.array([layout.detector_names[d] for d in sd[rows_s]], dtype=object)
    times = t[rows_f] + offset
    if not layout.multiplexed:
        # A lateral-effect PSD under simultaneous firing reports one centroid of
        # all its spots (equal power): what the hardware gives, beam unknown.
        lat = ~imaging
        key = rows_f[lat] * len(layout.detector_names) + sd[rows_s[lat]]
        uniq, inv = np.unique(key, return_inverse=True)
        cu = np.bincount(inv, u[lat]) / np.bincount(inv)
        cv = np.bincount(inv, v[lat]) / np.bincount(inv)
        f_c = uniq // len(layout.detector_names)
        d_c = uniq % len(layout.detector_names)
        keep = ~lat
        rows_f = np.concatenate([rows_f[keep], f_c])
        times = np.concatenate([times[keep], t[f_c]])
        det_names = np.concatenate(
            [det_names[keep], np.array([layout.detector_names[d] for d in d_c], object)]
        )
        beam = np.concatenate([beam[keep], np.full(f_c.size, "", dtype=object)])
        u = np.concatenate([u[keep], cu])
        v = np.concatenate([v[keep], cv])
        o = np.argsort(rows_f, kind="stable")
        rows_f, times, det_names, beam, u, v = (
            a[o] for a in (rows_f, times, det_names, beam, u, v)
        )
    return {
        "frame": rows_f.astype(np.int64),
        "t_s": times,
        "detector": det_names,
        "beam": beam,
        "u_mm": u,
        "v_mm": v,
    }
