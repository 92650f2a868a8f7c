"""The monitor process: sources -> pipeline -> store (commit, then acknowledge) -> sinks.

One asyncio loop owns the sources and the sinks; every ``batch_s`` it drains
every source and hands the batch to one worker thread, which runs the pipeline's
step and commits the readings, the derived outputs, the pipeline's state and
the events in one store transaction. Only then are the sources told (a TCP
client receives its ``ack``) and the sinks given the new snapshot (TANGO
events, the status line). While a batch is being processed the loop goes on
reading, so a slow solve delays outputs but never loses input; batches are
processed one at a time, in order.

A restart resumes from the store: the pipeline is built from the last committed
state, the TCP source knows every stored sequence number, and output sequence
numbers continue.

**Checkpoints.** A pipeline with a ``checkpoint_s`` attribute (the chains'
:class:`~antenna_metrology.pipeline.chains.Pipeline`: 1 s) has its state
serialised and stored only every ``checkpoint_s`` of wall time, after a command,
on the first batch and at the stop, not with every batch (36 gratings of strain
context cost 3-4 ms a batch to encode), and in a transaction of its own right after
the batch that made it due is published and acknowledged (its 5-15 ms are no
reading's latency; the next batch waits for it). Every batch still commits its readings,
outputs, events, the sources' resume state, the snapshot and one entry of the
*replay log* (the ``recovery`` state: the last rowid of every input stream per
batch since the checkpoint) in one transaction, so every acknowledged reading's
effect stays recoverable: :meth:`Monitor.recover` (run by :meth:`Monitor.run`
before the first batch) feeds the batches of the log, re-read from the store with
the same boundaries, through the pipeline restored from the checkpoint (outputs
and events discarded: they were stored the first time), then commits a
checkpoint. A pipeline without ``checkpoint_s`` is checkpointed with every batch.
"""

from __future__ import annotations

import asyncio
import gc
import logging
import math
import time
from collections import Counter
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..io.formats import ACTUATORS, ENCODER_LOG, FBG_WAVELENGTHS, SPOTS, TEMPERATURES
from ..io.tables import TableSchema
from ..pipeline.base import PipelineLike, Step
from ..pipeline.sources import Arrival, Source, concat_columns
from ..results import Result, jsonable
from .store import Store

__all__ = [
    "INPUT_STREAMS",
    "BadBatch",
    "LatencyHistogram",
    "Monitor",
    "MonitorSummary",
    "rollover_period_s",
]

log = logging.getLogger(__name__)

#: the state entry of the replay log (the batches committed since the last checkpoint)
RECOVERY_KEY = "recovery"

#: the raw input streams a monitor stores, by table name
INPUT_STREAMS: dict[str, TableSchema] = {
    "spots": SPOTS,
    "wavelengths": FBG_WAVELENGTHS,
    "temperatures": TEMPERATURES,
    "encoders": ENCODER_LOG,
    "actuators": ACTUATORS,
}


#: source counters that are not refusals: accepted, connections, the total of refusals,
#: back-pressure pauses and re-sent readings already stored (acknowledged)
NOT_REFUSED = ("accepted", "connections", "refused", "paused", "duplicate", "already-stored")
#: an idle monitor republishes its snapshot this often (s)
HEARTBEAT_S = 1.0


class BadBatch(InputError):
    """A batch refused for its input (a replayed file naming a sensor not configured)."""


class LatencyHistogram:
    """Arrival-to-publication latencies in 0.1 ms bins up to 10 s: O(1) memory.

    What the monitor counts, once per reading: the wall time from the reading's
    ``arrived_s`` (a TCP line: read from its socket; a twin or replayed row: handed
    over by its source's drain) to the commit of the batch holding it and the
    confirmation to its source (a TCP client's ``ack``), just before the snapshot
    goes to the sinks. Not counted: the wait of a sample for its drain (up to one
    batch period with the twin) and the time an output takes to be derived from it
    (an FBG window is solved 0.2-0.4 s after its first sample).

    Parameters
    ----------
    width_ms : float
        Bin width (ms).
    top_ms : float
        Largest latency binned; longer ones count in the last bin.
    """

    def __init__(self, width_ms: float = 0.1, top_ms: float = 10_000.0):
        self.width_ms = float(width_ms)
        self.counts = np.zeros(int(top_ms / width_ms) + 1, dtype=np.int64)

    def add(self, latency_s: np.ndarray) -> None:
        """Count latencies (s).

        Parameters
        ----------
        latency_s : ndarray, shape (n,)
        """
        i = np.clip((np.asarray(latency_s) * 1e3 / self.width_ms).astype(np.int64), 0, None)
        np.add.at(self.counts, np.minimum(i, self.counts.size - 1), 1)

    def quantile_ms(self, q: float) -> float | None:
        """The ``q`` quantile (ms, the upper edge of its bin), None before any count.

        Parameters
        ----------
        q : float
            In [0, 1].

        Returns
        -------
        float or None
        """
        n = int(self.counts.sum())
        if n == 0:
            return None
        k = int(np.searchsorted(np.cumsum(self.counts), math.ceil(q * n)))
        return (k + 1) * self.width_ms

    def __len__(self) -> int:
        return int(self.counts.sum())


