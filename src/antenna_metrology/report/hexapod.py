"""Hexapod figures: the workspace and strut lengths (Zhao et al. 2019, Appendix A).

Every function returns a :class:`matplotlib.figure.Figure` (no pyplot state, so
it works in a notebook and headless alike) and writes a PNG when ``path`` is given.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ShapeError
from ..units import axis_label, scale_for, strut_name
from ._figures import new_figure, save_figure

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from ..hexapod import Hexapod, Workspace

__all__ = ["compensate_report", "plot_residuals", "plot_strut_lengths", "plot_workspace"]


def plot_workspace(
    result: Workspace,
    hexapod: Hexapod | None = None,
    *,
    path: str | Path | None = None,
    n: int = 121,
) -> Figure:
    """Each DOF's reachable range and (with ``hexapod``) the reachable x-y region.

    Parameters
    ----------
    result : Workspace
        From :func:`antenna_metrology.hexapod.workspace`.
    hexapod : Hexapod, optional
        To map the x-y region at nominal z and angles (``n`` x ``n`` grid).
    path : str or Path, optional
        PNG written there.
    n : int

    Returns
    -------
    matplotlib.figure.Figure
    """
    ranges = result.ranges
    fig = new_figure(figsize=(14 if hexapod is not None else 9, 4.5), layout="tight")
    axes = fig.subplots(1, 3 if hexapod is not None else 2, squeeze=False)[0]
    # one kind of quantity per axis: translations (a length unit), rotations (an angle unit)
    for ax, kind in ((axes[0], "_mm"), (axes[1], "_deg")):
        names = [k for k in ranges if k.endswith(kind)]
        us = scale_for(kind[1:], [v for k in names for v in ranges[k]])
        for i, k in enumerate(names):
            lo, hi = us.values(ranges[k])
            ax.barh(i, hi - lo, left=lo, color="tab:blue" if kind == "_mm" else "tab:orange")
        ax.set_yticks(range(len(names)), [k.split("_")[0] for k in names])
        what = "translation" if kind == "_mm" else "rotation"
        ax.set_xlabel(axis_label(f"reachable {what}", us.unit))
        ax.set_ylabel(axis_label("degree of freedom", "-"))
        ax.axvline(0, color="k", lw=0.5)
        ax.set_title(f"{what}s, each DOF alone (about the pivot)")
    if hexapod is not None:
        ax2 = axes[2]
        lim = 1.3 * max(abs(v) for k in ("x_mm", "y_mm") for v in ranges[k])
        g = np.linspace(-lim, lim, n)
        xx, yy = np.meshgrid(g, g)
        d = np.zeros((n * n, 6))
        d[:, 0], d[:, 1] = xx.ravel(), yy.ravel()
        ok = hexapod.check(hexapod.pose_from_displacement(d)).ok.reshape(n, n)
        ax2.contourf(xx, yy, ok.astype(float), levels=[0.5, 1.5], colors=["tab:green"], alpha=0.5)
        ax2.set_xlabel(axis_label("x", "mm"))
        ax2.set_ylabel(axis_label("y", "mm"))
        ax2.set_title("reachable x-y (z, angles nominal)")
        ax2.set_aspect("equal")
    return save_figure(fig, path)


def plot_strut_lengths(
    lengths_mm: ArrayLike,
    hexapod: Hexapod | None = None,
    *,
    x: ArrayLike | None = None,
    xlabel: str = "pose index (-)",
    title: str = "strut lengths",
    path: str | Path | None = None,
) -> Figure:
    """The six strut lengths over a set of poses, with the limits of ``hexapod``.

    Parameters
    ----------
    lengths_mm : array_like, shape (n, 6)
        Strut lengths (mm), e.g. ``hexapod.lengths(poses)``.
    hexapod : Hexapod, optional
        Draws ``strut_min_mm``, ``strut_max_mm`` and the stroke band about the nominal lengths.
    x : array_like, shape (n,), optional
        Abscissa (default: the pose index); give ``xlabel`` with its unit.
    xlabel, title : str
    path : str or Path, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    ln = np.asarray(lengths_mm, dtype=float)
    if ln.ndim != 2 or ln.shape[1] != 6:
        raise ShapeError(f"lengths_mm: expected shape (n, 6), got {ln.shape}")
    xs = np.arange(ln.shape[0]) if x is None else np.asarray(x, dtype=float)
    if xs.shape != (ln.shape[0],):
        raise ShapeError(f"x: expected shape ({ln.shape[0]},), got {xs.shape}")
    fig = new_figure(figsize=(9, 4), layout="tight")
    ax = fig.subplots()
    # struts whose curves coincide (a symmetric motion: rz moves 0, 2, 4 alike) are
    # drawn once, labelled together, so the legend matches the visible curves
    groups: list[list[int]] = []
    scale = float(np.nanmax(np.abs(ln))) if np.isfinite(ln).any() else 1.0
    for i in range(6):
        for g in groups:
            if np.allclose(ln[:, i], ln[:, g[0]], rtol=0, atol=1e-6 * scale, equal_nan=True):
                g.append(i)
                break
        else:
            groups.append([i])
    for g in groups:
        label = (
            f"strut {strut_name(g[0])}"
            if len(g) == 1
            else "struts " + ", ".join(strut_name(i) for i in g)
        )
        ax.plot(xs, ln[:, g[0]], lw=1, label=label)
    if hexapod is not None:
        for v, lab in (
            (hexapod.strut_min_mm, "strut_min_mm"),
            (hexapod.strut_max_mm, "strut_max_mm"),
        ):
            ax.axhline(v, color="k", ls="--", lw=0.8)
            ax.annotate(lab, (xs[0], v), fontsize=7, va="bottom")
        if hexapod.stroke_mm is not None:
            l0 = hexapod.nominal_lengths
            ax.axhspan(
                l0.min() - hexapod.stroke_mm,
                l0.max() + hexapod.stroke_mm,
                color="0.9",
                zorder=0,
                label="within stroke_mm",
            )
    ax.set_xlabel(xlabel)
    ax.set_ylabel("strut length L (mm)")
    ax.set_title(title)
    ax.legend(fontsize=7, ncol=3)
    return save_figure(fig, path)


