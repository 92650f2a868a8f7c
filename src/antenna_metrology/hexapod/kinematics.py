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

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..config.models import HexapodSection
from ..errors import ShapeError
from ..frames import compose, euler_deg_from_rotation, invert, rt_from_pose, so3_exp, so3_log
from . import _kernel

__all__ = [
    "FKResult",
    "Hexapod",
    "LimitCheck",
    "command_from_measured_subreflector",
    "compensation_command",
    "workspace",
]

FloatArray = NDArray[np.float64]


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
class FKResult:
    """Forward kinematics outcome per pose (leading dims ``...``)."""

    pose: FloatArray
    iterations: NDArray[np.int64]
    residual_mm: FloatArray
    converged: NDArray[np.bool_]


@dataclass(frozen=True)
class LimitCheck:
    """Limits at poses ``(...)``.

    Attributes
    ----------
    ok : ndarray of bool, shape (...)
    excess : dict of str -> ndarray, shape (..., 6)
        By how much each strut exceeds each limit (mm or deg; 0 where within):
        ``strut_min_mm``, ``strut_max_mm``, ``stroke_mm``, ``base_joint_deg``,
        ``platform_joint_deg``.
    condition : ndarray, shape (...)
        Condition number of the Jacobian with its rotation columns scaled by
        the platform radius (so both halves are in mm).
    near_singular : ndarray of bool, shape (...)
    """

    ok: NDArray[np.bool_]
    excess: dict[str, FloatArray]
    condition: FloatArray
    near_singular: NDArray[np.bool_]

    def violations(self, index: int | tuple[int, ...] = ()) -> list[dict]:
        """Violated limits at one pose: ``[{"limit", "strut", "excess"}]``."""
        out = []
        for name, ex in self.excess.items():
            e = ex[index]
            for i in np.flatnonzero(e > 0):
                out.append({"limit": name, "strut": int(i), "excess": float(e[i])})
        return out