@dataclass
class MonitorSummary(Result):
    """What one run of the monitor did.

    Attributes
    ----------
    duration_s : float
        Wall time of the run (s).
    batches : int
        Store transactions committed.
    readings : dict of str -> int
        Readings processed per input stream (all stored, except those of a source
        that does not store them: a replay with ``store_inputs=False``).
    outputs : dict of str -> int
        Rows stored per output stream.
    refused : dict of str -> int
        Input refused, per reason (TCP sources' counters).
    resent : int
        Readings sent again that were already stored: acknowledged, stored once, not
        refusals.
    events : int
        Events stored.
    latency_p50_ms, latency_p99_ms : float or None
        From a reading's arrival to the publication of the batch holding it.
    stopped_by : str
        ``duration``, ``signal``, ``sources`` (a replay ended) or ``error: ...``.
    archived : dict of str -> int
        Rows moved from the store into the archive per stream (hourly roll-over).
    rollover_s : float
        Wall time the roll-overs of the run took (s; 0: none ran).
    rollover_peak_rss_mb : float or None
        The largest resident memory of the roll-over processes (MB; None: none ran).
    rollover_errors : list of str
        Why roll-overs failed (their rows stay in the store; each is also an event
        ``roll-over-failed``); ``archived`` still counts what the other streams moved.
    rollover_latency_p50_ms, rollover_latency_p99_ms : float or None
        The latency of the batches published while a roll-over ran (None: none did).
    snapshot : dict
        The last published snapshot.
    """

    duration_s: float
    batches: int
    readings: dict[str, int]
    outputs: dict[str, int]
    refused: dict[str, int]
    resent: int
    events: int
    latency_p50_ms: float | None
    latency_p99_ms: float | None
    stopped_by: str
    archived: dict[str, int] = field(default_factory=dict)
    rollover_s: float = 0.0
    rollover_peak_rss_mb: float | None = None
    rollover_errors: list[str] = field(default_factory=list)
    rollover_latency_p50_ms: float | None = None
    rollover_latency_p99_ms: float | None = None
    snapshot: dict[str, Any] = field(default_factory=dict)


def rollover_period_s(value: float) -> float:
    """A roll-over period checked: a whole divisor of 3600 s from 60 s, so that every
    hour change is a roll-over boundary (``antmet monitor --roll-over-every``).

    Raises
    ------
    InputError
        Naming the value given.
    """
    every = float(value)
    if not (60.0 <= every <= 3600.0 and every.is_integer() and 3600 % int(every) == 0):
        raise InputError(
            "roll-over period (--roll-over-every): a whole divisor of 3600 s from 60 s "
            f"(e.g. 60, 300, 600, 900, 1800, 3600), got {value!r} s"
        )
    return every