def plot_residuals(result, *, path: str | Path | None = None) -> Figure:
    """The subreflector's error against pitch, uncorrected and after each chain.

    Parameters
    ----------
    result : ClosedLoopResult
        :func:`antenna_metrology.twin.closed_loop.closed_loop`.
    path : str or Path, optional

    Returns
    -------
    matplotlib.figure.Figure
        Two panels: translation (a length unit) and rotation (an angle unit).
    """
    pitch = np.array([r.pitch_deg for r in result.rows])
    series = {"uncorrected": [r.uncorrected for r in result.rows]}
    for name in dict.fromkeys(k for r in result.rows for k in r.chains):
        series[name] = [r.chains.get(name) for r in result.rows]

    def values(items, attr):
        return np.array(
            [np.nan if c is None or getattr(c, attr) is None else getattr(c, attr) for c in items],
            dtype=float,
        )

    fig = new_figure(figsize=(11, 4), layout="tight")
    ax_t, ax_r = fig.subplots(1, 2)
    t_all = np.concatenate([values(v, "translation_mm") for v in series.values()])
    r_all = np.concatenate([values(v, "rotation_arcsec") for v in series.values()])
    ut, ur = scale_for("mm", t_all), scale_for("arcsec", r_all)
    for name, items in series.items():
        style = "k--" if name == "uncorrected" else "o-"
        ax_t.plot(pitch, ut.values(values(items, "translation_mm")), style, ms=3, label=name)
        ax_r.plot(pitch, ur.values(values(items, "rotation_arcsec")), style, ms=3, label=name)
    ax_t.set_ylabel(axis_label("translation error", ut.unit))
    ax_r.set_ylabel(axis_label("rotation error", ur.unit))
    for ax in (ax_t, ax_r):
        ax.set_xlabel(axis_label("pitch from the zenith", "deg"))
        ax.legend(fontsize=7)
    noise = "noisy sensors" if result.noise else "noise-free"
    fig.suptitle(f"subreflector error, uncorrected and after correction ({noise})")
    return save_figure(fig, path)


