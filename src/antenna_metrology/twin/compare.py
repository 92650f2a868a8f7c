"""An estimate against the truth (``antmet compare TRUTH ESTIMATE``): per-DOF bias,
RMS, max, the estimate's own reported sigma and its coverage.

The error of each estimated pose is ``pose_difference(truth, estimate)``: the
estimate seen from the true pose, in the true body's axes (docs/conventions.md), so
a rotation error does not leak into the translations through the nominal offset.
Rows are matched by ``frame``; only rows whose estimate has status ``ok`` (or the
statuses asked for) count, the others are counted by status.

*Coverage* is the fraction of errors within the estimate's own one-sigma
(``|error| <= sigma``): 68.3 % for an honest Gaussian sigma; its binomial
standard error is given beside it, so a sigma too small (coverage well below 68 %)
or too large (well above) is visible at a glance.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import InputError
from ..frames import POSE_FIELDS, compose, pose_difference
from ..results import Result
from ..units import scale_for

__all__ = ["DofComparison", "PoseComparison", "compare_poses"]

#: P(|z| <= 1) for a standard normal
GAUSS_1SIGMA = 0.6826894921370859


@dataclass
class DofComparison(Result):
    """One pose component: errors in µm (translations) or arcsec (rotations).

    Attributes
    ----------
    name : str
        ``x_mm`` .. ``rz_deg`` (the column compared).
    unit : str
        ``um`` or ``arcsec``: the unit of every number below.
    bias, rms, max_abs : float
        Mean error, RMS error, largest absolute error.
    mean_sigma : float
        Mean of the estimate's reported one-sigma (NaN when it reports none).
    coverage : float
        Fraction of rows with ``|error| <= sigma`` (NaN without sigma).
    coverage_se : float
        Its binomial standard error at the Gaussian value, ``sqrt(p (1 - p) / n)``.
    """

    name: str
    unit: str
    bias: float
    rms: float
    max_abs: float
    mean_sigma: float
    coverage: float
    coverage_se: float

    def as_dict(self) -> dict[str, Any]:
        """The JSON: ``name`` is the component (``x`` .. ``rz``) and ``column`` the
        table's column (``x_mm``), so a key never names another unit than ``unit``'s
        (review 5: ``"name": "x_mm", "unit": "um"`` read as millimetres).

        Returns
        -------
        dict
        """
        d = super().as_dict()
        d["column"] = self.name
        d["name"] = self.name.rsplit("_", 1)[0]
        return d


@dataclass
class PoseComparison(Result):
    """An estimate compared with the truth.

    Attributes
    ----------
    n : int
        Rows compared.
    excluded : dict of str to int
        Rows left out, by the estimate's status (and ``missing`` for a frame of the
        truth with no estimate, ``no-truth`` for an estimate of a frame the truth does
        not have, ``not-finite`` for NaN poses).
    dofs : list of DofComparison
    max_time_difference_s : float or None
        Largest ``|t_s|`` difference between a frame's truth and estimate (both tables
        with ``t_s``): frames are matched by number, so a large one says the tables are
        not of the same run (review 5).
    """

    n: int
    excluded: dict[str, int]
    dofs: list[DofComparison] = field(default_factory=list)
    max_time_difference_s: float | None = None

    def text(self) -> str:
        """A table for the terminal (units on every number)."""
        lines = [f"{self.n} poses compared" + _excluded(self.excluded)]
        head = f"{'':3} {'bias':>15} {'rms':>15} {'max':>15} {'sigma':>15} {'coverage':>13}"
        lines.append(head)
        for d in self.dofs:
            # one unit per row, by its largest number (antenna_metrology.units)
            us = scale_for(d.unit, [d.bias, d.rms, d.max_abs, d.mean_sigma])
            cov = (
                "-"
                if not np.isfinite(d.coverage)
                else f"{100 * d.coverage:.1f}±{100 * d.coverage_se:.1f} %"
            )

            def q(v: float, us=us) -> str:
                return "-" if not np.isfinite(v) else us(v)

            lines.append(
                f"{d.name.split('_')[0]:3} {q(d.bias):>15} {q(d.rms):>15} {q(d.max_abs):>15} "
                f"{q(d.mean_sigma):>15} {cov:>13}"
            )
        lines.append(f"coverage: |error| <= reported sigma, {100 * GAUSS_1SIGMA:.1f} % for an "
                     "honest sigma; errors in the true body's axes")  # fmt: skip
        return "\n".join(lines)


def _excluded(ex: Mapping[str, int]) -> str:
    if not ex:
        return ""
    return " (left out: " + ", ".join(f"{v} {k}" for k, v in sorted(ex.items())) + ")"


def compare_poses(
    truth: Mapping[str, Any],
    estimate: Mapping[str, Any],
    *,
    statuses: Sequence[str] = ("ok",),
    truth_nominal: Any = None,
    estimate_nominal: Any = None,
) -> PoseComparison:
    """Compare estimated poses with true ones, matched by ``frame``.

    Parameters
    ----------
    truth, estimate : mapping of column -> array
        Poses tables (``frame``, ``x_mm`` .. ``rz_deg``; the estimate's ``status`` and
        one-sigma columns ``sx_mm`` .. ``srz_deg`` when it has them).
    statuses : sequence of str
        The estimate's statuses that count.
    truth_nominal, estimate_nominal : array_like, shape (6,), optional
        When a table holds displacements from a nominal pose and the other absolute
        poses, the nominal to compose it with (``body_nominal``); None: as given.

    Returns
    -------
    PoseComparison

    Raises
    ------
    InputError
        No frame in common.
    """
    tf = np.asarray(truth["frame"], dtype=np.int64)
    ef = np.asarray(estimate["frame"], dtype=np.int64)
    tp = np.column_stack([np.asarray(truth[n], dtype=float) for n in POSE_FIELDS])
    ep = np.column_stack([np.asarray(estimate[n], dtype=float) for n in POSE_FIELDS])
    if truth_nominal is not None:
        tp = compose(np.asarray(truth_nominal, dtype=float), tp)
    if estimate_nominal is not None:
        ep = compose(np.asarray(estimate_nominal, dtype=float), ep)
    status = np.asarray(estimate.get("status", np.full(ef.size, "ok")), dtype=object)
    sig_cols = ["s" + n for n in POSE_FIELDS]
    has_sigma = all(c in estimate for c in sig_cols)
    sig = (
        np.column_stack([np.asarray(estimate[c], dtype=float) for c in sig_cols])
        if has_sigma
        else np.full(ep.shape, np.nan)
    )
    common, ti, ei = np.intersect1d(tf, ef, assume_unique=False, return_indices=True)
    if common.size == 0:
        raise InputError(
            "the truth and the estimate have no frame in common "
            f"(truth frames {tf.min() if tf.size else '-'}..{tf.max() if tf.size else '-'}, "
            f"estimate {ef.min() if ef.size else '-'}..{ef.max() if ef.size else '-'})"
        )
    excluded: Counter[str] = Counter()
    missing = np.setdiff1d(tf, ef).size
    if missing:
        excluded["missing"] = int(missing)
    extra = np.setdiff1d(ef, tf).size
    if extra:  # estimates of frames the truth does not have
        excluded["no-truth"] = int(extra)
    st = status[ei]
    use = np.isin(st, list(statuses))
    for s, c in Counter(st[~use].tolist()).items():
        excluded[str(s)] += c
    fin = np.isfinite(ep[ei]).all(axis=1) & np.isfinite(tp[ti]).all(axis=1)
    if (use & ~fin).any():
        excluded["not-finite"] = int((use & ~fin).sum())
    use &= fin
    err = pose_difference(tp[ti][use], ep[ei][use])
    s = sig[ei][use]
    n = int(use.sum())
    dofs = []
    for j, name in enumerate(POSE_FIELDS):
        f = 1000.0 if name.endswith("_mm") else 3600.0
        e = err[:, j] * f
        sj = s[:, j] * f
        if n == 0:
            dofs.append(DofComparison(name, _unit(name), *([np.nan] * 6)))
            continue
        has_s = np.isfinite(sj)
        cov = float(np.mean(np.abs(e[has_s]) <= sj[has_s])) if has_s.any() else np.nan
        dofs.append(
            DofComparison(
                name,
                _unit(name),
                bias=float(e.mean()),
                rms=float(np.sqrt(np.mean(e**2))),
                max_abs=float(np.abs(e).max()),
                mean_sigma=float(np.nanmean(sj)) if has_s.any() else np.nan,
                coverage=cov,
                coverage_se=float(np.sqrt(GAUSS_1SIGMA * (1 - GAUSS_1SIGMA) / max(has_s.sum(), 1)))
                if has_s.any()
                else np.nan,
            )
        )
    dt = None
    if "t_s" in truth and "t_s" in estimate and common.size:
        d = np.abs(
            np.asarray(estimate["t_s"], dtype=float)[ei] - np.asarray(truth["t_s"], dtype=float)[ti]
        )
        d = d[np.isfinite(d)]
        dt = float(d.max()) if d.size else None
    return PoseComparison(n=n, excluded=dict(excluded), dofs=dofs, max_time_difference_s=dt)


def _unit(name: str) -> str:
    return "um" if name.endswith("_mm") else "arcsec"
