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

:func:`analyze_log` is the composition of the steps, each public on its own:
:func:`check_time`, :func:`convert_channels`, :func:`check_channels`,
:func:`segment_motion`, :func:`separate_errors` and :func:`error_statistics`
(called lazily by :meth:`Analysis.statistics`).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError, ShapeError
from ..results import Result, jsonable
from .model import CHANNELS, EncoderChannel, EncoderSet

__all__ = [
    "ERRORS",
    "Analysis",
    "ChannelCheck",
    "ErrorStatistics",
    "ErrorSummary",
    "Hysteresis",
    "Issue",
    "RunComparison",
    "Segment",
    "Segmentation",
    "Separation",
    "StreamSummary",
    "TimeCheck",
    "analyze_log",
    "analyze_stream",
    "channel_degrees",
    "check_channels",
    "check_time",
    "chunk_columns",
    "compare_runs",
    "convert_channels",
    "error_statistics",
    "find_glitches",
    "find_stuck",
    "hysteresis_loops",
    "segment_motion",
    "separate_errors",
    "unwrap_counts",
]

#: error name -> (channel compared with D, description)
ERRORS = {"backlash": ("a", "D - A"), "bearing": ("c", "D - C"), "motor_b": ("b", "D - B")}
FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


# --------------------------------------------------------------------------- results


@dataclass
class Issue(Result):
    """A bad-data finding, with inclusive sample indices of the log.

    Attributes
    ----------
    channel : str
        ``"t_s"`` or the channel ``"a"`` ... ``"d"``.
    kind : str
        ``non-monotonic-time``, ``gap``, ``unconfigured``, ``glitch`` or ``stuck``.
    first_sample, last_sample : int
        Inclusive range of sample indices.
    samples : int
        Samples affected (for a gap: the missing samples).
    """

    channel: str
    kind: str
    first_sample: int
    last_sample: int
    samples: int

    def shifted(self, offset: int) -> Issue:
        """The same issue with its sample indices moved (chunk -> stream indices).

        Parameters
        ----------
        offset : int
            Added to ``first_sample`` and ``last_sample``.

        Returns
        -------
        Issue
        """
        return Issue(
            self.channel,
            self.kind,
            self.first_sample + offset,
            self.last_sample + offset,
            self.samples,
        )


@dataclass
class ErrorStatistics(Result):
    """Statistics of one error over a set of samples (deg); None where there is no sample.

    Attributes
    ----------
    mean_deg : float or None
        Signed mean (deg).
    std_deg : float or None
        Standard deviation (population, deg).
    max_deg : float or None
        Largest absolute value (deg).
    samples : int
        Samples used.
    """

    mean_deg: float | None
    std_deg: float | None
    max_deg: float | None
    samples: int

    @classmethod
    def of(cls, x: ArrayLike) -> ErrorStatistics:
        """Statistics of the finite values of ``x`` (deg), shape (n,)."""
        x = np.asarray(x, dtype=float)
        x = x[np.isfinite(x)]
        if x.size == 0:
            return cls(None, None, None, 0)
        return cls(float(x.mean()), float(x.std()), float(np.abs(x).max()), int(x.size))


@dataclass
class ErrorSummary(Result):
    """Statistics of one error per direction, over whole cycles and per cycle.

    Attributes
    ----------
    up, down : ErrorStatistics
        Pitch-up and pitch-down samples.
    cycle : ErrorStatistics
        All samples of the whole cycles pooled (every good sample if no cycle is complete).
    cycles : list of ErrorStatistics
        One per cycle, in order.
    """

    up: ErrorStatistics
    down: ErrorStatistics
    cycle: ErrorStatistics
    cycles: list[ErrorStatistics] = field(default_factory=list)


@dataclass
class Segment(Result):
    """A run of one motion kind.

    Attributes
    ----------
    kind : str
        ``up`` (pitch-up), ``down`` (pitch-down) or ``pause``.
    first_sample, last_sample : int
        Inclusive sample indices.
    start_s, end_s : float
        Their times (s).
    """

    kind: str
    first_sample: int
    last_sample: int
    start_s: float
    end_s: float


@dataclass
class TimeCheck(Result):
    """Outcome of :func:`check_time`.

    Attributes
    ----------
    valid : ndarray of bool, shape (n,)
        False at samples whose time stamp does not increase.
    issues : list of Issue
        ``non-monotonic-time`` and ``gap`` findings.
    """

    valid: BoolArray
    issues: list[Issue]