class Monitor:
    """Run a pipeline over live sources, storing everything.

    Parameters
    ----------
    pipeline : PipelineLike
        Built from the configuration and the store's last state.
    sources : sequence of Source
    store : Store
        Opened with :data:`INPUT_STREAMS` and the pipeline's output streams.
    batch_s : float
        How often the sources are drained (s): the latency floor and the size of
        a transaction.
    duration_s : float, optional
        Stop after this long (s); None: until :meth:`stop` (a signal).
    archive : str or Path, optional
        Roll every finished UTC hour of the store into this archive folder.
    rollover_every_s : float
        How often the rows older than the last boundary of this period roll (s): 3600
        (every hour change) or a divisor of it from 60 s, which keeps the store
        smaller and each roll-over shorter (the partitions stay hourly).
    sinks : sequence of callables
        ``sink(snapshot, monitor)`` called on the loop after each commit (keep it quick).
    """

    def __init__(
        self,
        pipeline: PipelineLike,
        sources: Sequence[Source],
        store: Store,
        *,
        batch_s: float = 0.02,
        duration_s: float | None = None,
        archive: str | Path | None = None,
        rollover_every_s: float = 3600.0,
        sinks: Sequence[Callable[[dict[str, Any], Monitor], None]] = (),
    ):
        every = rollover_period_s(rollover_every_s)
        self.rollover_every_s = every
        self.pipeline = pipeline
        self.sources = list(sources)
        self.store = store
        self.batch_s = float(batch_s)
        self.duration_s = duration_s
        self.archive = None if archive is None else Path(archive)
        self.sinks = list(sinks)
        self.latency = LatencyHistogram()
        self.latency_rollover = LatencyHistogram()  # the batches published during a roll-over
        self.rollover_s = 0.0
        self.readings: Counter[str] = Counter()
        self.outputs: Counter[str] = Counter()
        self.batches = 0
        self.events = 0
        self.snapshot: dict[str, Any] = {}
        self._published_s = 0.0
        self.started_s = time.time()
        self._stop: asyncio.Event | None = None
        self._stopped_by = "duration"
        self._out_seq: dict[tuple[str, str], int] = {
            k: v for k, v in store.last_seq().items() if k[0] in pipeline.output_streams
        }
        self._slot = math.floor(time.time() / every)  # the roll-over period now running
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="antmet-batch")
        # checkpoints: the pipeline's state every checkpoint_s, the replay log between
        self.checkpoint_s = float(getattr(pipeline, "checkpoint_s", 0.0) or 0.0)
        # a source whose rows are not stored (a replay of an archive) cannot be recovered
        # from the store: the pipeline's state then goes with every batch
        self._unstored = [s for s in self.sources if not getattr(s, "store_inputs", True)]
        if self._unstored:
            self.checkpoint_s = 0.0
        stored_state = store.state()
        for s in self.sources:
            resume = getattr(s, "resume", None)
            if callable(resume):
                resume(stored_state)
        self._ck_due = True  # the first batch, after a command, at the stop
        self._ck_wall = 0.0
        rec = stored_state.get(RECOVERY_KEY) if self.checkpoint_s > 0 else None
        self._recovery: dict[str, Any] = rec or {"marks": None, "batches": []}
        self._recovered = False
        self._pending_rec: dict[str, Any] = self._recovery
        self.recovered_batches = 0
        self.checkpoints = 0
        self._roller: Any = None
        self._roller_proc: Any = None
        self._rolled: Counter[str] = Counter()
        #: at a stop, a roll-over still running after this long (s) stops at its next chunk
        self.rollover_grace_s = 10.0
        self.rollover_peak_rss_mb = 0.0  # the roll-over processes' largest resident memory
        self.rollover_errors: list[str] = []
        self._roll_events: list[tuple[float, str, str, Any]] = []

    # ------------------------------------------------------------------ control

    def stop(self, reason: str = "signal") -> None:
        """Ask the loop to finish its current batch, flush and return."""
        self._stopped_by = reason
        if self._stop is not None:
            self._stop.set()

    # ------------------------------------------------------------------ the loop

    async def run(self) -> MonitorSummary:
        """Run until the duration, a :meth:`stop` or the sources' end.

        Returns
        -------
        MonitorSummary
        """
        self._stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        self.started_s = time.time()
        # the WAL's checkpoints in a thread of their own: not inside a batch's commit
        self.store.checkpoint_in_background()
        warm = getattr(self.pipeline, "warm_up", None)
        if callable(warm):  # compiled kernels loaded before the first batch, not in it
            await loop.run_in_executor(self._pool, warm)
        self.recover()
        self.store.append({}, events=[(self.started_s, "start", "monitor", {})])
        for s in self.sources:
            await s.start()
        if self.archive is not None:  # periods finished before a restart
            self._roll(math.floor(time.time() / self.rollover_every_s) * self.rollover_every_s)
        # the start-up's objects (the chains' models, the twin's, numba's: ~200 000) moved
        # out of the cyclic collector's reach: its full collections scanned them all, a
        # pause of ~140 ms inside some batch about once a minute (the objects made later
        # are still collected; refcounting frees the rest as before)
        gc.collect()
        gc.freeze()
        # the duration counts from here, after the start-up (the compiled kernels loaded or,
        # after an install, compiled: up to ~15 s; the recovery), so that a run of S seconds
        # holds S seconds of data
        deadline = None if self.duration_s is None else time.time() + self.duration_s
        # the drains on a fixed cadence, every batch_s from the last one (not batch_s after
        # the last batch was published: that made each batch carry batch_s plus the time
        # the previous one took, and the larger batch took longer again); a batch that
        # took longer than batch_s is followed by the next drain at once
        next_drain = time.monotonic()
        prefetched: list[Arrival] | None = None
        try:
            while True:
                flat_out = any(
                    getattr(s, "as_fast_as_possible", False) and not getattr(s, "finished", False)
                    for s in self.sources
                )
                if flat_out:  # a replay without a clock: the next batch at once
                    await asyncio.sleep(0)
                else:
                    next_drain = max(next_drain + self.batch_s, time.monotonic())
                    wait = next_drain - time.monotonic()
                    if wait > 0:
                        try:
                            await asyncio.wait_for(self._stop.wait(), wait)
                        except TimeoutError:
                            pass
                    else:
                        await asyncio.sleep(0)
                done = self._stop.is_set() or (deadline is not None and time.time() >= deadline)
                if not done and all(getattr(s, "finished", False) for s in self.sources):
                    self._stopped_by, done = "sources", True
                await self._run_commands(loop)
                if prefetched is not None:
                    arrivals, prefetched = prefetched, None
                else:
                    arrivals = [s.drain_batch() for s in self.sources]
                if done:
                    self._ck_due = True  # the last batch: everything checkpointed
                if flat_out and not done:
                    # a replay flat out: its next rows are read while this batch is
                    # processed (the batch has taken the sources' states first)
                    task = asyncio.ensure_future(self._batch(loop, arrivals))
                    await asyncio.sleep(0)
                    try:
                        if not task.done():
                            prefetched = [s.drain_batch() for s in self.sources]
                    finally:
                        await task
                else:
                    await self._batch(loop, arrivals)
                if done:
                    if self._ck_due and self.checkpoint_s > 0 and self.batches:
                        # the last drain had nothing (a replay's end): the stop's
                        # checkpoint all the same, so a restart has no batch to replay
                        await loop.run_in_executor(self._pool, self._checkpoint)
                    break
        except InputError as exc:  # bad input in a source (a replayed file): one line, exit 2
            log.error("monitor stopped: %s", exc)
            self._stopped_by = f"bad input: {exc}"
        except Exception as exc:  # a bug or a dead store: flushed what it could, say so
            log.exception("monitor stopped by an error")
            self._stopped_by = f"error: {exc}"
        finally:
            for s in self.sources:
                await s.close()
            stop_s = time.time()
            self._finish_roll()  # so that a roll-over's late failure goes with the stop
            try:
                late, self._roll_events = self._roll_events, []
                self.store.append({}, events=[*late, (stop_s, "stop", "monitor", self._stopped_by)])
                self.events += len(late)
            except Exception:  # pragma: no cover - the store itself failed
                log.exception("could not record the stop")
            self._pool.shutdown(wait=True)
            self.store.stop_checkpoints()
            gc.unfreeze()  # a process that runs the monitor again (the tests) collects them
        return self.summary()

    async def _run_commands(self, loop: asyncio.AbstractEventLoop) -> None:
        # commands posted in the store by other processes (the TANGO device, HTTP)
        for cid, name, args, origin in self.store.pending_commands():
            # twin_* commands are the twin's (a fault on command); the rest the pipeline's
            target: Any = self.pipeline
            if name.startswith("twin_"):
                target = next(
                    (s for s in self.sources if callable(getattr(s, "command", None))), None
                )
            try:
                if target is None:
                    raise InputError(f"{name}: the source is not the twin")
                answer = await loop.run_in_executor(
                    self._pool, lambda n=name, a=args, t=target: t.command(n, **a)
                )
            except Exception as exc:  # a refused or unknown command: answered, not fatal
                answer = {"ok": False, "error": str(exc)}
            self._ck_due = True  # the command changed the state: in the next checkpoint
            self.store.finish_command(cid, answer)
            self.store.append(
                {},
                events=[(time.time(), "command", origin, {"name": name, "args": args, **answer})],
            )

    async def _batch(self, loop: asyncio.AbstractEventLoop, arrivals: list[Arrival]) -> None:
        readings: dict[str, list[dict[str, np.ndarray]]] = {}
        truth: dict[str, Any] = {}
        for a in arrivals:
            for stream, cols in a.readings.items():
                if len(cols.get("seq", ())):
                    readings.setdefault(stream, []).append(cols)
            if a.truth:
                truth.update(a.truth)
        merged = {k: concat_columns(v) for k, v in readings.items()}
        to_store = merged
        if self._unstored:  # the rows of a source that does not store them: pipeline only
            keep: dict[str, list[dict[str, np.ndarray]]] = {}
            for s, a in zip(self.sources, arrivals, strict=True):
                if getattr(s, "store_inputs", True):
                    for stream, cols in a.readings.items():
                        if len(cols.get("seq", ())):
                            keep.setdefault(stream, []).append(cols)
            to_store = {k: concat_columns(v) for k, v in keep.items()}
        if not merged and not truth:
            for s, a in zip(self.sources, arrivals, strict=True):
                s.confirm(a, True)
            self._heartbeat()
            return
        try:
            # the sources' resume state as of this drain, stored with the batch it produced
            source_states: dict[str, Any] = {}
            for src in self.sources:
                get = getattr(src, "state", None)
                if callable(get):
                    source_states.update(get())
            step, checkpoint = await loop.run_in_executor(
                self._pool, self._publish, merged, truth or None, source_states, to_store
            )
        except Exception as exc:
            for s, a in zip(self.sources, arrivals, strict=True):
                s.confirm(a, False, "not stored")
            if isinstance(exc, InputError):
                raise BadBatch(str(exc)) from exc
            log.exception("batch not stored")
            raise RuntimeError(f"batch not stored: {exc}") from exc
        for s, a in zip(self.sources, arrivals, strict=True):
            s.confirm(a, True)
        now = time.time()
        rolling = self._roller is not None and self._roller.is_alive()
        for cols in merged.values():
            self.latency.add(now - cols["arrived_s"])
            if rolling:
                self.latency_rollover.add(now - cols["arrived_s"])
        self.snapshot = step.snapshot
        for sink in self.sinks:
            try:
                sink(self.snapshot, self)
            except Exception:  # a sink never stops the measurement
                log.exception("sink %r failed", sink)
        if checkpoint:  # after the publication: its 5-15 ms are no reading's latency
            try:
                await loop.run_in_executor(self._pool, self._checkpoint)
            except Exception as exc:  # the batch is stored and logged; the store failed
                log.exception("checkpoint not stored")
                raise RuntimeError(f"checkpoint not stored: {exc}") from exc

    def _heartbeat(self) -> None:
        """No input: the last snapshot published again (new time, current health) once a
        second, so that readers (TANGO, HTTP) tell an idle monitor from a dead one."""
        now = time.time()
        if now - self._published_s < HEARTBEAT_S:
            return
        self._published_s = now
        snap = jsonable({**self.snapshot, "t_s": now, "idle": True, "health": self.rates()})
        self.store.append({}, state={"snapshot": snap})

    def _process(
        self,
        merged: dict[str, dict[str, np.ndarray]],
        truth: Any,
        source_states: dict[str, Any] | None = None,
        to_store: dict[str, dict[str, np.ndarray]] | None = None,
    ) -> Step:
        """One batch as :meth:`run` does it, in one call: :meth:`_publish`, then the
        checkpoint when one is due (:meth:`_checkpoint`)."""
        step, checkpoint = self._publish(merged, truth, source_states, to_store)
        if checkpoint:
            self._checkpoint()
        return step

    def _publish(
        self,
        merged: dict[str, dict[str, np.ndarray]],
        truth: Any,
        source_states: dict[str, Any] | None = None,
        to_store: dict[str, dict[str, np.ndarray]] | None = None,
    ) -> tuple[Step, bool]:
        """In the worker thread: the pipeline's step, then one transaction (the readings
        of ``to_store``, default all; the outputs, the snapshot, the sources' states,
        the events and the batch's entry in the replay log).

        Returns the step and whether a checkpoint is due: the pipeline's state then
        goes in a transaction of its own (:meth:`_checkpoint`), after the batch is
        published and acknowledged, so that serialising it (5-15 ms a second) delays no
        reading's output. A crash between the two transactions loses nothing: the
        batch is in the replay log. A pipeline without ``checkpoint_s`` has its state
        in the batch's own transaction, every batch (returns False).
        """
        now = time.time()
        c0 = time.perf_counter()
        step = self.pipeline.step(merged, truth=truth, now_s=now)
        step_s = time.perf_counter() - c0
        rows = dict(merged if to_store is None else to_store)
        for stream, cols in step.outputs.items():
            n = len(cols["t_s"])
            if n == 0:
                continue
            chain = cols.get("source")
            src = np.asarray(chain, dtype=object) if chain is not None else None
            seq = np.empty(n, dtype=np.int64)
            names = np.full(n, "pipeline", dtype=object) if src is None else src
            for name in set(names.tolist()):
                sel = names == name
                k = (stream, name)
                start = self._out_seq.get(k, -1) + 1
                seq[sel] = np.arange(start, start + int(sel.sum()))
                self._out_seq[k] = start + int(sel.sum()) - 1
            rows[stream] = {
                **cols,
                "source": names,
                "seq": seq,
                "arrived_s": np.full(n, now),
            }
        # JSON has no NaN: a quantity not measured is stored as null (read back as NaN)
        checkpoint = self._checkpoint_now(now, step_s)
        inline = self.checkpoint_s <= 0  # no replay log: the state with every batch
        state = dict(self.pipeline.state()) if inline else {}
        state.update(
            source_states or {}
        )  # the sources' resume state (the twin's seq), same transaction
        state = jsonable(state)
        # t_s: the wall time of publication (staleness is judged on it), after the step's
        # own keys; data_t_s: the newest data time (a replay's lies in the past)
        state["snapshot"] = jsonable(
            {**step.snapshot, "data_t_s": step.snapshot.get("t_s"), "t_s": now,
             "health": self.rates()}
        )  # fmt: skip
        self._published_s = now
        log_entry = None if inline else self._log_entry(False)
        events = step.events
        if self._roll_events:  # a roll-over's failure, told by its thread
            taken, self._roll_events = self._roll_events, []
            events = [*events, *taken]
        self.store.append(rows, state=state, events=events, after_insert=log_entry)
        if log_entry is not None:
            self._commit_log(False)
        self.batches += 1
        self.events += len(events)
        for stream, cols in merged.items():
            self.readings[stream] += len(cols["seq"])
        for stream, cols in rows.items():
            if stream not in INPUT_STREAMS:
                self.outputs[stream] += len(cols["seq"])
        slot = math.floor(now / self.rollover_every_s)
        if self.archive is not None and slot > self._slot:
            self._roll(slot * self.rollover_every_s)
            self._slot = slot
        return step, checkpoint and not inline

    def _checkpoint(self, events: Sequence[tuple[float, str, str, Any]] = ()) -> None:
        """In the worker thread, between two steps: the pipeline's state and a replay
        log that starts again from it (its marks: the last rowid of every input stream),
        in one transaction."""
        state = jsonable(dict(self.pipeline.state()))
        entry = self._log_entry(True)
        self.store.append({}, state=state, events=events, after_insert=entry)
        self._commit_log(True)

    # ------------------------------------------------------------------ checkpoints

    def _checkpoint_now(self, now: float, step_s: float = 0.0) -> bool:
        if self.checkpoint_s <= 0 or self._ck_due:
            return True
        since = now - self._ck_wall
        if since < self.checkpoint_s:
            return False
        # a batch whose step took half the batch period already (an FBG window solved,
        # fused and commanded) leaves the checkpoint's 4-8 ms to a lighter batch, for at
        # most two more periods (the replay log covers the gap; its outputs are the same)
        if step_s > self.batch_s / 2 and since < 3 * self.checkpoint_s:
            return False
        # a pipeline analysing beside the batches (the encoder lane) would make the
        # checkpoint wait for it: the next batch's then (the replay log covers the gap)
        busy = getattr(self.pipeline, "busy", None)
        return not (callable(busy) and busy())

    def _log_entry(self, checkpoint: bool) -> Callable[[dict[str, int]], dict[str, Any]]:
        """The replay log's new value, computed inside the batch's transaction from the
        rowids it wrote (kept aside until the commit returns: :meth:`_commit_log`)."""

        def entry(last: dict[str, int]) -> dict[str, Any]:
            ends = {k: v for k, v in last.items() if k in INPUT_STREAMS}
            if checkpoint:
                marks = {**self.store.max_rowids(INPUT_STREAMS), **ends}
                rec = {"marks": marks, "batches": []}
            else:
                rec = {
                    "marks": self._recovery["marks"],
                    "batches": [*self._recovery["batches"], ends],
                }
            self._pending_rec = rec
            return {RECOVERY_KEY: rec}

        return entry

    def _commit_log(self, checkpoint: bool) -> None:
        self._recovery = self._pending_rec
        if checkpoint:
            self._ck_due = False
            self._ck_wall = time.time()
            self.checkpoints += 1

    def recover(self) -> int:
        """Bring the pipeline from its last checkpoint to the last committed batch.

        The batches of the replay log (committed after the checkpoint the pipeline
        was built from) are re-read from the store, with the same boundaries, and
        fed to the pipeline again (``pipeline.step_stored`` when it has one, else
        ``step`` without truth); their outputs and events were stored the first time
        and are dropped. Then a checkpoint is committed. :meth:`run` calls it first;
        a second call does nothing.

        Returns
        -------
        int
            Batches fed again.
        """
        if self._recovered or self.checkpoint_s <= 0:
            self._recovered = True
            return 0
        self._recovered = True
        rec = self._recovery
        batches = list(rec.get("batches") or [])
        marks = dict(rec.get("marks") or {})
        if batches and rec.get("marks") is None:
            log.error("replay log without a checkpoint: not recovered")
            batches = []
        again = getattr(self.pipeline, "step_stored", None)
        cur = {k: int(v) for k, v in marks.items()}
        # the rows fed before the checkpoint that its state leaves out (the encoder
        # stream's block being filled): the last n of each stream up to its mark
        need = getattr(self.pipeline, "stored_inputs_needed", None)
        lost: list[tuple[float, str, str, Any]] = []
        for stream, want in (need() if callable(need) else {}).items():
            last = cur.get(stream)
            cols = None
            if last is not None:
                try:
                    cols = self.store.read_rowids(stream, last - int(want["n"]), last)
                except Exception:  # a damaged row: continue without
                    log.exception("could not re-read the %s rows before the checkpoint", stream)
            if not self.pipeline.restore_inputs(stream, cols):
                log.warning("the %s rows before the checkpoint could not be re-read", stream)
                lost.append(
                    (time.time(), "recovery-incomplete", "monitor",
                     {"stream": stream, "rows": int(want["n"]),
                      "error": "the rows before the checkpoint could not be re-read"})
                )  # fmt: skip
        n = 0
        try:
            for b in batches:
                readings: dict[str, dict[str, np.ndarray]] = {}
                for stream, last in b.items():
                    cols = self.store.read_rowids(stream, cur.get(stream, 0), int(last))
                    cur[stream] = int(last)
                    if len(cols.get("seq", ())):
                        readings[stream] = cols
                if callable(again):
                    again(readings)
                else:
                    self.pipeline.step(readings, truth=None, now_s=time.time())
                n += 1
        except Exception as exc:  # the readings stay stored; the state is the checkpoint's
            log.exception("recovery stopped after %d of %d batches", n, len(batches))
            self.store.append(
                {}, events=[(time.time(), "recovery-incomplete", "monitor", {"error": str(exc)})]
            )
        self.recovered_batches = n
        self._checkpoint(
            [*lost, *([(time.time(), "recovered", "monitor", {"batches": n})] if n else [])]
        )
        if n:
            log.info("recovered %d batches stored after the last checkpoint", n)
        return n

    def _roll(self, before_s: float) -> None:
        """Roll the store's past hours into the archive in a child process
        (:class:`~antenna_metrology.service.roller.RollOverProcess`: its own connection,
        short transactions, its own interpreter and memory), waited for by a thread, so
        the batches are not held up."""
        import threading

        from .roller import RollOverProcess

        if self._roller is not None and self._roller.is_alive():
            return  # the last one is still at it; the next hour change takes the rest
        keep = self._rows_recovery_needs()
        if not self.store.rows_before(before_s, keep):
            return  # nothing to roll: no process started (a start, a quiet period)
        proc = RollOverProcess(
            self.store.path, self.store.streams, self.archive, before_s=before_s, max_rowid=keep
        )

        def work() -> None:
            t0 = time.perf_counter()
            try:
                res = proc.start().wait()
                self._rolled.update(res.moved)
                if res.peak_rss_mb is not None:
                    self.rollover_peak_rss_mb = max(self.rollover_peak_rss_mb, res.peak_rss_mb)
                if res.error is not None:  # the rows stay in the store, the next roll takes them
                    log.error("roll-over into %s failed: %s", self.archive, res.error)
                    self.rollover_errors.append(res.error)
                    # stored with the next batch (this thread does not write the store)
                    detail = {"archive": str(self.archive), "error": res.error}
                    detail["moved"] = dict(res.moved)
                    self._roll_events.append((time.time(), "roll-over-failed", "monitor", detail))
                elif res.stopped:
                    log.info(
                        "roll-over into %s stopped after %d rows; the rest waits for the next",
                        self.archive,
                        sum(res.moved.values()),
                    )
            except Exception:  # pragma: no cover - the child could not even be started
                log.exception("roll-over into %s failed", self.archive)
            finally:
                self.rollover_s += time.perf_counter() - t0

        self._roller_proc = proc
        self._roller = threading.Thread(target=work, name="antmet-roll-over", daemon=True)
        self._roller.start()

    def _rows_recovery_needs(self) -> dict[str, int] | None:
        """The largest rowid per input stream a roll-over may move: the recovery re-reads
        the rows after the last checkpoint's marks, and the encoder block being filled
        before them (a roll-over period of 60 s cut that block at every boundary)."""
        marks = self._recovery.get("marks") if self.checkpoint_s > 0 else None
        if not marks:
            return None
        need = getattr(self.pipeline, "stored_inputs_needed", None)
        want = need() if callable(need) else {}
        return {s: int(m) - int(want.get(s, {}).get("n", 0)) for s, m in marks.items()}

    def _finish_roll(self) -> None:
        """At the stop: a roll-over still running after ``rollover_grace_s`` is asked to
        stop at its next chunk (the rest stays in the store for the next start)."""
        if self._roller is None:
            return
        self._roller.join(self.rollover_grace_s)
        if self._roller.is_alive():
            self._roller_proc.stop()
            self._roller.join()

    # ------------------------------------------------------------------ reporting

    def _counters(self) -> Counter[str]:
        """The sources' counters, summed (accepted, refused by reason, duplicates...)."""
        total: Counter[str] = Counter()
        for s in self.sources:
            total.update(getattr(s, "counters", {}))
        return total

    def rates(self) -> dict[str, Any]:
        """Counters for the status line and health: rates since the start, latency, refusals.

        Returns
        -------
        dict
        """
        el = max(time.time() - self.started_s, 1e-9)
        return {
            "uptime_s": el,
            "readings_per_s": sum(self.readings.values()) / el,
            "outputs_per_s": sum(self.outputs.values()) / el,
            "batches": self.batches,
            "latency_p50_ms": self.latency.quantile_ms(0.5),
            "latency_p99_ms": self.latency.quantile_ms(0.99),
            "counters": dict(self._counters()),
        }

    def summary(self) -> MonitorSummary:
        """The run so far.

        Returns
        -------
        MonitorSummary
        """
        refused = self._counters()
        return MonitorSummary(
            duration_s=time.time() - self.started_s,
            batches=self.batches,
            readings=dict(self.readings),
            outputs=dict(self.outputs),
            refused={k: v for k, v in refused.items() if k not in NOT_REFUSED},
            resent=int(refused.get("duplicate", 0) + refused.get("already-stored", 0)),
            events=self.events,
            latency_p50_ms=self.latency.quantile_ms(0.5),
            latency_p99_ms=self.latency.quantile_ms(0.99),
            stopped_by=self._stopped_by,
            archived=dict(self._rolled),
            rollover_s=self.rollover_s,
            rollover_peak_rss_mb=self.rollover_peak_rss_mb or None,
            rollover_errors=list(self.rollover_errors),
            rollover_latency_p50_ms=self.latency_rollover.quantile_ms(0.5),
            rollover_latency_p99_ms=self.latency_rollover.quantile_ms(0.99),
            snapshot=self.snapshot,
        )
