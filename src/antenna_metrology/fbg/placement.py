"""Sensor placement (Zhao et al. Sec. 2.3): conditioning of the strain map, and a search.

The strain-to-parameter map of a leg (``LegModel.sensor_matrix``) must have
full rank 6; with all sensors parallel to the axis (every beta equal to 0)
torsion is invisible and the map is singular, the paper's own example. The
figure of merit is the condition number of the map with unit-norm columns
(scale-free: the six parameters have different units), and its smallest
singular value. :func:`propose` searches a discrete set of (station, theta,
beta) for the layout with the smallest condition number, by coordinate descent
started from the given layout.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, replace

import numpy as np

from .model import LegModel

__all__ = ["PlacementReport", "propose", "report"]


@dataclass(frozen=True)
class PlacementReport:
    leg: str
    condition: float
    smallest_singular_value: float
    singular: bool
    layout: list[tuple[float, float, float]]  # (x_frac, theta_deg, beta_deg)


def _metrics(leg: LegModel) -> tuple[float, float]:
    m = leg.sensor_matrix()
    norms = np.linalg.norm(m, axis=0)
    if m.shape[0] < 6 or np.any(norms == 0):
        return np.inf, 0.0
    sv = np.linalg.svd(m / norms, compute_uv=False)
    return (float(sv[0] / sv[-1]) if sv[-1] > 1e-14 * sv[0] else np.inf), float(sv[-1])


def report(leg: LegModel) -> PlacementReport:
    """Conditioning of a leg's layout; ``singular`` when it cannot give all six parameters."""
    cond, smin = _metrics(leg)
    layout = [
        (float(x / leg.leg.length_mm), float(t), float(b))
        for x, t, b in zip(leg.x_mm, leg.theta_deg, leg.beta_deg, strict=True)
    ]
    return PlacementReport(leg.name, cond, smin, not np.isfinite(cond) or cond > 1e8, layout)


def propose(
    leg: LegModel,
    *,
    stations: tuple[float, ...] = (0.2, 0.8),
    thetas_deg: tuple[float, ...] = tuple(range(-165, 181, 15)),
    betas_deg: tuple[float, ...] = (0.0, 30.0, 45.0, 60.0, -30.0, -45.0, -60.0),
    rounds: int = 4,
) -> PlacementReport:
    """Coordinate-descent search for the best-conditioned layout of the same sensor count."""
    best = replace(leg, _ops={})
    best_cond, _ = _metrics(best)
    options = list(itertools.product(stations, thetas_deg, betas_deg))
    for _ in range(rounds):
        improved = False
        for i in range(len(best.x_mm)):
            for xf, th, be in options:
                x, t, b = best.x_mm.copy(), best.theta_deg.copy(), best.beta_deg.copy()
                x[i], t[i], b[i] = xf * leg.leg.length_mm, th, be
                cand = replace(best, x_mm=x, theta_deg=t, beta_deg=b, _ops={})
                c, _ = _metrics(cand)
                if c < best_cond * (1 - 1e-9):
                    best, best_cond, improved = cand, c, True
        if not improved:
            break
    return report(best)