@dataclass
class ChannelCheck(Result):
    """Outcome of :func:`check_channels`.

    Attributes
    ----------
    bad : dict of str -> ndarray of bool, shape (n,)
        Per channel: samples excluded (glitches, stuck runs).
    issues : list of Issue
        ``glitch`` and ``stuck`` findings.
    """

    bad: dict[str, BoolArray]
    issues: list[Issue]


@dataclass
class Segmentation(Result):
    """Outcome of :func:`segment_motion`.

    Attributes
    ----------
    segment : ndarray of int8, shape (n,)
        +1 pitch-up, -1 pitch-down, 0 pause, per sample.
    segments : list of Segment
        The runs, in order.
    cycles : list of (int, int)
        Inclusive sample ranges of the cycles: an ``up`` segment to the end of the next ``down``.
    velocity_deg_s : ndarray, shape (n,)
        The reference's velocity (deg/s; 0.1 s central difference).
    """

    segment: NDArray[np.int8]
    segments: list[Segment]
    cycles: list[tuple[int, int]]
    velocity_deg_s: FloatArray


@dataclass
class Separation(Result):
    """Outcome of :func:`separate_errors`.

    Attributes
    ----------
    errors_deg : dict of str -> ndarray, shape (n,)
        ``backlash`` (D - A), ``bearing`` (D - C), ``motor_b`` (D - B) as present,
        referenced to their first good sample (deg); NaN at excluded samples.
    reference_deg : dict of str -> float
        The value subtracted (D - X at the first good sample, deg).
    notes : list of str
    """

    errors_deg: dict[str, FloatArray]
    reference_deg: dict[str, float]
    notes: list[str]


@dataclass
class Hysteresis(Result):
    """Hysteresis loops: the mean error per elevation bin and direction (deg; NaN: empty bin).

    Attributes
    ----------
    elevation_deg : ndarray, shape (m,)
        Bin centres (deg).
    up_deg, down_deg : dict of str -> ndarray, shape (m,)
        Per error: the pitch-up and pitch-down loop (deg).
    """

    elevation_deg: FloatArray
    up_deg: dict[str, FloatArray]
    down_deg: dict[str, FloatArray]

    def as_dict(self) -> dict[str, Any]:
        """``{"elevation_deg": [...], error: {"up": [...], "down": [...]}}``."""
        out: dict[str, Any] = {"elevation_deg": self.elevation_deg}
        for name in self.up_deg:
            out[name] = {"up": self.up_deg[name], "down": self.down_deg[name]}
        return jsonable(out)


@dataclass
class Analysis(Result):
    """Outcome of :func:`analyze_log`; ``as_dict()`` gives the JSON of ``antmet encoders analyze``.

    Attributes
    ----------
    t_s : ndarray, shape (n,)
        Time stamps (s).
    elevation_deg : ndarray, shape (n,)
        The elevation from the reference D (deg).
    errors_deg : dict of str -> ndarray, shape (n,)
        Separated errors (deg; NaN where excluded), see :class:`Separation`.
    valid : ndarray of bool, shape (n,)
        Samples where time and the reference D are good.
    segment : ndarray of int8, shape (n,)
        +1 pitch-up, -1 pitch-down, 0 pause.
    segments : list of Segment
    cycles : list of (int, int)
    issues : list of Issue
    notes : list of str
    reference_deg : dict of str -> float
        D - X at the first good sample (deg), subtracted from each error.
    """

    t_s: FloatArray
    elevation_deg: FloatArray
    errors_deg: dict[str, FloatArray]
    valid: BoolArray
    segment: NDArray[np.int8]
    segments: list[Segment]
    cycles: list[tuple[int, int]]
    issues: list[Issue] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    reference_deg: dict[str, float] = field(default_factory=dict)
    _statistics: dict[str, ErrorSummary] | None = field(default=None, repr=False, compare=False)

    def statistics(self) -> dict[str, ErrorSummary]:
        """Per error, :func:`error_statistics` of this analysis (computed once)."""
        if self._statistics is None:
            self._statistics = error_statistics(
                self.errors_deg, self.valid, self.segment, self.cycles
            )
        return self._statistics

    def hysteresis(self, bin_deg: float = 1.0) -> Hysteresis:
        """The hysteresis loops of every separated error (:func:`hysteresis_loops`).

        Parameters
        ----------
        bin_deg : float
            Width of the elevation bins (deg).

        Returns
        -------
        Hysteresis
            Mean error per bin, up and down separately.
        """
        return hysteresis_loops(
            self.elevation_deg, self.errors_deg, self.valid, self.segment, bin_deg=bin_deg
        )

    def error(self, name: str) -> FloatArray:
        """One separated error.

        Parameters
        ----------
        name : str
            A key of :data:`ERRORS` (``"backlash"``, ``"bearing"``, ``"motor_b"``).

        Returns
        -------
        ndarray, shape (n,)
            The error (deg) per sample, NaN where excluded.

        Raises
        ------
        InputError
            The error is not in this analysis (its channel is not in the log).
        """
        if name not in self.errors_deg:
            raise InputError(
                f"no {name!r} error in this analysis (have {sorted(self.errors_deg)}; "
                f"{name} needs channel {ERRORS.get(name, ('?',))[0].upper()} in the log)"
            )
        return self.errors_deg[name]

    def as_dict(self) -> dict[str, Any]:
        """Statistics per error (``up``, ``down``, ``cycle``, and ``cycles`` when there
        are two or more), ``samples``, ``excluded_samples``, ``issues``, ``segments``, ``notes``."""
        doc: dict[str, Any] = {}
        for name, summary in self.statistics().items():
            d = summary.as_dict()
            if len(summary.cycles) <= 1:
                d.pop("cycles")
            doc[name] = d
        doc["samples"] = int(self.t_s.size)
        doc["excluded_samples"] = int((~self.valid).sum())
        doc["issues"] = [i.as_dict() for i in self.issues]
        doc["segments"] = [s.as_dict() for s in self.segments]
        doc["notes"] = list(self.notes)
        return doc


