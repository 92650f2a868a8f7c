"""Reprocessing the archive: a chain run over its hour partitions, in parallel with Dask.

One task per hour partition of the chain's input stream (``stream=spots`` for
``psd``, ``stream=wavelengths`` (+ ``temperatures``) for ``fbg``,
``stream=encoders`` for ``encoders``): the task reads that hour's part files,
keeps the rows in ``[since, until)``, sorts them by time and runs the chain's
batch processor over them from the configuration's own starting state (a PSD
tracker starts with the rigid candidates; FBG strains from the configured
reference wavelengths; the encoder analysis from the hour's first rest). The
results are joined in time order and written with one
:class:`~antenna_metrology.io.tables.TableWriter`.

Because a task depends only on its partition, the result is the same whether
the tasks run in this process (``workers=0``), on a ``LocalCluster`` of any size
or on a remote cluster (``scheduler="tcp://host:8786"``): ``tests/pipeline/test_reprocess.py``
compares them row for row. Against a whole-night run of the same chain the
difference is what an hour boundary changes (stated per chain in docs/monitor.md).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..io.archive import _iso, parse_time, partition_start_s
from ..io.formats import SCHEMAS
from ..io.tables import TableSchema, TableWriter, read_table
from ..results import Result
from .sources import concat_columns

__all__ = ["CHAINS", "Partition", "ReprocessResult", "partitions", "reprocess"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Partition:
    """One hour of one stream in the archive.

    Attributes
    ----------
    stream : str
    start_s : float
        The hour's start (Unix seconds).
    files : tuple of str
        Its part files.
    """

    stream: str
    start_s: float
    files: tuple[str, ...]


@dataclass(frozen=True)
class _Chain:
    inputs: tuple[str, ...]  # the first is the stream that defines the partitions
    output: str  # the output format (SCHEMAS key)
    run: Callable[[Any, dict[str, dict[str, np.ndarray]]], dict[str, np.ndarray]]
    renumber: bool = False  # the chain numbers its frames from 0: continue across hours
    frames_cross: bool = False  # a frame's rows may straddle the hour: read the next hour too
    sequential: bool = False  # state carries from hour to hour: one task over all of them


def _run_psd(
    cfg: Any, data: dict[str, dict[str, np.ndarray]], start_s: float = -np.inf
) -> dict[str, np.ndarray]:
    """The defaults of ``antmet psd solve``: ML, tracking (rigid candidates at the first frame).

    A frame belongs to the hour of its first spot: the task holds the next hour's first
    rows too, keeps the frames that start in its hour, whole, and leaves the frames
    that started before it to the previous hour's task.
    """
    from ..psd import Layout, PoseProcessor, SpotFrames

    if cfg.psd is None:
        raise InputError("reprocess --chain psd: the configuration has no [psd] section")
    layout = Layout.from_config(cfg.psd)
    spots = data["spots"]
    order = np.lexsort((spots["t_s"], spots["frame"]))
    cols = {k: v[order] for k, v in spots.items()}
    frame = cols["frame"]
    first = np.r_[True, frame[1:] != frame[:-1]]
    begins = cols["t_s"][first][np.cumsum(first) - 1]  # each row's frame start time
    keep = (begins >= start_s) & (begins < start_s + 3600.0)
    cols = {k: v[keep] for k, v in cols.items()}
    if cols["frame"].size == 0:
        return None  # type: ignore[return-value]
    frames = SpotFrames.from_columns(layout, cols, source="archive")
    res = PoseProcessor(layout, method="ml", init="track").process_all(frames)
    return res.columns()


def _run_fbg(cfg: Any, data: dict[str, dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """``antmet fbg strain`` then ``fbg solve`` (their defaults) on one hour: platform poses."""
    from ..fbg import (
        PlatformModel,
        PlatformStream,
        SensorModel,
        StrainStream,
        propagate_noise,
        temperature_histories,
    )

    if cfg.fbg is None:
        raise InputError("reprocess --chain fbg: the configuration has no [fbg] section")
    section = cfg.fbg
    sensors = SensorModel.from_config(section)
    model = PlatformModel.from_config(section, "end-load")
    temps = None
    if "temperatures" in data and len(data["temperatures"]["t_s"]):
        t = data["temperatures"]
        temps = temperature_histories(t["t_s"], t["sensor"], t["temperature_c"])
    wl = data["wavelengths"]
    order = np.lexsort((wl["sensor"].astype(str), wl["t_s"]))
    stream = StrainStream(sensors, temperatures=temps, source="archive")
    a = stream.process(wl["t_s"][order], wl["sensor"][order], wl["wavelength_nm"][order])
    b = stream.finish()
    strains = {
        k: np.concatenate([a.strain_table()[k], b.strain_table()[k]]) for k in a.strain_table()
    }
    el = data.get("elevations")
    platform = PlatformStream(
        model,
        noise=propagate_noise(sensors, model),
        chi2_p_value=section.screening.chi2_p_value,
        strain_abs_max=sensors.strain_abs_max,
        elevation_t_s=None if el is None else el["t_s"],
        elevation_deg=None if el is None else el["elevation_deg"],
        elevation_bounds_deg=tuple(section.plausibility.elevation_deg),
        source="archive",
        run_chi2=False,  # a per-hour run test would differ from the night's: off, as live
    )
    parts = [
        platform.process(
            strains["t_s"], strains["sensor"], strains["strain"], strains["status"],
            strains["delta_t_k"],
        ),
        platform.finish(),
    ]  # fmt: skip
    tables = [p.poses_table() for p in parts if p is not None]
    return {k: np.concatenate([t[k] for t in tables]) for k in tables[0]}


def _run_encoders(cfg: Any, hours: Any) -> dict[str, Any]:
    """``antmet encoders analyze`` over every hour in order, one EncoderStream: the
    reference and the segments carry across hours, as in one analysis of the whole log."""
    from ..encoders import EncoderSet
    from ..encoders.stream import EncoderStream

    if cfg.encoders is None:
        raise InputError("reprocess --chain encoders: the configuration has no [encoders] section")
    stream = EncoderStream(EncoderSet.from_config(cfg.encoders), source="archive")
    first = None
    for cols in hours:
        if first is None and len(cols["t_s"]):
            first = float(cols["t_s"][0])
        stream.process(cols)
    if first is None:
        return None  # type: ignore[return-value]
    stream.finish()
    doc = stream.summary().as_dict()
    doc["t_s"] = first
    return doc


CHAINS: dict[str, _Chain] = {
    "psd": _Chain(("spots",), "poses", _run_psd, frames_cross=True),
    "fbg": _Chain(("wavelengths", "temperatures", "elevations"), "poses", _run_fbg, True),
    # the whole range's statistics document (JSON); its state carries from hour to hour
    "encoders": _Chain(("encoders",), "json", _run_encoders, sequential=True),
}


def partitions(
    archive: str | Path, stream: str, *, since_s: float | None, until_s: float | None
) -> list[Partition]:
    """The hour partitions of a stream that overlap ``[since_s, until_s)``, in time order.

    Parameters
    ----------
    archive : str or Path
    stream : str
    since_s, until_s : float or None

    Returns
    -------
    list of Partition
    """
    root = Path(archive) / f"stream={stream}"
    by_hour: dict[float, list[str]] = {}
    for f in sorted(root.glob("date=*/hour=*/*.parquet")):
        try:
            start = partition_start_s(f)
        except ValueError:
            raise InputError(f"{f}: not in the archive layout stream=/date=/hour=") from None
        if until_s is not None and start >= until_s:
            continue
        if since_s is not None and start + 3600.0 <= since_s:
            continue
        by_hour.setdefault(start, []).append(str(f))
    return [Partition(stream, s, tuple(by_hour[s])) for s in sorted(by_hour)]


def _read(files: list[str], schema: TableSchema, lo: float | None, hi: float | None):
    parts = [read_table(f, schema).columns for f in files]
    if not parts:
        return None
    cols = concat_columns(parts)
    keep = np.ones(len(cols["t_s"]), dtype=bool)
    if lo is not None:
        keep &= cols["t_s"] >= lo
    if hi is not None:
        keep &= cols["t_s"] < hi
    order = np.argsort(cols["t_s"][keep], kind="stable")
    return {n: v[keep][order] for n, v in cols.items()}


def run_partition(
    config_path: str,
    chain: str,
    part: Partition,
    companions: dict[str, tuple[str, ...]],
    since_s: float | None,
    until_s: float | None,
) -> dict[str, np.ndarray] | None:
    """One task: read one hour, run the chain, return its output columns (None: no rows).

    Parameters
    ----------
    config_path : str
        The configuration file (each worker loads it; a path, so a task is small).
    chain : str
        A key of :data:`CHAINS`.
    part : Partition
        The hour of the chain's first input stream.
    companions : dict of stream -> tuple of str
        Part files of the same hour of the chain's other input streams.
    since_s, until_s : float or None
        Rows outside are dropped.

    Returns
    -------
    dict of str -> ndarray or None
    """
    from ..config import load_config

    spec = CHAINS[chain]
    cfg = load_config(config_path)
    data = {}
    for stream in spec.inputs:
        files = list(part.files) if stream == part.stream else list(companions.get(stream, ()))
        lo, hi = since_s, until_s
        if stream == part.stream and spec.frames_cross:
            # the frames that end in the next hour, and those that began in the previous
            # one (to leave them to it): a frame lasts well under a minute
            files += list(companions.get("next", ())) + list(companions.get("prev", ()))
            cap_hi, cap_lo = part.start_s + 3600.0 + 60.0, part.start_s - 60.0
            hi = cap_hi if until_s is None else min(until_s, cap_hi)
            lo = cap_lo if since_s is None else max(since_s, cap_lo)
        got = _read(files, SCHEMAS[stream], lo, hi)
        if got is not None:
            data[stream] = got
    if spec.inputs[0] not in data or len(data[spec.inputs[0]]["t_s"]) == 0:
        return None
    if spec.frames_cross:
        return spec.run(cfg, data, part.start_s)
    return spec.run(cfg, data)


def run_sequential(
    config_path: str,
    chain: str,
    parts: list[Partition],
    since_s: float | None,
    until_s: float | None,
) -> dict[str, Any] | None:
    """One task over every hour in order (a chain whose state carries across hours).

    Parameters
    ----------
    config_path : str
    chain : str
    parts : list of Partition
        In time order.
    since_s, until_s : float or None

    Returns
    -------
    dict or None
    """
    from ..config import load_config

    spec = CHAINS[chain]
    cfg = load_config(config_path)
    schema = SCHEMAS[spec.inputs[0]]

    def hours():
        for p in parts:
            got = _read(list(p.files), schema, since_s, until_s)
            if got is not None and len(got["t_s"]):
                yield got

    return spec.run(cfg, hours())


@dataclass
class ReprocessResult(Result):
    """What :func:`reprocess` did.

    Attributes
    ----------
    chain : str
    output : str
        The file written.
    partitions : int
        Hour partitions processed.
    rows : int
        Output rows.
    workers : int
        Dask workers (0: in this process).
    scheduler : str or None
        The scheduler's address (a cluster of its own: None).
    wall_s : float
    per_partition_rows : list of int
    """

    chain: str
    output: str
    partitions: int
    rows: int
    workers: int
    scheduler: str | None
    wall_s: float
    per_partition_rows: list[int] = field(default_factory=list)


def reprocess(
    archive: str | Path,
    config_path: str | Path,
    chain: str,
    output: str | Path,
    *,
    since: str | float | None = None,
    until: str | float | None = None,
    workers: int = 2,
    scheduler: str | None = None,
) -> ReprocessResult:
    """Run ``chain`` over the archive's hour partitions and write its results to ``output``.

    Parameters
    ----------
    archive : str or Path
    config_path : str or Path
    chain : {"psd", "fbg", "encoders"}
    output : str or Path
        CSV or Parquet (by suffix) of poses for ``psd`` and ``fbg``; a JSON file of
        one statistics document per hour for ``encoders``.
    since, until : str or float, optional
        Unix seconds or ISO 8601.
    workers : int
        Workers of the ``LocalCluster`` started for the run (processes, one thread
        each); 0: no Dask, the tasks run here one after the other.
    scheduler : str, optional
        Address of an existing Dask scheduler; then ``workers`` is ignored.

    Returns
    -------
    ReprocessResult

    Raises
    ------
    InputError
        An unknown chain, no archive, nothing in the range, Dask not installed.
    """
    if chain not in CHAINS:
        raise InputError(f"unknown chain {chain!r}; expected one of {sorted(CHAINS)}")
    if not Path(archive).is_dir():
        raise InputError(f"{archive}: no such archive folder")
    lo = None if since is None else parse_time(since, "--since")
    hi = None if until is None else parse_time(until, "--until")
    if lo is not None and hi is not None and not lo < hi:
        raise InputError("--since must be before --until")
    spec = CHAINS[chain]
    parts = partitions(archive, spec.inputs[0], since_s=lo, until_s=hi)
    if not parts:
        raise InputError(
            f"{archive}: no {spec.inputs[0]} partitions in the range: nothing to reprocess"
        )
    companions = []
    for k, p in enumerate(parts):
        extra: dict[str, tuple[str, ...]] = {}
        for s in spec.inputs[1:]:
            same = partitions(archive, s, since_s=p.start_s, until_s=p.start_s + 3600.0)
            extra[s] = same[0].files if same else ()
        if spec.frames_cross and k + 1 < len(parts) and parts[k + 1].start_s == p.start_s + 3600:
            extra["next"] = parts[k + 1].files
        if spec.frames_cross and k > 0 and parts[k - 1].start_s == p.start_s - 3600:
            extra["prev"] = parts[k - 1].files
        companions.append(extra)
    cfg_path = str(Path(config_path).resolve())
    t0 = time.perf_counter()
    args = [(cfg_path, chain, p, c, lo, hi) for p, c in zip(parts, companions, strict=True)]
    address = None
    if spec.sequential:
        # the state of one hour is the start of the next: one task, here (no Dask)
        results = [run_sequential(cfg_path, chain, parts, lo, hi)]
        scheduler, workers = None, 0
    elif scheduler is None and workers <= 0:
        results = [run_partition(*a) for a in args]
    else:
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise InputError(
                "reprocessing on Dask needs the extra: pip install 'antenna-metrology[reprocess]'"
                " (or --workers 0 to run here without it)"
            ) from None
        logging.getLogger("distributed").setLevel(logging.WARNING)  # no INFO chatter on stderr
        if scheduler is not None:
            client = Client(scheduler, timeout="10s")
            cluster = None
        else:
            cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=":0",  # a free port: never a clash with another run
                silence_logs=logging.WARNING,
                host="127.0.0.1",
            )
            client = Client(cluster)
        try:
            address = scheduler
            futures = [client.submit(run_partition, *a, pure=False) for a in args]
            results = client.gather(futures)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    counts = []
    if spec.output == "json":
        import json

        from ..io.tables import atomic_write
        from ..results import jsonable

        doc = results[0]
        counts = [0 if doc is None else 1]
        text = json.dumps(
            jsonable(
                {
                    "chain": chain,
                    "hours": len(parts),
                    "first_hour": _iso(parts[0].start_s),
                    "last_hour": _iso(parts[-1].start_s),
                    "summary": doc,
                }
            ),
            indent=1,
        )
        atomic_write(output, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))
    else:
        out_schema = SCHEMAS[spec.output]
        with TableWriter(output, out_schema) as w:
            offset = 0
            for r in results:
                n = 0 if r is None else len(r["t_s"])
                counts.append(n)
                if n:
                    if spec.renumber:  # frames of an FBG solve are its instants, from 0
                        r = {**r, "frame": np.asarray(r["frame"]) + offset}
                    w.write(r)
                offset += n
    return ReprocessResult(
        chain=chain,
        output=str(output),
        partitions=len(parts),
        rows=int(sum(counts)),
        workers=0 if scheduler is None and workers <= 0 else workers,
        scheduler=address,
        wall_s=time.perf_counter() - t0,
        per_partition_rows=counts,
    )
