"""Compiled Newton forward kinematics (numba, ``fast`` extra): the algorithm of
:meth:`.kinematics.Hexapod.forward`, one pose at a time, tested against it; and the
strut limits of :meth:`.kinematics.Hexapod.check` in one pass.

Compiled on first use (:func:`_kernel_of`), not at import: importing the hexapod must
not import numba (0.4 s, and loading every kernel of the process's compiled paths
with it, which a one-pose ``antmet hexapod ik`` must not pay).
"""

from __future__ import annotations

import math

import numpy as np

from .. import _compiled
from .._compiled import available, jit

__all__ = ["available", "forward", "lengths", "limits"]

# the shared helpers the kernels call, bound on first use (_kernel_of)
rot_from_euler = euler_from_rot = so3_exp = solve6 = None
_KERNELS: dict = {}


def _kernel_of(name: str):
    """The compiled kernel ``name`` (numba imported and the helpers bound now)."""
    k = _KERNELS.get(name)
    if k is None:
        g = globals()
        for h in ("rot_from_euler", "euler_from_rot", "so3_exp", "solve6"):
            if g[h] is None:
                g[h] = getattr(_compiled, h)
        for h in ("_angle", "_strut"):  # the module's own helpers, compiled in place
            if not hasattr(g[h], "py_func"):
                g[h] = jit(g[h])
        k = _KERNELS[name] = jit(g[name])
    return k


_DEG = math.pi / 180.0


def _strut(r, t0, t1, t2, plat, base, i, rp, v):
    """Strut ``i`` of the pose ``(t, R)``: ``rp = R P_i`` and ``v = t + R P_i - B_i`` into
    the buffers given; returns its length ``|v|`` (the one loop of every kernel here)."""
    for a in range(3):
        rp[a] = r[a, 0] * plat[i, 0] + r[a, 1] * plat[i, 1] + r[a, 2] * plat[i, 2]
    v[0] = t0 + rp[0] - base[i, 0]
    v[1] = t1 + rp[1] - base[i, 1]
    v[2] = t2 + rp[2] - base[i, 2]
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


def _forward(
    base, plat, target, start, tol, max_iter, cap_mm, cap_rad, pose_out, iters_out, resid_out
):
    n = target.shape[0]
    r = np.zeros((3, 3))
    rexp = np.zeros((3, 3))
    rn = np.zeros((3, 3))
    jac = np.zeros((6, 6))
    f = np.zeros(6)
    y = np.zeros(6)
    step = np.zeros(6)
    eul = np.zeros(3)
    rp = np.zeros((6, 3))
    v = np.zeros(3)
    q = np.zeros(3)
    for k in range(n):
        rot_from_euler(start[k, 3] * _DEG, start[k, 4] * _DEG, start[k, 5] * _DEG, r)
        t0, t1, t2 = start[k, 0], start[k, 1], start[k, 2]
        it = 0
        while it < max_iter:
            worst = 0.0
            for i in range(6):
                ln = _strut(r, t0, t1, t2, plat, base, i, rp[i], v)
                f[i] = ln - target[k, i]
                worst = max(worst, abs(f[i]))
                u0, u1, u2 = v[0] / ln, v[1] / ln, v[2] / ln
                jac[i, 0], jac[i, 1], jac[i, 2] = u0, u1, u2
                jac[i, 3] = rp[i, 1] * u2 - rp[i, 2] * u1
                jac[i, 4] = rp[i, 2] * u0 - rp[i, 0] * u2
                jac[i, 5] = rp[i, 0] * u1 - rp[i, 1] * u0
            if worst <= tol:
                break
            for i in range(6):
                y[i] = -f[i]
            solve6(jac, y, step)
            mt = max(abs(step[0]), abs(step[1]), abs(step[2]))
            mr = max(abs(step[3]), abs(step[4]), abs(step[5]))
            scale = min(1.0, min(cap_mm / (mt + 1e-300), cap_rad / (mr + 1e-300)))
            t0 += step[0] * scale
            t1 += step[1] * scale
            t2 += step[2] * scale
            so3_exp(step[3] * scale, step[4] * scale, step[5] * scale, rexp)
            for a in range(3):
                for b in range(3):
                    rn[a, b] = rexp[a, 0] * r[0, b] + rexp[a, 1] * r[1, b] + rexp[a, 2] * r[2, b]
            for a in range(3):
                for b in range(3):
                    r[a, b] = rn[a, b]
            it += 1
        euler_from_rot(r, eul)
        pose_out[k, 0], pose_out[k, 1], pose_out[k, 2] = t0, t1, t2
        for a in range(3):
            pose_out[k, 3 + a] = eul[a] / _DEG
        # residual of the returned pose (its Euler angles, as the numpy path)
        rot_from_euler(eul[0], eul[1], eul[2], r)
        worst = 0.0
        for i in range(6):
            ln = _strut(r, pose_out[k, 0], pose_out[k, 1], pose_out[k, 2], plat, base, i, q, v)
            worst = max(worst, abs(ln - target[k, i]))
        resid_out[k] = worst
        iters_out[k] = it


