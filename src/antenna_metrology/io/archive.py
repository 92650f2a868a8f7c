"""The archive: one Hive-partitioned Parquet dataset per stream, queried with DuckDB.

Layout (docs/formats.md, "Archive")::

    ARCHIVE/stream=<kind>/date=YYYY-MM-DD/hour=HH/part-<first t_s>-<id>.parquet

``<kind>`` is a data format of :mod:`.formats` with a time column (spots, poses,
wavelengths, temperatures, encoders, actuators, strains, elevations, legs, the
monitor's outputs); each part file
is a valid table of that format, written atomically, so ``antmet data check``
reads any of them. **In the archive ``t_s`` is absolute: seconds since
1970-01-01 UTC** (a file whose times start at its own zero is imported with its
epoch, ``--epoch``), and the date and hour of the partition are those of its
rows' ``t_s`` in UTC. Nothing is ever rewritten: an import adds part files.

Queries (:func:`query_archive`) read only the partitions the time range touches
(DuckDB prunes on ``date`` and ``hour``), return the rows in time order, and can
decimate a long range into time buckets (mean of every numeric column per
bucket and per sensor, with the number of rows).
"""

from __future__ import annotations

import datetime as _dt
import math
import re
import uuid
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from .formats import SCHEMAS
from .tables import Table, TableSchema, read_table, write_table

__all__ = [
    "STREAMS",
    "ArchiveQuery",
    "import_table",
    "parse_time",
    "partition_start_s",
    "query_archive",
    "write_part",
]

#: Archivable streams: the formats with a time column.
STREAMS: tuple[str, ...] = tuple(
    k for k, s in SCHEMAS.items() if any(c.name == "t_s" for c in s.columns)
)
#: Just after the last second of the calendar Python knows (9999-12-31 23:59:59 UTC).
_LATEST_S = 253_402_300_800.0
#: Earliest time accepted (2000-01-01 UTC): a log whose times start at 0 is relative.
_EARLIEST_S = 946_684_800.0
#: Columns that name what a row is about (a bucket is per value of these).
IDENTITY_COLUMNS = ("sensor", "detector", "beam", "leg")
_IDENTITY = IDENTITY_COLUMNS


def _schema(stream: str) -> TableSchema:
    if stream not in STREAMS:
        raise InputError(f"unknown stream {stream!r}; expected one of {list(STREAMS)}")
    return SCHEMAS[stream]


