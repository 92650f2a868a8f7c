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

import dataclasses
import math
from collections.abc import Iterator, Mapping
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
    "ChannelScreen",
    "ErrorEvents",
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
    "channel_degrees",
    "check_channels",
    "check_time",
    "chunk_columns",
    "compare_runs",
    "compensate_channel_delays",
    "convert_channels",
    "error_events",
    "error_statistics",
    "find_error_events",
    "find_glitches",
    "find_stuck",
    "hysteresis_loops",
    "min_samples",
    "reference_window",
    "screen_channel",
    "screen_counts",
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
        ``"t_s"``, the channel ``"a"`` ... ``"d"``, or ``"<x> or d"`` when only one
        error shows a step and it cannot say which of its two channels moved.
    kind : str
        ``non-monotonic-time``, ``gap``, ``unconfigured``, ``stuck``, ``glitch`` (an
        excursion out and back, any length), ``bit-flip`` (a glitch or step of a power
        of two counts), ``slip`` (a persistent count step), ``delay`` (a delay beyond
        the configured ``delay_s``) or ``rate-limit`` (too many jumps to tell apart:
        the channel is excluded).
    first_sample, last_sample : int
        Inclusive range of sample indices (a slip: the first sample after the step).
    samples : int
        Samples affected (for a gap: the missing samples).
    start_s, end_s : float or None
        Times of ``first_sample`` and ``last_sample`` (s).
    size_counts : float or None
        Size of the jump in the channel's own counts (a glitch: its first jump;
        a slip: the step; a bit flip: ``+-2**bit``).
    action : str
        ``excluded`` (the samples are left out of every statistic), ``re-referenced``
        (a slip: the samples after it are corrected by the step), ``compensated``
        (a delay: the channel read at ``t + tau``), ``ignored`` (an ``unconfigured``
        channel: not read at all) or ``reported``.
    delay_s : float or None
        A ``delay`` finding's delay beyond the configured ``delay_s`` (s; positive:
        the channel lags D); None for the other kinds.
    """

    channel: str
    kind: str
    first_sample: int
    last_sample: int
    samples: int
    start_s: float | None = None
    end_s: float | None = None
    size_counts: float | None = None
    action: str = "excluded"
    delay_s: float | None = None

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
        return dataclasses.replace(
            self, first_sample=self.first_sample + offset, last_sample=self.last_sample + offset
        )


def _slip_issue(owner: str, sample: int, t_s, size_counts: float) -> Issue:
    """A persistent count step at one sample, corrected by re-referencing what follows."""
    t = float(t_s[sample])
    return Issue(owner, "slip", sample, sample, 1, t, t, size_counts, "re-referenced")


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
        Largest absolute value (deg, >= 0).
    samples : int
        Samples used.
    peak_deg : float or None
        The signed value whose magnitude is ``max_deg`` (deg): beside the signed
        mean, the sign of the extreme.
    """

    mean_deg: float | None
    std_deg: float | None
    max_deg: float | None
    samples: int
    peak_deg: float | None = None

    @classmethod
    def of(cls, x: ArrayLike) -> ErrorStatistics:
        """Statistics of the finite values of ``x`` (deg), shape (n,)."""
        x = np.asarray(x, dtype=float)
        x = x[np.isfinite(x)]
        if x.size == 0:
            return cls(None, None, None, 0)
        k = int(np.argmax(np.abs(x)))
        return cls(float(x.mean()), float(x.std()), float(abs(x[k])), int(x.size), float(x[k]))


