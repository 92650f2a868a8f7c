"""Stewart-platform (hexapod) kinematics between the fixed platform and the subreflector.

Frames (docs/conventions.md): base joints ``B_i`` in the fixed-platform frame F,
platform joints ``P_i`` in the subreflector frame S; a pose is
``subreflector2platform`` (S in F). Strut i runs from ``B_i`` to ``t + R P_i``:

    l_i = t + R P_i - B_i,     L_i = |l_i|,     u_i = l_i / L_i.

Jacobian (velocity of the strut lengths): for ``t <- t + dt`` and a left
perturbation ``R <- exp([dtheta]x) R``, ``dL_i = u_i . dt + ((R P_i) x u_i) . dtheta``,
so its rows are ``[u_i^T, ((R P_i) x u_i)^T]`` (the issue's form).

Joint angles: each joint is taken as mounted along its strut at the nominal
pose; its angle is that between the strut now and then (base: in F;
platform: in S). Commanded displacements turn about the pivot
(:meth:`Hexapod.pose_from_displacement`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import _compiled
from ..errors import InputError, ShapeError
from ..frames import (
    POSE_FIELDS,
    compose,
    euler_deg_from_rotation,
    invert,
    pose_to_dict,
    rt_from_pose,
    so3_exp,
    so3_log,
)
from ..results import Result, jsonable
from ..units import limited, quantity, strut_name
from . import _kernel

if TYPE_CHECKING:  # the schema is read by duck typing, never imported at run time
    from ..config.models import HexapodSection

__all__ = [
    "LIMITS",
    "FKResult",
    "Hexapod",
    "LimitCheck",
    "NearestReachable",
    "PoseSolution",
    "StrutCommand",
    "Violation",
    "Workspace",
    "command_from_measured_subreflector",
    "compensate",
    "compensate_measured",
    "compensation_command",
    "workspace",
]

#: the limits checked, named as in ``[hexapod.limits]`` (the excess in the unit of the name)
LIMITS = (
    "strut_min_mm",
    "strut_max_mm",
    "stroke_mm",
    "base_joint_max_deg",
    "platform_joint_max_deg",
)

FloatArray = NDArray[np.float64]

#: strut lengths above this factor times the longest strut limit are refused (InputError)
LENGTH_LIMIT_FACTOR = 100.0

#: workspace ends are moved inwards by this fraction of the searched bound, so that
#: forward kinematics of an end's strut lengths (rounding ~1e-13 mm) is within limits
WORKSPACE_EDGE_TOL = 1e-9


def _floats(x: ArrayLike, name: str) -> FloatArray:
    """``np.asarray(x, float)`` with a ShapeError/InputError naming ``name``."""
    try:
        return np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: expected numbers, got {x!r} ({exc})") from None


def _finite_pose(p: FloatArray, name: str) -> None:
    if not np.isfinite(p).all():
        raise InputError(f"{name}: the pose must be finite (mm, deg), got {np.asarray(p).tolist()}")


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """Cross product along the last axis (np.cross without its axis shuffling)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def _angle_deg(a: FloatArray, b: FloatArray) -> FloatArray:
    """Angle between unit vectors along the last axis (atan2 form: precise when small)."""
    return np.rad2deg(np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1)))


@dataclass(frozen=True)
class FKResult(Result):
    """Forward kinematics outcome per pose (leading dims ``...``).

    Attributes
    ----------
    subreflector2platform : ndarray, shape (..., 6)
        The pose (mm, deg).
    iterations : ndarray of int, shape (...)
        Newton iterations used.
    residual_mm : ndarray, shape (...)
        Largest strut-length mismatch at the solution (mm).
    converged : ndarray of bool, shape (...)
        ``residual_mm`` within the tolerance (at least 1e-9 mm).
    """

    subreflector2platform: FloatArray
    iterations: NDArray[np.int64]
    residual_mm: FloatArray
    converged: NDArray[np.bool_]


@dataclass(frozen=True)
class Violation(Result):
    """One violated limit at one pose.

    Attributes
    ----------
    limit : str
        One of :data:`LIMITS` (the unit of ``excess`` is in its name).
    strut : int
        Strut index 0-5 (strut ``L{strut + 1}`` on screen, :meth:`text`).
    excess : float
        By how much the limit is exceeded (mm or deg, > 0).
    """

    limit: str
    strut: int
    excess: float

    def text(self) -> str:
        """``"strut L3: 99.96 mm below strut_min_mm"``: struts named L1-L6 as in
        ``--lengths`` (``strut`` stays 0-based in arrays; the JSON has both), the
        excess with its unit, "below" a minimum and "beyond" a maximum.

        Returns
        -------
        str
        """
        side = "below" if "_min_" in self.limit else "beyond"
        return f"strut {strut_name(self.strut)}: {quantity(self.limit, self.excess)} {side} " + (
            self.limit
        )

    def as_dict(self) -> dict[str, Any]:
        """The JSON: ``limit``, ``strut`` (0-based index), ``strut_name`` (``L1``-``L6``,
        as printed) and ``excess``.

        Returns
        -------
        dict
        """
        return {**super().as_dict(), "strut_name": strut_name(self.strut)}


