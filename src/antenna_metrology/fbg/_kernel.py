"""Compiled screening of wavelength series (numba, the ``fast`` extra).

:func:`screen_segments` gives exactly the codes and final flags of
:func:`.stream._screen_segments` (and so of :func:`.sensors._screen_codes` run on
each segment alone; both tested), one sample at a time in compiled code instead of
some forty whole-array numpy passes with (n, 2h+1) temporaries: the screening was
a fifth of a monitor's batch thread (profile of a replay, 2026-12-25). The
medians are those of the numpy path bit for bit: the middle finite value of a
sorted window, or ``(lo + hi) / 2`` of the middle two, NaN padding ignored.
Imported only when the compiled path is chosen (:func:`.stream.compiled_screening`).
"""

from __future__ import annotations

import math

import numpy as np

from .._compiled import jit as _jit
from . import sensors as _sensors

__all__ = ["screen_segments"]

# the codes of .sensors (indices into STRAIN_STATUSES), literal here: numba's
# on-disk cache keys on this file only, so a change there must fail here, not
# load a stale kernel
_S_STEP = 1
_S_SPIKE = 5
if (_S_STEP, _S_SPIKE) != (_sensors._S_STEP, _sensors._S_SPIKE):  # pragma: no cover
    raise ImportError("fbg._kernel: status codes differ from fbg.sensors")


@_jit
def _median(buf, c):
    """Median of ``buf[:c]`` (finite values), sorted in place; NaN when ``c == 0``."""
    if c == 0:
        return math.nan
    for i in range(1, c):  # insertion sort: c <= 2h + 1 values
        x = buf[i]
        j = i - 1
        while j >= 0 and buf[j] > x:
            buf[j + 1] = buf[j]
            j -= 1
        buf[j + 1] = x
    if c % 2 == 1:
        return buf[c // 2]
    return (buf[c // 2 - 1] + buf[c // 2]) / 2


@_jit
def _nan_max(a, b):
    """``np.maximum``: NaN when either is NaN."""
    if a != a or b != b:
        return math.nan
    return a if a >= b else b


@_jit
def _screen_one(v, a, n, h, noise, threshold_sigma, step, origin, eof, out, final, good, d, buf):
    """One segment ``v[a : a + n]``: codes into ``out``, final flags into ``final``."""
    if n < 3:
        for i in range(a, a + n):
            out[i] = 0
            final[i] = eof and origin
        return
    floor = threshold_sigma * noise
    use_floor = math.isfinite(floor) and threshold_sigma >= 0 and noise >= 0
    # spikes (Hampel, :func:`.sensors._hampel_spikes`)
    for i in range(n):
        out[a + i] = 0
        left = abs(v[a + i] - v[a + i - 1]) if i > 0 else math.inf
        right = abs(v[a + i] - v[a + i + 1]) if i < n - 1 else math.inf
        if use_floor and not (left > floor and right > floor):
            continue
        lo, hi = max(i - h, 0), min(i + h, n - 1)
        c = 0
        for k in range(lo, hi + 1):
            buf[c] = v[a + k]
            c += 1
        med_all = _median(buf, c)
        c = 0
        for k in range(lo, hi + 1):
            buf[c] = abs(v[a + k] - med_all)
            c += 1
        mad = _median(buf, c)
        c = 0
        for k in range(lo, hi + 1):
            if k != i:
                buf[c] = v[a + k]
                c += 1
        med = _median(buf, c)
        thr = threshold_sigma * _nan_max(1.4826 * mad, noise)
        dev = abs(v[a + i] - med)
        corroborated = left <= thr or right <= thr
        if dev > thr and not corroborated:
            out[a + i] = _S_SPIKE
    # steps among the samples that are not spikes
    m = 0
    for i in range(n):
        if out[a + i] == 0:
            good[m] = i
            m += 1
    if m >= 2:
        d[0] = 0.0
        for k in range(1, m):
            d[k] = abs(v[a + good[k]] - v[a + good[k - 1]])
        for k in range(1, m):
            local = -math.inf
            for q in range(max(k - (h - 1), 0), min(k + h, m - 1) + 1):
                if d[q] > local:
                    local = d[q]
            if not d[k] >= local:
                continue
            c = 0
            for q in range(max(k - h, 0), k):
                buf[c] = v[a + good[q]]
                c += 1
            before = _median(buf, c)
            c = 0
            for q in range(k, min(k + h, m)):
                buf[c] = v[a + good[q]]
                c += 1
            after = _median(buf, c)
            if abs(after - before) > step:
                out[a + good[k]] = _S_STEP
    # final verdicts (:func:`.sensors._screen_codes`)
    lo_f = 0 if origin else h
    hi_f = n - 1 if eof else n - 1 - h
    for i in range(n):
        final[a + i] = i >= lo_f and i <= hi_f
    first = -1
    last = -1
    for k in range(m):
        if final[a + good[k]]:
            if first < 0:
                first = k
            last = k
    for k in range(m):
        i = a + good[k]
        if first < 0:
            final[i] = False
        else:
            final[i] = final[i] and (origin or k - h >= first) and (eof or k + h <= last)


@_jit
def _screen_all(v, start, origin, h, noise, threshold_sigma, step, eof, out, final):
    n = v.size
    good = np.empty(n, np.int64)
    d = np.empty(n)
    buf = np.empty(2 * h + 1)
    for s in range(start.size - 1):
        a, b = start[s], start[s + 1]
        _screen_one(
            v, a, b - a, h, noise, threshold_sigma, step, origin[s], eof, out, final, good, d, buf
        )


def screen_segments(
    v: np.ndarray,
    seg: np.ndarray,
    nseg: int,
    *,
    noise: float,
    window: int,
    threshold_sigma: float,
    step: float,
    origin: np.ndarray,
    eof: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`.stream._screen_segments`, compiled (the same arguments and results).

    Parameters
    ----------
    v : ndarray, shape (n,)
        Finite values (pm), segment after segment.
    seg : ndarray of int, shape (n,)
        Non-decreasing segment of each value, in ``[0, nseg)``.
    nseg : int
    noise, window, threshold_sigma, step
        As :func:`.sensors.screen_series` (pm, samples, sigma, pm).
    origin : ndarray of bool, shape (nseg,)
        Whether each segment starts at its series' first sample.
    eof : bool
        Whether the segments end at their series' last samples.

    Returns
    -------
    codes : ndarray of int8, shape (n,)
    final : ndarray of bool, shape (n,)
    """
    v = np.ascontiguousarray(v, dtype=np.float64)
    out = np.zeros(v.size, dtype=np.int8)
    final = np.zeros(v.size, dtype=np.bool_)
    if v.size == 0:
        return out, final
    start = np.zeros(nseg + 1, dtype=np.int64)
    np.cumsum(np.bincount(seg, minlength=nseg), out=start[1:])
    _screen_all(
        v,
        start,
        np.ascontiguousarray(origin, dtype=np.bool_),
        max(1, int(window) // 2),
        float(noise),
        float(threshold_sigma),
        float(step),
        bool(eof),
        out,
        final,
    )
    return out, final
