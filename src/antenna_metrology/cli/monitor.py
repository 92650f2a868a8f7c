"""``antmet monitor`` (the live service) and ``antmet export`` (rows out of its store)."""

from __future__ import annotations

import asyncio
import json
import logging
import math
import signal
import sys
import time
from pathlib import Path
from typing import Any

import click

from .common import EXIT_BAD_INPUT, Integer, Number, bad_input_exits, emit_json, listen_address

log = logging.getLogger("antenna_metrology")


class _JsonFormatter(logging.Formatter):
    """One JSON object per log record (``--log-json``)."""

    def format(self, record: logging.LogRecord) -> str:
        doc = {
            "t_s": record.created,
            "level": record.levelname.lower(),
            "logger": record.name,
            "message": record.getMessage(),
        }
        if record.exc_info:
            doc["exception"] = self.formatException(record.exc_info)
        return json.dumps(doc)


class _StatusLine:
    """A one-line status on a terminal, once a second: rates, latency, per-chain status."""

    def __init__(self, stream: Any):
        self.stream = stream
        self.last = 0.0

    def __call__(self, snapshot: dict[str, Any], monitor: Any) -> None:
        now = time.time()
        if now - self.last < 1.0:
            return
        self.last = now
        r = monitor.rates()
        chains = snapshot.get("chains", {})
        p99 = r["latency_p99_ms"]
        refused = sum(v for k, v in r["counters"].items() if k == "refused")
        text = (
            f"\r{r['uptime_s']:7.0f} s  in {r['readings_per_s']:8.0f}/s  out "
            f"{r['outputs_per_s']:6.0f}/s  p99 {'-' if p99 is None else f'{p99:.1f}'} ms  "
            f"refused {refused}  " + "  ".join(f"{k} {v}" for k, v in chains.items())
        )
        self.stream.write(text[:160].ljust(100))
        self.stream.flush()


def _pipeline(cfg, config_path: Path, state: dict[str, Any]):
    try:
        from ..pipeline.chains import Pipeline
    except ImportError as exc:  # pragma: no cover - arrives with the pipeline
        raise click.ClickException(f"the monitor's pipeline is not available: {exc}") from None
    return Pipeline.from_config(cfg, state=state, source_path=config_path, compiled_tracker=True)


