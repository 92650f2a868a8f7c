"""Hexapod workspace plot."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError


def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # pragma: no cover - depends on the environment
        raise InputError("plots need matplotlib: pip install 'antenna-metrology[report]'") from None
    return plt


def plot_workspace(hexapod, ranges: dict, path: str | Path, n: int = 121) -> Path:
    """Bars of each DOF's range and the x-y reachable region at nominal z and angles."""
    plt = _pyplot()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.5))
    names = list(ranges)
    for i, k in enumerate(names):
        lo, hi = ranges[k]
        ax1.barh(i, hi - lo, left=lo, color="tab:blue" if k.endswith("_mm") else "tab:orange")
    ax1.set_yticks(range(len(names)), names)
    ax1.set_xlabel("reachable range (mm or deg), each DOF alone")
    ax1.axvline(0, color="k", lw=0.5)
    lim = (
        max(
            abs(ranges["x_mm"][0]),
            abs(ranges["x_mm"][1]),
            abs(ranges["y_mm"][0]),
            abs(ranges["y_mm"][1]),
        )
        * 1.3
    )
    g = np.linspace(-lim, lim, n)
    xx, yy = np.meshgrid(g, g)
    d = np.zeros((n * n, 6))
    d[:, 0], d[:, 1] = xx.ravel(), yy.ravel()
    ok = hexapod.check(hexapod.pose_from_displacement(d)).ok.reshape(n, n)
    ax2.contourf(xx, yy, ok.astype(float), levels=[0.5, 1.5], colors=["tab:green"], alpha=0.5)
    ax2.set_xlabel("x_mm")
    ax2.set_ylabel("y_mm")
    ax2.set_title("reachable x-y (z, angles nominal)")
    ax2.set_aspect("equal")
    fig.tight_layout()
    p = Path(path)
    fig.savefig(p, dpi=100)
    plt.close(fig)
    return p
