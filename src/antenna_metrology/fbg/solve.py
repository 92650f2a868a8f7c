"""Strains -> leg end nodes -> fixed-platform shift (Eq. 18) and 6-DOF pose, batched.

For a frame whose strains are all present the map is one constant matrix per
leg (precomputed). A NaN strain (broken or flagged sensor) selects that leg's
operator rebuilt without it, if the remaining sensors still condition the
strain model (``COND_UNOBSERVABLE``); otherwise the leg, and the platform pose,
get status ``unobservable`` and NaN values, never a silent number.

The platform's displacement is the rigid motion ``(dU, R1)`` in the global
(antenna) frame that carries the end nodes from their initial to their
displaced positions (Umeyama over the end nodes), the form Zhao et al. Eq. A1
uses: ``platform2antenna = (dU, R1) o platform2antenna_nominal``. The paper's
own figure is the mean of the end-node shifts (Eq. 18), returned too under a
distinct name (``mean_end_shift_mm``): it is not the rigid motion's translation.

Batch entry points: :func:`solve_platform` (a strain matrix),
:func:`solve_strain_table` (the long ``strains`` table with statuses and
optional elevations, what ``antmet fbg solve`` runs) and :func:`solve_readings`
(wavelengths and temperatures straight to the platform).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError, ShapeError
from ..frames import POSE_FIELDS, compose, pose_from_rt
from ..results import Result, jsonable
from .model import COND_UNOBSERVABLE, PlatformModel
from .sensors import (
    USABLE_STATUSES,
    SensorModel,
    strain_unit_hint,
    strains_from_wavelengths,
    temperature_histories,
)

__all__ = [
    "IDENTIFY_MARGIN_CHI2",
    "LEG_STATUSES",
    "PERSISTENT_DROP_P",
    "PLATFORM_STATUSES",
    "LegDeflection",
    "NoisePropagation",
    "PlatformResult",
    "elevation_plausibility",
    "leg_deflection",
    "pivot_strains",
    "propagate_noise",
    "solve_platform",
    "solve_readings",
    "solve_strain_table",
]

LEG_STATUSES = ("ok", "degraded", "inconsistent", "unobservable")
PLATFORM_STATUSES = ("ok", "degraded", "implausible", "unobservable")
FloatArray = NDArray[np.float64]
#: Leave-one-out names a grating only when removing it lowers the chi2 by at least
#: this much more than removing any other (a likelihood ratio of e^4.5, about 90:1).
IDENTIFY_MARGIN_CHI2 = 9.0
#: Once the run chi2 names a faulty grating, a frame that passed alone leaves it
#: out too when removing it lowers that frame's chi2 beyond chi2(1) at this level.
PERSISTENT_DROP_P = 0.01


@dataclass
class PlatformResult(Result):
    """Per-frame results of :func:`solve_platform` (F frames, J legs, m sensors).

    Two distinct platform figures: the **Eq. 18 mean end shift**
    (``mean_end_shift_mm``, the paper's number: the mean of the end-node
    shifts) and the **rigid 6-DOF pose** (``platform_displacement``, the rigid
    motion fitted to the end nodes, Eq. A1). They differ.

    Attributes
    ----------
    t_s : ndarray, shape (F,)
        Frame times (s); the frame index when none were given.
    end_shift_mm : ndarray, shape (F, J, 3)
        Each leg's end-node displacement, global frame (mm) (Eq. 14-15), the
        legs' free thermal elongation included when the temperature is known.
    end_rotation_deg : ndarray, shape (F, J, 3)
        Each leg's end-node rotation, small-rotation vector components about
        the global x, y, z (deg).
    leg_status : ndarray of str, shape (F, J)
        ``ok``; ``degraded`` (solved without a lost sensor, or without the
        grating the chi2 test identified: ``excluded_sensor``); ``inconsistent``
        (the chi2 test failed and no single grating explains it: NaN);
        ``unobservable`` (too few sensors: NaN).
    chi2 : ndarray, shape (F, J)
        Each leg's fit residual chi2 (of the sensors used), NaN without
        redundancy or without a noise model.
    chi2_dof : ndarray of int, shape (F, J)
        Its degrees of freedom (sensors used - 6).
    excluded_sensor : ndarray of str, shape (F, J)
        The grating left out by leave-one-out ("" for none), per frame or by
        the run test (a persistent fault).
    mean_end_shift_mm : ndarray, shape (F, 3)
        Eq. 18: the mean of the end-node shifts (mm); NaN unless every leg is solved.
    mean_end_shift_sigma_mm : ndarray, shape (F, 3)
        Its one-sigma from the configured read-out noise and the noise model's
        ``model_error_fraction`` (mm); NaN without a noise model.
    platform_displacement : ndarray, shape (F, 6)
        The rigid 6-DOF pose: the fixed platform's rigid motion ``(dU, R1)`` in the
        global (antenna) frame ``(x_mm, y_mm, z_mm, rx_deg, ry_deg, rz_deg)`` (Eq. A1):
        ``platform2antenna = compose(platform_displacement, platform2antenna_nominal)``.
    platform_displacement_sigma : ndarray, shape (F, 6)
        Its one-sigma, first order (mm, deg); NaN without a noise model.
    platform_displacement_covariance : ndarray, shape (F, 6, 6)
        Its covariance per frame (mm^2, mm deg, deg^2), lost and excluded
        gratings and missing legs accounted for: the read-out noise's, plus the
        strain model's own error when the noise model has a
        ``model_error_fraction`` (:class:`NoisePropagation`); NaN without a noise
        model.
    mean_end_shift_covariance_mm2 : ndarray, shape (F, 3, 3)
        The Eq. 18 mean's covariance per frame (mm^2).
    platform2antenna : ndarray, shape (F, 6)
        The displaced platform frame's pose in the antenna frame (mm, deg).
    platform2antenna_nominal : ndarray, shape (6,)
        The platform frame at rest (centroid of the end nodes, antenna axes).
    status : ndarray of str, shape (F,)
        ``ok``; ``degraded`` (the pose fitted from the legs that are solved, when
        they still fix the 6 DOF; the Eq. 18 mean is then NaN); ``implausible``
        (an implausible elevation); ``unobservable`` (NaN).
    sensors_used : ndarray of int, shape (F,)
        Strains used per frame.
    leg_names : tuple of str, length J
    sensor_names : tuple of str, length m
    strain : ndarray, shape (F, m)
        The input strains (dimensionless; NaN where missing).
    gravity_change_m_s2 : ndarray, shape (F, 3), or None
        The self-weight term's input, if given.
    self_weight : str
        ``"modelled"`` (elevations given), ``"not modelled"`` (legs with mass and
        no elevation: their self-weight is model error, up to tens of percent of
        the shift on a heavy structure) or ``"none"`` (massless legs).
    thermal : str
        ``"removed"`` (the legs' ``alpha_s dT`` taken out before the strain map
        and their free elongation added) or ``"not modelled"`` (no temperatures).
    notes : list of str
        Warnings for the user (self-weight not modelled, implausible inputs, a
        temperature sensor suspect, gratings the run test excluded).
    suspect_sensor : ndarray of str, shape (F, J), or None
        Where a leg is ``inconsistent``: the explanations that fit its residual
        within :data:`IDENTIFY_MARGIN_CHI2` of the best, best first, space
        separated; a temperature sensor's name means a common-mode apparent
        strain on its gratings (a wrong thermometer). "" for none.
    first_frame : int
        Number of the first frame (chunked runs: the frames before this batch).
    """

    t_s: FloatArray
    end_shift_mm: FloatArray
    end_rotation_deg: FloatArray
    leg_status: NDArray[np.object_]
    chi2: FloatArray
    chi2_dof: NDArray[np.int64]
    excluded_sensor: NDArray[np.object_]
    mean_end_shift_mm: FloatArray
    mean_end_shift_sigma_mm: FloatArray
    platform_displacement: FloatArray
    platform_displacement_sigma: FloatArray
    platform_displacement_covariance: FloatArray
    mean_end_shift_covariance_mm2: FloatArray
    platform2antenna: FloatArray
    platform2antenna_nominal: FloatArray
    status: NDArray[np.object_]
    sensors_used: NDArray[np.int64]
    leg_names: tuple[str, ...]
    sensor_names: tuple[str, ...]
    strain: FloatArray
    gravity_change_m_s2: FloatArray | None = None
    self_weight: str = "none"
    thermal: str = "not modelled"
    notes: list[str] = field(default_factory=list)
    suspect_sensor: NDArray[np.object_] | None = None
    first_frame: int = 0

    @property
    def n_frames(self) -> int:
        """F."""
        return int(self.t_s.size)

    def status_counts(self) -> dict[str, int]:
        """Frames per platform status (sorted by status)."""
        return {k: int((self.status == k).sum()) for k in sorted(set(self.status.tolist()))}

    def poses_table(self) -> dict[str, np.ndarray]:
        """The ``poses`` table (docs/formats.md) of the rigid 6-DOF pose:
        ``frame, t_s, x_mm..rz_deg, status``, the one-sigma columns ``sx_mm..srz_deg``
        and the Eq. 18 mean ``mean_end_shift_{x,y,z}_mm`` with ``smean_end_shift_*``
        (what ``antmet fbg solve -o`` writes)."""
        cols: dict[str, np.ndarray] = {
            "frame": self.first_frame + np.arange(self.n_frames),
            "t_s": self.t_s,
        }
        for i, k in enumerate(POSE_FIELDS):
            cols[k] = self.platform_displacement[:, i]
        cols["status"] = self.status
        for i, k in enumerate(POSE_FIELDS):
            cols["s" + k] = self.platform_displacement_sigma[:, i]
        for i, c in enumerate("xyz"):
            cols[f"mean_end_shift_{c}_mm"] = self.mean_end_shift_mm[:, i]
            cols[f"smean_end_shift_{c}_mm"] = self.mean_end_shift_sigma_mm[:, i]
        return cols

    def legs_table(self) -> dict[str, np.ndarray]:
        """The ``legs`` table (docs/formats.md): one row per frame and leg with the
        end node's shift (mm) and rotation (deg), the leg status, its chi2 and
        the excluded grating."""
        n_l = len(self.leg_names)
        cols: dict[str, np.ndarray] = {
            "t_s": np.repeat(self.t_s, n_l),
            "leg": np.tile(np.array(self.leg_names, dtype=object), self.n_frames),
        }
        end = np.concatenate([self.end_shift_mm, self.end_rotation_deg], axis=-1)
        for i, k in enumerate(POSE_FIELDS):
            cols[k] = end[:, :, i].ravel()
        cols["status"] = self.leg_status.ravel()
        cols["chi2"] = self.chi2.ravel()
        cols["chi2_dof"] = self.chi2_dof.ravel()
        cols["excluded_sensor"] = self.excluded_sensor.ravel()
        if self.suspect_sensor is not None:
            cols["suspect_sensor"] = self.suspect_sensor.ravel()
        return cols

    def frame_summary(self, i: int) -> dict:
        """One frame as a JSON-ready dictionary.

        Parameters
        ----------
        i : int
            Frame index (negative counts from the end).

        Returns
        -------
        dict
            ``t_s``, ``status``, the Eq. 18 ``mean_end_shift_mm`` and its
            ``mean_end_shift_sigma_mm``, the rigid pose's ``x_mm..rz_deg`` and
            their one-sigma ``sx_mm..srz_deg``, the leg statuses and excluded gratings.
        """
        if not -self.n_frames <= i < self.n_frames:
            raise InputError(f"frame {i}: expected 0 <= frame < {self.n_frames}")
        return {
            "t_s": float(self.t_s[i]),
            "status": str(self.status[i]),
            "mean_end_shift_mm": jsonable(self.mean_end_shift_mm[i]),
            "mean_end_shift_sigma_mm": jsonable(self.mean_end_shift_sigma_mm[i]),
            **{k: jsonable(self.platform_displacement[i, j]) for j, k in enumerate(POSE_FIELDS)},
            **{
                "s" + k: jsonable(self.platform_displacement_sigma[i, j])
                for j, k in enumerate(POSE_FIELDS)
            },
            "legs": {
                n: str(self.leg_status[i, j])
                + (f" without {self.excluded_sensor[i, j]}" if self.excluded_sensor[i, j] else "")
                + (
                    f" (suspect: {self.suspect_sensor[i, j]})"
                    if self.suspect_sensor is not None and self.suspect_sensor[i, j]
                    else ""
                )
                for j, n in enumerate(self.leg_names)
            },
            "self_weight": self.self_weight,
        }


def _strain_matrix(model: PlatformModel, strains: ArrayLike) -> FloatArray:
    eps = np.asarray(strains, dtype=float)
    m = len(model.sensor_names)
    if eps.ndim == 1 and eps.shape == (m,):
        eps = eps[None, :]
    if eps.ndim != 2 or eps.shape[1] != m:
        raise ShapeError(f"strains: expected shape (frames, {m}), got {eps.shape}")
    return eps


def _gravity(gravity_change_m_s2: ArrayLike | None, n: int, times: FloatArray) -> FloatArray | None:
    if gravity_change_m_s2 is None:
        return None
    dg = np.asarray(gravity_change_m_s2, dtype=float)
    if dg.shape == (3,):
        dg = np.broadcast_to(dg, (n, 3))
    if dg.shape != (n, 3):
        raise ShapeError(f"gravity_change_m_s2: expected shape ({n}, 3), got {dg.shape}")
    bad = ~np.isfinite(dg).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(
            f"gravity_change_m_s2: expected finite values, got {dg[i].tolist()} at frame {i} "
            f"(t_s = {times[i]:g}) and {int(bad.sum()) - 1} more"
        )
    return dg


def _row_patterns(mask: NDArray[np.bool_]) -> tuple[NDArray[np.bool_], NDArray[np.int64]]:
    """The distinct rows of a boolean matrix and each row's index into them.

    ``np.unique(mask, axis=0, return_inverse=True)`` by integer codes of the
    rows (a sort of n integers, not of n byte strings; one pattern, the clean
    case, costs one comparison): 30x faster on 1e5 frames.
    """
    n, k = mask.shape
    if n == 0 or k > 62:
        u, inv = np.unique(mask, axis=0, return_inverse=True)
        return u, inv.ravel()
    code = mask.astype(np.int64) @ (np.int64(1) << np.arange(k, dtype=np.int64))
    if (code == code[0]).all():
        return mask[:1].copy(), np.zeros(n, np.int64)
    _, first, inv = np.unique(code, return_index=True, return_inverse=True)
    return mask[first], inv.ravel()


def _full_obj(shape, value: str) -> NDArray[np.object_]:
    """``np.full(shape, value, dtype=object)``, 100x faster (``fill`` of an empty
    object array; ``np.full`` converts element by element); the same array."""
    out = np.empty(shape, dtype=object)
    out.fill(value)
    return out


def _solved(leg_status: NDArray[np.object_]) -> NDArray[np.bool_]:
    """Where a leg status is ``ok`` or ``degraded`` (``np.isin`` sorts objects: 10x slower)."""
    return (leg_status == "ok") | (leg_status == "degraded")


def _row_patterns_int(ids: NDArray[np.int64]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """The distinct rows of a small non-negative integer matrix (r, k) and each
    row's index into them (one comparison when every row is the same)."""
    if ids.shape[0] == 0 or (ids == ids[0]).all():
        return ids[:1].copy(), np.zeros(ids.shape[0], np.int64)
    u, inv = np.unique(ids, axis=0, return_inverse=True)
    return u, inv.ravel()