@click.command()
@click.argument("config_path", metavar="CONFIG", type=click.Path(dir_okay=False, path_type=Path))
@click.argument("files", nargs=-1, type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--source",
    type=click.Choice(["twin", "replay", "tcp"]),
    default="twin",
    show_default=True,
    help="twin: the digital twin in real time; replay FILES; tcp: the line protocol.",
)
@click.option(
    "--store", "store_path", required=True, type=click.Path(dir_okay=False, path_type=Path)
)
@click.option(
    "--archive",
    "archive_dir",
    type=click.Path(file_okay=False, path_type=Path),
    help="Roll every finished UTC hour of the store into this archive "
    "[default: beside STORE, its name without the suffix + '-archive': "
    "monitor.db -> monitor-archive].",
)
@click.option(
    "--roll-over-every",
    "rollover_every_s",
    type=Number(60, 3600, unit="s"),
    default=3600.0,
    show_default=True,
    help="Roll the rows older than the last boundary of this period (a divisor of 3600 s) "
    "into the archive's hourly partitions: shorter keeps the store small.",
)
@click.option("--listen", default="127.0.0.1:7878", show_default=True, help="tcp: HOST:PORT.")
@click.option(
    "--speed",
    type=Number(0, lo_open=True),
    default=1.0,
    show_default=True,
    help="replay: times real time.",
)
@click.option("--as-fast-as-possible", "flat_out", is_flag=True, help="replay: no clock.")
@click.option(
    "--no-store-inputs",
    "no_store_inputs",
    is_flag=True,
    help="replay: store only the outputs (the files are kept elsewhere: an archive, an export).",
)
@click.option("--duration", type=Number(0, lo_open=True, unit="s"), help="Stop after (s).")
@click.option("--batch-ms", type=Number(1, 1000, unit="ms"), default=20.0, show_default=True)
@click.option(
    "--tango",
    "tango_instance",
    help="Also serve the TANGO device (docs/monitor.md), this server instance name.",
)
@click.option(
    "--tango-port",
    type=Integer(1, 65535),
    default=45450,
    show_default=True,
    help="Without TANGO_HOST: the device's port (no database; 127.0.0.1).",
)
@click.option(
    "--http",
    "http",
    help="Also serve the HTTP API and dashboard at HOST:PORT (127.0.0.1 if no host).",
)
@click.option(
    "--http-token-file",
    type=click.Path(dir_okay=False, path_type=Path),
    help="--http: the write token's file (mode 600); without, read-only.",
)
@click.option(
    "--fault",
    "faults",
    multiple=True,
    metavar="KIND:SENSOR@START_S[+DURATION_S]",
    help="twin: inject a fault (stuck, spike, step, drift, bitflip, lost) START_S after "
    "the start; repeatable.",
)
@click.option("--log-json", is_flag=True, help="Log records as JSON lines on stderr.")
@click.option("--json", "as_json", is_flag=True, help="Print the run's summary as JSON.")
def monitor(
    config_path: Path,
    files: tuple[Path, ...],
    source: str,
    store_path: Path,
    archive_dir: Path | None,
    rollover_every_s: float,
    listen: str,
    speed: float,
    flat_out: bool,
    no_store_inputs: bool,
    duration: float | None,
    batch_ms: float,
    tango_instance: str | None,
    tango_port: int,
    http: str | None,
    http_token_file: Path | None,
    faults: tuple[str, ...],
    log_json: bool,
    as_json: bool,
) -> None:
    """Run the measurement chains continuously on CONFIG, storing everything in --store.

    Stops at --duration, SIGINT or SIGTERM (the batch in progress is committed),
    or when a replay ends. Restarted on the same --store it resumes from its
    stored state. Network listeners bind 127.0.0.1 unless told otherwise.
    """
    from ..config import load_config
    from ..errors import InputError
    from ..pipeline.protocol import Vocabulary
    from ..pipeline.replay import ReplaySource
    from ..pipeline.tcp import TcpSource
    from ..service.monitor import INPUT_STREAMS, Monitor, rollover_period_s
    from ..service.store import Store

    if log_json:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(_JsonFormatter())
        root = logging.getLogger()
        root.handlers[:] = [handler]
        root.setLevel(logging.INFO)
    if files and source != "replay":
        click.echo(f"antmet: FILES are for --source replay (got --source {source})", err=True)
        sys.exit(EXIT_BAD_INPUT)
    if source == "replay" and not files:
        click.echo("antmet: --source replay needs the recorded FILES", err=True)
        sys.exit(EXIT_BAD_INPUT)
    if faults and source != "twin":
        click.echo(f"antmet: --fault is for --source twin (got --source {source})", err=True)
        sys.exit(EXIT_BAD_INPUT)
    if http_token_file is not None and not http:
        click.echo("antmet: --http-token-file needs --http HOST:PORT", err=True)
        sys.exit(EXIT_BAD_INPUT)
    with bad_input_exits():
        rollover_period_s(rollover_every_s)  # the Monitor's own check, before the store exists
    fault_list = [_fault(f) for f in faults]
    if http:
        from .dashboard import read_token

        with bad_input_exits():
            listen_address(http)
            read_token(http_token_file)  # refused here, before anything starts
    with bad_input_exits():
        cfg = load_config(config_path)
        if fault_list:  # a sensor the twin does not have: refused before the store exists
            voc = Vocabulary.from_config(cfg)
            chans = sorted(voc.encoder_channels)
            known = sorted(voc.detectors) + sorted(voc.gratings) + sorted(voc.temperature_sensors)
            known += chans + [f"{c}_counts" for c in chans]
            for _, sensor, _, _ in fault_list:
                if sensor not in known:
                    raise InputError(
                        f"--fault: no sensor {sensor!r} in {config_path}; expected one of {known}"
                    )
        lock_path = store_path.with_name(store_path.name + ".lock")
        fresh_lock = not lock_path.exists()
        lock = _lock_store(store_path)  # held until the process ends (kill -9 releases it)
        try:
            probe = Store(store_path, INPUT_STREAMS)  # the stored state, before the pipeline
        except InputError:
            # not a store (a CSV given as --store): leave no lock file beside it
            lock.close()
            if fresh_lock:
                lock_path.unlink(missing_ok=True)
            raise
        state = probe.state()
        probe.close()
        pipe = _pipeline(cfg, config_path, state)
        store = Store(store_path, {**INPUT_STREAMS, **pipe.output_streams})
        reader = None
        if source == "tcp":
            host, port = listen_address(listen)
            reader = Store(store_path, {**INPUT_STREAMS, **pipe.output_streams}, readonly=True)
            src: Any = TcpSource(
                Vocabulary.from_config(cfg),
                host=host,
                port=port,
                find=reader.find,
                last_seq=store.last_seq(),
            )
        elif source == "replay":
            src = ReplaySource(
                files,
                speed=None if flat_out else speed,
                last_seq=store.last_seq(),
                vocabulary=Vocabulary.from_config(cfg),
                store_inputs=not no_store_inputs,
                encoder_rate_hz=None if cfg.encoders is None else cfg.encoders.sample_rate_hz,
            )
        else:
            from ..pipeline.twin_source import TwinSource

            src = TwinSource.from_config(cfg, state=state, pipeline=pipe, faults=fault_list)
    if archive_dir is None:
        archive_dir = store_path.with_name(store_path.stem + "-archive")
    sinks = [_StatusLine(sys.stderr)] if sys.stderr.isatty() and not log_json else []
    mon = Monitor(
        pipe,
        [src],
        store,
        batch_s=batch_ms / 1e3,
        duration_s=duration,
        archive=archive_dir,
        rollover_every_s=rollover_every_s,
        sinks=sinks,
    )
    tango_proc = None
    if tango_instance:
        tango_proc = _spawn_tango(store_path, tango_instance, tango_port)
    http_proc = None
    if http:
        http_proc = _spawn_http(store_path, config_path, archive_dir, http, http_token_file)

    async def main() -> Any:
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, mon.stop, "signal")
        if source == "tcp":
            try:
                await src.start()
            except OSError as exc:
                from ..errors import InputError

                raise InputError(
                    f"--listen {listen}: cannot listen there ({exc.strerror or exc})"
                ) from None
            log.warning("listening on %s:%d", *src.address)
        return await mon.run()

    try:
        with bad_input_exits():
            summary = asyncio.run(main())
    finally:
        for proc in (tango_proc, http_proc):
            if proc is not None:
                proc.terminate()
                try:
                    proc.wait(timeout=5)
                except Exception:  # pragma: no cover - a server that does not stop
                    proc.kill()
        store.close()
        if reader is not None:
            reader.close()
    if sinks:
        sys.stderr.write("\n")
    doc = summary.as_dict()
    doc["store"] = str(store_path)
    doc["inputs_stored"] = not no_store_inputs
    if as_json:
        emit_json(doc)
    else:
        click.echo(_summary_text(doc))
    del lock
    if str(summary.stopped_by).startswith("bad input"):
        click.echo(f"antmet: error: {summary.stopped_by.removeprefix('bad input: ')}", err=True)
        sys.exit(EXIT_BAD_INPUT)
    if str(summary.stopped_by).startswith("error"):
        sys.exit(1)


