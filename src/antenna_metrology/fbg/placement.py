"""Sensor placement (Zhao et al. Sec. 2.3): conditioning of the strain map, and a search.

The strain-to-parameter map of a leg (``LegModel.sensor_matrix``, Eq. 8 with
Eq. 12) must have full rank 6; with all sensors parallel to the axis (every beta
equal to 0) torsion is invisible and the map is singular, the paper's own
example. The figure of merit is the condition number of the map with unit-norm
columns (scale-free: the six parameters have different units), and its smallest
singular value. :func:`propose` searches a discrete set of (station, theta,
beta) for the layout with the smallest condition number, by coordinate descent
started from the given layout.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import InputError
from ..results import Result
from .model import LegModel, PlatformModel

__all__ = [
    "ALIKE_COS",
    "PARAMETER_NAMES",
    "SINGULAR_CONDITION",
    "LegPlacement",
    "PlacementReport",
    "PlacementSummary",
    "identifiability",
    "placement",
    "propose",
    "redundancy_warnings",
    "report",
    "residual_alikeness",
]

#: A layout whose condition number exceeds this is reported ``singular``.
SINGULAR_CONDITION = 1e8


@dataclass(frozen=True)
class PlacementReport(Result):
    """Conditioning of one leg's layout.

    Attributes
    ----------
    leg : str
    condition : float
        Condition number of the unit-column strain map (inf when singular).
    smallest_singular_value : float
        Its smallest singular value (0 when singular).
    singular : bool
        ``condition`` not finite or above :data:`SINGULAR_CONDITION`.
    layout : list of tuple
        ``(x_frac, theta_deg, beta_deg)`` per sensor.
    sensor_names : tuple of str
        The gratings of ``layout``, in its order (a proposal's added ones are
        ``<leg>-new1``, ...).
    """

    leg: str
    condition: float
    smallest_singular_value: float
    singular: bool
    layout: list[tuple[float, float, float]]
    sensor_names: tuple[str, ...] = ()


def _metrics(leg: LegModel) -> tuple[float, float]:
    m = leg.sensor_matrix()
    norms = np.linalg.norm(m, axis=0)
    if m.shape[0] < 6 or np.any(norms == 0):
        return np.inf, 0.0
    sv = np.linalg.svd(m / norms, compute_uv=False)
    return (float(sv[0] / sv[-1]) if sv[-1] > 1e-14 * sv[0] else np.inf), float(sv[-1])


def report(leg: LegModel) -> PlacementReport:
    """Conditioning of a leg's layout (Sec. 2.3).

    Parameters
    ----------
    leg : LegModel

    Returns
    -------
    PlacementReport
        ``singular`` when the layout cannot give all six parameters.
    """
    cond, smin = _metrics(leg)
    layout = [
        (float(x / leg.length_mm), float(t), float(b))
        for x, t, b in zip(leg.x_mm, leg.theta_deg, leg.beta_deg, strict=True)
    ]
    return PlacementReport(
        leg.name,
        cond,
        smin,
        not np.isfinite(cond) or cond > SINGULAR_CONDITION,
        layout,
        tuple(leg.sensor_names),
    )


def propose(
    leg: LegModel,
    *,
    stations: tuple[float, ...] = (0.2, 0.8),
    thetas_deg: tuple[float, ...] = tuple(range(-165, 181, 15)),
    betas_deg: tuple[float, ...] = (0.0, 30.0, 45.0, 60.0, -30.0, -45.0, -60.0),
    rounds: int = 4,
    add_redundant: int = 0,
) -> PlacementReport:
    """Coordinate-descent search for the best-conditioned layout, optionally with more gratings.

    Each round tries, sensor by sensor, every option of
    ``stations x thetas_deg x betas_deg`` and keeps any move that lowers the
    condition number, until a round improves nothing or ``rounds`` are done.
    The result is never worse than the start and, when the search stopped
    before ``rounds``, a local optimum against single-sensor moves.

    Parameters
    ----------
    leg : LegModel
        The starting layout.
    stations : tuple of float
        Candidate positions as fractions of the leg length.
    thetas_deg, betas_deg : tuple of float
        Candidate angles around the leg and to its axis (deg).
    rounds : int
    add_redundant : int
        Gratings to add after the search, one at a time, each at the option that
        makes the largest leverage of the layout smallest (every grating's fault
        then shows in the fit residual: detectable), ties broken by condition.
        Two or more make a faulty grating identifiable by leave-one-out.

    Returns
    -------
    PlacementReport
        Of the proposed layout.
    """
    if add_redundant < 0:
        raise InputError(f"add_redundant: expected >= 0, got {add_redundant}")
    best = replace(leg, _ops={})
    best_cond, _ = _metrics(best)
    options = list(itertools.product(stations, thetas_deg, betas_deg))
    for _ in range(rounds):
        improved = False
        for i in range(len(best.x_mm)):
            for xf, th, be in options:
                x, t, b = best.x_mm.copy(), best.theta_deg.copy(), best.beta_deg.copy()
                x[i], t[i], b[i] = xf * leg.length_mm, th, be
                cand = replace(best, x_mm=x, theta_deg=t, beta_deg=b, _ops={})
                c, _ = _metrics(cand)
                if c < best_cond * (1 - 1e-9):
                    best, best_cond, improved = cand, c, True
        if not improved:
            break
    options = list(itertools.product(stations, thetas_deg, betas_deg))

    for n_add in range(add_redundant):
        scored = []
        for xf, th, be in options:
            cand = replace(
                best,
                sensor_names=(*best.sensor_names, f"{leg.name}-new{n_add + 1}"),
                x_mm=np.r_[best.x_mm, xf * leg.length_mm],
                theta_deg=np.r_[best.theta_deg, th],
                beta_deg=np.r_[best.beta_deg, be],
                _ops={},
            )
            s_m = cand.sensor_matrix()
            s_m = s_m / np.linalg.norm(s_m, axis=0)
            lev = float(np.diag(s_m @ np.linalg.pinv(s_m)).max())
            scored.append((round(lev, 9), cand.condition(), cand))
        scored.sort(key=lambda v: (v[0], v[1]))
        best = scored[0][2]
    return report(best)


@dataclass(frozen=True)
class LegPlacement(Result):
    """One leg's entry of :func:`placement`.

    Attributes
    ----------
    condition, smallest_singular_value, singular, layout
        As :class:`PlacementReport`.
    proposed : PlacementReport or None
        The :func:`propose` result, when asked for.
    redundancy : int
        Gratings beyond six (:meth:`LegModel.redundancy`): 0 means faults on
        this leg cannot be detected, 1 detected but not identified.
    alike : dict of str to tuple of (str, float)
        Per grating, the other explanation whose residual signature is most
        like its own and ``|cos|`` of the two (:func:`residual_alikeness`):
        another grating, or ``"temperature"`` (a common-mode strain, a wrong
        thermometer). Near 1 the fault cannot be identified: the leg becomes
        ``inconsistent`` (never a wrong grating excluded).
    uninformative : tuple of str
        Gratings whose strain depends on none of the six parameters
        (:func:`identifiability`): they measure nothing about the leg.
    unobservable : tuple of str
        With a singular layout, the parameters (``a1 (axial)`` ...) that make up the
        combination the gratings cannot see; empty otherwise.
    """

    condition: float
    smallest_singular_value: float
    singular: bool
    layout: list[tuple[float, float, float]]
    proposed: PlacementReport | None = None
    redundancy: int = 0
    alike: dict = field(default_factory=dict)
    uninformative: tuple[str, ...] = ()
    unobservable: tuple[str, ...] = ()

    @property
    def fault_note(self) -> str:
        """What the layout can say about a faulty grating (one line)."""
        if self.redundancy >= 2:
            alike = {g: v for g, v in self.alike.items() if v[1] > ALIKE_COS}
            if not alike:
                return (
                    f"{self.redundancy} redundant gratings: a faulty grating is detected "
                    "(chi2) and identified (leave-one-out)"
                )
            return (
                f"{self.redundancy} redundant gratings: a faulty grating is detected (chi2) "
                "and identified (leave-one-out) when its fault's noncentrality exceeds "
                "9 / (1 - cos^2), else the leg is refused (inconsistent); residuals alike: "
                + ", ".join(f"{g} like {o} (|cos| {c:.3f})" for g, (o, c) in alike.items())
            )
        if self.redundancy == 1:
            return "1 redundant grating: faults are detected but cannot be identified"
        return "no redundancy: faults on this leg cannot be detected"

    def as_dict(self) -> dict:
        """JSON-ready; ``proposed`` as ``{condition, layout}`` and left out when absent."""
        out = super().as_dict()
        out["fault_note"] = self.fault_note
        if self.proposed is None:
            out.pop("proposed")
        else:
            out["proposed"] = {
                "condition": out["proposed"]["condition"],
                "layout": out["proposed"]["layout"],
                "sensors": list(out["proposed"]["sensor_names"]),
            }

        return out


@dataclass(frozen=True)
class PlacementSummary(Result):
    """Every leg's placement report (what ``antmet fbg placement`` prints).

    Attributes
    ----------
    legs : dict of str to LegPlacement
    """

    legs: dict[str, LegPlacement]


def placement(
    model: PlatformModel, *, propose_layout: bool = False, add_redundant: int = 0
) -> PlacementSummary:
    """Conditioning of every leg's layout, optionally with a proposed layout each.

    Parameters
    ----------
    model : PlatformModel
    propose_layout : bool
        Run :func:`propose` on every leg.
    add_redundant : int
        Gratings :func:`propose` adds per leg.

    Returns
    -------
    PlacementSummary
    """
    legs = {}
    for leg in model.legs:
        rep = report(leg)
        uninformative, unobservable = identifiability(leg)
        legs[leg.name] = LegPlacement(
            rep.condition,
            rep.smallest_singular_value,
            rep.singular,
            rep.layout,
            propose(leg, add_redundant=add_redundant) if propose_layout else None,
            leg.redundancy(),
            residual_alikeness(leg),
            uninformative,
            unobservable,
        )
    return PlacementSummary(legs)


#: The end-load parameters of Eq. 11-12 by what they are (``T1(x)``: the section's
#: strains are ``e1 = a1``, ``e2 = a2 x + a4``, ``e3 = a3 x + a5``, ``e6 = a6``).
PARAMETER_NAMES = (
    "a1 (axial strain)",
    "a2 (bending about z: change along the leg)",
    "a3 (bending about y: change along the leg)",
    "a4 (bending about z at the base)",
    "a5 (bending about y at the base)",
    "a6 (torsion)",
)

#: A grating's row of the unit-column strain map below this (relative to the largest
#: row) carries no information; a null-space component above this names a parameter.
_NEGLIGIBLE = 1e-9


def identifiability(leg: LegModel) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """Which gratings measure nothing, and which parameters a singular layout cannot see.

    Parameters
    ----------
    leg : LegModel

    Returns
    -------
    uninformative : tuple of str
        Gratings whose row of the strain map (``LegModel.sensor_matrix``, columns
        scaled to unit norm) is zero to 1e-9 of the largest row: their strain
        carries no information about any of the six parameters.
    unobservable : tuple of str
        When the map has rank below 6 (or fewer than six gratings): the
        parameters of :data:`PARAMETER_NAMES` in its null space (the combinations
        no strain responds to); empty for a full-rank layout.
    """
    m = leg.sensor_matrix()
    norms = np.linalg.norm(m, axis=0)
    scaled = m / np.where(norms > 0, norms, 1.0)
    rows = np.linalg.norm(scaled, axis=1)
    top = float(rows.max()) if rows.size else 0.0
    uninformative = tuple(
        str(n) for n, r in zip(leg.sensor_names, rows, strict=True) if r <= _NEGLIGIBLE * top
    )
    if m.shape[0] == 0:
        return uninformative, PARAMETER_NAMES
    _, sv, vt = np.linalg.svd(scaled, full_matrices=True)
    rank = int(np.sum(sv > 1e-10 * sv[0])) if sv.size and sv[0] > 0 else 0
    if rank >= 6:
        return uninformative, ()
    null = np.abs(vt[rank:])  # rows spanning the null space, unit norm
    seen = null.max(axis=0) > 1e-6
    return uninformative, tuple(n for n, s in zip(PARAMETER_NAMES, seen, strict=True) if s)


#: Above this ``|cos|`` of two residual signatures a grating's fault is reported
#: as not identifiable (a 20 pm fault would need a noncentrality of 9 / (1 - cos^2)).
ALIKE_COS = 0.95


def residual_alikeness(leg: LegModel) -> dict[str, tuple[str, float]]:
    """Per grating, the explanation whose residual signature is most like its own.

    The residual a fault of grating i leaves is ``P e_i`` (``P`` the projector
    off the strain model's span, geometry only, unweighted); a wrong
    thermometer leaves ``P 1`` (the same apparent strain on every grating).
    Leave-one-out tells two candidates apart only if the fault's noncentrality
    times ``1 - cos^2`` exceeds the identification margin (9).

    Parameters
    ----------
    leg : LegModel

    Returns
    -------
    dict of str to tuple of (str, float)
        ``{grating: (most alike grating or "temperature", |cos|)}``; empty
        without redundancy.
    """
    if leg.redundancy() == 0:
        return {}
    s_m = leg.sensor_matrix()
    proj = np.eye(s_m.shape[0]) - s_m @ np.linalg.pinv(s_m)
    cand = np.hstack([proj, proj @ np.ones((s_m.shape[0], 1))])
    norms = np.linalg.norm(cand, axis=0)
    names = [*leg.sensor_names, "temperature"]
    out = {}
    for i, g in enumerate(leg.sensor_names):
        if norms[i] < 1e-12:
            out[g] = ("(no residual)", 1.0)
            continue
        cos = np.abs(cand[:, i] @ cand) / np.maximum(norms[i] * norms, 1e-300)
        cos[i] = -1.0
        k = int(np.argmax(cos))
        out[g] = (names[k], round(float(cos[k]), 4))
    return out


def redundancy_warnings(model: PlatformModel) -> list[str]:
    """One line per leg whose gratings cannot reveal a faulty one (for ``config check``).

    Parameters
    ----------
    model : PlatformModel

    Returns
    -------
    list of str
        ``"leg1: 6 gratings, no redundancy: faults on this leg cannot be detected"``
        (or "... detected but cannot be identified" with one spare); empty when
        every leg has at least two gratings beyond six.
    """
    out = []
    for leg in model.legs:
        red = leg.redundancy()
        if red >= 2:
            continue
        what = (
            "no redundancy: faults on this leg cannot be detected"
            if red == 0
            else "1 redundant grating: faults are detected but cannot be identified"
        )
        out.append(f"{leg.name}: {len(leg.sensor_names)} gratings, {what}")
    return out