# --------------------------------------------------------------------------- counts


def unwrap_counts(counts: ArrayLike, bits: int | None, zero_offset: int = 0) -> NDArray[np.int64]:
    """Undo counter wrap-around; the result continues the count past ``2^bits``.

    Parameters
    ----------
    counts : array_like of int, shape (n,)
        Raw counter readings.
    bits : int or None
        Counter width; None: no wrap, the counts are returned unchanged.
    zero_offset : int
        The first sample is placed within half a counter range of this count, so
        that the absolute angle is right even if the counter wrapped before logging.

    Returns
    -------
    ndarray of int64, shape (n,)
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


def channel_degrees(counts: ArrayLike, channel: EncoderChannel) -> FloatArray:
    """Counts -> angle of the elevation axis (deg).

    ``sign (u - zero) 360 / counts_per_rev / ratio`` with ``u`` the unwrapped counts
    (Xu et al. Sec. 2.1: the motors A, B are referred to the axis through the gear ratio).

    Parameters
    ----------
    counts : array_like of int, shape (n,)
    channel : EncoderChannel

    Returns
    -------
    ndarray, shape (n,)
        Elevation-axis angle (deg).
    """
    u = unwrap_counts(counts, channel.counter_bits, channel.zero_offset_counts)
    factor = channel.sign * 360.0 / channel.counts_per_rev / channel.ratio
    return (u - channel.zero_offset_counts) * factor


def _ranges(mask: BoolArray) -> list[tuple[int, int]]:
    """Inclusive (first, last) index ranges where mask is True."""
    if not mask.any():
        return []
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    starts = np.flatnonzero(np.diff(m) == 1)
    ends = np.flatnonzero(np.diff(m) == -1) - 1
    return list(zip(starts.tolist(), ends.tolist(), strict=True))


def _issues(mask: BoolArray, channel: str, kind: str) -> list[Issue]:
    return [Issue(channel, kind, a, b, b - a + 1) for a, b in _ranges(mask)]


# --------------------------------------------------------------------------- data checks


def check_time(t_s: ArrayLike, sample_rate_hz: float) -> TimeCheck:
    """Non-monotonic time stamps and gaps (a step over 1.5 sampling periods).

    Parameters
    ----------
    t_s : array_like, shape (n,)
        Time stamps (s).
    sample_rate_hz : float
        The configured logging rate (Hz).

    Returns
    -------
    TimeCheck
        ``valid`` False at samples whose time does not increase; a gap's ``samples``
        is the number of missing samples.
    """
    t = np.asarray(t_s, dtype=float)
    if t.ndim != 1:
        raise ShapeError(f"t_s: expected shape (n,), got {t.shape}")
    dt = np.diff(t)
    back = np.concatenate([[False], dt <= 0])
    issues = _issues(back, "t_s", "non-monotonic-time")
    period = 1.0 / sample_rate_hz
    for i in np.flatnonzero(dt > 1.5 * period):
        issues.append(Issue("t_s", "gap", int(i), int(i + 1), round(float(dt[i]) / period) - 1))
    return TimeCheck(~back, issues)


def convert_channels(
    columns: Mapping[str, ArrayLike], encoders: EncoderSet
) -> tuple[dict[str, FloatArray], list[Issue], list[str]]:
    """Every configured channel in the log as elevation-axis degrees.

    Parameters
    ----------
    columns : mapping of str -> array_like, shape (n,)
        Log columns (docs/formats.md, ``encoders``): ``t_s`` and ``a_counts`` ... ``d_counts``.
    encoders : EncoderSet

    Returns
    -------
    degrees : dict of str -> ndarray, shape (n,)
        Per channel in the log and the configuration (deg, :func:`channel_degrees`).
    issues : list of Issue
        ``unconfigured`` for a channel in the log but not in the configuration (ignored).
    notes : list of str
    """
    n = np.asarray(columns["t_s"]).shape[0]
    deg: dict[str, FloatArray] = {}
    issues: list[Issue] = []
    notes: list[str] = []
    for ch in CHANNELS:
        col = f"{ch}_counts"
        cfg = getattr(encoders, ch)
        if col in columns and cfg is None:
            issues.append(Issue(ch, "unconfigured", 0, n - 1, n))
            notes.append(f"{col} is in the log but [encoders.{ch}] is not configured: ignored")
            continue
        if cfg is None or col not in columns:
            continue
        x = np.asarray(columns[col])
        if x.shape != (n,):
            raise ShapeError(f"{col}: expected shape ({n},) like t_s, got {x.shape}")
        deg[ch] = channel_degrees(x, cfg)
    return deg, issues, notes


def find_glitches(x_deg: FloatArray, threshold_deg: float) -> BoolArray:
    """Single-sample counter glitches: out and back by more than ``threshold_deg``.

    Parameters
    ----------
    x_deg : ndarray, shape (n,)
        A channel (deg).
    threshold_deg : float
        Largest plausible step per sample (deg).

    Returns
    -------
    ndarray of bool, shape (n,)
        True at the glitched samples.
    """
    n = x_deg.size
    d1 = np.diff(x_deg)
    g = np.zeros(n, dtype=bool)
    # candidates first (two large steps in a row are rare), then the test
    big = np.abs(d1) > threshold_deg
    cand = np.flatnonzero(big[:-1] & big[1:])
    if cand.size:
        ok_c = (np.sign(d1[cand]) != np.sign(d1[cand + 1])) & (
            np.abs(x_deg[cand + 2] - x_deg[cand]) < threshold_deg
        )
        g[cand[ok_c] + 1] = True
    return g


def find_stuck(
    x_deg: FloatArray, moving: BoolArray, window: int
) -> tuple[BoolArray, list[tuple[int, int]]]:
    """Runs where a channel is constant for ``window`` samples or more while the
    reference moves (on more than 80 % of the run).

    Parameters
    ----------
    x_deg : ndarray, shape (n,)
        The channel (deg).
    moving : ndarray of bool, shape (n,)
        Where the reference moves.
    window : int
        Shortest run that counts (samples).

    Returns
    -------
    stuck : ndarray of bool, shape (n,)
        The stuck samples (and the one before each run, whose value it repeats).
    runs : list of (int, int)
        Inclusive ranges of the repeated samples.
    """
    n = x_deg.size
    flat = np.concatenate([[False], np.diff(x_deg) == 0])
    stuck = np.zeros(n, dtype=bool)
    # only runs long enough to matter reach the Python loop (a fine
    # encoder at 1 kHz repeats its count on many single samples)
    m = np.concatenate([[0], flat.astype(np.int8), [0]])
    starts = np.flatnonzero(np.diff(m) == 1)
    ends = np.flatnonzero(np.diff(m) == -1) - 1
    long_runs = (ends - starts + 1) >= window
    runs = []
    for a, b in zip(starts[long_runs].tolist(), ends[long_runs].tolist(), strict=True):
        if moving[a : b + 1].mean() > 0.8:
            stuck[a - 1 if a > 0 else a : b + 1] = True
            runs.append((a, b))
    return stuck, runs


def check_channels(degrees: Mapping[str, FloatArray], encoders: EncoderSet) -> ChannelCheck:
    """Glitches and stuck runs on every channel.

    A glitch is a single-sample excursion, out and back, larger than 5 deg/s of
    motion plus 50 counts; a channel is stuck when constant for 0.5 s or more while
    D moves (for D: while C moves, if present).

    Parameters
    ----------
    degrees : mapping of str -> ndarray, shape (n,)
        The channels (deg), from :func:`convert_channels`; must hold ``"d"``.
    encoders : EncoderSet

    Returns
    -------
    ChannelCheck
    """
    period = encoders.period_s
    issues: list[Issue] = []
    bad: dict[str, BoolArray] = {}
    for ch, x in degrees.items():
        thr = 5.0 * period + 50.0 * encoders.channel(ch).count_deg
        g = find_glitches(x, thr)
        issues += _issues(g, ch, "glitch")
        bad[ch] = g
    win = max(int(0.5 * encoders.sample_rate_hz), 2)
    moving_of: dict[str, BoolArray] = {}
    for ch, x in degrees.items():
        ref_ch = "c" if ch == "d" and "c" in degrees else "d"
        if ref_ch not in moving_of:
            moving_of[ref_ch] = np.concatenate(
                [[False], np.abs(np.diff(degrees[ref_ch])) > 0.2 * period * 0.05]
            )
        stuck, runs = find_stuck(x, moving_of[ref_ch], win)
        issues += [Issue(ch, "stuck", a, b, b - a + 1) for a, b in runs]
        bad[ch] = bad[ch] | stuck
    return ChannelCheck(bad, issues)


# --------------------------------------------------------------------------- segmentation


def segment_motion(
    t_s: ArrayLike,
    reference_deg: ArrayLike,
    valid: ArrayLike,
    sample_rate_hz: float,
    *,
    window_s: float = 0.1,
    threshold: float = 0.1,
    min_run_s: float = 0.5,
) -> Segmentation:
    """Pitch-up, pause and pitch-down segments from the reference's velocity.

    The velocity is a central difference over ``window_s`` of the reference with
    its invalid samples bridged by interpolation; a sample moves when its speed
    exceeds ``threshold`` times the 95th-percentile speed; runs shorter than
    ``min_run_s`` join the preceding one. A cycle is an ``up`` segment and the next
    ``down`` (Xu et al. Sec. 3: 5 -> 90 deg, pause, back).

    Parameters
    ----------
    t_s : array_like, shape (n,)
        Time (s).
    reference_deg : array_like, shape (n,)
        The reference channel D (deg).
    valid : array_like of bool, shape (n,)
        Good samples of the reference.
    sample_rate_hz : float
    window_s, threshold, min_run_s : float
        Velocity window (s), speed threshold (fraction of the top speed), shortest run (s).

    Returns
    -------
    Segmentation
    """
    t = np.asarray(t_s, dtype=float)
    d = np.asarray(reference_deg, dtype=float)
    valid = np.asarray(valid, dtype=bool)
    n = t.size
    if d.shape != (n,) or valid.shape != (n,):
        raise ShapeError(
            f"reference_deg, valid: expected shape ({n},) like t_s, got {d.shape}, {valid.shape}"
        )
    if valid.all() or valid.sum() <= 1:
        d_clean = d
    else:
        d_clean = np.interp(t, t[valid], d[valid])
    w = max(int(window_s * sample_rate_hz), 1)
    v = np.zeros(n)
    v[w:-w] = (d_clean[2 * w :] - d_clean[: -2 * w]) / np.maximum(t[2 * w :] - t[: -2 * w], 1e-12)
    v[:w], v[-w:] = v[w], v[-w - 1]
    # a robust top speed from every 10th sample (a threshold needs no more)
    fast = np.percentile(np.abs(v[::10]), 95)
    thr_v = max(threshold * fast, 1e-6)
    seg = np.where(v > thr_v, 1, np.where(v < -thr_v, -1, 0)).astype(np.int8)
    # merge runs shorter than min_run_s into the preceding one
    bounds = np.flatnonzero(np.diff(seg)) + 1
    starts = np.concatenate([[0], bounds])
    ends = np.concatenate([bounds, [n]])
    for a, b in zip(starts, ends, strict=True):
        if a > 0 and (t[b - 1] - t[a]) < min_run_s:
            seg[a:b] = seg[a - 1]
    bounds = np.flatnonzero(np.diff(seg)) + 1
    starts = np.concatenate([[0], bounds])
    ends = np.concatenate([bounds, [n]]) - 1
    kinds = {1: "up", -1: "down", 0: "pause"}
    segments = [
        Segment(kinds[int(seg[a])], int(a), int(b), float(t[a]), float(t[b]))
        for a, b in zip(starts, ends, strict=True)
    ]
    cycles = []
    for i, s in enumerate(segments):
        if s.kind != "up":
            continue
        for s2 in segments[i + 1 :]:
            if s2.kind == "down":
                cycles.append((s.first_sample, s2.last_sample))
                break
            if s2.kind == "up":
                break
    return Segmentation(seg, segments, cycles, v)


# --------------------------------------------------------------------------- separation


def separate_errors(
    degrees: Mapping[str, FloatArray],
    valid: BoolArray,
    bad: Mapping[str, BoolArray],
    encoders: EncoderSet | None = None,
) -> Separation:
    """Backlash D - A, bearing D - C and second motor D - B (Xu et al. Sec. 2.1, Fig. 3).

    Each error is referenced to its value at its first good sample (the encoders'
    zeros are arbitrary) and is NaN where the time, D or its channel is bad.

    Parameters
    ----------
    degrees : mapping of str -> ndarray, shape (n,)
        Channels (deg) holding ``"d"``.
    valid : ndarray of bool, shape (n,)
        Good time and reference samples.
    bad : mapping of str -> ndarray of bool, shape (n,)
        Excluded samples per channel (:class:`ChannelCheck`).
    encoders : EncoderSet, optional
        To note configured channels missing from the log.

    Returns
    -------
    Separation
    """
    d = degrees["d"]
    errors: dict[str, FloatArray] = {}
    reference: dict[str, float] = {}
    notes: list[str] = []
    for name, (ch, _) in ERRORS.items():
        if ch not in degrees:
            continue
        ok = valid & ~bad[ch]
        if not ok.any():
            notes.append(f"{name}: no good sample")
            continue
        e = d - degrees[ch]
        first = np.flatnonzero(ok)[0]
        reference[name] = float(e[first])
        e = e - e[first]
        e[~ok] = np.nan
        errors[name] = e
    if encoders is not None:
        for name, (ch, _) in ERRORS.items():
            if ch not in degrees and getattr(encoders, ch) is not None:
                notes.append(f"{name}: {ch}_counts not in the log")
    return Separation(errors, reference, notes)


# --------------------------------------------------------------------------- statistics


def error_statistics(
    errors_deg: Mapping[str, FloatArray],
    valid: BoolArray,
    segment: NDArray[np.int8],
    cycles: list[tuple[int, int]],
) -> dict[str, ErrorSummary]:
    """Signed mean, standard deviation and largest absolute value of each error
    per direction, over whole cycles and per cycle (Xu et al. Sec. 4, Tables 4-6).

    Parameters
    ----------
    errors_deg : mapping of str -> ndarray, shape (n,)
        Errors (deg; NaN excluded).
    valid : ndarray of bool, shape (n,)
    segment : ndarray of int8, shape (n,)
        +1 up, -1 down, 0 pause.
    cycles : list of (int, int)
        Inclusive sample ranges of the cycles.

    Returns
    -------
    dict of str -> ErrorSummary
    """
    out: dict[str, ErrorSummary] = {}
    for name, err in errors_deg.items():
        ok = valid & np.isfinite(err)
        cyc = np.zeros(err.size, dtype=bool)
        per_cycle = []
        for a, b in cycles:
            cyc[a : b + 1] = True
            sel = ok.copy()
            sel[:a] = False
            sel[b + 1 :] = False
            per_cycle.append(ErrorStatistics.of(err[sel]))
        out[name] = ErrorSummary(
            up=ErrorStatistics.of(err[ok & (segment == 1)]),
            down=ErrorStatistics.of(err[ok & (segment == -1)]),
            cycle=ErrorStatistics.of(err[ok & cyc] if cycles else err[ok]),
            cycles=per_cycle,
        )
    return out


def hysteresis_loops(
    elevation_deg: ArrayLike,
    errors_deg: Mapping[str, FloatArray],
    valid: BoolArray,
    segment: NDArray[np.int8],
    *,
    bin_deg: float = 1.0,
) -> Hysteresis:
    """Error against elevation per direction: the mean per ``bin_deg`` bin (deg).

    Parameters
    ----------
    elevation_deg : array_like, shape (n,)
    errors_deg : mapping of str -> ndarray, shape (n,)
    valid : ndarray of bool, shape (n,)
    segment : ndarray of int8, shape (n,)
    bin_deg : float
        Bin width (deg).

    Returns
    -------
    Hysteresis
    """
    el = np.asarray(elevation_deg, dtype=float)
    lo, hi = np.nanmin(el), np.nanmax(el)
    edges = np.arange(np.floor(lo), np.ceil(hi) + bin_deg, bin_deg)
    centre = 0.5 * (edges[1:] + edges[:-1])
    idx = np.clip(np.digitize(el, edges) - 1, 0, centre.size - 1)
    loops: dict[str, dict[str, FloatArray]] = {"up": {}, "down": {}}
    for name, err in errors_deg.items():
        for label, sgn in (("up", 1), ("down", -1)):
            sel = valid & (segment == sgn) & np.isfinite(err)
            s = np.bincount(idx[sel], err[sel], minlength=centre.size)
            n = np.bincount(idx[sel], minlength=centre.size)
            with np.errstate(invalid="ignore", divide="ignore"):
                loops[label][name] = np.where(n > 0, s / n, np.nan)
    return Hysteresis(centre, loops["up"], loops["down"])


# --------------------------------------------------------------------------- composition


def analyze_log(
    columns: Mapping[str, ArrayLike], encoders: EncoderSet, *, source: str = "log"
) -> Analysis:
    """Analyse one encoder log: data checks, segmentation, error separation.

    Parameters
    ----------
    columns : mapping of str -> array_like, shape (n,)
        Log columns (docs/formats.md, ``encoders``): ``t_s`` (s) and the raw counters
        ``a_counts`` ... ``d_counts``; ``d_counts`` (the reference) is required.
    encoders : EncoderSet
        The compiled ``[encoders]`` section (:meth:`EncoderSet.from_config`).
    source : str
        Named in error messages (e.g. the file).

    Returns
    -------
    Analysis

    Raises
    ------
    InputError
        Fewer than 3 samples, no ``t_s``, or no reference D.
    """
    if "t_s" not in columns:
        raise InputError(f"{source}: an encoder log needs a t_s column")
    t = np.asarray(columns["t_s"], dtype=float)
    if t.ndim != 1:
        raise ShapeError(f"{source}: t_s: expected shape (n,), got {t.shape}")
    if t.size < 3:
        raise InputError(f"{source}: an encoder log needs at least 3 samples, got {t.size}")
    if encoders.d is None or "d_counts" not in columns:
        raise InputError(
            f"{source}: channel D (the scale on the elevation gear) is the "
            "reference of every error; configure [encoders.d] and log d_counts"
        )
    time = check_time(t, encoders.sample_rate_hz)
    deg, conv_issues, notes = convert_channels(columns, encoders)
    chk = check_channels(deg, encoders)
    valid = time.valid & ~chk.bad["d"]
    seg = segment_motion(t, deg["d"], valid, encoders.sample_rate_hz)
    sep = separate_errors(deg, valid, chk.bad, encoders)
    return Analysis(
        t,
        deg["d"],
        sep.errors_deg,
        valid,
        seg.segment,
        seg.segments,
        seg.cycles,
        time.issues + conv_issues + chk.issues,
        notes + sep.notes,
        sep.reference_deg,
    )


# --------------------------------------------------------------------------- batches


@dataclass
class StreamSummary(Result):
    """Outcome of :func:`analyze_stream`; ``as_dict()`` flattens ``errors`` to top-level keys.

    Attributes
    ----------
    samples, excluded_samples : int
    issues : list of Issue
        With stream sample indices.
    errors : dict of str -> dict of str -> ErrorStatistics
        Per error, for ``up``, ``down`` and ``all`` samples.
    """

    samples: int
    excluded_samples: int
    issues: list[Issue]
    errors: dict[str, dict[str, ErrorStatistics]]

    def as_dict(self) -> dict[str, Any]:
        """``{"samples", "excluded_samples", "issues", error: {kind: statistics}}``."""
        out: dict[str, Any] = {
            "samples": self.samples,
            "excluded_samples": self.excluded_samples,
            "issues": [i.as_dict() for i in self.issues],
        }
        for name, kinds in self.errors.items():
            out[name] = {k: v.as_dict() for k, v in kinds.items()}
        return out


def chunk_columns(
    columns: Mapping[str, ArrayLike], chunk_samples: int
) -> Iterator[dict[str, np.ndarray]]:
    """Split log columns into consecutive chunks (for :func:`analyze_stream`).

    Parameters
    ----------
    columns : mapping of str -> array_like, shape (n,)
        Log columns with ``t_s``.
    chunk_samples : int
        Rows per chunk (the last may be shorter), at least 3.

    Yields
    ------
    dict of str -> ndarray, shape (chunk_samples,)
        Views of the columns.
    """
    if chunk_samples < 3:
        raise InputError(f"chunk_samples: expected at least 3, got {chunk_samples}")
    cols = {k: np.asarray(v) for k, v in columns.items()}
    n = cols["t_s"].shape[0]
    for a in range(0, n, chunk_samples):
        yield {k: v[a : a + chunk_samples] for k, v in cols.items()}


def analyze_stream(
    chunks: Iterable[Mapping[str, ArrayLike]], encoders: EncoderSet, *, source: str = "log"
) -> StreamSummary:
    """Analyse a log in chunks (bounded memory): statistics per error and direction.

    Each chunk is analysed by :func:`analyze_log`; errors are re-referenced to
    the stream's first good sample, and running sums give mean, standard
    deviation and maximum over the whole stream (``up``, ``down`` and ``all``
    moving or resting samples). Issues carry stream sample indices. Motion
    segments are classified per chunk (a chunk boundary can shift a segment
    edge by the 0.1 s velocity window); cycles are not formed across chunks.

    Parameters
    ----------
    chunks : iterable of mapping
        Consecutive pieces of one log (each as ``columns`` of :func:`analyze_log`,
        at least 3 samples), e.g. from :func:`chunk_columns`.
    encoders : EncoderSet

    Returns
    -------
    StreamSummary
    """
    acc: dict[str, dict[str, list[float]]] = {}
    ref0: dict[str, float] = {}
    issues: list[Issue] = []
    offset = 0
    n_total = n_excluded = 0
    for cols in chunks:
        an = analyze_log(cols, encoders, source=source)
        issues += [i.shifted(offset) for i in an.issues]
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
    errors: dict[str, dict[str, ErrorStatistics]] = {}
    for name, a in acc.items():
        errors[name] = {}
        for kind, (cnt, s, ss, mx) in a.items():
            if cnt == 0:
                errors[name][kind] = ErrorStatistics(None, None, None, 0)
                continue
            mean = s / cnt
            errors[name][kind] = ErrorStatistics(
                mean, float(np.sqrt(max(ss / cnt - mean**2, 0))), mx, int(cnt)
            )
    return StreamSummary(n_total, n_excluded, issues, errors)


# --------------------------------------------------------------------------- comparison


@dataclass
class RunComparison(Result):
    """Outcome of :func:`compare_runs`: one row per run.

    Attributes
    ----------
    rows : list of dict
        ``run`` and, per error present, ``<error>_mean_deg``, ``<error>_max_deg`` (whole
        cycles) and, against the baseline, ``<error>_mean_change_pct``,
        ``<error>_max_change_pct`` (percent).
    baseline : str or None
    """

    rows: list[dict[str, Any]]
    baseline: str | None = None

    def row(self, run: str) -> dict[str, Any]:
        """One run's row.

        Parameters
        ----------
        run : str
            The run's name.

        Returns
        -------
        dict
            Its statistics and the change against the baseline (per cent).

        Raises
        ------
        InputError
            No run of that name.
        """
        for r in self.rows:
            if r["run"] == run:
                return r
        raise InputError(f"no run {run!r} (have {[r['run'] for r in self.rows]})")

    def as_dict(self) -> dict[str, Any]:
        """``{"rows": [...]}`` (the JSON of ``antmet encoders compare``)."""
        return {"rows": jsonable(self.rows)}


def _summarize(run: Analysis | Mapping[str, ErrorSummary]) -> Mapping[str, ErrorSummary]:
    """The statistics of a run: :meth:`Analysis.statistics` or the mapping itself."""
    return run.statistics() if isinstance(run, Analysis) else run


def compare_runs(
    runs: Mapping[str, Analysis | Mapping[str, ErrorSummary]], baseline: str | None = None
) -> RunComparison:
    """One table over runs: cycle mean and max of every error, and the change against
    ``baseline`` in percent (Xu et al. Sec. 4.1: dual drive reduces the backlash by 71.4 %).

    Parameters
    ----------
    runs : mapping of str -> Analysis or dict of str -> ErrorSummary
        Run name -> its analysis (or its :meth:`Analysis.statistics`).
    baseline : str, optional
        Name of the run the changes are relative to.

    Returns
    -------
    RunComparison

    Raises
    ------
    InputError
        ``baseline`` is not one of the runs.
    """
    if baseline is not None and baseline not in runs:
        raise InputError(f"baseline {baseline!r} is not one of the runs {list(runs)}")
    stats = {name: _summarize(r) for name, r in runs.items()}
    base = stats[baseline] if baseline is not None else None
    rows = []
    for name, st_all in stats.items():
        row: dict[str, Any] = {"run": name}
        for err in ERRORS:
            summary = st_all.get(err)
            if summary is None or summary.cycle.mean_deg is None:
                continue
            st = summary.cycle
            row[f"{err}_mean_deg"] = st.mean_deg
            row[f"{err}_max_deg"] = st.max_deg
            if base is not None and err in base and base[err].cycle.mean_deg:
                b = base[err].cycle
                row[f"{err}_mean_change_pct"] = 100.0 * (st.mean_deg / b.mean_deg - 1.0)
                row[f"{err}_max_change_pct"] = 100.0 * (st.max_deg / b.max_deg - 1.0)
        rows.append(row)
    return RunComparison(rows, baseline)