def _lock_store(store_path: Path):
    """One monitor per store: an exclusive lock on ``STORE.lock`` (released at exit)."""
    import fcntl
    import os

    from ..errors import InputError

    store_path.parent.mkdir(parents=True, exist_ok=True)
    fh = open(store_path.with_name(store_path.name + ".lock"), "a+")
    try:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        fh.seek(0)
        other = fh.read().strip() or "?"
        fh.close()
        raise InputError(
            f"{store_path}: another monitor (pid {other}) is writing this store; stop it first "
            "or give another --store"
        ) from None
    fh.truncate(0)
    fh.write(str(os.getpid()))
    fh.flush()
    return fh


def _spawn_tango(store_path: Path, instance: str, port: int):
    """The device server beside the monitor, reading the same store (docs/monitor.md)."""
    import os
    import subprocess

    cmd = [sys.executable, "-m", "antenna_metrology.cli.main", "tango", "serve"]
    cmd += [str(store_path), "--instance", instance]
    if not os.environ.get("TANGO_HOST"):
        device = f"antmet/monitor/{instance}"
        cmd += ["--nodb", device, "--port", str(port)]
        log.warning("TANGO device: tango://127.0.0.1:%d/%s#dbase=no", port, device)
    log.info("starting the TANGO device server: %s", " ".join(cmd))
    return subprocess.Popen(cmd)


