"""Plots of the contact chain (FBG): strains per leg, leg deflection, platform displacement.

Each ``plot_*`` function returns a :class:`matplotlib.figure.Figure` (no pyplot
state; safe with the Agg backend) and writes a PNG when ``path`` is given.
:func:`plot_solution` puts all three in one figure: what ``antmet fbg solve
--plot FILE`` writes. The horizontal axis is the result's ``t_s`` unless ``x``
and ``x_label`` say otherwise (e.g. the pitch angle of a twin run).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from ..errors import InputError, ShapeError
from ..units import angle_scale, axis_label, length_scale, number
from ._figures import new_figure, save_figure

if TYPE_CHECKING:
    from collections.abc import Sequence

    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from ..fbg import LegDeflection, PlatformModel, PlatformResult
    from .html import RunMetadata

__all__ = ["plot_leg_deflection", "plot_platform", "plot_solution", "plot_strains", "write_report"]

#: Frames drawn at most in a deflection panel (evenly chosen).
MAX_DEFLECTION_FRAMES = 6


def _x(result: PlatformResult, x: ArrayLike | None, x_label: str | None) -> tuple[np.ndarray, str]:
    if x is None:
        return np.asarray(result.t_s, float), x_label or "time (s)"
    xv = np.asarray(x, dtype=float)
    if xv.shape != (result.n_frames,):
        raise ShapeError(f"x: expected shape ({result.n_frames},), got {xv.shape}")
    if not x_label:
        raise InputError("x_label: give the axis label with its unit, e.g. 'pitch (deg)'")
    return xv, x_label


def _frames(n: int) -> np.ndarray:
    if n <= MAX_DEFLECTION_FRAMES:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, MAX_DEFLECTION_FRAMES).round().astype(int))


def _draw_strains(
    ax: Axes, result: PlatformResult, sensor_leg: np.ndarray, j: int, xv: np.ndarray, xl: str
) -> None:
    leg = result.leg_names[j]
    names = result.sensor_names
    for i in np.flatnonzero(sensor_leg == j):
        ax.plot(xv, result.strain[:, i] * 1e6, ".-", lw=0.8, ms=3, label=str(names[i]))
    ax.set_title(f"{leg}: strains")
    ax.set_xlabel(xl)
    ax.set_ylabel(axis_label("strain", "µε"))
    ax.legend(fontsize=6)
    ax.grid(alpha=0.3)


def _draw_deflection(
    ax: Axes, defl: LegDeflection, j: int, xv: np.ndarray, xl: str, frames: np.ndarray
) -> None:
    unit = xl[xl.rfind("(") + 1 : xl.rfind(")")] if "(" in xl else ""
    name = xl[: xl.rfind("(")].strip() if "(" in xl else xl
    colors = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown"]
    u = length_scale(defl.shift_mm[frames][:, j, :, 1:])
    for c, f in zip(colors, frames, strict=False):
        v = u.values(defl.shift_mm[f, j, :, 1])
        w = u.values(defl.shift_mm[f, j, :, 2])
        lab = f"{name} {number(xv[f])} {unit}".strip()
        ax.plot(defl.x_mm[j], v, "-", color=c, lw=1, label=f"v, {lab}")
        ax.plot(defl.x_mm[j], w, "--", color=c, lw=1, label=f"w, {lab}")
    ax.set_title(f"{defl.leg_names[j]}: deflection (v solid, w dashed)")
    ax.set_xlabel("position along the leg (mm)")
    ax.set_ylabel(axis_label("lateral displacement, leg axes", u.unit))
    ax.legend(fontsize=5, ncol=2)
    ax.grid(alpha=0.3)


def _draw_translation(ax: Axes, result: PlatformResult, xv: np.ndarray, xl: str) -> None:
    u = length_scale(
        np.r_[result.platform_displacement[:, :3].ravel(), result.mean_end_shift_mm.ravel()]
    )
    for i, k in enumerate(("x", "y", "z")):
        ax.plot(
            xv, u.values(result.platform_displacement[:, i]), ".-", label=f"d{k} (platform pose)"
        )
        ax.plot(
            xv,
            u.values(result.mean_end_shift_mm[:, i]),
            ":",
            color=ax.lines[-1].get_color(),
            label=f"d{k} (mean end-node shift, Eq. 18)",
        )
    ax.set_title("platform displacement: translation (antenna frame)")
    ax.set_xlabel(xl)
    ax.set_ylabel(axis_label("translation", u.unit))
    ax.legend(fontsize=6, ncol=2)
    ax.grid(alpha=0.3)


def _draw_rotation(ax: Axes, result: PlatformResult, xv: np.ndarray, xl: str) -> None:
    u = angle_scale(result.platform_displacement[:, 3:])
    for i, k in enumerate(("rx", "ry", "rz")):
        ax.plot(xv, u.values(result.platform_displacement[:, 3 + i]), ".-", label=k)
    ax.set_title("platform displacement: rotation (antenna frame)")
    ax.set_xlabel(xl)
    ax.set_ylabel(axis_label("rotation", u.unit))
    ax.legend(fontsize=6)
    ax.grid(alpha=0.3)


def _sensor_leg(model: PlatformModel, result: PlatformResult) -> np.ndarray:
    if tuple(result.sensor_names) != tuple(model.sensor_names):
        raise InputError("plot: the result was not produced by this model")
    return np.asarray(model.sensor_leg)


def plot_strains(
    model: PlatformModel,
    result: PlatformResult,
    *,
    x: ArrayLike | None = None,
    x_label: str | None = None,
    path: str | Path | None = None,
) -> Figure:
    """Strains per leg: one panel per leg, one line per sensor.

    Parameters
    ----------
    model : PlatformModel
    result : PlatformResult
        Its ``strain`` (F, m) is drawn (microstrain).
    x : array_like, shape (F,), optional
        Horizontal axis (default ``result.t_s``), with ``x_label`` naming it and its unit.
    x_label : str, optional
    path : str or Path, optional
        Write a PNG.

    Returns
    -------
    matplotlib.figure.Figure
    """
    sensor_leg = _sensor_leg(model, result)
    xv, xl = _x(result, x, x_label)
    n = len(result.leg_names)
    fig = new_figure(figsize=(4 * n, 3.5), layout="constrained")
    for j in range(n):
        _draw_strains(fig.add_subplot(1, n, j + 1), result, sensor_leg, j, xv, xl)
    fig.suptitle("FBG strains per leg")
    return save_figure(fig, path)


def plot_leg_deflection(
    deflection: LegDeflection,
    *,
    x: ArrayLike | None = None,
    x_label: str | None = None,
    path: str | Path | None = None,
) -> Figure:
    """Lateral deflection along each leg from the iFEM displacement field.

    Local ``v`` (along the leg's y axis, solid) and ``w`` (z, dashed) against
    the position along the leg, for up to :data:`MAX_DEFLECTION_FRAMES` frames.

    Parameters
    ----------
    deflection : LegDeflection
        From :func:`antenna_metrology.fbg.leg_deflection`.
    x : array_like, shape (F,), optional
        A value per frame to label the curves with (default ``t_s``).
    x_label : str, optional
        Its name and unit, e.g. ``"pitch (deg)"``.
    path : str or Path, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    n_f = deflection.t_s.size
    if x is None:
        xv, xl = np.asarray(deflection.t_s, float), x_label or "time (s)"
    else:
        xv = np.asarray(x, dtype=float)
        if xv.shape != (n_f,):
            raise ShapeError(f"x: expected shape ({n_f},), got {xv.shape}")
        xl = x_label or "frame (index)"
    n = len(deflection.leg_names)
    fig = new_figure(figsize=(4 * n, 3.5), layout="constrained")
    for j in range(n):
        _draw_deflection(fig.add_subplot(1, n, j + 1), deflection, j, xv, xl, _frames(n_f))
    fig.suptitle("leg deflection (iFEM displacement field)")
    return save_figure(fig, path)


def plot_platform(
    result: PlatformResult,
    *,
    x: ArrayLike | None = None,
    x_label: str | None = None,
    truth: ArrayLike | None = None,
    path: str | Path | None = None,
) -> Figure:
    """The fixed platform's 6-DOF displacement: translation and rotation panels.

    Parameters
    ----------
    result : PlatformResult
        ``platform_displacement`` (mm, deg; drawn in mm and arcsec) and the
        Eq. 18 ``mean_end_shift_mm`` (dotted).
    x : array_like, shape (F,), optional
    x_label : str, optional
    truth : array_like, shape (F, 6), optional
        A reference displacement (e.g. the forward model's), drawn as crosses.
    path : str or Path, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    xv, xl = _x(result, x, x_label)
    fig = new_figure(figsize=(11, 4), layout="constrained")
    a1, a2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    _draw_translation(a1, result, xv, xl)
    _draw_rotation(a2, result, xv, xl)
    if truth is not None:
        _draw_truth(a1, a2, result, xv, truth)
    fig.suptitle("fixed platform pose (6-DOF rigid displacement dU, R1)")
    return save_figure(fig, path)


def _draw_truth(a1: Axes, a2: Axes, result: PlatformResult, xv: np.ndarray, truth) -> None:
    t = np.asarray(truth, dtype=float)
    if t.shape != (result.n_frames, 6):
        raise ShapeError(f"truth: expected shape ({result.n_frames}, 6), got {t.shape}")
    # on the panels' own scales (those of the estimate)
    ut = length_scale(
        np.r_[result.platform_displacement[:, :3].ravel(), result.mean_end_shift_mm.ravel()]
    )
    ur = angle_scale(result.platform_displacement[:, 3:])
    for i in range(3):
        a1.plot(xv, ut.values(t[:, i]), "kx", ms=5, label="truth" if i == 0 else None)
        a2.plot(xv, ur.values(t[:, 3 + i]), "kx", ms=5, label="truth" if i == 0 else None)
    a1.legend(fontsize=6, ncol=2)
    a2.legend(fontsize=6)


def plot_solution(
    model: PlatformModel,
    result: PlatformResult,
    *,
    x: ArrayLike | None = None,
    x_label: str | None = None,
    truth: ArrayLike | None = None,
    n_elements: int = 20,
    path: str | Path | None = None,
) -> Figure:
    """All three in one figure: strains per leg (top row), leg deflection
    (middle row), platform translation and rotation (bottom row).

    Parameters
    ----------
    model : PlatformModel
        The model that produced ``result``.
    result : PlatformResult
    x, x_label : optional
        Horizontal axis of the strain and platform panels (default ``t_s``).
    truth : array_like, shape (F, 6), optional
        Reference platform displacement (mm, deg).
    n_elements : int
        Elements per leg for the deflection field.
    path : str or Path, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    from ..fbg import leg_deflection

    sensor_leg = _sensor_leg(model, result)
    xv, xl = _x(result, x, x_label)
    defl = leg_deflection(model, result, n_elements=n_elements)
    n = len(result.leg_names)
    fig = new_figure(figsize=(4 * max(n, 2), 11), layout="constrained")
    grid = fig.add_gridspec(3, 2 * n)
    for j in range(n):
        _draw_strains(fig.add_subplot(grid[0, 2 * j : 2 * j + 2]), result, sensor_leg, j, xv, xl)
        _draw_deflection(
            fig.add_subplot(grid[1, 2 * j : 2 * j + 2]), defl, j, xv, xl, _frames(result.n_frames)
        )
    a1 = fig.add_subplot(grid[2, :n])
    a2 = fig.add_subplot(grid[2, n:])
    _draw_translation(a1, result, xv, xl)
    _draw_rotation(a2, result, xv, xl)
    if truth is not None:
        _draw_truth(a1, a2, result, xv, truth)
    fig.suptitle("FBG chain: strains, leg deflection, fixed-platform displacement")
    return save_figure(fig, path)


def write_report(
    model: PlatformModel,
    result: PlatformResult,
    path: str | Path,
    *,
    metadata: RunMetadata,
    notes: Sequence[str] = (),
    x: ArrayLike | None = None,
    x_label: str | None = None,
    title: str = "FBG contact chain: fixed-platform pose",
    max_rows: int = 200,
) -> Path:
    """One self-contained HTML page of an ``fbg solve`` run (:class:`..html.Page`).

    Run metadata, the status counts, the platform pose per frame with its
    one-sigma and the Eq. 18 mean end-node shift (engineering units), the
    strain and deflection plots (:func:`plot_solution`) and the data issues:
    every frame not ``ok`` (time, status, the legs' statuses) and the run's notes.

    Parameters
    ----------
    model : PlatformModel
    result : PlatformResult
        Every frame of the run.
    path : str or Path
        The HTML file written.
    metadata : RunMetadata
        From :func:`..html.run_metadata`.
    notes : sequence of str
        The run's warnings (``PlatformStream.notes()``), listed as issues without a time.
    x, x_label : optional
        Horizontal axis of the plots (e.g. the pitch per frame, ``"pitch (deg)"``).
    title : str
    max_rows : int
        Frames listed in the pose table (the first; the rest are counted).

    Returns
    -------
    Path
    """
    from ..frames import POSE_FIELDS
    from ..units import limited, quantity
    from .html import Page

    page = Page(title, metadata)
    counts = result.status_counts()
    page.heading("Frames")
    page.table(["status", "frames"], [[k, str(v)] for k, v in counts.items()])
    page.paragraph(
        "platform pose: the 6-DOF rigid displacement of the fixed platform about the antenna "
        "origin (what the hexapod compensates); mean end-node shift (Eq. 18): the mean of the "
        "legs' end-node shifts, which leaves out the tilt times the platform's height.",
        note=True,
    )
    pd, sp = result.platform_displacement, result.platform_displacement_sigma
    xv = None if x is None else _x(result, x, x_label)[0]
    heads = ["t", *([] if xv is None else [str(x_label)]), "status"]
    heads += [k.rsplit("_", 1)[0] for k in POSE_FIELDS]
    heads += ["mean end-node shift (Eq. 18) x, y, z"]
    rows = []
    for i in range(min(result.n_frames, max_rows)):
        cells = [quantity("t_s", result.t_s[i])]
        cells += [] if xv is None else [number(xv[i])]
        cells += [str(result.status[i])]
        cells += [quantity(k, pd[i, j], sp[i, j]) for j, k in enumerate(POSE_FIELDS)]
        cells.append(
            ", ".join(
                quantity("x_mm", v, e)
                for v, e in zip(
                    result.mean_end_shift_mm[i], result.mean_end_shift_sigma_mm[i], strict=True
                )
            )
        )
        rows.append(cells)
    page.heading("Platform pose per frame (one-sigma after ±)")
    page.table(heads, rows)
    if result.n_frames > max_rows:
        page.paragraph(limited([""] * max_rows, max_rows, what="more frames (-o writes all)",
                               total=result.n_frames)[-1], note=True)  # fmt: skip
    page.heading("Strains, leg deflection and platform pose")
    page.figure(plot_solution(model, result, x=x, x_label=x_label), "FBG chain")
    # every frame whose pose or any leg is not plainly ok: a leg solved without a lost or
    # excluded grating ("degraded without leg1-a") is an issue at its time even when the
    # pose itself is "ok" (review 5: a stuck grating and a lost sample were not listed)
    legs_bad = (np.asarray(result.leg_status) != "ok").any(axis=1)
    issues = [
        {"t_s": float(result.t_s[i]),
         "kind": str(result.status[i]) if result.status[i] != "ok" else "leg degraded",
         "detail": "; ".join(f"{n}: {v}" for n, v in result.frame_summary(i)["legs"].items()
                             if v != "ok")}
        for i in np.flatnonzero((result.status != "ok") | legs_bad)
    ]  # fmt: skip
    issues += [{"kind": "note", "detail": n} for n in notes]
    page.issues(issues)
    return page.write(path)
