"""Pointing and gain budgets: a chain's output and covariance -> arcsec and per cent.

The pieces are generic (no chain, no twin): :func:`subreflector_contribution` turns a
batch of subreflector (and feed) displacements with their covariance into beam offsets,
gain loss and one-sigma; :func:`axis_contribution` does the same for an elevation-axis
error; :class:`PointingBudget` adds contributions per elevation. The twin's budget that
feeds them from the chains is :func:`antenna_metrology.twin.pointing_budget.pointing_budget`.

Propagation (docs/pointing.md): the pointing one-sigma is first order, ``S J C J^T S^T``
with ``S`` the ray trace's sensitivity (:meth:`DualReflector.ray_trace_sensitivity`),
``J`` the Jacobian from the chain's output to the subreflector displacement and ``C`` the
chain's covariance. The gain loss is second order in the displacement (zero slope at
zero), so its one-sigma is the spread over draws from ``C`` of the exact aperture sum on
the linearised path map (:meth:`DualReflector.residual_path_matrix`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import units
from ..errors import InputError, ShapeError
from ..results import Result
from .optics import DualReflector

__all__ = [
    "Contribution",
    "PointingBudget",
    "axis_contribution",
    "pointing_loss_pct",
    "repivot",
    "subreflector_contribution",
]


def pointing_loss_pct(offset_arcsec: ArrayLike, beamwidth_arcsec: float) -> NDArray[np.float64]:
    """Gain lost by a pointing offset on a Gaussian main beam, ``1 - exp(-4 ln2 (x / hpbw)^2)``.

    Parameters
    ----------
    offset_arcsec : array_like
        Radial pointing offset (arcsec).
    beamwidth_arcsec : float
        Half-power beam width (arcsec).

    Returns
    -------
    ndarray
        The loss (per cent).
    """
    x = np.asarray(offset_arcsec, dtype=float) / beamwidth_arcsec
    return 100.0 * (1.0 - np.exp(-4.0 * math.log(2.0) * x * x))


@dataclass
class Contribution(Result):
    """One term of a budget over A elevations.

    Attributes
    ----------
    name : str
        What it is, e.g. ``hexapod residual after fbg``.
    stage : {"before", "after", "both", "reference"}
        Before or after the correction (``both``: a term no correction removes;
        ``reference``: the twin's truth, no sigma).
    xel_arcsec, el_arcsec : ndarray, shape (A,)
        Beam offset (arcsec), cross-elevation and elevation; NaN where not measured.
    sigma_xel_arcsec, sigma_el_arcsec : ndarray, shape (A,)
        Their one-sigma from the chain's covariance (arcsec); NaN where none.
    gain_loss_pct : ndarray, shape (A,)
        Aperture-efficiency loss after re-pointing (per cent; 0 for an axis error).
    sigma_gain_loss_pct : ndarray, shape (A,)
        Its one-sigma (per cent).
    source : str
        Where the covariance comes from.
    direction_dependent : bool
        The value changes sign with the direction of motion (the elevation axis' half
        up-minus-down difference): a total adds it in the worse direction.
    """

    name: str
    stage: str
    xel_arcsec: NDArray[np.float64]
    el_arcsec: NDArray[np.float64]
    sigma_xel_arcsec: NDArray[np.float64]
    sigma_el_arcsec: NDArray[np.float64]
    gain_loss_pct: NDArray[np.float64]
    sigma_gain_loss_pct: NDArray[np.float64]
    source: str = ""
    direction_dependent: bool = False

    @property
    def radial_arcsec(self) -> NDArray[np.float64]:
        """``hypot(xel, el)`` (arcsec), shape (A,)."""
        return np.hypot(self.xel_arcsec, self.el_arcsec)

    @property
    def sigma_radial_arcsec(self) -> NDArray[np.float64]:
        """The 2-D one-sigma, ``hypot(sigma_xel, sigma_el)`` (arcsec), shape (A,)."""
        return np.hypot(self.sigma_xel_arcsec, self.sigma_el_arcsec)


def _cov(cov: ArrayLike | None, a: int, k: int, name: str) -> NDArray[np.float64] | None:
    if cov is None:
        return None
    c = np.asarray(cov, dtype=float)
    if c.shape == (k, k):
        c = np.broadcast_to(c, (a, k, k))
    if c.shape != (a, k, k):
        raise ShapeError(f"{name}: expected shape ({a}, {k}, {k}) or ({k}, {k}), got {c.shape}")
    return c


def subreflector_contribution(
    optics: DualReflector,
    name: str,
    stage: str,
    displacement: ArrayLike,
    covariance: ArrayLike | None = None,
    jacobian: ArrayLike | None = None,
    *,
    source: str = "",
    draws: int = 200,
    seed: int = 0,
    turns_about_z_mm: float | None = None,
) -> Contribution:
    """Pointing and gain loss of subreflector displacements, with propagated one-sigma.

    Parameters
    ----------
    optics : DualReflector
    name, stage : str
        Labels of the contribution (see :class:`Contribution`).
    displacement : array_like, shape (A, 6)
        Subreflector displacement per elevation (mm, deg; optics frame, about the pivot);
        NaN rows are "not measured".
    covariance : array_like, shape (A, k, k) or (k, k), optional
        Covariance of the chain's output (its units, e.g. mm and deg).
    jacobian : array_like, shape (A, 6, k) or (6, k), optional
        d(displacement) / d(chain output); the identity when omitted (k = 6).
    source : str
        Where the covariance comes from (carried into the result).
    draws : int
        Draws from the covariance for the gain loss' one-sigma.
    seed : int
        Seed of those draws.
    turns_about_z_mm : float, optional
        Height (optics frame, mm) of the point the displacement's rotation turns
        about, when it is not the optics' pivot (a chain's subreflector frame has its
        own origin): the displacement is re-expressed about the pivot first
        (:func:`repivot`), so the result does not depend on where either frame puts
        its origin. None: already about the pivot.

    Returns
    -------
    Contribution
    """
    d = np.asarray(displacement, dtype=float)
    if d.ndim != 2 or d.shape[1] != 6:
        raise ShapeError(f"displacement: expected shape (A, 6), got {d.shape}")
    a = d.shape[0]
    if turns_about_z_mm is not None and turns_about_z_mm != optics.pivot_z_mm:
        src_z, dst_z = float(turns_about_z_mm), optics.pivot_z_mm
        d0 = d
        d = repivot(d0, src_z, dst_z)
        if covariance is not None:  # the change of pivot's Jacobian, chained
            jc = _repivot_jacobian(d0, src_z, dst_z)
            jac0 = np.broadcast_to(np.eye(6), (a, 6, 6)) if jacobian is None else jacobian
            jac0 = np.asarray(jac0, dtype=float)
            if jac0.ndim == 2:
                jac0 = np.broadcast_to(jac0, (a, *jac0.shape))
            jacobian = np.einsum("aij,ajk->aik", jc, jac0)
    ok = np.all(np.isfinite(d), axis=1)
    eff = optics.effect(subreflector=np.where(ok[:, None], d, 0.0))
    nan = np.full(a, np.nan)
    xel = np.where(ok, eff.xel_arcsec, np.nan)
    el = np.where(ok, eff.el_arcsec, np.nan)
    loss = np.where(ok, eff.gain_loss_pct, np.nan)
    sx, sy, sg = nan.copy(), nan.copy(), nan.copy()
    if covariance is not None:
        if jacobian is None:
            k = 6
            jac = np.broadcast_to(np.eye(6), (a, 6, 6))
        else:
            jac = np.asarray(jacobian, dtype=float)
            k = jac.shape[-1]
            if jac.shape == (6, k):
                jac = np.broadcast_to(jac, (a, 6, k))
            if jac.shape != (a, 6, k):
                raise ShapeError(f"jacobian: expected shape ({a}, 6, k), got {jac.shape}")
        c = _cov(covariance, a, k, "covariance")
        cd = np.einsum("aik,akl,ajl->aij", jac, c, jac)  # covariance of the displacement
        s = optics.ray_trace_sensitivity().matrix[:, :6]
        cp = np.einsum("pi,aij,qj->apq", s, cd, s)
        sx = np.where(ok, np.sqrt(np.clip(cp[:, 0, 0], 0, None)), np.nan)
        sy = np.where(ok, np.sqrt(np.clip(cp[:, 1, 1], 0, None)), np.nan)
        sg = np.where(ok, _gain_sigma(optics, d, cd, draws, seed), np.nan)
    return Contribution(name, stage, xel, el, sx, sy, loss, sg, source)


def repivot(displacement: ArrayLike, from_z_mm: float, to_z_mm: float) -> NDArray:
    """A rigid displacement turning about ``(0, 0, from_z)`` re-expressed about ``(0, 0, to_z)``.

    A point ``x`` moves to ``A + R (x - A) + t``; about ``P`` the same motion is
    ``P + R (x - P) + t'`` with ``t' = t + (R - I)(P - A)`` and the same rotation.

    Parameters
    ----------
    displacement : array_like, shape (A, 6)
        ``x_mm, y_mm, z_mm, rx_deg, ry_deg, rz_deg`` (docs/conventions.md).
    from_z_mm, to_z_mm : float
        Heights of the two turning points on the optical axis (mm).

    Returns
    -------
    ndarray, shape (A, 6)
    """
    from ..frames import rotation_from_euler_deg

    d = np.asarray(displacement, dtype=float)
    ok = np.all(np.isfinite(d), axis=1)
    r = rotation_from_euler_deg(np.where(ok[:, None], d[:, 3:], 0.0))
    lever = np.array([0.0, 0.0, float(to_z_mm) - float(from_z_mm)])
    t = d[:, :3] + np.einsum("aij,j->ai", r - np.eye(3), lever)
    out = np.concatenate([t, d[:, 3:]], axis=1)
    out[~ok] = np.nan
    return out


def _repivot_jacobian(d: NDArray, from_z: float, to_z: float) -> NDArray:
    """d(repivot)/d(displacement) per row, by central differences (exact to 1e-9)."""
    a = d.shape[0]
    out = np.zeros((a, 6, 6))
    base = np.where(np.isfinite(d), d, 0.0)
    for j in range(6):
        h = 1e-4 if j < 3 else 1e-6  # mm; deg
        e = np.zeros(6)
        e[j] = h
        out[:, :, j] = (repivot(base + e, from_z, to_z) - repivot(base - e, from_z, to_z)) / (2 * h)
    return out


def _gain_sigma(optics: DualReflector, d: NDArray, cd: NDArray, draws: int, seed: int) -> NDArray:
    """One-sigma of the gain loss: draws from ``cd`` on the linearised residual path map."""
    p, w = optics.residual_path_matrix()  # (N, 9) mm per unit, (N,)
    p = p[:, :6]
    k = 2.0 * np.pi / optics.wavelength_mm
    rng = np.random.default_rng(seed)
    out = np.full(d.shape[0], np.nan)
    sw = w.sum()
    for i in range(d.shape[0]):
        if not np.all(np.isfinite(d[i])) or not np.all(np.isfinite(cd[i])):
            continue
        vals, vecs = np.linalg.eigh(0.5 * (cd[i] + cd[i].T))
        z = rng.standard_normal((draws, 6)) * np.sqrt(np.clip(vals, 0, None))
        x = d[i] + z @ vecs.T  # (draws, 6)
        path = x @ p.T  # (draws, N)
        amp = np.abs(np.exp(1j * k * path) @ w) / sw
        out[i] = float(np.std(100.0 * (1.0 - amp**2), ddof=1))
    return out


def axis_contribution(
    name: str,
    stage: str,
    error_arcsec: ArrayLike,
    sigma_arcsec: ArrayLike | None = None,
    *,
    source: str = "",
    direction_dependent: bool = False,
) -> Contribution:
    """An elevation-axis angle error as a pointing contribution (elevation only, 1:1).

    An axis that sits ``e`` above where its encoder says points the beam ``e`` higher.

    Parameters
    ----------
    name, stage : str
        Labels (see :class:`Contribution`).
    error_arcsec : array_like, shape (A,)
        True minus indicated elevation per elevation (arcsec).
    sigma_arcsec : array_like, shape (A,), optional
        Its one-sigma (arcsec).
    source : str
        Where the sigma comes from.
    direction_dependent : bool
        The error changes sign with the direction of motion (see :class:`Contribution`).

    Returns
    -------
    Contribution
    """
    e = np.asarray(error_arcsec, dtype=float)
    if e.ndim != 1:
        raise ShapeError(f"error_arcsec: expected shape (A,), got {e.shape}")
    s = np.full(e.shape, np.nan) if sigma_arcsec is None else np.asarray(sigma_arcsec, float)
    if s.shape != e.shape:
        raise ShapeError(f"sigma_arcsec: expected shape {e.shape}, got {s.shape}")
    zero = np.zeros_like(e)
    return Contribution(
        name,
        stage,
        zero,
        e,
        zero.copy(),
        s,
        zero.copy(),
        zero.copy(),
        source,
        direction_dependent=direction_dependent,
    )


@dataclass
class PointingBudget(Result):
    """Pointing and gain per elevation, contribution by contribution, before and after.

    Attributes
    ----------
    elevation_deg : ndarray, shape (A,)
        Elevation (deg).
    pitch_deg : ndarray, shape (A,)
        The twin's pitch (deg; ``90 - elevation``: the structure's reference is the zenith).
    contributions : list of Contribution
    totals : dict of str -> dict
        ``before`` / ``after``: the sum of the stage's contributions named in
        :attr:`total_terms` (arcsec; a direction-dependent one in the worse direction),
        radial, its 2-D one-sigma ``hypot(sigma_xel, sigma_el)`` (each the root sum of
        squares: independent chains), the gain loss (efficiencies multiplied), the
        pointing loss of the radial total (per cent), ``meets_requirement`` (radial plus
        its one-sigma within the requirement) and ``verdict`` per elevation (``yes``,
        ``not shown at one sigma``: the value meets it but not value + sigma, ``no``).
    total_terms : dict of str -> list of str
        Which contributions each total adds.
    requirement_arcsec : float
        The pointing requirement the totals are held against (arcsec).
    frequency_ghz, beamwidth_arcsec : float
        Of the gain figures.
    notes : list of str
    warnings : list of str
        Where the budget is evaluated outside what a chain's model covers.
    """

    elevation_deg: NDArray[np.float64]
    pitch_deg: NDArray[np.float64]
    contributions: list[Contribution]
    total_terms: dict[str, list[str]]
    requirement_arcsec: float
    frequency_ghz: float
    beamwidth_arcsec: float
    totals: dict[str, dict[str, Any]] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        names = {c.name for c in self.contributions}
        for stage, terms in self.total_terms.items():
            missing = [t for t in terms if t not in names]
            if missing:
                raise InputError(f"total {stage!r}: no contribution named {missing}")
            self.totals[stage] = self._total(terms)

    def contribution(self, name: str) -> Contribution:
        """The contribution of that name.

        Parameters
        ----------
        name : str

        Returns
        -------
        Contribution
        """
        for c in self.contributions:
            if c.name == name:
                return c
        raise InputError(f"no contribution {name!r} (have {[c.name for c in self.contributions]})")

    def _total(self, terms: list[str]) -> dict[str, Any]:
        cs = [self.contribution(t) for t in terms]
        fixed = [c for c in cs if not c.direction_dependent]
        xel = np.sum([c.xel_arcsec for c in fixed], axis=0)
        el = np.sum([c.el_arcsec for c in fixed], axis=0)
        for c in cs:  # a direction-dependent term in the worse of the two directions
            if c.direction_dependent:
                xel = xel + np.where(xel < 0, -1.0, 1.0) * np.abs(c.xel_arcsec)
                el = el + np.where(el < 0, -1.0, 1.0) * np.abs(c.el_arcsec)
        sx = np.sqrt(np.sum([np.nan_to_num(c.sigma_xel_arcsec) ** 2 for c in cs], axis=0))
        sy = np.sqrt(np.sum([np.nan_to_num(c.sigma_el_arcsec) ** 2 for c in cs], axis=0))
        radial = np.hypot(xel, el)
        # the 2-D one-sigma: the root of the summed variances of the two axes (the RMS
        # distance of the 2-D error distribution from its centre), not a projection on
        # the (noisy) direction of the estimate
        sr = np.hypot(sx, sy)
        upper = radial + sr
        req = self.requirement_arcsec
        verdict = np.where(
            upper <= req, "yes", np.where(radial <= req, "not shown at one sigma", "no")
        )
        # independent phase errors multiply their efficiencies
        gain = 100.0 * (1.0 - np.prod([1.0 - c.gain_loss_pct / 100.0 for c in cs], axis=0))
        return {
            "xel_arcsec": xel,
            "el_arcsec": el,
            "sigma_xel_arcsec": sx,
            "sigma_el_arcsec": sy,
            "radial_arcsec": radial,
            "sigma_radial_arcsec": sr,
            "gain_loss_pct": gain,
            "pointing_loss_pct": pointing_loss_pct(radial, self.beamwidth_arcsec),
            "meets_requirement": upper <= req,
            "verdict": [str(v) for v in verdict],
        }

    def rows(self) -> list[dict[str, Any]]:
        """One dictionary per (elevation, contribution or total): the table's rows.

        Returns
        -------
        list of dict
            ``elevation_deg, pitch_deg, stage, name, xel_arcsec, el_arcsec, sigma_...,
            gain_loss_pct, sigma_gain_loss_pct``.
        """
        out = []
        for i, e in enumerate(self.elevation_deg):
            for c in self.contributions:
                out.append(
                    {
                        "elevation_deg": float(e),
                        "pitch_deg": float(self.pitch_deg[i]),
                        "stage": c.stage,
                        "name": c.name,
                        "xel_arcsec": float(c.xel_arcsec[i]),
                        "el_arcsec": float(c.el_arcsec[i]),
                        "sigma_xel_arcsec": float(c.sigma_xel_arcsec[i]),
                        "sigma_el_arcsec": float(c.sigma_el_arcsec[i]),
                        "gain_loss_pct": float(c.gain_loss_pct[i]),
                        "sigma_gain_loss_pct": float(c.sigma_gain_loss_pct[i]),
                    }
                )
        return out

    def summary_lines(self) -> list[str]:
        """The totals against the requirement, one line per stage (for the demo).

        Returns
        -------
        list of str
        """

        def a(v: float) -> str:  # arcsec on the sky, through the one formatter
            return units.angle_deg(float(v) / 3600.0)

        lines = []
        for stage, t in self.totals.items():
            r = t["radial_arcsec"]
            i = int(np.nanargmax(r))
            ok = bool(np.all(r <= self.requirement_arcsec))
            # met with its uncertainty: the worst case plus its one-sigma is still within
            upper = r + t["sigma_radial_arcsec"]
            sure = bool(np.all(t["meets_requirement"]))
            j = int(np.nanargmax(upper))
            verdict = (
                "met"
                if sure
                else f"met by the estimate but not at one sigma ({a(upper[j])} at "
                f"elevation {self.elevation_deg[j]:.0f} deg)"
                if ok
                else "NOT met"
            )
            worst = units.angle_deg(r[i] / 3600.0, t["sigma_radial_arcsec"][i] / 3600.0)
            lines.append(
                f"pointing {stage} correction: worst {worst} at elevation "
                f"{self.elevation_deg[i]:.0f} deg, RMS over elevations "
                f"{a(np.sqrt(np.nanmean(r**2)))}; requirement "
                f"{self.requirement_arcsec:g} arcsec: {verdict}; "
                f"gain loss up to {units.number(np.nanmax(t['gain_loss_pct']))} % "
                f"(+ pointing {units.number(np.nanmax(t['pointing_loss_pct']))} %) "
                f"at {self.frequency_ghz:g} GHz"
            )
        return lines