@dataclass(frozen=True)
class LimitCheck(Result):
    """Limits at poses ``(...)``.

    Attributes
    ----------
    ok : ndarray of bool, shape (...)
    excess : dict of str -> ndarray, shape (..., 6)
        By how much each strut exceeds each limit (mm or deg; 0 where within), keyed
        by the limit's name in ``[hexapod.limits]``: ``strut_min_mm``, ``strut_max_mm``,
        ``stroke_mm``, ``base_joint_max_deg``, ``platform_joint_max_deg``.
    condition : ndarray, shape (...)
        Condition number of the Jacobian with its rotation columns scaled by
        the platform radius (so both halves are in mm).
    near_singular : ndarray of bool, shape (...)
    """

    ok: NDArray[np.bool_]
    excess: dict[str, FloatArray]
    condition: FloatArray
    near_singular: NDArray[np.bool_]

    def violations(self, index: int | tuple[int, ...] = ()) -> list[Violation]:
        """Violated limits at one pose.

        Parameters
        ----------
        index : int or tuple of int
            The pose's index into the batch; ``()`` for a single pose.

        Returns
        -------
        list of Violation
            Each violated limit with its strut and excess; empty if reachable.

        Raises
        ------
        InputError
            ``index`` is not a pose of the batch.
        """
        out = []
        for name, ex in self.excess.items():
            try:
                e = ex[index]
            except IndexError:
                raise InputError(
                    f"violations: index {index} is outside the batch {ex.shape[:-1]}"
                ) from None
            if e.shape != (6,):
                raise ShapeError(f"violations: index {index} selects shape {e.shape}, not (6,)")
            for i in np.flatnonzero(e > 0):
                out.append(Violation(name, int(i), float(e[i])))
        return out


@dataclass(frozen=True)
class NearestReachable(Result):
    """The farthest pose within limits on the straight way to a refused one.

    Attributes
    ----------
    subreflector2platform : ndarray, shape (6,)
        The pose (mm, deg).
    fraction : float (ndarray, shape (...), for a batch)
        How far along the way (0: the start, 1: the requested pose).
    lengths_mm : ndarray, shape (6,)
        Its strut lengths (mm).
    """

    subreflector2platform: FloatArray
    fraction: float
    lengths_mm: FloatArray

    def __iter__(self):
        """Unpacks as ``pose, fraction`` (what :meth:`Hexapod.nearest_reachable` returned
        before it returned this)."""
        return iter((self.subreflector2platform, self.fraction))

    def as_dict(self) -> dict[str, Any]:
        """``{"pose": {x_mm, ...}, "fraction", "lengths_mm"}``."""
        return {
            "pose": pose_to_dict(self.subreflector2platform),
            "fraction": float(self.fraction),
            "lengths_mm": self.lengths_mm.tolist(),
        }


@dataclass(frozen=True)
class StrutCommand(Result):
    """Strut lengths for one subreflector pose, checked against the limits (IK, Eq. A2).

    A pose beyond a limit is refused: ``status`` is ``out-of-range``, ``lengths_mm``
    is None (not to be sent) and ``nearest_reachable`` offers the farthest pose
    within limits on the straight way from the nominal pose.

    Attributes
    ----------
    subreflector2platform : ndarray, shape (6,)
        The requested pose (mm, deg).
    lengths_mm : ndarray, shape (6,), or None
        Strut lengths to send (mm); None when refused.
    requested_lengths_mm : ndarray, shape (6,)
        Strut lengths of the requested pose (mm), sent or not.
    delta_lengths_mm : ndarray, shape (6,)
        ``requested_lengths_mm - nominal lengths`` (mm): the strut changes of Eq. A2.
    status : str
        ``ok`` or ``out-of-range``.
    violations : list of Violation
    condition : float
        Jacobian condition number (rotation columns scaled by the platform radius).
    near_singular : bool
    nearest_reachable : NearestReachable or None
        Only when refused.
    """

    subreflector2platform: FloatArray
    lengths_mm: FloatArray | None
    requested_lengths_mm: FloatArray
    delta_lengths_mm: FloatArray
    status: str
    violations: list[Violation]
    condition: float
    near_singular: bool
    nearest_reachable: NearestReachable | None = None

    @property
    def ok(self) -> bool:
        """True when the command is within every limit (and may be sent)."""
        return self.status == "ok"

    def as_dict(self) -> dict[str, Any]:
        """The JSON of ``antmet hexapod ik``: ``pose`` (the commanded pose as
        ``{x_mm, ..., rz_deg}``, as :meth:`PoseSolution.as_dict`), ``lengths_mm`` (null
        when refused), ``delta_lengths_mm``, ``status``, ``violations``, ``condition``,
        ``near_singular``, and when refused ``nearest_reachable`` and ``requested_lengths_mm``."""
        doc: dict[str, Any] = {
            "pose": pose_to_dict(self.subreflector2platform),
            "lengths_mm": None if self.lengths_mm is None else self.lengths_mm.tolist(),
            "delta_lengths_mm": self.delta_lengths_mm.tolist(),
            "status": self.status,
            "violations": [v.as_dict() for v in self.violations],
            "condition": float(self.condition),
            "near_singular": bool(self.near_singular),
        }
        if self.nearest_reachable is not None:
            doc["nearest_reachable"] = self.nearest_reachable.as_dict()
            doc["requested_lengths_mm"] = self.requested_lengths_mm.tolist()
        return jsonable(doc)


