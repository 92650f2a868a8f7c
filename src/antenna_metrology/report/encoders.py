"""HTML report of an encoder analysis: the plots an engineer looks at."""

from __future__ import annotations

import base64
import html
import io
import json
from pathlib import Path

import numpy as np

from .hexapod import _pyplot


def _png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def write_report(analysis, path: str | Path, title: str = "Elevation mechanism errors") -> Path:
    """Errors against time and elevation (hysteresis loops), statistics bars, issues."""
    plt = _pyplot()
    imgs = []
    names = list(analysis.errors_deg)
    fig, ax = plt.subplots(figsize=(9, 3.5))
    for n in names:
        ax.plot(analysis.t_s, analysis.errors_deg[n], label=n, lw=0.8)
    ax.set_xlabel("t_s")
    ax.set_ylabel("error (deg)")
    ax.legend()
    ax.set_title("errors against time")
    fig.tight_layout()
    imgs.append(_png(fig))
    plt.close(fig)
    fig, axes = plt.subplots(
        1, max(len(names), 1), figsize=(4 * max(len(names), 1), 3.5), squeeze=False
    )
    for ax, n in zip(axes[0], names, strict=False):
        for sgn, label, c in ((1, "pitch-up", "tab:red"), (-1, "pitch-down", "tab:blue")):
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
    fig.tight_layout()
    imgs.append(_png(fig))
    plt.close(fig)
    st = analysis.statistics()
    fig, ax = plt.subplots(figsize=(8, 3.5))
    width = 0.25
    x = np.arange(len(names))
    for k, (key, c) in enumerate(
        (("mean_deg", "tab:green"), ("std_deg", "tab:orange"), ("max_deg", "tab:purple"))
    ):
        vals = [st[n]["cycle"][key] or 0.0 for n in names]
        ax.bar(x + (k - 1) * width, vals, width, label=key, color=c)
    ax.set_xticks(x, names)
    ax.set_ylabel("deg (whole cycles)")
    ax.legend()
    ax.set_title("statistics")
    fig.tight_layout()
    imgs.append(_png(fig))
    plt.close(fig)
    body = "".join(f'<p><img src="data:image/png;base64,{i}"></p>' for i in imgs)
    doc = analysis.as_dict()
    rows = "".join(
        f"<tr><td>{html.escape(n)}</td><td>{k}</td><td>{v['mean_deg']}</td>"
        f"<td>{v['std_deg']}</td><td>{v['max_deg']}</td><td>{v['samples']}</td></tr>"
        for n in names
        for k, v in ((k, st[n][k]) for k in ("up", "down", "cycle"))
    )
    issues = html.escape(json.dumps(doc["issues"], indent=1))
    text = (
        f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}"
        f"</title></head><body><h1>{html.escape(title)}</h1>"
        f"<p>{doc['samples']} samples, {doc['excluded_samples']} excluded.</p>"
        "<table border=1 cellpadding=3><tr><th>error</th><th>segment</th><th>mean_deg</th>"
        f"<th>std_deg</th><th>max_deg</th><th>samples</th></tr>{rows}</table>{body}"
        f"<h2>Data issues</h2><pre>{issues}</pre></body></html>"
    )
    p = Path(path)
    p.write_text(text, encoding="utf-8")
    return p