def _fault(text: str) -> tuple[str, str, float, float | None]:
    """``KIND:SENSOR@START_S[+DURATION_S]`` (--fault) as TwinSource's schedule entry."""
    from ..pipeline.twin_source import FAULT_KINDS

    what, at, when = text.partition("@")
    kind, colon, sensor = what.partition(":")
    start, plus, dur = when.partition("+")
    try:
        start_s = float(start)
        dur_s = float(dur) if plus else None
    except ValueError:
        start_s, dur_s = math.nan, None
    ok = colon and at and kind in FAULT_KINDS and sensor and math.isfinite(start_s) and start_s >= 0
    if not ok or (dur_s is not None and not (math.isfinite(dur_s) and dur_s > 0)):
        raise click.BadParameter(
            f"expected KIND:SENSOR@START_S[+DURATION_S] with KIND one of {list(FAULT_KINDS)}, "
            f"START_S >= 0 and DURATION_S > 0 (s), got {text!r}",
            param_hint="--fault",
        )
    return kind, sensor, start_s, dur_s


def _spawn_http(store_path: Path, config_path: Path, archive_dir: Path, http: str, token_file):
    """The HTTP API and dashboard beside the monitor, reading the same store."""
    import subprocess

    cmd = [sys.executable, "-m", "antenna_metrology.cli.main", "dashboard", str(store_path)]
    cmd += ["--config", str(config_path), "--archive", str(archive_dir), "--http", http]
    if token_file is not None:
        cmd += ["--http-token-file", str(token_file)]
    log.info("starting the HTTP server: %s", " ".join(cmd))
    return subprocess.Popen(cmd)


def _fmt(x: Any, digits: int = 1) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def _summary_text(doc: dict[str, Any]) -> str:
    lines = [
        f"monitor: {doc['duration_s']:.1f} s, {doc['batches']} batches, stopped by "
        f"{doc['stopped_by']}; store {doc['store']}",
        (
            "  readings stored: "
            if doc.get("inputs_stored", True)
            else "  readings taken (not stored: --no-store-inputs): "
        )
        + (", ".join(f"{k} {v}" for k, v in sorted(doc["readings"].items())) or "none"),
        "  outputs stored:  "
        + (", ".join(f"{k} {v}" for k, v in sorted(doc["outputs"].items())) or "none"),
        f"  latency arrival -> published: p50 {_fmt(doc['latency_p50_ms'])} ms, "
        f"p99 {_fmt(doc['latency_p99_ms'])} ms",
    ]
    if doc["refused"]:
        lines.append(
            "  refused input: " + ", ".join(f"{k} {v}" for k, v in sorted(doc["refused"].items()))
        )
    if doc.get("resent"):
        lines.append(
            f"  re-sent readings already stored (acknowledged, stored once): {doc['resent']}"
        )
    chains = (doc.get("snapshot") or {}).get("chains") or {}
    if chains:
        lines.append("  chains: " + ", ".join(f"{k} {v}" for k, v in chains.items()))
    if doc.get("archived"):
        lines.append(
            "  rolled into the archive: "
            + ", ".join(f"{k} {v}" for k, v in sorted(doc["archived"].items()))
            + f" ({doc.get('rollover_s', 0.0):.1f} s)"
        )
    for err in doc.get("rollover_errors") or []:
        lines.append(f"  roll-over FAILED (the rows stay in the store): {err}")
    return "\n".join(lines)


