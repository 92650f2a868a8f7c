"""The monitor's live store: one SQLite file in WAL mode, append-only, batched transactions.

Layout (docs/monitor.md, "Store"): one table per stream, named as the stream,
with the stream's columns (:mod:`antenna_metrology.io.formats`) plus

* ``source`` (TEXT): who sent the row (``twin``, a TCP client's ``hello`` name,
  ``replay``; a chain's name for derived outputs),
* ``seq`` (INTEGER): the sender's sequence number, unique per source in a stream,
* ``arrived_s`` (REAL): Unix time the service received it;

and four bookkeeping tables: ``events`` (faults, commands, starts and stops),
``state`` (each processor's latest :meth:`state`, JSON, written in the same
transaction as the outputs it produced, and the monitor's latest published
``snapshot``), ``commands`` (operator commands posted by another process, the
TANGO device or the HTTP API, and the monitor's answers), ``rolled`` (per stream
and source, the largest ``seq`` moved to the archive, so that a reading re-sent
after its hour was archived is still known). The store is the bus between the
monitor and the processes that publish its results: they open it read-only
(WAL lets readers run beside the writer) and post commands.

Every :meth:`Store.append` is one transaction (``BEGIN IMMEDIATE`` ..
``COMMIT``): readings, outputs, state and events of one batch appear together or
not at all, so after a crash the store holds exactly the batches whose commit
returned (``synchronous=NORMAL`` in WAL mode: a power cut may lose the last
transactions, never corrupt the file; a process crash loses nothing committed).
SQLite stores NaN as NULL; it reads back as NaN (only nullable columns hold it).

:meth:`Store.roll_over` moves whole past hours into the archive layout
(:mod:`antenna_metrology.io.archive`), with part files named by the rows they
hold, so a roll-over interrupted between writing and deleting writes the same
files again rather than duplicating rows.
"""

from __future__ import annotations

import json
import logging
import math
import sqlite3
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..io.tables import TableSchema

__all__ = ["Store", "StoreError"]

log = logging.getLogger(__name__)

_SQL_TYPE = {"int": "INTEGER", "float": "REAL", "str": "TEXT"}
_META = ("source", "seq", "arrived_s")


class StoreError(InputError):
    """A store that cannot be opened or used (not SQLite, damaged, another layout).

    A roll-over that failed for some streams sets ``moved``: what the others moved.
    """

    moved: dict[str, int]


#: no rowid is larger (SQLite's rowids are signed 64-bit)
_MAX_ROWID = 2**63 - 1


def _ident(name: str) -> str:
    if not name.replace("_", "").isalnum():
        raise StoreError(f"not a valid table or column name: {name!r}")
    return f'"{name}"'


