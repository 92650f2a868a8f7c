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

__all__ = [
    "TPOINT_BLOCKS_PER_SEGMENT",
    "CorrectionAccumulator",
    "CorrectionModel",
    "fit_correction",
    "fit_correction_arrays",
    "tpoint_terms",
]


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
        Standard errors of ``IE``, ``ECEC``, ``ECES`` (arcsec), block-robust
        (:func:`tpoint_terms`: the residual is smooth, mostly the
        direction-dependent part; white residuals gave standard errors 65x too
        small, review 3).
    tpoint_correlation : list of list of float, shape (3, 3)
        Their correlation matrix (of the design ``(A^T A)^-1``: what the arc
        separates), rows and columns in the order ``IE, ECEC, ECES``.
    round_trip_rms_arcsec : dict of str -> float
        The exported formula applied to the log itself: RMS of ``C - D``
        (``uncorrected``) and of ``C - (D - IE - ECEC cos D - ECES sin D)``
        (``tpoint_applied``), arcsec; the second must be the smaller.
    warnings : list of str
        E.g. terms the arc does not separate (|correlation| > 0.95).
    reference_deg : float
        The error's reference offset (deg, :attr:`Analysis.reference_deg`: its mean
        over the reference window, subtracted by the analysis). ``IE`` includes it,
        so the terms apply to the raw readings; the table and ``coefficients_deg``
        are of the referenced error (add ``reference_deg`` for the raw one).
    tpoint_sigma_white_arcsec : dict of str -> float
        The white-residual standard errors ``s^2 (A^T A)^-1`` (arcsec), for comparison.
    effective_samples : float or None
        The number of independent samples the fit is worth for ``IE``.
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
    reference_deg: float = 0.0
    tpoint_sigma_white_arcsec: dict[str, float] = field(default_factory=dict)
    effective_samples: float | None = None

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
            "reference_deg": self.reference_deg,
            "tpoint_sigma_white_arcsec": self.tpoint_sigma_white_arcsec,
            "effective_samples": self.effective_samples,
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
                "(arcsec), block-robust: the fit's residuals summed over contiguous "
                "blocks of each motion segment (TPOINT_BLOCKS_PER_SEGMENT), the residual being "
                "correlated along the arc; effective_samples: what the fit is worth for IE",
                "tpoint_sigma_white_arcsec": "the same assuming white residuals (arcsec)",
                "reference_deg": "the error's mean over the analysis' reference window "
                "(deg): IE includes it (the terms apply to the raw C and D readings); "
                "coefficients_deg and table are relative to it",
                "tpoint_correlation": "3 x 3 correlation matrix, rows and columns in "
                "the order of tpoint_terms",
                "round_trip_rms_arcsec": "RMS of C - D (uncorrected) and of C minus the "
                "formula above applied to D (tpoint_applied), on the fitted log's raw "
                "readings (arcsec)",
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
        reference_deg=float(analysis.reference_deg.get(error, 0.0)),
    )


def fit_correction_arrays(
    el_deg: ArrayLike,
    err_deg: ArrayLike,
    segment: ArrayLike,
    *,
    error: str = "bearing",
    harmonics: int = 3,
    bin_deg: float = 1.0,
    reference_deg: float = 0.0,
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
    reference_deg : float
        The offset subtracted from the error when it was referenced (deg): added
        to ``IE`` so the terms apply to the raw readings.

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
    names = ("IE", "ECEC", "ECES")
    tfit = tpoint_terms(el[ok], e[ok], seg[ok], reference_deg=reference_deg)
    tp = tfit["terms_arcsec"]
    resid["tpoint_terms_both"] = tfit["residual_rms_deg"]
    sig = np.array([tfit["sigma_arcsec"][k] for k in names])
    corr = np.asarray(tfit["correlation"])
    warnings = []
    for i, j in ((0, 1), (0, 2), (1, 2)):
        if abs(corr[i, j]) > 0.95:
            lo, hi = float(el[ok].min()), float(el[ok].max())
            warnings.append(
                f"the arc {lo:.0f}-{hi:.0f} deg does not separate {names[i]} and {names[j]} "
                f"(correlation {corr[i, j]:+.3f}): only their combination is determined"
            )
    # the round trip: the exported formula applied to the log's readings (el = D,
    # C = D - e - reference)
    d_el = el[ok]
    c_enc = d_el - e[ok] - float(reference_deg)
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
        float(reference_deg),
        tfit["sigma_white_arcsec"],
        tfit["effective_samples"],
    )


