"""Live TCP input: the line protocol (:mod:`.protocol`) with per-client order rules,
acknowledged only after the store has committed.

One :class:`TcpSource` listens (127.0.0.1 unless told otherwise) and takes any
number of clients. For each line it either accepts the reading (it waits in
:meth:`TcpSource.drain` for the next batch), or answers ``nak`` at once and
counts the reason. The monitor commits the drained readings, then calls
:meth:`TcpSource.acknowledge`, which sends ``ack <seq>`` to every client waiting
for them. Rules, per client name (``hello``) and reading kind:

* ``seq`` strictly increasing; a ``seq`` already stored (a client re-sending
  what it sent before a crash or a lost connection) is acknowledged again and
  not stored twice; one in flight gets its ``ack`` when it commits; a smaller
  ``seq`` that was never stored is ``nak``-ed (``out of order``);
* ``t_s`` strictly increasing per sensor (per detector and beam for spots, per
  client for encoder samples), ``frame`` non-decreasing per client;
* a client with more than ``max_inflight`` readings not yet acknowledged is not
  read until the store catches up (back-pressure, not loss), so one flooding
  client cannot starve the others;
* a line longer than :data:`.protocol.MAX_LINE_BYTES`, not UTF-8, malformed,
  with an unknown name or an implausible value is refused; a client that
  disconnects mid-line loses only that partial line (counted).

Nothing refused is stored or acknowledged.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .protocol import KINDS, MAX_LINE_BYTES, ProtocolError, Reading, Vocabulary, parse_line
from .sources import Arrival

__all__ = ["Accepted", "TcpSource", "readings_to_columns"]

log = logging.getLogger(__name__)


@dataclass(eq=False)  # identity: one object per connection
class _Client:
    writer: asyncio.StreamWriter
    peer: str
    name: str = "tcp"
    inflight: int = 0
    spoke: bool = False  # a line was read: too late for a hello
    resume: asyncio.Event = field(default_factory=asyncio.Event)
    closed: bool = False

    def send(self, text: str) -> None:
        if self.closed:
            return
        try:
            self.writer.write(text.encode())
        except (ConnectionError, RuntimeError):  # pragma: no cover - closing transport
            self.closed = True


@dataclass
class Accepted:
    """A reading accepted from a client, waiting for its batch to commit.

    Attributes
    ----------
    reading : Reading
    source : str
        The client's name.
    arrived_s : float
        Unix time it was read.
    """

    reading: Reading
    source: str
    arrived_s: float
    _clients: list[_Client] = field(default_factory=list, repr=False)


def _sensor_key(r: Reading) -> Any:
    if r.kind == "spot":
        return (r.values[1], r.values[2])
    if r.kind in ("wl", "temp"):
        return r.values[0]
    return None


class TcpSource:
    """The TCP line-protocol listener.

    Parameters
    ----------
    vocabulary : Vocabulary
        Names a reading may carry.
    host : str
        Address to bind; ``127.0.0.1`` by default (give ``0.0.0.0`` on purpose).
    port : int
        0: any free port (see :attr:`address` after :meth:`start`).
    find : callable, optional
        ``find(stream, source, seq) -> dict | None``: the stored row of a sequence
        number (:meth:`antenna_metrology.service.store.Store.find`), to recognise re-sent
        readings; None: nothing is stored yet.
    last_seq : dict, optional
        ``(stream, source) -> seq`` already stored (a restart).
    max_inflight : int
        Readings per client accepted but not yet acknowledged before it is paused.
    """

    def __init__(
        self,
        vocabulary: Vocabulary,
        *,
        host: str = "127.0.0.1",
        port: int = 0,
        find: Callable[[str, str, int], dict[str, Any] | None] | None = None,
        last_seq: dict[tuple[str, str], int] | None = None,
        max_inflight: int = 50_000,
    ):
        self.vocabulary = vocabulary
        self.host = host
        self.port = port
        self._find = find
        self._top: dict[tuple[str, str], int] = dict(last_seq or {})
        self._last_t: dict[tuple[str, str, Any], float] = {}
        self._last_frame: dict[str, int] = {}
        self._pending: list[Accepted] = []
        self._inflight: dict[tuple[str, str, int], Accepted] = {}
        self._clients: set[_Client] = set()
        self.max_inflight = int(max_inflight)
        self.counters: Counter[str] = Counter()
        self._server: asyncio.base_events.Server | None = None
        self.address: tuple[str, int] | None = None

    async def start(self) -> tuple[str, int]:
        """Start listening.

        Returns
        -------
        (str, int)
            The address bound (host, port); a second call returns it again.
        """
        if self._server is not None and self.address is not None:
            return self.address  # started already (the CLI does, to report a busy port)
        self._server = await asyncio.start_server(
            self._serve, self.host, self.port, limit=MAX_LINE_BYTES
        )
        sock = self._server.sockets[0].getsockname()
        self.address = (sock[0], sock[1])
        log.info("listening for readings on %s:%d", *self.address)
        return self.address

    async def close(self) -> None:
        """Stop listening and close every client."""
        if self._server is not None:
            self._server.close()
        for c in list(self._clients):
            c.closed = True
            with contextlib.suppress(Exception):
                c.writer.close()
        if self._server is not None:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self._server.wait_closed(), 2.0)

    # ------------------------------------------------------------------ per line

    def _refuse(self, client: _Client, seq: int | None, reason: str, counter: str) -> None:
        self.counters[counter] += 1
        self.counters["refused"] += 1
        log.warning("refused from %s (%s): seq %s: %s", client.name, client.peer, seq, reason)
        client.send(f"nak {'-' if seq is None else seq} {reason}\n")

    def _line(self, client: _Client, raw: bytes) -> None:
        try:
            parsed = parse_line(raw, self.vocabulary)
        except ProtocolError as exc:
            self._refuse(client, exc.seq, exc.reason, "malformed")
            return
        if isinstance(parsed, str):
            if client.spoke:  # a name changed mid-stream would defeat the seq rules
                self._refuse(client, None, "hello only as the first line", "malformed")
                return
            client.name = parsed
            client.spoke = True
            return
        client.spoke = True
        r = parsed
        stream = KINDS[r.kind]
        key = (stream, client.name)
        top = self._top.get(key, -1)
        if r.seq <= top:
            self._resent(client, r, stream)
            return
        skey = (stream, client.name, _sensor_key(r))
        last_t = self._last_t.get(skey)
        if last_t is not None and not r.t_s > last_t:
            what = "repeated" if r.t_s == last_t else "out of order"
            self._refuse(client, r.seq, f"t_s {what} (last {last_t!r})", "time-order")
            return
        if r.kind == "spot":
            last_f = self._last_frame.get(client.name, -1)
            if r.values[0] < last_f:
                self._refuse(client, r.seq, f"frame out of order (last {last_f})", "time-order")
                return
            self._last_frame[client.name] = r.values[0]
        self._top[key] = r.seq
        self._last_t[skey] = r.t_s
        acc = Accepted(r, client.name, time.time(), [client])
        client.inflight += 1
        self._pending.append(acc)
        self._inflight[(stream, client.name, r.seq)] = acc
        self.counters["accepted"] += 1

    def _resent(self, client: _Client, r: Reading, stream: str) -> None:
        waiting = self._inflight.get((stream, client.name, r.seq))
        if waiting is not None:
            if waiting.reading == r:
                waiting._clients.append(client)  # acknowledged with the original
                client.inflight += 1
                self.counters["duplicate"] += 1
            else:
                self._refuse(client, r.seq, "seq reused with other values", "seq-reused")
            return
        stored = self._find(stream, client.name, r.seq) if self._find is not None else None
        if stored is None:
            top = self._top.get((stream, client.name), -1)
            self._refuse(client, r.seq, f"seq out of order (last {top})", "seq-order")
            return
        if stored.get("rolled") or _same(stored, r):
            self.counters["duplicate"] += 1
            client.send(f"ack {r.seq}\n")
            return
        self._refuse(client, r.seq, "seq reused with other values", "seq-reused")

    # ------------------------------------------------------------------ batches

    def drain(self) -> list[Accepted]:
        """The readings accepted since the last call, in arrival order.

        Returns
        -------
        list of Accepted
        """
        out, self._pending = self._pending, []
        return out

    def drain_batch(self) -> Arrival:
        """:meth:`drain` as the store's columns (the :class:`.sources.Source` interface).

        Returns
        -------
        Arrival
            Its ``token`` is the list of :class:`Accepted`, for :meth:`acknowledge`.
        """
        items = self.drain()
        return Arrival(readings_to_columns(items), items)

    def confirm(self, arrival: Arrival, ok: bool, reason: str = "store failed") -> None:
        """After the batch holding ``arrival`` committed (``ok``) or failed.

        Parameters
        ----------
        arrival : Arrival
        ok : bool
        reason : str
            The ``nak`` text when not ok.
        """
        if ok:
            self.acknowledge(arrival.token)
        else:
            self.refuse_batch(arrival.token, reason)

    def acknowledge(self, accepted: list[Accepted]) -> None:
        """Send ``ack`` for readings whose batch has committed.

        Parameters
        ----------
        accepted : list of Accepted
            As returned by :meth:`drain`, after the store committed them.
        """
        for a in accepted:
            self._inflight.pop((a.reading.stream, a.source, a.reading.seq), None)
            for c in a._clients:
                c.send(f"ack {a.reading.seq}\n")
                c.inflight -= 1
                if c.inflight <= self.max_inflight // 2:
                    c.resume.set()

    def refuse_batch(self, accepted: list[Accepted], reason: str) -> None:
        """Answer ``nak`` for readings whose batch could not be stored.

        Parameters
        ----------
        accepted : list of Accepted
        reason : str
        """
        for a in accepted:
            # its seq stays used (never stored, never re-usable): a re-send is out of order
            self._inflight.pop((a.reading.stream, a.source, a.reading.seq), None)
            for c in a._clients:
                c.send(f"nak {a.reading.seq} {reason}\n")
                c.inflight -= 1
                c.resume.set()

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        peer = writer.get_extra_info("peername")
        client = _Client(writer, f"{peer[0]}:{peer[1]}" if peer else "?")
        self._clients.add(client)
        self.counters["connections"] += 1
        try:
            while not client.closed:
                if client.inflight >= self.max_inflight:
                    client.resume.clear()
                    self.counters["paused"] += 1
                    await client.resume.wait()
                try:
                    raw = await reader.readuntil(b"\n")
                except asyncio.LimitOverrunError as exc:
                    # skip the rest of the over-long line, then refuse it whole
                    await _skip_line(reader, exc.consumed)
                    self._refuse(
                        client, None, f"line longer than {MAX_LINE_BYTES} bytes", "malformed"
                    )
                    continue
                except asyncio.IncompleteReadError as exc:
                    if exc.partial:
                        self.counters["partial-line"] += 1
                        log.warning(
                            "%s closed mid-line: %d bytes dropped", client.peer, len(exc.partial)
                        )
                    break
                self._line(client, raw)
                if len(self._pending) % 256 == 0:
                    await asyncio.sleep(0)  # let the other clients and the batcher run
        except (ConnectionError, OSError):
            self.counters["connection-lost"] += 1
        finally:
            client.closed = True
            self._clients.discard(client)
            with contextlib.suppress(Exception):
                writer.close()
            # acks for its in-flight readings are dropped: it re-sends, they are found stored


async def _skip_line(reader: asyncio.StreamReader, consumed: int) -> None:
    await reader.readexactly(consumed)
    while True:
        try:
            await reader.readuntil(b"\n")
            return
        except asyncio.LimitOverrunError as exc:
            await reader.readexactly(exc.consumed)


def _same(stored: dict[str, Any], r: Reading) -> bool:
    cols = readings_to_columns([Accepted(r, stored.get("source", ""), 0.0)])[r.stream]
    for k, v in cols.items():
        if k in ("arrived_s", "source") or k not in stored:
            continue
        a, b = v[0], stored[k]
        if isinstance(a, float | np.floating) and np.isnan(a):
            if b is not None and not (isinstance(b, float) and np.isnan(b)):
                return False
        elif a != b:
            return False
    return True


def readings_to_columns(accepted: list[Accepted]) -> dict[str, dict[str, np.ndarray]]:
    """Accepted readings -> the store's columns, per stream.

    Parameters
    ----------
    accepted : list of Accepted

    Returns
    -------
    dict of stream -> dict of column -> ndarray
        With ``source``, ``seq``, ``arrived_s`` and the stream's columns
        (``beam`` ``""`` when unknown; encoder channels without data absent).
    """
    by: dict[str, list[Accepted]] = {}
    for a in accepted:
        by.setdefault(a.reading.stream, []).append(a)
    out: dict[str, dict[str, np.ndarray]] = {}
    for stream, items in by.items():
        cols: dict[str, Any] = {
            "source": np.array([a.source for a in items], dtype=object),
            "seq": np.array([a.reading.seq for a in items], dtype=np.int64),
            "arrived_s": np.array([a.arrived_s for a in items]),
            "t_s": np.array([a.reading.t_s for a in items]),
        }
        vals = [a.reading.values for a in items]
        if stream == "spots":
            cols["frame"] = np.array([v[0] for v in vals], dtype=np.int64)
            cols["detector"] = np.array([v[1] for v in vals], dtype=object)
            cols["beam"] = np.array([v[2] for v in vals], dtype=object)
            cols["u_mm"] = np.array([v[3] for v in vals], dtype=float)
            cols["v_mm"] = np.array([v[4] for v in vals], dtype=float)
        elif stream in ("wavelengths", "temperatures"):
            cols["sensor"] = np.array([v[0] for v in vals], dtype=object)
            name = "wavelength_nm" if stream == "wavelengths" else "temperature_c"
            cols[name] = np.array([v[1] for v in vals], dtype=float)
        elif stream == "actuators":
            for j in range(6):
                cols[f"l{j + 1}_mm"] = np.array([v[j] for v in vals], dtype=float)
        else:
            for j, ch in enumerate("abcd"):
                col = [v[j] for v in vals]
                if all(c is not None for c in col):
                    cols[f"{ch}_counts"] = np.array(col, dtype=np.int64)
        out[stream] = cols
    return out
