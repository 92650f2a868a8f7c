"""The store's roll-over into the archive, in a process of its own.

The monitor's hourly roll-over (:meth:`antenna_metrology.service.store.Store.roll_over`)
reads rows back from SQLite, builds columns and writes Parquet: Python work that, in a
thread of the monitor, held the interpreter for tens of milliseconds at a time, so the
live batches waited (p99 latency 394 ms while 11 M rows rolled, 33 ms without), and the
memory it took stayed with the monitor's allocator (+47 % resident after one roll-over).
In a child process the batches only share the CPU and the store's write lock (one
short transaction per chunk), and the memory goes back with the process.

The child (``python -m antenna_metrology.service.roller``) reads its request, pickled,
on its standard input and answers one JSON line on its standard output. It stops
before its next chunk when asked (SIGTERM or SIGINT) or when its parent is gone (a
monitor killed with ``kill -9``): what is left stays in the store, whole, for the next
roll-over. An exclusive lock beside the store (``<store>.roll-over.lock``) keeps two
roll-overs of one store (an orphan finishing its chunk and the restarted monitor's) from
cutting the same rows into differently named part files.
"""

from __future__ import annotations

import fcntl
import json
import logging
import os
import pickle
import signal
import subprocess
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..io.tables import TableSchema

__all__ = ["RollOverProcess", "RollOverResult", "roll_over_locked"]

log = logging.getLogger(__name__)


@dataclass
class RollOverResult:
    """What a roll-over did.

    Attributes
    ----------
    moved : dict of str -> int
        Rows moved per stream.
    stopped : bool
        Asked to stop (or its parent gone) before the last chunk: rows remain.
    error : str or None
        Why it failed (the rows stay in the store), None when it did not.
    wall_s : float
        Its wall time (s), from the start of the process.
    peak_rss_mb : float or None
        The child's peak resident memory (MB; None: not measured).
    """

    moved: dict[str, int] = field(default_factory=dict)
    stopped: bool = False
    error: str | None = None
    wall_s: float = 0.0
    peak_rss_mb: float | None = None

    def as_dict(self) -> dict[str, Any]:
        return {
            "moved": dict(self.moved),
            "stopped": self.stopped,
            "error": self.error,
            "wall_s": self.wall_s,
            "peak_rss_mb": self.peak_rss_mb,
        }


def lock_path(store_path: str | Path) -> Path:
    """The roll-over lock file of a store (beside it)."""
    p = Path(store_path)
    return p.with_name(p.name + ".roll-over.lock")


def roll_over_locked(
    store_path: str | Path,
    streams: Mapping[str, TableSchema],
    archive: str | Path,
    *,
    before_s: float,
    chunk_rows: int = 50_000,
    pause_ratio: float = 1.0,
    should_stop: Any = None,
    max_rowid: Mapping[str, int] | None = None,
) -> RollOverResult:
    """Roll a store's rows before ``before_s`` into ``archive`` under the store's roll-over lock.

    Waits for a roll-over already holding the lock (an orphan of a killed monitor
    stops at its next chunk), then opens the store on a connection of its own.

    Returns
    -------
    RollOverResult
    """
    from .store import Store

    t0 = time.perf_counter()
    res = RollOverResult()
    lock = lock_path(store_path)
    with open(lock, "a+") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)  # released when the file closes, or the process ends
        try:
            stopped = [False]

            def stop() -> bool:
                if should_stop is not None and should_stop():
                    stopped[0] = True
                return stopped[0]

            store = Store(store_path, streams)
            try:
                res.moved = store.roll_over(
                    archive,
                    before_s=before_s,
                    chunk_rows=chunk_rows,
                    pause_ratio=pause_ratio,
                    should_stop=stop,
                    max_rowid=max_rowid,
                )
            finally:
                store.close()
            res.stopped = stopped[0]
        except Exception as exc:  # the rows stay in the store; the next roll-over takes them
            res.error = str(exc) or type(exc).__name__
            res.moved = dict(getattr(exc, "moved", {}))  # the streams that did roll
    res.wall_s = time.perf_counter() - t0
    return res


