"""Figures of the optical chain: pose (error) against time, spots on the detectors.

Every function returns a :class:`matplotlib.figure.Figure` (no pyplot state, so
it is safe in a notebook and under the Agg backend) and writes it when given a
``path``. Every axis label carries its unit.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ShapeError
from ..frames import POSE_FIELDS
from ..units import axis_label, scale_for, unit_of
from ._figures import new_figure, save_figure

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from ..psd import Layout, PoseResult, SpotFrames

__all__ = ["plot_pose_errors", "plot_spots", "solve_report"]


def _time_axis(result: PoseResult) -> tuple[np.ndarray, str]:
    t = np.asarray(result.t_s, dtype=float)
    if t.size and np.isfinite(t).all():
        return t, "time t (s)"
    return np.asarray(result.frame, dtype=float), "frame (index)"


def plot_pose_errors(
    result: PoseResult,
    truth: ArrayLike | None = None,
    *,
    path: str | Path | None = None,
    title: str | None = None,
) -> Figure:
    """Pose error against time with the one-sigma band (six panels).

    With ``truth`` each panel shows ``estimate - truth`` of one component
    (translations in mm, rotations in arcsec, angle differences wrapped) and
    the band ``+- sigma`` from the result's covariance; without it, the pose
    itself (mm, deg) with ``pose +- sigma``. Frames without a pose are gaps.

    Parameters
    ----------
    result : PoseResult
        F frames (:func:`antenna_metrology.psd.solve_poses`).
    truth : array_like, shape (F,) + (6,), optional
        True ``body2antenna`` of each frame (mm, deg).
    path : str or Path, optional
        Write the figure (PNG by the suffix).
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    est = np.asarray(result.body2antenna, dtype=float)
    sig = np.sqrt(np.clip(np.diagonal(result.covariance_mm_deg, axis1=-2, axis2=-1), 0, None))
    if truth is not None:
        tr = np.asarray(truth, dtype=float)
        if tr.shape != est.shape:
            raise ShapeError(f"truth: expected shape {est.shape}, got {tr.shape}")
        val = est - tr
        ang = val[:, 3:]
        # wrap only what needs it: (a + 180) % 360 - 180 costs 1e-14 deg of round-off
        val[:, 3:] = np.where(np.abs(ang) > 180.0, (ang + 180.0) % 360.0 - 180.0, ang)
    else:
        val = est.copy()
    t, t_label = _time_axis(result)
    fig = new_figure(figsize=(11, 8), layout="constrained")
    axes = fig.subplots(3, 2, sharex=True)
    for k, name in enumerate(POSE_FIELDS):
        ax = axes[k % 3, k // 3]
        # one unit per panel, by its largest magnitude (µm or mm, arcsec or deg)
        big = val[:, k] if truth is None else np.concatenate([val[:, k], sig[:, k]])
        us = scale_for(unit_of(name), big)
        unit, scale = us.unit, us.factor
        y, s = val[:, k] * scale, sig[:, k] * scale
        if truth is not None:
            ax.fill_between(t, -s, s, color="tab:blue", alpha=0.25, lw=0, label="+-1 sigma")
            ax.axhline(0.0, color="k", lw=0.5)
            ax.plot(t, y, ".", ms=3, color="tab:red", label="error")
            ax.set_ylabel(axis_label(f"{name.split('_')[0]} error", unit))
        else:
            ax.fill_between(t, y - s, y + s, color="tab:blue", alpha=0.25, lw=0, label="+-1 sigma")
            ax.plot(t, y, "-", lw=1, color="tab:blue", label="pose")
            ax.set_ylabel(axis_label(name.split("_")[0], unit))
        if k % 3 == 2:
            ax.set_xlabel(t_label)
        if k == 0:
            ax.legend(loc="upper right", fontsize="small")
    what = "error against the truth" if truth is not None else "against time"
    fig.suptitle(title or f"body2antenna {what}, one-sigma band ({result.method})")
    return save_figure(fig, path)


def plot_spots(
    layout: Layout,
    frames: SpotFrames,
    body2antenna: ArrayLike | None = None,
    *,
    path: str | Path | None = None,
    title: str | None = None,
) -> Figure:
    """The spots on each detector: outline, measured and predicted spots.

    Parameters
    ----------
    layout : Layout
    frames : SpotFrames
        F frames of measured spots.
    body2antenna : array_like, shape (F, 6), optional
        Poses (mm, deg) whose predicted spots are drawn for the same slots: the
        solution, or the truth of a simulation.
    path : str or Path, optional
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
        One panel per detector, in its ``(u, v)`` frame (mm).
    """
    pred = None
    if body2antenna is not None:
        poses = np.asarray(body2antenna, dtype=float)
        if poses.shape != (len(frames), 6):
            raise ShapeError(f"body2antenna: expected shape ({len(frames)}, 6), got {poses.shape}")
        ok = np.isfinite(poses).all(-1)
        pred = np.full(frames.uv_mm.shape, np.nan)
        if ok.any() and frames.slot_det.size:
            uv, _, _, _ = layout.predict(poses[ok], frames.slot_det, frames.slot_beam)
            pred[ok] = uv
        pred = np.where(np.isfinite(frames.uv_mm), pred, np.nan)  # the measured slots
    n_det = len(layout.detector_names)
    cols = min(n_det, 3)
    rows = -(-n_det // cols)
    fig = new_figure(figsize=(4.2 * cols, 4.0 * rows), layout="constrained")
    axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False)).ravel()
    for d, name in enumerate(layout.detector_names):
        ax = axes[d]
        hu, hv = layout.half_size_mm[d]
        ax.plot([-hu, hu, hu, -hu, -hu], [-hv, -hv, hv, hv, -hv], "k-", lw=1, label="active area")
        sel = frames.slot_det == d
        m = frames.uv_mm[:, sel].reshape(-1, 2)
        ax.plot(m[:, 0], m[:, 1], "o", ms=6, mfc="none", color="tab:blue", label="measured")
        if pred is not None:
            p = pred[:, sel].reshape(-1, 2)
            ax.plot(p[:, 0], p[:, 1], "+", ms=5, color="tab:red", label="predicted")
        ax.set_title(name)
        ax.set_xlabel(axis_label("u", "mm"))
        ax.set_ylabel(axis_label("v", "mm"))
        ax.set_aspect("equal", adjustable="datalim")
        if d == 0:
            ax.legend(loc="upper right", fontsize="small")
    for ax in axes[n_det:]:
        ax.set_visible(False)
    fig.suptitle(title or f"spots on the detectors ({len(frames)} frames)")
    return save_figure(fig, path)


