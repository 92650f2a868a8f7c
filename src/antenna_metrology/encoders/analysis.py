"""Four-encoder error separation (Xu et al. 2023, Sec. 2.1, 3-4), vectorised.

From a log of raw counters: unwrap, convert to the elevation axis, check the
data, segment the motion, and separate

* ``backlash`` = D - A (motor A referred to the axis through the gear ratio),
* ``bearing``  = D - C (the shaft-end encoder against the gear's scale),
* ``motor_b``  = D - B (the second motor),

each referenced to its value at the first good sample (the encoders' zeros
are arbitrary; the seed's errors start at zero). Statistics per segment kind
(pitch-up, pitch-down, whole cycles): signed mean, standard deviation and the
largest absolute value; hysteresis loops (error against elevation per
direction, 1 deg bins).

Bad data are found, reported with their sample ranges and excluded from the
statistics (with counts), never averaged in: counter glitches (single-sample
spikes), a stuck channel (constant while the others move), missing samples
(time gaps), non-monotonic time, and channels in the log that the
configuration does not describe.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..config.models import ElevationEncoder, EncodersSection
from ..errors import InputError

__all__ = [
    "ERRORS",
    "Analysis",
    "analyze_log",
    "analyze_stream",
    "channel_degrees",
    "compare_runs",
    "unwrap_counts",
]

#: error name -> (channel compared with D, description)
ERRORS = {"backlash": ("a", "D - A"), "bearing": ("c", "D - C"), "motor_b": ("b", "D - B")}
FloatArray = NDArray[np.float64]


def unwrap_counts(
    counts: NDArray[np.int64], bits: int | None, zero_offset: int = 0
) -> NDArray[np.int64]:
    """Undo counter wrap-around; the result continues the count past ``2^bits``.

    The first sample is placed within half a counter range of ``zero_offset`` so
    that the absolute angle is right even if the counter wrapped before logging.
    """
    c = np.asarray(counts, dtype=np.int64)
    if bits is None or c.size == 0:
        return c.copy()
    full = np.int64(1) << np.int64(bits)
    half = full >> np.int64(1)
    first = zero_offset + np.mod(c[0] - zero_offset + half, full) - half
    d = np.diff(c)
    if d.size == 0 or np.abs(d).max() < half:
        return c + (first - c[0])  # no wrap in the record: one shift, no cumsum
    d = np.mod(d + half, full) - half
    return np.concatenate([[first], first + np.cumsum(d)])


def channel_degrees(
    counts: NDArray[np.int64], enc: ElevationEncoder, ratio: float = 1.0
) -> FloatArray:
    """Counts -> angle of the elevation axis (deg): ``sign (u - zero) 360 / cpr / ratio``."""
    u = unwrap_counts(counts, enc.counter_bits, enc.zero_offset_counts)
    factor = enc.sign * 360.0 / enc.counts_per_revolution() / ratio
    return (u - enc.zero_offset_counts) * factor


def _ranges(mask: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """Inclusive (first, last) index ranges where mask is True."""
    if not mask.any():
        return []
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    starts = np.flatnonzero(np.diff(m) == 1)
    ends = np.flatnonzero(np.diff(m) == -1) - 1
    return list(zip(starts.tolist(), ends.tolist(), strict=True))


def _stats(x: FloatArray) -> dict[str, float | int | None]:
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"mean_deg": None, "std_deg": None, "max_deg": None, "samples": 0}
    return {
        "mean_deg": float(x.mean()),
        "std_deg": float(x.std()),
        "max_deg": float(np.abs(x).max()),
        "samples": int(x.size),
    }


@dataclass
class Analysis:
    """Outcome of :func:`analyze_log` (``as_dict`` gives the JSON of the CLI)."""

    t_s: FloatArray
    elevation_deg: FloatArray
    errors_deg: dict[str, FloatArray]
    valid: NDArray[np.bool_]
    segment: NDArray[np.int8]  # +1 up, -1 down, 0 pause
    segments: list[dict]
    cycles: list[tuple[int, int]]
    issues: list[dict] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    reference_deg: dict[str, float] = field(default_factory=dict)

    def statistics(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name, err in self.errors_deg.items():
            ok = self.valid & np.isfinite(err)
            cyc = np.zeros(err.size, dtype=bool)
            per_cycle = []
            for a, b in self.cycles:
                cyc[a : b + 1] = True
                sel = ok.copy()
                sel[:a] = False
                sel[b + 1 :] = False
                per_cycle.append(_stats(err[sel]))
            out[name] = {
                "up": _stats(err[ok & (self.segment == 1)]),
                "down": _stats(err[ok & (self.segment == -1)]),
                "cycle": _stats(err[ok & cyc]) if self.cycles else _stats(err[ok]),
                "cycles": per_cycle,
            }
        return out

    def hysteresis(self, bin_deg: float = 1.0) -> dict[str, Any]:
        """Error against elevation per direction, mean per bin (NaN: empty bin)."""
        lo, hi = np.nanmin(self.elevation_deg), np.nanmax(self.elevation_deg)
        edges = np.arange(np.floor(lo), np.ceil(hi) + bin_deg, bin_deg)
        centre = 0.5 * (edges[1:] + edges[:-1])
        idx = np.clip(np.digitize(self.elevation_deg, edges) - 1, 0, centre.size - 1)
        out: dict[str, Any] = {"elevation_deg": centre.tolist()}
        for name, err in self.errors_deg.items():
            loops = {}
            for label, sgn in (("up", 1), ("down", -1)):
                sel = self.valid & (self.segment == sgn) & np.isfinite(err)
                s = np.bincount(idx[sel], err[sel], minlength=centre.size)
                n = np.bincount(idx[sel], minlength=centre.size)
                with np.errstate(invalid="ignore", divide="ignore"):
                    loops[label] = np.where(n > 0, s / n, np.nan).tolist()
            out[name] = loops
        return out

    def as_dict(self) -> dict[str, Any]:
        doc: dict[str, Any] = self.statistics()
        doc["samples"] = int(self.t_s.size)
        doc["excluded_samples"] = int((~self.valid).sum())
        doc["issues"] = self.issues
        doc["segments"] = self.segments
        doc["notes"] = self.notes
        return doc


def analyze_log(
    columns: dict[str, np.ndarray], enc: EncodersSection, *, source: str = "log"
) -> Analysis:
    """Analyse one encoder log (columns of docs/formats.md, ``encoders``)."""
    t = np.asarray(columns["t_s"], dtype=float)
    n = t.size
    if n < 3:
        raise InputError(f"{source}: an encoder log needs at least 3 samples, got {n}")
    if enc.d is None or "d_counts" not in columns:
        raise InputError(
            f"{source}: channel D (the scale on the elevation gear) is the "
            "reference of every error; configure [encoders.d] and log d_counts"
        )
    issues: list[dict] = []
    notes: list[str] = []
    valid = np.ones(n, dtype=bool)
    # time: non-monotonic samples and gaps
    dt = np.diff(t)
    back = np.concatenate([[False], dt <= 0])
    for a, b in _ranges(back):
        issues.append(
            {
                "channel": "t_s",
                "kind": "non-monotonic-time",
                "first_sample": a,
                "last_sample": b,
                "samples": b - a + 1,
            }
        )
    valid &= ~back
    period = 1.0 / enc.sample_rate_hz
    gap_at = np.flatnonzero(dt > 1.5 * period)
    for i in gap_at:
        issues.append(
            {
                "channel": "t_s",
                "kind": "gap",
                "first_sample": int(i),
                "last_sample": int(i + 1),
                "samples": round(float(dt[i]) / period) - 1,
            }
        )
    # channels
    deg: dict[str, FloatArray] = {}
    ratio = enc.gears.ratio
    for ch in "abcd":
        col = f"{ch}_counts"
        cfg = getattr(enc, ch)
        if col in columns and cfg is None:
            issues.append(
                {
                    "channel": ch,
                    "kind": "unconfigured",
                    "first_sample": 0,
                    "last_sample": n - 1,
                    "samples": n,
                }
            )
            notes.append(f"{col} is in the log but [encoders.{ch}] is not configured: ignored")
            continue
        if cfg is None or col not in columns:
            continue
        deg[ch] = channel_degrees(np.asarray(columns[col]), cfg, ratio if ch in "ab" else 1.0)
    bad: dict[str, NDArray[np.bool_]] = {}
    for ch, x in deg.items():
        # single-sample glitches: out and back, well beyond any motion per sample
        thr = 5.0 * period + 50.0 * 360.0 / getattr(enc, ch).counts_per_revolution() / (
            ratio if ch in "ab" else 1.0
        )
        d1 = np.diff(x)
        g = np.zeros(n, dtype=bool)
        # candidates first (two large steps in a row are rare), then the test
        big = np.abs(d1) > thr
        cand = np.flatnonzero(big[:-1] & big[1:])
        if cand.size:
            ok_c = (np.sign(d1[cand]) != np.sign(d1[cand + 1])) & (
                np.abs(x[cand + 2] - x[cand]) < thr
            )
            g[cand[ok_c] + 1] = True
        for a, b in _ranges(g):
            issues.append(
                {
                    "channel": ch,
                    "kind": "glitch",
                    "first_sample": a,
                    "last_sample": b,
                    "samples": b - a + 1,
                }
            )
        bad[ch] = g
    # stuck: constant for >= 0.5 s while D (or, for D, C) moves
    win = max(int(0.5 * enc.sample_rate_hz), 2)
    moving_of: dict[str, NDArray[np.bool_]] = {}
    for ch, x in deg.items():
        ref_ch = "c" if ch == "d" and "c" in deg else "d"
        if ref_ch not in moving_of:
            moving_of[ref_ch] = np.concatenate(
                [[False], np.abs(np.diff(deg[ref_ch])) > 0.2 * period * 0.05]
            )
        moving = moving_of[ref_ch]
        flat = np.concatenate([[False], np.diff(x) == 0])
        stuck = np.zeros(n, dtype=bool)
        # only runs long enough to matter reach the Python loop (a fine
        # encoder at 1 kHz repeats its count on many single samples)
        m = np.concatenate([[0], flat.astype(np.int8), [0]])
        starts = np.flatnonzero(np.diff(m) == 1)
        ends = np.flatnonzero(np.diff(m) == -1) - 1
        long_runs = (ends - starts + 1) >= win
        for a, b in zip(starts[long_runs].tolist(), ends[long_runs].tolist(), strict=True):
            if moving[a : b + 1].mean() > 0.8:
                stuck[a - 1 if a > 0 else a : b + 1] = True
                issues.append(
                    {
                        "channel": ch,
                        "kind": "stuck",
                        "first_sample": a,
                        "last_sample": b,
                        "samples": b - a + 1,
                    }
                )
        bad[ch] = bad[ch] | stuck
    d = deg["d"]
    valid &= ~bad["d"]
    # motion segments from D's velocity (glitches bridged by interpolation)
    if valid.all() or valid.sum() <= 1:
        d_clean = d
    else:
        d_clean = np.interp(t, t[valid], d[valid])
    w = max(int(0.1 * enc.sample_rate_hz), 1)
    v = np.zeros(n)
    v[w:-w] = (d_clean[2 * w :] - d_clean[: -2 * w]) / np.maximum(t[2 * w :] - t[: -2 * w], 1e-12)
    v[:w], v[-w:] = v[w], v[-w - 1]
    # a robust top speed from every 10th sample (a threshold needs no more)
    fast = np.percentile(np.abs(v[::10]), 95)
    thr_v = max(0.1 * fast, 1e-6)
    seg = np.where(v > thr_v, 1, np.where(v < -thr_v, -1, 0)).astype(np.int8)
    # merge runs shorter than 0.5 s into the preceding one
    bounds = np.flatnonzero(np.diff(seg)) + 1
    starts = np.concatenate([[0], bounds])
    ends = np.concatenate([bounds, [n]])
    for a, b in zip(starts, ends, strict=True):
        if a > 0 and (t[b - 1] - t[a]) < 0.5:
            seg[a:b] = seg[a - 1]
    bounds = np.flatnonzero(np.diff(seg)) + 1
    starts = np.concatenate([[0], bounds])
    ends = np.concatenate([bounds, [n]]) - 1
    kinds = {1: "up", -1: "down", 0: "pause"}
    segments = [
        {
            "kind": kinds[int(seg[a])],
            "first_sample": int(a),
            "last_sample": int(b),
            "start_s": float(t[a]),
            "end_s": float(t[b]),
        }
        for a, b in zip(starts, ends, strict=True)
    ]
    cycles = []
    for i, s in enumerate(segments):
        if s["kind"] != "up":
            continue
        for s2 in segments[i + 1 :]:
            if s2["kind"] == "down":
                cycles.append((s["first_sample"], s2["last_sample"]))
                break
            if s2["kind"] == "up":
                break
    errors: dict[str, FloatArray] = {}
    reference: dict[str, float] = {}
    for name, (ch, _) in ERRORS.items():
        if ch not in deg:
            continue
        ok = valid & ~bad[ch]
        if not ok.any():
            notes.append(f"{name}: no good sample")
            continue
        e = d - deg[ch]
        first = np.flatnonzero(ok)[0]
        reference[name] = float(e[first])
        e = e - e[first]
        e[~ok] = np.nan
        errors[name] = e
    for name, (ch, _) in ERRORS.items():
        if ch not in deg and getattr(enc, ch) is not None:
            notes.append(f"{name}: {ch}_counts not in the log")
    return Analysis(t, d, errors, valid, seg, segments, cycles, issues, notes, reference)


def analyze_stream(chunks, enc: EncodersSection, *, source: str = "log") -> dict[str, Any]:
    """Analyse a log in chunks (bounded memory): statistics per error and direction.

    Each chunk is analysed by :func:`analyze_log`; errors are re-referenced to
    the stream's first good sample, and running sums give mean, standard
    deviation and maximum over the whole stream (``up``, ``down`` and ``all``
    moving or resting samples). Issues carry stream sample indices. Motion
    segments are classified per chunk (a chunk boundary can shift a segment
    edge by the 0.1 s velocity window); cycles are not formed across chunks.
    """
    acc: dict[str, dict[str, list[float]]] = {}
    ref0: dict[str, float] = {}
    issues: list[dict] = []
    offset = 0
    n_total = n_excluded = 0
    for cols in chunks:
        an = analyze_log(cols, enc, source=source)
        for i in an.issues:
            issues.append(
                {
                    **i,
                    "first_sample": i["first_sample"] + offset,
                    "last_sample": i["last_sample"] + offset,
                }
            )
        for name, err in an.errors_deg.items():
            ref0.setdefault(name, an.reference_deg[name])
            e = err + (an.reference_deg[name] - ref0[name])
            a = acc.setdefault(name, {k: [0.0, 0.0, 0.0, 0.0] for k in ("up", "down", "all")})
            ok = an.valid & np.isfinite(e)
            for kind, sel in (
                ("up", ok & (an.segment == 1)),
                ("down", ok & (an.segment == -1)),
                ("all", ok),
            ):
                x = e[sel]
                if x.size:
                    a[kind][0] += x.size
                    a[kind][1] += float(x.sum())
                    a[kind][2] += float((x * x).sum())
                    a[kind][3] = max(a[kind][3], float(np.abs(x).max()))
        n = an.t_s.size
        n_total += n
        n_excluded += int((~an.valid).sum())
        offset += n
    out: dict[str, Any] = {"samples": n_total, "excluded_samples": n_excluded, "issues": issues}
    for name, a in acc.items():
        out[name] = {}
        for kind, (cnt, s, ss, mx) in a.items():
            if cnt == 0:
                out[name][kind] = {"mean_deg": None, "std_deg": None, "max_deg": None, "samples": 0}
                continue
            mean = s / cnt
            out[name][kind] = {
                "mean_deg": mean,
                "std_deg": float(np.sqrt(max(ss / cnt - mean**2, 0))),
                "max_deg": mx,
                "samples": int(cnt),
            }
    return out


def compare_runs(runs: dict[str, dict[str, Any]], baseline: str | None = None) -> list[dict]:
    """One table over runs (``{name: Analysis.statistics()}``): cycle mean and max
    of every error, and the change against ``baseline`` in percent."""
    names = list(runs)
    base = runs[baseline] if baseline is not None else None
    rows = []
    for name in names:
        row: dict[str, Any] = {"run": name}
        for err in ERRORS:
            st = runs[name].get(err, {}).get("cycle")
            if not st or st["mean_deg"] is None:
                continue
            row[f"{err}_mean_deg"] = st["mean_deg"]
            row[f"{err}_max_deg"] = st["max_deg"]
            if base is not None and err in base and base[err]["cycle"]["mean_deg"]:
                b = base[err]["cycle"]
                row[f"{err}_mean_change_pct"] = 100.0 * (st["mean_deg"] / b["mean_deg"] - 1.0)
                row[f"{err}_max_change_pct"] = 100.0 * (st["max_deg"] / b["max_deg"] - 1.0)
        rows.append(row)
    return rows