#: contiguous blocks per motion segment of the block-robust TPOINT covariance
TPOINT_BLOCKS_PER_SEGMENT = 4


def tpoint_terms(
    el_deg: ArrayLike, err_deg: ArrayLike, segment: ArrayLike, *, reference_deg: float = 0.0
) -> dict[str, Any]:
    """The TPOINT terms ``IE``, ``ECEC``, ``ECES`` of an error, with standard errors
    that allow for its correlated residual.

    Least squares of the error on ``[1, cos E, sin E]``; ``C = D - e`` and
    ``el_encoder = el - IE - ECEC cos el - ECES sin el`` give ``IE, ECEC, ECES =
    a0 + reference_deg, a1, b1``. The residual is smooth along the arc (the
    direction-dependent part, higher harmonics), so its samples are not
    independent: the covariance is the block-robust sandwich ``(A^T A)^-1
    (sum_b g_b g_b^T) (A^T A)^-1 G / (G - 3)``, ``g_b = A_b^T r_b`` over ``G``
    contiguous blocks, :data:`TPOINT_BLOCKS_PER_SEGMENT` per motion segment (the
    residual correlated within a block, not between blocks). The white-residual
    ``s^2 (A^T A)^-1`` gave standard errors 65x too small on the seed-lab twin
    (review 3: 0.28" while the pitch-up and pitch-down halves differ by 19").

    Parameters
    ----------
    el_deg : array_like, shape (n,)
        Elevation (deg), the motion samples only.
    err_deg : array_like, shape (n,)
        The error ``D - C`` (deg), finite.
    segment : array_like of int, shape (n,)
        Motion direction per sample (+1 up, -1 down); a change starts a new segment.
    reference_deg : float
        The offset subtracted from the error when it was referenced (deg), added to ``IE``.

    Returns
    -------
    dict
        ``terms_arcsec``, ``sigma_arcsec``, ``sigma_white_arcsec`` (dicts over
        ``IE, ECEC, ECES``, arcsec), ``correlation`` (3 x 3 list, of the design
        ``(A^T A)^-1``: what the arc separates), ``residual_rms_deg``
        and ``effective_samples`` (``n`` times the white over the block variance of ``IE``).

    Raises
    ------
    InputError
        Fewer than 4 samples.
    """
    el = np.asarray(el_deg, dtype=float)
    e = np.asarray(err_deg, dtype=float)
    seg = np.asarray(segment)
    if el.shape != e.shape or seg.shape != el.shape or el.ndim != 1:
        raise ShapeError(
            f"el_deg, err_deg, segment: expected equal shapes (n,), got {el.shape}, "
            f"{e.shape}, {seg.shape}"
        )
    if el.size < 4:
        raise InputError(f"tpoint_terms: need at least 4 samples, got {el.size}")
    names = ("IE", "ECEC", "ECES")
    a1 = _design(el, 1)
    c1, *_ = np.linalg.lstsq(a1, e, rcond=None)
    r1 = e - a1 @ c1
    bread = np.linalg.inv(a1.T @ a1)
    cov_white = float(r1 @ r1) / max(el.size - 3, 1) * bread * 3600.0**2
    runs = np.flatnonzero(np.diff(seg) != 0) + 1
    g = [
        a1[blk].T @ r1[blk]
        for part in np.split(np.arange(el.size), runs)
        for blk in np.array_split(part, min(TPOINT_BLOCKS_PER_SEGMENT, part.size))
        if blk.size
    ]
    gm = np.asarray(g)
    n_blocks = gm.shape[0]
    cov = cov_white
    if n_blocks > 3:
        cov_b = bread @ (gm.T @ gm) @ bread * (n_blocks / (n_blocks - 3)) * 3600.0**2
        cov = cov_b
        if np.any(np.diag(cov) < np.diag(cov_white)):
            cov = cov_white  # never below the white-noise bound
    sig = np.sqrt(np.diag(cov))
    sig_w = np.sqrt(np.diag(cov_white))
    terms = {k: float(c1[i] * 3600) for i, k in enumerate(names)}
    terms["IE"] += float(reference_deg) * 3600.0
    return {
        "terms_arcsec": terms,
        "sigma_arcsec": {k: float(sig[i]) for i, k in enumerate(names)},
        "sigma_white_arcsec": {k: float(np.sqrt(cov_white[i, i])) for i, k in enumerate(names)},
        # the design's correlation (what the arc separates): the block sums of an
        # exactly fitted error are rounding noise, their correlation meaningless
        "correlation": (cov_white / np.outer(sig_w, sig_w)).tolist(),
        "residual_rms_deg": float(np.sqrt(np.mean(r1**2))),
        "effective_samples": float(el.size * cov_white[0, 0] / cov[0, 0]),
    }