class RollOverProcess:
    """A roll-over in a child process; the caller waits for it in a thread of its own.

    Parameters
    ----------
    store_path : str or Path
    streams : mapping of str -> TableSchema
        The store's streams (as the monitor opened it).
    archive : str or Path
    before_s : float
        Unix seconds: rows with an earlier ``t_s`` move.
    chunk_rows, pause_ratio, max_rowid
        As :meth:`~antenna_metrology.service.store.Store.roll_over`.
    """

    def __init__(
        self,
        store_path: str | Path,
        streams: Mapping[str, TableSchema],
        archive: str | Path,
        *,
        before_s: float,
        chunk_rows: int = 50_000,
        pause_ratio: float = 1.0,
        max_rowid: Mapping[str, int] | None = None,
    ):
        self.request = {
            "max_rowid": None if max_rowid is None else {k: int(v) for k, v in max_rowid.items()},
            "store": str(store_path),
            "streams": dict(streams),
            "archive": str(archive),
            "before_s": float(before_s),
            "chunk_rows": int(chunk_rows),
            "pause_ratio": float(pause_ratio),
            "parent": os.getpid(),
        }
        self._proc: subprocess.Popen[bytes] | None = None

    def start(self) -> RollOverProcess:
        env = dict(os.environ)
        # the child imports this package the way the parent did (a checkout on PYTHONPATH)
        here = str(Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = os.pathsep.join(p for p in (here, env.get("PYTHONPATH")) if p)
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "antenna_metrology.service.roller"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            env=env,
            start_new_session=True,  # a terminal's Ctrl-C goes to the monitor, which asks
        )
        assert self._proc.stdin is not None
        self._proc.stdin.write(pickle.dumps(self.request))  # a few kB: within the pipe's buffer
        self._proc.stdin.close()
        self._proc.stdin = None  # sent: communicate() has nothing more to write
        return self

    @property
    def pid(self) -> int | None:
        return None if self._proc is None else self._proc.pid

    def stop(self) -> None:
        """Ask the child to stop before its next chunk."""
        if self._proc is not None and self._proc.poll() is None:
            self._proc.send_signal(signal.SIGTERM)

    def wait(self) -> RollOverResult:
        """Wait for the child's end (started if it was not) and read its answer."""
        if self._proc is None:
            self.start()
        assert self._proc is not None
        out, err = self._proc.communicate()
        lines = out.decode("utf-8", "replace").strip().splitlines()
        try:
            doc = json.loads(lines[-1])
            return RollOverResult(**doc)
        except (IndexError, ValueError, TypeError):
            tail = err.decode("utf-8", "replace").strip().splitlines()[-3:]
            return RollOverResult(
                error=f"the roll-over process ended with code {self._proc.returncode}"
                + (f": {' | '.join(tail)}" if tail else "")
            )


def _peak_rss_mb() -> float | None:
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:  # pragma: no cover - not Linux
        return None
    return None


def main() -> int:
    """The child: a pickled request on stdin, one JSON line on stdout."""
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    asked = [False]

    def on_signal(signum: int, frame: Any) -> None:
        asked[0] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    req = pickle.load(sys.stdin.buffer)
    parent = int(req["parent"])

    def should_stop() -> bool:
        return asked[0] or os.getppid() != parent  # the monitor stopping, or gone

    res = roll_over_locked(
        req["store"],
        req["streams"],
        req["archive"],
        before_s=req["before_s"],
        chunk_rows=req["chunk_rows"],
        pause_ratio=req["pause_ratio"],
        should_stop=should_stop,
        max_rowid=req.get("max_rowid"),
    )
    res.peak_rss_mb = _peak_rss_mb()
    sys.stdout.write(json.dumps(res.as_dict()) + "\n")
    sys.stdout.flush()
    return 0


if __name__ == "__main__":  # pragma: no cover - run as a child process
    sys.exit(main())
