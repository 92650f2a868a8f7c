"""Time series over the monitor's store and its archive, decimated for plotting.

The live part of a stream is in the store (SQLite); every finished hour has been
rolled into the archive (Hive-partitioned Parquet, read with DuckDB). A query over
``[since_s, until_s)`` reads both and joins them in time order, so a plot over a
night does not care where the rows are.

Long ranges are **decimated into time buckets** of a width from :data:`BUCKETS_S`
(each divides an hour, so a bucket never straddles the store/archive boundary,
which is an hour boundary): the mean of every numeric column per bucket and per
identity (sensor, leg), ``n`` the rows averaged, a text column (a status) its value
when every row agrees and ``"mixed"`` otherwise. The same SQL shape in SQLite and
DuckDB (``floor(t_s / w) * w``) puts a row in the same bucket in both.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..results import Result
from .store import Store

__all__ = ["BUCKETS_S", "Series", "bucket_width_s", "query_series"]

#: bucket widths (s), each dividing 3600 (then whole hours and days)
BUCKETS_S: tuple[float, ...] = (
    0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5,
    1.0, 2.0, 5.0, 10.0, 15.0, 20.0, 30.0, 60.0, 120.0, 300.0, 600.0, 900.0, 1800.0,
    3600.0, 7200.0, 10800.0, 21600.0, 43200.0, 86400.0,
)  # fmt: skip


def bucket_width_s(span_s: float, max_points: int, since_s: float | None = None) -> float:
    """The narrowest bucket of :data:`BUCKETS_S` giving at most ``max_points`` buckets.

    Parameters
    ----------
    span_s : float
        Length of the range (s), > 0.
    max_points : int
        Buckets wanted at most, >= 1.
    since_s : float, optional
        The range's start (Unix s). The buckets are aligned to whole multiples of
        their width, so a range can touch one more bucket than ``span / width``:
        given the start, the buckets the range actually touches are counted
        (review 5: ``max_points=1`` answered 2 points).

    Returns
    -------
    float
        Width (s); a whole number of days beyond :data:`BUCKETS_S`.
    """
    k = max(int(max_points), 1)
    need = span_s / k

    def fits(w: float) -> bool:
        if since_s is None:
            return w >= need
        first = math.floor(since_s / w)
        last = math.ceil((since_s + span_s) / w) - 1  # the bucket holding the last instant
        return last - first + 1 <= k

    for w in BUCKETS_S:
        if fits(w):
            return w
    days = max(1, math.ceil(need / 86400.0))
    while not fits(86400.0 * days):
        days += 1
    return 86400.0 * days


@dataclass(frozen=True)
class Series(Result):
    """Rows (or buckets) of one stream over a range.

    Attributes
    ----------
    stream : str
    since_s, until_s : float
        The range (Unix seconds).
    every_s : float or None
        Bucket width (s); None: every row.
    columns : dict of str to ndarray
        In time order (then identity); decimated: ``n`` holds rows per bucket.
    rows : dict
        Rows read from each place: ``{"store": n, "archive": n}``.
    """

    stream: str
    since_s: float
    until_s: float
    every_s: float | None
    columns: dict[str, np.ndarray] = field(repr=False)
    rows: dict[str, int]

    def __len__(self) -> int:
        return len(self.columns.get("t_s", ()))


def _join(parts: Sequence[Mapping[str, np.ndarray]], ident: Sequence[str]) -> dict:
    parts = [p for p in parts if len(p.get("t_s", ()))]
    if not parts:
        return {}
    names = [k for k in parts[0] if all(k in p for p in parts)]
    cols = {k: np.concatenate([np.asarray(p[k]) for p in parts]) for k in names}
    keys = [cols[k].astype(str) for k in reversed(ident) if k in cols]
    order = np.lexsort([*keys, cols["t_s"]])
    return {k: v[order] for k, v in cols.items()}


def _archive_files(arch: Path, stream: str, lo: float, hi: float) -> list[tuple[float, Path, int]]:
    """``(hour start, file, rows)`` of the stream's part files whose hour meets
    ``[lo, hi)`` (rows from the Parquet footer: no data read)."""
    import pyarrow.parquet as pq

    from ..io.archive import partition_start_s

    out = []
    for f in sorted((arch / f"stream={stream}").glob("date=*/hour=*/*.parquet")):
        try:
            start = partition_start_s(f)
        except ValueError:
            continue  # not in the layout: the query itself says what is wrong
        if start + 3600.0 > lo and start < hi:
            try:
                n = pq.read_metadata(f).num_rows
            except OSError as exc:
                raise InputError(f"{f}: not a readable Parquet file ({exc})") from None
            out.append((start, f, int(n)))
    return out


def _merge_buckets(cols: dict[str, np.ndarray], ident: Sequence[str]) -> dict:
    """One bucket per (t_s, identity): buckets wider than an hour get rows from the
    archive and the store; their means are merged weighted by ``n``."""
    keys = [cols["t_s"], *(cols[k].astype(str) for k in ident if k in cols)]
    stacked = np.rec.fromarrays(keys)
    uniq, inv = np.unique(stacked, return_inverse=True)
    if uniq.size == len(cols["t_s"]):
        return cols
    n = np.asarray(cols["n"], dtype=float)
    tot = np.bincount(inv, n)
    out: dict[str, np.ndarray] = {}
    first = np.unique(inv, return_index=True)[1]
    for k, v in cols.items():
        if k == "n":
            out[k] = tot.astype(np.int64)
        elif k == "t_s" or k in ident:
            out[k] = v[first]
        elif v.dtype.kind == "f":
            w = np.where(np.isfinite(v), n, 0.0)
            num = np.bincount(inv, np.where(np.isfinite(v), v, 0.0) * w)
            den = np.bincount(inv, w)
            with np.errstate(invalid="ignore"):
                out[k] = np.where(den > 0, num / np.where(den > 0, den, 1), np.nan)
        else:  # a status: its value when every part agrees
            vals = v.astype(object)
            merged = vals[first].copy()
            for j, g in enumerate(inv):
                if vals[j] != merged[g]:
                    merged[g] = "mixed"
            out[k] = merged
    return out


def query_series(
    stream: str,
    *,
    store: Store | None,
    archive: str | Path | None,
    since_s: float,
    until_s: float,
    max_points: int = 2000,
    columns: Sequence[str] | None = None,
    match: Mapping[str, str] | None = None,
) -> Series:
    """Rows of ``stream`` over ``[since_s, until_s)`` from the store and the archive.

    Parameters
    ----------
    stream : str
        A stream of the store (:data:`..service.monitor.INPUT_STREAMS` or an output).
    store : Store or None
        The live store (read-only is enough); None: the archive only.
    archive : str or Path or None
        The archive folder; None or missing: the store only.
    since_s, until_s : float
        Unix seconds, ``since_s < until_s``.
    max_points : int
        Rows returned at most per identity (sensor): beyond, the range is decimated
        into buckets of :func:`bucket_width_s`.
    columns : sequence of str, optional
        Columns to return (``t_s`` and identity columns always); None: all.
    match : mapping, optional
        Identity columns' values to keep (``{"leg": "leg1"}``).

    Returns
    -------
    Series

    Raises
    ------
    InputError
        An unknown stream or column, a range that is not finite and increasing.
    """
    from ..io.archive import IDENTITY_COLUMNS, query_archive

    if not (math.isfinite(since_s) and math.isfinite(until_s) and since_s < until_s):
        raise InputError(f"expected finite since < until (Unix s), got {since_s} .. {until_s}")
    if not 1 <= int(max_points) <= 100_000:
        raise InputError(f"max_points: expected 1 .. 100000, got {max_points}")
    schema = store.streams.get(stream) if store is not None else None
    if schema is None:
        from ..io.formats import SCHEMAS

        schema = SCHEMAS.get(stream)
    if schema is None or (store is not None and stream not in store.streams):
        known = sorted(store.streams) if store is not None else []
        raise InputError(f"unknown stream {stream!r}; expected one of {known}")
    names = [c.name for c in schema.columns]
    ident = [c for c in names if c in IDENTITY_COLUMNS]
    if columns is not None:
        bad = [c for c in columns if c not in names]
        if bad:
            raise InputError(f"{stream}: no column {bad[0]!r}; expected some of {names}")
    arch = Path(archive) if archive is not None and Path(archive).is_dir() else None
    if match:
        bad = [k for k in match if k not in ident]
        if bad:
            raise InputError(f"{stream}: cannot match on {bad[0]!r}; identity columns: {ident}")
    # the range cut to where there are rows (the store's t_s index, the archive's hour
    # partitions): the bucket width follows the data, not an open-ended request
    files = _archive_files(arch, stream, since_s, until_s) if arch is not None else []
    lo_d, hi_d = math.inf, -math.inf
    if store is not None:
        a, b = store.time_range(stream)
        if a is not None:
            lo_d, hi_d = min(lo_d, a), max(hi_d, b)
    if files:
        starts = [s for s, _, _ in files]
        lo_d, hi_d = min(lo_d, min(starts)), max(hi_d, max(starts) + 3600.0)
    lo, hi = max(since_s, lo_d), min(until_s, math.nextafter(hi_d, math.inf))
    if not lo < hi:  # no rows in the range
        return Series(stream, float(since_s), float(until_s), None, {}, {"store": 0, "archive": 0})
    # how many rows: the store by its t_s index, the archive by its files' footers (a
    # part file straddling the range counts whole: decimating a little early is safe)
    n_store = store.count_range(stream, since_s=lo, until_s=hi, match=match) if store else 0
    n_arch = sum(n for _, _, n in files)
    groups = 1
    if ident and store is not None and n_store:
        groups = max(1, len(store.distinct(stream, ident, match=match)))
    limit = int(max_points) * groups
    decimate = n_store + n_arch > limit
    every = bucket_width_s(hi - lo, max_points, since_s=lo) if decimate else None
    since_s, until_s = lo, hi
    parts, rows = [], {"store": 0, "archive": 0}
    if arch is not None:
        if every is not None:
            got = query_archive(
                arch,
                stream,
                since=since_s,
                until=until_s,
                every_s=every,
                match=dict(match or {}),
                columns=None if columns is None else list(columns),
            ).columns
            rows["archive"] = int(np.sum(got.get("n", 0))) if len(got.get("t_s", ())) else 0
        else:
            got = query_archive(
                arch, stream, since=since_s, until=until_s, match=dict(match or {})
            ).columns
            rows["archive"] = len(got.get("t_s", ()))
        parts.append(got)
    if store is not None:
        if every is not None:
            got = store.aggregate(
                stream, every, since_s=since_s, until_s=until_s, match=match, columns=columns
            )
            rows["store"] = int(np.sum(got["n"])) if len(got["t_s"]) else 0
        else:
            got = store.read(stream, since_s=since_s, until_s=until_s)
            for k, v in (match or {}).items():
                if k in got:
                    sel = got[k] == v
                    got = {c: a[sel] for c, a in got.items()}
            rows["store"] = len(got.get("t_s", ()))
        parts.append(got)
    cols = _join(parts, ident)
    if every is not None and cols:
        cols = _merge_buckets(cols, ident)
    if columns is not None and cols:
        keep = ["t_s", *ident, *(["n"] if every is not None else []), *columns]
        cols = {k: cols[k] for k in dict.fromkeys(keep) if k in cols}
    return Series(stream, float(since_s), float(until_s), every, cols, rows)