def parse_time(text: str | float, what: str = "time") -> float:
    """A time as seconds since 1970-01-01 UTC.

    Parameters
    ----------
    text : str or float
        Unix seconds (``1765573200``), or ISO 8601 (``2026-12-12T21:00:00Z``,
        ``2026-12-12 21:00``; without a zone: UTC).
    what : str
        Named in the error message (``--since``).

    Returns
    -------
    float

    Raises
    ------
    InputError
        Neither form, or not finite.
    """
    if isinstance(text, int | float) and not isinstance(text, bool):
        value = float(text)
    else:
        s = str(text).strip()
        if re.fullmatch(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?", s):
            value = float(s)
        else:
            try:
                t = _dt.datetime.fromisoformat(s.replace("Z", "+00:00"))
            except ValueError:
                raise InputError(
                    f"{what}: expected Unix seconds or an ISO 8601 time "
                    f"(2026-12-12T21:00:00Z), got {text!r}"
                ) from None
            if t.tzinfo is None:
                t = t.replace(tzinfo=_dt.UTC)
            value = t.timestamp()
    if not math.isfinite(value):
        raise InputError(f"{what}: expected a finite time, got {text!r}")
    return value


def _iso(t: float) -> str:
    return _dt.datetime.fromtimestamp(t, _dt.UTC).isoformat().replace("+00:00", "Z")


def import_table(
    archive: str | Path, stream: str, table: Table, *, epoch_s: float = 0.0
) -> list[Path]:
    """Add a validated table to the archive, split into its UTC date/hour partitions.

    Parameters
    ----------
    archive : str or Path
        The archive's folder (created if needed).
    stream : str
        One of :data:`STREAMS`; the table's format.
    table : Table
        As read by :func:`.tables.read_table` with that stream's schema.
    epoch_s : float
        Unix time of the table's ``t_s = 0`` (0: its times are Unix seconds already).

    Returns
    -------
    list of Path
        The part files written, one per partition touched.

    Raises
    ------
    InputError
        An unknown stream, a table of another format, or a time outside
        1970-2200 (a relative time imported without its epoch).
    """
    schema = _schema(stream)
    if table.schema is not schema:
        raise InputError(
            f"{table.source}: a {table.schema.name} table cannot go to stream {stream!r}"
        )
    if not math.isfinite(epoch_s):
        raise InputError(f"epoch: expected a finite time, got {epoch_s}")
    n = len(table)
    if n == 0:
        return []
    t = np.asarray(table["t_s"], dtype=float) + float(epoch_s)
    lo, hi = float(t.min()), float(t.max())
    if lo < _EARLIEST_S or hi > 7.3e9:  # 2000 .. 2200
        raise InputError(
            f"{table.source}: t_s from {lo:.6g} to {hi:.6g} s is not a Unix time of this "
            "century (2000-2200); give the epoch of its t_s = 0 (--epoch 2026-12-12T21:00:00Z)"
        )
    order = np.argsort(t, kind="stable")  # each part in time order
    cols: dict[str, Any] = {k: np.asarray(v)[order] for k, v in table.columns.items()}
    cols["t_s"] = t[order]
    return write_part(archive, stream, schema, cols, tag=uuid.uuid4().hex[:8])


def write_part(
    archive: str | Path,
    stream: str,
    schema: TableSchema,
    columns: dict[str, Any],
    *,
    tag: str,
) -> list[Path]:
    """Write rows with absolute ``t_s`` into their hour partitions, under names made of ``tag``.

    The live store's roll-over (:meth:`antenna_metrology.service.store.Store.roll_over`):
    the same rows and tag give the same file names, so writing them twice (a
    roll-over interrupted before it deleted its rows) replaces rather than
    duplicates them.

    Parameters
    ----------
    archive : str or Path
    stream : str
        The partition's ``stream=`` name.
    schema : TableSchema
        The rows' format.
    columns : dict of str -> array_like
        Equal-length columns including ``t_s`` (Unix seconds).
    tag : str
        Names the part files: ``part-<first t_s>-<tag>.parquet``.

    Returns
    -------
    list of Path
        One part file per hour touched.
    """
    if not re.fullmatch(r"[A-Za-z0-9_.-]+", tag):
        raise InputError(f"archive part tag: letters, digits, _.- only, got {tag!r}")
    t = np.asarray(columns["t_s"], dtype=float)
    if t.size == 0:
        return []
    hour = np.floor(t / 3600.0).astype(np.int64)
    out = []
    for h in np.unique(hour):
        rows = np.flatnonzero(hour == h)  # in the given order
        start = _dt.datetime.fromtimestamp(int(h) * 3600, _dt.UTC)
        folder = Path(archive) / f"stream={stream}" / f"date={start:%Y-%m-%d}" / f"hour={start:%H}"
        cols = {k: np.asarray(v)[rows] for k, v in columns.items()}
        name = f"part-{t[rows].min():.6f}-{tag}.parquet"
        out.append(write_table(folder / name, schema, cols))
    return out


def import_files(
    archive: str | Path, stream: str, files: Iterable[str | Path], *, epoch_s: float = 0.0
) -> list[Path]:
    """Read each file with the stream's format and import it (:func:`import_table`).

    Parameters
    ----------
    archive : str or Path
    stream : str
    files : iterable of str or Path
        CSV or Parquet files of that format.
    epoch_s : float
        Unix time of the files' ``t_s = 0``.

    Returns
    -------
    list of Path
        Every part file written.
    """
    import hashlib

    schema = _schema(stream)
    files = [Path(f) for f in files]
    # read and check every file first: a bad one imports nothing (no half-done import)
    tables = [read_table(f, schema) for f in files]
    manifest = Path(archive) / f"stream={stream}" / "_imported.txt"
    seen = set(manifest.read_text(encoding="utf-8").split()) if manifest.exists() else set()
    digests = [hashlib.sha256(f.read_bytes()).hexdigest() for f in files]
    for f, d in zip(files, digests, strict=True):
        if d in seen:
            raise InputError(
                f"{f}: already imported into {archive} (same content): importing it again "
                "would duplicate its rows"
            )
    if len(set(digests)) != len(digests):
        raise InputError("the same file content is given twice: its rows would be duplicated")
    written: list[Path] = []
    for t, d in zip(tables, digests, strict=True):
        written += import_table(archive, stream, t, epoch_s=epoch_s)
        with open(manifest, "a", encoding="utf-8") as fh:  # after its parts are on disk
            fh.write(d + "\n")
    return written


@dataclass
class ArchiveQuery:
    """The rows of one stream over a time range, or their time buckets.

    Attributes
    ----------
    stream : str
    columns : dict of str to ndarray
        In time order. Decimated: ``t_s`` is the bucket's start, numeric columns
        the bucket means, ``n`` the rows averaged, identity columns (sensor,
        detector, beam, leg) kept, other text columns (a status) their value when
        every row of the bucket agrees and ``"mixed"`` otherwise.
    since_s, until_s : float or None
        The range asked (Unix seconds; None: open).
    every_s : float or None
        The bucket width (None: every row).
    files : int
        Part files of the stream (DuckDB reads only those of the partitions the
        range touches).
    """

    stream: str
    columns: dict[str, np.ndarray]
    since_s: float | None
    until_s: float | None
    every_s: float | None
    files: int

    def __len__(self) -> int:
        return len(self.columns.get("t_s", ()))

    def as_dict(self, max_rows: int = 20) -> dict[str, Any]:
        """Summary for JSON: the range, the row count and the first rows.

        Parameters
        ----------
        max_rows : int
            Rows listed at most.

        Returns
        -------
        dict
        """
        from ..results import jsonable

        n = len(self)
        return {
            "stream": self.stream,
            "since": None if self.since_s is None else _iso(self.since_s),
            "until": None if self.until_s is None else _iso(self.until_s),
            "every_s": self.every_s,
            "files": self.files,
            "rows": n,
            "columns": list(self.columns),
            "first_rows": [
                {k: jsonable(v[i]) for k, v in self.columns.items()}
                for i in range(min(n, max_rows))
            ],
        }


def partition_start_s(part: Path) -> float:
    """Unix time of the start of the hour partition holding a part file.

    Parameters
    ----------
    part : Path
        ``.../stream=S/date=YYYY-MM-DD/hour=HH/part-....parquet``.

    Returns
    -------
    float

    Raises
    ------
    ValueError
        A path not in the layout.
    """
    day = part.parent.parent.name.removeprefix("date=")
    hour = int(part.parent.name.removeprefix("hour="))
    return _dt.datetime.fromisoformat(day).replace(hour=hour, tzinfo=_dt.UTC).timestamp()


def _hour_overlaps(f: Path, lo: float | None, hi: float | None) -> bool:
    """Whether the hour partition holding part file ``f`` overlaps ``[lo, hi)``."""
    try:
        start = partition_start_s(f)
    except ValueError:
        return True  # not in the layout: let the query say what is wrong with it
    return (lo is None or start + 3600.0 > lo) and (hi is None or start < hi)


def query_archive(
    archive: str | Path,
    stream: str,
    *,
    since: str | float | None = None,
    until: str | float | None = None,
    every_s: float | None = None,
    match: dict[str, str] | None = None,
    columns: list[str] | None = None,
) -> ArchiveQuery:
    """Read one stream of the archive over ``[since, until)``, optionally decimated.

    Parameters
    ----------
    archive : str or Path
    stream : str
        One of :data:`STREAMS`.
    since, until : str or float, optional
        Unix seconds or ISO 8601 (:func:`parse_time`); None: open.
    every_s : float, optional
        Time-bucket width (s): one row per bucket and identity (sensor...) with the
        mean of each numeric column and the count ``n``.
    match : dict of str to str, optional
        Only rows whose identity columns have these values (``{"leg": "leg1"}``).
    columns : list of str, optional
        Only these columns (with ``t_s`` and the identity columns); None: all.

    Returns
    -------
    ArchiveQuery

    Raises
    ------
    InputError
        An unknown stream, no such archive, ``since >= until``, a bucket that is not
        a positive finite width.
    """
    schema = _schema(stream)
    root = Path(archive) / f"stream={stream}"
    if not Path(archive).is_dir():
        raise InputError(f"{archive}: no such archive folder")
    lo = None if since is None else parse_time(since, "since")
    hi = None if until is None else parse_time(until, "until")
    if lo is not None and hi is not None and not lo < hi:
        raise InputError(f"since ({_iso(lo)}) must be before until ({_iso(hi)})")
    if every_s is not None and not (math.isfinite(every_s) and every_s > 0):
        raise InputError(f"every: expected a positive finite bucket width (s), got {every_s}")
    every = sorted(root.glob("date=*/hour=*/*.parquet"))
    # only the partitions the range touches are opened (a damaged part elsewhere does not
    # matter, and DuckDB reads no file it does not need)
    files = [f for f in every if _hour_overlaps(f, lo, hi)]
    names = [c.name for c in schema.columns]
    if not files:
        return ArchiveQuery(stream, {k: np.empty(0) for k in names}, lo, hi, every_s, 0)
    try:
        import duckdb
    except ImportError:  # pragma: no cover - depends on the environment
        raise InputError(
            "archive queries need DuckDB: pip install 'antenna-metrology[archive]'"
        ) from None

    where, params = [], []
    # partition pruning first (date and hour are path columns), then the rows; a bound
    # outside the calendar (before 1970, after 9999) prunes nothing
    if lo is not None and 0.0 <= lo < _LATEST_S:
        where.append("(date > ? OR (date = ? AND hour >= ?))")
        d = _dt.datetime.fromtimestamp(lo, _dt.UTC)
        params += [f"{d:%Y-%m-%d}", f"{d:%Y-%m-%d}", d.hour]
    if lo is not None:
        where.append("t_s >= ?")
        params.append(lo)
    if hi is not None and 0.0 <= hi < _LATEST_S:
        where.append("(date < ? OR (date = ? AND hour <= ?))")
        d = _dt.datetime.fromtimestamp(hi, _dt.UTC)
        params += [f"{d:%Y-%m-%d}", f"{d:%Y-%m-%d}", d.hour]
    if hi is not None:
        where.append("t_s < ?")
        params.append(hi)
    for k, v in (match or {}).items():
        if k not in _IDENTITY or schema.column(k) is None:
            idents = [c for c in _IDENTITY if schema.column(c) is not None]
            raise InputError(
                f"match: {k!r} is not an identity column of {stream}; expected {idents}"
            )
        where.append(f'"{k}" = ?')
        params.append(str(v))
    cond = " AND ".join(where) or "TRUE"
    listed = ", ".join("'" + f.as_posix().replace("'", "''") + "'" for f in files)
    src = (
        f"read_parquet([{listed}], hive_partitioning = true, "
        "hive_types = {'date': VARCHAR, 'hour': INTEGER}, union_by_name = true)"
    )
    con = duckdb.connect()
    try:
        described = con.execute(f"DESCRIBE SELECT * FROM {src}").fetchall()
    except duckdb.Error as exc:
        raise InputError(f"{archive}: stream {stream}: {str(exc).splitlines()[0]}") from None
    present = [r[0] for r in described if r[0] not in ("stream", "date", "hour")]
    if columns is not None:  # fewer columns read: DuckDB skips the others' pages
        present = [c for c in present if c == "t_s" or c in _IDENTITY or c in columns]
    if every_s is None:
        cols = ", ".join(f'"{c}"' for c in present)
        ident = [c for c in present if c in _IDENTITY]
        order = ", ".join(["t_s", *[f'"{c}"' for c in ident]])
        sql = f"SELECT {cols} FROM {src} WHERE {cond} ORDER BY {order}"
    else:
        numeric = [
            c
            for c in present
            if c != "t_s" and (schema.column(c) is not None and schema.column(c).kind != "str")
        ]
        ident = [c for c in present if c in _IDENTITY]
        text = [c for c in present if c not in ident and c not in numeric and c != "t_s"]
        bucket = f"floor(t_s / {float(every_s)!r}) * {float(every_s)!r}"
        sel = ", ".join(
            [f"{bucket} AS t_s", *[f'"{c}"' for c in ident]]
            + [f'avg("{c}") AS "{c}"' for c in numeric]
            + [
                f'CASE WHEN min("{c}") = max("{c}") THEN min("{c}") ELSE \'mixed\' END AS "{c}"'
                for c in text
            ]
            + ["count(*) AS n"]
        )
        group = ", ".join(["1", *[str(i + 2) for i in range(len(ident))]])
        sql = f"SELECT {sel} FROM {src} WHERE {cond} GROUP BY {group} ORDER BY {group}"
    try:
        rel = con.sql(sql, params=params)
        # DuckDB 2 calls it to_arrow_table; 1.x arrow()
        tab = (getattr(rel, "to_arrow_table", None) or rel.arrow)()
    except duckdb.Error as exc:  # a damaged part file: say which, not a traceback
        raise InputError(f"{archive}: stream {stream}: {str(exc).splitlines()[0]}") from None
    out = {}
    for name in tab.column_names:
        a = tab.column(name).to_numpy()
        if a.dtype == object:
            a = a.astype(object)
        out[name] = a
    return ArchiveQuery(stream, out, lo, hi, every_s, len(files))