@dataclass(frozen=True)
class Hexapod:
    """A hexapod's geometry and limits (compiled from ``[hexapod]``)."""

    base_mm: FloatArray
    platform_mm: FloatArray
    pivot_mm: FloatArray
    nominal: FloatArray
    strut_min_mm: float
    strut_max_mm: float
    stroke_mm: float | None
    base_joint_max_deg: float
    platform_joint_max_deg: float
    singular_condition: float = 1e3
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    @classmethod
    def from_config(cls, hx: HexapodSection) -> Hexapod:
        lim = hx.limits
        return cls(
            np.asarray(hx.base_joints_mm, float),
            np.asarray(hx.platform_joints_mm, float),
            np.asarray(hx.pivot_mm, float),
            hx.nominal.as_array(),
            lim.strut_min_mm,
            lim.strut_max_mm,
            lim.stroke_mm,
            lim.base_joint_max_deg,
            lim.platform_joint_max_deg,
        )

    # ------------------------------------------------------------------ basics

    def _struts(self, pose: ArrayLike):
        p = np.asarray(pose, dtype=float)
        if p.shape[-1:] != (6,):
            raise ShapeError(f"pose: expected shape (..., 6), got {p.shape}")
        r, t = rt_from_pose(p)
        rp = np.einsum("...ij,kj->...ki", r, self.platform_mm)  # (..., 6, 3)
        vec = t[..., None, :] + rp - self.base_mm
        return r, rp, vec

    def lengths(self, pose: ArrayLike) -> FloatArray:
        """Inverse kinematics: strut lengths ``(..., 6)`` for poses ``(..., 6)``."""
        return np.linalg.norm(self._struts(pose)[2], axis=-1)

    @property
    def nominal_lengths(self) -> FloatArray:
        if "L0" not in self._cache:
            self._cache["L0"] = self.lengths(self.nominal)
        return self._cache["L0"]

    def jacobian(self, pose: ArrayLike) -> FloatArray:
        """``dL/d(t_mm, theta_rad)``, shape (..., 6, 6), rows ``[u_i, (R P_i) x u_i]``."""
        _, rp, vec = self._struts(pose)
        u = vec / np.linalg.norm(vec, axis=-1, keepdims=True)
        return np.concatenate([u, _cross(rp, u)], axis=-1)

    def joint_angles(self, pose: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Base and platform joint angles (deg), each (..., 6), from the nominal strut axes."""
        r, _, vec = self._struts(pose)
        u = vec / np.linalg.norm(vec, axis=-1, keepdims=True)
        if "u0" not in self._cache:
            r0, _, v0 = self._struts(self.nominal)
            u0 = v0 / np.linalg.norm(v0, axis=-1, keepdims=True)
            self._cache["u0"] = (u0, u0 @ r0)  # in F, and in S (rows: R0^T u0)
        u0_f, u0_s = self._cache["u0"]
        u_s = np.einsum("...ji,...kj->...ki", r, u)  # R^T u: strut seen from S
        return _angle_deg(u, u0_f), _angle_deg(u_s, u0_s)

    def pose_from_displacement(self, delta: ArrayLike) -> FloatArray:
        """Pose after a displacement ``(..., 6)`` in the subreflector's axes about the pivot:
        ``nominal o T(pivot) o delta o T(-pivot)``."""
        piv = np.concatenate([self.pivot_mm, np.zeros(3)])
        return compose(compose(self.nominal, piv), compose(delta, -piv))

    # ------------------------------------------------------------------ FK

    def forward(
        self,
        lengths_mm: ArrayLike,
        start: ArrayLike | None = None,
        *,
        tol_mm: float = 1e-12,
        max_iter: int = 50,
    ) -> FKResult:
        """Forward kinematics by Newton-Raphson on the analytic Jacobian, batched.

        Parameters
        ----------
        lengths_mm : array_like, shape (..., 6)
        start : array_like, shape (..., 6), optional
            Starting pose (previous solution); default the nominal pose.
        tol_mm : float
            Stop when every strut matches to this.
        """
        target = np.asarray(lengths_mm, dtype=float)
        if target.shape[-1:] != (6,):
            raise ShapeError(f"lengths_mm: expected shape (..., 6), got {target.shape}")
        batch = target.shape[:-1]
        target = target.reshape(-1, 6)
        n = target.shape[0]
        p0 = self.nominal if start is None else np.asarray(start, dtype=float)
        pose = np.broadcast_to(p0, (*batch, 6)).reshape(-1, 6).copy()
        if _kernel.available():
            pose, iters, final = _kernel.forward(
                self.base_mm, self.platform_mm, target, pose, tol_mm, max_iter
            )
            return FKResult(
                pose.reshape(*batch, 6),
                iters.reshape(batch),
                final.reshape(batch),
                (final <= max(tol_mm, 1e-9)).reshape(batch),
            )
        r, t = rt_from_pose(pose)
        iters = np.zeros(n, dtype=np.int64)
        active = np.ones(n, dtype=bool)
        resid = np.full(n, np.inf)
        p_t = self.platform_mm.T  # (3, 6)
        for _ in range(max_iter):
            # all rows while most still iterate (cheaper than gathering), then
            # only the stragglers
            rows = slice(None) if active.mean() > 0.5 else np.flatnonzero(active)
            rr, tt = r[rows], t[rows]
            rp = np.swapaxes(rr @ p_t, -1, -2)  # (m, 6, 3): R P_i
            vec = rp + (tt[:, None, :] - self.base_mm)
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
            # keep Newton inside its basin: at most 10 mm / 0.1 rad per step
            scale = np.minimum(
                1.0,
                np.minimum(
                    10.0 / (np.abs(step[:, :3]).max(-1) + 1e-300),
                    0.1 / (np.abs(step[:, 3:]).max(-1) + 1e-300),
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
            (final <= max(tol_mm, 1e-9)).reshape(batch),
        )

    # ------------------------------------------------------------------ limits

    def check(self, pose: ArrayLike) -> LimitCheck:
        """Strut, stroke and joint-angle limits, and the singularity measure, at poses."""
        ln = self.lengths(pose)
        base_deg, plat_deg = self.joint_angles(pose)
        z = np.zeros_like(ln)
        excess = {
            "strut_min_mm": np.maximum(self.strut_min_mm - ln, z),
            "strut_max_mm": np.maximum(ln - self.strut_max_mm, z),
            "stroke_mm": (
                np.maximum(np.abs(ln - self.nominal_lengths) - self.stroke_mm, z)
                if self.stroke_mm is not None
                else z
            ),
            "base_joint_deg": np.maximum(base_deg - self.base_joint_max_deg, z),
            "platform_joint_deg": np.maximum(plat_deg - self.platform_joint_max_deg, z),
        }
        # a pose with NaN (not measured) is never within limits
        ok = np.all(np.stack([e <= 0 for e in excess.values()]), axis=(0, -1)) & np.isfinite(
            ln
        ).all(-1)
        cond = self.condition(pose)
        with np.errstate(invalid="ignore"):
            near = np.asarray(cond) > self.singular_condition
        return LimitCheck(ok, excess, cond, near)

    def condition(self, pose: ArrayLike) -> FloatArray:
        """Jacobian condition number, rotation columns scaled by the platform radius."""
        jac = self.jacobian(pose)
        radius = float(np.linalg.norm(self.platform_mm[:, :2], axis=-1).mean())
        jac = jac * np.concatenate([np.ones(3), np.full(3, 1.0 / radius)])
        finite = np.isfinite(jac).all((-1, -2))
        out = np.full(jac.shape[:-2], np.nan)
        if np.any(finite):
            out[finite] = np.linalg.cond(jac[finite])
        return out if out.ndim else float(out)

    def nearest_reachable(
        self, pose_from: ArrayLike, pose_to: ArrayLike, iterations: int = 40
    ) -> tuple[FloatArray, FloatArray]:
        """Farthest pose within limits on the way from ``pose_from`` to ``pose_to``.

        The path is the straight one in translation and in the rotation vector
        (``t = t0 + s dt``, ``R = exp(s [w]x) R0``); bisection on ``s`` in [0, 1].
        Returns the pose and ``s`` (1: ``pose_to`` itself is reachable; 0 with
        the start returned when the start itself is out of range).
        """
        p0 = np.asarray(pose_from, dtype=float)
        p1 = np.asarray(pose_to, dtype=float)
        p0, p1 = np.broadcast_arrays(p0, p1)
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
        start_ok = self.check(p0).ok
        for _ in range(iterations):
            mid = 0.5 * (lo + hi)
            good = self.check(at(mid)).ok
            lo = np.where(good, mid, lo)
            hi = np.where(good, hi, mid)
        s = np.where(full, 1.0, np.where(start_ok, lo, 0.0))
        return at(s), s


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
    platform2antenna_nominal : array_like, shape (6,)
    platform_displacement : array_like, shape (..., 6)
        ``(dU, R1)`` as a pose vector in the antenna frame.
    """
    f2a0 = np.asarray(platform2antenna_nominal, dtype=float)
    s2a0 = compose(f2a0, hexapod.nominal)
    f2a = compose(np.asarray(platform_displacement, dtype=float), f2a0)
    return compose(invert(f2a), s2a0)


def command_from_measured_subreflector(
    hexapod: Hexapod,
    platform2antenna_nominal: ArrayLike,
    subreflector2antenna_measured: ArrayLike,
    current_command: ArrayLike,
) -> FloatArray:
    """Command from a measured subreflector pose (PSD chain): the platform's
    actual pose is ``S2A_measured o S2F_current^-1``; then as
    :func:`compensation_command`."""
    s2a0 = compose(np.asarray(platform2antenna_nominal, float), hexapod.nominal)
    f2a = compose(
        np.asarray(subreflector2antenna_measured, float), invert(np.asarray(current_command, float))
    )
    return compose(invert(f2a), s2a0)


def workspace(
    hexapod: Hexapod, *, max_mm: float = 1000.0, max_deg: float = 60.0, iterations: int = 50
) -> dict[str, tuple[float, float]]:
    """Reachable range of each DOF alone (the others at their nominal values).

    Displacements are about the pivot in the subreflector's axes
    (:meth:`Hexapod.pose_from_displacement`); bisection to 2^-50 of the bound.
    """
    from ..frames import POSE_FIELDS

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
            ends.append(sign * lo)
        out[name] = (float(ends[0]), float(ends[1]))
    return out