@dataclass(frozen=True)
class PoseSolution(Result):
    """Forward kinematics of one set of strut lengths, checked against the limits.

    Attributes
    ----------
    subreflector2platform : ndarray, shape (6,)
        The pose (mm, deg).
    iterations : int
    residual_mm : float
        Largest strut-length mismatch (mm).
    status : str
        ``ok``, ``no-convergence`` or ``out-of-range``.
    violations : list of Violation
    condition : float
    """

    subreflector2platform: FloatArray
    iterations: int
    residual_mm: float
    status: str
    violations: list[Violation]
    condition: float

    def as_dict(self) -> dict[str, Any]:
        """The JSON of ``antmet hexapod fk``: ``pose`` as ``{x_mm, ..., rz_deg}``."""
        return jsonable(
            {
                "pose": pose_to_dict(self.subreflector2platform),
                "iterations": int(self.iterations),
                "residual_mm": float(self.residual_mm),
                "status": self.status,
                "violations": [v.as_dict() for v in self.violations],
                "condition": float(self.condition),
            }
        )


@dataclass(frozen=True)
class Workspace(Result):
    """Reachable range of each DOF alone (:func:`workspace`).

    Attributes
    ----------
    ranges : dict of str -> (float, float)
        Per pose field (``x_mm`` ... ``rz_deg``, the unit in the name): the
        ``(min, max)`` displacement about the pivot in the subreflector's axes.
    """

    ranges: dict[str, tuple[float, float]]

    def __getitem__(self, name: str) -> tuple[float, float]:
        if name not in self.ranges:
            raise InputError(f"workspace: {name!r} is not one of {list(self.ranges)}")
        return self.ranges[name]

    def as_dict(self) -> dict[str, Any]:
        """``{"ranges": {field: {"min", "max"}}}`` (the JSON of ``antmet hexapod workspace``)."""
        return {"ranges": {k: {"min": lo, "max": hi} for k, (lo, hi) in self.ranges.items()}}


