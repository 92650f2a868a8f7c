"""Encoder figures and the HTML report of an analysis (Xu et al. 2023, Sec. 4).

Every ``plot_*`` function takes a typed result of :mod:`antenna_metrology.encoders`,
returns a :class:`matplotlib.figure.Figure` (no pyplot state) and writes a PNG when
``path`` is given; :func:`write_report` puts them in one HTML page.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ._figures import new_figure, save_figure

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from ..encoders import Analysis, CorrectionModel, RunComparison
    from .html import RunMetadata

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


#: issue marks drawn at most on a plot (the first; the table lists them all)
MAX_MARKS = 200

_KIND_COLORS = {
    "gap": "tab:gray", "glitch": "tab:red", "bit-flip": "tab:purple", "slip": "tab:orange",
    "stuck": "tab:brown", "delay": "tab:cyan", "rate-limit": "tab:pink",
    "non-monotonic-time": "black",
}  # fmt: skip


def _issue_dicts(analysis: Analysis) -> list[dict]:
    return [i if isinstance(i, dict) else i.as_dict() for i in analysis.issues]


def _mark_issues(ax, analysis: Analysis) -> int:
    """Shade each issue's time span (a line for one sample), coloured by kind; returns the
    number drawn (at most :data:`MAX_MARKS`)."""
    seen: set[str] = set()
    n = 0
    for i in _issue_dicts(analysis)[:MAX_MARKS]:
        t0, t1 = i.get("start_s"), i.get("end_s")
        if t0 is None:
            continue
        c = _KIND_COLORS.get(i["kind"], "tab:olive")
        label = None if i["kind"] in seen else f"{i['kind']} (data issue)"
        seen.add(i["kind"])
        if t1 is None or t1 <= t0:
            ax.axvline(t0, color=c, lw=0.8, ls="--", alpha=0.8, label=label)
        else:
            ax.axvspan(t0, t1, color=c, alpha=0.25, label=label)
        n += 1
    return n


def _error_scale(analysis: Analysis):
    from ..units import angle_scale

    return angle_scale(np.concatenate([np.ravel(e) for e in analysis.errors_deg.values()]))


def plot_errors(analysis: Analysis, *, path: str | Path | None = None) -> Figure:
    """The separated errors against time, with the data issues marked at their times.

    Parameters
    ----------
    analysis : Analysis
    path : str or Path, optional

    Returns
    -------
    matplotlib.figure.Figure
        Errors in arcsec or deg (by their magnitude); each issue's span shaded
        (one sample: a dashed line), coloured by kind.
    """
    from ..units import axis_label

    u = _error_scale(analysis)
    fig = _figure(figsize=(9, 3.5))
    ax = fig.subplots()
    for n, e in analysis.errors_deg.items():
        ax.plot(analysis.t_s, u.values(e), label=n, lw=0.8)
    _mark_issues(ax, analysis)
    ax.set_xlabel("time t (s)")
    ax.set_ylabel(axis_label("error D - X", u.unit))
    ax.legend(fontsize=7)
    ax.set_title("separated errors against time (data issues shaded)")
    return save_figure(fig, path)


def _binned(elev: np.ndarray, err: np.ndarray, edges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean error per elevation bin (NaN for an empty bin): bin centres, means."""
    ok = np.isfinite(elev) & np.isfinite(err)
    k = np.clip(np.digitize(elev[ok], edges) - 1, 0, edges.size - 2)
    cnt = np.bincount(k, minlength=edges.size - 1)
    tot = np.bincount(k, weights=err[ok], minlength=edges.size - 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(cnt > 0, tot / np.maximum(cnt, 1), np.nan)
    return 0.5 * (edges[1:] + edges[:-1]), mean


def plot_hysteresis(analysis: Analysis, *, path: str | Path | None = None) -> Figure:
    """Hysteresis of each error against elevation, both directions visible.

    One row per error: the pitch-up samples, the pitch-down samples (side by
    side, the same axes, each with its 1-deg binned mean and the other
    direction's mean dashed for comparison), and the half-difference
    ``(up - down) / 2`` of the binned means (the hysteresis itself). The data
    issues' elevations are marked on the panel of their direction.

    Parameters
    ----------
    analysis : Analysis
    path : str or Path, optional

    Returns
    -------
    matplotlib.figure.Figure
        Three axes per error, in the order of ``analysis.errors_deg``; errors in
        arcsec or deg by their magnitude.
    """
    from ..units import angle_scale, axis_label

    names = list(analysis.errors_deg)
    k = max(len(names), 1)
    fig = _figure(figsize=(13, 3.3 * k))
    axes = fig.subplots(k, 3, squeeze=False)
    el = np.asarray(analysis.elevation_deg, float)
    moving = analysis.valid & (analysis.segment != 0) & np.isfinite(el)
    lo = np.floor(el[moving].min()) if moving.any() else 0.0
    hi = np.ceil(el[moving].max()) if moving.any() else 1.0
    edges = np.arange(lo, hi + 1.0, 1.0) if hi > lo else np.array([lo, lo + 1.0])
    issues = [i for i in _issue_dicts(analysis)[:MAX_MARKS] if 0 <= i["first_sample"] < el.size]
    for row, n in zip(axes, names, strict=False):
        u = angle_scale(analysis.errors_deg[n])  # each error on its own scale
        e = u.values(analysis.errors_deg[n])
        means = {}
        for sgn, _label, _c in _DIRECTIONS:
            sel = analysis.valid & (analysis.segment == sgn)
            means[sgn] = _binned(el[sel], e[sel], edges)
        for ax, (sgn, label, c) in zip(row[:2], _DIRECTIONS, strict=True):
            sel = analysis.valid & (analysis.segment == sgn)
            ax.plot(el[sel], e[sel], ".", ms=1, color=c, alpha=0.3)
            ax.plot(*means[sgn], "-", color=c, lw=1.5, label=f"{label} (1-deg mean)")
            other = -sgn
            oc = dict((s, cc) for s, _, cc in _DIRECTIONS)[other]
            olab = dict((s, lab) for s, lab, _ in _DIRECTIONS)[other]
            ax.plot(*means[other], "--", color=oc, lw=1, label=f"{olab} (for comparison)")
            for i in issues:
                if analysis.segment[i["first_sample"]] == sgn:
                    ax.axvline(el[i["first_sample"]], color=_KIND_COLORS.get(i["kind"], "k"),
                               lw=0.8, ls=":")  # fmt: skip
            ax.set_xlabel("elevation (deg)")
            ax.set_ylabel(axis_label(n, u.unit))
            ax.set_title(f"{n}: {label}")
            ax.legend(fontsize=6)
            ax.grid(alpha=0.3)
        if len(row) > 1:
            row[1].sharey(row[0])
        centre, up = means[1]
        _, down = means[-1]
        half_deg = 0.5 * (up - down) / u.factor  # back to deg: its own, smaller scale
        uh = angle_scale(half_deg)
        ax = row[2]
        ax.plot(centre, uh.values(half_deg), "-", color="tab:green", lw=1.5)
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_xlabel("elevation (deg)")
        ax.set_ylabel(axis_label(f"{n}: (up - down) / 2", uh.unit))
        ax.set_title(f"{n}: hysteresis, half-difference")
        ax.grid(alpha=0.3)
    fig.suptitle("elevation mechanism errors against elevation: pitch-up | pitch-down | hysteresis")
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
    from ..units import angle_scale, axis_label

    st = analysis.statistics()
    names = list(st)
    keys = (("mean_deg", "mean", "tab:green"), ("std_deg", "std", "tab:orange"),
            ("max_deg", "max", "tab:purple"))  # fmt: skip
    vals = {key: [getattr(st[n].cycle, key) or 0.0 for n in names] for key, _, _ in keys}
    u = angle_scale(np.concatenate([np.ravel(v) for v in vals.values()]) if vals else [])
    fig = _figure(figsize=(8, 3.5))
    ax = fig.subplots()
    width = 0.25
    x = np.arange(len(names))
    for k, (key, label, c) in enumerate(keys):
        ax.bar(x + (k - 1) * width, u.values(vals[key]), width, label=label, color=c)
    ax.set_xticks(x, names)
    ax.set_xlabel(f"error (statistics in {u.unit})")
    ax.set_ylabel(axis_label("whole cycles", u.unit))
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
    from ..units import angle_scale, axis_label

    fig = _figure(figsize=(9, 4))
    ax = fig.subplots()
    grid = np.asarray(model.elevation_deg)
    fine = np.linspace(grid.min(), grid.max(), 400)
    u = angle_scale(np.r_[model.table_deg["up"], model.table_deg["down"]])
    for sgn, label, c in _DIRECTIONS:
        if analysis is not None:
            sel = analysis.valid & (analysis.segment == sgn)
            ax.plot(
                analysis.elevation_deg[sel],
                u.values(analysis.error(model.error)[sel]),
                ".",
                ms=1,
                color=c,
                alpha=0.3,
            )
        up = np.full(fine.shape, sgn > 0)
        ax.plot(grid, u.values(model.table_deg["up" if sgn > 0 else "down"]), "o", ms=2, color=c)
        ax.plot(
            fine, u.values(model.predict_deg(fine, up)), color=c, label=f"{label}, harmonic model"
        )
    ax.set_xlabel("elevation (deg)")
    ax.set_ylabel(axis_label(f"{model.error} error", u.unit))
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
    from ..units import angle_scale, axis_label

    x = np.arange(len(rows))
    for ax, e in zip(axes, errs, strict=False):
        mean = [r.get(f"{e}_mean_deg", np.nan) for r in rows]
        peak = [r.get(f"{e}_peak_deg", np.nan) for r in rows]
        u = angle_scale(np.r_[mean, peak])
        ax.bar(x - 0.2, u.values(mean), 0.4, label="mean")
        # the extreme with its sign beside the signed mean (review 27: |max| beside a
        # negative mean drew bars of opposite sign)
        ax.bar(x + 0.2, u.values(peak), 0.4, label="peak (signed)")
        ax.set_xticks(x, [str(r["run"]) for r in rows], fontsize=7)
        ax.set_xlabel(f"run (statistics in {u.unit})")
        ax.set_ylabel(axis_label(f"{e}, whole cycles", u.unit))
        ax.set_title(e)
        ax.legend()
    fig.suptitle("runs compared")
    return save_figure(fig, path)


def _time(t_s: float | None, rate_hz: float | None) -> str | None:
    """A time in s to the sample period (at least 4 significant digits), or None."""
    import math

    from ..units import number

    if t_s is None:
        return None
    t = abs(float(t_s))
    if not (rate_hz and math.isfinite(t) and t > 0):
        return number(t_s)
    digits = math.floor(math.log10(t)) + 1 + max(math.ceil(math.log10(rate_hz) - 1e-9), 0)
    return number(t_s, max(4, digits))


def write_report(
    analysis: Analysis,
    path: str | Path,
    title: str = "Elevation mechanism errors",
    *,
    metadata: RunMetadata | None = None,
    rate_hz: float | None = None,
) -> Path:
    """One self-contained HTML page (:class:`..html.Page`): run metadata, the statistics
    in engineering units, errors against time with the data issues marked, the
    hysteresis (both directions and their half-difference), statistics bars, the
    data issues as a table with their times, and the notes.

    Parameters
    ----------
    analysis : Analysis
    path : str or Path
        The HTML file written.
    title : str
    metadata : RunMetadata, optional
        From :func:`..html.run_metadata` (default: this process, no configuration).
    rate_hz : float, optional
        The log's sampling rate, stated with the metadata.

    Returns
    -------
    Path
    """
    from ..units import angle_deg
    from .html import Page, run_metadata

    meta = metadata if metadata is not None else run_metadata()
    page = Page(title, meta)
    doc = analysis.as_dict()
    n, ex = doc["samples"], doc["excluded_samples"]
    page.heading("Samples")
    by = ", ".join(f"{k} {v}" for k, v in doc.get("excluded_samples_by_error", {}).items() if v)
    why: dict[str, int] = {}
    for i in doc["issues"]:
        if i.get("action") == "excluded":
            key = f"{i['kind']} on {i['channel']}"
            why[key] = why.get(key, 0) + int(i["samples"])
    reasons = ", ".join(f"{k} {v}" for k, v in why.items())
    page.paragraph(
        f"{n} samples" + (f" at {rate_hz:g} Hz" if rate_hz else "")
        + f"; {ex} excluded from the statistics" + (f" (by error: {by})" if ex and by else "")
        + (f"; why (samples per issue): {reasons}" if ex and reasons else "")
        + f"; {len(doc['issues'])} data issues."
    )  # fmt: skip
    st = analysis.statistics()
    rows = [
        [name, seg, angle_deg(v.mean_deg), angle_deg(v.std_deg), angle_deg(v.max_deg),
         str(v.samples)]
        for name in st
        for seg, v in (("up", st[name].up), ("down", st[name].down), ("cycle", st[name].cycle))
    ]  # fmt: skip
    page.heading("Error statistics (D - X)")
    page.table(["error", "segment", "mean", "std", "max", "samples"], rows)
    page.heading("Errors against time")
    page.figure(plot_errors(analysis), "separated errors; data issues shaded at their times")
    page.heading("Hysteresis")
    page.figure(
        plot_hysteresis(analysis),
        "pitch-up and pitch-down side by side (the other direction's mean dashed), and the "
        "half-difference (up - down) / 2; dotted lines: data issues",
    )
    page.figure(plot_statistics(analysis), "whole-cycle statistics")
    issues = []
    for i in sorted(doc["issues"], key=lambda d: (d.get("start_s") is None, d.get("start_s") or 0)):
        extra = []
        if i.get("size_counts") is not None:
            extra.append(f"{i['size_counts']:+.0f} counts")
        if i.get("delay_s") is not None:
            extra.append(f"delay {i['delay_s'] * 1e3:.4g} ms")
        times = {k: _time(i.get(k), rate_hz) for k in ("start_s", "end_s")}
        issues.append({**i, **times, "detail": "; ".join(extra)})
    page.issues(
        issues,
        columns=(("start_s", "start (s)"), ("end_s", "end (s)"), ("kind", "kind"),
                 ("channel", "channel"), ("samples", "samples"), ("action", "action")),
    )  # fmt: skip
    if doc["notes"]:
        page.heading("Notes")
        for note in doc["notes"]:
            page.paragraph(note)
    return page.write(path)


def __dir__() -> list[str]:
    """The public names only (``dir()`` of the module): its ``__all__``."""
    return sorted(__all__)