def solve_report(
    result: PoseResult,
    metadata,
    *,
    truth: ArrayLike | None = None,
    relative_to: ArrayLike | None = None,
    path: str | Path | None = None,
):
    """The self-contained HTML report of ``antmet psd solve --report``.

    Run metadata, the frames per status, a per-DOF table in engineering units
    (mean pose, mean and largest one-sigma over the ``ok`` frames; with ``truth``
    the bias, RMS and largest error), the pose (error) plots, and the frames with a
    message or rejected spots as a table with their times.

    Parameters
    ----------
    result : PoseResult
        Every frame of the run (body2antenna, mm and deg).
    metadata : RunMetadata
        :func:`.html.run_metadata` of the run.
    truth : array_like, shape (F, 6), optional
        True body2antenna per frame (mm, deg).
    relative_to : array_like, shape (6,), optional
        ``body_nominal``: the table shows displacements from it (as ``--relative``).
    path : str or Path, optional
        Write the page there.

    Returns
    -------
    Page
    """
    from ..psd import relative_poses
    from ..units import POSE_FIELDS as FIELDS
    from ..units import quantity
    from .html import Page

    est = np.asarray(result.body2antenna, dtype=float)
    cov = np.asarray(result.covariance_mm_deg, dtype=float)
    tr = None if truth is None else np.asarray(truth, dtype=float)
    if relative_to is not None:
        est, cov = relative_poses(relative_to, est, cov)
        if tr is not None:
            tr, _ = relative_poses(relative_to, tr)
    sig = np.sqrt(np.clip(np.diagonal(cov, axis1=-2, axis2=-1), 0, None))
    ok = (np.asarray(result.status) == "ok") & np.isfinite(est).all(1)
    kind = "displacement from body_nominal" if relative_to is not None else "body2antenna"
    page = Page(f"PSD subreflector pose: {len(est)} frames ({result.method})", metadata)
    page.heading("Frames per status")
    page.table(["status", "frames"], [[k, str(v)] for k, v in result.status_counts().items()])
    page.heading(f"Pose per DOF ({kind}; over the {int(ok.sum())} ok frames)")
    headers = ["DOF", "mean", "mean one-sigma", "largest one-sigma"]
    if tr is not None:
        headers += ["bias (estimate - truth)", "RMS error", "largest |error|"]
    rows = []
    for k, name in enumerate(FIELDS):
        v, s_ = est[ok, k], sig[ok, k]
        row = [name.split("_")[0]]
        if not ok.any():
            rows.append(row + ["-"] * (len(headers) - 1))
            continue
        row += [quantity(name, v.mean()), quantity(name, s_.mean()), quantity(name, s_.max())]
        if tr is not None:
            e = v - tr[ok, k]
            if k >= 3:
                e = (e + 180.0) % 360.0 - 180.0
            row += [
                quantity(name, e.mean()),
                quantity(name, float(np.sqrt(np.mean(e**2)))),
                quantity(name, float(np.abs(e).max())),
            ]
        rows.append(row)
    page.table(headers, rows)
    page.paragraph(
        "One-sigma from the solver's covariance (" + result.sigma_source + "); "
        "angles in arcsec below 0.1 deg; files keep full precision.",
        note=True,
    )
    if est.shape[0]:
        page.heading("Pose against time" if tr is None else "Pose error against time")
        res_plot = result
        if relative_to is not None:
            from dataclasses import replace

            res_plot = replace(result, body2antenna=est, covariance_mm_deg=cov)
        page.figure(plot_pose_errors(res_plot, tr), "one-sigma band from the covariance")
    issues = []
    msg = result.message if result.message is not None else np.full(len(est), "", object)
    rej = result.rejected if result.rejected is not None else np.full(len(est), "", object)
    t = np.asarray(result.t_s, dtype=float)
    for i in range(len(est)):
        if rej[i]:
            issues.append(
                {"t_s": float(t[i]), "frame": int(result.frame[i]), "kind": "rejected spots",
                 "detail": f"{rej[i]} (robust re-solve; status {result.status[i]})"}
            )  # fmt: skip
        elif msg[i]:
            issues.append(
                {"t_s": float(t[i]), "frame": int(result.frame[i]),
                 "kind": str(result.status[i]), "detail": str(msg[i])}
            )  # fmt: skip
    page.issues(issues, columns=(("t_s", "time (s)"), ("frame", "frame"), ("kind", "kind")))
    if path is not None:
        page.write(path)
    return page
