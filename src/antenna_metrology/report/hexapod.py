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
from ._figures import new_figure, save_figure

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from ..hexapod import Hexapod, Workspace

__all__ = ["plot_strut_lengths", "plot_workspace"]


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
    fig = new_figure(figsize=(11 if hexapod is not None else 6, 4.5), layout="tight")
    axes = fig.subplots(1, 2 if hexapod is not None else 1, squeeze=False)[0]
    ax1 = axes[0]
    names = list(ranges)
    for i, k in enumerate(names):
        lo, hi = ranges[k]
        ax1.barh(i, hi - lo, left=lo, color="tab:blue" if k.endswith("_mm") else "tab:orange")
    ax1.set_yticks(range(len(names)), names)
    ax1.set_xlabel("reachable displacement (mm for x, y, z; deg for rx, ry, rz)")
    ax1.set_ylabel("degree of freedom (unit in the name: mm or deg)")
    ax1.axvline(0, color="k", lw=0.5)
    ax1.set_title("workspace, each DOF alone (about the pivot)")
    if hexapod is not None:
        ax2 = axes[1]
        lim = 1.3 * max(abs(v) for k in ("x_mm", "y_mm") for v in ranges[k])
        g = np.linspace(-lim, lim, n)
        xx, yy = np.meshgrid(g, g)
        d = np.zeros((n * n, 6))
        d[:, 0], d[:, 1] = xx.ravel(), yy.ravel()
        ok = hexapod.check(hexapod.pose_from_displacement(d)).ok.reshape(n, n)
        ax2.contourf(xx, yy, ok.astype(float), levels=[0.5, 1.5], colors=["tab:green"], alpha=0.5)
        ax2.set_xlabel("x (mm)")
        ax2.set_ylabel("y (mm)")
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
        label = f"strut {g[0]}" if len(g) == 1 else "struts " + ", ".join(map(str, g))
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


def __dir__() -> list[str]:
    """The public names only (``dir()`` of the module): its ``__all__``."""
    return sorted(__all__)
