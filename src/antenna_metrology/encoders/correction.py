"""The elevation correction: error against elevation and direction, as a table and
as a smooth model, exported in pointing-model vocabulary where it fits.

The direction-averaged part of the error ``e(E) = a0 + a1 cos E + b1 sin E``
is the form of the TPOINT elevation terms ``IE`` (index), ``ECEC`` and ``ECES``
(elevation centring, cos and sin). Their sign convention is that of the
correction applied as ``el_encoder = el - IE - ECEC cos(el) - ECES sin(el)``
(TPOINT, as implemented e.g. for the ATA): here the encoder C is the one the
control system reads and the scale D the truth, ``C = D - e``, so
``el_encoder = el - e`` and ``IE = a0``, ``ECEC = a1``, ``ECES = b1`` in arcsec
(before issue 10 the signs were flipped: applying the file's own formula doubled
the error; :attr:`CorrectionModel.round_trip_rms_arcsec` now checks it on the
log). The three come with standard errors and their correlation matrix from the
fit's residuals and design matrix: over the 5-90 deg arc of the seed ``1`` and
``cos E`` are nearly collinear, and the model says so (``warnings``). What these
terms do not hold (the direction-dependent part: hysteresis; higher harmonics)
goes in the table.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError, ShapeError
from ..results import Result

if TYPE_CHECKING:
    from .analysis import Analysis

__all__ = ["CorrectionModel", "fit_correction", "fit_correction_arrays"]


def _design(el_deg: NDArray, harmonics: int) -> NDArray:
    e = np.deg2rad(el_deg)
    cols = [np.ones_like(e)]
    for k in range(1, harmonics + 1):
        cols += [np.cos(k * e), np.sin(k * e)]
    return np.column_stack(cols)


#: largest condition number of the harmonic design (columns normalised) a fit accepts:
#: beyond it the coefficients cancel each other (tens of degrees and more on the seed's
#: 5-90 deg arc at 5 harmonics, condition 1.3e7) and mean nothing on their own
MAX_DESIGN_CONDITION = 1e6


def _design_condition(el_deg: NDArray, harmonics: int) -> float:
    a = _design(el_deg, harmonics)
    return float(np.linalg.cond(a / np.linalg.norm(a, axis=0)))


def _check_harmonics(el_deg: NDArray, harmonics: int) -> None:
    """InputError when the arc does not support ``harmonics`` (names the limit)."""
    el = el_deg[:: max(1, el_deg.size // 4000)]  # the condition needs no more samples
    if _design_condition(el, harmonics) <= MAX_DESIGN_CONDITION:
        return
    k = 0
    while k + 1 < harmonics and _design_condition(el, k + 1) <= MAX_DESIGN_CONDITION:
        k += 1
    raise InputError(
        f"correction fit: the arc {float(el.min()):.0f}-{float(el.max()):.0f} deg supports at "
        f"most {k} harmonics (design condition number <= {MAX_DESIGN_CONDITION:g}), "
        f"got harmonics={harmonics}"
    )


@dataclass
class CorrectionModel(Result):
    """Fitted correction of one error (Xu et al. Sec. 4; TPOINT ``IE``, ``ECEC``, ``ECES``).

    Attributes
    ----------
    error : str
        Which error (``bearing``: the shaft encoder C the control system reads).
    bin_deg : float
        Table bin width (deg).
    elevation_deg : list of float, length m
        Table bin centres (deg).
    table_deg : dict of str -> list of float, length m
        ``up`` and ``down``: mean error per bin (deg), empty bins interpolated.
    harmonics : int
        ``K`` of the harmonic model ``a0 + sum_k a_k cos kE + b_k sin kE``.
    coefficients_deg : dict of str -> list of float, length 2 K + 1
        ``up`` and ``down``: ``[a0, a1, b1, ..., aK, bK]`` (deg).
    tpoint_arcsec : dict of str -> float
        ``IE``, ``ECEC``, ``ECES`` (arcsec) of the direction-averaged first harmonic,
        applied as ``el_encoder = el - IE - ECEC cos(el) - ECES sin(el)``.
    residual_rms_deg : dict of str -> float
        RMS (deg) before (``uncorrected_<dir>``) and after the harmonic model
        (``harmonic_<dir>``), the table (``table_<dir>``) and the TPOINT terms
        (``tpoint_terms_both``).
    tpoint_sigma_arcsec : dict of str -> float
        Standard errors of ``IE``, ``ECEC``, ``ECES`` (arcsec): ``s^2 (A^T A)^-1``
        with ``s`` the fit's residual RMS and ``A`` its design matrix
        ``[1, cos E, sin E]`` (white residuals assumed; the residual is mostly the
        direction-dependent part, so read these as a lower bound).
    tpoint_correlation : list of list of float, shape (3, 3)
        Their correlation matrix, rows and columns in the order ``IE, ECEC, ECES``.
    round_trip_rms_arcsec : dict of str -> float
        The exported formula applied to the log itself: RMS of ``C - D``
        (``uncorrected``) and of ``C - (D - IE - ECEC cos D - ECES sin D)``
        (``tpoint_applied``), arcsec; the second must be the smaller.
    warnings : list of str
        E.g. terms the arc does not separate (|correlation| > 0.95).
    """

    error: str
    bin_deg: float
    elevation_deg: list[float]
    table_deg: dict[str, list[float]]
    harmonics: int
    coefficients_deg: dict[str, list[float]]
    tpoint_arcsec: dict[str, float]
    residual_rms_deg: dict[str, float] = field(default_factory=dict)
    tpoint_sigma_arcsec: dict[str, float] = field(default_factory=dict)
    tpoint_correlation: list[list[float]] = field(default_factory=list)
    round_trip_rms_arcsec: dict[str, float] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    def predict_deg(
        self, el_deg: ArrayLike, going_up: ArrayLike, kind: str = "harmonic"
    ) -> NDArray[np.float64]:
        """The modelled error (deg) at elevations ``el_deg`` (deg), shape (n,).

        Parameters
        ----------
        el_deg : array_like, shape (n,)
        going_up : array_like of bool, shape (n,)
            Direction of the motion per sample.
        kind : {"harmonic", "table"}
            The harmonic fit or the binned table.

        Returns
        -------
        ndarray, shape (n,)
            The modelled error (deg) to subtract from the encoder's reading.
        """
        el = np.asarray(el_deg, dtype=float)
        up = np.asarray(going_up, dtype=bool)
        if kind not in ("harmonic", "table"):
            raise InputError(f"kind: expected 'harmonic' or 'table', got {kind!r}")
        if kind == "table":
            grid = np.asarray(self.elevation_deg)
            out = np.where(
                up,
                np.interp(el, grid, np.asarray(self.table_deg["up"])),
                np.interp(el, grid, np.asarray(self.table_deg["down"])),
            )
            return out
        a = _design(el, self.harmonics)
        return np.where(
            up,
            a @ np.asarray(self.coefficients_deg["up"]),
            a @ np.asarray(self.coefficients_deg["down"]),
        )

    def as_dict(self) -> dict[str, Any]:
        """The TOML/JSON form written by ``antmet encoders model`` (``table`` nested),
        with a ``labels`` table saying what each array is and its unit."""
        terms = ["a0"] + [f"{ab}{k}" for k in range(1, self.harmonics + 1) for ab in "ab"]
        return {
            "error": self.error,
            "harmonics": self.harmonics,
            "tpoint_arcsec": self.tpoint_arcsec,
            "tpoint_sigma_arcsec": self.tpoint_sigma_arcsec,
            "tpoint_terms": ["IE", "ECEC", "ECES"],
            "tpoint_correlation": self.tpoint_correlation,
            "round_trip_rms_arcsec": self.round_trip_rms_arcsec,
            "warnings": list(self.warnings),
            "coefficient_terms": terms,
            "coefficients_deg": self.coefficients_deg,
            "residual_rms_deg": self.residual_rms_deg,
            "table": {
                "bin_deg": self.bin_deg,
                "elevation_deg": self.elevation_deg,
                "up_deg": self.table_deg["up"],
                "down_deg": self.table_deg["down"],
            },
            "labels": {
                "error": f"{self.error} = D - X (deg): the scale D minus the encoder X; "
                "the encoder reads el - error",
                "tpoint_arcsec": "IE, ECEC, ECES (arcsec): el_encoder = el - IE - "
                "ECEC cos(el) - ECES sin(el), el the true elevation (deg)",
                "tpoint_sigma_arcsec": "one-sigma standard errors of IE, ECEC, ECES "
                "(arcsec), from the fit's residuals and design matrix",
                "tpoint_correlation": "3 x 3 correlation matrix, rows and columns in "
                "the order of tpoint_terms",
                "round_trip_rms_arcsec": "RMS of C - D (uncorrected) and of C minus the "
                "formula above applied to D (tpoint_applied), on the fitted log (arcsec)",
                "coefficients_deg": "per direction (up, down), the coefficients named in "
                "coefficient_terms of error(E) = a0 + sum_k ak cos(kE) + bk sin(kE) (deg)",
                "table.elevation_deg": "bin centres, true elevation (deg)",
                "table.up_deg": "mean error per bin while pitching up (deg)",
                "table.down_deg": "mean error per bin while pitching down (deg)",
                "residual_rms_deg": "RMS of the error before and after each model (deg)",
            },
        }


def fit_correction(
    analysis: Analysis, error: str = "bearing", *, harmonics: int = 3, bin_deg: float = 1.0
) -> CorrectionModel:
    """Fit the table and the harmonic model of one error of an analysed log.

    Parameters
    ----------
    analysis : Analysis
        From :func:`analyze_log`.
    error : str
        ``bearing`` (default: D - C, the shaft encoder the control system reads),
        ``backlash`` or ``motor_b``.
    harmonics : int
        Harmonics of the model, ``K >= 1``.
    bin_deg : float
        Table bin width (deg).

    Returns
    -------
    CorrectionModel

    Raises
    ------
    InputError
        The analysis has no such error (its channel is not in the log), or the arc
        does not support ``harmonics`` (:data:`MAX_DESIGN_CONDITION`: 4 on 5-90 deg).
    """
    return fit_correction_arrays(
        analysis.elevation_deg,
        analysis.error(error),
        analysis.segment,
        error=error,
        harmonics=harmonics,
        bin_deg=bin_deg,
    )


def fit_correction_arrays(
    el_deg: ArrayLike,
    err_deg: ArrayLike,
    segment: ArrayLike,
    *,
    error: str = "bearing",
    harmonics: int = 3,
    bin_deg: float = 1.0,
) -> CorrectionModel:
    """:func:`fit_correction` on plain arrays.

    Parameters
    ----------
    el_deg : array_like, shape (n,)
        Elevation (deg).
    err_deg : array_like, shape (n,)
        The error (deg; NaN excluded).
    segment : array_like of int, shape (n,)
        +1 pitch-up, -1 pitch-down, 0 pause (pauses are not used).
    error : str
        Its name, carried into the model.
    harmonics : int
    bin_deg : float

    Returns
    -------
    CorrectionModel

    Raises
    ------
    InputError
        Too few samples, or more harmonics than the arc supports (the design's
        condition number above :data:`MAX_DESIGN_CONDITION`; the message gives the limit).
    """
    el = np.asarray(el_deg, dtype=float)
    e = np.asarray(err_deg, dtype=float)
    seg = np.asarray(segment)
    if el.ndim != 1 or e.shape != el.shape or seg.shape != el.shape:
        raise ShapeError(
            f"el_deg, err_deg, segment: expected equal shapes (n,), got {el.shape}, "
            f"{e.shape}, {seg.shape}"
        )
    if harmonics < 1:
        raise InputError(f"harmonics: expected at least 1, got {harmonics}")
    ok = np.isfinite(el) & np.isfinite(e) & (seg != 0)
    for sgn, label in ((1, "pitch-up"), (-1, "pitch-down")):
        if int((ok & (seg == sgn)).sum()) < 2 * harmonics + 1:
            raise InputError(
                f"correction fit: too few good {label} samples for {harmonics} harmonics"
            )
    _check_harmonics(el[ok], harmonics)
    lo, hi = np.floor(el[ok].min()), np.ceil(el[ok].max())
    edges = np.arange(lo, hi + bin_deg, bin_deg)
    centre = 0.5 * (edges[1:] + edges[:-1])
    idx = np.clip(np.digitize(el, edges) - 1, 0, centre.size - 1)
    table, coefs, resid = {}, {}, {}
    for label, sgn in (("up", 1), ("down", -1)):
        sel = ok & (seg == sgn)
        s = np.bincount(idx[sel], e[sel], minlength=centre.size)
        n = np.bincount(idx[sel], minlength=centre.size)
        with np.errstate(invalid="ignore", divide="ignore"):
            tab = np.where(n > 0, s / n, np.nan)
        # empty bins: interpolate from neighbours so the table has no holes
        good = np.isfinite(tab)
        if good.any():
            tab = np.interp(centre, centre[good], tab[good])
        table[label] = tab.tolist()
        a = _design(el[sel], harmonics)
        c, *_ = np.linalg.lstsq(a, e[sel], rcond=None)
        coefs[label] = c.tolist()
        resid[f"harmonic_{label}"] = float(np.sqrt(np.mean((e[sel] - a @ c) ** 2)))
        resid[f"table_{label}"] = float(
            np.sqrt(np.mean((e[sel] - np.interp(el[sel], centre, tab)) ** 2))
        )
        resid[f"uncorrected_{label}"] = float(np.sqrt(np.mean(e[sel] ** 2)))
    a1 = _design(el[ok], 1)
    c1, *_ = np.linalg.lstsq(a1, e[ok], rcond=None)
    # C = D - e and el_encoder = el - IE - ECEC cos - ECES sin: IE, ECEC, ECES = +c1
    names = ("IE", "ECEC", "ECES")
    tp = {k: float(c1[i] * 3600) for i, k in enumerate(names)}
    r1 = e[ok] - a1 @ c1
    resid["tpoint_terms_both"] = float(np.sqrt(np.mean(r1**2)))
    dof = max(int(ok.sum()) - 3, 1)
    cov = float(r1 @ r1) / dof * np.linalg.inv(a1.T @ a1) * 3600.0**2
    sig = np.sqrt(np.diag(cov))
    corr = cov / np.outer(sig, sig)
    warnings = []
    for i, j in ((0, 1), (0, 2), (1, 2)):
        if abs(corr[i, j]) > 0.95:
            lo, hi = float(el[ok].min()), float(el[ok].max())
            warnings.append(
                f"the arc {lo:.0f}-{hi:.0f} deg does not separate {names[i]} and {names[j]} "
                f"(correlation {corr[i, j]:+.3f}): only their combination is determined"
            )
    # the round trip: the exported formula applied to the log (el = D, C = D - e)
    d_el = el[ok]
    c_enc = d_el - e[ok]
    rad = np.deg2rad(d_el)
    pred = d_el - (tp["IE"] + tp["ECEC"] * np.cos(rad) + tp["ECES"] * np.sin(rad)) / 3600.0
    round_trip = {
        "uncorrected": float(np.sqrt(np.mean((c_enc - d_el) ** 2)) * 3600),
        "tpoint_applied": float(np.sqrt(np.mean((c_enc - pred) ** 2)) * 3600),
    }
    return CorrectionModel(
        error,
        bin_deg,
        centre.tolist(),
        table,
        harmonics,
        coefs,
        tp,
        resid,
        {k: float(sig[i]) for i, k in enumerate(names)},
        corr.tolist(),
        round_trip,
        warnings,
    )
