"""Shared compiled helpers (numba, the ``fast`` extra); plain Python without it.

``available()`` says whether the compiled kernels can be used (numba installed
and ``ANTMET_NO_NUMBA`` unset; the tests run both paths). Nothing here imports
numba at import time: importing it costs about 0.4 s, and compiling or loading
the cached kernels more, which a 10-frame job must not pay. :func:`jit` imports
numba on first use (when a kernel module is imported), and the helpers below
(``rot_from_euler``, ...) are compiled on first access as module attributes.

numba's on-disk cache of the compiled kernels goes to a per-user folder
(``$XDG_CACHE_HOME/antenna-metrology/numba``, by default
``~/.cache/antenna-metrology/numba``) rather than beside the installed sources,
which may be read-only; ``NUMBA_CACHE_DIR`` set by the user wins.
"""

from __future__ import annotations

import importlib.util
import math
import os
from typing import Any

__all__ = ["available", "jit"]  # and the helpers of _LAZY, compiled on first access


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


_LAZY = {
    "euler_from_rot": _euler_from_rot,
    "mat3": _mat3,
    "rot_from_euler": _rot_from_euler,
    "so3_exp": _so3_exp,
    "solve6": _solve6,
}


def __getattr__(name: str) -> Any:
    """The helpers, compiled on first access (numba imported then)."""
    if name in _LAZY:
        f = jit(_LAZY[name])
        globals()[name] = f
        return f
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