@click.command("export")
@click.argument("store_path", metavar="STORE", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--stream", help="One stream (a file with -o); default: every stream (a folder).")
@click.option("--since", help="Unix time or ISO 8601 (UTC if no zone); default: the start.")
@click.option("--until", help="Unix time or ISO 8601, exclusive; default: the end.")
@click.option("-o", "--output", required=True, type=click.Path(path_type=Path))
@click.option("--json", "as_json", is_flag=True)
def export(store_path, stream, since, until, output, as_json):
    """Rows of the monitor's STORE over a time range, as CSV or Parquet (by suffix).

    With --stream, -o is a file; without, -o is a folder receiving one Parquet file
    per stream that has rows.
    """
    from ..errors import InputError
    from ..io.archive import parse_time
    from ..io.formats import SCHEMAS
    from ..io.tables import write_table
    from ..service.monitor import INPUT_STREAMS
    from ..service.store import Store, StoreError

    with bad_input_exits():
        lo = None if since is None else parse_time(since, "--since")
        hi = None if until is None else parse_time(until, "--until")
        if lo is not None and hi is not None and lo >= hi:
            # as archive query: an empty range is a mistake, not an empty file to write
            raise InputError(f"--since ({since}) must be before --until ({until})")
        known = {**SCHEMAS, **INPUT_STREAMS, **_output_schemas()}
        probe = Store(store_path, {}, readonly=True)
        tables = probe.tables()
        probe.close()
        present = {t: known[t] for t in tables if t in known}
        if stream is not None and stream not in present:
            raise StoreError(f"{store_path}: no stream {stream!r}; the store has {sorted(present)}")
        if stream is None and output.suffix.lower() in (".csv", ".parquet", ".pq"):
            raise StoreError(
                f"-o {output}: a file holds one stream: give --stream (one of "
                f"{sorted(present)}), or -o a folder for all of them"
            )
        store = Store(store_path, present, readonly=True)
        written = {}
        for name in [stream] if stream else sorted(present):
            cols = store.read(name, since_s=lo, until_s=hi)
            if stream is None and len(cols["t_s"]) == 0:
                continue
            path = output if stream else output / f"{name}.parquet"
            write_table(path, present[name], cols)
            written[name] = {"rows": len(cols["t_s"]), "file": str(path)}
        store.close()
    doc = {"store": str(store_path), "since": since, "until": until, "streams": written}
    if as_json:
        emit_json(doc)
    else:
        for name, w in written.items():
            click.echo(f"{name}: {w['rows']} rows -> {w['file']}")
        if not written or not any(w["rows"] for w in written.values()):
            click.echo(
                "no rows in that range in the store (finished hours are rolled into the "
                "archive: antmet archive query ARCHIVE --stream ...)"
            )


def _output_schemas() -> dict[str, Any]:
    try:
        from ..pipeline.chains import OUTPUT_STREAMS
    except ImportError:  # pragma: no cover - arrives with the pipeline
        return {}
    return dict(OUTPUT_STREAMS)


@click.command("reprocess")
@click.argument("archive_dir", metavar="ARCHIVE", type=click.Path(file_okay=False, path_type=Path))
@click.argument("config_path", metavar="CONFIG", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--chain", required=True, type=click.Choice(["psd", "fbg", "encoders"]))
@click.option("--since", help="Unix time or ISO 8601 (UTC if no zone); default: the start.")
@click.option("--until", help="Unix time or ISO 8601, exclusive; default: the end.")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--workers",
    type=Integer(0, 256),
    default=2,
    show_default=True,
    help="Dask LocalCluster workers (processes); 0: run here without Dask.",
)
@click.option("--scheduler", help="Address of a running Dask scheduler (tcp://host:8786).")
@click.option("--json", "as_json", is_flag=True)
def reprocess(archive_dir, config_path, chain, since, until, output, workers, scheduler, as_json):
    """Run a chain over the hour partitions of ARCHIVE with Dask; write its results to -o.

    One task per hour of the chain's input stream: the same result on any number of
    workers, or on a cluster given by --scheduler (docs/monitor.md, "Reprocessing").
    """
    from ..pipeline.reprocess import reprocess as run

    with bad_input_exits():
        res = run(
            archive_dir,
            config_path,
            chain,
            output,
            since=since,
            until=until,
            workers=workers,
            scheduler=scheduler,
        )
    doc = res.as_dict()
    if as_json:
        emit_json(doc)
    else:
        where = res.scheduler or (f"{res.workers} local workers" if res.workers else "this process")
        click.echo(
            f"{chain}: {res.partitions} hour partition(s) on {where}, {res.rows} "
            f"row{'' if res.rows == 1 else 's'} -> "
            f"{res.output} in {res.wall_s:.1f} s"
        )
