"""Shared compiled helpers (numba, the ``fast`` extra); plain Python without it.

``available()`` says whether the compiled kernels can be used (numba installed
and ``ANTMET_NO_NUMBA`` unset; the tests run both paths). Nothing here imports
numba at import time: importing it costs about 0.4 s, and compiling or loading
the cached kernels more, which a 10-frame job must not pay. :func:`jit` imports
numba on first use (when a kernel module is imported), and the helpers below
(``rot_from_euler``, ...) are compiled on first access as module attributes.

The pose algebra (``frames.compose``/``invert`` and the covariance fusion of
``pipeline.fusion`` here; the strut lengths and limits of ``hexapod`` in
``hexapod/_kernel.py``) has compiled kernels, taken only once numba is loaded in the
process (:func:`loaded`; the monitor loads it through ``Pipeline.warm_up``), never
loading it themselves: a
compose of a few rows costs ~35 us of numpy's call overhead, 2-7 us compiled, and
the monitor makes tens of them per PSD frame. Each is tested against its numpy path
(the same values to rounding, an angle at +-180 deg on either side of the cut;
tests/test_frames.py, tests/hexapod, tests/pipeline). Importing a chain never imports
numba (the hexapod's kernels compile on first use).

numba's on-disk cache of the compiled kernels goes to a per-user folder
(``$XDG_CACHE_HOME/antenna-metrology/numba``, by default
``~/.cache/antenna-metrology/numba``) rather than beside the installed sources,
which may be read-only; ``NUMBA_CACHE_DIR`` set by the user wins.
"""

from __future__ import annotations

import importlib.util
import math
import os
import sys
from typing import Any

import numpy as np

# and the helpers of _LAZY, compiled on first access
__all__ = ["available", "jit", "load", "loaded"]


def _cache_dir() -> str:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "antenna-metrology", "numba")


_HAVE = not os.environ.get("ANTMET_NO_NUMBA") and importlib.util.find_spec("numba") is not None
if _HAVE:  # pragma: no cover - depends on the environment
    # before numba reads its configuration; only if the user has not chosen
    os.environ.setdefault("NUMBA_CACHE_DIR", _cache_dir())


def available() -> bool:
    """True when the compiled kernels can be used (numba installed, not turned off)."""
    return _HAVE and not os.environ.get("ANTMET_NO_NUMBA")


def loaded() -> bool:
    """True when the compiled kernels can be used and numba is already imported in
    this process (something asked for a kernel): the rule of the helpers that must
    not load numba for a short job themselves (``frames.compose``, the strain
    stream's screening)."""
    return available() and "numba" in sys.modules


def load() -> bool:
    """Import numba now (when available), so that the helpers that follow
    :func:`loaded` take their compiled kernels from here on.

    Returns
    -------
    bool
        :func:`loaded`.
    """
    if available():
        import numba  # noqa: F401  (deliberately lazy: module docstring)
    return loaded()


def jit(f):
    """``numba.njit(cache=True)`` of ``f`` when numba is available (imported
    here, on first use), else ``f`` itself."""
    if not _HAVE:
        return f
    import numba  # deliberately lazy (module docstring)

    # nogil: a kernel runs beside a thread that reads the next chunk (psd solve)
    return numba.njit(cache=True, fastmath=False, nogil=True)(f)


def _rot_from_euler(rx, ry, rz, out):
    cx, cy, cz = math.cos(rx), math.cos(ry), math.cos(rz)
    sx, sy, sz = math.sin(rx), math.sin(ry), math.sin(rz)
    out[0, 0] = cz * cy
    out[0, 1] = cz * sy * sx - sz * cx
    out[0, 2] = cz * sy * cx + sz * sx
    out[1, 0] = sz * cy
    out[1, 1] = sz * sy * sx + cz * cx
    out[1, 2] = sz * sy * cx - cz * sx
    out[2, 0] = -sy
    out[2, 1] = cy * sx
    out[2, 2] = cy * cx


def _euler_from_rot(m, out):
    cy = math.hypot(m[0, 0], m[1, 0])
    out[1] = math.atan2(-m[2, 0], cy)
    if cy < 1e-12:
        out[0] = math.atan2(-m[1, 2], m[1, 1])
        out[2] = 0.0
    else:
        out[0] = math.atan2(m[2, 1], m[2, 2])
        out[2] = math.atan2(m[1, 0], m[0, 0])


def _so3_exp(w0, w1, w2, out):
    th = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    if th < 1e-8:
        a = 1.0 - th * th / 6.0
        b = 0.5 - th * th / 24.0
    else:
        a = math.sin(th) / th
        b = (1.0 - math.cos(th)) / (th * th)
    # R = I + a K + b K^2 with K = [w]x; K^2 = w w^T - |w|^2 I
    n2 = w0 * w0 + w1 * w1 + w2 * w2
    w = (w0, w1, w2)
    for i in range(3):
        for j in range(3):
            out[i, j] = b * w[i] * w[j]
        out[i, i] += 1.0 - b * n2
    out[0, 1] -= a * w2
    out[0, 2] += a * w1
    out[1, 0] += a * w2
    out[1, 2] -= a * w0
    out[2, 0] -= a * w1
    out[2, 1] += a * w0


def _mat3(a, b, out):
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]


