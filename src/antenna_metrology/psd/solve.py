"""Subreflector pose from 2D spots: the paper's solver, a rigid fit, and maximum likelihood.

Methods (all batched over frames), one function each behind :func:`solve_poses`:

``paper``
    Lin et al. 2022: 3D spots from Eq. 6-11 (:mod:`.reconstruct`), then the
    linearised seven-parameter fit of Eq. 15-17 (coordinate-frame convention,
    so the reported angles are ``-e``). Small-angle: biased at degrees.
``rigid``
    The same 3D spots, exact rigid fit (Umeyama, scale 1), joint over detectors.
``ml`` (default)
    Maximum likelihood: Levenberg-Marquardt (:mod:`.lm`) on all 2D spot
    residuals of every detector on the body, whitened by each detector's noise,
    with the analytic Jacobian of :class:`.model.Layout` and multiplicative
    updates on SO(3). Started from every consistent ``rigid`` candidate
    (:mod:`.candidates`; ``init="rigid"``, finds alternative minima), from a
    given pose (``init="start"``), or tracking (``init="track"``, the CLI's
    default): each frame from the previous frame's solution, falling back to
    the ``rigid`` start at the first frame, after a gap in the frame numbers or
    a frame without a good pose, and when the tracked fit fails the fit test.
    Optional constraints: fixed DOFs and a Gaussian prior.

Every frame gets a pose, its covariance (``ml``: the inverse Fisher information
at the solution, from the spot noise; ``rigid`` / ``paper``: the spot noise
propagated through that method), the residual RMS, the number of spots, the
fit test (chi^2, degrees of freedom, p-value), the spots rejected by the robust
re-solve and a status: ``ok``, ``ambiguous`` (alternatives listed),
``underdetermined``, ``outside`` (a measured beam's spot predicted off its
detector), ``bad-input`` (including implausible spots: outside the detector,
or in the wrong units), ``poor-fit`` (p-value below the threshold).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import chdtrc, chdtri

from ..errors import InputError, ShapeError
from ..frames import POSE_FIELDS
from ..results import Result
from .candidates import candidate_poses, joint_fit, reconstruct_candidates, within, wrap_deg
from .data import SpotFrames, spots_to_frames
from .lm import LmProblem, LmSolution, Tracker, inverse, lm
from .model import Layout, check_slots

__all__ = ["METHODS", "PoseResult", "solve_poses"]

log = logging.getLogger(__name__)

Method = Literal["ml", "rigid", "paper"]
METHODS: tuple[str, ...] = ("ml", "rigid", "paper")
INITS: tuple[str, ...] = ("rigid", "start", "track")
#: Frame number of "no previous good pose" in the tracker.
_NO_FRAME = -(2**62)
#: ``init="track"``: a tracked fit whose chi^2 p-value is below this (or below
#: the fit test's ``p_value_min`` if that is lower) is taken for a wrong minimum
#: and the frame is solved from all rigid candidates; a pose at least this
#: likely seeds the next frame. Under the configured noise a right minimum
#: falls below it once in 1e6 frames (the fit test's 1e-3 would send one frame
#: in 500 through the fallback, at 15 ms each); a wrong minimum or a bad spot
#: gives chi^2 of thousands (p < 1e-100).
TRACK_P_VALUE_MIN = 1e-6
FloatArray = NDArray[np.float64]

_DEG = np.pi / 180.0
#: Two solutions closer than this (mm, deg) are the same solution.
_SAME_MM, _SAME_DEG = 1e-6, 1e-6
#: An alternative minimum is kept if its chi^2 exceeds the best by less than this
#: (25 = a 5-sigma difference for one degree of freedom).
_CHI2_ALT = 25.0
#: Whitened-Fisher condition number above which a frame is rank-deficient.
_COND_MAX = 1e12


@dataclass
class PoseResult(Result):
    """Per-frame outcome of :func:`solve_poses` (F frames).

    Attributes
    ----------
    body2antenna : ndarray, shape (F, 6)
        The body pose (mm, deg); NaN where the status is ``underdetermined`` or
        ``bad-input``.
    covariance_mm_deg : ndarray, shape (F, 6, 6)
        Covariance of ``body2antenna`` in (mm, mm, mm, deg, deg, deg): the
        inverse Fisher information at the solution; zero rows/columns for fixed
        DOFs.
    rms_mm : ndarray, shape (F,)
        RMS of the 2D spot residuals (per coordinate, mm).
    chi2 : ndarray, shape (F,)
        Sum of squared whitened residuals (spots and prior) at the reported
        pose (for ``rigid`` / ``paper`` at their own pose, not minimised).
    n_spots : ndarray of int, shape (F,)
        Finite spots given.
    status : ndarray of str, shape (F,)
        ``ok``, ``ambiguous``, ``underdetermined``, ``outside``, ``bad-input``,
        ``poor-fit``.
    iterations : ndarray of int, shape (F,)
    alternatives : dict of int -> ndarray (k, 6)
        Other ``body2antenna`` solutions of ambiguous frames, by row index.
    message : ndarray of str, shape (F,)
        Why a frame is not ``ok`` (empty if it is).
    frame : ndarray of int, shape (F,)
        Frame numbers (those of the :class:`.data.SpotFrames`; else 0..F-1).
    t_s : ndarray, shape (F,)
        Frame times (s); NaN when solved from bare arrays.
    method : str
        The method used.
    dof : ndarray of int, shape (F,)
        Degrees of freedom of ``chi2``: 2 x spots used + prior rows - free
        pose components (0: exactly determined, no fit test possible).
    p_value : ndarray, shape (F,)
        ``P(chi2_dof >= chi2)``: the probability of a fit at least this poor
        from the configured noise alone; NaN where ``dof`` is 0 or the frame
        was not solved. Below the threshold: status ``poor-fit``.
    rejected : ndarray of str, shape (F,)
        Spots dropped by the robust re-solve, ``"detector/beam"`` joined by
        ``";"`` (empty if none).
    sigma_source : str
        Where the covariance comes from: ``"fisher"`` (``ml``: inverse Fisher
        information, its own estimator's covariance to first order) or
        ``"propagated"`` (``rigid`` / ``paper``: the spot noise propagated
        through that method by a parametric bootstrap) or ``"none"``
        (``propagate_sigma=False``: no sigma, NaN).
    """

    body2antenna: FloatArray
    covariance_mm_deg: FloatArray
    rms_mm: FloatArray
    chi2: FloatArray
    n_spots: NDArray[np.int64]
    status: NDArray[np.object_]
    iterations: NDArray[np.int64]
    alternatives: dict[int, FloatArray] = field(default_factory=dict)
    message: NDArray[np.object_] | None = None
    frame: NDArray[np.int64] | None = None
    t_s: FloatArray | None = None
    method: str = "ml"
    dof: NDArray[np.int64] | None = None
    p_value: FloatArray | None = None
    rejected: NDArray[np.object_] | None = None
    sigma_source: str = "fisher"

    def __post_init__(self) -> None:
        n = len(self.body2antenna)
        if self.message is None:
            self.message = np.full(n, "", dtype=object)
        if self.frame is None:
            self.frame = np.arange(n, dtype=np.int64)
        if self.t_s is None:
            self.t_s = np.full(n, np.nan)
        if self.dof is None:
            self.dof = np.zeros(n, dtype=np.int64)
        if self.p_value is None:
            self.p_value = np.full(n, np.nan)
        if self.rejected is None:
            self.rejected = np.full(n, "", dtype=object)

    def __len__(self) -> int:
        return len(self.body2antenna)

    def __getitem__(self, index: int | slice | ArrayLike) -> PoseResult:
        """The frames selected by an integer (a 1-frame result), a slice, an
        index array or a boolean mask (alternatives re-indexed)."""
        n = len(self)
        if isinstance(index, int | np.integer):
            i = int(index)
            if not -n <= i < n:
                raise InputError(f"PoseResult index {i} out of range for {n} frames")
            rows = np.array([i % n])
        elif isinstance(index, slice):
            rows = np.arange(n)[index]
        else:
            idx = np.asarray(index)
            if idx.ndim != 1:
                raise ShapeError(f"PoseResult index: expected 1-D, got shape {idx.shape}")
            rows = np.flatnonzero(idx) if idx.dtype == bool else idx.astype(np.int64)
            if idx.dtype == bool and idx.size != n:
                raise ShapeError(f"PoseResult mask: expected {n} values, got {idx.size}")
        alternatives = {
            int(j): self.alternatives[int(r)]
            for j, r in enumerate(rows.tolist())
            if int(r) in self.alternatives
        }
        return PoseResult(
            **{name: getattr(self, name)[rows] for name in _PER_FRAME},
            alternatives=alternatives,
            method=self.method,
            sigma_source=self.sigma_source,
        )

    @property
    def sigma_mm(self) -> FloatArray:
        """One-sigma of ``x, y, z`` (mm), shape (F, 3)."""
        return self._sigma()[:, :3]

    @property
    def sigma_deg(self) -> FloatArray:
        """One-sigma of ``rx, ry, rz`` (deg), shape (F, 3)."""
        return self._sigma()[:, 3:]

    def _sigma(self) -> FloatArray:
        return np.sqrt(np.clip(np.diagonal(self.covariance_mm_deg, axis1=-2, axis2=-1), 0, None))

    def columns(self) -> dict[str, np.ndarray]:
        """The poses table's columns (docs/formats.md): ``frame, t_s``, the pose,
        its one-sigma columns (``s<name>``), ``status`` and the fit quality
        ``chi2, dof, p_value, rejected``."""
        out: dict[str, np.ndarray] = {"frame": self.frame, "t_s": self.t_s}
        for i, k in enumerate(POSE_FIELDS):
            out[k] = self.body2antenna[:, i]
        sig = self._sigma()
        for i, k in enumerate(POSE_FIELDS):
            out["s" + k] = np.where(np.isfinite(self.body2antenna[:, i]), sig[:, i], np.nan)
        out["status"] = self.status
        out["chi2"] = self.chi2
        out["dof"] = self.dof
        out["p_value"] = self.p_value
        out["rejected"] = self.rejected
        return out

    def status_counts(self) -> dict[str, int]:
        """Frames per status, statuses sorted by name."""
        return {s: int((self.status == s).sum()) for s in sorted(set(self.status.tolist()))}

    def fit_warnings(self, min_frames: int = 20) -> list[str]:
        """What the run as a whole says about the noise model (one line each; empty if fine).

        One frame's chi^2 test cannot tell a noise level larger than configured
        from a slightly bad frame, and the robust re-solve can hide it by dropping
        a spot; over many frames both show: the median of chi^2 / dof sits near 1
        under the configured noise (within its sampling scatter,
        ``1.2533 sqrt(2 / dof) / sqrt(n)``), and spots are rejected in about
        ``p_value_min`` of the frames. A run beyond either says so, with the factor
        by which the reported sigma is then understated.

        Parameters
        ----------
        min_frames : int
            Fewer solved frames than this: no verdict (empty list).

        Returns
        -------
        list of str
        """
        return _fit_warnings(self.chi2, self.dof, self.rejected, min_frames)

    def as_dict(self, max_poses: int = 100) -> dict[str, Any]:
        """Summary for JSON (``antmet psd solve --json``).

        Parameters
        ----------
        max_poses : int
            The per-frame ``poses`` list is included only for at most this many
            frames.

        Returns
        -------
        dict
            ``frames``, ``method``, ``sigma_source``, ``statuses`` (counts),
            ``alternatives`` (by frame number), ``problems`` (messages by frame
            number), ``rejected`` (dropped spots by frame number), and
            ``poses`` (frame, t_s, status, pose, one-sigma ``s<name>``, chi2,
            dof, p_value, rejected) for short results, and ``warnings``
            (:meth:`fit_warnings`).
        """
        n = len(self)
        sig = self._sigma()
        doc: dict[str, Any] = {
            "frames": n,
            "method": self.method,
            "sigma_source": self.sigma_source,
            "statuses": self.status_counts(),
            "warnings": self.fit_warnings(),
            "alternatives": {
                int(self.frame[f]): np.asarray(a).tolist() for f, a in self.alternatives.items()
            },
            "problems": {
                int(f): str(m) for f, m in zip(self.frame, self.message, strict=True) if m
            },
            "rejected": {
                int(f): str(m) for f, m in zip(self.frame, self.rejected, strict=True) if m
            },
        }
        if n <= max_poses:
            doc["poses"] = [
                {
                    "frame": int(self.frame[i]),
                    "t_s": _num(self.t_s[i]),
                    "status": str(self.status[i]),
                    **{k: _num(v) for k, v in zip(POSE_FIELDS, self.body2antenna[i], strict=True)},
                    **{
                        "s" + k: _num(v) if np.isfinite(self.body2antenna[i, j]) else None
                        for j, (k, v) in enumerate(zip(POSE_FIELDS, sig[i], strict=True))
                    },
                    "chi2": _num(self.chi2[i]),
                    "dof": int(self.dof[i]),
                    "p_value": _num(self.p_value[i]),
                    "rejected": str(self.rejected[i]),
                }
                for i in range(n)
            ]
        return doc

    @classmethod
    def concatenate(cls, results: Sequence[PoseResult]) -> PoseResult:
        """Join results of consecutive chunks into one (alternatives re-indexed).

        Parameters
        ----------
        results : sequence of PoseResult
            At least one, all of one method, no frame number twice.

        Returns
        -------
        PoseResult

        Raises
        ------
        InputError
            No results, mixed methods, or a frame number in more than one result.
        """
        if not results:
            raise InputError("PoseResult.concatenate: no results to join")
        methods = sorted({r.method for r in results})
        if len(methods) > 1:
            raise InputError(f"PoseResult.concatenate: mixed methods {methods}")
        frames_all = np.concatenate([np.asarray(r.frame) for r in results])
        uniq, counts = np.unique(frames_all, return_counts=True)
        if np.any(counts > 1):
            raise InputError(
                "PoseResult.concatenate: frame(s) "
                f"{uniq[counts > 1][:10].tolist()} appear in more than one result"
            )
        alternatives: dict[int, FloatArray] = {}
        offset = 0
        for r in results:
            for f, alts in r.alternatives.items():
                alternatives[offset + int(f)] = alts
            offset += len(r)

        def cat(name: str) -> np.ndarray:
            return np.concatenate([getattr(r, name) for r in results])

        return cls(
            **{name: cat(name) for name in _PER_FRAME},
            alternatives=alternatives,
            method=results[0].method,
            sigma_source=results[0].sigma_source,
        )


#: The per-frame arrays of a PoseResult (indexed and joined together).
_PER_FRAME = (
    "body2antenna",
    "covariance_mm_deg",
    "rms_mm",
    "chi2",
    "n_spots",
    "status",
    "iterations",
    "message",
    "frame",
    "t_s",
    "dof",
    "p_value",
    "rejected",
)


def _fit_warnings(chi2, dof, rejected, min_frames: int = 20) -> list[str]:
    """:meth:`PoseResult.fit_warnings` on the arrays (chi2, dof, rejected) of a run."""
    out: list[str] = []
    use = np.isfinite(chi2) & (dof > 0)
    n = int(use.sum())
    if n < min_frames:
        return out
    ratio = chi2[use] / dof[use]
    med = float(np.median(ratio))
    spread = 1.2533 * np.sqrt(2.0 / float(np.median(dof[use]))) / np.sqrt(n)
    if med > max(1.0 + 5.0 * spread, 1.2):
        out.append(
            f"the spot residuals are larger than the configured noise: median chi2/dof "
            f"{med:.2f} over {n} frames, as if the noise were at least {np.sqrt(med):.2f}x "
            f"the configured one (at least: the robust re-solve lowers chi2); the reported "
            f"sigma is understated by about that factor (check [psd] noise_um, or a "
            f"detector's mounting)"
        )
    rejected = rejected[use] != ""
    frac = float(rejected.mean())
    if n >= 50 and frac > 0.01:
        spots, counts = np.unique(
            [r for m in rejected[use][rejected] for r in str(m).split(";")],
            return_counts=True,
        )
        top = int(np.argmax(counts))
        out.append(
            f"{100 * frac:.1f} % of {n} frames needed a spot rejected (about 0.1 % under the "
            f"configured noise); most often {spots[top]} ({int(counts[top])} frames): a "
            f"faulty beam or detector, or noise larger than configured"
        )
    return out


def _num(v) -> float | None:
    v = float(v)
    return v if np.isfinite(v) else None


def _empty_result(method: str) -> PoseResult:
    return PoseResult(
        np.zeros((0, 6)),
        np.zeros((0, 6, 6)),
        np.zeros(0),
        np.zeros(0),
        np.zeros(0, np.int64),
        np.zeros(0, object),
        np.zeros(0, np.int64),
        {},
        np.zeros(0, object),
        method=method,
    )


# --------------------------------------------------------------------------- set-up


@dataclass
class _Frames:
    """Validated inputs of one solve and the per-frame bookkeeping the methods fill."""

    layout: Layout
    sd: NDArray[np.int64]
    sb: NDArray[np.int64]
    uv: FloatArray  # (F, S, 2), NaN where not valid
    valid: NDArray[np.bool_]  # (F, S)
    sigma: FloatArray  # (S,)
    start: FloatArray  # (F, 6)
    free: NDArray[np.bool_]
    prior_mean: FloatArray
    prior_isig: FloatArray
    search_range: tuple[float, float]
    max_iter: int
    solvable: NDArray[np.bool_]
    status: NDArray[np.object_]
    message: NDArray[np.object_]

    @property
    def n(self) -> int:
        return self.uv.shape[0]

    def lm(self, rows, starts, n_iter: int, want_pred: bool = False) -> LmSolution:
        """LM on chosen (frame, start) pairs: frames ``rows``, starts ``(len(rows), 6)``."""
        problem = LmProblem(
            self.layout,
            self.sd,
            self.sb,
            self.uv[rows],
            self.valid[rows],
            self.sigma,
            np.where(self.free, starts, self.start[rows]),
            self.free,
            self.prior_mean,
            self.prior_isig,
            n_iter,
        )
        return lm(problem, want_pred=want_pred)


@dataclass
class _Solved:
    """What a method hands to :func:`_finish`."""

    pose: FloatArray
    chi2: FloatArray
    iterations: NDArray[np.int64]
    jtj: FloatArray
    alternatives: dict[int, FloatArray]
    predicted: tuple[FloatArray, NDArray[np.bool_]] | None = None
    covariance: FloatArray | None = None  # the method's own (rigid, paper)
    sigma_source: str | None = None  # overrides "fisher" / "propagated" ("none")


def _validate_slots(layout: Layout, slot_det, slot_beam, uv):
    sd, sb = check_slots(layout, slot_det, slot_beam)
    uv = np.asarray(uv, dtype=float)
    if uv.ndim != 3 or uv.shape[1:] != (sd.size, 2):
        raise ShapeError(
            f"spots: expected uv of shape (frames, {sd.size}, 2) for {sd.size} slots, "
            f"got {uv.shape}"
        )
    pairs = set()
    for d, b in zip(sd.tolist(), sb.tolist(), strict=True):
        if (d, b) in pairs:
            raise InputError(
                f"slot ({layout.detector_names[d]}, {layout.beam_names[b]}) given twice"
            )
        pairs.add((d, b))
    return sd, sb, uv


def free_mask(fixed) -> NDArray[np.bool_]:
    """The free pose components for ``fixed`` given as names or a boolean mask of 6.

    Parameters
    ----------
    fixed : sequence of str, or array_like of bool, shape (6,)
        Component names (``"z_mm"``, ``"rx_deg"``) or a mask (True = fixed).

    Returns
    -------
    ndarray of bool, shape (6,)
        True where the component is estimated.

    Raises
    ------
    InputError
        An unknown name, or a mask that is not 6 booleans.
    """
    items = list(fixed) if not isinstance(fixed, str) else [fixed]
    if items and all(isinstance(f, bool | np.bool_) for f in items):
        if len(items) != 6:
            raise InputError(f"fixed: a boolean mask needs 6 values, got {len(items)}")
        return ~np.array(items, dtype=bool)
    unknown = [f for f in items if not isinstance(f, str) or f not in POSE_FIELDS]
    if unknown:
        raise InputError(
            f"fixed: unknown pose component(s) {unknown}; expected names from "
            f"{list(POSE_FIELDS)} or a boolean mask of 6"
        )
    return np.array([k not in items for k in POSE_FIELDS])


def _implausible(layout: Layout, sd, uv, sigma) -> NDArray[np.object_]:
    """Per frame, why its spots cannot be readings of these detectors (empty: plausible).

    A spot outside its detector's active area (by more than 5 sigma of its
    noise) is not a reading; the hint names the likely unit slip (um for mm:
    1000x too large; m for mm: every spot within a thousandth of the detector).
    """
    n_frames = uv.shape[0]
    out = np.full(n_frames, "", dtype=object)
    if uv.size == 0:
        return out
    half = layout.half_size_mm[sd]  # (S, 2)
    tol = 5.0 * sigma[:, None]
    with np.errstate(invalid="ignore"):
        mag = np.abs(uv)
        off = (mag > half[None] + tol[None]).any(-1)  # (F, S)
        tiny = (mag <= half[None] * 1e-3).all(-1)
    if not off.any() and not tiny.any():
        return out
    finite = np.isfinite(uv).all(-1)
    for f in np.flatnonzero(off.any(1)):
        k = int(np.flatnonzero(off[f])[0])
        d = int(sd[k])
        u, v = uv[f, k]
        # the unit hint only for spots far beyond the detector that fit it once scaled:
        # a spot 1 mm past the edge is a bad reading, not micrometres
        all_scaled = np.where(finite[f][:, None], mag[f] * 1e-3 <= half, True).all()
        far = np.nanmax(np.where(finite[f][:, None], mag[f] / half, np.nan)) > 30.0
        hint = " (1000x too large: micrometres written as mm?)" if all_scaled and far else ""
        out[f] = (
            f"spot ({u:.6g}, {v:.6g}) mm on {layout.detector_names[d]} lies outside its active "
            f"area (+-{half[k, 0]:g} x +-{half[k, 1]:g} mm){hint}"
        )
    n_fin = finite.sum(1)
    metres = (n_fin >= 2) & (tiny | ~finite).all(1) & (out == "")
    for f in np.flatnonzero(metres):
        out[f] = (
            f"all {n_fin[f]} spots lie within {1e-3 * half.max():g} mm of their detector "
            "centres (1000x too small: metres written as mm?)"
        )
    return out


def _prepare(
    layout, sd, sb, uv, *, start, fixed, prior_mean, prior_sigma, bad_input, search_range, max_iter
) -> tuple[_Frames, NDArray[np.int64]]:
    n_frames = uv.shape[0]
    free = free_mask(fixed)
    start_arr = np.asarray(layout.body_nominal if start is None else start, dtype=float)
    if start_arr.shape not in ((6,), (n_frames, 6)):
        raise ShapeError(f"start: expected shape (6,) or ({n_frames}, 6), got {start_arr.shape}")
    start_pose = np.broadcast_to(start_arr, (n_frames, 6)).copy()
    nonfinite = ~np.isfinite(start_pose).all(-1)
    if nonfinite.any():
        raise InputError(
            f"start: expected finite poses, got NaN/inf in row(s) "
            f"{np.flatnonzero(nonfinite)[:10].tolist()}"
        )
    pm = np.zeros(6) if prior_mean is None else np.asarray(prior_mean, dtype=float)
    ps = np.full(6, np.inf) if prior_sigma is None else np.asarray(prior_sigma, dtype=float)
    if pm.shape != (6,) or ps.shape != (6,):
        raise ShapeError(
            f"prior_mean and prior_sigma: expected shape (6,) each, got {pm.shape}, {ps.shape}"
        )
    if np.any(ps <= 0) or np.any(np.isnan(ps)):
        raise InputError("prior_sigma: expected 6 values > 0 (inf for no prior)")
    prior_isig = np.where(np.isfinite(ps), 1.0 / ps, 0.0)
    has_prior = prior_isig > 0
    sigma = np.sqrt(layout.noise_mm[sd] ** 2 + layout.resolution_mm[sd] ** 2 / 12.0)
    sigma = np.where(sigma > 0, sigma, 1e-6)  # noise-free config: weights stay finite

    infinite = np.isinf(uv).any(axis=(1, 2))
    given_bad = np.zeros(n_frames, bool) if bad_input is None else np.asarray(bad_input, bool)
    if given_bad.shape != (n_frames,):
        raise ShapeError(f"bad_input: expected shape ({n_frames},), got {given_bad.shape}")
    implausible = _implausible(layout, sd, np.where(np.isinf(uv), np.nan, uv), sigma)
    bad = infinite | given_bad | (implausible != "")
    finite = np.isfinite(uv).all(-1)
    valid = finite & ~bad[:, None]
    n_spots = finite.sum(1)  # reported as given, also for bad frames
    status = np.full(n_frames, "ok", dtype=object)
    message = np.full(n_frames, "", dtype=object)
    n_info = 2 * valid.sum(1) + has_prior.sum() + (~free).sum()
    no_constraints = int((~free).sum() + has_prior.sum()) == 0
    under = ~bad & ((n_info < 6) | ((valid.sum(1) < 3) & no_constraints))
    status[bad] = "bad-input"
    message[implausible != ""] = implausible[implausible != ""]
    message[infinite] = "infinite spot coordinate"
    status[under] = "underdetermined"
    n_valid = valid.sum(1)
    for f in np.flatnonzero(under):
        message[f] = (
            "no spot on any detector"
            if n_valid[f] == 0
            else f"{n_valid[f]} spot(s): too few to fix the 6 pose components"
            + ("" if no_constraints else " with the given constraints")
        )
    frames = _Frames(
        layout=layout,
        sd=sd,
        sb=sb,
        uv=np.where(valid[..., None], uv, np.nan),
        valid=valid,
        sigma=sigma,
        start=start_pose,
        free=free,
        prior_mean=pm,
        prior_isig=prior_isig,
        search_range=search_range,
        max_iter=max_iter,
        solvable=~bad & ~under,
        status=status,
        message=message,
    )
    return frames, n_spots.astype(np.int64)


# --------------------------------------------------------------------------- methods


def _consistent_candidates(p: _Frames, kind: str):
    """Candidate poses of Eq. 6-11 (:mod:`.candidates`) that every detector's
    spots agree with (chi^2 within the best's + max(25, best))."""
    recon = reconstruct_candidates(p.layout, p.sd, p.sb, p.uv, p.valid & p.solvable[:, None])
    cand, has = candidate_poses(p.layout, p.sd, p.uv, recon, p.n, p.start, kind, p.search_range)
    pf, pc = np.nonzero(has)
    chi_c = np.full(has.shape, np.inf)
    if pf.size:
        chi_c[pf, pc] = p.lm(pf, cand[pf, pc], 0).chi2
    with np.errstate(invalid="ignore"):
        best_chi = chi_c.min(1, initial=np.inf)
        has &= chi_c <= best_chi[:, None] + np.maximum(_CHI2_ALT, best_chi[:, None])
    return recon, cand, has


def _closed_form_pose(p: _Frames, kind: str, uv: FloatArray, ref: FloatArray, rows):
    """The ``rigid`` / ``paper`` estimate of frames ``rows`` from spots ``uv``
    (F', S, 2), on the branch of Eq. 9-11 nearest ``ref`` (F', 6): the estimator
    as a function of the spots, for its Jacobian."""
    valid = p.valid[rows] & np.isfinite(uv).all(-1)
    recon = reconstruct_candidates(p.layout, p.sd, p.sb, uv, valid)
    n = uv.shape[0]
    cand, has = candidate_poses(p.layout, p.sd, uv, recon, n, ref, kind, p.search_range)
    pose = np.where(has[:, :1], cand[:, 0], np.nan)
    got = has[:, 0]
    if len(recon) > 1:
        joint = joint_fit(p.layout, p.sd, uv, recon, pose, got, kind)
        pose = np.where(np.isfinite(joint).all(-1)[:, None], joint, pose)
    return pose


#: Noise draws of the propagation of the closed-form methods' covariance: the
#: sigma is estimated to 1/sqrt(2 K) = 9 % (K = 64).
_PROPAGATION_DRAWS = 64


def _propagated_covariance(p: _Frames, kind: str, pose: FloatArray, got) -> FloatArray:
    """Covariance (mm, deg) of the ``rigid`` / ``paper`` estimate: the spot noise
    propagated through the method itself.

    The method is not linear at the noise level (Eq. 9-11 on nearly parallel
    beams sits close to a double root, where the solution moves as the square
    root of the distances' error), so a Jacobian would understate it: a
    parametric bootstrap is used instead. The spots predicted at the estimate
    get ``K`` noise draws (the configured noise with its quantisation
    variance), the whole method is run on each, and the covariance of the K
    estimates (less draws that jumped to another branch, beyond 5 robust
    sigma) is reported. The same draws (seed 0) serve every frame, so a
    frame's sigma does not depend on the other frames (chunking-invariant).
    """
    cov = np.full((p.n, 6, 6), np.nan)
    rows = np.flatnonzero(got)
    if rows.size == 0:
        return cov
    k = _PROPAGATION_DRAWS
    pred, _, _, _ = p.layout.predict(pose[rows], p.sd, p.sb)
    mask = p.valid[rows]
    base = np.where(mask[..., None], pred, np.nan)  # (n, S, 2)
    noise = np.random.default_rng(0).standard_normal((k, p.sd.size, 2)) * p.sigma[None, :, None]
    draws = (base[:, None] + noise[None]).reshape(rows.size * k, p.sd.size, 2)
    ref = np.repeat(pose[rows], k, axis=0)
    est = _closed_form_pose(p, kind, draws, ref, np.repeat(rows, k))
    d = est - ref
    d[:, 3:] = wrap_deg(d[:, 3:])
    d = d.reshape(rows.size, k, 6)
    fine = np.isfinite(d).all(-1)
    # draws that jump to another branch of Eq. 9-11 (a mirror solution of one
    # detector: mm and degrees away) are not noise around this estimate; they
    # are dropped (beyond 5 robust sigma, MAD) so that the sigma describes the
    # branch the estimate is on. A frame whose own estimate took a wrong branch
    # fails the fit test instead (poor-fit).
    with np.errstate(invalid="ignore"):
        dn = np.where(fine[..., None], d, np.nan)
        med = np.nanmedian(dn, axis=1)
        mad = 1.4826 * np.nanmedian(np.abs(dn - med[:, None]), axis=1)
        core = np.abs(dn - med[:, None]) <= 5.0 * np.maximum(mad, 1e-12)[:, None]
    fine &= core.all(-1)
    n_fine = fine.sum(1)
    d = np.where(fine[..., None], d, 0.0)
    mean = d.sum(1) / np.maximum(n_fine, 1)[:, None]
    c = d - mean[:, None]
    c = np.where(fine[..., None], c, 0.0)
    acc = np.einsum("nki,nkj->nij", c, c) / np.maximum(n_fine - 1, 1)[:, None, None]
    # a frame whose draws mostly have no real solution of Eq. 9-11 has no sigma
    enough = n_fine >= k // 2
    cov[rows[enough]] = acc[enough]
    return cov


def _solve_closed_form(p: _Frames, kind: str, propagate: bool = True) -> _Solved:
    """``rigid`` and ``paper``: the first consistent candidate (the nearest the
    start), then one fit over every detector's reconstructed points (``rigid``:
    Umeyama; ``paper``: Eq. 15-17). The covariance is that of the method itself
    (:func:`_propagated_covariance`), not the ML Fisher bound."""
    recon, cand, has = _consistent_candidates(p, kind)
    pose = np.full((p.n, 6), np.nan)
    alternatives: dict[int, FloatArray] = {}
    first = np.argmax(has, axis=1)
    got = p.solvable & has.any(1)
    pose[got] = cand[got, first[got]]
    if len(recon) > 1:
        joint = joint_fit(p.layout, p.sd, p.uv, recon, pose, got, kind)
        pose = np.where(np.isfinite(joint).all(-1)[:, None], joint, pose)
    nocand = p.solvable & ~got
    p.status[nocand] = "underdetermined"
    p.message[nocand] = "no detector with 3 spots and a real solution of Eq. 9-11"
    for f in np.flatnonzero(got & (has.sum(1) > 1)):
        others = [k for k in np.flatnonzero(has[f]) if k != first[f]]
        alternatives[int(f)] = cand[f, others]
        p.status[f] = "ambiguous"
        p.message[f] = f"{has[f].sum()} solutions of Eq. 9-11 fit the spots"
    at = np.where(got[:, None], pose, p.layout.body_nominal)
    sol = p.lm(np.arange(p.n), at, 0)
    chi2 = np.full(p.n, np.nan)
    chi2[got] = sol.chi2[got]
    if not propagate:
        # no sigma rather than another method's: the propagation costs K = 64 runs
        cov = np.full((p.n, 6, 6), np.nan)
        return _Solved(
            pose,
            chi2,
            np.zeros(p.n, dtype=np.int64),
            sol.jtj,
            alternatives,
            covariance=cov,
            sigma_source="none",
        )
    cov = _propagated_covariance(p, kind, pose, got)
    return _Solved(pose, chi2, np.zeros(p.n, dtype=np.int64), sol.jtj, alternatives, covariance=cov)


def _solve_rigid(p: _Frames, init: str) -> _Solved:
    return _solve_closed_form(p, "rigid")


def _solve_paper(p: _Frames, init: str) -> _Solved:
    return _solve_closed_form(p, "paper")


def _solve_ml(p: _Frames, init: str) -> _Solved:
    return _ml_from_start(p) if init == "start" else _ml_from_candidates(p)


def _subset(p: _Frames, rows) -> _Frames:
    """The frames ``rows`` of ``p`` as their own problem (status, message copied)."""
    from dataclasses import replace

    return replace(
        p,
        uv=p.uv[rows],
        valid=p.valid[rows],
        start=p.start[rows],
        solvable=p.solvable[rows],
        status=p.status[rows].copy(),
        message=p.message[rows].copy(),
    )


def _chi2_max(p: _Frames, p_min: float) -> FloatArray:
    """The largest chi^2 that passes the fit test (p-value >= ``p_min``) per frame."""
    dof = _dof(p)
    if p_min <= 0.0:
        return np.full(p.n, np.inf)
    values, inv = np.unique(dof, return_inverse=True)  # a few distinct dof
    return np.where(values > 0, chdtri(np.maximum(values, 1), p_min), np.inf)[inv]


def _ml_track(
    p: _Frames, frame_no, p_min: float, track_from
) -> tuple[_Solved, NDArray[np.bool_], tuple[FloatArray, int]]:
    """Tracking: each solvable frame by LM from the previous frame's accepted pose
    (:class:`.lm.Tracker`); a frame with no accepted previous frame (the first,
    after a gap, after a frame without a good pose) or whose tracked fit is
    poor (chi^2 p-value below ``min(p_min, TRACK_P_VALUE_MIN)``), misses a
    detector or leaves the search range is solved as ``init="rigid"`` does,
    alone. A pose is accepted (seeds the next frame) if its fit passes that test
    before any robust re-solve. Returns the solution, the frames that fell back, and the last
    accepted (pose, frame number)."""
    n = p.n
    chi2_max = _chi2_max(p, min(p_min, TRACK_P_VALUE_MIN))
    problem = LmProblem(
        p.layout,
        p.sd,
        p.sb,
        p.uv,
        p.valid,
        p.sigma,
        p.start,
        p.free,
        p.prior_mean,
        p.prior_isig,
        p.max_iter,
    )
    tracker = Tracker(problem, frame_no, chi2_max, p.solvable, p.search_range)
    if track_from is None:
        seed, seed_frame = np.asarray(p.layout.body_nominal, dtype=float), _NO_FRAME
    else:
        seed, seed_frame = np.asarray(track_from[0], dtype=float), int(track_from[1])
    s_n = p.sd.size
    pose = np.full((n, 6), np.nan)
    chi2 = np.full(n, np.nan)
    iters = np.zeros(n, dtype=np.int64)
    jtj = np.zeros((n, 6, 6))
    predicted = np.full((n, s_n, 2), np.nan)
    inside = np.zeros((n, s_n), dtype=bool)
    alternatives: dict[int, FloatArray] = {}
    tracked = np.zeros(n, dtype=bool)
    fell_back = np.zeros(n, dtype=bool)
    i = 0
    while i < n:
        stop, seed, seed_frame = tracker.run(i, seed, seed_frame)
        tracked[i:stop] = p.solvable[i:stop]
        if stop >= n:
            break
        sub = _subset(p, [stop])
        s = _ml_from_candidates(sub)
        p.status[stop], p.message[stop] = sub.status[0], sub.message[0]
        pose[stop], chi2[stop], iters[stop], jtj[stop] = (
            s.pose[0],
            s.chi2[0],
            s.iterations[0],
            s.jtj[0],
        )
        if 0 in s.alternatives:
            alternatives[stop] = s.alternatives[0]
        if np.isfinite(s.pose[0]).all():
            pr, _, ins, _ = p.layout.predict(s.pose[0:1], p.sd, p.sb)
            predicted[stop] = np.where(p.valid[stop][:, None], pr[0], np.nan)
            inside[stop] = ins[0] & p.valid[stop]
        fell_back[stop] = True
        good = bool(_good(sub.status)[0]) and bool(np.isfinite(s.chi2[0]))
        if good and s.chi2[0] <= chi2_max[stop]:
            seed, seed_frame = s.pose[0].copy(), int(frame_no[stop])
        else:
            seed_frame = _NO_FRAME
        i = stop + 1
    rows = np.flatnonzero(tracked)
    pose[rows], chi2[rows], iters[rows] = (
        tracker.pose[rows],
        tracker.chi2[rows],
        tracker.iterations[rows],
    )
    jtj[rows] = tracker.jtj[rows]
    predicted[rows], inside[rows] = tracker.uv_mm[rows], tracker.inside[rows]
    _flag_exact_tracked(p, rows[_dof(p)[rows] == 0], pose, alternatives)
    solved = _Solved(pose, chi2, iters, jtj, alternatives, (predicted, inside))
    return solved, fell_back, (seed, seed_frame)


def _flag_exact_tracked(p: _Frames, rows, pose: FloatArray, alternatives: dict) -> None:
    """Tracked frames with dof 0: the pose nearest the previous frame is kept (the
    subreflector does not jump between roots), but the other roots that fit the spots
    as exactly are listed and the frame is ``ambiguous``, not ``ok``."""
    rows = [int(f) for f in rows if np.isfinite(pose[f]).all() and p.status[f] == "ok"]
    if not rows:
        return
    sub = _subset(p, rows)
    s = _ml_from_candidates(sub)
    for j, f in enumerate(rows):
        found = [s.pose[j], *s.alternatives.get(j, [])]
        others = [
            q
            for q in found
            if np.isfinite(q).all()
            and (
                np.abs(q[:3] - pose[f, :3]).max() > _SAME_MM * 1e3
                or np.abs(wrap_deg(q[3:] - pose[f, 3:])).max() > _SAME_DEG * 1e3
            )
        ]
        if others:
            alternatives[f] = np.array(others)
            p.status[f] = "ambiguous"
            p.message[f] = (
                f"{len(others) + 1} poses fit the spots exactly (3 spots, dof 0); the one "
                "nearest the previous frame is given"
            )


def _ml_from_start(p: _Frames) -> _Solved:
    """The monitoring path: one start per frame (the previous pose), no
    candidate bookkeeping; the predicted spots come from the solver itself."""
    pose = np.full((p.n, 6), np.nan)
    chi2 = np.full(p.n, np.nan)
    iters = np.zeros(p.n, dtype=np.int64)
    rows = np.flatnonzero(p.solvable)
    jtj = np.zeros((p.n, 6, 6))
    predicted = np.full((p.n, p.sd.size, 2), np.nan)
    pred_inside = np.zeros((p.n, p.sd.size), dtype=bool)
    if rows.size:
        sol = p.lm(rows, p.start[rows], p.max_iter, want_pred=True)
        fine = np.isfinite(sol.chi2) & within(sol.body2antenna, p.start[rows], p.search_range)
        keep = rows[fine]
        pose[keep], chi2[keep] = sol.body2antenna[fine], sol.chi2[fine]
        iters[keep], jtj[keep] = sol.iterations[fine], sol.jtj[fine]
        predicted[keep] = sol.uv_mm[fine]
        pred_inside[keep] = sol.inside[fine]
        lost = rows[~fine]
        p.status[lost] = "outside"
        p.message[lost] = "no pose near the start puts every measured beam on its detector"
    alternatives: dict[int, FloatArray] = {}
    # An exactly determined frame (dof 0: three spots on one detector, the paper's case)
    # fits every root of Eq. 9-11 exactly, so the fit cannot tell the start's basin from
    # another: those frames get the candidate search, which names the alternatives
    # (docs/psd.md: Table 2 has four). Otherwise "ok" would be said of whichever root
    # lies nearest the start (on Table 2, (3.15, 2.26) deg instead of the true (3, 2)).
    exact = np.flatnonzero(p.solvable & (_dof(p) == 0) & np.isfinite(chi2))
    if exact.size:
        sub = _subset(p, exact)
        s = _ml_from_candidates(sub)
        for j, f in enumerate(exact):
            if j not in s.alternatives or not np.isfinite(s.pose[j]).all():
                continue
            # the search's own pick (ties: nearest the start) with the others beside it
            alternatives[int(f)] = s.alternatives[j]
            p.status[f], p.message[f] = sub.status[j], sub.message[j]
            pose[f], chi2[f], iters[f], jtj[f] = s.pose[j], s.chi2[j], s.iterations[j], s.jtj[j]
            pr, _, ins, _ = p.layout.predict(s.pose[j : j + 1], p.sd, p.sb)
            predicted[f] = np.where(p.valid[f][:, None], pr[0], np.nan)
            pred_inside[f] = ins[0] & p.valid[f]
    return _Solved(pose, chi2, iters, jtj, alternatives, (predicted, pred_inside))


def _ml_from_candidates(p: _Frames) -> _Solved:
    """ML from every consistent candidate of Eq. 6-11, or from the start pose
    where there is none; the lowest chi^2 wins (ties: nearest the start), the
    other minima within chi^2 + 25 are the alternatives."""
    _, cand, has = _consistent_candidates(p, "rigid")
    n_frames = p.n
    pose = np.full((n_frames, 6), np.nan)
    chi2 = np.full(n_frames, np.nan)
    iters = np.zeros(n_frames, dtype=np.int64)
    alternatives: dict[int, FloatArray] = {}
    no_cand = ~has.any(1)
    starts = np.concatenate([cand, p.start[:, None]], axis=1)  # (F, C+1, 6)
    use = np.concatenate([has, no_cand[:, None]], axis=1) & p.solvable[:, None]
    c = starts.shape[1]
    pf, pc = np.nonzero(use)
    p_all = np.full((n_frames, c, 6), np.nan)
    chi_all = np.full((n_frames, c), np.inf)
    it_all = np.zeros((n_frames, c), dtype=np.int64)
    jtj = np.zeros((n_frames, 6, 6))
    if pf.size:
        sol = p.lm(pf, starts[pf, pc], p.max_iter)
        p_all[pf, pc], chi_all[pf, pc], it_all[pf, pc] = sol.body2antenna, sol.chi2, sol.iterations
    in_range = within(p_all, p.start[:, None], p.search_range)
    chi_all = np.where(in_range, chi_all, np.inf)
    fr = np.arange(n_frames)
    # among minima of equal chi^2 (exactly determined frames: every
    # solution fits), take the one nearest the start pose
    with np.errstate(invalid="ignore"):
        low = chi_all.min(1, initial=np.inf)[:, None]
        tie = chi_all <= low + 1e-6 * (1.0 + low)
    near = np.abs(p_all[..., :3] - p.start[:, None, :3]).sum(-1) + np.abs(
        wrap_deg(p_all[..., 3:] - p.start[:, None, 3:])
    ).sum(-1)
    best = np.argmin(np.where(tie, near, np.inf), axis=1)
    ok_f = p.solvable & np.isfinite(chi_all[fr, best])
    pose[ok_f] = p_all[fr, best][ok_f]
    chi2[ok_f] = chi_all[fr, best][ok_f]
    iters[ok_f] = it_all[fr, best][ok_f]
    if pf.size:
        sel = (pc == best[pf]) & ok_f[pf]
        jtj[pf[sel]] = sol.jtj[sel]
    failed = p.solvable & ~ok_f
    p.status[failed] = "outside"
    p.message[failed] = "no start pose puts every measured beam on its detector"
    with np.errstate(invalid="ignore"):
        close = (chi_all - chi_all[fr, best][:, None] < _CHI2_ALT) & np.isfinite(chi_all)
    for f in np.flatnonzero(ok_f & (close.sum(1) > 1)):
        alts: list[np.ndarray] = []
        for k in np.flatnonzero(close[f]):
            q = p_all[f, k]
            dist_mm = np.abs(q[:3] - pose[f, :3]).max()
            dist_deg = np.abs(wrap_deg(q[3:] - pose[f, 3:])).max()
            distinct = dist_mm > _SAME_MM * 1e3 or dist_deg > _SAME_DEG * 1e3
            if distinct and all(np.abs(q - a).max() > 1e-3 for a in alts):
                alts.append(q)
        if alts:
            alternatives[int(f)] = np.array(alts)
            p.status[f] = "ambiguous"
            p.message[f] = f"{len(alts) + 1} poses fit the spots equally well"
    return _Solved(pose, chi2, iters, jtj, alternatives)


_METHODS = {"ml": _solve_ml, "rigid": _solve_rigid, "paper": _solve_paper}


def _covariance(p: _Frames, pose: FloatArray, jtj: FloatArray) -> FloatArray:
    """Inverse Fisher information in (mm, deg); marks rank-deficient frames."""
    n_frames, free = p.n, p.free
    have = np.isfinite(pose).all(-1)
    jtj_free = jtj[:, free][:, :, free]
    scale = np.sqrt(np.maximum(np.einsum("nii->ni", jtj_free), 1e-300))
    normed = jtj_free / scale[:, :, None] / scale[:, None, :]
    # Invert the normalised (unit-diagonal) Fisher matrix, better conditioned
    # than the raw one, and take its Frobenius condition number
    # ||N|| ||N^-1|| (between the 2-norm condition and sqrt(6) times it: the
    # rank test below needs no more, and it costs no eigenvalue solve).
    k_free = int(free.sum())
    n_inv = np.full_like(normed, np.nan)
    if have.any():
        n_inv[:] = inverse(np.where(have[:, None, None], normed, np.eye(k_free)))
    with np.errstate(invalid="ignore", over="ignore"):
        cond = np.sqrt((normed * normed).sum((1, 2)) * (n_inv * n_inv).sum((1, 2)))
    cond = np.where(have & np.isfinite(cond), cond, np.inf)
    deficient = have & (cond > _COND_MAX) & (p.status != "bad-input")
    p.status[deficient] = "underdetermined"
    p.message[deficient] = "rank-deficient: some pose component is not observed"
    good_rank = have & ~deficient
    inv = np.where(good_rank[:, None, None], n_inv / scale[:, :, None] / scale[:, None, :], np.nan)
    units = np.where(np.arange(6) < 3, 1.0, 1.0 / _DEG)[free]
    inv = inv * units[None, :, None] * units[None, None, :]
    if free.all():
        cov_full = inv
    else:
        cov_full = np.zeros((n_frames, 6, 6))
        cov_full[np.ix_(np.arange(n_frames), np.flatnonzero(free), np.flatnonzero(free))] = inv
    return np.where(have[:, None, None], cov_full, np.nan)


def _good(status) -> NDArray[np.bool_]:
    return (status == "ok") | (status == "ambiguous")


def _dof(p: _Frames) -> NDArray[np.int64]:
    """Degrees of freedom of each frame's chi^2 (spot rows + prior rows - free DOFs)."""
    n_prior = int((p.prior_isig > 0).sum())
    return np.maximum(2 * p.valid.sum(1) + n_prior - int(p.free.sum()), 0).astype(np.int64)


def _p_value(chi2: FloatArray, dof: NDArray[np.int64]) -> FloatArray:
    with np.errstate(invalid="ignore"):
        pv = chdtrc(np.maximum(dof, 1), np.where(np.isfinite(chi2), chi2, np.nan))
    return np.where((dof > 0) & np.isfinite(chi2), pv, np.nan)


def _robust(p: _Frames, s: _Solved, p_min: float, max_rejected: int) -> NDArray[np.object_]:
    """Drop the spot(s) that spoil a poor fit, where redundancy allows (``ml``).

    For each frame whose p-value is below ``p_min`` and which keeps at least
    one degree of freedom without a spot, every valid spot is left out in
    turn (LM from the current pose) and the one whose removal lowers chi^2
    most is dropped; repeated up to ``max_rejected`` times. The drops are kept
    only if the reduced fit passes (p >= ``p_min``); then ``p.valid``, the
    pose, chi^2 and ``J^T J`` are those of the reduced fit. Returns the
    rejected slots per frame (``"detector/beam"``, ``;``-joined).
    """
    rejected = np.full(p.n, "", dtype=object)
    dof = _dof(p)
    pv = _p_value(s.chi2, dof)
    cand = _good(p.status) & (pv < p_min) & (dof >= 3)
    cand &= np.isfinite(s.pose).all(-1)
    rows = np.flatnonzero(cand)
    if rows.size == 0 or max_rejected < 1:
        return rejected
    mask = p.valid[rows].copy()
    pose = s.pose[rows].copy()
    chi2 = s.chi2[rows].copy()
    jtj = s.jtj[rows].copy()
    dropped: list[list[int]] = [[] for _ in rows]
    active = np.ones(rows.size, dtype=bool)
    n_prior = int((p.prior_isig > 0).sum())
    for _ in range(max_rejected):
        dof_now = 2 * mask.sum(1) + n_prior - int(p.free.sum())
        active &= dof_now - 2 >= 1
        fr, sl = np.nonzero(mask & active[:, None])
        if fr.size == 0:
            break
        m = mask[fr].copy()
        m[np.arange(fr.size), sl] = False
        problem = LmProblem(
            p.layout,
            p.sd,
            p.sb,
            p.uv[rows[fr]],
            m,
            p.sigma,
            pose[fr],
            p.free,
            p.prior_mean,
            p.prior_isig,
            p.max_iter,
        )
        sol = lm(problem)
        loo = np.full(mask.shape, np.inf)
        fine = np.isfinite(sol.chi2) & within(sol.body2antenna, p.start[rows[fr]], p.search_range)
        loo[fr[fine], sl[fine]] = sol.chi2[fine]
        best = np.argmin(loo, axis=1)
        improved = active & np.isfinite(loo[np.arange(rows.size), best])
        for i in np.flatnonzero(improved):
            j = np.flatnonzero((fr == i) & (sl == best[i]))[0]
            mask[i, best[i]] = False
            pose[i], chi2[i], jtj[i] = sol.body2antenna[j], sol.chi2[j], sol.jtj[j]
            dropped[i].append(int(best[i]))
        active &= improved
        dof_new = 2 * mask.sum(1) + n_prior - int(p.free.sum())
        passed = _p_value(chi2, dof_new) >= p_min
        active &= ~passed
    dof_new = 2 * mask.sum(1) + n_prior - int(p.free.sum())
    passed = _p_value(chi2, dof_new) >= p_min
    for i in np.flatnonzero(passed):
        f = rows[i]
        p.valid[f] = mask[i]
        p.uv[f] = np.where(mask[i][:, None], p.uv[f], np.nan)
        s.pose[f], s.chi2[f], s.jtj[f] = pose[i], chi2[i], jtj[i]
        rejected[f] = ";".join(
            f"{p.layout.detector_names[p.sd[k]]}/{p.layout.beam_names[p.sb[k]]}" for k in dropped[i]
        )
    return rejected


def _finish(
    p: _Frames, s: _Solved, n_spots, method: str, p_min: float, max_rejected: int
) -> PoseResult:
    """Robust re-solve (``ml``), covariance and rank check, residual RMS, the
    outside check at the solution and the fit test (``poor-fit``)."""
    rejected = np.full(p.n, "", dtype=object)
    dof = _dof(p)
    pv = _p_value(s.chi2, dof)
    with np.errstate(invalid="ignore"):
        any_poor = bool(np.any(pv < p_min))
    if method == "ml" and any_poor and max_rejected > 0:
        rejected = _robust(p, s, p_min, max_rejected)
        dof = _dof(p)
        if (rejected != "").any():
            moved = np.flatnonzero(rejected != "")
            if s.predicted is not None:  # those poses moved: predict them again
                pred, inside = s.predicted[0].copy(), s.predicted[1].copy()
                for f in moved:  # frame by frame: the same numbers in any chunk
                    pr, _, ins, _ = p.layout.predict(s.pose[f : f + 1], p.sd, p.sb)
                    pred[f], inside[f] = pr[0], ins[0]
                s.predicted = (pred, inside)
            for f in moved:
                s.alternatives.pop(int(f), None)
                if p.status[f] == "ambiguous":
                    p.status[f], p.message[f] = "ok", ""
    pose = s.pose
    have = np.isfinite(pose).all(-1)
    cov = _covariance(p, pose, s.jtj)
    if s.covariance is not None:
        cov = np.where(np.isfinite(cov).all((-1, -2))[:, None, None], s.covariance, np.nan)
    if s.predicted is not None:  # from the solver itself (the start path)
        pred, inside = s.predicted
    else:
        pred, _, inside, _ = p.layout.predict(
            np.where(have[:, None], pose, p.layout.body_nominal), p.sd, p.sb
        )
    valid = p.valid
    res = np.where(valid[..., None], pred - p.uv, np.nan)
    sq = np.where(valid[..., None], res, 0.0) ** 2
    n_used = valid.sum(1)
    rms = np.sqrt(sq.reshape(p.n, -1).sum(1) / np.maximum(2 * n_used, 1))
    rms = np.where(have & (n_used > 0), rms, np.nan)
    off = have & (valid & ~inside).any(1)
    p.status[off] = "outside"
    p.message[off] = "a measured beam's spot is predicted off its detector"
    chi2 = np.where(have, s.chi2, np.nan)
    pv = _p_value(chi2, dof)
    with np.errstate(invalid="ignore"):
        poor = _good(p.status) & (pv < p_min)
    p.status[poor] = "poor-fit"
    for f in np.flatnonzero(poor):
        why = (
            "no spot could be dropped to fit (too little redundancy)"
            if method == "ml" and dof[f] < 3
            else f"dropping up to {max_rejected} spot(s) did not fit either"
            if method == "ml"
            else "robust re-solving is done by method 'ml' only"
        )
        p.message[f] = (
            f"chi2 {chi2[f]:.4g} on {dof[f]} degrees of freedom, p = {pv[f]:.3g} "
            f"< {p_min:g}: the spots do not fit the model and their noise; {why}"
        )
    for f in np.flatnonzero((rejected != "") & (p.status == "ok")):
        p.message[f] = f"spot(s) {rejected[f]} rejected (robust re-solve: the rest fit)"
    pose[p.status == "underdetermined"] = np.nan
    pose[p.status == "bad-input"] = np.nan
    chi2 = np.where(np.isfinite(pose).all(-1), chi2, np.nan)
    pv = np.where(np.isfinite(pose).all(-1), pv, np.nan)
    return PoseResult(
        pose,
        cov,
        rms,
        chi2,
        n_spots,
        p.status,
        s.iterations,
        s.alternatives,
        p.message,
        method=method,
        dof=dof,
        p_value=pv,
        rejected=rejected,
        sigma_source=s.sigma_source or ("fisher" if s.covariance is None else "propagated"),
    )


# --------------------------------------------------------------------------- public


def solve_poses(
    layout: Layout,
    spots: SpotFrames | Mapping[str, ArrayLike] | ArrayLike,
    slot_beam: ArrayLike | None = None,
    uv_mm: ArrayLike | None = None,
    *,
    method: Method = "ml",
    start: ArrayLike | None = None,
    fixed: Sequence[str] = (),
    prior_mean: ArrayLike | None = None,
    prior_sigma: ArrayLike | None = None,
    bad_input: ArrayLike | None = None,
    search_range: tuple[float, float] = (50.0, 10.0),
    init: Literal["rigid", "start", "track"] = "rigid",
    max_iter: int = 50,
    p_value_min: float | None = None,
    max_rejected: int = 2,
    propagate_sigma: bool = True,
    track_from: tuple[ArrayLike, int] | None = None,
) -> PoseResult:
    """Solve the body pose ``body2antenna`` of every frame.

    Three forms of the spots::

        solve_poses(layout, frames)                  # a SpotFrames
        solve_poses(layout, columns)                 # spots-table columns (simulate_spots)
        solve_poses(layout, slot_det, slot_beam, uv) # bare arrays

    Parameters
    ----------
    layout : Layout
    spots : SpotFrames, mapping of columns, or array_like of int, shape (S,)
        The frames (their ``bad`` frames become ``bad-input`` with their
        message), the columns of a spots table (docs/formats.md, converted with
        :func:`.data.spots_to_frames`), or the detector index of each slot.
    slot_beam : array_like of int, shape (S,), optional
        Array form only: the beam index of each slot.
    uv_mm : array_like, shape (F, S, 2), optional
        Array form only: measured spots (mm); NaN where a slot is not observed.
    method : {"ml", "rigid", "paper"}
        ``paper``: Eq. 6-11 then the linearised fit of Eq. 15-17; ``rigid``:
        Eq. 6-11 then an exact rigid fit; ``ml``: maximum likelihood on the 2D
        spots (module docstring).
    start : array_like, shape (6,) or (F, 6), optional
        Starting / reference pose (mm, deg: previous frame, a guess); default
        the nominal body pose. ``ml`` with ``init="rigid"`` also starts from
        every ``rigid`` candidate.
    fixed : sequence of str, or array_like of bool, shape (6,)
        Pose components held exactly at their ``start`` value (default start:
        the nominal body pose): names (``"z_mm"``, ``"rz_deg"``) or a mask of 6
        (True = fixed). ``ml`` only; ``rigid`` and ``paper`` estimate all six.
    prior_mean, prior_sigma : array_like, shape (6,), optional
        Gaussian prior on the pose (mm, deg); ``inf`` sigma for none.
    bad_input : array_like of bool, shape (F,), optional
        Array form: frames already known to be bad (from the data conversion).
    search_range : (float, float)
        (mm, deg). Solutions farther than this from ``start`` (or the nominal
        pose) are not physical for a subreflector and are discarded (beams
        continue past their crossing point, so the spot equations also have
        solutions far behind it).
    init : {"rigid", "start", "track"}
        ``ml`` only. ``"rigid"``: start from every solution of Eq. 9-11 that the
        spots agree with (finds alternative minima: ``ambiguous``); ``"start"``:
        start from ``start`` alone (no ambiguity check); ``"track"``: each frame
        from the previous frame's solution (frames in time order), falling back
        to ``"rigid"`` for a frame whose previous frame number has no accepted
        pose (the first frame, a gap, a bad or poor frame before it) or whose
        tracked fit is poor (chi^2 p-value below ``TRACK_P_VALUE_MIN`` = 1e-6,
        or ``p_value_min`` if lower: a wrong minimum or a bad spot, not noise),
        misses a detector or leaves the search range. A pose is accepted if its
        fit passes that test before the robust re-solve. On clean data the
        result is the ``"rigid"`` one to the convergence tolerance (a Newton
        decrement of 1e-8: 1e-4 sigma) without its ambiguity check between
        fallbacks; 40-130x faster on the telescope layout (docs/psd.md).
    max_iter : int
        Levenberg-Marquardt iterations at most (3-5 are typical).
    p_value_min : float, optional
        Fit test threshold: a frame whose chi^2 p-value is below it is
        ``poor-fit`` (after the robust re-solve); default the layout's
        ``poor_fit_p_value`` (configured, 1e-3).
    max_rejected : int
        ``ml``: spots the robust re-solve may drop per frame (0: none).
    propagate_sigma : bool
        ``rigid`` / ``paper``: propagate the spot noise through the method for its
        own covariance (a parametric bootstrap of 64 runs: about 25 frames/s on the
        telescope layout, against thousands without it). False: no sigma (NaN,
        ``sigma_source = "none"``), never the ML bound in its place.
    track_from : (array_like of shape (6,), int), optional
        ``init="track"``: the accepted pose (mm, deg) and frame number of the
        frame before these (a previous call's last; :class:`.batch.PoseProcessor`
        carries it). Default none: the first frame falls back.

    Returns
    -------
    PoseResult
        F frames: pose, covariance, residual, status (module docstring).

    Raises
    ------
    InputError
        An unknown method, init, fixed component or slot index.
    ShapeError
        Arrays of the wrong shape.
    """
    if method not in METHODS:
        raise InputError(f"method: expected one of {list(METHODS)}, got {method!r}")
    return _solve_poses(
        layout,
        spots,
        slot_beam,
        uv_mm,
        method=method,
        start=start,
        fixed=fixed,
        prior_mean=prior_mean,
        prior_sigma=prior_sigma,
        bad_input=bad_input,
        search_range=search_range,
        init=init,
        max_iter=max_iter,
        p_value_min=p_value_min,
        max_rejected=max_rejected,
        propagate_sigma=propagate_sigma,
        track_from=track_from,
    )[0]


def _solve_poses(
    layout,
    spots,
    slot_beam=None,
    uv_mm=None,
    *,
    method,
    start,
    fixed,
    prior_mean,
    prior_sigma,
    bad_input,
    search_range,
    init,
    max_iter,
    p_value_min,
    max_rejected,
    propagate_sigma,
    track_from,
):
    """:func:`solve_poses`, also returning the tracker's last accepted
    ``(pose, frame)`` (``track_from`` unchanged unless ``init="track"``) and
    the frames that fell back (None unless tracking)."""
    if method not in METHODS:
        raise InputError(f"method: expected one of {list(METHODS)}, got {method!r}")
    if init not in INITS:
        raise InputError(f"init: expected one of {list(INITS)}, got {init!r}")
    if track_from is not None:
        tp = np.asarray(track_from[0], dtype=float)
        if tp.shape != (6,) or not np.isfinite(tp).all():
            raise InputError(
                f"track_from: expected a finite pose of 6 and a frame, got {track_from!r}"
            )
        track_from = (tp, int(track_from[1]))
    frames: SpotFrames | None = None
    if isinstance(spots, Mapping):
        spots = spots_to_frames(layout, spots)
    if isinstance(spots, SpotFrames):
        if slot_beam is not None or uv_mm is not None or bad_input is not None:
            raise InputError(
                "solve_poses: give a SpotFrames alone, without slot_beam/uv_mm/bad_input"
            )
        frames = spots
        slot_det, slot_beam, uv_mm, bad_input = (
            frames.slot_det,
            frames.slot_beam,
            frames.uv_mm,
            frames.bad,
        )
    else:
        if slot_beam is None or uv_mm is None:
            raise InputError("solve_poses: the array form needs slot_det, slot_beam and uv_mm")
        slot_det = spots
    sd, sb, uv = _validate_slots(layout, slot_det, slot_beam, uv_mm)
    p_min = layout.poor_fit_p_value if p_value_min is None else float(p_value_min)
    if not 0.0 <= p_min < 1.0:
        raise InputError(f"p_value_min: expected a probability in [0, 1), got {p_min}")
    if isinstance(max_rejected, bool) or not isinstance(max_rejected, int | np.integer):
        raise InputError(f"max_rejected: expected an integer >= 0, got {max_rejected!r}")
    if uv.shape[0] == 0:  # nothing observed at all (every beam missed): an empty result
        return _empty_result(method), track_from, None
    p, n_spots = _prepare(
        layout,
        sd,
        sb,
        uv,
        start=start,
        fixed=fixed,
        prior_mean=prior_mean,
        prior_sigma=prior_sigma,
        bad_input=bad_input,
        search_range=search_range,
        max_iter=max_iter,
    )
    fell_back = None
    if method in ("rigid", "paper"):
        solved = _solve_closed_form(p, method, propagate=bool(propagate_sigma))
    elif init == "track":
        frame_no = frames.frame if frames is not None else np.arange(p.n, dtype=np.int64)
        solved, fell_back, track_from = _ml_track(p, frame_no, p_min, track_from)
    else:
        solved = _METHODS[method](p, init)
    result = _finish(p, solved, n_spots, method, p_min, int(max_rejected))
    if frames is not None:
        result.frame = frames.frame
        result.t_s = frames.t_s
        result.message = np.where(frames.bad, frames.message, result.message)
    return result, track_from, fell_back