@dataclass
class ErrorSummary(Result):
    """Statistics of one error per direction, over whole cycles and per cycle.

    Attributes
    ----------
    up, down : ErrorStatistics
        Pitch-up and pitch-down samples.
    cycle : ErrorStatistics
        All samples of the whole cycles pooled (None values and 0 samples when no
        cycle is complete).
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


class _Statistics(dict):
    """The statistics per error; an error not present is an InputError saying why."""

    def __missing__(self, name: str):
        raise InputError(
            f"no {name!r} error in these statistics (have {sorted(self)}; an error needs "
            f"its channel in the log: {', '.join(f'{k} {v[1]}' for k, v in ERRORS.items())})"
        )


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
        D - X averaged over the reference window (deg), subtracted from each error.
    corrections_deg : dict of str -> float
        Per error: the sum of the slips re-referenced (deg; 0 without slip).
    reference_samples : (int, int) or None
        First and last sample of the reference window.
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
    corrections_deg: dict[str, float] = field(default_factory=dict)
    reference_samples: tuple[int, int] | None = None
    _statistics: dict[str, ErrorSummary] | None = field(default=None, repr=False, compare=False)

    def statistics(self) -> dict[str, ErrorSummary]:
        """Per error, :func:`error_statistics` of this analysis (computed once).

        Returns
        -------
        dict of str -> ErrorSummary
            A missing error name raises InputError naming the errors present.
        """
        if self._statistics is None:
            self._statistics = _Statistics(
                error_statistics(self.errors_deg, self.valid, self.segment, self.cycles)
            )
        return self._statistics

    def excluded(self) -> dict[str, int]:
        """Samples left out of each error's statistics, and of any (``"any"``).

        A sample is excluded from an error when its time or D is bad
        (``~valid``) or the error is NaN there (the error's other channel
        excluded: a glitch, a stuck run); ``excluded_samples`` in :meth:`as_dict`
        is ``"any"`` (before review 3 it counted ``~valid`` only, so a stuck C or
        a glitch on A listed as ``excluded`` showed 0).

        Returns
        -------
        dict of str -> int
            Per error name, and ``"any"``: the union.
        """
        out: dict[str, int] = {}
        union = ~self.valid
        for name, e in self.errors_deg.items():
            m = ~self.valid | ~np.isfinite(e)
            out[name] = int(m.sum())
            union = union | m
        out["any"] = int(union.sum())
        return out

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
        are two or more), ``samples``, ``excluded_samples`` (left out of any error's
        statistics), ``excluded_samples_by_error``, ``issues``, ``segments``,
        ``notes`` and ``reference`` (the window the errors are referenced to)."""
        doc: dict[str, Any] = {}
        for name, summary in self.statistics().items():
            d = summary.as_dict()
            if len(summary.cycles) <= 1:
                d.pop("cycles")
            doc[name] = d
        doc["samples"] = int(self.t_s.size)
        excl = self.excluded()
        doc["excluded_samples"] = excl.pop("any")
        doc["excluded_samples_by_error"] = excl
        doc["issues"] = [i.as_dict() for i in self.issues]
        doc["segments"] = [s.as_dict() for s in self.segments]
        doc["notes"] = list(self.notes)
        if self.reference_samples is not None:
            a, b = self.reference_samples
            doc["reference"] = {
                "first_sample": a,
                "last_sample": b,
                "start_s": float(self.t_s[a]),
                "end_s": float(self.t_s[b]),
                "reference_deg": dict(self.reference_deg),
            }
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
    """Non-monotonic time stamps and gaps against the configured sampling period.

    A sample is out of order when its time does not increase on the sample
    before it, or when it is ahead of the samples on both sides (a swapped or
    jumped stamp: the time after it continues on the sampling grid). A gap is
    where the time between two consecutive in-order samples exceeds their index
    difference by more than half a sampling period, and stays ahead after the
    next in-order sample (so repeated or swapped stamps make no gap).

    Parameters
    ----------
    t_s : array_like, shape (n,)
        Time stamps (s).
    sample_rate_hz : float
        The configured logging rate (Hz).

    Returns
    -------
    TimeCheck
        ``valid`` False at the out-of-order samples; a gap's ``samples`` is the
        number of missing samples.

    Raises
    ------
    InputError
        A time stamp is not finite; the time decreases over more than half of the
        log (reversed?); or the log's median sampling rate differs from
        ``sample_rate_hz`` by more than 25 % ("log sampled at about 100 Hz,
        configuration says 1000 Hz"; at 1000x or 1e6x the period, "t_s looks like
        milliseconds" / "microseconds").
    """
    t = np.asarray(t_s, dtype=float)
    if t.ndim != 1:
        raise ShapeError(f"t_s: expected shape (n,), got {t.shape}")
    bad_t = ~np.isfinite(t)
    if bad_t.any():
        where = np.flatnonzero(bad_t)
        raise InputError(
            f"t_s: {where.size} time stamp(s) not finite, at samples {where[:10].tolist()}"
            + (f" ... {where.size - 10} more" if where.size > 10 else "")
        )
    dt = np.diff(t)
    if dt.size and (dt <= 0).mean() > 0.5:
        raise InputError(
            f"t_s: the time does not increase at {int((dt <= 0).sum())} of {dt.size} steps "
            "(a log reversed, unsorted, or stamped by a clock coarser than its sampling)"
        )
    period = 1.0 / sample_rate_hz
    pos = dt[:: max(1, dt.size // 20000)]  # a median needs no more than ~2e4 steps
    pos = pos[pos > 0]
    if pos.size >= 2:
        med = float(np.median(pos))
        if not 0.8 <= med / period <= 1.25:
            hint = ""
            for factor, unit in ((1e3, "milliseconds"), (1e6, "microseconds")):
                if 0.8 <= med / period / factor <= 1.25:
                    hint = f": t_s looks like {unit} (the log's t_s must be in seconds)"
            raise InputError(
                f"t_s: log sampled at about {1.0 / med:.4g} Hz, configuration says "
                f"{sample_rate_hz:g} Hz (sample_rate_hz){hint}"
            )
    back = np.concatenate([[False], dt <= 0])
    # in-order samples: indices v, times tv; excess = missing grid steps between them
    if back.any():
        v = np.flatnonzero(~back)
        tv = t[v]
        ex = (np.diff(tv) / period) - np.diff(v)
    else:  # the common case: every sample in order
        v = np.arange(t.size)
        ex = dt / period - 1.0
    cand = np.flatnonzero(ex > 0.5)
    gaps = []
    for k in cand.tolist():
        if ex[k] > 0.5 and k + 1 < ex.size and ex[k] + ex[k + 1] <= 0.5:
            # ahead of the grid and back on it after: the stamp of v[k+1] is wrong
            back[v[k + 1]] = True
            ex[k + 1] += ex[k]
            continue
        if ex[k] > 0.5:
            gaps.append(Issue("t_s", "gap", int(v[k]), int(v[k + 1]), round(float(ex[k]))))
    issues = _issues(back, "t_s", "non-monotonic-time") + gaps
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
            issues.append(Issue(ch, "unconfigured", 0, n - 1, n, action="ignored"))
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
    return _find_stuck(x_deg, lambda: moving, window)


def _stuck_regions(x: FloatArray, window: int) -> list[tuple[int, int]]:
    """Inclusive ranges that can hold a flat run of ``window`` samples or more.

    A run of flat steps ``a .. b`` (``x[a - 1] == ... == x[b]``, ``b - a + 1 >=
    window``) makes ``x[i] == x[i + window]`` for every ``i`` in ``a - 1 .. b -
    window``: consecutive candidates, whose span plus ``window`` holds the run. One
    comparison over the log instead of the run bookkeeping over every sample."""
    if x.size <= window:
        return []
    cand = np.flatnonzero(x[window:] == x[:-window])
    if cand.size == 0:
        return []
    gaps = np.flatnonzero(np.diff(cand) > 1)
    g0 = np.concatenate([cand[:1], cand[gaps + 1]]).tolist()
    g1 = np.concatenate([cand[gaps], cand[-1:]]).tolist()
    out: list[tuple[int, int]] = []
    for a, b in zip(g0, g1, strict=True):
        b = min(b + window, x.size - 1)
        if out and a <= out[-1][1] + 1:  # overlapping spans: one region
            out[-1] = (out[-1][0], max(out[-1][1], b))
        else:
            out.append((a, b))
    return out


def _find_stuck(x_deg: FloatArray, moving_fn, window: int):
    """:func:`find_stuck` with ``moving`` computed only when a long flat run exists."""
    n = x_deg.size
    stuck = np.zeros(n, dtype=bool)
    runs: list[tuple[int, int]] = []
    regions = _stuck_regions(x_deg, window)
    if not regions:
        return stuck, runs
    moving = moving_fn()
    for r0, r1 in regions:
        sub = x_deg[r0 : r1 + 1]
        flat = np.concatenate([[False], np.diff(sub) == 0])
        # only runs long enough to matter reach the Python loop (a fine
        # encoder at 1 kHz repeats its count on many single samples)
        m = np.concatenate([[0], flat.astype(np.int8), [0]])
        starts = np.flatnonzero(np.diff(m) == 1) + r0
        ends = np.flatnonzero(np.diff(m) == -1) - 1 + r0
        long_runs = (ends - starts + 1) >= window
        for a, b in zip(starts[long_runs].tolist(), ends[long_runs].tolist(), strict=True):
            if moving[a : b + 1].mean() > 0.8:
                stuck[a - 1 if a > 0 else a : b + 1] = True
                runs.append((a, b))
    return stuck, runs


def check_channels(
    degrees: Mapping[str, FloatArray], encoders: EncoderSet, *, glitches: bool = True
) -> ChannelCheck:
    """Glitches and stuck runs on every channel.

    A glitch is a single-sample excursion, out and back, larger than 5 deg/s of
    motion plus 50 counts; a channel is stuck when constant for 0.5 s or more while
    D moves (for D: while C moves, if present).

    Parameters
    ----------
    degrees : mapping of str -> ndarray, shape (n,)
        The channels (deg), from :func:`convert_channels`; must hold ``"d"``.
    encoders : EncoderSet
    glitches : bool
        Also look for single-sample glitches (False: stuck runs only, after
        :func:`screen_counts` found the glitches of any length).

    Returns
    -------
    ChannelCheck
    """
    period = encoders.period_s
    issues: list[Issue] = []
    bad: dict[str, BoolArray] = {}
    for ch, x in degrees.items():
        if glitches:
            thr = 5.0 * period + 50.0 * encoders.channel(ch).count_deg
            g = find_glitches(x, thr)
            issues += _issues(g, ch, "glitch")
        else:
            g = np.zeros(x.size, dtype=bool)
        bad[ch] = g
    win = max(int(0.5 * encoders.sample_rate_hz), 2)
    moving_of: dict[str, BoolArray] = {}
    for ch, x in degrees.items():
        ref_ch = "c" if ch == "d" and "c" in degrees else "d"

        def moving(ref_ch=ref_ch):
            if ref_ch not in moving_of:
                moving_of[ref_ch] = np.concatenate(
                    [[False], np.abs(np.diff(degrees[ref_ch])) > 0.2 * period * 0.05]
                )
            return moving_of[ref_ch]

        stuck, runs = _find_stuck(x, moving, win)
        issues += [Issue(ch, "stuck", a, b, b - a + 1) for a, b in runs]
        bad[ch] = bad[ch] | stuck
    return ChannelCheck(bad, issues)


# --------------------------------------------------------------------------- fault screen

#: error-based detectors (steps and glitches below a channel's rate limit):
#: threshold in robust standard deviations of the sample-to-sample noise
EVENT_SIGMA = 6.0
#: samples per side of the window-mean step detector
STEP_WINDOW = 8
#: samples per side of the local fit that sizes a step
FIT_WINDOW = 50
#: more jumps than this on one channel: not a few faults but a broken channel
MAX_JUMPS = 2000


@dataclass
class ChannelScreen(Result):
    """Outcome of :func:`screen_counts`: the channels after the rate-limit screen.

    Attributes
    ----------
    degrees : dict of str -> ndarray, shape (n,)
        Per channel: elevation-axis angle (deg) with glitches bridged and slips
        re-referenced (the counts after a slip corrected by its step).
    bad : dict of str -> ndarray of bool, shape (n,)
        Per channel: samples excluded (glitches, bit flips).
    issues : list of Issue
        ``glitch``, ``bit-flip``, ``slip`` and ``rate-limit`` findings.
    counts : dict of str -> ndarray, shape (n,)
        Per channel: the unwrapped counts behind ``degrees`` (glitches bridged,
        slips corrected); :class:`EncoderStream` starts the next block from them.
    """

    degrees: dict[str, FloatArray]
    bad: dict[str, BoolArray]
    issues: list[Issue]
    counts: dict[str, NDArray] = field(default_factory=dict)


def _bit_of(size_counts: float, tol_counts: float) -> int | None:
    """The bit ``b >= 8`` when ``|size|`` is ``2**b`` within ``tol_counts``, else None."""
    a = abs(size_counts)
    if a < 2**7:
        return None
    b = round(math.log2(a))
    return b if b >= 8 and abs(a - 2.0**b) <= tol_counts else None


def _pair_events(
    pos: NDArray[np.int64], size: FloatArray, tol: FloatArray, full: float | None, n: int
) -> list[tuple[str, int, int, float]]:
    """Group jumps into excursions out and back (glitches) and steps that stay (slips).

    ``pos[k]`` is a jump between samples ``pos[k]`` and ``pos[k] + 1`` of size
    ``size[k]``. Jumps from ``k`` on that add up to less than ``tol`` (modulo
    ``full`` for a wrapping counter) return: the samples between are a glitch.
    A jump that never returns is a step (a slip); one in the first or last 3
    samples makes those samples a glitch instead.

    Returns
    -------
    list of (kind, first, last, size)
        ``("glitch", a, b, size)`` for bad samples ``a .. b``, ``("slip", j + 1, j + 1,
        size)`` for a step between ``j`` and ``j + 1``.
    """
    out: list[tuple[str, int, int, float]] = []
    m = pos.size
    k = 0
    while k < m:
        cum = 0.0
        closed = False
        for q in range(k, min(m, k + 64)):
            cum += size[q]
            c = cum if full is None else (cum + full / 2) % full - full / 2
            if q > k and abs(c) <= tol[q]:
                out.append(("glitch", int(pos[k]) + 1, int(pos[q]), float(size[k])))
                k = q + 1
                closed = True
                break
        if closed:
            continue
        j = int(pos[k])
        if j < 3:
            out.append(("glitch-start", 0, j, float(size[k])))
        elif j >= n - 4:
            out.append(("glitch", j + 1, n - 1, float(size[k])))
        else:
            out.append(("slip", j + 1, j + 1, float(size[k])))
        k += 1
    return out


def _stuck_run(dc: NDArray, a: int, sz: float, limit: float) -> int | None:
    """First held sample when the jump into sample ``a`` ends a frozen run (flat while
    the axis moved) by the motion it missed, else None."""
    r = 0
    while a - 2 - r >= 0 and dc[a - 2 - r] == 0:
        r += 1
    if r < 1:
        return None
    before = dc[max(a - 2 - r - 10, 0) : max(a - 2 - r, 0)]
    if before.size == 0:
        return None
    rate = float(before.mean())  # the motion per sample before it froze
    if rate == 0 or abs(sz - rate * r) > limit + 0.1 * abs(rate) * r:
        return None
    return a - 1 - r


def _motion(dc: NDArray, j: int, w: int = 25) -> float:
    """The channel's motion per sample around diff ``j``: the median of ``w`` on each side."""
    near = np.concatenate([dc[max(j - w, 0) : max(j - 1, 0)], dc[j + 2 : j + 2 + w]])
    return float(np.median(near)) if near.size else 0.0


def _sub_limit_return(
    ev: tuple[str, int, int, float], dc: NDArray, expected_at: float, full: int | None
) -> tuple[str, int, int, float]:
    """A ``slip`` whose excursion comes back (or began) within 64 samples through a
    jump below the rate limit is a glitch: the channel's level, less its motion,
    returns to within 20 % of the jump (and 10 counts)."""
    kind, a, _, sz = ev
    if kind != "slip":
        return ev
    j = a - 1  # the jump: between samples j and j + 1
    tol = max(0.2 * abs(sz), 10.0)
    n1 = dc.size
    # the motion on each side of the jump on its own: at a rest/motion edge the
    # two differ, and one median for both walked a step back to a "glitch" before
    # it (review 3, finding 2)
    after = dc[j + 2 : j + 27]
    before = dc[max(j - 25, 0) : max(j - 1, 0)]
    exp_after = float(np.median(after)) if after.size else expected_at
    exp_before = float(np.median(before)) if before.size else expected_at
    # forward: samples j + 1 .. q off, back at q + 1
    fwd = dc[j : min(j + 65, n1)].astype(float) - exp_after
    fwd[0] = sz  # the jump itself, sized against the local motion
    cum = np.cumsum(_wrap(fwd, full) if full is not None else fwd)
    back = np.flatnonzero(np.abs(cum[1:]) <= tol)
    # backward: the excursion began at p (samples p + 1 .. j off), this jump ends it
    bwd = dc[max(j - 64, 0) : j + 1].astype(float)[::-1] - exp_before
    bwd[0] = sz
    cumb = np.cumsum(_wrap(bwd, full) if full is not None else bwd)
    began = np.flatnonzero(np.abs(cumb[1:]) <= tol)
    if back.size and (not began.size or back[0] <= began[0]):
        q = j + 1 + int(back[0])
        return ("glitch", j + 1, q, sz)
    if began.size:
        p = j - 1 - int(began[0])
        return ("glitch", p + 1, j, sz)
    return ev


def _wrap(x: NDArray, full: int | None) -> NDArray:
    if full is None:
        return x
    half = full >> 1
    return np.mod(x + half, full) - half


def screen_channel(
    counts: ArrayLike,
    channel: EncoderChannel,
    limit_counts: FloatArray,
    t_s: FloatArray,
    start_count: float | None = None,
) -> tuple[FloatArray, BoolArray, list[Issue]]:
    """One channel against its physical rate limit: glitches, bit flips and slips.

    A change between two samples larger than ``limit_counts`` cannot be motion. The
    jumps are sized against the local motion (the median change of the
    neighbouring samples) and grouped by :func:`_pair_events`: an excursion that
    comes back (of any length) is a ``glitch`` (``bit-flip`` when its size is a
    power of two counts), excluded and bridged; one that stays is a ``slip``,
    whose later counts are corrected by its size (re-referenced).

    Parameters
    ----------
    counts : array_like of int, shape (n,)
        The raw counter.
    channel : EncoderChannel
    limit_counts : ndarray, shape (n - 1,)
        Largest plausible change per sample step (counts,
        :meth:`EncoderSet.rate_limit_counts`).
    t_s : ndarray, shape (n,)
        Time (s), for the issues' times.
    start_count : float, optional
        The unwrapped (screened) count of the first sample, e.g. carried from the
        block before (:class:`EncoderStream`); default: the first sample placed
        within half a counter range of ``zero_offset_counts`` (:func:`unwrap_counts`).

    Returns
    -------
    degrees : ndarray, shape (n,)
        Elevation-axis angle (deg), corrected.
    bad : ndarray of bool, shape (n,)
        Excluded samples.
    issues : list of Issue
    """
    deg, bad, issues, _ = _screen_channel(counts, channel, limit_counts, t_s, start_count)
    return deg, bad, issues


def _screen_channel(counts, channel, limit_counts, t_s, start_count=None):
    """:func:`screen_channel`, also returning the unwrapped counts (int64 or float)."""
    c = np.asarray(counts)
    n = c.size
    full = None if channel.counter_bits is None else (1 << channel.counter_bits)
    dc = np.diff(np.asarray(c, dtype=np.int64))
    adc = np.abs(dc)
    wrapped = full is not None and dc.size and int(adc.max()) >= (full >> 1)
    if wrapped:
        dc = _wrap(dc, full)
        adc = np.abs(dc)
    # candidates against the smallest limit, then each against its own
    lim = np.asarray(limit_counts)
    cand = np.flatnonzero(adc > (float(lim.min()) if lim.size else 0.0))
    jumps = cand[adc[cand] > lim[cand]] if lim.ndim else cand
    del adc
    bad = np.zeros(n, dtype=bool)
    factor = channel.sign * 360.0 / channel.counts_per_rev / channel.ratio
    if start_count is None:
        u0 = unwrap_counts(c[:1], channel.counter_bits, channel.zero_offset_counts)[0]
    else:
        u0 = start_count
        if isinstance(u0, float) and u0.is_integer() and abs(u0) < 2.0**52:
            u0 = int(u0)
    if jumps.size == 0 or jumps.size > MAX_JUMPS:
        if wrapped:
            u = np.concatenate([[0], np.cumsum(dc)]) + u0
        else:  # no wrap: one shift of the raw counts (unwrap_counts' fast path)
            u = c - (c[0] - u0) if isinstance(u0, (int, np.integer)) else c + (u0 - c[0])
        issues = []
        if jumps.size:
            bad[:] = True
            name = channel.name
            issues = [Issue(name, "rate-limit", 0, n - 1, n, float(t_s[0]), float(t_s[-1]))]
        return (u - channel.zero_offset_counts) * factor, bad, issues, u
    name = channel.name
    isj = np.zeros(dc.size, dtype=bool)
    isj[jumps] = True
    expected = np.empty(jumps.size)
    for k, j in enumerate(jumps.tolist()):
        lo, hi = max(j - 4, 0), min(j + 5, dc.size)
        near = dc[lo:hi][~isj[lo:hi]]
        expected[k] = float(np.median(near)) if near.size else 0.0
    size = dc[jumps].astype(float) - expected
    events = _pair_events(
        jumps, size, limit_counts[jumps], None if full is None else float(full), n
    )
    dcf = dc.astype(float)
    shift = 0.0
    issues: list[Issue] = []
    for ev in events:
        kind, a, b, sz = ev
        if kind == "slip":
            st = _stuck_run(dc, a, sz, float(limit_counts[a - 1]))
            if st is not None:
                # a frozen readout that caught up: the held samples are excluded,
                # the later ones are right (not a slip)
                bad[st:a] = True
                issues.append(
                    Issue(name, "stuck", st, a - 1, a - st, float(t_s[st]), float(t_s[a - 1]))
                )
                continue
            kind, a, b, sz = _sub_limit_return(ev, dc, _motion(dc, a - 1), full)
        bit = _bit_of(sz, 8.0 + 1e-3 * abs(sz))
        label = "bit-flip" if bit is not None else ("slip" if kind == "slip" else "glitch")
        if kind == "glitch":
            bad[a : b + 1] = True
            if b < n - 1:  # bridge: the motion over the excursion spread evenly
                total = float(_wrap(np.asarray([dc[a - 1 : b + 1].sum()]), full)[0])
                dcf[a - 1 : b + 1] = total / (b - a + 2)
            issues.append(Issue(name, label, a, b, b - a + 1, float(t_s[a]), float(t_s[b]), sz))
        elif kind == "glitch-start":
            bad[0 : b + 1] = True
            dcf[b] -= sz
            shift += sz  # the samples after it are the channel's true level
            issues.append(Issue(name, label, 0, b, b + 1, float(t_s[0]), float(t_s[b]), sz))
        else:
            dcf[a - 1] -= sz
            issues.append(
                Issue(name, label, a, a, 1, float(t_s[a]), float(t_s[a]), sz, "re-referenced")
            )
    u = float(u0) + shift + np.concatenate([[0.0], np.cumsum(dcf)])
    return (u - channel.zero_offset_counts) * factor, bad, issues, u


def screen_counts(
    columns: Mapping[str, ArrayLike],
    encoders: EncoderSet,
    t_s: ArrayLike | None = None,
    start_counts: Mapping[str, float] | None = None,
) -> ChannelScreen:
    """Every configured channel in the log through its rate limit (:func:`screen_channel`).

    Parameters
    ----------
    columns : mapping of str -> array_like, shape (n,)
        Log columns (docs/formats.md, ``encoders``).
    encoders : EncoderSet
        Channels, the sampling rate and ``max_axis_speed_deg_s``.
    t_s : array_like, shape (n,), optional
        Time (s); default ``columns["t_s"]``. A step of time that does not increase
        counts as one sampling period.
    start_counts : mapping of str -> float, optional
        Per channel, the unwrapped count of the first sample (``start_count`` of
        :func:`screen_channel`; :class:`EncoderStream` carries it between blocks).

    Returns
    -------
    ChannelScreen
    """
    t = np.asarray(columns["t_s"] if t_s is None else t_s, dtype=float)
    dt = np.diff(t)
    dt = np.where(dt > 0, dt, encoders.period_s)
    deg: dict[str, FloatArray] = {}
    bad: dict[str, BoolArray] = {}
    issues: list[Issue] = []
    counts: dict[str, NDArray] = {}
    for ch, cfg in encoders.channels.items():
        col = f"{ch}_counts"
        if col not in columns:
            continue
        x = np.asarray(columns[col])
        if x.shape != t.shape:
            raise ShapeError(f"{col}: expected shape {t.shape} like t_s, got {x.shape}")
        start = None if start_counts is None else start_counts.get(ch)
        deg[ch], bad[ch], found, counts[ch] = _screen_channel(
            x, cfg, encoders.rate_limit_counts(ch, dt), t, start
        )
        issues += found
    return ChannelScreen(deg, bad, issues, counts)


def _local_step(e: FloatArray, ok: BoolArray, j: int, w: int = FIT_WINDOW) -> float:
    """Size of a step of ``e`` between samples ``j - 1`` and ``j``: a line with a
    step fitted to the good samples within ``w`` on each side (deg)."""
    lo, hi = max(j - w, 0), min(j + w, e.size)
    idx = np.arange(lo, hi)
    sel = ok[lo:hi]
    idx = idx[sel]
    y = e[lo:hi][sel]
    if idx.size < 4 or not (idx < j).any() or not (idx >= j).any():
        return float("nan")
    a = np.column_stack([np.ones(idx.size), (idx - j) / w, (idx >= j).astype(float)])
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    return float(coef[2])


def _best_position(e: FloatArray, ok: BoolArray, j: int, w: int = FIT_WINDOW) -> int:
    """The step position within 2 samples of ``j`` whose local fit leaves the least residual."""
    best, best_rss = j, np.inf
    for jj in range(max(j - 2, 1), min(j + 3, e.size - 1)):
        lo, hi = max(jj - w, 0), min(jj + w, e.size)
        idx = np.arange(lo, hi)[ok[lo:hi]]
        if idx.size < 4:
            continue
        a = np.column_stack([np.ones(idx.size), (idx - jj) / w, (idx >= jj).astype(float)])
        coef, *_ = np.linalg.lstsq(a, e[idx], rcond=None)
        r = e[idx] - a @ coef
        rss = float(r @ r)
        if rss < best_rss:
            best, best_rss = jj, rss
    return best


def _noise_sigma(d: FloatArray, floor: float) -> float:
    """Standard deviation of ``d`` without its outliers (beyond 8 MAD), at least ``floor``.

    The MAD alone reads 20 % low on differences of whole counts (a discrete
    distribution); the standard deviation of the samples within 8 MAD does not,
    and ignores the faults themselves.
    """
    if d.size == 0:
        return floor
    med = float(np.median(d))
    mad = 1.4826 * float(np.median(np.abs(d - med)))
    keep = d[np.abs(d - med) <= 8.0 * max(mad, floor)]
    return max(float(keep.std()) if keep.size else mad, floor)


def find_error_events(
    e_deg: FloatArray,
    ok: BoolArray,
    floor_deg: float,
    *,
    sigma: float = EVENT_SIGMA,
    edges: ArrayLike | None = None,
) -> list[tuple[str, int, int, float]]:
    """Steps and glitches of one error below the channels' rate limits.

    Two detectors on the good samples: the sample-to-sample change against
    ``sigma`` robust standard deviations of its noise (glitches out and back,
    large steps), then the difference of the means of ``STEP_WINDOW`` samples on
    either side, with the local slope removed, against ``sigma`` times its own
    noise (steps of a few counts). Steps are sized by a local fit
    (``FIT_WINDOW`` samples per side). Differences across excluded samples are
    not tested (a slow error can change over a long exclusion).

    Parameters
    ----------
    e_deg : ndarray, shape (n,)
        The error (deg; NaN excluded).
    ok : ndarray of bool, shape (n,)
        Its good samples.
    floor_deg : float
        Smallest noise assumed (deg): the quantisation of the two channels.
    sigma : float
        Threshold (robust standard deviations).
    edges : array_like of int, optional
        Samples where the motion starts or stops: a channel's unconfigured delay
        steps the error there (:func:`check_delays`, which also finds a slip
        there), so no jump is looked for within ``2 STEP_WINDOW`` samples of them
        and no window step within ``4 STEP_WINDOW`` (the windows' reach).

    Returns
    -------
    list of (kind, first, last, size_deg)
        ``glitch`` (samples first..last bad) or ``slip`` (a step before ``first``).
    """
    good = ok & np.isfinite(e_deg)
    every = bool(good.all())
    idx = range(e_deg.size) if every else np.flatnonzero(good)
    if len(idx) < 4 * STEP_WINDOW:
        return []
    eg = e_deg if every else e_deg[idx]
    d = np.diff(eg)
    contiguous = None if every else np.diff(idx) == 1
    d_c = d if contiguous is None else d[contiguous]
    # the noise from about 50 000 differences (it is stationary; a median of
    # millions costs more than the rest of the analysis)
    step_n = max(d_c.size // 50_000, 1)
    sub = d_c[::step_n]
    s_d = _noise_sigma(sub, floor_deg)
    med_d = float(np.median(sub))
    d_use = d if contiguous is None else np.where(contiguous, d, 0.0)
    if edges is not None and np.size(edges):
        # no step looked for within 2 STEP_WINDOW of an edge: per difference d[k]
        # (between idx[k] and idx[k + 1]), the sample after it
        # (d itself is not used again: zeroed in place)
        for j in np.asarray(edges, dtype=int).tolist():
            lo_e, hi_e = max(j - 2 * STEP_WINDOW, 0), j + 2 * STEP_WINDOW + 1
            if every:
                d_use[max(lo_e - 1, 0) : max(hi_e - 1, 0)] = 0.0
            else:
                k0, k1 = np.searchsorted(idx, [lo_e, hi_e])
                d_use[max(k0 - 1, 0) : max(k1 - 1, 0)] = 0.0
    dev = d_use - med_d
    np.abs(dev, out=dev)
    jumps = np.flatnonzero(dev > sigma * s_d)
    del dev
    events: list[tuple[str, int, int, float]] = []
    if jumps.size:
        if jumps.size > MAX_JUMPS:
            return [("rate-limit", int(idx[0]), int(idx[-1]), float("nan"))]
        paired = _pair_events(jumps, d_use[jumps], np.full(jumps.size, sigma * s_d), None, len(idx))
        for kind, a, b, sz in paired:
            if kind in ("glitch", "glitch-start"):
                events.append(("glitch", int(idx[a]), int(idx[b]), sz))
            else:
                events.append(("slip", int(idx[a]), int(idx[a]), sz))
    # window means for steps of a few counts, on the glitch-free, slip-free error
    e2, ok2 = e_deg, good
    if events:
        e2, ok2 = e_deg.copy(), good.copy()
        for kind, a, b, sz in events:
            if kind == "glitch":
                ok2[a : b + 1] = False
            else:
                step = _local_step(e2, ok2, a)
                e2[a:] -= sz if not np.isfinite(step) else step
        every = bool(ok2.all())
        idx = range(e2.size) if every else np.flatnonzero(ok2)
        eg = e2 if every else e2[idx]
    w = STEP_WINDOW
    m = eg.size
    if m < 4 * w + 2:
        return events
    # z_i = 1.5 (A - B) + 0.5 (C - D): A the mean of the w samples after i, B of
    # the w up to i, C of the w before those, D of the w after A; a step of size
    # s at i gives z = s, a constant slope none; its noise is sqrt(5 / w) of a sample's
    cs = np.empty(eg.size + 1)
    cs[0] = 0.0
    np.cumsum(eg, out=cs[1:])
    wsum = cs[w + 1 :] - cs[1:-w]  # wsum[k]: sum of eg[k + 1 .. k + w], k < m - w
    i0 = 2 * w  # z[k]: the step between eg[i0 + k] and eg[i0 + k + 1]
    z = wsum[2 * w : m - 2 * w] - wsum[w : m - 3 * w]
    z *= 1.5 / w
    tmp = wsum[: m - 4 * w] - wsum[3 * w : m - w]
    tmp *= 0.5 / w
    z += tmp
    n_z = z.size
    s_z = np.sqrt(5.0 / w) * s_d / np.sqrt(2.0)
    np.abs(z, out=tmp)  # the buffer reused: |z|
    hit = tmp > sigma * s_z
    del tmp
    if edges is not None and np.size(edges):
        for j in np.asarray(edges, dtype=int).tolist():
            # a window of z reaches 2 w either side: a step within 4 w of an edge
            # is seen only in part here, and left to check_delays' edge search
            lo_e, hi_e = max(j - 4 * STEP_WINDOW, 0), j + 4 * STEP_WINDOW + 1
            # z[k] is about the sample idx[i0 + k + 1]
            k0, k1 = (lo_e, hi_e) if every else np.searchsorted(idx, [lo_e, hi_e])
            hit[max(k0 - i0 - 1, 0) : max(k1 - i0 - 1, 0)] = False
    if not every:
        # only windows of consecutive samples (no exclusion or gap inside)
        k = np.arange(n_z) + i0
        hit &= (idx[k + 2 * w] - idx[k - 2 * w + 1]) == 4 * w - 1
    if hit.any():
        if e2 is e_deg:
            e2 = e_deg.copy()
        ok_fit = np.isfinite(e2) & ok2
        for a, b in _ranges(hit):
            p = a + int(np.argmax(np.abs(z[a : b + 1])))
            j = int(idx[i0 + p + 1])
            step = _local_step(e2, ok_fit, j)
            # a slip is a whole number of counts: below about one count of the
            # pair (2 floor) it is noise the window happened to line up
            if np.isfinite(step) and abs(step) > max(0.5 * sigma * s_z, 2.0 * floor_deg):
                events.append(("slip", j, j, step))
                e2[j:] -= step
    events.sort(key=lambda x: x[1])
    return events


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
    rest_tolerance_deg: float | None = None,
    top_speed_deg_s: float | None = None,
) -> Segmentation:
    """Pitch-up, pause and pitch-down segments from the reference's velocity.

    The velocity is a central difference over ``window_s`` of the reference with
    its invalid samples bridged by interpolation; a sample moves when its speed
    exceeds ``threshold`` times the 95th-percentile speed; runs shorter than
    ``min_run_s`` join the preceding one. A cycle is an ``up`` segment and the next
    ``down`` (Xu et al. Sec. 3: 5 -> 90 deg, pause, back).

    The central difference smears each edge over ``window_s``: with
    ``rest_tolerance_deg`` (:func:`analyze_log` passes 4 counts of D) each edge
    between a pause and a motion is then moved to the last sample within that
    tolerance of the pause's median position, so rest samples are rest.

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
    rest_tolerance_deg : float, optional
        Position tolerance of a rest sample (deg); None: edges from the velocity alone.
    top_speed_deg_s : float, optional
        A top speed known from earlier data (deg/s; :func:`analyze_stream` carries
        it across chunks): the threshold is taken on the larger of it and this log's.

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
    if top_speed_deg_s is not None:
        fast = max(fast, top_speed_deg_s)
    thr_v = max(threshold * fast, 1e-6)
    seg = np.where(v > thr_v, 1, np.where(v < -thr_v, -1, 0)).astype(np.int8)
    # merge runs shorter than min_run_s into the preceding one
    bounds = np.flatnonzero(np.diff(seg)) + 1
    starts = np.concatenate([[0], bounds])
    ends = np.concatenate([bounds, [n]])
    for a, b in zip(starts, ends, strict=True):
        if a > 0 and (t[b - 1] - t[a]) < min_run_s:
            seg[a:b] = seg[a - 1]
    if rest_tolerance_deg is not None:
        _refine_edges(seg, d_clean, w, rest_tolerance_deg)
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


def _refine_edges(seg: NDArray[np.int8], d: FloatArray, w: int, tol: float) -> None:
    """Move each pause/motion edge to the last sample of the rest (in place)."""
    n = seg.size
    bounds = np.flatnonzero(np.diff(seg)) + 1
    starts = np.concatenate([[0], bounds]).tolist()
    ends = (np.concatenate([bounds, [n]]) - 1).tolist()
    kinds = seg[starts].tolist()
    for k, (a, b) in enumerate(zip(starts, ends, strict=True)):
        if kinds[k] != 0:
            continue
        level = float(np.median(d[a : b + 1]))
        if k > 0:  # the motion before this pause: where does it arrive?
            lo, hi = max(a - 2 * w, 0), min(a + 2 * w, b + 1)
            far = np.flatnonzero(np.abs(d[lo:hi] - level) > tol)
            last_move = lo + int(far[-1]) if far.size else lo - 1
            seg[last_move + 1 : a] = 0
            seg[a : last_move + 1] = kinds[k - 1]
        if k + 1 < len(starts):  # the motion after this pause: where does it leave?
            lo, hi = max(b + 1 - 2 * w, a), min(b + 1 + 2 * w, n)
            far = np.flatnonzero(np.abs(d[lo:hi] - level) > tol)
            first_move = lo + int(far[0]) if far.size else hi
            seg[b + 1 : first_move] = 0
            seg[first_move : b + 1] = kinds[k + 1]


# --------------------------------------------------------------------------- separation


def separate_errors(
    degrees: Mapping[str, FloatArray],
    valid: BoolArray,
    bad: Mapping[str, BoolArray],
    encoders: EncoderSet | None = None,
    reference_samples: BoolArray | None = None,
    reference_deg: Mapping[str, float] | None = None,
) -> Separation:
    """Backlash D - A, bearing D - C and second motor D - B (Xu et al. Sec. 2.1, Fig. 3).

    Each error is referenced (the encoders' zeros are arbitrary) to its mean over
    the good samples of ``reference_samples`` (:func:`analyze_log`: the first
    ``reference_window_s`` of rest), or to its first good sample without a window
    (or when the window holds no good sample, with a note), and is NaN where the
    time, D or its channel is bad.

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
    reference_samples : ndarray of bool, shape (n,), optional
        The reference window.
    reference_deg : mapping of str -> float, optional
        Per error, the value to subtract instead (deg; :class:`EncoderStream`: the
        stream's reference, from its first block).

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
        win = None if reference_samples is None else ok & reference_samples
        if reference_deg is not None and name in reference_deg:
            ref = float(reference_deg[name])
        elif win is not None and win.any():
            ref = float(e[win].mean())
        else:
            if win is not None:
                notes.append(f"{name}: no good sample in the reference window; first good sample")
            ref = float(e[np.flatnonzero(ok)[0]])
        reference[name] = ref
        e = e - ref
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
        ``cycle`` is empty (None values, 0 samples) without a cycle.
    """
    out: dict[str, ErrorSummary] = {}
    for name, err in errors_deg.items():
        ok = valid & np.isfinite(err)
        cyc = np.zeros(err.size, dtype=bool)
        per_cycle = []
        for a, b in cycles:
            # each cycle on its own slice: O(n) over all cycles (a full-length mask
            # per cycle cost samples x cycles)
            cyc[a : b + 1] = True
            per_cycle.append(ErrorStatistics.of(err[a : b + 1][ok[a : b + 1]]))
        out[name] = ErrorSummary(
            up=ErrorStatistics.of(err[ok & (segment == 1)]),
            down=ErrorStatistics.of(err[ok & (segment == -1)]),
            cycle=(
                ErrorStatistics.of(err[ok & cyc])
                if cycles
                else ErrorStatistics(None, None, None, 0)
            ),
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
    columns: Mapping[str, ArrayLike],
    encoders: EncoderSet,
    *,
    source: str = "log",
    compensate_delays: bool = True,
    top_speed_deg_s: float | None = None,
) -> Analysis:
    """Analyse one encoder log: data checks, fault screen, segmentation, error separation.

    The steps: :func:`check_time`; :func:`screen_counts` (each channel against its
    physical rate limit: glitches of any length, bit flips, slips re-referenced);
    :func:`check_channels` (stuck runs); each channel's configured ``delay_s``
    compensated (read at ``t + delay_s``, Eq. 4); :func:`segment_motion` (edges at
    the rest position within 4 counts of D); :func:`separate_errors` referenced to
    the first ``reference_window_s`` of rest (:func:`reference_window`); then
    :func:`error_events` (steps and glitches below the rate limits).

    Parameters
    ----------
    columns : mapping of str -> array_like, shape (n,)
        Log columns (docs/formats.md, ``encoders``): ``t_s`` (s) and the raw counters
        ``a_counts`` ... ``d_counts``; ``d_counts`` (the reference) is required.
    encoders : EncoderSet
        The compiled ``[encoders]`` section (:meth:`EncoderSet.from_config`).
    source : str
        Named in error messages (e.g. the file).
    compensate_delays : bool
        Compensate each channel's configured ``delay_s`` and a delay found by
        :func:`check_delays` (default); False analyses the channels as logged (e.g.
        to estimate the delays, :func:`estimate_delay`; a ``delay`` issue is still
        listed).
    top_speed_deg_s : float, optional
        The reference's top speed from earlier data (deg/s), for the motion
        segmentation (:func:`segment_motion`); default: this log's alone.

    Returns
    -------
    Analysis

    Raises
    ------
    InputError
        Fewer than :func:`min_samples` samples, no ``t_s``, no reference D, a column
        that is not ``t_s`` or ``a_counts`` ... ``d_counts`` (a misspelt name), counts
        that are not finite integers, or a time stamp refused by :func:`check_time`
        (not finite, reversed, or a sampling rate unlike the configuration's).

    Notes
    -----
    The ``cycle`` statistics need at least one complete cycle (a pitch-up segment
    followed by a pitch-down one); without one they are None (``null``), with a note.
    """
    return _analyze(
        columns,
        encoders,
        source=source,
        compensate_delays=compensate_delays,
        top_speed_deg_s=top_speed_deg_s,
    )[0]


def _analyze(
    columns: Mapping[str, ArrayLike],
    encoders: EncoderSet,
    *,
    source: str = "log",
    compensate_delays: bool = True,
    top_speed_deg_s: float | None = None,
    start_counts: Mapping[str, float] | None = None,
    reference_deg: Mapping[str, float] | None = None,
    offsets_deg: Mapping[str, float] | None = None,
) -> tuple[Analysis, dict[str, NDArray], list[tuple[str, int, float]]]:
    """:func:`analyze_log` with the context a block of a stream carries in
    (:class:`EncoderStream`): the first sample's screened counts, the stream's
    reference and the error steps removed before the block (``offsets_deg``,
    subtracted from each error). Also returns the screened counts per channel and
    every step removed from an error, as (error, first sample after, deg)."""
    if "t_s" not in columns:
        raise InputError(f"{source}: an encoder log needs a t_s column")
    t = np.asarray(columns["t_s"], dtype=float)
    if t.ndim != 1:
        raise ShapeError(f"{source}: t_s: expected shape (n,), got {t.shape}")
    _check_log_columns(columns, encoders, source)
    if encoders.d is None or "d_counts" not in columns:
        raise InputError(
            f"{source}: channel D (the scale on the elevation gear) is the "
            "reference of every error; configure [encoders.d] and log d_counts"
        )
    need = min_samples(encoders.sample_rate_hz)
    if t.size < need:
        raise InputError(
            f"{source}: an encoder log needs at least {need} samples (twice the 0.1 s "
            f"velocity window of the motion segmentation, plus one), got {t.size}"
        )
    try:
        time = check_time(t, encoders.sample_rate_hz)
    except InputError as exc:
        raise InputError(f"{source}: {exc}") from None
    conv_issues, notes = _unconfigured(columns, encoders, t.size)
    scr = screen_counts(columns, encoders, t, start_counts)
    deg = scr.degrees
    chk = check_channels(deg, encoders, glitches=False)
    bad = {ch: scr.bad[ch] | chk.bad[ch] for ch in deg}
    seen = [(i.channel, i.first_sample, i.last_sample) for i in scr.issues if i.kind == "stuck"]
    stuck_new = [
        i
        for i in chk.issues
        if not any(
            c == i.channel and a <= i.last_sample + 1 and i.first_sample <= b + 1
            for c, a, b in seen
        )
    ]
    issues = time.issues + conv_issues + scr.issues + stuck_new
    if compensate_delays:
        deg, bad, dnotes = compensate_channel_delays(t, deg, bad, time.valid, encoders)
        notes += dnotes
    valid = time.valid & ~bad["d"]
    seg = segment_motion(
        t,
        deg["d"],
        valid,
        encoders.sample_rate_hz,
        rest_tolerance_deg=4.0 * encoders.d.count_deg,
        top_speed_deg_s=top_speed_deg_s,
    )
    ref_win = reference_window(t, seg, valid, encoders.reference_window_s)
    if not (seg.segment[ref_win] == 0).all():
        notes.append(
            "the log does not start at rest: errors referenced to their mean over the "
            f"first {encoders.reference_window_s:g} s"
        )
    sep = separate_errors(deg, valid, bad, encoders, ref_win, reference_deg)
    errors = sep.errors_deg
    check_plausible(deg, errors, seg.segment, encoders, source)
    for name, off in (offsets_deg or {}).items():
        if name in errors and off != 0.0:
            errors[name] -= off
    step_log: list[tuple[str, int, float]] = []
    corrections: dict[str, float] = {}
    # the rate screen sized its slips from one sample step: refine each on the
    # errors, and keep the total per error (analyze_stream carries it across chunks)
    corr_screen = dict.fromkeys(errors, 0.0)
    by_id = {id(i): k for k, i in enumerate(issues)}
    for iss in scr.issues:
        if iss.kind not in ("slip", "bit-flip") or iss.action != "re-referenced":
            continue
        j = iss.first_sample
        cfg = encoders.channel(iss.channel)
        f = cfg.sign * 360.0 / cfg.counts_per_rev / cfg.ratio  # deg per count
        hit = [n for n, (c, _) in ERRORS.items() if n in errors and iss.channel in (c, "d")]
        resid = []
        for name in hit:
            e = errors[name]
            r = _local_step(e, np.isfinite(e), j)
            r = r if np.isfinite(r) else 0.0
            e[j:] -= r
            step_log.append((name, j, r))
            resid.append(r)
            # D - X: a step of X shows with the opposite sign
            corr_screen[name] += (iss.size_counts * f) * (1 if iss.channel == "d" else -1) + r
        if resid:
            r_mean = float(np.mean(resid))
            if iss.channel == "d":
                deg["d"][j:] -= r_mean
                step_log.append(("elevation", j, r_mean))
            better = iss.size_counts + (r_mean if iss.channel == "d" else -r_mean) / f
            issues[by_id[id(iss)]] = dataclasses.replace(iss, size_counts=better)
    elevation = deg["d"].copy()
    if offsets_deg and offsets_deg.get("elevation", 0.0) != 0.0:
        elevation -= offsets_deg["elevation"]
    gaps = [i.last_sample for i in time.issues if i.kind == "gap"]
    found = error_events(errors, deg, encoders, t, seg, breaks=gaps)
    for ev in found.issues:
        issues.append(ev)
    step_log += found.steps
    for name in errors:
        corrections[name] = corr_screen[name] + found.corrections_deg.get(name, 0.0)
        errors[name] = found.errors_deg[name]
    if found.d_steps:
        for j, step in found.d_steps:
            elevation[j:] -= step
            step_log.append(("elevation", j, step))
    delay_issues, delay_notes, taus, edge_steps = check_delays(errors, seg, encoders, t)
    issues += delay_issues
    notes += delay_notes
    d_edge: dict[int, list[float]] = {}
    for name, j, step in edge_steps:
        errors[name][j:] -= step
        corrections[name] += step
        step_log.append((name, j, step))
        if any(i.kind == "slip" and i.channel == "d" and i.first_sample == j for i in delay_issues):
            d_edge.setdefault(j, []).append(step)
    for j, st in d_edge.items():
        elevation[j:] -= float(np.mean(st))
        step_log.append(("elevation", j, float(np.mean(st))))
    for name, tau in taus.items() if compensate_delays else ():
        # X read at t + tau instead: e = D - X changes by X(t) - X(t + tau)
        ch = ERRORS[name][0]
        x = deg[ch]
        good = valid & ~bad[ch] & np.isfinite(x)
        if good.sum() >= 2:
            errors[name] = errors[name] + (x - np.interp(t + tau, t[good], x[good]))
    if not seg.cycles:
        notes.append(
            "no complete cycle (a pitch-up segment followed by a pitch-down one) in the "
            "log: the cycle statistics are null; up and down are given per direction"
        )
    an = Analysis(
        t,
        elevation,
        errors,
        valid,
        seg.segment,
        seg.segments,
        seg.cycles,
        issues,
        notes + sep.notes,
        sep.reference_deg,
        corrections_deg=corrections,
        reference_samples=_first_last(ref_win),
    )
    return an, scr.counts, step_log


PLAUSIBLE_ERROR_DEG = 5.0
"""Largest separated error a working mechanism gives (deg): the seed's largest
backlash is 0.97 deg; beyond this a channel's configuration (sign,
``counts_per_rev``, ``ratio``, ``zero_offset_counts``) is the likely cause."""


def check_plausible(
    degrees: Mapping[str, FloatArray],
    errors_deg: Mapping[str, FloatArray],
    segment: NDArray[np.int8],
    encoders: EncoderSet,
    source: str = "log",
) -> None:
    """Each separated channel against the reference D: a configuration slip is refused.

    Over the motion samples (``segment != 0``) a channel must move *with* D (the
    correlation of their positions positive: else its ``sign`` is likely wrong) and
    over the same range (``range_X / range_D`` within 10 % of 1 or within
    :data:`PLAUSIBLE_ERROR_DEG`: else ``counts_per_rev`` or ``ratio`` is likely
    wrong, the factor is given); and no separated error may exceed
    :data:`PLAUSIBLE_ERROR_DEG`. Before this check a negated channel gave an 85 deg
    backlash with only a ``delay`` issue (review 3, finding 3).

    Parameters
    ----------
    degrees : mapping of str -> ndarray, shape (n,)
        The channels (deg), screened.
    errors_deg : mapping of str -> ndarray, shape (n,)
        Separated errors (deg; NaN excluded).
    segment : ndarray of int8, shape (n,)
        :attr:`Segmentation.segment`.
    encoders : EncoderSet
    source : str
        Named in the message.

    Raises
    ------
    InputError
        One line per implausible channel, naming it and the likely configuration slip.
    """
    moving = segment != 0
    d = degrees["d"]
    problems = []
    kinds: list[float] = []  # per problem channel: -1 (sign) or its range ratio
    for name, e in errors_deg.items():
        ch = ERRORS[name][0]
        x = degrees.get(ch)
        if x is None:
            continue
        ok = moving & np.isfinite(e)
        key = f"[encoders.{ch}]"
        if ok.sum() >= 3:
            sel = np.flatnonzero(ok)
            sel = sel[:: max(1, sel.size // 20000)]  # the range and sign need no more
            xd, dd = x[sel], d[sel]
            rx, rd = float(np.ptp(xd)), float(np.ptp(dd))
            if rd > PLAUSIBLE_ERROR_DEG:
                c = np.corrcoef(xd, dd)[0, 1] if rx > 0 else 0.0
                if c < 0:
                    problems.append(
                        f"{source}: channel {ch.upper()} moves against D over the motion "
                        f"(correlation {c:.2f}): its sign in {key} is likely wrong"
                    )
                    kinds.append(-1.0)
                    continue
                q = rx / rd
                if abs(q - 1) > 0.1 and abs(rx - rd) > PLAUSIBLE_ERROR_DEG:
                    problems.append(
                        f"{source}: channel {ch.upper()} moves {q:.4g} x D's range over the "
                        f"motion ({rx:.4g} against {rd:.4g} deg): its counts_per_rev or ratio "
                        f"in {key} is likely wrong by that factor"
                    )
                    kinds.append(q)
                    continue
        big = float(np.nanmax(np.abs(e))) if np.isfinite(e).any() else 0.0
        if big > PLAUSIBLE_ERROR_DEG:
            problems.append(
                f"{source}: {name} ({ERRORS[name][1]}) reaches {big:.4g} deg, beyond the "
                f"{PLAUSIBLE_ERROR_DEG:g} deg a mechanism can give: check sign, "
                f"counts_per_rev, ratio and zero_offset_counts in {key}"
            )
    alike = len(kinds) >= 2 and len(kinds) == len(problems) == len(errors_deg)
    if alike and kinds[0] < 0:
        alike, how = all(k < 0 for k in kinds), "sign"
    elif alike:
        alike = min(kinds) > 0 and max(kinds) / min(kinds) < 1.05
        how = f"range ratio {float(np.mean(kinds)):.3g}"
    if alike:
        problems.append(
            f"{source}: every channel disagrees with D the same way ({how}): the "
            "reference's configuration, [encoders.d], is the more likely slip"
        )
    if problems:
        raise InputError("\n".join(problems))


def compensate_channel_delays(
    t_s: FloatArray,
    degrees: Mapping[str, FloatArray],
    bad: Mapping[str, BoolArray],
    valid: BoolArray,
    encoders: EncoderSet,
) -> tuple[dict[str, FloatArray], dict[str, BoolArray], list[str]]:
    """Each channel with a configured ``delay_s`` read at ``t + delay_s`` (Xu et al. Eq. 4).

    Interpolated over the channel's good samples; past the last good sample
    extrapolated along the last two for up to one sampling period, beyond that bad.

    Parameters
    ----------
    t_s : ndarray, shape (n,)
        Time (s).
    degrees : mapping of str -> ndarray, shape (n,)
        The channels (deg).
    bad : mapping of str -> ndarray of bool, shape (n,)
        Their excluded samples.
    valid : ndarray of bool, shape (n,)
        Good time stamps.
    encoders : EncoderSet
        For each channel's ``delay_s``.

    Returns
    -------
    degrees : dict of str -> ndarray, shape (n,)
        Compensated (deg).
    bad : dict of str -> ndarray of bool, shape (n,)
    notes : list of str
        Which channels were compensated, by how much.
    """
    t = np.asarray(t_s, dtype=float)
    deg = dict(degrees)
    out_bad = dict(bad)
    done = []
    for ch, x in degrees.items():
        dly = encoders.channel(ch).delay_s
        good = valid & ~bad[ch]
        if dly == 0 or good.sum() < 2:
            continue
        tg, xg = t[good], x[good]
        y = np.interp(t + dly, tg, xg)
        # past the last good sample: extrapolated by at most one sampling period
        # (the line through the last two), beyond that bad
        late = (t + dly) > tg[-1]
        slope = (xg[-1] - xg[-2]) / (tg[-1] - tg[-2])
        y[late] = xg[-1] + slope * (t[late] + dly - tg[-1])
        deg[ch] = y
        out_bad[ch] = bad[ch] | ((t + dly) > tg[-1] + encoders.period_s)
        done.append(f"{ch.upper()} {dly * 1e3:g} ms")
    notes = []
    if done:
        notes.append(
            "delay_s compensated (each channel read at t + delay_s, Xu et al. Eq. 4): "
            + ", ".join(done)
        )
    return deg, out_bad, notes


def _excursion(e: FloatArray, a: int, b: int, w: int = 5) -> float:
    """Mean of ``e[a..b]`` less the mean of ``w`` good samples on either side (deg)."""
    inside = e[a : b + 1]
    around = np.concatenate([e[max(a - w, 0) : a], e[b + 1 : b + 1 + w]])
    inside, around = inside[np.isfinite(inside)], around[np.isfinite(around)]
    if inside.size == 0 or around.size == 0:
        return float("nan")
    return float(inside.mean() - around.mean())


def _edge_step(e: FloatArray, ok: BoolArray, j: int, w: int = FIT_WINDOW, *, further=False):
    """Step of ``e`` at ``j`` with separate slopes before and after: (step, sigma) deg.

    The standard error is from the residual after the best further step within
    :data:`EDGE_SEARCH` of ``j`` (closed form, one projection per position): a
    slip a few samples from the edge would otherwise inflate the sigma by which
    it is to be found. With ``further``, also that step: ``(step, sigma, p, s_p,
    sigma_p)``, ``s_p`` a step between ``p - 1`` and ``p`` (deg)."""
    lo, hi = max(j - w, 0), min(j + w, e.size)
    idx = np.arange(lo, hi)[ok[lo:hi]]
    y = e[idx]
    after = idx >= j
    if idx.size < 8 or after.sum() < 3 or (~after).sum() < 3:
        return float("nan"), float("nan")
    x = (idx - j) / w
    a = np.column_stack([np.ones(idx.size), np.where(after, 0, x), np.where(after, x, 0), after])
    pinv = np.linalg.pinv(a)
    coef = pinv @ y
    r = y - a @ coef
    rss = float(r @ r)
    ps = np.arange(max(j - EDGE_SEARCH, lo + 3), min(j + EDGE_SEARCH, hi - 3) + 1)
    ps = ps[np.abs(ps - j) >= 2]
    p_best, s_best, uu_best = j, 0.0, float("inf")
    if ps.size:
        st = (idx[:, None] >= ps[None, :]).astype(float)
        u = st - a @ (pinv @ st)
        uu = np.einsum("ij,ij->j", u, u)
        use = uu > 1e-9 * idx.size
        if use.any():
            ur = u[:, use].T @ r
            red = ur**2 / uu[use]
            k = int(np.argmax(red))
            rss -= float(red[k])
            p_best, s_best, uu_best = int(ps[use][k]), float(ur[k] / uu[use][k]), float(uu[use][k])
    s2 = max(rss, 0.0) / max(idx.size - 5, 1)
    cov = s2 * (pinv @ pinv.T)
    if further:
        return (
            float(coef[3]),
            float(np.sqrt(cov[3, 3])),
            p_best,
            s_best,
            float(np.sqrt(s2 / uu_best)),
        )
    return float(coef[3]), float(np.sqrt(cov[3, 3]))


EDGE_SEARCH = 4 * STEP_WINDOW
"""Samples either side of a rest/motion edge searched for a step (a slip) that the
edge's delay signature does not explain (:func:`check_delays`)."""


def _edge_slip(
    e: FloatArray, ok: BoolArray, j: int, known: float, w: int = FIT_WINDOW
) -> tuple[int, float]:
    """A step of ``e`` near the edge ``j`` beyond the delay's ``known`` step there:
    separate slopes before and after ``j`` and a step at ``p``, ``p`` within
    :data:`EDGE_SEARCH` of ``j`` with the least residual. Returns ``(p, step)`` (deg)."""
    lo, hi = max(j - w - EDGE_SEARCH, 0), min(j + w + EDGE_SEARCH, e.size)
    idx = np.arange(lo, hi)[ok[lo:hi]]
    y = e[idx] - known * (idx >= j)
    after = idx >= j
    x = (idx - j) / w
    best, best_rss, best_step = j, np.inf, float("nan")
    for p in range(max(j - EDGE_SEARCH, lo + 1), min(j + EDGE_SEARCH + 1, hi - 1)):
        st = (idx >= p).astype(float)
        if st.sum() < 3 or (1 - st).sum() < 3:
            continue
        a = np.column_stack([np.ones(idx.size), np.where(after, 0, x), np.where(after, x, 0), st])
        coef, *_ = np.linalg.lstsq(a, y, rcond=None)
        r = y - a @ coef
        rss = float(r @ r)
        if rss < best_rss:
            best, best_rss, best_step = p, rss, float(coef[3])
    return best, best_step


def _sharp(
    e: FloatArray, ok: BoolArray, p: int, size: float, s_d: float, frac: float = 0.5
) -> bool:
    """Whether a step of ``size`` at ``p`` is (mostly) one sample's jump: ``e[p] -
    e[p - 1]``, less the error's median change over 10 samples either side, at least
    ``frac`` of it and beyond :data:`EVENT_SIGMA` ``s_d`` (the error's
    sample-to-sample noise, :func:`_noise_sigma`; a slip is a count jump; a kink, a
    ramp or the noise is not)."""
    if p < 1 or p >= e.size or not (ok[p] and ok[p - 1]):
        return False
    lo, hi = max(p - 10, 1), min(p + 11, e.size)
    d = np.diff(e[lo - 1 : hi])
    d = np.delete(d, p - lo)  # the jump itself out of its reference
    d = d[np.isfinite(d)]
    if d.size < 4:
        return False
    base = float(np.median(d))
    jump = abs(float(e[p] - e[p - 1]) - base)
    return jump >= frac * abs(size) and jump > EVENT_SIGMA * s_d


def _window_step(e: FloatArray, p: int, s_d: float, min_deg: float) -> bool:
    """The window-mean step test of :func:`find_error_events` at ``p`` (or a sample
    either side): ``z = 1.5 (A - B) + 0.5 (C - D)`` over :data:`STEP_WINDOW` samples
    beyond :data:`EVENT_SIGMA` of its noise and ``min_deg``."""
    w = STEP_WINDOW
    s_z = math.sqrt(5.0 / w) * s_d / math.sqrt(2.0)
    for q in (p - 1, p, p + 1):
        if q - 2 * w < 0 or q + 2 * w > e.size:
            continue
        seg = e[q - 2 * w : q + 2 * w]
        if not np.isfinite(seg).all():
            continue
        c_, b_, a_, d_ = (seg[k * w : (k + 1) * w].mean() for k in range(4))
        z = 1.5 * (a_ - b_) + 0.5 * (c_ - d_)
        if abs(z) > EVENT_SIGMA * s_z and abs(z) > max(0.5 * EVENT_SIGMA * s_z, min_deg):
            return True
    return False


def _strided_diff(e: FloatArray, ok: BoolArray) -> FloatArray:
    """``np.diff(e)``'s finite values, every ``size // 50000``-th (about 50 000):
    without NaN computed on the strided samples alone."""
    if e.size >= 2 and ok.all():
        step = max((e.size - 1) // 50_000, 1)
        return e[1::step] - e[:-1:step]
    d_e = np.diff(e)
    d_e = d_e[np.isfinite(d_e)]
    return d_e[:: max(d_e.size // 50_000, 1)]


def _tau(rows: list[tuple[int, float, float, float]]) -> tuple[float, float]:
    """Weighted regression of edge steps on speed changes: ``(tau, sigma_tau)`` (s)."""
    num = sum(st * dv / sg**2 for _, dv, st, sg in rows)
    den = sum(dv * dv / sg**2 for _, dv, st, sg in rows)
    if den <= 0:
        return float("nan"), float("nan")
    return num / den, 1.0 / math.sqrt(den)


def check_delays(
    errors_deg: Mapping[str, FloatArray],
    segmentation: Segmentation,
    encoders: EncoderSet,
    t_s: FloatArray,
    *,
    sigma: float = 5.0,
) -> tuple[list[Issue], list[str], dict[str, float], list[tuple[str, int, float]]]:
    """A delay beyond the configured ``delay_s``, from the steps of each error where
    the motion starts and stops (Xu et al. Eq. 4: a channel ``tau`` late errs by
    ``tau omega``, so its error steps by ``tau dv`` at a change of speed ``dv``),
    and the slips at those edges that a delay does not explain.

    Each edge between rest and motion gives a step (a fit with separate slopes on
    either side, :data:`FIT_WINDOW` samples) and its standard error; a sharp step
    (one sample's jump, beyond ``2 sigma`` standard errors and one count) 4 to
    :data:`EDGE_SEARCH` samples off the edge, which those slopes would absorb in
    part, is a ``slip`` first (re-referenced, the edge refitted). A delay steps
    the error at *every* edge in proportion to the speed change; so each edge is
    first checked against ``tau`` fitted to the others (leave one out): an edge off
    by more than ``sigma`` standard errors and one count of the pair has a step of
    its own, a ``slip`` (located within :data:`EDGE_SEARCH` samples, its size the
    step beyond the delay's, re-referenced; in every error: D's) when it is a count
    jump (:func:`_sharp`), else the mechanism's own shape and the edge is kept. Needs three
    edges; with two that disagree the delay is reported, not compensated. The
    remaining edges' weighted regression on the speed change gives ``tau`` and
    ``sigma_tau``. A ``delay`` issue is reported when ``|tau| > sigma sigma_tau``
    and ``tau`` at the top speed exceeds one count of the pair (a positive ``tau``
    on ``D - X`` means X lags, or D leads); :func:`analyze_log` then compensates
    it (X read at ``t + tau``, action ``compensated``) and says to configure
    ``delay_s``.

    Parameters
    ----------
    errors_deg : mapping of str -> ndarray, shape (n,)
        Separated errors (deg; NaN excluded).
    segmentation : Segmentation
    encoders : EncoderSet
    t_s : ndarray, shape (n,)
        Time (s).
    sigma : float
        Threshold (standard errors).

    Returns
    -------
    issues : list of Issue
        ``delay`` findings (``delay_s``: the delay found, s; ``size_counts``: None)
        and ``slip`` findings at the edges (``size_counts`` in the channel's counts).
    notes : list of str
        The estimated delays.
    delays_s : dict of str -> float
        Per flagged error to compensate: ``tau`` (s).
    steps : list of (str, int, float)
        The edge slips as ``(error, first sample after the step, step in deg)``, to
        be subtracted from the error from that sample on.
    """
    segs = segmentation.segments
    v = segmentation.velocity_deg_s
    edges = []
    for k in range(1, len(segs)):
        if (segs[k - 1].kind == "pause") == (segs[k].kind == "pause"):
            continue  # only rest <-> motion
        j = segs[k].first_sample
        moving = segs[k] if segs[k].kind != "pause" else segs[k - 1]
        mid = (moving.first_sample + moving.last_sample) // 2
        dv = float(v[mid]) * (1 if segs[k].kind != "pause" else -1)
        edges.append((j, dv))
    issues: list[Issue] = []
    notes: list[str] = []
    taus: dict[str, float] = {}
    steps: list[tuple[str, int, float]] = []
    if not edges:
        return issues, notes, taus, steps
    d_count = encoders.d.count_deg if encoders.d is not None else 0.0
    top = max(abs(dv) for _, dv in edges)
    # per error: the edges whose step a delay does not explain
    odd: dict[str, list[tuple[int, int, float]]] = {}
    fits: dict[str, tuple[list, float]] = {}
    for name, e in errors_deg.items():
        ch = ERRORS[name][0]
        ok = np.isfinite(e)
        one_count = math.hypot(d_count, encoders.channel(ch).count_deg)
        rows = []
        odd[name] = []
        s_d = _noise_sigma(_strided_diff(e, ok), 0.5 * one_count)
        for j, dv in edges:
            fit = _edge_step(e, ok, j, further=True)
            st, sg = fit[0], fit[1]
            if not (np.isfinite(st) and sg > 0):
                continue
            p_b, s_b, sg_b = fit[2], fit[3], fit[4]
            far = abs(p_b - j) > 2 * STEP_WINDOW  # where the window detector looked before
            if (
                sg_b > 0
                and abs(s_b) > one_count
                and abs(p_b - j) >= 4
                and (
                    (abs(s_b) > 2.0 * sigma * sg_b and _sharp(e, ok, p_b, s_b, s_d, 0.75))
                    or (far and _window_step(e, p_b, s_d, one_count))
                )
            ):
                # a sharp step (one sample's jump) 4 .. EDGE_SEARCH samples off the
                # edge, which the edge's slopes would absorb in part: a slip (a
                # delay's step spreads over the speed ramp; the mechanism's own
                # transients at motion start reach 6 sigma); the edge refitted
                e = e.copy() if e is errors_deg[name] else e
                e[p_b:] -= s_b
                odd[name].append((j, p_b, s_b))
                st, sg = _edge_step(e, ok, j)
                if not (np.isfinite(st) and sg > 0):
                    continue
            rows.append((j, dv, st, sg))
        if not rows:
            continue
        while len(rows) >= 3:
            worst, z_w, tau_w = -1, 0.0, 0.0
            for k, (_j, dv, st, sg) in enumerate(rows):
                tk, sk = _tau(rows[:k] + rows[k + 1 :])
                if not np.isfinite(tk):
                    continue
                r = st - tk * dv
                z = abs(r) / math.hypot(sg, dv * sk)
                if z > z_w and abs(r) > one_count:
                    worst, z_w, tau_w = k, z, tk
            if worst < 0 or z_w <= sigma:
                break
            j, dv, st, sg = rows[worst]
            p, size = _edge_slip(e, ok, j, tau_w * dv)
            if not (np.isfinite(size) and _sharp(e, ok, p, size, s_d)):
                # off the delay signature but no count jump: the mechanism's own
                # shape at the edge (e.g. a law with a kink at motion start), not a slip
                break
            rows.pop(worst)
            odd[name].append((j, p, size))
        fits[name] = (rows, one_count)
    # an edge slip in every error is D's
    names = [n for n in odd]
    for name in names:
        ch = ERRORS[name][0]
        for j, p, size in odd[name]:
            if any(s[0] == name and abs(s[1] - p) <= 2 for s in steps):
                continue
            partners = []
            for other in names:
                if other == name:
                    continue
                m = [q for q in odd[other] if q[0] == j and abs(q[2] - size) < 0.5 * abs(size)]
                if m:
                    partners.append((other, m[0]))
            if len(names) > 1 and len(partners) == len(names) - 1:
                owner = "d"
                targets = [(name, p, size)] + [(o, q[1], q[2]) for o, q in partners]
            else:
                owner = ch if len(names) > 1 else f"{ch} or d"
                targets = [(name, p, size)]
            steps += targets
            count = d_count if owner == "d" else encoders.channel(ch).count_deg
            size_counts = size / count * (1 if owner == "d" else -1)
            issues.append(_slip_issue(owner, p, t_s, size_counts))
            notes.append(
                f"{name}: a step of {size:+.3g} deg at sample {p}, at a rest/motion edge, "
                "that the other edges' delay signature does not explain: a slip, re-referenced"
            )
    for name, (rows, one_count) in fits.items():
        ch = ERRORS[name][0]
        tau, s_tau = _tau(rows)
        if not np.isfinite(tau):
            continue
        if abs(tau) > sigma * s_tau and abs(tau) * top > one_count:
            a, b = edges[0][0], edges[-1][0]
            consistent = True
            if len(rows) == 2:
                # one residual degree of freedom: two edges that disagree with one
                # delay may be a slip at one of them; not compensated
                r = [st - tau * dv for _, dv, st, _ in rows]
                z = max(abs(ri) / sg for ri, (_, _, _, sg) in zip(r, rows, strict=True))
                consistent = z <= sigma
            issues.append(
                Issue(
                    f"{ch} or d",
                    "delay",
                    a,
                    b,
                    len(edges),
                    float(t_s[a]),
                    float(t_s[b]),
                    None,
                    "compensated" if consistent else "reported",
                    delay_s=tau,
                )
            )
            if consistent:
                taus[name] = tau
                notes.append(
                    f"{name}: steps at the motion edges say {ch.upper()} lags D by "
                    f"{tau * 1e3:+.2f} +- {s_tau * 1e3:.2f} ms beyond the configured delay_s "
                    f"({tau * top:.2g} deg at {top:.2g} deg/s): compensated (X read at t + "
                    "tau); configure delay_s"
                )
            else:
                notes.append(
                    f"{name}: the two motion edges' steps disagree with one delay "
                    f"({tau * 1e3:+.2f} ms): a delay or a slip at an edge; not compensated"
                )
    issues.sort(key=lambda i: i.first_sample)
    return issues, notes, taus, steps


def min_samples(sample_rate_hz: float) -> int:
    """Fewest samples :func:`analyze_log` accepts at a sampling rate.

    Twice the 0.1 s velocity window of :func:`segment_motion`, plus one.

    Parameters
    ----------
    sample_rate_hz : float
        The configured logging rate (Hz).

    Returns
    -------
    int
        21 at 100 Hz, 201 at 1 kHz.
    """
    return max(2 * max(int(0.1 * sample_rate_hz), 1) + 1, 3)


#: the columns of an encoder log (docs/formats.md)
LOG_COLUMNS = ("t_s", *(f"{ch}_counts" for ch in CHANNELS))


def _check_log_columns(columns: Mapping[str, ArrayLike], encoders: EncoderSet, source: str) -> None:
    """InputError for unknown columns and for counts that are not finite integers."""
    unknown = [k for k in columns if k not in LOG_COLUMNS]
    if unknown:
        raise InputError(
            f"{source}: unknown column(s) {unknown} in an encoder log; expected t_s and "
            "a_counts, b_counts, c_counts, d_counts (the counters that were logged)"
        )
    for ch in CHANNELS:
        col = f"{ch}_counts"
        if col not in columns:
            continue
        x = np.asarray(columns[col])
        if x.dtype.kind in "iub":
            continue
        if x.dtype.kind != "f":
            raise InputError(f"{source}: {col}: expected integer counts, got dtype {x.dtype}")
        bad = ~np.isfinite(x) | (x != np.round(x)) | (np.abs(x) > 2.0**62)
        if bad.any():
            where = np.flatnonzero(bad)
            raise InputError(
                f"{source}: {col}: {where.size} value(s) not finite integer counts, at "
                f"samples {where[:10].tolist()}"
                + (f" ... {where.size - 10} more" if where.size > 10 else "")
            )


def _unconfigured(
    columns: Mapping[str, ArrayLike], encoders: EncoderSet, n: int
) -> tuple[list[Issue], list[str]]:
    """The ``unconfigured`` findings of :func:`convert_channels`, without converting."""
    issues, notes = [], []
    for ch in CHANNELS:
        col = f"{ch}_counts"
        if col in columns and getattr(encoders, ch) is None:
            issues.append(Issue(ch, "unconfigured", 0, n - 1, n, action="ignored"))
            notes.append(f"{col} is in the log but [encoders.{ch}] is not configured: ignored")
    return issues, notes


def _first_last(mask: BoolArray) -> tuple[int, int] | None:
    idx = np.flatnonzero(mask)
    return (int(idx[0]), int(idx[-1])) if idx.size else None


def reference_window(
    t_s: FloatArray, segmentation: Segmentation, valid: BoolArray, window_s: float
) -> BoolArray:
    """The samples the errors are referenced to: the first ``window_s`` of the first
    rest (the log's first pause), else the log's first ``window_s``.

    Parameters
    ----------
    t_s : ndarray, shape (n,)
        Time (s).
    segmentation : Segmentation
    valid : ndarray of bool, shape (n,)
        Good samples.
    window_s : float
        Window length (s).

    Returns
    -------
    ndarray of bool, shape (n,)
        True in the window (good samples only).
    """
    t = np.asarray(t_s, dtype=float)
    first = segmentation.segments[0] if segmentation.segments else None
    if first is not None and first.kind == "pause":
        a, b = first.first_sample, first.last_sample
    else:
        a, b = 0, t.size - 1
    win = np.zeros(t.size, dtype=bool)
    win[a : b + 1] = True
    win &= t <= t[a] + window_s + 1e-9
    return win & valid


@dataclass
class ErrorEvents(Result):
    """Outcome of :func:`error_events`: steps and glitches found in the errors.

    Attributes
    ----------
    errors_deg : dict of str -> ndarray, shape (n,)
        The errors with glitches excluded (NaN) and slips re-referenced (deg).
    issues : list of Issue
        One per event, on the channel that moved (D when every error shows it).
    corrections_deg : dict of str -> float
        Per error: the sum of the steps removed (deg).
    d_steps : list of (int, float)
        Steps attributed to D: (first sample after, size deg).
    steps : list of (str, int, float)
        Every step removed: (error, first sample after, size deg).
    """

    errors_deg: dict[str, FloatArray]
    issues: list[Issue]
    corrections_deg: dict[str, float]
    d_steps: list[tuple[int, float]]
    steps: list[tuple[str, int, float]] = field(default_factory=list)


def error_events(
    errors_deg: Mapping[str, FloatArray],
    degrees: Mapping[str, FloatArray],
    encoders: EncoderSet,
    t_s: FloatArray,
    segmentation: Segmentation | None = None,
    breaks: list[int] | None = None,
) -> ErrorEvents:
    """Steps and glitches below the channels' rate limits, from the errors
    (:func:`find_error_events`), attributed to a channel and corrected.

    An event at the same sample in every error is D's (the reference is in every
    one); in one error of several, that error's channel; in the only error, either
    (channel ``"<x> or d"``). Glitches are excluded, slips re-referenced (the
    error after the step corrected by its fitted size).

    Parameters
    ----------
    errors_deg : mapping of str -> ndarray, shape (n,)
        Separated errors (deg; NaN excluded).
    degrees : mapping of str -> ndarray, shape (n,)
        The channels (deg), for the count sizes.
    encoders : EncoderSet
    t_s : ndarray, shape (n,)
        Time (s).
    segmentation : Segmentation, optional
        Its edges between rest and motion are left to :func:`check_delays`.
    breaks : list of int, optional
        First samples after time gaps: the error moves on over missing samples,
        so no step is looked for there either.

    Returns
    -------
    ErrorEvents
    """
    edges = [sg.first_sample for sg in segmentation.segments[1:]] if segmentation else []
    edges = edges + list(breaks or [])
    found: dict[str, list[tuple[str, int, int, float]]] = {}
    d_count = encoders.d.count_deg if encoders.d is not None else 0.0
    for name, e in errors_deg.items():
        ch = ERRORS[name][0]
        floor = 0.5 * math.hypot(d_count, encoders.channel(ch).count_deg)
        found[name] = find_error_events(e, np.isfinite(e), floor, edges=edges)
    out = {k: v.copy() for k, v in errors_deg.items()}
    issues: list[Issue] = []
    corrections = dict.fromkeys(errors_deg, 0.0)
    d_steps: list[tuple[int, float]] = []
    step_log: list[tuple[str, int, float]] = []
    names = list(errors_deg)
    used: set[tuple[str, int]] = set()
    for name in names:
        ch = ERRORS[name][0]
        for kind, a, b, sz in found[name]:
            if any((name, a + k) in used for k in range(-2, 3)):
                continue
            used.add((name, a))
            # the same event in every other error (within a sample, same sign)?
            partners = []
            for other in names:
                if other == name:
                    continue
                match = [
                    ev
                    for ev in found[other]
                    if ev[0] == kind and abs(ev[1] - a) <= 1 and np.sign(ev[3]) == np.sign(sz)
                ]
                if match:
                    partners.append((other, match[0]))
            if kind == "slip" and len(names) > 1 and len(partners) < len(names) - 1:
                # a less sensitive error may not have flagged it: D's if the step is
                # there in every other error too (its local fit within half the size)
                partners = []
                for other in names:
                    if other == name:
                        continue
                    e_o = out[other]
                    st_o = _local_step(e_o, np.isfinite(e_o), a)
                    if np.isfinite(st_o) and abs(st_o - sz) < 0.5 * abs(sz):
                        partners.append((other, ("slip", a, a, st_o)))
            if kind == "glitch" and len(names) > 1 and len(partners) < len(names) - 1:
                # D's if every other error is off by about as much over those samples
                amp = _excursion(out[name], a, b)
                partners = []
                for other in names:
                    if other == name:
                        continue
                    amp_o = _excursion(out[other], a, b)
                    if np.isfinite(amp_o) and abs(amp_o - amp) < 0.5 * abs(amp):
                        partners.append((other, ("glitch", a, b, amp_o)))
            if len(names) > 1 and len(partners) == len(names) - 1:
                owner = "d"
                for other, ev in partners:
                    used.add((other, ev[1]))
                    for ev2 in found[other]:  # the partner's own detection nearby
                        if abs(ev2[1] - ev[1]) <= 2:
                            used.add((other, ev2[1]))
                targets = [(name, a, b, sz)] + [(o, ev[1], ev[2], ev[3]) for o, ev in partners]
            else:
                owner = ch if len(names) > 1 else f"{ch} or d"
                targets = [(name, a, b, sz)]
            count = d_count if owner == "d" else encoders.channel(ch).count_deg
            # D - X: a step of X shows with the opposite sign
            size_counts = sz / count if owner == "d" else -sz / count
            if kind == "rate-limit":
                for tname, *_ in targets:
                    out[tname][:] = np.nan
                issues.append(
                    Issue(owner, "rate-limit", a, b, b - a + 1, float(t_s[a]), float(t_s[b]))
                )
                continue
            if kind == "glitch":
                for tname, ta, tb, _ in targets:
                    out[tname][ta : tb + 1] = np.nan
                issues.append(
                    Issue(
                        owner, "glitch", a, b, b - a + 1, float(t_s[a]), float(t_s[b]), size_counts
                    )
                )
                continue
            steps = []
            for tname, ta, _, tsz in targets:
                ok = np.isfinite(out[tname])
                ta = _best_position(out[tname], ok, ta)
                step = _local_step(out[tname], ok, ta)
                step = tsz if not np.isfinite(step) else step
                out[tname][ta:] -= step
                corrections[tname] += step
                steps.append(step)
                step_log.append((tname, ta, step))
            if owner == "d":
                d_steps.append((a, float(np.mean(steps))))
            size_counts = (steps[0] / count) * (1 if owner == "d" else -1)
            issues.append(_slip_issue(owner, a, t_s, size_counts))
    issues.sort(key=lambda i: i.first_sample)
    return ErrorEvents(out, issues, corrections, d_steps, step_log)


# --------------------------------------------------------------------------- batches


@dataclass
class StreamSummary(Result):
    """Outcome of :func:`analyze_stream` / :meth:`EncoderStream.summary`; ``as_dict()``
    has the keys of :meth:`Analysis.as_dict`.

    Attributes
    ----------
    samples, excluded_samples : int
    issues : list of Issue
        With stream sample indices.
    errors : dict of str -> dict of str -> ErrorStatistics
        Per error, for ``up``, ``down`` and ``cycle`` (the whole cycles pooled; None
        values without a complete cycle), as :class:`ErrorSummary`.
    cycles : dict of str -> list of ErrorStatistics
        Per error, one per cycle, in order.
    notes : list of str
    segments : list of Segment
        The motion segments (stream sample indices).
    excluded_samples_by_error : dict of str -> int
        Samples left out of each error's statistics.
    reference : dict or None
        The reference window (``first_sample``, ``last_sample``, ``start_s``,
        ``end_s``) and the values subtracted (``reference_deg``).
    """

    samples: int
    excluded_samples: int
    issues: list[Issue]
    errors: dict[str, dict[str, ErrorStatistics]]
    cycles: dict[str, list[ErrorStatistics]] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    segments: list[Segment] = field(default_factory=list)
    excluded_samples_by_error: dict[str, int] = field(default_factory=dict)
    reference: dict[str, Any] | None = None

    def statistics(self) -> dict[str, ErrorSummary]:
        """Per error, the statistics as :meth:`Analysis.statistics` gives them
        (for :func:`compare_runs`).

        Returns
        -------
        dict of str -> ErrorSummary
        """
        return _Statistics(
            {
                name: ErrorSummary(k["up"], k["down"], k["cycle"], list(self.cycles.get(name, [])))
                for name, k in self.errors.items()
            }
        )

    def as_dict(self) -> dict[str, Any]:
        """The document of :meth:`Analysis.as_dict`: statistics per error (``up``,
        ``down``, ``cycle``, and ``cycles`` when there are two or more), ``samples``,
        ``excluded_samples``, ``excluded_samples_by_error``, ``issues``, ``segments``,
        ``notes`` and ``reference``."""
        out: dict[str, Any] = {}
        for name, kinds in self.errors.items():
            d = {k: v.as_dict() for k, v in kinds.items()}
            cyc = self.cycles.get(name, [])
            d["cycles"] = [c.as_dict() for c in cyc]
            if len(cyc) <= 1:
                d.pop("cycles")
            out[name] = d
        out["samples"] = self.samples
        out["excluded_samples"] = self.excluded_samples
        out["excluded_samples_by_error"] = dict(self.excluded_samples_by_error)
        out["issues"] = [i.as_dict() for i in self.issues]
        out["segments"] = [s.as_dict() for s in self.segments]
        out["notes"] = list(self.notes)
        if self.reference is not None:
            out["reference"] = jsonable(self.reference)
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


def _top_speed(t: FloatArray, d_deg: FloatArray, w: int) -> float:
    """95th-percentile speed of the reference (deg/s), as :func:`segment_motion`."""
    if t.size <= 2 * w:
        return 0.0
    v = (d_deg[2 * w :] - d_deg[: -2 * w]) / np.maximum(t[2 * w :] - t[: -2 * w], 1e-12)
    v = v[np.isfinite(v)]
    return float(np.percentile(np.abs(v[::10]), 95)) if v.size else 0.0


# --------------------------------------------------------------------------- comparison


@dataclass
class RunComparison(Result):
    """Outcome of :func:`compare_runs`: one row per run.

    Attributes
    ----------
    rows : list of dict
        ``run`` and, per error present, ``<error>_mean_deg`` (signed), ``<error>_max_deg``
        (largest absolute value), ``<error>_peak_deg`` (that extreme with its sign; whole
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


def _summarize(
    run: Analysis | StreamSummary | Mapping[str, ErrorSummary],
) -> Mapping[str, ErrorSummary]:
    """The statistics of a run: :meth:`Analysis.statistics` or the mapping itself."""
    return run.statistics() if isinstance(run, (Analysis, StreamSummary)) else run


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
            row[f"{err}_peak_deg"] = st.peak_deg
            if base is not None and err in base and base[err].cycle.mean_deg:
                b = base[err].cycle
                row[f"{err}_mean_change_pct"] = 100.0 * (st.mean_deg / b.mean_deg - 1.0)
                row[f"{err}_max_change_pct"] = 100.0 * (st.max_deg / b.max_deg - 1.0)
        rows.append(row)
    return RunComparison(rows, baseline)