def _rigid_fit(src: FloatArray, dst: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Umeyama's rigid fit (:func:`~antenna_metrology.frames.umeyama`, Eq. 34-43)
    of one fixed source point set to many displaced ones: the source's centroid
    and spread once, one batched 3 x 3 SVD, no residual or spread diagnostics
    (the layout's rank is checked once per leg pattern, :func:`_rank6`).

    src (k, 3), dst (r, k, 3) in mm -> rotation (r, 3, 3), translation (r, 3) mm.
    """
    mu_s = src.mean(axis=0)
    xs = src - mu_s
    mu_d = dst.mean(axis=1)
    cov = np.einsum("rni,nj->rij", dst - mu_d[:, None, :], xs) / src.shape[0]
    u, vt = _svd_uv(cov)
    sign = np.sign(_det3(u @ vt))  # an orthogonal matrix: det = +-1, the sign is sure
    u[..., :, 2] *= np.where(sign == 0, 1.0, sign)[:, None]  # no reflections (Eq. 39-40)
    rot = u @ vt
    return rot, mu_d - rot @ mu_s


#: Batches of at least this many 3 x 3 matrices are split over two threads
#: (LAPACK releases the GIL; each matrix is factorised alone: the same bits).
SVD_THREAD_MIN = 2048
_POOL: list = []
if hasattr(os, "register_at_fork"):  # a forked child has no pool threads: make its own
    os.register_at_fork(after_in_child=_POOL.clear)


def _svd_uv(cov: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``u, vt`` of ``np.linalg.svd(cov)`` (r, 3, 3), the halves of a large batch in
    two threads: 1.7x faster on this 2-core machine (the rigid fit's largest cost),
    bit for bit the same (tested)."""
    r = cov.shape[0]
    if r < SVD_THREAD_MIN or (os.cpu_count() or 1) < 2:
        u, _, vt = np.linalg.svd(cov)
        return u, vt
    if not _POOL:
        from concurrent.futures import ThreadPoolExecutor

        _POOL.append(ThreadPoolExecutor(2, thread_name_prefix="fbg-svd"))
    h = r // 2
    first = _POOL[0].submit(np.linalg.svd, cov[:h])
    u2, _, vt2 = np.linalg.svd(cov[h:])
    u1, _, vt1 = first.result()
    return np.concatenate([u1, u2]), np.concatenate([vt1, vt2])


def _det3(m: FloatArray) -> FloatArray:
    """Determinants of (r, 3, 3) matrices by the rule of Sarrus (``np.linalg.det``
    factorises each one: 5x slower for 3 x 3)."""
    return (
        m[:, 0, 0] * (m[:, 1, 1] * m[:, 2, 2] - m[:, 1, 2] * m[:, 2, 1])
        - m[:, 0, 1] * (m[:, 1, 0] * m[:, 2, 2] - m[:, 1, 2] * m[:, 2, 0])
        + m[:, 0, 2] * (m[:, 1, 0] * m[:, 2, 1] - m[:, 1, 1] * m[:, 2, 0])
    )


def _rank6(points: FloatArray) -> bool:
    """Do these end points (k, 3) fix a rigid motion (3 non-collinear points)?"""
    if points.shape[0] < 3:
        return False
    c = points - points.mean(0)
    sv = np.linalg.svd(c, compute_uv=False)
    return bool(sv[1] > 1e-6 * max(sv[0], 1e-300))


def _pose_operator(points: FloatArray) -> FloatArray:
    """First-order rigid motion ``[dU (mm), theta (deg)]`` from end shifts (3k,)."""
    rows = []
    for pj in points:
        px = np.array([[0, -pj[2], pj[1]], [pj[2], 0, -pj[0]], [-pj[1], pj[0], 0]])
        rows.append(np.hstack([np.eye(3), -px]))
    g = np.linalg.pinv(np.vstack(rows))
    g[3:] = np.rad2deg(g[3:])
    return g


def _common_mode_groups(noise, cols) -> list[tuple[str, FloatArray]]:
    """The leg's temperature sensors and the gratings each compensates (indicator, (m_leg,))."""
    if noise is None:
        return []
    m_all = noise.strain_noise_factor.shape[0]
    bt = noise.temperature_noise_factor[cols, m_all:]
    out = []
    for c in range(bt.shape[1]):
        ind = (bt[:, c] != 0).astype(float)
        if ind.any():
            out.append((noise.sources[m_all + c], ind))
    return out


def _identify(c2: FloatArray, passes: NDArray[np.bool_], names: list[str], n_g: int):
    """Leave-one-out decision over candidate explanations, c2 of shape (rows, K).

    The first ``n_g`` candidates drop one grating, the rest add a common-mode
    strain (a temperature sensor). Returns the best candidate per row, whether
    it is identified (it passes and is the only one to, or beats the runner-up
    by IDENTIFY_MARGIN_CHI2), and the suspects: "" when a grating is identified
    (``excluded_sensor`` names it), else the passing candidates within the
    margin of the best, best first.
    """
    order = np.argsort(c2, axis=1)
    best = order[:, 0]
    r = np.arange(c2.shape[0])
    c_best = c2[r, best]
    runner = c2[r, order[:, 1]] if c2.shape[1] > 1 else np.full(r.size, np.inf)
    one = passes[r, best] & ((passes.sum(axis=1) == 1) | (runner - c_best >= IDENTIFY_MARGIN_CHI2))
    sus = []
    for k in r:
        if one[k] and best[k] < n_g:
            sus.append("")
            continue
        near = [
            names[i]
            for i in order[k]
            if passes[k, i] and c2[k, i] <= c_best[k] + IDENTIFY_MARGIN_CHI2
        ]
        sus.append(" ".join(near))
    return best, one, sus


def _suspect_notes(model, leg_status, suspect, run_ex, excluded, temp_names) -> list[str]:
    """One note per leg: a temperature sensor suspect, gratings the run test excluded."""
    out = []
    for j, name in enumerate(model.leg_names):
        inc = leg_status[:, j] == "inconsistent"
        hits: dict[str, int] = {}
        for sus in suspect[inc, j].tolist():
            for t in sus.split():
                if t in temp_names:
                    hits[t] = hits.get(t, 0) + 1
        for t, c in hits.items():
            out.append(
                f"leg {name}: temperature sensor {t} suspect in {c} frame(s): a common-mode "
                "apparent strain on its gratings explains the chi2 as well as any single "
                "grating; the leg is inconsistent (check the thermometer; docs/fbg.md)"
            )
        ex = sorted(set(excluded[run_ex[:, j], j].tolist()))
        if ex:
            out.append(
                f"leg {name}: {', '.join(ex)} excluded in {int(run_ex[:, j].sum())} frame(s) by "
                "the run chi2 (a persistent fault: calibration bias or slow drift)"
            )
    return out


# Per-pattern operators of the solve, cached across calls (the live monitor solves one
# frame at a time, 10 a second, with the same few sensor patterns): the same arrays as
# computed afresh, so the results are bit for bit those of the uncached code. Keys hold
# the objects' ids; the values keep the objects, checked by identity (no id reuse).
_CACHE_MAX = 4096
_COND_CACHE: dict[tuple, tuple[Any, float]] = {}
_CHI2_CACHE: dict[tuple, tuple[Any, Any, tuple]] = {}
_ISF_CACHE: dict[tuple, Any] = {}


def _condition(leg, mask) -> float:
    """``leg.condition(mask)``, cached per leg and sensor pattern."""
    key = (id(leg), None if mask is None else np.asarray(mask, bool).tobytes())
    hit = _COND_CACHE.get(key)
    if hit is not None and hit[0] is leg:
        return hit[1]
    if len(_COND_CACHE) >= _CACHE_MAX:
        _COND_CACHE.clear()
    c = leg.condition(mask)
    _COND_CACHE[key] = (leg, c)
    return c


def _isf(chi2_dist, p: float, dof):
    """``chi2_dist.isf(p, dof)``, cached for a scalar ``dof`` (scipy's is 0.2 ms a call)."""
    if np.ndim(dof) or np.ndim(p):
        return chi2_dist.isf(p, dof)
    key = (float(p), float(dof))
    v = _ISF_CACHE.get(key)
    if v is None:
        if len(_ISF_CACHE) >= _CACHE_MAX:
            _ISF_CACHE.clear()
        v = _ISF_CACHE[key] = chi2_dist.isf(p, dof)
    return v


def _run_eligible(leg, finite) -> bool:
    pat = np.ones(finite.shape[1], bool)
    return leg.redundancy(pat) >= 2 and _condition(leg, None) <= COND_UNOBSERVABLE


def _run_stats(leg, finite, chi2_of, groups, chi2_p_value, chi2_dist) -> dict:
    """The run test's sums over these frames (one leg): additive across chunks.

    Over the frames with every grating (``full``) and those that pass alone
    (``ok``): their count, the summed chi2 and the summed leave-one-out and
    common-mode chi2 of every candidate (inf where the candidate leaves the
    leg unobservable).
    """
    n_g = finite.shape[1]
    k_c = n_g + len(groups)
    out = {"n_full": 0, "n_ok": 0, "c2_full": 0.0, "c2_ok": 0.0,
           "loo_full": [0.0] * k_c, "loo_ok": [0.0] * k_c}  # fmt: skip
    if not _run_eligible(leg, finite):
        return out
    full = np.flatnonzero(finite.all(axis=1))
    if full.size == 0:
        return out
    pat = np.ones(n_g, bool)
    nd = leg.redundancy(pat)
    c2 = chi2_of(full, pat)
    ok = c2 <= _isf(chi2_dist, chi2_p_value, nd)
    loo = np.full((full.size, k_c), np.inf)
    for i in range(n_g):
        p2 = pat.copy()
        p2[i] = False
        if _condition(leg, p2) <= COND_UNOBSERVABLE:
            loo[:, i] = chi2_of(full, p2)
    for g_i, (_, ind) in enumerate(groups):
        loo[:, n_g + g_i] = chi2_of(full, pat, ind)
    out.update(
        n_full=int(full.size), n_ok=int(ok.sum()), c2_full=float(c2.sum()),
        c2_ok=float(c2[ok].sum()), loo_full=loo.sum(axis=0).tolist(),
        loo_ok=loo[ok].sum(axis=0).tolist(),
    )  # fmt: skip
    return out


def _run_merge(a: dict, b: dict) -> dict:
    """Two chunks' :func:`_run_stats` of one leg, added."""
    return {
        "n_full": a["n_full"] + b["n_full"],
        "n_ok": a["n_ok"] + b["n_ok"],
        "c2_full": a["c2_full"] + b["c2_full"],
        "c2_ok": a["c2_ok"] + b["c2_ok"],
        "loo_full": [x + y for x, y in zip(a["loo_full"], b["loo_full"], strict=True)],
        "loo_ok": [x + y for x, y in zip(a["loo_ok"], b["loo_ok"], strict=True)],
    }


def _run_decide(leg, stats: dict, groups_names, chi2_p_value, chi2_dist):
    """The run test's verdict from its sums: None, or (kind, value, rows rule).

    A persistent fault (a calibration bias, a slow drift) too small for one frame
    adds its noncentrality once per frame: over N frames the sum's noncentrality
    is N times a frame's. First over every frame with all gratings: if the sum
    fails and leave-one-out on the sums names one grating (beating every other
    grating and the common-mode candidate by :data:`IDENTIFY_MARGIN_CHI2`), it is
    excluded from the frames that failed alone, from those that passed when their
    own sum fails, else from those whose chi2 its removal lowers beyond chi2(1) at
    :data:`PERSISTENT_DROP_P`. Else over the frames that passed alone: if their
    sum fails, they are inconsistent with the candidates as suspects. Rules:
    ``"full"`` (every frame with all gratings), ``"ok"`` (those that passed
    alone), ``"fail-or-drop"`` (failed alone, or the removal's drop is significant).
    """
    n_full, n_ok = stats["n_full"], stats["n_ok"]
    if n_full < 2:
        return None
    n_g = len(leg.sensor_names)
    nd = leg.redundancy(np.ones(n_g, bool))
    names = [*leg.sensor_names, *groups_names]

    def decide(sums, n):
        sums = np.asarray(sums, dtype=float)[None, :]
        passes = sums <= _isf(chi2_dist, chi2_p_value, (nd - 1) * n)
        return _identify(sums, passes, names, n_g)

    ok_fails = n_ok >= 2 and stats["c2_ok"] > _isf(chi2_dist, chi2_p_value, nd * n_ok)
    if stats["c2_full"] > _isf(chi2_dist, chi2_p_value, nd * n_full):
        best, one, _ = decide(stats["loo_full"], n_full)
        if one[0] and best[0] < n_g:
            return ("grating", int(best[0]), "full" if ok_fails else "fail-or-drop")
    if not ok_fails:
        return None
    best, one, sus = decide(stats["loo_ok"], n_ok)
    if one[0] and best[0] < n_g:
        return ("grating", int(best[0]), "ok")
    return ("suspect", sus[0], "ok")


def _run_rows(leg, finite, chi2_of, decision, chi2_p_value, chi2_dist):
    """The frames (of these) that the run test's verdict applies to."""
    full = np.flatnonzero(finite.all(axis=1))
    if decision is None or full.size == 0:
        return np.zeros(0, np.int64)
    rule = decision[2]
    if rule == "full":
        return full
    pat = np.ones(finite.shape[1], bool)
    nd = leg.redundancy(pat)
    c2 = chi2_of(full, pat)
    ok = c2 <= _isf(chi2_dist, chi2_p_value, nd)
    if rule == "ok":
        return full[ok]
    # the run names the grating: in a frame that passed alone it is left out too
    # when its removal lowers that frame's chi2 significantly (chi2(1) at
    # PERSISTENT_DROP_P: the fault is there, just small)
    rows = full[ok]
    p2 = pat.copy()
    p2[decision[1]] = False
    drop = c2[ok] - chi2_of(rows, p2) if rows.size else np.zeros(0)
    also = rows[drop > _isf(chi2_dist, PERSISTENT_DROP_P, 1)]
    return np.union1d(full[~ok], also)


def solve_platform(
    model: PlatformModel,
    strains: ArrayLike,
    gravity_change_m_s2: ArrayLike | None = None,
    *,
    t_s: ArrayLike | None = None,
    delta_t_k: ArrayLike | None = None,
    noise: NoisePropagation | None = None,
    chi2_p_value: float = 1e-4,
    strain_abs_max: float = 5e-3,
    run_chi2: bool = True,
    run_decision: Mapping[str, tuple | None] | None = None,
    stats_only: bool = False,
) -> PlatformResult:
    """Solve every frame of sensor strains (Zhao et al. Eq. 8-15, 18, A1).

    Per leg and frame: the working sensors' strains (less the legs' thermal
    strain ``alpha_s dT`` when ``delta_t_k`` is given, and less the self-weight's
    particular strains when the gravity change is) are fitted by the strain model.
    With more than six sensors and a noise model the fit's chi2 is tested at
    ``chi2_p_value``; a failing leg is re-solved leaving out each grating in turn,
    and if the best removal passes and beats every other by
    :data:`IDENTIFY_MARGIN_CHI2` (or is the only one to pass) the leg is
    ``degraded`` without it, else ``inconsistent``. The pose is fitted to the
    solved legs' end nodes; with a leg missing it is ``degraded`` if the rest
    fix the 6 DOF, else ``unobservable``.

    Parameters
    ----------
    model : PlatformModel
    strains : array_like, shape (F, m) or (m,)
        Surface strains (dimensionless, 1e-6 = one microstrain), columns in
        ``model.sensor_names`` order; NaN for a missing or flagged sample.
    gravity_change_m_s2 : array_like, shape (F, 3) or (3,), optional
        Change of the gravity vector in the global frame since the reference
        state (:meth:`PlatformModel.gravity_change` of the elevation). The legs'
        own weight is a distributed load, outside the end-load strain model;
        given this, its known particular solution is accounted for
        (docs/fbg.md). Without it the self-weight is model error, and the result
        says so (``self_weight = "not modelled"`` and a note).
    t_s : array_like, shape (F,), optional
        Frame times (s) carried into the result (default the frame index).
    delta_t_k : array_like, shape (F, m), optional
        Each strain's compensating temperature above the reference (K; NaN:
        unknown): the isotropic thermal strain ``alpha_s dT`` is removed before
        the strain map and the leg's free elongation ``alpha_s dT L`` added to
        its end node along the leg axis.
    noise : NoisePropagation, optional
        The read-out noise model (:func:`propagate_noise`): gives the one-sigma
        columns and the chi2 test.
    chi2_p_value : float
        False-alarm probability of the per-leg chi2 test.
    strain_abs_max : float
        Strains beyond this magnitude are implausible: treated as missing, with
        a note (microstrain or percent given for a dimensionless strain?).
    run_chi2 : bool
        The run test (default on): the per-leg chi2 of the frames that passed
        alone (all gratings present), summed over the run and tested at
        ``chi2_p_value`` with their summed degrees of freedom, for persistent
        faults (a calibration bias, a slow drift) too small for one frame; the
        leave-one-out and common-mode candidates then decide on the sums.
        Off for runs whose frames are not one steady set-up (docs/fbg.md).
    run_decision : mapping, optional
        The run test's verdict per leg name, from the sums of every chunk of a
        run (:class:`~.stream.PlatformStream`'s first pass); default: decided from
        these frames alone.
    stats_only : bool
        Return only the run test's sums per leg name (a dict; the first pass).

    Returns
    -------
    PlatformResult
        (a dict of the run test's sums per leg with ``stats_only``)

    Raises
    ------
    ShapeError
        ``strains``, ``gravity_change_m_s2``, ``delta_t_k`` or ``t_s`` of the wrong shape.
    InputError
        A non-finite gravity change (the frame is named).
    """
    from scipy.stats import chi2 as chi2_dist

    eps = _strain_matrix(model, strains)
    pre_notes: list[str] = []
    with np.errstate(invalid="ignore"):
        huge = np.isfinite(eps) & (np.abs(eps) > strain_abs_max)
    if huge.any():
        v = float(eps[huge][0])
        pre_notes.append(
            f"strains: {int(huge.sum())} strain(s) beyond {strain_abs_max:g} treated as "
            f"implausible (e.g. {v:g}){strain_unit_hint(v)}"
        )
        eps = np.where(huge, np.nan, eps)
    n, n_legs = eps.shape[0], len(model.legs)
    times = np.arange(n, dtype=float) if t_s is None else np.asarray(t_s, dtype=float)
    if times.shape != (n,):
        raise ShapeError(f"t_s: expected shape ({n},), got {times.shape}")
    dg = _gravity(gravity_change_m_s2, n, times)
    alpha = float(model.thermal_expansion_per_k)
    d_t = None
    if delta_t_k is not None:
        d_t = np.asarray(delta_t_k, dtype=float)
        if d_t.shape != eps.shape:
            raise ShapeError(f"delta_t_k: expected shape {eps.shape} like strains, got {d_t.shape}")
    thermal = d_t is not None and alpha > 0
    m_all = len(model.sensor_names)
    if noise is not None:
        b_src = noise.strain_noise_factor
        if b_src.shape[0] != m_all:
            raise ShapeError(f"noise: expected a model of {m_all} sensors, got {b_src.shape[0]}")
        bt_src = noise.temperature_noise_factor if thermal else np.zeros_like(b_src)
        n_src = b_src.shape[1]
    end = np.full((n, n_legs, 6), np.nan)
    leg_status = _full_obj((n, n_legs), "ok")
    chi2 = np.full((n, n_legs), np.nan)
    dof = np.zeros((n, n_legs), dtype=np.int64)
    excluded = _full_obj((n, n_legs), "")
    suspect = _full_obj((n, n_legs), "")
    run_excluded = _full_obj((n, n_legs), "")
    run_suspect = _full_obj((n, n_legs), "")
    run_inconsistent = np.zeros((n, n_legs), bool)
    used = np.isfinite(eps)
    run_stats: dict[str, dict] = {}
    # each leg's end-node noise factor (3, sources) is one of a few per chunk (one per
    # sensor pattern): kept once, with each frame's index into them (0: zero)
    end_noise = None
    if noise is not None:
        end_noise = [[np.zeros((3, n_src))] for _ in range(n_legs)]
        noise_id = np.zeros((n, n_legs), dtype=np.int64)
    for j, leg in enumerate(model.legs):
        cols = np.flatnonzero(model.sensor_leg == j)
        contiguous = cols.size and cols[-1] - cols[0] == cols.size - 1
        e = (eps[:, cols[0] : cols[-1] + 1] if contiguous else eps[:, cols]).copy()
        if thermal:
            dt_leg = d_t[:, cols]
            e = e - alpha * np.where(np.isfinite(dt_leg), dt_leg, 0.0)
        finite = np.isfinite(e)

        def fit(rows, pat, e=e, leg=leg, cols=cols):
            """End node of these rows from the sensors of ``pat``; (rows, 6)."""
            mask = None if pat.all() else pat
            sub = e if rows.size == e.shape[0] else e[rows]  # rows: sorted, distinct
            out = (sub if mask is None else sub[:, pat]) @ leg.end_operator(mask).T
            if dg is not None:
                out += leg.self_weight_load(dg[rows]) @ leg.load_operator(mask).T
            return out

        def chi2_of(rows, pat, extra=None, e=e, leg=leg, cols=cols):
            """Whitened GLS residual chi2 of these rows (None without a noise model).

            ``extra`` (the leg's sensors,): one more column of the design, a
            common-mode apparent strain (a wrong thermometer); its chi2 has one
            degree of freedom less.
            """
            if noise is None or leg.redundancy(pat) == 0:
                return None
            # the pattern's whitening and projection: cached per noise model, leg,
            # thermal removal, pattern and common-mode column (the same arrays)
            key = (id(noise), id(leg), thermal, alpha, pat.tobytes(),
                   None if extra is None else extra.tobytes())  # fmt: skip
            hit = _CHI2_CACHE.get(key)
            if hit is not None and hit[0] is noise and hit[1] is leg:
                idx, w_t, pinv_t, s_w_t, pss_t = hit[2]
            else:
                idx = np.flatnonzero(pat)
                fac = (b_src - alpha * bt_src)[cols[idx]]  # (m', n_src)
                cov = fac @ fac.T
                w = np.linalg.inv(np.linalg.cholesky(cov))
                s_w = w @ leg.sensor_matrix(pat)
                if extra is not None:
                    s_w = np.hstack([s_w, (w @ extra[idx])[:, None]])
                pss_t = leg.particular_sensor_strains(pat).T
                w_t, pinv_t, s_w_t = w.T, np.linalg.pinv(s_w).T, s_w.T
                if len(_CHI2_CACHE) >= _CACHE_MAX:
                    _CHI2_CACHE.clear()
                _CHI2_CACHE[key] = (noise, leg, (idx, w_t, pinv_t, s_w_t, pss_t))
            y = e[np.ix_(rows, idx)]
            if dg is not None:
                q_loc = leg.self_weight_load(dg[rows]) @ leg.local2global
                y = y - q_loc @ pss_t
            y_w = y @ w_t
            r = y_w - (y_w @ pinv_t) @ s_w_t
            return (r**2).sum(axis=1)

        # a leg-wide temperature error: the same apparent strain on every grating
        # its thermometer compensates (xi/(1-p_e) dT, and alpha_s dT through the
        # thermal removal): a candidate explanation beside each single grating
        groups = _common_mode_groups(noise, cols)
        if noise is not None and run_chi2 and stats_only:
            run_stats[leg.name] = _run_stats(leg, finite, chi2_of, groups, chi2_p_value, chi2_dist)
            continue
        if noise is not None and run_chi2:
            if run_decision is None:
                st_leg = _run_stats(leg, finite, chi2_of, groups, chi2_p_value, chi2_dist)
                run_cand = _run_decide(leg, st_leg, [g for g, _ in groups], chi2_p_value, chi2_dist)
            else:
                run_cand = run_decision.get(leg.name)
            run_bad = _run_rows(leg, finite, chi2_of, run_cand, chi2_p_value, chi2_dist)
            if run_cand is not None and run_cand[0] == "grating":
                i_run = run_cand[1]
                finite[run_bad, i_run] = False
                e[run_bad, i_run] = np.nan
                used[run_bad, cols[i_run]] = False
                run_excluded[run_bad, j] = leg.sensor_names[i_run]
            elif run_bad.size:
                run_suspect[run_bad, j] = "" if run_cand is None else run_cand[1]
                run_inconsistent[run_bad, j] = True
        patterns, inv = _row_patterns(finite)
        for k, pat in enumerate(patterns):
            rows = np.flatnonzero(inv.ravel() == k)

            # every pattern, the full one too: a layout that cannot give the six
            # section strains (the station form with < 6 sensors at a station,
            # all sensors axial, ...) is unobservable, never a least-norm guess
            if pat.sum() < 6 or _condition(leg, None if pat.all() else pat) > COND_UNOBSERVABLE:
                leg_status[rows, j] = "unobservable"
                used[np.ix_(rows, cols)] = False
                continue
            final_pat = np.broadcast_to(pat, (rows.size, pat.size)).copy()
            if rows.size == n:
                end[:, j] = fit(rows, pat)
            else:
                end[rows, j] = fit(rows, pat)
            if not pat.all():
                leg_status[rows, j] = "degraded"
            c2 = chi2_of(rows, pat)
            if c2 is not None:
                nd = leg.redundancy(pat)
                chi2[rows, j], dof[rows, j] = c2, nd
                fail = rows[c2 > _isf(chi2_dist, chi2_p_value, nd)]
                if fail.size:
                    leg_status[fail, j] = "inconsistent"
                    end[fail, j] = np.nan
                    if nd >= 2:
                        n_g = pat.size
                        c2_loo = np.full((fail.size, n_g + len(groups)), np.inf)
                        for i in np.flatnonzero(pat):
                            p2 = pat.copy()
                            p2[i] = False
                            if _condition(leg, p2) > COND_UNOBSERVABLE:
                                continue
                            c2_loo[:, i] = chi2_of(fail, p2)
                        for g_i, (_, ind) in enumerate(groups):
                            if ind[pat].any():
                                c2_loo[:, n_g + g_i] = chi2_of(fail, pat, ind)
                        passes = c2_loo <= _isf(chi2_dist, chi2_p_value, nd - 1)
                        names_c = [*leg.sensor_names, *(g for g, _ in groups)]
                        best, one, sus = _identify(c2_loo, passes, names_c, n_g)
                        for r_i, row in enumerate(fail):
                            suspect[row, j] = sus[r_i]
                            # a grating is excluded only when it beats every
                            # other grating and the common-mode explanation
                            if not one[r_i] or best[r_i] >= n_g:
                                continue
                            i = int(best[r_i])
                            p2 = pat.copy()
                            p2[i] = False
                            end[row, j] = fit(np.array([row]), p2)[0]
                            leg_status[row, j] = "degraded"
                            excluded[row, j] = leg.sensor_names[i]
                            chi2[row, j], dof[row, j] = c2_loo[r_i, i], nd - 1
                            final_pat[rows == row] = p2
                            used[row, cols[i]] = False
                    bad = leg_status[fail, j] == "inconsistent"
                    used[np.ix_(fail[bad], cols)] = False
            if thermal:
                dt_leg = d_t[:, cols] if rows.size == n else d_t[np.ix_(rows, cols)]
                with np.errstate(invalid="ignore"):
                    mean_dt = np.nanmean(np.where(final_pat, dt_leg, np.nan), axis=1)
                elong = alpha * np.where(np.isfinite(mean_dt), mean_dt, 0.0) * leg.length_mm
                end[rows, j, :3] += elong[:, None] * leg.local2global[:, 0][None, :]
            if noise is not None:
                for u in _row_patterns(final_pat)[0]:
                    sel = rows[(final_pat == u).all(axis=1)]
                    sel = sel[leg_status[sel, j] != "inconsistent"]
                    if sel.size == 0:
                        continue
                    idx = cols[np.flatnonzero(u)]
                    op = leg.end_operator(None if u.all() else u)[:3]
                    fac = op @ (b_src - alpha * bt_src)[idx]
                    if thermal:
                        ax = leg.local2global[:, 0] * leg.length_mm
                        fac = fac + alpha * np.outer(ax, bt_src[idx].mean(axis=0))
                    end_noise[j].append(fac)
                    noise_id[sel, j] = len(end_noise[j]) - 1
        # the run test found a persistent fault no single grating explains
        ri = np.flatnonzero(run_inconsistent[:, j] & _solved(leg_status[:, j]))
        leg_status[ri, j] = "inconsistent"
        end[ri, j] = np.nan
        suspect[ri, j] = run_suspect[ri, j]
        used[np.ix_(ri, cols)] = False
    if stats_only:
        return run_stats  # type: ignore[return-value]
    # gratings the run test excluded (a persistent fault): named where the leg is solved
    run_ex = (run_excluded != "") & (excluded == "") & _solved(leg_status)
    excluded[run_ex] = run_excluded[run_ex]
    leg_status[run_ex] = "degraded"
    solved = _solved(leg_status)
    every = solved.all(1)
    status = _full_obj(n, "unobservable")
    status[every] = "ok"
    shift = np.full((n, 3), np.nan)
    # Eq. 18, frames with every leg
    shift[every] = (end if every.all() else end[every])[:, :, :3].mean(axis=1)
    shift_sigma = np.full((n, 3), np.nan)
    p0 = model.end_points_mm
    disp = np.full((n, 6), np.nan)
    disp_sigma = np.full((n, 6), np.nan)
    disp_cov = np.full((n, 6, 6), np.nan)
    shift_cov = np.full((n, 3, 3), np.nan)
    leg_patterns, linv = _row_patterns(solved)
    for k, lp in enumerate(leg_patterns):
        rows = np.flatnonzero(linv.ravel() == k)
        if not _rank6(p0[lp]):
            continue
        if not lp.all():
            status[rows] = "degraded"
        pts = p0[lp]
        sub = end if rows.size == n else end[rows]  # rows: sorted, distinct
        sub = sub[:, :, :3] if lp.all() else sub[:, lp, :3]
        rot, trans = _rigid_fit(pts, pts + sub)
        disp[rows] = pose_from_rt(rot, trans)
        if end_noise is not None:
            g = _pose_operator(pts)  # (6, 3k)
            # the same factors, the same figures: once per distinct combination
            keys, kinv = _row_patterns_int(noise_id[rows])
            legs_k = np.flatnonzero(lp)
            for q, key in enumerate(keys):
                sel = rows if keys.shape[0] == 1 else rows[kinv == q]
                per_leg = np.stack([end_noise[j][key[j]] for j in range(n_legs)])[None]
                fac = per_leg[:, legs_k].reshape(1, -1, n_src)  # (1, 3k, src)
                pf = np.einsum("ak,rks->ras", g, fac)
                disp_sigma[sel] = np.sqrt((pf**2).sum(-1))
                disp_cov[sel] = np.einsum("ras,rbs->rab", pf, pf)
                if lp.all():
                    mf = per_leg.mean(axis=1)  # (1, 3, src)
                    shift_sigma[sel] = np.sqrt((mf**2).sum(-1))
                    shift_cov[sel] = np.einsum("ras,rbs->rab", mf, mf)
    f_model = float(getattr(noise, "model_error_fraction", 0.0) or 0.0)
    if f_model > 0:
        # the strain model's own error (docs/fbg.md, "Model error"): an error vector of
        # length f |t| (f |r|), proportional to the displacement, in no direction known
        # beforehand (the legs' shear error turns the platform's sag partly sideways),
        # so spread evenly over the three components: (f |t|)^2 / 3 each
        var_t = (f_model * np.linalg.norm(disp[:, :3], axis=1)) ** 2 / 3.0
        var_r = (f_model * np.linalg.norm(disp[:, 3:], axis=1)) ** 2 / 3.0
        idx = np.arange(6)
        disp_cov[:, idx, idx] += np.repeat(np.stack([var_t, var_r], 1), 3, axis=1)
        disp_sigma = np.sqrt(np.clip(np.diagonal(disp_cov, axis1=1, axis2=2), 0, None))
        var_m = (f_model * np.linalg.norm(shift, axis=1)) ** 2 / 3.0
        shift_cov[:, idx[:3], idx[:3]] += var_m[:, None]
        shift_sigma = np.sqrt(np.clip(np.diagonal(shift_cov, axis1=1, axis2=2), 0, None))
    nominal = model.platform2antenna_nominal
    groups_t = set(noise.sources[m_all:]) if noise is not None else set()
    notes: list[str] = pre_notes
    if dg is not None:
        self_weight = "modelled"
    elif model.density_kg_m3 > 0:
        self_weight = "not modelled"
        notes.append(
            "self-weight not modelled: no pitches given, so the legs' own weight is "
            "model error (give the pitches, --pitches; docs/fbg.md)"
        )
    else:
        self_weight = "none"
    return PlatformResult(
        t_s=times,
        end_shift_mm=end[..., :3],
        end_rotation_deg=np.rad2deg(end[..., 3:]),
        leg_status=leg_status,
        chi2=chi2,
        chi2_dof=dof,
        excluded_sensor=excluded,
        mean_end_shift_mm=shift,
        mean_end_shift_sigma_mm=shift_sigma,
        platform_displacement=disp,
        platform_displacement_sigma=disp_sigma,
        platform_displacement_covariance=disp_cov,
        mean_end_shift_covariance_mm2=shift_cov,
        platform2antenna=compose(disp, nominal),
        platform2antenna_nominal=nominal,
        status=status,
        sensors_used=used.sum(1),
        leg_names=model.leg_names,
        sensor_names=model.sensor_names,
        strain=eps,
        gravity_change_m_s2=None if dg is None else np.array(dg),
        self_weight=self_weight,
        thermal="removed" if thermal else "not modelled",
        notes=notes + _suspect_notes(model, leg_status, suspect, run_ex, excluded, groups_t),
        suspect_sensor=suspect,
    )


def pivot_strains(
    model: PlatformModel,
    t_s: ArrayLike,
    sensor: ArrayLike,
    strain: ArrayLike,
    status: ArrayLike | None = None,
    *,
    strict: bool = True,
    source: str = "strains",
    values: ArrayLike | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Long strain rows -> one strain frame per time, in the model's sensor order.

    Parameters
    ----------
    model : PlatformModel
    t_s, sensor, strain : array_like, shape (n,)
        The ``strains`` table's columns (s, name, dimensionless).
    status : array_like of str, shape (n,), optional
        Rows whose status is not usable (``ok``, ``step``) count as missing.
    strict : bool
        Raise ``InputError`` for a sensor the model does not know (default);
        False ignores such rows.
    source : str
        Named in error messages.
    values : array_like, shape (n,), optional
        Pivot this column instead of ``strain`` (e.g. ``delta_t_k``), with the
        same missing cells.

    Returns
    -------
    times : ndarray, shape (F,)
        The distinct times, sorted (s).
    strains : ndarray, shape (F, m)
        NaN where a sample is missing or not usable.

    Raises
    ------
    InputError
        An unknown sensor (``strict``).
    """
    t = np.asarray(t_s, dtype=float)
    names = np.asarray(sensor, dtype=object)
    vals = np.asarray(strain, dtype=float)
    for k, a in (("sensor", names), ("strain", vals)):
        if a.shape != t.shape or t.ndim != 1:
            raise ShapeError(f"{k}: expected shape {t.shape} like t_s, got {a.shape}")
    if status is not None:
        st = np.asarray(status, dtype=object)
        if st.shape != t.shape:
            raise ShapeError(f"status: expected shape {t.shape} like t_s, got {st.shape}")
        vals = np.where(np.isin(st, USABLE_STATUSES), vals, np.nan)
    if values is not None:
        other = np.asarray(values, dtype=float)
        if other.shape != t.shape:
            raise ShapeError(f"values: expected shape {t.shape} like t_s, got {other.shape}")
        vals = np.where(np.isfinite(vals), other, np.nan)
    col = {n: i for i, n in enumerate(model.sensor_names)}
    known = np.array([n in col for n in names.tolist()], dtype=bool)
    if strict and not known.all():
        unknown = sorted(set(names[~known].tolist()))
        raise InputError(
            f"{source}: sensor(s) {unknown} are not strain sensors of the configuration"
        )
    times, ti = np.unique(t, return_inverse=True)
    out = np.full((times.size, len(col)), np.nan)
    out[ti[known], [col[n] for n in names[known]]] = vals[known]
    return times, out


def _elevation_at(
    times: FloatArray, elevation_t_s: ArrayLike, elevation_deg: ArrayLike, source: str
) -> FloatArray:
    et = np.asarray(elevation_t_s, dtype=float)
    ev = np.asarray(elevation_deg, dtype=float)
    if et.ndim != 1 or ev.shape != et.shape:
        raise ShapeError(f"{source}: elevation_deg: expected shape {et.shape}, got {ev.shape}")
    order = np.argsort(et, kind="stable")
    et, ev = et[order], ev[order]
    idx = np.searchsorted(et, times)
    clip = np.minimum(idx, max(len(et) - 1, 0))
    match = (idx < len(et)) & (et[clip] == times) if len(et) else np.zeros(times.shape, bool)
    if not match.all():
        raise InputError(f"{source}: no elevation at t_s = {times[~match][0]}")
    return ev[clip]


def elevation_plausibility(
    elevation_deg: ArrayLike,
    bounds_deg: tuple[float, float] = (-10.0, 100.0),
    *,
    unit_check: bool = True,
) -> tuple[NDArray[np.bool_], list[str]]:
    """Which elevations are implausible, with a hint at the likely unit mistake.

    Outside ``bounds_deg`` is implausible. Radians pass any degree bound, so a
    whole table whose values all lie within +-pi/2 while some exceed 0.2 and
    are not whole degrees is flagged too (every row) with the hint "radians?".

    Parameters
    ----------
    elevation_deg : array_like, shape (k,)
    bounds_deg : tuple of float
        ``(low, high)`` (deg), ``[fbg.plausibility] elevation_deg``.
    unit_check : bool
        The "radians?" rule, for tables a user wrote; off for elevations the program
        computed in degrees itself (the monitor's, from the encoders: near the zenith
        every pitch lies within +-pi/2).

    Returns
    -------
    bad : ndarray of bool, shape (k,)
    notes : list of str
    """
    ev = np.asarray(elevation_deg, dtype=float)
    notes: list[str] = []
    with np.errstate(invalid="ignore"):
        bad = ~np.isfinite(ev) | (ev < bounds_deg[0]) | (ev > bounds_deg[1])
    if bad.any():
        notes.append(
            f"elevations: {int(bad.sum())} value(s) outside {bounds_deg[0]:g}..{bounds_deg[1]:g}"
            f" deg (e.g. {ev[bad][0]:g}); elevation_deg is in degrees"
        )
    fin = ev[np.isfinite(ev)]
    if (
        unit_check
        and fin.size >= 2
        and np.all(np.abs(fin) <= np.pi / 2 + 1e-9)
        and np.abs(fin).max() > 0.2
        and np.any(np.abs(fin - np.round(fin)) > 1e-6)
    ):
        bad = np.ones(ev.shape, bool)
        notes.append(
            f"elevations: every value lies within +-pi/2 (max {np.abs(fin).max():.4g}) and "
            "they are not whole degrees: radians? elevation_deg is in degrees (x 180/pi)"
        )
    return bad, notes


def solve_strain_table(
    model: PlatformModel,
    t_s: ArrayLike,
    sensor: ArrayLike,
    strain: ArrayLike,
    status: ArrayLike | None = None,
    *,
    elevation_t_s: ArrayLike | None = None,
    elevation_deg: ArrayLike | None = None,
    delta_t_k: ArrayLike | None = None,
    noise: NoisePropagation | None = None,
    chi2_p_value: float = 1e-4,
    strain_abs_max: float = 5e-3,
    elevation_bounds_deg: tuple[float, float] = (-10.0, 100.0),
    source: str = "strains",
    elevation_source: str = "elevations",
    run_chi2: bool = True,
    run_decision: Mapping[str, tuple | None] | None = None,
    stats_only: bool = False,
    elevation_unit_check: bool = True,
) -> PlatformResult:
    """The ``strains`` table (long rows) to the platform, one frame per time.

    What ``antmet fbg solve`` runs: rows of unknown sensors are refused, rows
    whose status is not usable (``ok``, ``step``) count as missing, strains
    beyond ``strain_abs_max`` are implausible (missing, with a note: microstrain
    or percent?), and with elevations the legs' self-weight term is applied (the
    elevation is looked up at every strain time; implausible elevations make the
    frame ``implausible``).

    Parameters
    ----------
    model : PlatformModel
    t_s, sensor, strain : array_like, shape (n,)
    status : array_like of str, shape (n,), optional
    elevation_t_s, elevation_deg : array_like, shape (k,), optional
        The ``elevations`` table (s, deg); every strain time must appear in it.
    delta_t_k : array_like, shape (n,), optional
        The table's ``delta_t_k`` column: removes the legs' thermal strain.
    noise : NoisePropagation, optional
        For the one-sigma columns and the chi2 test (:func:`propagate_noise`).
    chi2_p_value : float
    strain_abs_max : float
        Largest plausible strain magnitude (dimensionless).
    elevation_bounds_deg : tuple of float
        Plausible elevations (deg).
    source, elevation_source : str
        Named in error messages.
    run_chi2 : bool
        The run test for persistent faults (:func:`solve_platform`).
    run_decision, stats_only
        As :func:`solve_platform` (chunked runs).
    elevation_unit_check : bool
        :func:`elevation_plausibility`'s "radians?" rule (off for computed elevations).

    Returns
    -------
    PlatformResult
        With ``t_s`` the distinct strain times, sorted.

    Raises
    ------
    InputError
        An unknown sensor, no rows, or a strain time without an elevation.
    """
    if np.asarray(t_s).size == 0:
        raise InputError(f"{source}: no strain rows (header only?); nothing to solve")
    notes: list[str] = []
    st = None if status is None else np.asarray(status, dtype=object)
    vals = np.asarray(strain, dtype=float)
    with np.errstate(invalid="ignore"):
        huge = np.abs(vals) > strain_abs_max
    if st is not None:
        huge &= np.isin(st, USABLE_STATUSES)
    if huge.any():
        v = float(vals[huge][0])
        notes.append(
            f"{source}: {int(huge.sum())} strain(s) beyond {strain_abs_max:g} treated as "
            f"implausible (e.g. {v:g}){strain_unit_hint(v)}"
        )
        st = np.where(huge, "implausible", st if st is not None else "ok").astype(object)
    times, eps = pivot_strains(model, t_s, sensor, vals, st, strict=True, source=source)
    d_t = None
    if delta_t_k is not None:
        _, d_t = pivot_strains(
            model, t_s, sensor, vals, st, strict=True, source=source, values=delta_t_k
        )
    return _solve_pivoted(
        model, times, eps, d_t, notes, elevation_t_s=elevation_t_s,
        elevation_deg=elevation_deg, noise=noise, chi2_p_value=chi2_p_value,
        strain_abs_max=strain_abs_max, elevation_bounds_deg=elevation_bounds_deg,
        elevation_source=elevation_source, run_chi2=run_chi2, run_decision=run_decision,
        stats_only=stats_only, elevation_unit_check=elevation_unit_check,
    )  # fmt: skip


def _solve_pivoted(
    model, times, eps, d_t, notes, *, elevation_t_s, elevation_deg, noise, chi2_p_value,
    strain_abs_max, elevation_bounds_deg, elevation_source, run_chi2, run_decision, stats_only,
    elevation_unit_check=True,
):  # fmt: skip
    """:func:`solve_strain_table` after the pivot (frames of sensor strains)."""
    dg = None
    bad_el = np.zeros(times.size, bool)
    if elevation_t_s is not None or elevation_deg is not None:
        if elevation_t_s is None or elevation_deg is None:
            raise InputError("elevations: give both elevation_t_s and elevation_deg")
        el = _elevation_at(times, elevation_t_s, elevation_deg, elevation_source)
        bad_el, el_notes = elevation_plausibility(
            el, elevation_bounds_deg, unit_check=elevation_unit_check
        )
        notes += el_notes
        dg = model.gravity_change(np.where(bad_el, 0.0, el))
    res = solve_platform(
        model,
        eps,
        dg,
        t_s=times,
        delta_t_k=d_t,
        noise=noise,
        chi2_p_value=chi2_p_value,
        strain_abs_max=strain_abs_max,
        run_chi2=run_chi2,
        run_decision=run_decision,
        stats_only=stats_only,
    )
    if stats_only:
        return res
    if bad_el.any():
        res.status[bad_el] = "implausible"
        for a in (
            res.platform_displacement,
            res.platform_displacement_sigma,
            res.platform_displacement_covariance,
            res.mean_end_shift_covariance_mm2,
            res.mean_end_shift_mm,
            res.mean_end_shift_sigma_mm,
            res.platform2antenna,
        ):
            a[bad_el] = np.nan
    res.notes = notes + res.notes
    return res


def solve_readings(
    sensors: SensorModel,
    model: PlatformModel,
    wavelengths: Mapping[str, ArrayLike],
    temperatures: Mapping[str, ArrayLike] | None = None,
    elevations: Mapping[str, ArrayLike] | None = None,
    *,
    reference: str = "config",
    compensation: str = "bonded",
    noise: NoisePropagation | bool | None = True,
    chi2_p_value: float | None = None,
    run_chi2: bool = True,
    elevation_unit_check: bool = True,
) -> PlatformResult:
    """Wavelengths (and temperatures, elevations) straight to the platform.

    :func:`~.sensors.strains_from_wavelengths` (Eq. 16, 19, screening) then
    :func:`solve_strain_table` with the temperatures (thermal strain removed),
    the configured noise (one-sigma, chi2) and the plausibility bounds; the
    tables as column mappings (docs/formats.md, the form
    :class:`~.simulate.FbgSimulation` holds them in).

    Parameters
    ----------
    sensors : SensorModel
    model : PlatformModel
    wavelengths : mapping
        ``t_s`` (n,), ``sensor`` (n,), ``wavelength_nm`` (n,).
    temperatures : mapping, optional
        ``t_s``, ``sensor``, ``temperature_c`` of the thermometers.
    elevations : mapping, optional
        ``t_s``, ``elevation_deg``: applies the self-weight term.
    reference : {"config", "first"}
    compensation : {"bonded", "paper"}
        The ``model`` argument of :func:`~.sensors.strains_from_wavelengths`.
    noise : NoisePropagation, bool or None
        True (default): the configured noise (:func:`propagate_noise`); a
        NoisePropagation; None or False: no sigma and no chi2 test.
    chi2_p_value : float, optional
        Default the configured ``sensors.chi2_p_value``.
    run_chi2 : bool
        The run test for persistent faults (:func:`solve_platform`).
    elevation_unit_check : bool
        :func:`elevation_plausibility`'s "radians?" rule; off for elevations the
        program computed in degrees (the twin's pitches, 0.1-0.3 deg near the zenith).

    Returns
    -------
    PlatformResult
    """

    def col(table: Mapping[str, ArrayLike], key: str, what: str):
        try:
            return table[key]
        except KeyError:
            raise InputError(f"{what}: expected a column {key!r}, got {sorted(table)}") from None

    temps = None
    if temperatures is not None and len(col(temperatures, "t_s", "temperatures")):
        temps = temperature_histories(
            col(temperatures, "t_s", "temperatures"),
            col(temperatures, "sensor", "temperatures"),
            col(temperatures, "temperature_c", "temperatures"),
        )
    ss = strains_from_wavelengths(
        sensors,
        col(wavelengths, "t_s", "wavelengths"),
        col(wavelengths, "sensor", "wavelengths"),
        col(wavelengths, "wavelength_nm", "wavelengths"),
        temperatures=temps,
        reference=reference,  # type: ignore[arg-type]
        model=compensation,  # type: ignore[arg-type]
    )
    tab = ss.strain_table()
    kw = {}
    if elevations is not None:
        kw = {
            "elevation_t_s": col(elevations, "t_s", "elevations"),
            "elevation_deg": col(elevations, "elevation_deg", "elevations"),
        }
    if noise is True:
        noise = propagate_noise(sensors, model)
    res = solve_strain_table(
        model,
        tab["t_s"],
        tab["sensor"],
        tab["strain"],
        tab["status"],
        delta_t_k=tab["delta_t_k"],
        noise=noise or None,
        chi2_p_value=sensors.chi2_p_value if chi2_p_value is None else chi2_p_value,
        strain_abs_max=sensors.strain_abs_max,
        run_chi2=run_chi2,
        elevation_unit_check=elevation_unit_check,
        **kw,
    )
    res.notes = ss.notes + res.notes
    return res


@dataclass
class LegDeflection(Result):
    """The iFEM displacement field along every leg (Eq. 1-7 on a fine mesh).

    Attributes
    ----------
    x_mm : ndarray, shape (J, N)
        Node positions along each leg from its base (mm).
    shift_mm : ndarray, shape (F, J, N, 3)
        Node displacements in the leg's local axes ``(u, v, w)`` (mm): ``u``
        axial, ``v`` along local y, ``w`` along local z.
    shift_global_mm : ndarray, shape (F, J, N, 3)
        The same in the global frame (mm).
    leg_names : tuple of str, length J
    t_s : ndarray, shape (F,)
    """

    x_mm: FloatArray
    shift_mm: FloatArray
    shift_global_mm: FloatArray
    leg_names: tuple[str, ...]
    t_s: FloatArray


def leg_deflection(
    model: PlatformModel, result: PlatformResult, *, n_elements: int = 20
) -> LegDeflection:
    """Displacements along every leg for the frames of a :func:`solve_platform` result.

    The same strain model and element as the solve, on ``n_elements`` elements
    per leg; the end node agrees with ``result.end_shift_mm`` for the
    higher-order element (exact for end loads). Frames where a leg is
    unobservable or inconsistent are NaN; a grating the solve excluded is left
    out here too. The legs' thermal elongation is not included (the field is
    the mechanical deflection).

    Parameters
    ----------
    model : PlatformModel
        The model that produced ``result``.
    result : PlatformResult
    n_elements : int
        Elements per leg; ``n_elements + 1`` nodes.

    Returns
    -------
    LegDeflection
    """
    if tuple(result.sensor_names) != tuple(model.sensor_names):
        raise InputError("leg_deflection: the result was not produced by this model")
    eps = result.strain.copy()
    for j, leg in enumerate(model.legs):  # the gratings the solve left out
        for name in leg.sensor_names:
            eps[result.excluded_sensor[:, j] == name, model.sensor_index(name)] = np.nan
    n, n_legs = eps.shape[0], len(model.legs)
    x_all = np.zeros((n_legs, n_elements + 1))
    local = np.full((n, n_legs, n_elements + 1, 3), np.nan)
    glob = np.full_like(local, np.nan)
    dg = result.gravity_change_m_s2
    for j, leg in enumerate(model.legs):
        cols = np.flatnonzero(model.sensor_leg == j)
        e = eps[:, cols]
        patterns, inv = np.unique(np.isfinite(e), axis=0, return_inverse=True)
        for k, pat in enumerate(patterns):
            solved = np.isin(result.leg_status[:, j], ("ok", "degraded"))
            rows = np.flatnonzero((inv.ravel() == k) & solved)
            if rows.size == 0:
                continue
            mask = None if pat.all() else pat
            x, op_e, op_q = leg.deflection_operators(n_elements, mask)
            x_all[j] = x
            u = np.einsum("nim,fm->fni", op_e[:, :3], e[np.ix_(rows, np.flatnonzero(pat))])
            if dg is not None:
                q_local = leg.self_weight_load(dg[rows]) @ leg.local2global  # (f, 3) local
                u = u + np.einsum("niq,fq->fni", op_q[:, :3], q_local)
            local[rows, j] = u
            glob[rows, j] = u @ leg.local2global.T
        if not x_all[j].any():
            x_all[j] = np.linspace(0.0, leg.length_mm, n_elements + 1)
    return LegDeflection(x_all, local, glob, model.leg_names, np.array(result.t_s))


@dataclass(repr=False)
class NoisePropagation(Result):
    """Read-out noise through the linear chain (wavelength -> strain -> legs -> platform).

    Attributes
    ----------
    strain_covariance : ndarray, shape (m, m)
        Covariance of the strains (dimensionless^2), ``model.sensor_names`` order.
    end_shift_sigma_mm : ndarray, shape (J, 3)
        Standard deviation of each end node's shift, global (mm), all sensors working.
    mean_end_shift_sigma_mm : ndarray, shape (3,)
        Of the Eq. 18 mean shift (mm); exact, the map is linear.
    platform_displacement_sigma : ndarray, shape (6,)
        Of ``platform_displacement`` (mm, deg), to first order
        (:meth:`PlatformModel.linear_operator`).
    strain_noise_factor : ndarray, shape (m, s)
        Strain error per unit independent noise source (the m wavelengths, then
        the temperature sensors): ``strain_covariance = B B^T``.
    temperature_noise_factor : ndarray, shape (m, s)
        Error of each strain's compensating temperature per unit source (K):
        what the thermal-strain removal sees.
    sources : tuple of str, length s
        The noise sources' names.
    model_error_fraction : float
        The strain model's own error as a fraction of the displacement (the error
        vector's length over the displacement's): :func:`solve_platform` adds
        ``(f |t|)^2 / 3`` to each translation's variance and ``(f |r|)^2 / 3`` to each
        rotation's (``t``, ``r``: the frame's solved translation and rotation vectors;
        the mean end shift likewise). Not in the summary
        sigmas above (those are the read-out noise's, for the Monte Carlo checks).
    """

    strain_covariance: FloatArray
    end_shift_sigma_mm: FloatArray
    mean_end_shift_sigma_mm: FloatArray
    platform_displacement_sigma: FloatArray
    strain_noise_factor: FloatArray
    temperature_noise_factor: FloatArray
    sources: tuple[str, ...] = ()
    model_error_fraction: float = 0.0

    def __repr__(self) -> str:
        m = self.strain_covariance.shape[0]
        return (
            f"NoisePropagation({m} strains, {len(self.sources)} noise sources, "
            f"mean_end_shift_sigma_mm={np.round(self.mean_end_shift_sigma_mm, 6).tolist()}, "
            f"platform_displacement_sigma={np.round(self.platform_displacement_sigma, 6).tolist()})"
        )


def propagate_noise(
    sensors: SensorModel,
    model: PlatformModel,
    *,
    wavelength_noise_pm: float | None = None,
    temperature_noise_k: float | None = None,
    thermal: bool = True,
    model_error_fraction: float | None = None,
) -> NoisePropagation:
    """Predicted scatter of the solve from independent Gaussian read-out noise.

    A wavelength error ``d lambda`` is a strain error ``d lambda / (lambda0 (1 - p_e))``
    (Eq. 19); a temperature error ``dT`` of a leg's compensating sensor is
    ``-(xi + p_e alpha_f) dT / (1 - p_e)`` on every strain it compensates
    (correlated). The strain covariance goes through every leg's end operator
    (Eq. 8-15) and the platform's linear operator. The summary sigmas are for
    frames with all sensors working, the ``bonded`` model and the configured
    reference wavelengths; :func:`solve_platform` gives per-frame sigmas from
    the factors (lost and excluded sensors accounted for).

    Parameters
    ----------
    sensors : SensorModel
    model : PlatformModel
    wavelength_noise_pm : float, optional
        Standard deviation of every wavelength (pm), FBG temperature sensors too
        (default the configured ``[fbg.noise] wavelength_pm``).
    temperature_noise_k : float, optional
        Standard deviation of every thermometer reading (K) (default the
        configured ``temperature_k``).
    thermal : bool
        The summary sigmas with the legs' thermal strain removed (default: what
        the solve does when the strains carry temperatures); False for strains
        solved without temperatures.
    model_error_fraction : float, optional
        The strain model's own error, a fraction of the displacement, that
        :func:`solve_platform` adds to each frame's covariance (default the
        configured ``[fbg.noise] model_error_fraction``; 0: the read-out noise only).

    Returns
    -------
    NoisePropagation
    """
    wl = sensors.wavelength_noise_pm if wavelength_noise_pm is None else wavelength_noise_pm
    tk = sensors.temperature_noise_k if temperature_noise_k is None else temperature_noise_k
    fm = sensors.model_error_fraction if model_error_fraction is None else model_error_fraction
    for name, v, top in (
        ("wavelength_noise_pm", wl, np.inf), ("temperature_noise_k", tk, np.inf),
        ("model_error_fraction", fm, 0.5),  # the config's bound: half the displacement
    ):  # fmt: skip
        # a number, not a bool, a string or an array (as the configuration takes them)
        ok = isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(
            v, (bool, np.bool_)
        )
        if not (ok and np.isfinite(v) and 0 <= v < top):
            want = "a finite number >= 0" + ("" if top == np.inf else f" and < {top:g}")
            raise InputError(f"{name}: expected {want}, got {v!r}")
    wl, tk, fm = float(wl), float(tk), float(fm)
    k = 1.0 - sensors.photoelastic_pe
    chan = {s.name: s for s in sensors.strain}
    temp = {t.name: t for t in sensors.temperature}
    names = model.sensor_names
    m = len(names)
    t_names = list(
        dict.fromkeys(chan[n].temperature_sensor for n in names if chan[n].temperature_sensor)
    )
    b = np.zeros((m, m + len(t_names)))
    bt = np.zeros_like(b)
    lam0 = np.array([chan[n].wavelength_ref_nm for n in names])
    b[np.arange(m), np.arange(m)] = wl * 1e-3 / (lam0 * k)
    per_k = sensors.strain_per_k
    for c, tname in enumerate(t_names):
        t = temp[tname]
        sigma_t = tk if t.kind == "thermometer" else wl / float(t.sensitivity_pm_per_k)
        idx = [i for i, n in enumerate(names) if chan[n].temperature_sensor == tname]
        b[idx, m + c] = -per_k * sigma_t
        bt[idx, m + c] = sigma_t
    cov = b @ b.T
    alpha = float(model.thermal_expansion_per_k) if thermal else 0.0
    n_legs = len(model.legs)
    fac = np.zeros((n_legs, 3, b.shape[1]))
    for j, leg in enumerate(model.legs):
        cols = np.flatnonzero(model.sensor_leg == j)
        fac[j] = leg.end_operator()[:3] @ (b - alpha * bt)[cols]
        if alpha:
            fac[j] += alpha * np.outer(leg.local2global[:, 0] * leg.length_mm, bt[cols].mean(0))
    mean_f = fac.mean(axis=0)
    g = _pose_operator(model.end_points_mm)
    pf = g @ fac.reshape(-1, b.shape[1])
    return NoisePropagation(
        cov,
        np.sqrt((fac**2).sum(-1)),
        np.sqrt((mean_f**2).sum(-1)),
        np.sqrt((pf**2).sum(-1)),
        b,
        bt,
        tuple(names) + tuple(t_names),
        float(fm),
    )