def _solve6(a, y, x):
    """Gaussian elimination with partial pivoting; a and y are overwritten."""
    n = 6
    for c in range(n):
        p = c
        for i in range(c + 1, n):
            if abs(a[i, c]) > abs(a[p, c]):
                p = i
        if p != c:
            for j in range(n):
                a[c, j], a[p, j] = a[p, j], a[c, j]
            y[c], y[p] = y[p], y[c]
        piv = a[c, c]
        if piv == 0.0:
            piv = 1e-300
        for i in range(c + 1, n):
            f = a[i, c] / piv
            if f != 0.0:
                for j in range(c, n):
                    a[i, j] -= f * a[c, j]
                y[i] -= f * y[c]
    for i in range(n - 1, -1, -1):
        acc = y[i]
        for j in range(i + 1, n):
            acc -= a[i, j] * x[j]
        x[i] = acc / (a[i, i] if a[i, i] != 0.0 else 1e-300)


# numpy's own constants of np.deg2rad / np.rad2deg (the same products, bit for bit)
_D2R = math.pi / 180.0
_R2D = 180.0 / math.pi


def _pose_rt(p, r, t):
    """Rotation (3, 3) and translation (3,) of one pose (mm, deg), as
    ``frames.rt_from_pose``."""
    _rot_from_euler(p[3] * _D2R, p[4] * _D2R, p[5] * _D2R, r)
    t[0], t[1], t[2] = p[0], p[1], p[2]


def _rt_pose(r, t, out):
    """Pose (mm, deg) of a rotation and a translation, as ``frames.pose_from_rt``
    (at the gimbal lock all of rx and rz in rx, as ``frames.euler_deg_from_rotation``)."""
    _euler_from_rot(r, out[3:])
    out[0], out[1], out[2] = t[0], t[1], t[2]
    out[3], out[4], out[5] = out[3] * _R2D, out[4] * _R2D, out[5] * _R2D


def _compose_rows(b2c, a2b, out):
    """``out[k] = b2c[k] o a2b[k]`` for poses (n, 6) (mm, deg); a one-row input is
    broadcast. ``frames.compose`` on 1-D and 2-D input (the same values to an ulp)."""
    rb = np.empty((3, 3))
    ra = np.empty((3, 3))
    r = np.empty((3, 3))
    tb = np.empty(3)
    ta = np.empty(3)
    t = np.empty(3)
    one_b, one_a = b2c.shape[0] == 1, a2b.shape[0] == 1
    for k in range(out.shape[0]):
        _pose_rt(b2c[0 if one_b else k], rb, tb)
        _pose_rt(a2b[0 if one_a else k], ra, ta)
        for i in range(3):
            for j in range(3):
                r[i, j] = rb[i, 0] * ra[0, j] + rb[i, 1] * ra[1, j] + rb[i, 2] * ra[2, j]
            t[i] = tb[i] + (rb[i, 0] * ta[0] + rb[i, 1] * ta[1] + rb[i, 2] * ta[2])
        _rt_pose(r, t, out[k])


def _invert_rows(a2b, out):
    """``out[k] = invert(a2b[k])`` for poses (n, 6) (``frames.invert``)."""
    r = np.empty((3, 3))
    rt = np.empty((3, 3))
    t = np.empty(3)
    ti = np.empty(3)
    for k in range(out.shape[0]):
        _pose_rt(a2b[k], r, t)
        for i in range(3):
            for j in range(3):
                rt[i, j] = r[j, i]
            ti[i] = -(rt[i, 0] * t[0] + rt[i, 1] * t[1] + rt[i, 2] * t[2])
        _rt_pose(rt, ti, out[k])


def _fuse_full(a, pa, b, pb, x_out, p_out):
    """The information-form fusion of two fully measured 6-vectors (``fusion.fuse_poses``
    with every component measured by both): the chi2 of their difference; ``x_out`` and
    ``p_out`` the fused estimate and covariance. numpy's algorithm (``pinv`` by SVD,
    rcond 1e-15), compiled: the same values to rounding."""
    d = a - b
    chi2 = d @ np.linalg.pinv(pa + pb, 1e-15) @ d
    ia = np.linalg.pinv(pa, 1e-15)
    ib = np.linalg.pinv(pb, 1e-15)
    p = np.linalg.pinv(ia + ib, 1e-15)
    x = p @ (ia @ a + ib @ b)
    for i in range(6):
        x_out[i] = x[i]
        for j in range(6):
            p_out[i, j] = p[i, j]
    return chi2


_LAZY = {
    "compose_rows": _compose_rows,
    "fuse_full": _fuse_full,
    "invert_rows": _invert_rows,
    "euler_from_rot": _euler_from_rot,
    "mat3": _mat3,
    "rot_from_euler": _rot_from_euler,
    "so3_exp": _so3_exp,
    "solve6": _solve6,
}


#: helpers called from the kernels above: compiled in place (their module globals
#: become numba functions) before the first kernel that calls them is compiled
_CALLED = ("_rot_from_euler", "_euler_from_rot", "_pose_rt", "_rt_pose")


def __getattr__(name: str) -> Any:
    """The helpers, compiled on first access (numba imported then)."""
    if name in _LAZY:
        g = globals()
        for h in _CALLED:
            if not hasattr(g[h], "py_func"):
                g[h] = jit(g[h])
        f = jit(_LAZY[name])
        globals()[name] = f
        return f
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