def _tsqr(r: NDArray | None, block: NDArray) -> NDArray:
    """The R factor of ``[previous rows; block]`` from the previous R (tall-skinny QR)."""
    stacked = block if r is None else np.vstack([r, block])
    return np.linalg.qr(stacked, mode="r")


def _enc(a: NDArray | None) -> dict[str, Any] | None:
    """An array as exact JSON: dtype, shape and its bytes, compressed, in base64 (the
    degree bins are mostly zeros)."""
    if a is None:
        return None
    import base64
    import zlib

    a = np.ascontiguousarray(a)
    raw = base64.b64encode(zlib.compress(a.tobytes(), 1)).decode()
    return {"dtype": a.dtype.str, "shape": list(a.shape), "z64": raw}


def _dec(d: dict[str, Any] | None) -> NDArray | None:
    if d is None:
        return None
    import base64
    import zlib

    raw = zlib.decompress(base64.b64decode(d["z64"]))
    return np.frombuffer(raw, dtype=np.dtype(d["dtype"])).reshape(d["shape"]).copy()


#: offset of the integer-degree bins of :class:`CorrectionAccumulator` (el in +-1000 deg)
_BIN0 = 1024


class CorrectionAccumulator:
    """:func:`fit_correction_arrays` over a stream of blocks, in bounded memory.

    Each direction's harmonic least squares and the TPOINT fit are accumulated as
    the R factor of a tall-skinny QR (``[design | error]``: the coefficients and
    the residual norm, as stable as the whole-array ``lstsq``); the 1 deg table as
    per-degree sums; its residual as per-interval sums (the interpolation is linear
    between bin centres); the block-robust TPOINT covariance from each motion run's
    four blocks (a run, one direction's consecutive motion samples, is held until
    it ends). The result equals :func:`fit_correction_arrays` on the concatenated
    blocks to rounding (the tests: 1e-9 relative); the harmonic-count check uses
    the condition of the whole design (the array version's from a subsample).
    Only ``bin_deg = 1``.

    Parameters
    ----------
    error : str
        Its name, carried into the model.
    harmonics : int
        ``K`` of the harmonic model.
    """

    def __init__(self, error: str = "bearing", harmonics: int = 3) -> None:
        if harmonics < 1:
            raise InputError(f"harmonics: expected at least 1, got {harmonics}")
        self.error = error
        self.harmonics = harmonics
        self._r = {1: None, -1: None}  # R of [A_K | e] per direction
        self._n = {1: 0, -1: 0}
        self._bins = {sgn: np.zeros((2, 2 * _BIN0)) for sgn in (1, -1)}
        self._ints = {sgn: np.zeros((6, 2 * _BIN0)) for sgn in (1, -1)}
        self._r1 = None  # R of [1, cos, sin | e], both directions
        self._ata = np.zeros((3, 3))
        self._ate = np.zeros(3)
        self._se = self._se2 = 0.0
        self._blocks: list[tuple[NDArray, NDArray]] = []
        # the blocks' JSON, encoded once each: they are only ever appended, and the state
        # is taken after every refit (re-encoding them all grew with the run: O(n^2))
        self._blocks_enc: list[list[Any]] = []
        self._run: list[tuple[NDArray, NDArray]] = []
        self._run_sign = 0
        self._lo, self._hi = np.inf, -np.inf

    def add(self, el_deg: ArrayLike, err_deg: ArrayLike, segment: ArrayLike) -> None:
        """Add the next samples (in stream order).

        Parameters
        ----------
        el_deg : array_like, shape (n,)
            Elevation (deg).
        err_deg : array_like, shape (n,)
            The error (deg; NaN excluded).
        segment : array_like of int, shape (n,)
            +1 pitch-up, -1 pitch-down, 0 pause (pauses are not used).
        """
        el = np.asarray(el_deg, dtype=float)
        e = np.asarray(err_deg, dtype=float)
        seg = np.asarray(segment)
        if el.ndim != 1 or e.shape != el.shape or seg.shape != el.shape:
            raise ShapeError(
                f"el_deg, err_deg, segment: expected equal shapes (n,), got {el.shape}, "
                f"{e.shape}, {seg.shape}"
            )
        ok = np.isfinite(el) & np.isfinite(e) & (seg != 0)
        if not ok.any():
            return
        el, e, seg = el[ok], e[ok], seg[ok]
        if np.abs(el).max() >= _BIN0 - 2:
            raise InputError(f"correction fit: elevation beyond +-{_BIN0 - 2} deg")
        self._lo, self._hi = min(self._lo, float(el.min())), max(self._hi, float(el.max()))
        for sgn in (1, -1):
            m = seg == sgn
            if not m.any():
                continue
            x, y = el[m], e[m]
            a = _design(x, self.harmonics)
            self._r[sgn] = _tsqr(self._r[sgn], np.column_stack([a, y]))
            self._n[sgn] += int(x.size)
            k = np.floor(x).astype(np.int64) + _BIN0
            self._bins[sgn][0] += np.bincount(k, minlength=2 * _BIN0)
            self._bins[sgn][1] += np.bincount(k, y, minlength=2 * _BIN0)
            mi = np.floor(x - 0.5).astype(np.int64)
            xi = x - (mi + 0.5)
            mi = mi + _BIN0
            for row, w in enumerate((None, xi, xi * xi, y, y * xi, y * y)):
                self._ints[sgn][row] += np.bincount(mi, w, minlength=2 * _BIN0)
        a1 = _design(el, 1)
        self._r1 = _tsqr(self._r1, np.column_stack([a1, e]))
        self._ata += a1.T @ a1
        self._ate += a1.T @ e
        self._se += float(e.sum())
        self._se2 += float(e @ e)
        # the TPOINT blocks: runs of one direction, each split in four when it ends
        cuts = np.flatnonzero(np.diff(seg) != 0) + 1
        starts, ends = [0, *cuts.tolist()], [*cuts.tolist(), seg.size]
        for a, b in zip(starts, ends, strict=True):
            self._extend_run(el[a:b], e[a:b], int(seg[a]))

    def _encoded_blocks(self) -> list[list[Any]]:
        enc = self._blocks_enc
        for m, v in self._blocks[len(enc) :]:
            enc.append([_enc(m), _enc(v)])
        return list(enc)

    def state(self) -> dict[str, Any]:
        """Everything added so far, JSON-serialisable and exact (arrays as base64 bytes).

        Its size is fixed but for the motion run still open (its samples: two floats
        each) and the TPOINT blocks (four per ended run).

        Returns
        -------
        dict
            For :meth:`from_state`.
        """
        return {
            "version": 1,
            "error": self.error,
            "harmonics": self.harmonics,
            "r": {str(k): _enc(v) for k, v in self._r.items()},
            "n": {str(k): int(v) for k, v in self._n.items()},
            "bins": {str(k): _enc(v) for k, v in self._bins.items()},
            "ints": {str(k): _enc(v) for k, v in self._ints.items()},
            "r1": _enc(self._r1),
            "ata": _enc(self._ata),
            "ate": _enc(self._ate),
            "se": self._se,
            "se2": self._se2,
            "blocks": self._encoded_blocks(),
            "run": [[_enc(el), _enc(e)] for el, e in self._run],
            "run_sign": self._run_sign,
            "lo": None if not np.isfinite(self._lo) else self._lo,
            "hi": None if not np.isfinite(self._hi) else self._hi,
        }

    @classmethod
    def from_state(cls, st: dict[str, Any]) -> CorrectionAccumulator:
        """The accumulator of :meth:`state`: adding more gives what the first would give.

        Parameters
        ----------
        st : dict
            From :meth:`state`.

        Returns
        -------
        CorrectionAccumulator

        Raises
        ------
        InputError
            A state of another version.
        """
        if st.get("version") != 1:
            raise InputError(
                f"CorrectionAccumulator state: version {st.get('version')!r}, expected 1"
            )
        acc = cls(str(st["error"]), int(st["harmonics"]))
        acc._r = {int(k): _dec(v) for k, v in st["r"].items()}
        acc._n = {int(k): int(v) for k, v in st["n"].items()}
        acc._bins = {int(k): _dec(v) for k, v in st["bins"].items()}
        acc._ints = {int(k): _dec(v) for k, v in st["ints"].items()}
        acc._r1 = _dec(st["r1"])
        acc._ata, acc._ate = _dec(st["ata"]), _dec(st["ate"])
        acc._se, acc._se2 = float(st["se"]), float(st["se2"])
        acc._blocks = [(_dec(m), _dec(v)) for m, v in st["blocks"]]
        acc._blocks_enc = [list(b) for b in st["blocks"]]
        acc._run = [(_dec(el), _dec(e)) for el, e in st["run"]]
        acc._run_sign = int(st["run_sign"])
        acc._lo = np.inf if st["lo"] is None else float(st["lo"])
        acc._hi = -np.inf if st["hi"] is None else float(st["hi"])
        return acc

    def _extend_run(self, el: NDArray, e: NDArray, sgn: int) -> None:
        if self._run and sgn != self._run_sign:
            self._close_run()
        self._run_sign = sgn
        self._run.append((el, e))

    def _close_run(self) -> None:
        if not self._run:
            return
        el = np.concatenate([p[0] for p in self._run])
        e = np.concatenate([p[1] for p in self._run])
        self._run = []
        a1 = _design(el, 1)
        for blk in np.array_split(np.arange(el.size), min(TPOINT_BLOCKS_PER_SEGMENT, el.size)):
            if blk.size:
                self._blocks.append((a1[blk].T @ a1[blk], a1[blk].T @ e[blk]))

    def result(self, reference_deg: float = 0.0, bin_deg: float = 1.0) -> CorrectionModel:
        """The model of everything added.

        Parameters
        ----------
        reference_deg : float
            The offset subtracted from the error when it was referenced (deg), added to ``IE``.
        bin_deg : float
            Table bin width: 1 deg only.

        Returns
        -------
        CorrectionModel

        Raises
        ------
        InputError
            As :func:`fit_correction_arrays`.
        """
        if bin_deg != 1.0:
            raise InputError(f"CorrectionAccumulator: bin_deg 1 only, got {bin_deg}")
        kk = self.harmonics
        p = 2 * kk + 1
        for sgn, label in ((1, "pitch-up"), (-1, "pitch-down")):
            if self._n[sgn] < 2 * kk + 1:
                raise InputError(f"correction fit: too few good {label} samples for {kk} harmonics")
        self._close_run()
        r_all = _tsqr(self._r[1], self._r[-1])[:p, :p]

        def cond(m: int) -> float:
            rm = r_all[:m, :m]
            return float(np.linalg.cond(rm / np.linalg.norm(rm, axis=0)))

        if cond(p) > MAX_DESIGN_CONDITION:
            k = 0
            while k + 1 < kk and cond(2 * (k + 1) + 1) <= MAX_DESIGN_CONDITION:
                k += 1
            raise InputError(
                f"correction fit: the arc {self._lo:.0f}-{self._hi:.0f} deg supports at most "
                f"{k} harmonics (design condition number <= {MAX_DESIGN_CONDITION:g}), "
                f"got harmonics={kk}"
            )
        lo, hi = int(np.floor(self._lo)), int(np.ceil(self._hi))
        nb = max(hi - lo, 1)
        centre = lo + 0.5 + np.arange(nb, dtype=float)
        table, coefs, resid = {}, {}, {}
        for label, sgn in (("up", 1), ("down", -1)):
            cnt = self._bins[sgn][0][lo + _BIN0 : lo + _BIN0 + nb].copy()
            sm = self._bins[sgn][1][lo + _BIN0 : lo + _BIN0 + nb].copy()
            if hi - lo >= 1 and hi + _BIN0 < 2 * _BIN0:  # el == hi falls in the last bin
                cnt[-1] += self._bins[sgn][0][hi + _BIN0]
                sm[-1] += self._bins[sgn][1][hi + _BIN0]
            with np.errstate(invalid="ignore", divide="ignore"):
                tab = np.where(cnt > 0, sm / cnt, np.nan)
            good = np.isfinite(tab)
            if good.any():
                tab = np.interp(centre, centre[good], tab[good])
            table[label] = tab.tolist()
            r = self._r[sgn]
            c = np.linalg.solve(r[:p, :p], r[:p, p])
            coefs[label] = c.tolist()
            n = self._n[sgn]
            resid[f"harmonic_{label}"] = float(abs(r[p, p]) / np.sqrt(n)) if r.shape[0] > p else 0.0
            ints = self._ints[sgn]
            sse = 0.0
            for m in np.flatnonzero(ints[0]).tolist():
                i = m - _BIN0 - lo
                if i < 0:
                    al, be = tab[0], 0.0
                elif i >= nb - 1:
                    al, be = tab[-1], 0.0
                else:
                    al, be = tab[i], tab[i + 1] - tab[i]
                n_, sx, sxx, se, sex, see = ints[:, m]
                sse += (
                    see
                    - 2 * al * se
                    - 2 * be * sex
                    + al * al * n_
                    + 2 * al * be * sx
                    + be * be * sxx
                )
            resid[f"table_{label}"] = float(np.sqrt(max(sse, 0.0) / n))
            resid[f"uncorrected_{label}"] = float(np.sqrt(ints[5].sum() / n))
        names = ("IE", "ECEC", "ECES")
        r1 = self._r1
        n_all = self._n[1] + self._n[-1]
        c1 = np.linalg.solve(r1[:3, :3], r1[:3, 3])
        rr = float(r1[3, 3] ** 2) if r1.shape[0] > 3 else 0.0
        bread = np.linalg.inv(self._ata)
        cov_white = rr / max(n_all - 3, 1) * bread * 3600.0**2
        gm = np.asarray([v - m @ c1 for m, v in self._blocks])
        n_blocks = gm.shape[0]
        cov = cov_white
        if n_blocks > 3:
            cov_b = bread @ (gm.T @ gm) @ bread * (n_blocks / (n_blocks - 3)) * 3600.0**2
            cov = cov_b
            if np.any(np.diag(cov) < np.diag(cov_white)):
                cov = cov_white
        sig = np.sqrt(np.diag(cov))
        sig_w = np.sqrt(np.diag(cov_white))
        tp = {k: float(c1[i] * 3600) for i, k in enumerate(names)}
        tp["IE"] += float(reference_deg) * 3600.0
        resid["tpoint_terms_both"] = float(np.sqrt(rr / n_all))
        corr = cov_white / np.outer(sig_w, sig_w)
        warnings = []
        for i, j in ((0, 1), (0, 2), (1, 2)):
            if abs(corr[i, j]) > 0.95:
                warnings.append(
                    f"the arc {self._lo:.0f}-{self._hi:.0f} deg does not separate {names[i]} "
                    f"and {names[j]} (correlation {corr[i, j]:+.3f}): only their combination "
                    "is determined"
                )
        # the round trip on the raw readings: C - D = -(e + ref), the formula's
        # prediction -(B tau) with B = [1, cos, sin], tau = terms / 3600 (deg)
        ref = float(reference_deg)
        s_y2 = self._se2 + 2 * ref * self._se + n_all * ref * ref
        tau = np.array([tp[k] for k in names]) / 3600.0
        s_by = self._ate + ref * self._ata[:, 0]
        sse_rt = s_y2 - 2 * float(tau @ s_by) + float(tau @ self._ata @ tau)
        round_trip = {
            "uncorrected": float(np.sqrt(s_y2 / n_all) * 3600),
            "tpoint_applied": float(np.sqrt(max(sse_rt, 0.0) / n_all) * 3600),
        }
        return CorrectionModel(
            self.error,
            bin_deg,
            centre.tolist(),
            table,
            kk,
            coefs,
            tp,
            resid,
            {k: float(sig[i]) for i, k in enumerate(names)},
            corr.tolist(),
            round_trip,
            warnings,
            ref,
            {k: float(sig_w[i]) for i, k in enumerate(names)},
            float(n_all * cov_white[0, 0] / cov[0, 0]),
        )