def forward(base, plat, target, start, tol_mm, max_iter, cap_mm=10.0, cap_rad=0.1):
    """Batched FK: pose (N, 6), iterations (N,), residual (N,)."""
    n = target.shape[0]
    pose = np.empty((n, 6))
    iters = np.zeros(n, dtype=np.int64)
    resid = np.empty(n)
    _kernel_of("_forward")(
        np.ascontiguousarray(base),
        np.ascontiguousarray(plat),
        np.ascontiguousarray(target),
        np.ascontiguousarray(start),
        float(tol_mm),
        int(max_iter),
        float(cap_mm),
        float(cap_rad),
        pose,
        iters,
        resid,
    )
    return pose, iters, resid


def _strut_lengths(poses, plat, base, out):
    """``|t + R P_i - B_i|`` of each pose (n, 6) and strut i (``Hexapod.lengths``)."""
    r = np.zeros((3, 3))
    rp = np.zeros(3)
    v = np.zeros(3)
    for k in range(poses.shape[0]):
        rot_from_euler(poses[k, 3] * _DEG, poses[k, 4] * _DEG, poses[k, 5] * _DEG, r)
        for i in range(6):
            out[k, i] = _strut(r, poses[k, 0], poses[k, 1], poses[k, 2], plat, base, i, rp, v)


def lengths(hexapod, poses):
    """Strut lengths (n, 6) of poses (n, 6): :meth:`Hexapod.lengths`."""
    out = np.empty((poses.shape[0], 6))
    _kernel_of("_strut_lengths")(poses, *hexapod._joints_c(), out)
    return out


def _limits(poses, plat, base, u0_f, u0_s, rot_scale, ln_out, base_out, plat_out, cond_out):
    r = np.zeros((3, 3))
    jac = np.zeros((6, 6))
    u = np.zeros(3)
    us = np.zeros(3)
    rp = np.zeros(3)
    v = np.zeros(3)
    for k in range(poses.shape[0]):
        rot_from_euler(poses[k, 3] * _DEG, poses[k, 4] * _DEG, poses[k, 5] * _DEG, r)
        finite = True
        for i in range(6):
            ln = _strut(r, poses[k, 0], poses[k, 1], poses[k, 2], plat, base, i, rp, v)
            ln_out[k, i] = ln
            if ln > 0.0:
                u[0], u[1], u[2] = v[0] / ln, v[1] / ln, v[2] / ln
            else:  # a strut of no length has no axis: NaN, as numpy's 0 / 0 (never ok)
                u[0] = u[1] = u[2] = math.nan
            # the strut seen from the platform: R^T u
            for a in range(3):
                us[a] = r[0, a] * u[0] + r[1, a] * u[1] + r[2, a] * u[2]
            base_out[k, i] = _angle(u, u0_f[i])
            plat_out[k, i] = _angle(us, u0_s[i])
            jac[i, 0], jac[i, 1], jac[i, 2] = u[0], u[1], u[2]
            jac[i, 3] = (rp[1] * u[2] - rp[2] * u[1]) * rot_scale
            jac[i, 4] = (rp[2] * u[0] - rp[0] * u[2]) * rot_scale
            jac[i, 5] = (rp[0] * u[1] - rp[1] * u[0]) * rot_scale
            for a in range(6):
                if not math.isfinite(jac[i, a]):
                    finite = False
        if finite:
            s = np.linalg.svd(jac)[1]
            # numpy's s_max / s_min, inf at a singular pose (numba raises on / 0.0)
            cond_out[k] = s[0] / s[5] if s[5] > 0.0 else math.inf
        else:
            cond_out[k] = math.nan


def _angle(a, b):
    """Angle between unit vectors (deg), the atan2 form of ``kinematics._angle_deg``."""
    c0 = a[1] * b[2] - a[2] * b[1]
    c1 = a[2] * b[0] - a[0] * b[2]
    c2 = a[0] * b[1] - a[1] * b[0]
    s = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
    return math.atan2(s, a[0] * b[0] + a[1] * b[1] + a[2] * b[2]) / _DEG


def limits(hexapod, poses, rot_scale):
    """Strut lengths (n, 6), base and platform joint angles (n, 6, deg) and the scaled
    Jacobian's condition number (n,) of poses (n, 6): :meth:`Hexapod.check`'s inputs."""
    u0_f, u0_s = hexapod._nominal_axes()
    n = poses.shape[0]
    ln, bd, pd, cond = np.empty((n, 6)), np.empty((n, 6)), np.empty((n, 6)), np.empty(n)
    plat, base = hexapod._joints_c()
    _kernel_of("_limits")(poses, plat, base, u0_f, u0_s, float(rot_scale), ln, bd, pd, cond)
    return ln, bd, pd, cond