def compensate_report(results, hexapod: Hexapod, metadata, *, path: str | Path | None = None):
    """The self-contained HTML report of ``antmet hexapod compensate --report``.

    Parameters
    ----------
    results : dict of str -> ClosedLoopResult
        The runs by label (``noise-free``, ``noisy``).
    hexapod : Hexapod
        Its limits are stated next to the lengths.
    metadata : RunMetadata
        :func:`.html.run_metadata` of the run.
    path : str or Path, optional
        Write the page there.

    Returns
    -------
    Page
    """
    from ..units import angle_deg, length_mm, number, strut_names
    from .html import Page

    page = Page("Hexapod compensation: closed loop in the twin", metadata)
    page.heading("Limits")
    stroke = "none" if hexapod.stroke_mm is None else length_mm(hexapod.stroke_mm)
    page.table(
        ["limit", "value"],
        [
            ["strut_min_mm", length_mm(hexapod.strut_min_mm, digits=7)],
            ["strut_max_mm", length_mm(hexapod.strut_max_mm, digits=7)],
            ["stroke_mm (|L - L nominal|)", stroke],
            ["base_joint_max_deg", angle_deg(hexapod.base_joint_max_deg)],
            ["platform_joint_max_deg", angle_deg(hexapod.platform_joint_max_deg)],
        ],
    )
    page.table(
        ["", *strut_names()],
        [["nominal length", *(length_mm(v, digits=7) for v in hexapod.nominal_lengths)]],
    )
    for label, res in results.items():
        chains = list(dict.fromkeys(k for r in res.rows for k in r.chains))
        page.heading(f"Residual subreflector error ({label})")
        rows = []
        for r in res.rows:
            u = r.uncorrected
            row = [
                f"{number(r.pitch_deg)} deg",
                f"{length_mm(u.translation_mm)} / {angle_deg(u.rotation_arcsec / 3600.0)}",
            ]
            for c in chains:
                x = r.chains.get(c)
                if x is None or x.translation_mm is None:
                    row.append("not measured")
                else:
                    row.append(
                        f"{length_mm(x.translation_mm)} / {angle_deg(x.rotation_arcsec / 3600.0)}"
                        + ("" if x.in_range else " (beyond a limit)")
                    )
            rows.append(row)
        page.table(["pitch", "uncorrected", *chains], rows)
        for note in res.notes:
            page.paragraph(note, note=True)
        page.figure(plot_residuals(res), f"residual against pitch ({label})")
        page.heading(
            f"Commanded strut lengths ({label}"
            + ("" if res.repeats <= 1 else f"; mean over {res.repeats} repeats")
            + ")"
        )
        rows = []
        for r in res.rows:
            for c in chains:
                x = r.chains.get(c)
                if x is None or x.lengths_mm is None:
                    continue
                rows.append(
                    [
                        f"{number(r.pitch_deg)} deg",
                        c,
                        *(length_mm(v, digits=7) for v in x.lengths_mm),
                    ]
                )
        page.table(["pitch", "chain", *strut_names()], rows)
        page.heading(f"Limit violations ({label})")
        viol = [
            [f"{number(r.pitch_deg)} deg", c, v.text()]
            for r in res.rows
            for c, x in r.chains.items()
            for v in x.violations
        ]
        if viol:
            page.table(["pitch", "chain", "violation (largest over the repeats)"], viol)
        else:
            page.paragraph("None: every commanded strut within its limits.")
        pitch = np.array([r.pitch_deg for r in res.rows])
        for c in chains:
            ln = np.array(
                [
                    r.chains[c].lengths_mm
                    if c in r.chains and r.chains[c].lengths_mm is not None
                    else [np.nan] * 6
                    for r in res.rows
                ],
                dtype=float,
            )
            if np.isfinite(ln).any():
                page.figure(
                    plot_strut_lengths(
                        ln,
                        hexapod,
                        x=pitch,
                        xlabel=axis_label("pitch from the zenith", "deg"),
                        title=f"strut lengths commanded by {c} ({label})",
                    ),
                    f"strut lengths L1-L6 with the limits ({c}, {label})",
                )
    if path is not None:
        page.write(path)
    return page


def __dir__() -> list[str]:
    """The public names only (``dir()`` of the module): its ``__all__``."""
    return sorted(__all__)
