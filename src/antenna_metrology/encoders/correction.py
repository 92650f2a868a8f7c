"""The elevation correction: error against elevation and direction, as a table and
as a smooth model, exported in pointing-model vocabulary where it fits.

The direction-averaged part of the error ``e(E) = a0 + a1 cos E + b1 sin E``
is the form of the TPOINT elevation terms ``IE`` (index), ``ECEC`` and ``ECES``
(elevation centring, cos and sin). Their sign convention is that of the
correction applied as ``el_encoder = el - IE - ECEC cos(el) - ECES sin(el)``
(TPOINT, as implemented e.g. for the ATA): here the encoder C is the one the
control system reads and the scale D the truth, ``C = D - e``, so
``IE = -a0``, ``ECEC = -a1``, ``ECES = -b1`` in arcsec. What these terms do not
hold (the direction-dependent part: hysteresis; higher harmonics) goes in the
table.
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
    """

    error: str
    bin_deg: float
    elevation_deg: list[float]
    table_deg: dict[str, list[float]]
    harmonics: int
    coefficients_deg: dict[str, list[float]]
    tpoint_arcsec: dict[str, float]
    residual_rms_deg: dict[str, float] = field(default_factory=dict)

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
        """The TOML/JSON form written by ``antmet encoders model`` (``table`` nested)."""
        return {
            "error": self.error,
            "harmonics": self.harmonics,
            "tpoint_arcsec": self.tpoint_arcsec,
            "coefficients_deg": self.coefficients_deg,
            "residual_rms_deg": self.residual_rms_deg,
            "table": {
                "bin_deg": self.bin_deg,
                "elevation_deg": self.elevation_deg,
                "up_deg": self.table_deg["up"],
                "down_deg": self.table_deg["down"],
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
        The analysis has no such error (its channel is not in the log).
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
    tp = {"IE": float(-c1[0] * 3600), "ECEC": float(-c1[1] * 3600), "ECES": float(-c1[2] * 3600)}
    resid["tpoint_terms_both"] = float(np.sqrt(np.mean((e[ok] - a1 @ c1) ** 2)))
    return CorrectionModel(error, bin_deg, centre.tolist(), table, harmonics, coefs, tp, resid)
