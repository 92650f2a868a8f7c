"""Replay of recorded files (or an archive) as a live source, at real or accelerated speed.

Each file is read in chunks (:func:`antenna_metrology.io.tables.iter_table`), so a
night of 1 kHz data replays in bounded memory; rows of all files are released in
time order as the replay clock passes their ``t_s``. The clock runs ``speed``
times real time from the first row (``speed=None``: as fast as the monitor takes
them, one chunk per batch).

Times: a file whose ``t_s`` are Unix seconds (after 2000-01-01) keeps them, so
that a recorded night is stored and archived at its own dates; a file with
relative times (starting near 0) is shifted, with the other relative files (one
shift for all: they are one recording), to start at the replay's start, and the
shift is logged.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DataFormatError, InputError
from ..io.formats import ACTUATORS, ENCODER_LOG, FBG_WAVELENGTHS, SPOTS, TEMPERATURES
from ..io.tables import Table, TableSchema, iter_table
from .protocol import T_MAX_S
from .sources import Arrival, concat_columns

__all__ = ["ReplaySource", "detect_stream"]

log = logging.getLogger(__name__)

_EARLIEST_S = 946_684_800.0
_STREAMS: dict[str, TableSchema] = {
    "spots": SPOTS,
    "wavelengths": FBG_WAVELENGTHS,
    "temperatures": TEMPERATURES,
    "encoders": ENCODER_LOG,
    "actuators": ACTUATORS,
}


def _header(path: Path) -> list[str]:
    if path.suffix.lower() in (".parquet", ".pq"):
        import pyarrow.parquet as pq

        try:
            return [str(n) for n in pq.ParquetFile(path).schema_arrow.names]
        except Exception as exc:  # any unreadable file is the same error
            raise DataFormatError(f"{path}: not a readable Parquet file ({exc})") from None
    try:
        with open(path, encoding="utf-8-sig") as fh:
            return [h.strip().strip('"') for h in fh.readline().rstrip("\r\n").split(",")]
    except (OSError, UnicodeDecodeError) as exc:
        raise DataFormatError(f"{path}: cannot read its header ({exc})") from None


def detect_stream(path: str | Path) -> str:
    """Which input stream a recorded file holds, from its header.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    str
        ``spots``, ``wavelengths``, ``temperatures``, ``encoders`` or ``actuators``.

    Raises
    ------
    DataFormatError
        A missing file or a header of none of them.
    """
    p = Path(path)
    if not p.exists():
        raise DataFormatError(f"{p}: no such file")
    cols = set(_header(p))
    if "detector" in cols:
        return "spots"
    if "wavelength_nm" in cols:
        return "wavelengths"
    if "temperature_c" in cols:
        return "temperatures"
    if any(c.endswith("_counts") for c in cols):
        return "encoders"
    if any(f"l{i}_mm" in cols for i in range(1, 7)):
        if "command" in cols or "l1_target_mm" in cols:
            raise DataFormatError(
                f"{p}: the monitor's strut commands (its struts output), not the hexapod's "
                "readback of the lengths in force (an actuators table: t_s, l1_mm..l6_mm; "
                "docs/formats.md)"
            )
        return "actuators"
    raise DataFormatError(
        f"{p}: not a recording the monitor replays (spots, FBG wavelengths, temperatures, "
        f"an encoder log or the hexapod's actuator readback); its columns are {sorted(cols)}"
    )


class _File:
    def __init__(self, path: Path, chunk_rows: int):
        self.path = path
        self.stream = detect_stream(path)
        self.schema = _STREAMS[self.stream]
        self._chunks: Iterator[Table] = iter_table(path, self.schema, chunk_rows=chunk_rows)
        self.buf: dict[str, np.ndarray] | None = None
        self.row0 = 0  # rows of the file released so far
        self.shift_s: float | None = None
        self.done = False
        self._fill()

    def _fill(self) -> None:
        while self.buf is None or len(self.buf["t_s"]) == 0:
            try:
                t = next(self._chunks)
            except StopIteration:
                self.done = True
                self.buf = None
                return
            if len(t) == 0:
                continue
            self.buf = dict(t.columns)

    def first_t(self) -> float | None:
        return None if self.buf is None else float(self.buf["t_s"][0])

    def last_t(self) -> float:
        """The shifted time of the last row held (the end of the chunk)."""
        assert self.buf is not None and self.shift_s is not None  # set by ReplaySource.start
        return float(self.buf["t_s"][-1]) + self.shift_s

    def take(self, until_s: float | None) -> dict[str, np.ndarray] | None:
        """Rows with shifted t_s <= until_s from the buffered chunk (None: the whole chunk)."""
        if self.buf is None:
            return None
        assert self.shift_s is not None  # set by ReplaySource.start for a file with rows
        ts = self.buf["t_s"] + self.shift_s
        n = len(ts) if until_s is None else int(np.searchsorted(ts, until_s, side="right"))
        if until_s is not None and n < len(ts) and np.any(np.diff(ts[: n + 1]) < 0):
            n = len(ts)  # out of time order: release the chunk whole, the pipeline reports it
        if n == 0:
            return None
        out = {k: v[:n] for k, v in self.buf.items()}
        out["t_s"] = ts[:n]
        rest = {k: v[n:] for k, v in self.buf.items()}
        out["seq"] = np.arange(self.row0, self.row0 + n, dtype=np.int64)
        self.row0 += n
        self.buf = rest
        if len(rest["t_s"]) == 0:
            self.buf = None
            self._fill()
        return out


class ReplaySource:
    """Recorded files as a live source (the :class:`.sources.Source` interface).

    Parameters
    ----------
    files : sequence of str or Path
        Recordings (CSV or Parquet) of spots, FBG wavelengths, temperatures,
        encoder samples or the hexapod's actuator readback, in any mix; each in
        time order.
    speed : float or None
        Replay clock rate (1: real time); None: as fast as the monitor takes batches.
    chunk_rows : int
        Rows read from a file at a time (memory).
    last_seq : dict, optional
        ``(stream, source) -> seq`` already stored (a restart): those rows are
        skipped, so a replay interrupted and started again stores every row once.
        A file's ``source`` is ``replay:<file name>`` and ``seq`` its row index.
    vocabulary : antenna_metrology.pipeline.protocol.Vocabulary, optional
        The configured names: a file of a stream the configuration has no chain for,
        or a row naming a sensor it does not have, is refused (``InputError``) rather
        than stored.
    store_inputs : bool
        False: the monitor runs the pipeline on the rows but does not store them
        again (a replay of an archive or of an export, whose rows are kept there);
        only the outputs are stored. The rows released so far are then in the
        source's :meth:`state` (stored with every batch), so that a restart skips
        them (:meth:`resume`), and the monitor stores the pipeline's state with
        every batch (its recovery cannot re-read rows it did not store).
    encoder_rate_hz : float, optional
        The configured encoder sampling rate: an encoder log whose first chunk is
        sampled at another rate (or reversed, or stamped in ms) is refused at
        :meth:`start`, naming the file, as ``encoders analyze`` refuses it.
    """

    def __init__(
        self,
        files: Sequence[str | Path],
        *,
        speed: float | None = 1.0,
        chunk_rows: int = 65536,
        last_seq: dict[tuple[str, str], int] | None = None,
        vocabulary: Any = None,
        store_inputs: bool = True,
        encoder_rate_hz: float | None = None,
    ):
        if not files:
            raise InputError("replay: give at least one recorded file")
        if speed is not None and not (np.isfinite(speed) and speed > 0):
            raise InputError(f"replay speed: expected a positive finite factor, got {speed}")
        self.paths = [Path(f) for f in files]
        seen: dict[Path, Path] = {}
        for p in self.paths:
            key = p.resolve()
            if key in seen:  # its rows would be replayed, and stored, twice
                raise InputError(f"{p}: given twice (also as {seen[key]}); give each file once")
            seen[key] = p
        self.speed = speed
        self.chunk_rows = int(chunk_rows)
        self._files: list[_File] = []
        self._start_wall = 0.0
        self._start_t = 0.0
        self.finished = False
        self.counters: dict[str, int] = {}
        self._last_seq = dict(last_seq or {})
        self.vocabulary = vocabulary
        self.store_inputs = bool(store_inputs)
        self.encoder_rate_hz = encoder_rate_hz
        self._released: dict[str, int] = {}  # stream|source -> the last seq given

    @property
    def as_fast_as_possible(self) -> bool:
        """True without a clock (``speed=None``): the monitor does not wait between batches."""
        return self.speed is None

    def state(self) -> dict[str, Any]:
        """The rows released so far, when they are not stored (``store_inputs=False``).

        Returns
        -------
        dict
            ``{"replay_source": {"<stream>|<source>": last seq}}``, or ``{}`` when the
            rows are stored (a restart then finds them in the store).
        """
        if self.store_inputs:
            return {}
        return {"replay_source": dict(self._released)}

    def resume(self, state: dict[str, Any]) -> None:
        """Skip the rows a previous run released (its :meth:`state`, from the store).

        Parameters
        ----------
        state : dict
            The store's state (``Store.state()``).
        """
        for key, seq in ((state or {}).get("replay_source") or {}).items():
            stream, _, name = str(key).partition("|")
            k = (stream, name)
            self._last_seq[k] = max(self._last_seq.get(k, -1), int(seq))
            self._released[key] = max(self._released.get(key, -1), int(seq))

    async def start(self) -> None:
        """Open every file (its first chunk is read and checked now)."""
        self._files = [_File(p, self.chunk_rows) for p in self.paths]
        if self.vocabulary is not None:
            for f in self._files:
                if not self._known(f.stream):
                    raise InputError(
                        f"{f.path}: {f.stream}, but the configuration has no chain that reads "
                        "them (no names for them, or no [hexapod] for an actuators table): "
                        "nothing to replay it into"
                    )
        if self.encoder_rate_hz is not None:
            self._check_encoder_rates()
        self._start_wall = time.time()
        firsts = [(f, f.first_t()) for f in self._files if f.first_t() is not None]
        for f, t in firsts:
            if t >= T_MAX_S:
                raise InputError(
                    f"{f.path}: row 1, column 't_s': {t:.6g} is after 2200-01-01 as Unix "
                    "seconds; t_s is in seconds (milliseconds?)"
                )
        absolute = [t for _, t in firsts if t >= _EARLIEST_S]
        self._start_t = min(absolute) if absolute else self._start_wall
        # the files with relative times are one recording: one shift for all of them,
        # their earliest row to the replay's start (a file shifted to its own first row
        # moved an actuators table that starts at its first change, and the streams'
        # first samples, apart: review of issue 13)
        relative = [t for _, t in firsts if t < _EARLIEST_S]
        shift = self._start_t - min(relative) if relative else 0.0
        for f, t in firsts:
            f.shift_s = 0.0 if t >= _EARLIEST_S else shift
            if f.shift_s:
                log.info("%s: relative times shifted by %.3f s", f.path, f.shift_s)
        self.finished = all(f.done for f in self._files)

    def _check_encoder_rates(self) -> None:
        """An encoder log's sampling against the configuration, as ``encoders analyze``
        checks it (a 100 Hz log under a 1 kHz configuration, a reversed log, t_s in ms).

        Without it a replay gave elevations off by 0.005-0.09 deg and exit 0 (review of
        issue 11): the pipeline's encoder stream counts samples at the configured rate.
        The first chunk decides (its median step).
        """
        from ..encoders.analysis import check_time

        for f in self._files:
            if f.stream != "encoders" or f.buf is None or len(f.buf["t_s"]) < 3:
                continue
            try:
                check_time(f.buf["t_s"], float(self.encoder_rate_hz))
            except InputError as exc:
                raise InputError(f"{f.path}: {exc}") from None

    def _known(self, stream: str) -> frozenset[str]:
        v = self.vocabulary
        return {
            "spots": v.detectors,
            "wavelengths": v.gratings,
            "temperatures": v.temperature_sensors,
            "encoders": v.encoder_channels,
            "actuators": frozenset({"l1_mm"}) if v.actuators else frozenset(),
        }[stream]

    def _check_names(self, f: _File, cols: dict[str, np.ndarray]) -> None:
        if self.vocabulary is None or f.stream in ("encoders", "actuators"):
            return
        col = "detector" if f.stream == "spots" else "sensor"
        names = cols[col]
        known = self._known(f.stream)
        if set(names.tolist()) <= known:  # a set of the names: 20x faster than np.isin
            return
        bad = ~np.isin(names, np.array(sorted(known), dtype=object))
        if bad.any():
            i = int(np.argmax(bad))
            raise InputError(
                f"{f.path}: row {int(cols['seq'][i]) + 1}, column {col!r}: {names[i]!r} is not "
                f"in the configuration (expected one of {sorted(self._known(f.stream))})"
            )

    def drain_batch(self) -> Arrival:
        """The rows whose time the replay clock has passed (all files, per stream).

        Returns
        -------
        Arrival
        """
        now = time.time()
        if self.speed is None:
            # as fast as possible, yet in time order across the files: up to the earliest
            # end of the chunks they hold (that file is then emptied and reads its next)
            ends = [f.last_t() for f in self._files if f.buf is not None]
            until = min(ends) if ends else None
        else:
            until = self._start_t + (now - self._start_wall) * self.speed
        parts: dict[str, list[dict[str, np.ndarray]]] = {}
        for f in self._files:
            got = f.take(until)
            name = f"replay:{f.path.name}"
            done = self._last_seq.get((f.stream, name), -1)
            while got is not None:
                keep = got["seq"] > done  # stored before a restart: skipped
                if not keep.all():
                    self.counters["already-stored"] = self.counters.get("already-stored", 0) + int(
                        (~keep).sum()
                    )
                    got = {k: v[keep] for k, v in got.items()}
                self._check_names(f, got)
                got["source"] = np.full(len(got["t_s"]), name, dtype=object)
                got["arrived_s"] = np.full(len(got["t_s"]), now)
                if len(got["seq"]):
                    self._released[f"{f.stream}|{name}"] = int(got["seq"][-1])
                parts.setdefault(f.stream, []).append(got)
                if self.speed is None:
                    break  # one chunk's worth per file per batch when running flat out
                got = f.take(until)
        self.finished = all(f.done for f in self._files)
        return Arrival({stream: concat_columns(ps) for stream, ps in parts.items()})

    def confirm(self, arrival: Arrival, ok: bool, reason: str = "store failed") -> None:
        """Nothing to acknowledge: a replay's rows are re-read from the files after a restart.

        Parameters
        ----------
        arrival : Arrival
        ok : bool
        reason : str
        """

    async def close(self) -> None:
        """Release the files."""
        self._files = []

    def shifts(self) -> dict[str, Any]:
        """Per file, the time shift applied (s; 0 for Unix times).

        Returns
        -------
        dict of str -> float or None
        """
        return {str(f.path): f.shift_s for f in self._files}