class Store:
    """The live store (SQLite, WAL, ``synchronous=NORMAL``).

    Parameters
    ----------
    path : str or Path
        The store file (created with its folder when missing).
    streams : mapping of str to TableSchema
        Every stream the store holds (inputs and outputs), by table name.
    readonly : bool
        Open for queries only (``export``, the HTTP API): no table is created.

    Raises
    ------
    StoreError
        A file that is not an SQLite database, or is damaged.
    """

    def __init__(
        self, path: str | Path, streams: Mapping[str, TableSchema], *, readonly: bool = False
    ):
        self.path = Path(path)
        self.streams = dict(streams)
        self.readonly = readonly
        self._ck_thread: threading.Thread | None = None
        self._ck_stop = threading.Event()
        self._committed = threading.Event()
        self.checkpoints = 0
        try:
            if readonly:
                if not self.path.exists():
                    raise StoreError(f"{self.path}: no such store")
                uri = f"file:{self.path.as_posix()}?mode=ro"
                self._con = sqlite3.connect(uri, uri=True, check_same_thread=False)
            else:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                self._con = sqlite3.connect(
                    self.path, isolation_level=None, check_same_thread=False
                )
                self._con.execute("PRAGMA journal_mode=WAL")
                self._con.execute("PRAGMA synchronous=NORMAL")
            self._con.execute("PRAGMA busy_timeout=5000")
            # a file that is not SQLite, or a damaged one, fails here rather than in a query
            self._con.execute("SELECT count(*) FROM sqlite_master").fetchone()
            if not readonly:
                self._create()
            else:
                # read-only readers (export, dashboard, TANGO) need the monitor's own tables:
                # an empty file or another SQLite database is refused here, not as 500s
                have = {
                    r[0]
                    for r in self._con.execute("SELECT name FROM sqlite_master WHERE type='table'")
                }
                missing = sorted({"state", "events", "commands"} - have)
                if missing:
                    raise StoreError(
                        f"{self.path}: not a monitor store (no {', '.join(missing)} table"
                        f"{'s' if len(missing) > 1 else ''}; antmet monitor --store writes one)"
                    )
            self._columns = {s: self._table_columns(s) for s in self.streams}
        except sqlite3.DatabaseError as exc:
            raise StoreError(f"{self.path}: not a usable store ({exc})") from None
        except OSError as exc:
            raise StoreError(f"{self.path}: cannot open ({exc.strerror or exc})") from None

    # ------------------------------------------------------------------ layout

    def _create(self) -> None:
        c = self._con
        c.execute("BEGIN IMMEDIATE")
        for name, schema in self.streams.items():
            cols = [
                f"{_ident(m)} {t}" for m, t in zip(_META, ("TEXT", "INTEGER", "REAL"), strict=True)
            ]
            cols += [f"{_ident(col.name)} {_SQL_TYPE[col.kind]}" for col in schema.columns]
            c.execute(f"CREATE TABLE IF NOT EXISTS {_ident(name)} ({', '.join(cols)})")
            c.execute(
                f"CREATE UNIQUE INDEX IF NOT EXISTS {_ident(name + '_seq')} "
                f"ON {_ident(name)} (source, seq)"
            )
            c.execute(f"CREATE INDEX IF NOT EXISTS {_ident(name + '_t')} ON {_ident(name)} (t_s)")
        c.execute(
            "CREATE TABLE IF NOT EXISTS events (t_s REAL, kind TEXT, source TEXT, detail TEXT)"
        )
        c.execute("CREATE TABLE IF NOT EXISTS state (name TEXT PRIMARY KEY, t_s REAL, value TEXT)")
        c.execute(
            "CREATE TABLE IF NOT EXISTS commands (id INTEGER PRIMARY KEY AUTOINCREMENT, "
            "t_s REAL, name TEXT, args TEXT, origin TEXT, done_s REAL, answer TEXT)"
        )
        c.execute(
            "CREATE TABLE IF NOT EXISTS rolled "
            "(stream TEXT, source TEXT, seq INTEGER, PRIMARY KEY (stream, source))"
        )
        # the roll-over's journal: a chunk written to the archive whose rows are being
        # deleted, slice by slice (a restart finishes the deletion, writes no file again)
        c.execute(
            "CREATE TABLE IF NOT EXISTS rolling "
            "(stream TEXT PRIMARY KEY, lo INTEGER, hi INTEGER, before_s REAL)"
        )
        c.execute("COMMIT")

    def _table_columns(self, name: str) -> list[str]:
        rows = self._con.execute(f"PRAGMA table_info({_ident(name)})").fetchall()
        present = [r[1] for r in rows]
        if not present:
            return []
        want = list(_META) + [col.name for col in self.streams[name].columns]
        missing = [w for w in want if w not in present]
        if missing:
            raise StoreError(
                f"{self.path}: table {name!r} lacks columns {missing}: a store of another "
                "version; export it and start a new one"
            )
        return want

    # ------------------------------------------------------------------ writing

    def append(
        self,
        rows: Mapping[str, Mapping[str, Any]],
        *,
        state: Mapping[str, Any] | None = None,
        events: Iterable[tuple[float, str, str, Any]] = (),
        after_insert: Callable[[dict[str, int]], Mapping[str, Any]] | None = None,
    ) -> int:
        """Append one batch in one transaction.

        Parameters
        ----------
        rows : mapping of stream -> columns
            Each stream's new rows: ``source``, ``seq``, ``arrived_s`` and the
            stream's columns, as equal-length 1-D arrays (or lists).
        state : mapping of str -> JSON-serialisable, optional
            Processor states to store (replacing the previous ones) with the rows.
        events : iterable of (t_s, kind, source, detail)
            ``detail`` is JSON-serialisable.
        after_insert : callable, optional
            Called inside the transaction once the rows are in, with the largest
            ``rowid`` of every stream written (``{stream: rowid}``); the states it
            returns are stored in the same transaction (the monitor's replay log:
            which rows each batch holds).

        Returns
        -------
        int
            Rows written.

        Raises
        ------
        StoreError
            An unknown stream or missing columns (nothing is written).
        sqlite3.IntegrityError
            A (source, seq) already stored: the caller checks sequence numbers
            before (:meth:`find`), so this is a bug, and nothing is written.
        """
        if self.readonly:
            raise StoreError(f"{self.path}: opened read-only")
        prepared = []
        for stream, cols in rows.items():
            if stream not in self.streams:
                raise StoreError(f"unknown stream {stream!r}; expected one of {list(self.streams)}")
            names = self._columns[stream]
            schema = self.streams[stream]
            optional = {c.name for c in schema.columns if not c.required}
            missing = [n for n in names if n not in cols and n not in optional]
            if missing:
                raise StoreError(f"stream {stream!r}: missing columns {missing}")
            n = len(cols["seq"])
            if n == 0:
                continue
            data = [_sql_values(cols[name]) if name in cols else [None] * n for name in names]
            prepared.append((stream, names, list(zip(*data, strict=True))))
        events = list(events)
        written = 0
        c = self._con
        c.execute("BEGIN IMMEDIATE")
        try:
            for stream, names, values in prepared:
                marks = ", ".join("?" * len(names))
                c.executemany(
                    f"INSERT INTO {_ident(stream)} ({', '.join(map(_ident, names))}) "
                    f"VALUES ({marks})",
                    values,
                )
                written += len(values)
            if after_insert is not None:
                last = {
                    stream: int(c.execute(f"SELECT max(rowid) FROM {_ident(stream)}").fetchone()[0])
                    for stream, _, _ in prepared
                }
                state = {**(state or {}), **after_insert(last)}
            if state:
                now = time.time()
                c.executemany(
                    "INSERT INTO state (name, t_s, value) VALUES (?, ?, ?) "
                    "ON CONFLICT(name) DO UPDATE SET t_s = excluded.t_s, value = excluded.value",
                    [(k, now, json.dumps(v, allow_nan=False)) for k, v in state.items()],
                )
            if events:
                c.executemany(
                    "INSERT INTO events (t_s, kind, source, detail) VALUES (?, ?, ?, ?)",
                    [(float(t), k, s, json.dumps(d, default=str)) for t, k, s, d in events],
                )
            c.execute("COMMIT")
        except BaseException:
            c.execute("ROLLBACK")
            raise
        self._committed.set()
        return written

    # ------------------------------------------------------------------ checkpoints

    def checkpoint_in_background(self, interval_s: float = 0.25) -> None:
        """Move the WAL's checkpoints off the writer: a thread of its own runs them.

        SQLite's automatic checkpoint runs inside the commit that fills the WAL to
        1000 pages (every 0.5-1 s at the monitor's 8 MB/s of pages) and took 50-300
        ms there, with its fsync: a batch's latency. With this, the writer
        connection does not checkpoint (``wal_autocheckpoint=0``); a thread with its
        own connection runs a ``PASSIVE`` checkpoint (it never blocks the writer)
        right after a commit, every ``interval_s``, while the writer is between two
        batches, so the next transaction finds the WAL copied back and starts it
        again from its beginning (the file stays a few MB). Should the WAL still
        grow beyond 100 000 pages (the writer never idle), one ``RESTART``
        checkpoint waits for it. Durability is unchanged: the checkpoint only
        copies committed pages. :meth:`close` (or :meth:`stop_checkpoints`) stops it.

        Parameters
        ----------
        interval_s : float
            Time between checkpoints (s).
        """
        if self.readonly or self._ck_thread is not None:
            return
        self._con.execute("PRAGMA wal_autocheckpoint=0")
        self._ck_stop.clear()
        self._ck_thread = threading.Thread(
            target=self._checkpointer, args=(float(interval_s),), name="antmet-checkpoint",
            daemon=True,
        )  # fmt: skip
        self._ck_thread.start()

    def _checkpointer(self, interval_s: float) -> None:
        con = sqlite3.connect(self.path, isolation_level=None, timeout=5.0)
        try:
            while not self._ck_stop.wait(interval_s):
                self._committed.clear()
                if not self._committed.wait(1.0) or self._ck_stop.is_set():
                    continue  # no commit for a second: nothing new to copy
                try:
                    _, log_pages, _ = con.execute("PRAGMA wal_checkpoint(PASSIVE)").fetchall()[0]
                    if log_pages > 100_000:
                        con.execute("PRAGMA wal_checkpoint(RESTART)").fetchall()
                    self.checkpoints += 1
                except sqlite3.Error as exc:  # busy or the file went away: try again later
                    log.debug("checkpoint of %s: %s", self.path, exc)
        finally:
            con.close()

    def stop_checkpoints(self) -> None:
        """Stop the checkpoint thread of :meth:`checkpoint_in_background` (the writer
        checkpoints by itself again)."""
        t, self._ck_thread = self._ck_thread, None
        if t is None:
            return
        self._ck_stop.set()
        self._committed.set()
        t.join()
        try:
            self._con.execute("PRAGMA wal_autocheckpoint=1000")
        except sqlite3.Error:  # pragma: no cover - a closed connection
            pass

    # ------------------------------------------------------------------ reading

    def find(self, stream: str, source: str, seq: int) -> dict[str, Any] | None:
        """The stored row of ``(source, seq)`` in a stream, or None.

        Parameters
        ----------
        stream, source : str
        seq : int

        Returns
        -------
        dict or None
            Column -> value; ``{"rolled": True}`` when the row was moved to the archive.
        """
        names = self._columns[stream]
        row = self._con.execute(
            f"SELECT {', '.join(map(_ident, names))} FROM {_ident(stream)} "
            "WHERE source = ? AND seq = ?",
            (source, int(seq)),
        ).fetchone()
        if row is not None:
            return dict(zip(names, row, strict=True))
        top = self._con.execute(
            "SELECT seq FROM rolled WHERE stream = ? AND source = ?", (stream, source)
        ).fetchone()
        if top is not None and seq <= top[0]:
            return {"rolled": True}
        return None

    def last_seq(self) -> dict[tuple[str, str], int]:
        """Largest stored (or archived) ``seq`` per (stream, source).

        Returns
        -------
        dict of (str, str) -> int
        """
        out: dict[tuple[str, str], int] = {}
        for stream in self.streams:
            for source, seq in self._con.execute(
                f"SELECT source, max(seq) FROM {_ident(stream)} GROUP BY source"
            ):
                out[(stream, source)] = int(seq)
        for stream, source, seq in self._con.execute("SELECT stream, source, seq FROM rolled"):
            out[(stream, source)] = max(out.get((stream, source), -1), int(seq))
        return out

    def state(self) -> dict[str, Any]:
        """Every stored processor state, by name (the latest committed).

        Returns
        -------
        dict
        """
        return {k: json.loads(v) for k, v in self._con.execute("SELECT name, value FROM state")}

    def snapshot(self) -> dict[str, Any] | None:
        """The monitor's latest published snapshot (docs/monitor.md), None before the first.

        Returns
        -------
        dict or None
        """
        row = self._con.execute("SELECT value FROM state WHERE name = 'snapshot'").fetchone()
        return None if row is None else json.loads(row[0])

    def post_command(self, name: str, args: Mapping[str, Any], origin: str) -> int:
        """Queue an operator command for the monitor (from another process).

        Parameters
        ----------
        name : str
            ``reset_reference`` or ``apply_corrections``.
        args : mapping
            JSON-serialisable arguments.
        origin : str
            Who asked (``tango``, ``http``), recorded with the answer.

        Returns
        -------
        int
            The command's id, for :meth:`command_answer`.
        """
        # a reader process posts commands: it needs its own writable connection
        con = sqlite3.connect(self.path, isolation_level=None, timeout=5.0)
        try:
            cur = con.execute(
                "INSERT INTO commands (t_s, name, args, origin) VALUES (?, ?, ?, ?)",
                (time.time(), name, json.dumps(dict(args)), origin),
            )
            return int(cur.lastrowid or 0)
        finally:
            con.close()

    def pending_commands(self) -> list[tuple[int, str, dict[str, Any], str]]:
        """Commands not yet answered, oldest first: ``(id, name, args, origin)``.

        Returns
        -------
        list of tuple
        """
        return [
            (i, n, json.loads(a), o)
            for i, n, a, o in self._con.execute(
                "SELECT id, name, args, origin FROM commands WHERE done_s IS NULL ORDER BY id"
            )
        ]

    def finish_command(self, command_id: int, answer: Mapping[str, Any]) -> None:
        """Record the monitor's answer to a command.

        Parameters
        ----------
        command_id : int
        answer : mapping
            JSON-serialisable (``{"ok": bool, ...}``).
        """
        # only a command still waiting: one withdrawn by its poster keeps its answer
        self._con.execute(
            "UPDATE commands SET done_s = ?, answer = ? WHERE id = ? AND done_s IS NULL",
            (time.time(), json.dumps(dict(answer), default=str), int(command_id)),
        )

    def withdraw_command(self, command_id: int, answer: Mapping[str, Any]) -> bool:
        """Answer a command still waiting, so the monitor never runs it (a poster's timeout).

        Parameters
        ----------
        command_id : int
        answer : mapping
            JSON-serialisable, recorded as the answer (``{"ok": False, "error": ...}``).

        Returns
        -------
        bool
            True when withdrawn; False when the monitor had answered it already.
        """
        con = sqlite3.connect(self.path, isolation_level=None, timeout=5.0)
        try:
            cur = con.execute(
                "UPDATE commands SET done_s = ?, answer = ? WHERE id = ? AND done_s IS NULL",
                (time.time(), json.dumps(dict(answer), default=str), int(command_id)),
            )
            return cur.rowcount == 1
        finally:
            con.close()

    def command_answer(self, command_id: int) -> dict[str, Any] | None:
        """The answer to a posted command, None while it waits.

        Parameters
        ----------
        command_id : int

        Returns
        -------
        dict or None
        """
        row = self._con.execute(
            "SELECT answer FROM commands WHERE id = ? AND done_s IS NOT NULL", (int(command_id),)
        ).fetchone()
        return None if row is None else json.loads(row[0])

    def events(self) -> list[dict[str, Any]]:
        """Every event, in order.

        Returns
        -------
        list of dict
            ``{"t_s", "kind", "source", "detail"}``.
        """
        return [
            {"t_s": t, "kind": k, "source": s, "detail": json.loads(d)}
            for t, k, s, d in self._con.execute(
                "SELECT t_s, kind, source, detail FROM events ORDER BY rowid"
            )
        ]

    def events_after(self, rowid: int) -> tuple[int, list[dict[str, Any]]]:
        """Events recorded after row ``rowid`` of the events table, in order.

        Parameters
        ----------
        rowid : int
            The last event already seen (0: from the first).

        Returns
        -------
        last_rowid : int
        events : list of dict
            As :meth:`events`.
        """
        rows = self._con.execute(
            "SELECT rowid, t_s, kind, source, detail FROM events WHERE rowid > ? ORDER BY rowid",
            (int(rowid),),
        ).fetchall()
        last = int(rows[-1][0]) if rows else int(rowid)
        return last, [
            {"t_s": t, "kind": k, "source": s, "detail": json.loads(d)} for _, t, k, s, d in rows
        ]

    def count(self, stream: str) -> int:
        """Rows of a stream in the store (not counting those moved to the archive).

        Parameters
        ----------
        stream : str

        Returns
        -------
        int
        """
        return self.count_range(stream)

    def read(
        self,
        stream: str,
        *,
        since_s: float | None = None,
        until_s: float | None = None,
        meta: bool = False,
    ) -> dict[str, np.ndarray]:
        """Rows of one stream over ``[since_s, until_s)``, in time order.

        Parameters
        ----------
        stream : str
        since_s, until_s : float, optional
            Unix seconds; None: open.
        meta : bool
            Include ``source``, ``seq`` and ``arrived_s``.

        Returns
        -------
        dict of str -> ndarray
            The stream's columns (typed as its schema; NULL reads as NaN or "").
        """
        if stream not in self.streams:
            raise StoreError(f"unknown stream {stream!r}; expected one of {list(self.streams)}")
        schema = self.streams[stream]
        names = (list(_META) if meta else []) + [c.name for c in schema.columns]
        where, params = self._where(since_s, until_s)
        sql = f"SELECT {', '.join(map(_ident, names))} FROM {_ident(stream)}"
        if where:
            sql += " WHERE " + " AND ".join(where)
        rows = self._con.execute(sql + " ORDER BY t_s, rowid", params).fetchall()
        return self._typed_columns(stream, names, rows)

    def read_rowids(self, stream: str, after: int, last: int) -> dict[str, np.ndarray]:
        """Rows of one stream with ``after < rowid <= last``, in insertion order, with
        ``source``, ``seq`` and ``arrived_s`` (the monitor's recovery re-reads the
        batches committed after its last checkpoint).

        Parameters
        ----------
        stream : str
        after, last : int
            The rowid range (exclusive, inclusive).

        Returns
        -------
        dict of str -> ndarray
            As :meth:`read` with ``meta=True``.
        """
        if stream not in self.streams:
            raise StoreError(f"unknown stream {stream!r}; expected one of {list(self.streams)}")
        names = list(_META) + [c.name for c in self.streams[stream].columns]
        sql = (
            f"SELECT {', '.join(map(_ident, names))} FROM {_ident(stream)} "
            "WHERE rowid > ? AND rowid <= ? ORDER BY rowid"
        )
        rows = self._con.execute(sql, (int(after), int(last))).fetchall()
        return self._typed_columns(stream, names, rows)

    def max_rowids(self, streams: Iterable[str] | None = None) -> dict[str, int]:
        """The largest ``rowid`` of every stream (0 when empty).

        Parameters
        ----------
        streams : iterable of str, optional
            Those of the store held (default: every one).

        Returns
        -------
        dict of str -> int
        """
        names = [s for s in (self.streams if streams is None else streams) if s in self.streams]
        return {
            s: int(self._con.execute(f"SELECT max(rowid) FROM {_ident(s)}").fetchone()[0] or 0)
            for s in names
        }

    def _typed_columns(
        self, stream: str, names: list[str], rows: list[tuple]
    ) -> dict[str, np.ndarray]:
        schema = self.streams[stream]
        kinds = {c.name: c.kind for c in schema.columns}
        kinds.update({"source": "str", "seq": "int", "arrived_s": "float"})
        optional = {c.name for c in schema.columns if not c.required}
        out: dict[str, np.ndarray] = {}
        for j, name in enumerate(names):
            vals = [r[j] for r in rows]
            if name in optional and vals and all(v is None for v in vals):
                continue  # an optional column never filled (an encoder channel not fitted)
            out[name] = _typed(vals, kinds[name])
        return out

    def aggregate(
        self,
        stream: str,
        every_s: float,
        *,
        since_s: float | None = None,
        until_s: float | None = None,
        match: Mapping[str, str] | None = None,
        columns: Sequence[str] | None = None,
    ) -> dict[str, np.ndarray]:
        """Time buckets of one stream, as :func:`..io.archive.query_archive` makes them.

        ``t_s`` is the bucket's start (``floor(t_s / every_s) * every_s``), numeric
        columns the bucket means, identity columns (sensor, leg, detector, beam) kept,
        other text columns their value when every row agrees and ``"mixed"``
        otherwise, ``n`` the rows in the bucket.

        Parameters
        ----------
        stream : str
        every_s : float
            Bucket width (s), > 0.
        since_s, until_s : float, optional
            Unix seconds; None: open.
        match : mapping of str to str, optional
            Only rows whose identity columns have these values.
        columns : sequence of str, optional
            Only these columns (with ``t_s``, identity columns and ``n``); None: all.

        Returns
        -------
        dict of str -> ndarray
        """
        from ..io.archive import IDENTITY_COLUMNS

        if stream not in self.streams:
            raise StoreError(f"unknown stream {stream!r}; expected one of {list(self.streams)}")
        if not (math.isfinite(every_s) and every_s > 0):
            raise StoreError(f"every_s: expected a positive finite width (s), got {every_s}")
        schema = self.streams[stream]
        where, params = self._where(since_s, until_s)
        ident = [c.name for c in schema.columns if c.name in IDENTITY_COLUMNS]
        for k, v in (match or {}).items():
            if k not in ident:
                raise StoreError(f"match: {k!r} is not an identity column of {stream}: {ident}")
            where.append(f"{_ident(k)} = ?")
            params.append(str(v))
        e = repr(float(every_s))
        sel = [f"CAST(t_s / {e} AS INTEGER) * {e}"] + [_ident(c) for c in ident]
        kinds = {"t_s": "float", **{c: "str" for c in ident}}
        for c in schema.columns:
            if (
                c.name == "t_s"
                or c.name in ident
                or (columns is not None and c.name not in columns)
            ):
                continue
            q = _ident(c.name)
            if c.kind == "str":
                sel.append(f"CASE WHEN min({q}) = max({q}) THEN min({q}) ELSE 'mixed' END")
                kinds[c.name] = "str"
            else:
                sel.append(f"avg({q})")
                kinds[c.name] = "float"
        sel.append("count(*)")
        kinds["n"] = "int"
        group = ", ".join(str(i + 1) for i in range(1 + len(ident)))
        sql = f"SELECT {', '.join(sel)} FROM {_ident(stream)}"
        if where:
            sql += " WHERE " + " AND ".join(where)
        rows = self._con.execute(f"{sql} GROUP BY {group} ORDER BY {group}", params).fetchall()
        return {n: _typed([r[j] for r in rows], k) for j, (n, k) in enumerate(kinds.items())}

    def time_range(self, stream: str) -> tuple[float | None, float | None]:
        """The first and last ``t_s`` of a stream in the store (None, None when empty).

        Parameters
        ----------
        stream : str

        Returns
        -------
        (float or None, float or None)
        """
        a, b = self._con.execute(f"SELECT min(t_s), max(t_s) FROM {_ident(stream)}").fetchone()
        return (None if a is None else float(a)), (None if b is None else float(b))

    def count_range(
        self,
        stream: str,
        *,
        since_s: float | None = None,
        until_s: float | None = None,
        match: Mapping[str, str] | None = None,
    ) -> int:
        """Rows of a stream in the store over ``[since_s, until_s)``.

        Parameters
        ----------
        stream : str
        since_s, until_s : float, optional
        match : mapping of str to str, optional
            Only rows with these column values.

        Returns
        -------
        int
        """
        where, params = self._where(since_s, until_s)
        for k, v in (match or {}).items():
            where.append(f"{_ident(k)} = ?")
            params.append(str(v))
        sql = f"SELECT count(*) FROM {_ident(stream)}"
        if where:
            sql += " WHERE " + " AND ".join(where)
        return int(self._con.execute(sql, params).fetchone()[0])

    def read_after(self, stream: str, rowid: int, limit: int) -> tuple[int, dict[str, np.ndarray]]:
        """Rows appended after ``rowid`` (the live feed): at most ``limit``, the newest.

        Parameters
        ----------
        stream : str
        rowid : int
            The last row already sent (-1: none; the feed then starts at the newest).
        limit : int
            Rows returned at most: when more arrived, every k-th of them (a bounded
            feed never falls behind; the gaps are filled by a query over the range).

        Returns
        -------
        last_rowid : int
        columns : dict of str -> ndarray
        """
        schema = self.streams[stream]
        names = [c.name for c in schema.columns]
        top = self._con.execute(f"SELECT max(rowid) FROM {_ident(stream)}").fetchone()[0]
        if top is None or top <= rowid:
            return max(rowid, -1) if top is None else int(top), {}
        lo = rowid if rowid >= 0 else top - limit
        n = self._con.execute(
            f"SELECT count(*) FROM {_ident(stream)} WHERE rowid > ? AND rowid <= ?", (lo, top)
        ).fetchone()[0]
        stride = max(1, math.ceil(n / max(int(limit), 1)))
        rows = self._con.execute(
            f"SELECT {', '.join(map(_ident, names))} FROM {_ident(stream)} "
            "WHERE rowid > ? AND rowid <= ? AND (? - rowid) % ? = 0 ORDER BY rowid",
            (lo, top, top, stride),  # every stride-th, ending at the newest
        ).fetchall()
        kinds = {c.name: c.kind for c in schema.columns}
        cols = {k: _typed([r[j] for r in rows], kinds[k]) for j, k in enumerate(names)}
        return int(top), cols

    def distinct(
        self,
        stream: str,
        columns: Sequence[str],
        recent: int = 20_000,
        match: Mapping[str, str] | None = None,
    ) -> list[tuple]:
        """Distinct values of ``columns`` among a stream's newest ``recent`` rows.

        Parameters
        ----------
        stream : str
        columns : sequence of str
        recent : int
            Rows looked at (the newest): the sensors now reporting, cheaply.
        match : mapping of str to str, optional
            Only rows with these column values.

        Returns
        -------
        list of tuple
        """
        cols = ", ".join(_ident(c) for c in columns)
        t = _ident(stream)
        sql = f"SELECT DISTINCT {cols} FROM {t} WHERE rowid > (SELECT max(rowid) FROM {t}) - ?"
        params: list[Any] = [int(recent)]
        for k, v in (match or {}).items():
            sql += f" AND {_ident(k)} = ?"
            params.append(str(v))
        return [tuple(r) for r in self._con.execute(sql, params)]

    @staticmethod
    def _where(since_s: float | None, until_s: float | None) -> tuple[list[str], list[Any]]:
        where: list[str] = []
        params: list[Any] = []
        if since_s is not None:
            where.append("t_s >= ?")
            params.append(float(since_s))
        if until_s is not None:
            where.append("t_s < ?")
            params.append(float(until_s))
        return where, params

    def tables(self) -> list[str]:
        """Names of the tables in the file (streams and bookkeeping).

        Returns
        -------
        list of str
        """
        q = "SELECT name FROM sqlite_master WHERE type = 'table' ORDER BY name"
        return [r[0] for r in self._con.execute(q)]

    def integrity_check(self) -> str:
        """``PRAGMA integrity_check``: ``"ok"`` for a sound file.

        Returns
        -------
        str
        """
        return str(self._con.execute("PRAGMA integrity_check").fetchone()[0])

    # ------------------------------------------------------------------ archive

    def rows_before(self, before_s: float, max_rowid: Mapping[str, int] | None = None) -> bool:
        """Whether a roll-over to ``before_s`` has anything to do: a row of some stream
        with an earlier ``t_s`` (and a rowid within ``max_rowid``; the ``t_s`` index: one
        probe per stream), or a chunk in the roll-over's journal."""
        if self._con.execute("SELECT 1 FROM rolling LIMIT 1").fetchone() is not None:
            return True
        cap = max_rowid or {}
        return any(
            self._con.execute(
                f"SELECT 1 FROM {_ident(s)} WHERE t_s < ? AND rowid <= ? LIMIT 1",
                (float(before_s), int(cap.get(s, _MAX_ROWID))),
            ).fetchone()
            is not None
            for s in self.streams
            if self._columns.get(s)
        )

    def roll_over(
        self,
        archive: str | Path,
        *,
        before_s: float,
        chunk_rows: int = 50_000,
        pause_ratio: float = 1.0,
        should_stop: Callable[[], bool] | None = None,
        delete_rows: int = 5_000,
        max_rowid: Mapping[str, int] | None = None,
    ) -> dict[str, int]:
        """Move every row with ``t_s`` before ``before_s`` (an hour boundary) to the archive.

        Rows go, ``chunk_rows`` at a time in rowid order (memory is one chunk), to
        their stream's Hive partitions (``stream=/date=/hour=``) as part files named
        by the chunk's rowid range. Then one short transaction records the chunk in
        the journal (table ``rolling``) and updates ``rolled`` with the largest ``seq``
        per source, and the chunk's rows are deleted ``delete_rows`` at a time, each
        slice its own transaction, the last one clearing the journal: the write
        lock is held a few milliseconds at a time (a 50 000-row delete held it 46-89
        ms, and every live batch's commit waited). Interrupted before the journal's
        transaction, a second run selects the same chunk and writes the same part
        files again (same names: replaced, not duplicated); after it, the second
        run first finishes the journal's deletion and writes nothing again. The
        monitor runs it in a process of its own (:mod:`.roller`), so that the
        batches go on meanwhile.

        Parameters
        ----------
        archive : str or Path
        before_s : float
            Unix seconds; normally the start of the current hour.
        chunk_rows : int
            Rows per part file (and in memory at a time).
        pause_ratio : float
            After each chunk and each delete slice, sleep this many times its own time:
            the roll-over takes at most ``1 / (1 + pause_ratio)`` of the wall time and
            leaves the rest, lock and CPU free, to the live batches (0: as fast as
            possible).
        delete_rows : int
            Rows per delete transaction (5 000: about 5-9 ms of the write lock).
        max_rowid : mapping of stream -> int, optional
            Leave the rows above these rowids in the store whatever their time: the
            monitor's recovery re-reads the rows after its last checkpoint (and the
            encoder block being filled before it).
        should_stop : callable, optional
            Asked before every chunk; True stops there (what is left stays in the store,
            whole, for the next roll-over): a monitor stopping, or its process gone.

        Returns
        -------
        dict of str -> int
            Rows moved per stream.
        """

        moved: dict[str, int] = {}
        failed: list[str] = []
        cap = max_rowid or {}
        for stream, schema in self.streams.items():
            try:
                if should_stop is not None and should_stop():
                    break
                n = self._roll_stream(
                    archive,
                    stream,
                    schema,
                    before_s,
                    chunk_rows,
                    pause_ratio,
                    should_stop,
                    delete_rows,
                    int(cap.get(stream, _MAX_ROWID)),
                )
                if n:
                    moved[stream] = n
            except Exception as exc:  # the others still go; this one stays in the store
                log.error("roll-over of %s into %s failed: %s", stream, archive, exc)
                failed.append(f"{stream}: {exc}")
        if failed:
            err = StoreError("roll-over incomplete: " + "; ".join(failed))
            err.moved = moved  # what the other streams moved meanwhile
            raise err
        return moved

    def _roll_stream(
        self,
        archive: str | Path,
        stream: str,
        schema: TableSchema,
        before_s: float,
        chunk_rows: int,
        pause_ratio: float = 0.0,
        should_stop: Callable[[], bool] | None = None,
        delete_rows: int = 5_000,
        max_rowid: int = _MAX_ROWID,
    ) -> int:
        """One stream's rows before ``before_s`` into the archive, a chunk at a time: rows moved."""
        from ..io.archive import write_part

        con = self._con
        moved = 0
        pending = con.execute(
            "SELECT lo, hi, before_s FROM rolling WHERE stream = ?", (stream,)
        ).fetchone()
        if pending is not None:  # a chunk archived, its deletion interrupted: finish it
            lo, hi, b = pending
            ids = [
                r[0]
                for r in con.execute(
                    f"SELECT rowid FROM {_ident(stream)} WHERE rowid BETWEEN ? AND ? "
                    "AND t_s < ? ORDER BY rowid",
                    (lo, hi, b),
                )
            ]
            moved += self._delete_chunk(stream, ids, lo, b, delete_rows, pause_ratio)
            log.info("finished the interrupted roll-over of %s rows %d-%d", stream, lo, hi)
        names = [c.name for c in schema.columns]
        kinds = {c.name: c.kind for c in schema.columns}
        optional = {c.name for c in schema.columns if not c.required}
        q = (
            f"SELECT rowid, source, seq, {', '.join(map(_ident, names))} FROM "
            f"{_ident(stream)} WHERE t_s < ? AND rowid <= ? ORDER BY rowid LIMIT ?"
        )
        while should_stop is None or not should_stop():
            c0 = time.perf_counter()
            rows = con.execute(q, (float(before_s), int(max_rowid), int(chunk_rows))).fetchall()
            if not rows:
                break
            by_col = list(zip(*rows, strict=True))  # one transposition in C, not a loop per column
            cols = {
                n: _typed(by_col[3 + j], kinds[n])
                for j, n in enumerate(names)
                # an optional column never filled is left out; a required one all
                # NULL (a quantity not yet measured: NaN) is kept
                if n not in optional or by_col[3 + j].count(None) < len(rows)
            }
            lo, hi = rows[0][0], rows[-1][0]
            write_part(archive, stream, schema, cols, tag=f"store-{lo}-{hi}")
            # the largest seq per source, vectorised (a Python loop over the rows was a
            # fifth of the roll-over's own time)
            src_names, src_code = np.unique(np.array(by_col[1], dtype=object), return_inverse=True)
            top = np.full(len(src_names), -1, dtype=np.int64)
            np.maximum.at(top, src_code, np.array(by_col[2], dtype=np.int64))
            tops = dict(zip(src_names.tolist(), top.tolist(), strict=True))
            con.execute("BEGIN IMMEDIATE")
            try:
                con.execute(
                    "INSERT OR REPLACE INTO rolling (stream, lo, hi, before_s) VALUES (?, ?, ?, ?)",
                    (stream, lo, hi, float(before_s)),
                )
                con.executemany(
                    "INSERT INTO rolled (stream, source, seq) VALUES (?, ?, ?) "
                    "ON CONFLICT(stream, source) DO UPDATE SET seq = max(seq, excluded.seq)",
                    [(stream, s, q) for s, q in tops.items()],
                )
                con.execute("COMMIT")
            except BaseException:
                con.execute("ROLLBACK")
                raise
            if pause_ratio > 0:
                time.sleep(pause_ratio * (time.perf_counter() - c0))
            moved += self._delete_chunk(
                stream, list(by_col[0]), lo, float(before_s), delete_rows, pause_ratio
            )
        if moved:
            log.info("rolled %d %s rows before %s into %s", moved, stream, before_s, archive)
        return moved

    def _delete_chunk(
        self,
        stream: str,
        ids: list[int],
        lo: int,
        before_s: float,
        delete_rows: int,
        pause_ratio: float,
    ) -> int:
        """Delete an archived chunk's rows (rowids ``ids``, in order; ``lo``: its journal
        entry) in slices of ``delete_rows``, each its own transaction; the last clears
        the journal."""
        c = self._con
        table = _ident(stream)
        step = max(1, int(delete_rows))
        starts = list(range(0, len(ids), step)) or [0]
        deleted = 0
        for k, a in enumerate(starts):
            c0 = time.perf_counter()
            c.execute("BEGIN IMMEDIATE")
            try:
                if ids:
                    cur = c.execute(
                        f"DELETE FROM {table} WHERE rowid BETWEEN ? AND ? AND t_s < ?",
                        (ids[a], ids[min(a + step, len(ids)) - 1], before_s),
                    )
                    deleted += max(cur.rowcount, 0)
                if k == len(starts) - 1:
                    c.execute("DELETE FROM rolling WHERE stream = ? AND lo = ?", (stream, lo))
                c.execute("COMMIT")
            except BaseException:
                c.execute("ROLLBACK")
                raise
            if pause_ratio > 0 and k < len(starts) - 1:
                time.sleep(pause_ratio * (time.perf_counter() - c0))
        return deleted

    def close(self) -> None:
        """Close the connection (a WAL checkpoint happens on the last close)."""
        self.stop_checkpoints()
        self._con.close()


def _sql_values(a: Any) -> list[Any]:
    if isinstance(a, np.ndarray):
        if a.dtype.kind == "f":
            nan = np.isnan(a)
            if not nan.any():
                return a.tolist()
            out = a.astype(object)
            out[nan] = None
            return out.tolist()
        return a.tolist()
    return [None if isinstance(x, float) and math.isnan(x) else x for x in a]


def _typed(vals: Sequence[Any], kind: str) -> np.ndarray:
    if kind == "float":
        return np.array(vals, dtype=np.float64)  # a NULL (None) reads as NaN
    if kind == "int":
        if None in vals:
            raise StoreError("an integer column holds NULL in some rows only: a damaged store")
        return np.array(vals, dtype=np.int64)
    if None in vals:
        vals = ["" if v is None else v for v in vals]
    return np.array(vals, dtype=object)
