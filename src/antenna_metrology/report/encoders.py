"""Encoder figures and the HTML report of an analysis (Xu et al. 2023, Sec. 4).

Every ``plot_*`` function takes a typed result of :mod:`antenna_metrology.encoders`,
returns a :class:`matplotlib.figure.Figure` (no pyplot state) and writes a PNG when
``path`` is given; :func:`write_report` puts them in one HTML page.
"""

from __future__ import annotations

import base64
import html
import io
import json
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ._figures import new_figure, save_figure

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from ..encoders import Analysis, CorrectionModel, RunComparison

__all__ = [
    "plot_comparison",
    "plot_correction",
    "plot_errors",
    "plot_hysteresis",
    "plot_statistics",
    "write_report",
]

_DIRECTIONS = ((1, "pitch-up", "tab:red"), (-1, "pitch-down", "tab:blue"))


def _figure(**kw) -> Figure:
    return new_figure(layout="tight", **kw)


def plot_errors(analysis: Analysis, *, path: str | Path | None = None) -> Figure:
    """The separated errors against time.

    Parameters
    ----------
    analysis : Analysis
    path : str or Path, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig = _figure(figsize=(9, 3.5))
    ax = fig.subplots()
    for n, e in analysis.errors_deg.items():
        ax.plot(analysis.t_s, e, label=n, lw=0.8)
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("error D - X (deg)")
    ax.legend()
    ax.set_title("separated errors against time")
    return save_figure(fig, path)


def plot_hysteresis(analysis: Analysis, *, path: str | Path | None = None) -> Figure:
    """Hysteresis loops: each error against elevation, pitch-up and pitch-down.

    Parameters
    ----------
    analysis : Analysis
    path : str or Path, optional

    Returns
    -------
    matplotlib.figure.Figure
        One axis per error, in the order of ``analysis.errors_deg``.
    """
    names = list(analysis.errors_deg)
    k = max(len(names), 1)
    fig = _figure(figsize=(4 * k, 3.5))
    axes = fig.subplots(1, k, squeeze=False)[0]
    for ax, n in zip(axes, names, strict=False):
        for sgn, label, c in _DIRECTIONS:
            sel = analysis.valid & (analysis.segment == sgn)
            ax.plot(
                analysis.elevation_deg[sel],
                analysis.errors_deg[n][sel],
                ".",
                ms=1,
                color=c,
                label=label,
            )
        ax.set_xlabel("elevation (deg)")
        ax.set_ylabel(f"{n} (deg)")
        ax.legend(markerscale=8)
        ax.set_title(f"hysteresis loop: {n}")
    fig.suptitle("elevation mechanism errors against elevation")
    return save_figure(fig, path)


def plot_statistics(analysis: Analysis, *, path: str | Path | None = None) -> Figure:
    """Bars of the whole-cycle mean, standard deviation and maximum of each error.

    Parameters
    ----------
    analysis : Analysis
    path : str or Path, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    st = analysis.statistics()
    names = list(st)
    fig = _figure(figsize=(8, 3.5))
    ax = fig.subplots()
    width = 0.25
    x = np.arange(len(names))
    for k, (key, c) in enumerate(
        (("mean_deg", "tab:green"), ("std_deg", "tab:orange"), ("max_deg", "tab:purple"))
    ):
        vals = [getattr(st[n].cycle, key) or 0.0 for n in names]
        ax.bar(x + (k - 1) * width, vals, width, label=key, color=c)
    ax.set_xticks(x, names)
    ax.set_xlabel("error (statistics in deg)")
    ax.set_ylabel("whole cycles (deg)")
    ax.legend()
    ax.set_title("error statistics")
    return save_figure(fig, path)


