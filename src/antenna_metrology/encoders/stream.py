"""The encoder analysis of a stream in bounded memory: :class:`EncoderStream`.

A log arrives in chunks of any size (a file read with ``iter_table``, a live
feed). The processor buffers them and analyses **blocks** whose boundaries the
data decide, never the chunking: a block is analysed by the steps of
:func:`~antenna_metrology.encoders.analyze_log` once :data:`STREAM_BLOCK_S`
(600 s) of samples after its start are buffered, and is committed up to the
middle of its last complete pause (a rest with both edges and
:func:`context_samples` of margin inside the block). The next block starts
:func:`context_samples` before that pause, so it sees the whole pause (the same
rest level for the edges), the motion edge before it and every local window of
the fault screen; it starts with the screened counts of its first sample, the
stream's reference (from the first block's rest) and the error steps removed
before it carried in. Running statistics per motion segment (count, mean, sum of
squared deviations, extreme) give ``up``, ``down``, ``cycle`` and ``cycles``.

Identity with a whole-log :func:`analyze_log`: any chunk size gives the same
blocks, hence the same result (1, a prime, a chunk splitting a segment, a chunk
larger than the log); a log shorter than a block is one block, analysed exactly
as :func:`analyze_log` does. Over several blocks the per-sample errors, segments,
issues and sample counts are those of the whole log when each step's local
windows lie inside a block; the estimates over a whole log are made per block
instead (docs/encoders.md, "Streams" gives the bounds): the 95th-percentile top
speed of the motion threshold (the largest seen so far), the noise level of the
error-based detectors, a delay fitted to the motion edges, the sampling-rate and
plausibility refusals and the 2000-jump limit. With no complete pause within
``max_block_s`` a block is cut where it ends (a segment edge there can move).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from ..errors import InputError
from ..results import Result
from .analysis import (
    EDGE_SEARCH,
    FIT_WINDOW,
    ErrorStatistics,
    Issue,
    Segment,
    StreamSummary,
    _analyze,
    _top_speed,
    min_samples,
)
from .model import EncoderSet

if TYPE_CHECKING:  # pragma: no cover
    from ..config import EncodersSection

__all__ = [
    "STREAM_BLOCK_S",
    "EncoderStream",
    "StreamBatch",
    "analyze_stream",
    "context_samples",
]

#: a block is analysed once this long (s) of samples after its start is buffered
STREAM_BLOCK_S = 600.0
#: with no complete pause, a block grows (doubling) up to this (s), then is cut
STREAM_MAX_BLOCK_S = 1200.0
#: version of :meth:`EncoderStream.state`
STATE_VERSION = 1


def context_samples(sample_rate_hz: float) -> int:
    """Samples a block reaches before (and after) the pause it is cut in.

    Covers the local windows of the analysis: twice the 0.1 s velocity window
    of the segmentation and its edge refinement, the 0.5 s shortest run, the
    edge fits of :func:`~antenna_metrology.encoders.check_delays`
    (``FIT_WINDOW + EDGE_SEARCH``) and the fault screen's 64-sample pairing.

    Parameters
    ----------
    sample_rate_hz : float
        Logging rate (Hz).

    Returns
    -------
    int
        Samples (600 at 1 kHz, 256 at 100 Hz).
    """
    w = max(int(0.1 * sample_rate_hz), 1)
    return max(4 * w, int(0.5 * sample_rate_hz) + 2 * w, 2 * (FIT_WINDOW + EDGE_SEARCH), 256)


@dataclass
class StreamBatch(Result):
    """What one :meth:`EncoderStream.process` call committed.

    Attributes
    ----------
    first_sample : int
        Stream index of the first sample committed by this call.
    samples : int
        Samples committed (0 while a block is still filling).
    issues : list of Issue
        Findings in the committed samples (stream sample indices).
    segments : list of Segment
        Motion segments that ended within the committed samples.
    """

    first_sample: int
    samples: int
    issues: list[Issue] = field(default_factory=list)
    segments: list[Segment] = field(default_factory=list)


def _acc_of(x: np.ndarray) -> list[Any]:
    """[count, mean, sum of squared deviations, max |x|, signed extreme] of ``x``."""
    if x.size == 0:
        return [0, 0.0, 0.0, 0.0, None]
    n = int(x.size)
    m = float(x.sum()) / n
    # the squared deviations from the sums (one pass each, no temporary): the
    # cancellation costs eps (mean / std)^2 relative, 1e-15 for these errors
    # (not x @ x: a threaded BLAS dot costs 30x more on a shared machine)
    m2 = max(float(np.multiply(x, x).sum()) - n * m * m, 0.0)
    hi, lo = float(x.max()), float(x.min())
    if hi == -lo and hi != 0.0:  # a tie: the first extreme, as argmax(|x|)
        k = int(np.argmax(np.abs(x)))
        return [n, m, m2, abs(float(x[k])), float(x[k])]
    return [n, m, m2, hi, hi] if hi > -lo else [n, m, m2, -lo, lo]


def _acc_add(a: list[Any], b: list[Any]) -> list[Any]:
    """Two accumulators combined (Chan et al.: counts, means, M2; the extreme)."""
    if b[0] == 0:
        return list(a)
    if a[0] == 0:
        return list(b)
    n = a[0] + b[0]
    delta = b[1] - a[1]
    mean = a[1] + delta * b[0] / n
    m2 = a[2] + b[2] + delta * delta * a[0] * b[0] / n
    ext = a if a[3] >= b[3] else b
    return [n, mean, m2, ext[3], ext[4]]


def _stats(acc: list[Any] | None) -> ErrorStatistics:
    if acc is None or acc[0] == 0:
        return ErrorStatistics(None, None, None, 0)
    return ErrorStatistics(
        acc[1], float(np.sqrt(max(acc[2], 0.0) / acc[0])), acc[3], acc[0], acc[4]
    )


class EncoderStream:
    """The encoder analysis of a stream, fed chunk by chunk (bounded memory).

    ``process(chunk)`` buffers a chunk and commits every block the buffer
    completes (module docstring: blocks cut in the middle of pauses, with
    context); ``finish()`` analyses the rest; ``summary()`` gives the
    :class:`~antenna_metrology.encoders.StreamSummary` (the statistics of
    :meth:`Analysis.statistics`, its JSON the keys of ``Analysis.as_dict``).
    ``state()`` is a JSON-serialisable dict: the carried context (the stream's
    reference, the next block's first sample, its screened counts and the steps
    removed before it, the top speed) and the running statistics per motion
    segment, issues and notes; its size grows with the segments and findings,
    not with the samples. A new processor built with ``state=`` and fed the
    stream from ``state["next_sample"]`` on (the samples after it are not in the
    state: a live service replays them from its archive) gives what one
    processor over the whole stream gives.

    Parameters
    ----------
    encoders : EncoderSet
        The compiled ``[encoders]`` section.
    source : str
        Named in error messages.
    block_s : float
        Block length that triggers an analysis (s; default :data:`STREAM_BLOCK_S`).
    max_block_s : float, optional
        Longest block while looking for a pause (s; default twice ``block_s``).
    state : dict, optional
        From :meth:`state`: resume there.
    on_commit : callable, optional
        Called with ``(elevation_deg, errors_deg, segment)`` (arrays of the
        committed samples, as :class:`Analysis` holds them) for every block
        committed, e.g. a :class:`CorrectionAccumulator` fed per block.

    Raises
    ------
    InputError
        A ``state`` of another version or sampling rate.
    """

    def __init__(
        self,
        encoders: EncoderSet,
        *,
        source: str = "log",
        block_s: float = STREAM_BLOCK_S,
        max_block_s: float | None = None,
        state: Mapping[str, Any] | None = None,
        on_commit: Callable[[np.ndarray, dict[str, np.ndarray], np.ndarray], Any] | None = None,
    ) -> None:
        self.encoders = encoders
        self._on_commit = on_commit
        self.source = source
        rate = encoders.sample_rate_hz
        self._ctx = context_samples(rate)
        self._block = max(int(block_s * rate), 4 * self._ctx, min_samples(rate))
        mb = 2 * block_s if max_block_s is None else max_block_s
        self._max_block = max(int(mb * rate), self._block)
        self._parts: list[dict[str, np.ndarray]] = []
        self._buffered = 0
        self._size = self._block
        st = dict(state or {})
        if st:
            if st.get("version") != STATE_VERSION:
                raise InputError(
                    f"EncoderStream state: version {st.get('version')!r}, expected {STATE_VERSION}"
                )
            if st.get("sample_rate_hz") != rate:
                raise InputError(
                    f"EncoderStream state: sampled at {st.get('sample_rate_hz')} Hz, "
                    f"the configuration says {rate:g} Hz"
                )
        self._base: int = int(st.get("next_sample", 0))
        self._start: int = int(st.get("output_start", 0))
        self._columns: list[str] | None = st.get("columns")
        self._top: float = float(st.get("top_speed_deg_s", 0.0))
        self._reference: dict[str, float] | None = st.get("reference_deg")
        self._reference_samples: list[Any] | None = st.get("reference_samples")
        self._start_counts: dict[str, Any] | None = st.get("start_counts")
        self._offsets: dict[str, float] = dict(st.get("offsets_deg", {}))
        self._names: list[str] = list(st.get("names", []))
        self._runs: list[list[Any]] = [list(r) for r in st.get("runs", [])]
        self._issues: list[dict[str, Any]] = list(st.get("issues", []))
        self._notes: list[str] = list(st.get("notes", []))
        self._excluded: dict[str, int] = dict(st.get("excluded", {}))
        self._finished = False
        #: data time (s) of the last sample of the block committed last (None before
        #: any): a time the data decide, not the chunking (set before ``on_commit``)
        self.block_end_s: float | None = None

    @classmethod
    def from_config(
        cls, section: EncodersSection, *, state: Mapping[str, Any] | None = None, **kwargs: Any
    ) -> EncoderStream:
        """A processor from the ``[encoders]`` section.

        Parameters
        ----------
        section : EncodersSection
            The validated ``[encoders]`` configuration.
        state : dict, optional
            From :meth:`state`: resume there.
        **kwargs
            ``source``, ``block_s``, ``max_block_s``, ``on_commit`` of the constructor.

        Returns
        -------
        EncoderStream
        """
        return cls(EncoderSet.from_config(section), state=state, **kwargs)

    # ------------------------------------------------------------------ feeding

    def process(self, chunk: Mapping[str, ArrayLike]) -> StreamBatch:
        """Buffer one chunk and commit every block it completes.

        Parameters
        ----------
        chunk : mapping of str -> array_like, shape (m,)
            The next rows of the log (``t_s`` and the ``*_counts`` columns, as
            :func:`analyze_log` takes them); ``m`` may be any size, 0 included.

        Returns
        -------
        StreamBatch
            The samples, issues and segments committed by this call.

        Raises
        ------
        InputError
            A chunk without ``t_s``, with other columns than the first, or a
            block refused by :func:`analyze_log`.
        """
        if self._finished:
            raise InputError("EncoderStream: process() after finish()")
        c = {k: np.asarray(v) for k, v in chunk.items()}
        if "t_s" not in c:
            raise InputError(f"{self.source}: every chunk needs a t_s column")
        if self._columns is None:
            self._columns = list(c)
        elif set(c) != set(self._columns):
            raise InputError(
                f"{self.source}: a chunk has columns {sorted(c)}, the first {sorted(self._columns)}"
            )
        m = int(c["t_s"].shape[0])
        if m:
            self._parts.append(c)
            self._buffered += m
        return self._run(final=False)

    def finish(self) -> StreamBatch:
        """Analyse and commit the rest of the stream (its last block).

        Returns
        -------
        StreamBatch

        Raises
        ------
        InputError
            The stream is shorter than :func:`min_samples` or its last block is refused.
        """
        batch = self._run(final=True)
        self._finished = True
        return batch

    def state(self) -> dict[str, Any]:
        """The processor's state, JSON-serialisable (see the class docstring).

        Returns
        -------
        dict
            ``next_sample`` is the first stream sample to feed a processor resumed
            from it; the buffered samples after it are not included.
        """
        return {
            "version": STATE_VERSION,
            "sample_rate_hz": self.encoders.sample_rate_hz,
            "next_sample": self._base,
            "output_start": self._start,
            "columns": self._columns,
            "top_speed_deg_s": self._top,
            "reference_deg": self._reference,
            "reference_samples": self._reference_samples,
            "start_counts": self._start_counts,
            "offsets_deg": dict(self._offsets),
            "names": list(self._names),
            "runs": [list(r) for r in self._runs],
            "issues": list(self._issues),
            "notes": list(self._notes),
            "excluded": dict(self._excluded),
        }

    def buffered(self) -> tuple[int, float | None]:
        """The samples fed but not yet committed (those :meth:`state` leaves out).

        A processor resumed from :meth:`state` and fed these samples again (the last
        ``n`` fed, the first at ``t_s``), then the stream on, gives what this one gives.

        Returns
        -------
        n : int
        t_s : float or None
            Time of the first of them (None when ``n`` is 0).
        """
        if not self._buffered:
            return 0, None
        return self._buffered, float(self._parts[0]["t_s"][0])

    # ------------------------------------------------------------------ blocks

    def _buffer(self) -> dict[str, np.ndarray]:
        if len(self._parts) > 1:
            keys = self._parts[0].keys()
            self._parts = [{k: np.concatenate([p[k] for p in self._parts]) for k in keys}]
        return self._parts[0]

    def _run(self, final: bool) -> StreamBatch:
        batch = StreamBatch(self._start, 0)
        while self._buffered and (final or self._buffered >= self._size):
            end = min(self._size, self._buffered)
            whole = final and end == self._buffered
            buf = self._buffer()
            cols = {k: v[:end] for k, v in buf.items()}
            an, counts, steps = self._analyze(cols)
            cut = None if whole else self._find_cut(an, end)
            if cut is None and not whole:
                if self._size < self._max_block:
                    self._size = min(2 * self._size, self._max_block)
                    continue  # look for a pause in a longer block
                # no complete pause: cut where the block ends (an edge there may move)
                cut = (end - self._ctx, end - 2 * self._ctx)
            self.block_end_s = float(cols["t_s"][end - 1])
            self._commit(an, counts, steps, cut, end, batch)
            self._size = self._block
            if whole:
                break
        return batch

    def _analyze(self, cols):
        an, counts, steps = _analyze(
            cols,
            self.encoders,
            source=self.source,
            top_speed_deg_s=self._top or None,
            start_counts=self._start_counts,
            reference_deg=self._reference,
            offsets_deg=self._offsets,
        )
        return an, counts, steps

    def _find_cut(self, an, end: int) -> tuple[int, int] | None:
        """(cut, next block's first sample), local indices: the middle of the last
        complete pause with context on both sides, else None."""
        i0 = self._start - self._base
        ctx = self._ctx
        segs = an.segments
        for k in range(len(segs) - 2, 0, -1):
            s = segs[k]
            if s.kind != "pause":
                continue
            p0, p1 = s.first_sample, s.last_sample
            cut = (p0 + p1 + 1) // 2
            if p1 + ctx <= end and p0 - ctx > 0 and cut > i0:
                return cut, p0 - ctx
        return None

    def _commit(self, an, counts, steps, cut, end, batch: StreamBatch) -> None:
        base = self._base
        i0 = self._start - base
        if cut is None:  # the last block: everything
            i1, q = end, None
        else:
            i1, q = cut
        first_block = self._reference is None
        if first_block:
            self._reference = {k: float(v) for k, v in an.reference_deg.items()}
            rs = an.reference_samples
            if rs is not None:
                a, b = rs
                self._reference_samples = [a + base, b + base, float(an.t_s[a]), float(an.t_s[b])]
        for name in an.errors_deg:
            if name not in self._names:
                self._names.append(name)
        for note in an.notes:
            if note.startswith("no complete cycle") or note in self._notes:
                continue
            if not first_block and note.startswith("the log does not start at rest"):
                continue
            self._notes.append(note)
        # issues of the committed samples (stream indices)
        lo, hi = base + i0, base + i1
        for iss in an.issues:
            g = iss.shifted(base)
            if g.kind == "unconfigured":
                continue  # once, over the whole stream (summary)
            if g.kind == "rate-limit" and g.first_sample < hi and g.last_sample >= lo:
                a, b = max(g.first_sample, lo), min(g.last_sample, hi - 1)
                g = Issue(g.channel, g.kind, a, b, b - a + 1, g.start_s, g.end_s)
            elif not lo <= g.first_sample < hi:
                continue
            d = g.as_dict()
            self._issues.append(d)
            batch.issues.append(g)
        # statistics per motion run
        seg = an.segment[i0:i1]
        valid = an.valid[i0:i1]
        errs = {k: v[i0:i1] for k, v in an.errors_deg.items()}
        bounds = np.flatnonzero(np.diff(seg)) + 1
        starts = [0, *bounds.tolist()]
        ends = [*bounds.tolist(), seg.size]
        kinds = {1: "up", -1: "down", 0: "pause"}
        t = an.t_s
        good = dict.fromkeys(errs, 0)
        clean = True  # every committed sample valid with every error finite
        for a, b in zip(starts, ends, strict=True):
            kind = kinds[int(seg[a])]
            ga, gb = base + i0 + a, base + i0 + b - 1
            if self._runs and self._runs[-1][0] == kind and self._runs[-1][2] == ga - 1:
                run = self._runs[-1]
                run[2], run[4] = gb, float(t[i0 + b - 1])
            else:
                if self._runs:
                    r = self._runs[-1]
                    batch.segments.append(Segment(r[0], r[1], r[2], r[3], r[4]))
                run = [kind, ga, gb, float(t[i0 + a]), float(t[i0 + b - 1]), {}]
                self._runs.append(run)
            every = bool(valid[a:b].all())
            clean = clean and every
            for name, e in errs.items():
                x = e[a:b]
                if not (every and np.isfinite(x.sum())):
                    x = x[valid[a:b] & np.isfinite(x)]
                    clean = False
                good[name] += int(x.size)
                run[5][name] = _acc_add(run[5].get(name, [0, 0.0, 0.0, 0.0, None]), _acc_of(x))
        # excluded: the samples the statistics did not take (counted above)
        for name in errs:
            self._excluded[name] = self._excluded.get(name, 0) + (i1 - i0) - good[name]
        n_any = 0
        if not clean:
            union = ~valid
            for e in errs.values():
                union |= ~np.isfinite(e)
            n_any = int(union.sum())
        self._excluded["any"] = self._excluded.get("any", 0) + n_any
        batch.samples += i1 - i0
        if self._on_commit is not None:
            self._on_commit(an.elevation_deg[i0:i1], errs, seg)
        # the context of the next block
        if q is not None:
            self._start_counts = {ch: u[q].item() for ch, u in counts.items()}
            for name, j, step in steps:
                if j <= q:
                    self._offsets[name] = self._offsets.get(name, 0.0) + float(step)
            if self.encoders.d is not None and "d" in counts:
                w = max(int(0.1 * self.encoders.sample_rate_hz), 1)
                d = an.elevation_deg[:end]
                self._top = max(self._top, _top_speed(an.t_s[:end], d, w))
            buf = self._parts[0]
            self._parts = [{k: v[q:] for k, v in buf.items()}]
            self._buffered -= q
            self._base = base + q
            self._start = base + i1
        else:
            self._parts, self._buffered = [], 0
            self._base = self._start = base + i1

    # ------------------------------------------------------------------ results

    def summary(self) -> StreamSummary:
        """The statistics, issues, segments and notes so far (all, after :meth:`finish`).

        Returns
        -------
        StreamSummary
            ``as_dict()`` has the keys of ``Analysis.as_dict()``.
        """
        runs = self._runs
        cycle_runs: list[tuple[int, int]] = []
        for i, r in enumerate(runs):
            if r[0] != "up":
                continue
            for j in range(i + 1, len(runs)):
                if runs[j][0] == "down":
                    cycle_runs.append((i, j))
                    break
                if runs[j][0] == "up":
                    break

        def pooled(idx: Iterable[int], name: str) -> ErrorStatistics:
            acc = [0, 0.0, 0.0, 0.0, None]
            for k in idx:
                if name in runs[k][5]:
                    acc = _acc_add(acc, runs[k][5][name])
            return _stats(acc)

        errors: dict[str, dict[str, ErrorStatistics]] = {}
        cycles: dict[str, list[ErrorStatistics]] = {}
        in_cycle = [k for i, j in cycle_runs for k in range(i, j + 1)]
        for name in self._names:
            errors[name] = {
                "up": pooled((k for k, r in enumerate(runs) if r[0] == "up"), name),
                "down": pooled((k for k, r in enumerate(runs) if r[0] == "down"), name),
                "cycle": pooled(in_cycle, name)
                if cycle_runs
                else ErrorStatistics(None, None, None, 0),
            }
            cycles[name] = [pooled(range(i, j + 1), name) for i, j in cycle_runs]
        notes = list(self._notes)
        if not cycle_runs:
            notes.append(
                "no complete cycle (a pitch-up segment followed by a pitch-down one) in the "
                "log: the cycle statistics are null; up and down are given per direction"
            )
        n = self._start
        issues = [Issue(**d) for d in self._issues]
        for ch in "abcd":
            if f"{ch}_counts" in (self._columns or []) and getattr(self.encoders, ch) is None:
                issues.insert(0, Issue(ch, "unconfigured", 0, n - 1, n, action="ignored"))
        issues.sort(key=lambda i: i.first_sample)
        segments = [Segment(r[0], r[1], r[2], r[3], r[4]) for r in runs]
        excl = dict(self._excluded)
        any_ = excl.pop("any", 0)
        reference = None
        if self._reference_samples is not None:
            a, b, ta, tb = self._reference_samples
            reference = {
                "first_sample": a,
                "last_sample": b,
                "start_s": ta,
                "end_s": tb,
                "reference_deg": dict(self._reference or {}),
            }
        return StreamSummary(
            n,
            any_,
            issues,
            errors,
            cycles,
            notes,
            segments=segments,
            excluded_samples_by_error={k: excl.get(k, 0) for k in self._names},
            reference=reference,
        )


def analyze_stream(
    chunks: Iterable[Mapping[str, ArrayLike]],
    encoders: EncoderSet,
    *,
    source: str = "log",
    block_s: float = STREAM_BLOCK_S,
    max_block_s: float | None = None,
) -> StreamSummary:
    """Analyse a log in chunks (bounded memory): one :class:`EncoderStream` over them.

    Parameters
    ----------
    chunks : iterable of mapping
        Consecutive pieces of one log (each as ``columns`` of :func:`analyze_log`),
        e.g. from :func:`chunk_columns` or ``iter_table``.
    encoders : EncoderSet
    source : str
        Named in error messages.
    block_s, max_block_s : float
        Block lengths (s), :class:`EncoderStream`.

    Returns
    -------
    StreamSummary
        The statistics of :func:`analyze_log` on the whole log (module docstring:
        identical for any chunk size; over several blocks, what can differ).

    Raises
    ------
    InputError
        As :func:`analyze_log` for a block (the stream shorter than :func:`min_samples`,
        a bad column), or chunks with different columns.
    """
    proc = EncoderStream(encoders, source=source, block_s=block_s, max_block_s=max_block_s)
    for c in chunks:
        proc.process(c)
    proc.finish()
    return proc.summary()