@dataclass(frozen=True)
class Hexapod:
    """A hexapod's geometry and limits (compiled from ``[hexapod]``; Zhao et al. App. A).

    Attributes
    ----------
    base_joints_mm : ndarray, shape (6, 3)
        Base joints ``B_i`` in the fixed-platform frame (mm).
    platform_joints_mm : ndarray, shape (6, 3)
        Platform joints ``P_i`` in the subreflector frame (mm).
    pivot_mm : ndarray, shape (3,)
        Centre of commanded rotations in the subreflector frame (mm).
    subreflector2platform_nominal : ndarray, shape (6,)
        The nominal pose (mm, deg).
    strut_min_mm, strut_max_mm : float
        Strut length limits (mm).
    stroke_mm : float or None
        Limit of ``|L - L_nominal|`` (mm), None for none.
    base_joint_max_deg, platform_joint_max_deg : float
        Joint angle limits (deg), from the nominal strut axes.
    singular_condition : float
        Condition number above which a pose is flagged near-singular.
    """

    base_joints_mm: FloatArray
    platform_joints_mm: FloatArray
    pivot_mm: FloatArray
    subreflector2platform_nominal: FloatArray
    strut_min_mm: float
    strut_max_mm: float
    stroke_mm: float | None
    base_joint_max_deg: float
    platform_joint_max_deg: float
    singular_condition: float = 1e3
    # not an __init__ field: dataclasses.replace() gives the copy a cache of its own (it
    # handed on the original's, and with it the original's nominal lengths, joints and
    # platform radius: review of issue 13)
    _cache: dict = field(default_factory=dict, init=False, compare=False, repr=False)

    @classmethod
    def from_config(cls, hx: HexapodSection) -> Hexapod:
        """Compile a ``[hexapod]`` section (``cfg.hexapod`` of :func:`load_config`)."""
        lim = hx.limits
        return cls(
            np.asarray(hx.base_joints_mm, float),
            np.asarray(hx.platform_joints_mm, float),
            np.asarray(hx.pivot_mm, float),
            np.asarray(hx.nominal.as_array(), float),
            float(lim.strut_min_mm),
            float(lim.strut_max_mm),
            None if lim.stroke_mm is None else float(lim.stroke_mm),
            float(lim.base_joint_max_deg),
            float(lim.platform_joint_max_deg),
        )

    def __post_init__(self) -> None:
        for name, shape in (
            ("base_joints_mm", (6, 3)),
            ("platform_joints_mm", (6, 3)),
            ("pivot_mm", (3,)),
            ("subreflector2platform_nominal", (6,)),
        ):
            if np.shape(getattr(self, name)) != shape:
                raise ShapeError(
                    f"{name}: expected shape {shape}, got {np.shape(getattr(self, name))}"
                )

    # ------------------------------------------------------------------ basics

    def _struts(self, pose: ArrayLike):
        p = _floats(pose, "pose")
        if p.shape[-1:] != (6,):
            raise ShapeError(f"pose: expected shape (..., 6), got {p.shape}")
        r, t = rt_from_pose(p)
        rp = np.einsum("...ij,kj->...ki", r, self.platform_joints_mm)  # (..., 6, 3)
        vec = t[..., None, :] + rp - self.base_joints_mm
        return r, rp, vec

    def _joints_c(self) -> tuple[FloatArray, FloatArray]:
        """(platform, base) joints as C-ordered float64, for the compiled kernels."""
        if "joints" not in self._cache:
            self._cache["joints"] = tuple(
                np.ascontiguousarray(j, dtype=np.float64)
                for j in (self.platform_joints_mm, self.base_joints_mm)
            )
        return self._cache["joints"]

    def _nominal_axes(self) -> tuple[FloatArray, FloatArray]:
        """The struts' unit axes at the nominal pose, in F and in S (rows: R0^T u0)."""
        if "u0" not in self._cache:
            r0, _, v0 = self._struts(self.subreflector2platform_nominal)
            u0 = v0 / np.linalg.norm(v0, axis=-1, keepdims=True)
            self._cache["u0"] = (np.ascontiguousarray(u0), np.ascontiguousarray(u0 @ r0))
        return self._cache["u0"]

    @property
    def _rot_scale(self) -> float:
        """1 / the platform radius: the Jacobian's rotation columns in :meth:`condition`."""
        if "radius" not in self._cache:
            self._cache["radius"] = float(
                np.linalg.norm(self.platform_joints_mm[:, :2], axis=-1).mean()
            )
        return 1.0 / self._cache["radius"]

    def lengths(self, pose: ArrayLike) -> FloatArray:
        """Inverse kinematics, ``L_i = |t + R P_i - B_i|`` (Zhao et al. App. A), batched.

        Parameters
        ----------
        pose : array_like, shape (..., 6)
            subreflector2platform (mm, deg).

        Returns
        -------
        ndarray, shape (..., 6)
            Strut lengths (mm).
        """
        if _compiled.loaded():  # the compiled kernel for one or two dimensions of poses
            p = _floats(pose, "pose")
            if p.ndim in (1, 2) and p.shape[-1] == 6:
                out = _kernel.lengths(self, np.ascontiguousarray(p.reshape(-1, 6)))
                return out if p.ndim == 2 else out[0]
        return np.linalg.norm(self._struts(pose)[2], axis=-1)

    @property
    def nominal_lengths(self) -> FloatArray:
        """Strut lengths at the nominal pose ``L0`` (mm), shape (6,)."""
        if "L0" not in self._cache:
            self._cache["L0"] = self.lengths(self.subreflector2platform_nominal)
        return self._cache["L0"]

    def jacobian(self, pose: ArrayLike) -> FloatArray:
        """Strut-length Jacobian ``dL/d(t_mm, theta_rad)``, rows ``[u_i, (R P_i) x u_i]``.

        Parameters
        ----------
        pose : array_like, shape (..., 6)

        Returns
        -------
        ndarray, shape (..., 6, 6)
            For a translation ``dt`` (mm) and a left rotation vector (rad).
        """
        _, rp, vec = self._struts(pose)
        with np.errstate(invalid="ignore", divide="ignore"):  # a strut of no length: NaN
            u = vec / np.linalg.norm(vec, axis=-1, keepdims=True)
        return np.concatenate([u, _cross(rp, u)], axis=-1)

    def joint_angles(self, pose: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Base and platform joint angles from the nominal strut axes.

        Parameters
        ----------
        pose : array_like, shape (..., 6)

        Returns
        -------
        base_deg, platform_deg : ndarray, shape (..., 6)
            Angle of each strut from its nominal axis, seen from the base (fixed
            platform frame) and from the platform (subreflector frame) (deg).
        """
        r, _, vec = self._struts(pose)
        with np.errstate(invalid="ignore", divide="ignore"):  # a strut of no length: NaN
            u = vec / np.linalg.norm(vec, axis=-1, keepdims=True)
        u0_f, u0_s = self._nominal_axes()
        u_s = np.einsum("...ji,...kj->...ki", r, u)  # R^T u: strut seen from S
        return _angle_deg(u, u0_f), _angle_deg(u_s, u0_s)

    def pose_from_displacement(self, delta: ArrayLike) -> FloatArray:
        """Pose after a displacement in the subreflector's axes about the pivot.

        ``nominal o T(pivot) o delta o T(-pivot)``.

        Parameters
        ----------
        delta : array_like, shape (..., 6)
            Displacement (mm, deg).

        Returns
        -------
        ndarray, shape (..., 6)
            subreflector2platform (mm, deg).
        """
        piv = np.concatenate([self.pivot_mm, np.zeros(3)])
        return compose(compose(self.subreflector2platform_nominal, piv), compose(delta, -piv))

    # ------------------------------------------------------------------ FK

    @property
    def fk_step_limits(self) -> tuple[float, float]:
        """Largest forward-kinematics Newton step: (translation mm, rotation rad).

        A quarter of the mean nominal strut length and 0.25 rad: large enough that
        every reachable pose is a few steps away, small enough to keep Newton in
        the basin of the nominal assembly mode.

        Returns
        -------
        tuple of float
            ``(mm, rad)``.
        """
        return 0.25 * float(np.mean(self.nominal_lengths)), 0.25

    def forward(
        self,
        lengths_mm: ArrayLike,
        start: ArrayLike | None = None,
        *,
        tol_mm: float = 1e-12,
        max_iter: int = 100,
    ) -> FKResult:
        """Forward kinematics by Newton-Raphson on the analytic Jacobian, batched.

        Parameters
        ----------
        lengths_mm : array_like, shape (..., 6)
            Strut lengths (mm).
        start : array_like, shape (..., 6), optional
            Starting pose (previous solution); default the nominal pose.
        tol_mm : float
            Stop when every strut matches to this (mm).
        max_iter : int
            Newton iterations at most.

        Returns
        -------
        FKResult
            Batched like ``lengths_mm``; ``converged`` also requires a finite pose.

        Raises
        ------
        InputError
            A length is not finite, not positive, or above :data:`LENGTH_LIMIT_FACTOR`
            times the longest strut limit; or ``start`` is not finite.

        Notes
        -----
        Each Newton step is limited to a quarter of the mean nominal strut length
        in translation and 0.25 rad in rotation (:attr:`fk_step_limits`), scaled
        with the hexapod: a fixed 10 mm cap (before issue 10) made reachable but
        distant poses of a large hexapod (600 mm on the 110 m telescope's) report
        ``no-convergence`` after 50 iterations.
        """
        target = _floats(lengths_mm, "lengths_mm")
        if target.shape[-1:] != (6,):
            raise ShapeError(f"lengths_mm: expected shape (..., 6), got {target.shape}")
        self._check_lengths(target)
        batch = target.shape[:-1]
        target = target.reshape(-1, 6)
        n = target.shape[0]
        if start is None:
            p0 = self.subreflector2platform_nominal
        else:
            p0 = _floats(start, "start")
            if p0.shape[-1:] != (6,):
                raise ShapeError(f"start: expected shape (..., 6) or (6,), got {p0.shape}")
            _finite_pose(p0, "start")
        try:
            pose = np.broadcast_to(p0, (*batch, 6)).reshape(-1, 6).copy()
        except ValueError:
            raise ShapeError(
                f"start: shape {p0.shape} does not broadcast to the lengths' {(*batch, 6)}"
            ) from None
        if _kernel.available():
            pose, iters, final = _kernel.forward(
                self.base_joints_mm,
                self.platform_joints_mm,
                target,
                pose,
                tol_mm,
                max_iter,
                *self.fk_step_limits,
            )
            return FKResult(
                pose.reshape(*batch, 6),
                iters.reshape(batch),
                final.reshape(batch),
                ((final <= max(tol_mm, 1e-9)) & np.isfinite(pose).all(-1)).reshape(batch),
            )
        cap_mm, cap_rad = self.fk_step_limits
        r, t = rt_from_pose(pose)
        iters = np.zeros(n, dtype=np.int64)
        active = np.ones(n, dtype=bool)
        resid = np.full(n, np.inf)
        p_t = self.platform_joints_mm.T  # (3, 6)
        for _ in range(max_iter):
            # all rows while most still iterate (cheaper than gathering), then
            # only the stragglers
            rows = slice(None) if active.mean() > 0.5 else np.flatnonzero(active)
            rr, tt = r[rows], t[rows]
            rp = np.swapaxes(rr @ p_t, -1, -2)  # (m, 6, 3): R P_i
            vec = rp + (tt[:, None, :] - self.base_joints_mm)
            ln = np.sqrt(np.einsum("mki,mki->mk", vec, vec))
            f = ln - target[rows]
            res = np.abs(f).max(-1)
            resid[rows] = res
            go = (res > tol_mm) & active[rows]
            if isinstance(rows, slice):
                idx = np.flatnonzero(go)
            else:
                idx = rows[go]
            active[:] = False
            active[idx] = True
            if idx.size == 0:
                break
            if isinstance(rows, slice):
                rp, vec, ln, f = rp[idx], vec[idx], ln[idx], f[idx]
            else:
                rp, vec, ln, f = rp[go], vec[go], ln[go], f[go]
            u = vec / ln[..., None]
            jac = np.concatenate([u, _cross(rp, u)], axis=-1)
            try:
                step = -np.linalg.solve(jac, f[..., None])[..., 0]
            except np.linalg.LinAlgError:
                step = -(np.linalg.pinv(jac) @ f[..., None])[..., 0]
            # keep Newton inside its basin: steps limited in proportion to the
            # hexapod's size (fk_step_limits)
            scale = np.minimum(
                1.0,
                np.minimum(
                    cap_mm / (np.abs(step[:, :3]).max(-1) + 1e-300),
                    cap_rad / (np.abs(step[:, 3:]).max(-1) + 1e-300),
                ),
            )
            step *= scale[:, None]
            t[idx] += step[:, :3]
            r[idx] = so3_exp(step[:, 3:]) @ r[idx]
            iters[idx] += 1
        pose = np.concatenate([t, euler_deg_from_rotation(r)], axis=-1)
        final = np.abs(self.lengths(pose) - target).max(-1)
        return FKResult(
            pose.reshape(*batch, 6),
            iters.reshape(batch),
            final.reshape(batch),
            ((final <= max(tol_mm, 1e-9)) & np.isfinite(pose).all(-1)).reshape(batch),
        )

    def _check_lengths(self, target: FloatArray) -> None:
        """InputError unless every strut length is finite, positive and not absurd."""
        limit = LENGTH_LIMIT_FACTOR * max(self.strut_max_mm, float(np.max(self.nominal_lengths)))
        with np.errstate(invalid="ignore"):
            bad = ~np.isfinite(target) | (target <= 0) | (target > limit)
        if bad.any():
            # struts by name (L1-L6, as in --lengths), with the pose index for a batch
            got = [
                (f"pose {tuple(i[:-1])} " if target.ndim > 1 else "")
                + f"{strut_name(i[-1])} = {float(target[tuple(i)])!r}"
                for i in np.argwhere(bad).tolist()
            ]
            raise InputError(
                f"lengths_mm: strut lengths must be finite, > 0 and at most {limit:.6g} mm "
                f"({LENGTH_LIMIT_FACTOR:g} x the longest strut limit); got "
                + ", ".join(limited(got, 6))
            )

    # ------------------------------------------------------------------ limits

    def length_excess(self, lengths_mm: ArrayLike) -> dict[str, FloatArray]:
        """How far strut lengths are beyond ``strut_min_mm``, ``strut_max_mm`` and
        ``stroke_mm`` (mm, >= 0; 0: within), by limit name, each shaped as the lengths.

        Parameters
        ----------
        lengths_mm : array_like, shape (..., 6)

        Returns
        -------
        dict of str -> ndarray
        """
        ln = np.asarray(lengths_mm, dtype=float)
        z = np.zeros_like(ln)
        return {
            "strut_min_mm": np.maximum(self.strut_min_mm - ln, z),
            "strut_max_mm": np.maximum(ln - self.strut_max_mm, z),
            "stroke_mm": (
                np.maximum(np.abs(ln - self.nominal_lengths) - self.stroke_mm, z)
                if self.stroke_mm is not None
                else z
            ),
        }

    def check(self, pose: ArrayLike) -> LimitCheck:
        """Strut, stroke and joint-angle limits, and the singularity measure.

        Parameters
        ----------
        pose : array_like, shape (..., 6)

        Returns
        -------
        LimitCheck
        """
        p = _floats(pose, "pose")
        if _compiled.loaded() and p.ndim in (1, 2) and p.shape[-1] == 6:
            # one compiled pass for the lengths, the joint angles and the condition
            # number (the numpy path's ~0.2 ms of small-array calls, per strut command)
            rows = np.ascontiguousarray(p.reshape(-1, 6))
            ln, base_deg, plat_deg, cond = _kernel.limits(self, rows, self._rot_scale)
            if p.ndim == 1:
                ln, base_deg, plat_deg, cond = ln[0], base_deg[0], plat_deg[0], float(cond[0])
        else:
            ln = self.lengths(p)
            base_deg, plat_deg = self.joint_angles(p)
            cond = self.condition(p)
        z = np.zeros_like(ln)
        excess = {
            **self.length_excess(ln),
            "base_joint_max_deg": np.maximum(base_deg - self.base_joint_max_deg, z),
            "platform_joint_max_deg": np.maximum(plat_deg - self.platform_joint_max_deg, z),
        }
        # a pose with NaN (not measured) is never within limits
        ok = np.all(np.stack([e <= 0 for e in excess.values()]), axis=(0, -1)) & np.isfinite(
            ln
        ).all(-1)
        with np.errstate(invalid="ignore"):
            near = np.asarray(cond) > self.singular_condition
        return LimitCheck(ok, excess, cond, near)

    def condition(self, pose: ArrayLike) -> FloatArray:
        """Jacobian condition number, rotation columns scaled by the platform radius.

        Parameters
        ----------
        pose : array_like, shape (..., 6)

        Returns
        -------
        ndarray, shape (...), or float
            Dimensionless; NaN where the pose is not finite.
        """
        jac = self.jacobian(pose)
        jac = jac * np.concatenate([np.ones(3), np.full(3, self._rot_scale)])
        finite = np.isfinite(jac).all((-1, -2))
        out = np.full(jac.shape[:-2], np.nan)
        if np.any(finite):
            out[finite] = np.linalg.cond(jac[finite])
        return out if out.ndim else float(out)

    def nearest_reachable(
        self, pose_from: ArrayLike, pose_to: ArrayLike, iterations: int = 40
    ) -> NearestReachable:
        """Farthest pose within limits on the way from ``pose_from`` to ``pose_to``.

        The path is the straight one in translation and in the rotation vector
        (``t = t0 + s dt``, ``R = exp(s [w]x) R0``); bisection on ``s`` in [0, 1].
        Parameters
        ----------
        pose_from, pose_to : array_like, shape (..., 6)
        iterations : int
            Bisection steps.

        Returns
        -------
        NearestReachable
            ``subreflector2platform`` (..., 6), ``fraction`` ``s`` (...; 1: ``pose_to``
            itself is reachable) and ``lengths_mm`` (..., 6); it unpacks as
            ``pose, fraction = ...`` (the tuple it returned before).

        Raises
        ------
        InputError
            A pose is not finite, or ``pose_from`` is itself beyond a limit.
        """
        p0 = _floats(pose_from, "pose_from")
        p1 = _floats(pose_to, "pose_to")
        for name, p in (("pose_from", p0), ("pose_to", p1)):
            if p.shape[-1:] != (6,):
                raise ShapeError(f"{name}: expected shape (..., 6), got {p.shape}")
            _finite_pose(p, name)
        try:
            p0, p1 = np.broadcast_arrays(p0, p1)
        except ValueError:
            raise ShapeError(
                f"pose_from {p0.shape} and pose_to {p1.shape} do not broadcast"
            ) from None
        if not np.all(self.check(p0).ok):
            raise InputError(
                "nearest_reachable: the start pose_from is itself beyond a limit: "
                "there is no reachable pose on the way to report (start from a pose "
                "within limits, e.g. the nominal one)"
            )
        r0, t0 = rt_from_pose(p0)
        r1, t1 = rt_from_pose(p1)
        rel = r1 @ np.swapaxes(r0, -1, -2)
        w = so3_log(rel)

        def at(s):
            r = so3_exp(w * s[..., None]) @ r0
            return np.concatenate([t0 + (t1 - t0) * s[..., None], euler_deg_from_rotation(r)], -1)

        lo = np.zeros(p0.shape[:-1])
        hi = np.ones(p0.shape[:-1])
        full = self.check(p1).ok
        for _ in range(iterations):
            mid = 0.5 * (lo + hi)
            good = self.check(at(mid)).ok
            lo = np.where(good, mid, lo)
            hi = np.where(good, hi, mid)
        s = np.where(full, 1.0, lo)
        q = at(s)
        return NearestReachable(q, float(s) if s.ndim == 0 else s, self.lengths(q))

    # ------------------------------------------------------------------ commands

    def command(self, pose: ArrayLike, *, relative: bool = False) -> StrutCommand:
        """Strut lengths for one pose, refused beyond a limit (``antmet hexapod ik``).

        Parameters
        ----------
        pose : array_like, shape (6,)
            subreflector2platform (mm, deg), or with ``relative`` a displacement
            about the pivot (:meth:`pose_from_displacement`).
        relative : bool

        Returns
        -------
        StrutCommand

        Raises
        ------
        InputError
            The pose is not finite (a NaN pose is never commanded).
        """
        p = _floats(pose, "pose")
        if p.shape != (6,):
            raise ShapeError(f"pose: expected shape (6,), got {p.shape}")
        _finite_pose(p, "pose")
        if relative:
            p = self.pose_from_displacement(p)
        _finite_pose(p, "pose")
        lengths = self.lengths(p)
        chk = self.check(p)
        near = None
        if not chk.ok:
            near = self.nearest_reachable(self.subreflector2platform_nominal, p)
        return StrutCommand(
            subreflector2platform=p,
            lengths_mm=lengths if chk.ok else None,
            requested_lengths_mm=lengths,
            delta_lengths_mm=lengths - self.nominal_lengths,
            status="ok" if chk.ok else "out-of-range",
            violations=chk.violations(),
            condition=float(chk.condition),
            near_singular=bool(chk.near_singular),
            nearest_reachable=near,
        )

    def solve_pose(self, lengths_mm: ArrayLike, start: ArrayLike | None = None) -> PoseSolution:
        """Forward kinematics of one set of strut lengths, checked (``antmet hexapod fk``).

        Parameters
        ----------
        lengths_mm : array_like, shape (6,)
            Strut lengths (mm).
        start : array_like, shape (6,), optional
            Starting pose; default the nominal pose.

        Returns
        -------
        PoseSolution
            ``status`` ``no-convergence`` when Newton did not converge, else
            ``out-of-range`` when the pose is beyond a limit, else ``ok``.

        Raises
        ------
        InputError
            A length is not finite, not positive, or above
            :data:`LENGTH_LIMIT_FACTOR` times the longest strut limit.
        """
        ln = _floats(lengths_mm, "lengths_mm")
        if ln.shape != (6,):
            raise ShapeError(f"lengths_mm: expected shape (6,), got {ln.shape}")
        res = self.forward(ln, start)
        chk = self.check(res.subreflector2platform)
        if not res.converged:
            status = "no-convergence"
        else:
            status = "ok" if chk.ok else "out-of-range"
        return PoseSolution(
            res.subreflector2platform,
            int(res.iterations),
            float(res.residual_mm),
            status,
            chk.violations(),
            float(chk.condition),
        )


def compensation_command(
    hexapod: Hexapod,
    platform2antenna_nominal: ArrayLike,
    platform_displacement: ArrayLike,
) -> FloatArray:
    """Subreflector2platform command that keeps the subreflector at its nominal
    antenna-frame pose when the fixed platform has moved (Zhao et al. Eq. A1-A2).

    The fixed platform's measured change ``(dU, R1)`` is a rigid motion in the
    antenna frame, ``U1 = R1 U0 + dU`` (Eq. A1): ``F2A = (dU, R1) o F2A_nominal``.
    The subreflector must stay at ``S2A_nominal = F2A_nominal o S2F_nominal``,
    so the command is ``S2F = F2A^-1 o S2A_nominal``; the strut changes of
    Eq. A2 are then ``lengths(S2F) - lengths(S2F_nominal)``.

    Parameters
    ----------
    hexapod : Hexapod
    platform2antenna_nominal : array_like, shape (6,)
        The fixed platform in the antenna frame at rest (mm, deg).
    platform_displacement : array_like, shape (..., 6)
        ``(dU, R1)`` as a pose vector in the antenna frame (mm, deg).

    Returns
    -------
    ndarray, shape (..., 6)
        The subreflector2platform command (mm, deg).
    """
    f2a0 = _pose(platform2antenna_nominal, "platform2antenna_nominal", batch=False)
    s2a0 = compose(f2a0, hexapod.subreflector2platform_nominal)
    f2a = compose(_pose(platform_displacement, "platform_displacement"), f2a0)
    return compose(invert(f2a), s2a0)


def command_from_measured_subreflector(
    hexapod: Hexapod,
    platform2antenna_nominal: ArrayLike,
    subreflector2antenna_measured: ArrayLike,
    current_command: ArrayLike,
) -> FloatArray:
    """Command from a measured subreflector pose (PSD chain; Zhao et al. Eq. A1-A2).

    The platform's actual pose is ``F2A = S2A_measured o S2F_current^-1``; then as
    :func:`compensation_command`, ``S2F = F2A^-1 o S2A_nominal``.

    Parameters
    ----------
    hexapod : Hexapod
    platform2antenna_nominal : array_like, shape (6,)
        The fixed platform in the antenna frame at rest (mm, deg).
    subreflector2antenna_measured : array_like, shape (..., 6)
        The measured subreflector pose (mm, deg).
    current_command : array_like, shape (..., 6)
        The subreflector2platform command in force when it was measured.

    Returns
    -------
    ndarray, shape (..., 6)
        The new subreflector2platform command (mm, deg).
    """
    f2a0 = _pose(platform2antenna_nominal, "platform2antenna_nominal", batch=False)
    s2a0 = compose(f2a0, hexapod.subreflector2platform_nominal)
    f2a = compose(
        _pose(subreflector2antenna_measured, "subreflector2antenna_measured"),
        invert(_pose(current_command, "current_command")),
    )
    return compose(invert(f2a), s2a0)


def compensate(
    hexapod: Hexapod, platform2antenna_nominal: ArrayLike, platform_displacement: ArrayLike
) -> StrutCommand:
    """Eq. A1-A2 as a checked command: :func:`compensation_command`, then
    :meth:`Hexapod.command` (strut lengths, changes, limits).

    Parameters
    ----------
    hexapod : Hexapod
    platform2antenna_nominal : array_like, shape (6,)
    platform_displacement : array_like, shape (6,)
        ``(dU, R1)`` of the fixed platform in the antenna frame (mm, deg).

    Returns
    -------
    StrutCommand
        ``delta_lengths_mm`` are Eq. A2's strut changes.
    """
    return hexapod.command(
        compensation_command(hexapod, platform2antenna_nominal, platform_displacement)
    )


def compensate_measured(
    hexapod: Hexapod,
    platform2antenna_nominal: ArrayLike,
    subreflector2antenna_measured: ArrayLike,
    current_command: ArrayLike,
) -> StrutCommand:
    """:func:`command_from_measured_subreflector` as a checked command (see :func:`compensate`).

    Parameters
    ----------
    hexapod : Hexapod
    platform2antenna_nominal : array_like, shape (6,)
    subreflector2antenna_measured : array_like, shape (6,)
    current_command : array_like, shape (6,)

    Returns
    -------
    StrutCommand
    """
    return hexapod.command(
        command_from_measured_subreflector(
            hexapod, platform2antenna_nominal, subreflector2antenna_measured, current_command
        )
    )


def _pose(x: ArrayLike, name: str, batch: bool = True) -> FloatArray:
    p = np.asarray(x, dtype=float)
    if (p.shape != (6,)) if not batch else (p.ndim == 0 or p.shape[-1] != 6):
        raise ShapeError(f"{name}: expected shape {'(..., 6)' if batch else '(6,)'}, got {p.shape}")
    return p


def workspace(
    hexapod: Hexapod, *, max_mm: float = 1000.0, max_deg: float = 60.0, iterations: int = 50
) -> Workspace:
    """Reachable range of each DOF alone (the others at their nominal values).

    Displacements are about the pivot in the subreflector's axes
    (:meth:`Hexapod.pose_from_displacement`); bisection to 2^-iterations of the bound,
    then each end moved inwards by :data:`WORKSPACE_EDGE_TOL` (1e-9) of the bound, so
    that an end is within limits both as a command (IK) and as the pose forward
    kinematics finds from its strut lengths (rounding of ~1e-13 mm).

    Parameters
    ----------
    hexapod : Hexapod
    max_mm, max_deg : float
        Largest translation (mm) and rotation (deg) searched.
    iterations : int
        Bisection steps per end.

    Returns
    -------
    Workspace

    Raises
    ------
    InputError
        ``max_mm`` or ``max_deg`` not finite and positive, ``iterations`` < 1, or
        the nominal pose beyond a limit.
    """
    for name, v in (("max_mm", max_mm), ("max_deg", max_deg)):
        if not (np.isfinite(v) and v > 0):
            raise InputError(f"workspace: {name} must be finite and > 0, got {v!r}")
    if int(iterations) != iterations or iterations < 1:
        raise InputError(f"workspace: iterations must be an integer >= 1, got {iterations!r}")
    if not hexapod.check(hexapod.subreflector2platform_nominal).ok:
        raise InputError("workspace: the nominal pose itself is beyond a limit")
    out = {}
    for k, name in enumerate(POSE_FIELDS):
        bound = max_mm if k < 3 else max_deg
        ends = []
        for sign in (-1.0, 1.0):
            lo, hi = 0.0, bound
            d = np.zeros(6)
            d[k] = sign * hi
            if hexapod.check(hexapod.pose_from_displacement(d)).ok:
                ends.append(sign * hi)
                continue
            for _ in range(iterations):
                mid = 0.5 * (lo + hi)
                d[k] = sign * mid
                if hexapod.check(hexapod.pose_from_displacement(d)).ok:
                    lo = mid
                else:
                    hi = mid
            # inwards by WORKSPACE_EDGE_TOL of the bound: the reported end is
            # then within limits for IK and for FK of its lengths alike
            ends.append(sign * max(lo - WORKSPACE_EDGE_TOL * bound, 0.0))
        out[name] = (float(ends[0]), float(ends[1]))
    return Workspace(out)