def plot_correction(
    model: CorrectionModel, analysis: Analysis | None = None, *, path: str | Path | None = None
) -> Figure:
    """The correction model per direction (table and harmonic model), over the data.

    Parameters
    ----------
    model : CorrectionModel
        From :func:`antenna_metrology.encoders.fit_correction`.
    analysis : Analysis, optional
        The analysed log it was fitted to: its samples are drawn too.
    path : str or Path, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig = _figure(figsize=(9, 4))
    ax = fig.subplots()
    grid = np.asarray(model.elevation_deg)
    fine = np.linspace(grid.min(), grid.max(), 400)
    for sgn, label, c in _DIRECTIONS:
        if analysis is not None:
            sel = analysis.valid & (analysis.segment == sgn)
            ax.plot(
                analysis.elevation_deg[sel],
                analysis.error(model.error)[sel],
                ".",
                ms=1,
                color=c,
                alpha=0.3,
            )
        up = np.full(fine.shape, sgn > 0)
        ax.plot(grid, model.table_deg["up" if sgn > 0 else "down"], "o", ms=2, color=c)
        ax.plot(fine, model.predict_deg(fine, up), color=c, label=f"{label}, harmonic model")
    ax.set_xlabel("elevation (deg)")
    ax.set_ylabel(f"{model.error} error (deg)")
    tp = model.tpoint_arcsec
    ax.set_title(
        f'correction of {model.error}: IE {tp["IE"]:+.1f}", ECEC {tp["ECEC"]:+.1f}", '
        f'ECES {tp["ECES"]:+.1f}"'
    )
    ax.legend()
    return save_figure(fig, path)


def plot_comparison(comparison: RunComparison, *, path: str | Path | None = None) -> Figure:
    """Whole-cycle mean and maximum of each error per run (e.g. single against dual drive).

    Parameters
    ----------
    comparison : RunComparison
        From :func:`antenna_metrology.encoders.compare_runs`.
    path : str or Path, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    rows = comparison.rows
    errs = [
        e for e in ("backlash", "bearing", "motor_b") if any(f"{e}_mean_deg" in r for r in rows)
    ]
    fig = _figure(figsize=(4 * max(len(errs), 1), 3.5))
    axes = fig.subplots(1, max(len(errs), 1), squeeze=False)[0]
    x = np.arange(len(rows))
    for ax, e in zip(axes, errs, strict=False):
        ax.bar(x - 0.2, [r.get(f"{e}_mean_deg", np.nan) for r in rows], 0.4, label="mean")
        # the extreme with its sign beside the signed mean (review 27: |max| beside a
        # negative mean drew bars of opposite sign)
        ax.bar(x + 0.2, [r.get(f"{e}_peak_deg", np.nan) for r in rows], 0.4, label="peak (signed)")
        ax.set_xticks(x, [str(r["run"]) for r in rows], fontsize=7)
        ax.set_xlabel("run (statistics in deg)")
        ax.set_ylabel(f"{e}, whole cycles (deg)")
        ax.set_title(e)
        ax.legend()
    fig.suptitle("runs compared")
    return save_figure(fig, path)


def _png(fig: Figure) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def write_report(
    analysis: Analysis, path: str | Path, title: str = "Elevation mechanism errors"
) -> Path:
    """One HTML page: statistics table, errors against time, hysteresis loops,
    statistics bars and the data issues.

    Parameters
    ----------
    analysis : Analysis
    path : str or Path
        The HTML file written.
    title : str

    Returns
    -------
    Path
    """
    imgs = [_png(f(analysis)) for f in (plot_errors, plot_hysteresis, plot_statistics)]
    body = "".join(f'<p><img src="data:image/png;base64,{i}"></p>' for i in imgs)
    st = analysis.statistics()
    doc = analysis.as_dict()

    def num(v):
        # 6 significant digits (the counts' resolution is ~1e-5 deg), not repr's 17
        return "n/a" if v is None else f"{v:.6g}"

    rows = "".join(
        f"<tr><td>{html.escape(n)}</td><td>{k}</td><td>{num(v.mean_deg)}</td>"
        f"<td>{num(v.std_deg)}</td><td>{num(v.max_deg)}</td><td>{v.samples}</td></tr>"
        for n in st
        for k, v in (("up", st[n].up), ("down", st[n].down), ("cycle", st[n].cycle))
    )
    issues = (
        "<p>None found.</p>"
        if not doc["issues"]
        else "<pre>" + html.escape(json.dumps(doc["issues"], indent=1)) + "</pre>"
    )
    notes = "".join(f"<li>{html.escape(n)}</li>" for n in doc["notes"])
    text = (
        f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}"
        f"</title></head><body><h1>{html.escape(title)}</h1>"
        f"<p>{doc['samples']} samples, {doc['excluded_samples']} excluded.</p>"
        "<table border=1 cellpadding=3><tr><th>error</th><th>segment</th><th>mean_deg</th>"
        f"<th>std_deg</th><th>max_deg</th><th>samples</th></tr>{rows}</table>{body}"
        f"<h2>Data issues</h2>{issues}"
        + (f"<h2>Notes</h2><ul>{notes}</ul>" if notes else "")
        + "</body></html>"
    )
    p = Path(path)
    p.write_text(text, encoding="utf-8")
    return p


def __dir__() -> list[str]:
    """The public names only (``dir()`` of the module): its ``__all__``."""
    return sorted(__all__)
