"""``antmet``: command groups config, twin, data, psd, fbg, hexapod, encoders, archive, monitor."""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import click

from .. import __version__
from ..errors import InputError
from .common import (
    EXIT_BAD_INPUT,
    TABLE_OUT,
    TOML_OUT,
    bad_input_exits,
    emit_json,
    guard_outputs,
    internal_error,
    write_toml,
)
from .dashboard import dashboard as dashboard_command
from .demo import demo as demo_command
from .encoders import encoders as encoders_group
from .fbg import fbg as fbg_group
from .hexapod import hexapod as hexapod_group
from .monitor import export as export_command
from .monitor import monitor as monitor_command
from .monitor import reprocess as reprocess_command
from .pointing import pointing as pointing_group
from .psd import psd as psd_group
from .tango import tango as tango_group
from .twin_tools import compare as compare_command
from .twin_tools import twin_poses as twin_poses_command

log = logging.getLogger("antenna_metrology")


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, "--version", prog_name="antmet")
@click.option("-v", "--verbose", count=True, help="More log output on stderr (-v, -vv).")
def cli(verbose: int) -> None:
    """Structural metrology of large steerable radio telescopes.

    Every analysis command takes --json and then prints one JSON document on
    stdout. Bad input ends with one line per problem on stderr and exit code 2.
    """
    level = logging.WARNING - 10 * min(verbose, 2)
    logging.basicConfig(level=level, format="antmet: %(levelname)s: %(message)s")


# --------------------------------------------------------------------------- config


@cli.group()
def config() -> None:
    """Check metrology configuration files (docs/config.md)."""


@config.command("check")
@click.argument("file", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print a JSON document.")
def config_check(file: Path, as_json: bool) -> None:
    """Validate FILE; name every problem with its table and key.

    Each section is also compiled as the chains will use it (a schema-valid file
    whose geometry a chain cannot use is an error here, not at run time), and
    what is valid but weak is said as a warning (e.g. an FBG leg whose gratings
    have no redundancy, so that a faulty one cannot be detected).
    """
    from ..config import load_config

    with bad_input_exits():
        cfg = load_config(file)
        warnings = _compile_sections(cfg, file)
    summary = {
        "file": str(file),
        "valid": True,
        "telescope": cfg.telescope.name,
        "sections": cfg.sections(),
        "warnings": warnings,
    }
    if cfg.psd is not None:
        summary["psd"] = {"detectors": len(cfg.psd.detectors), "beams": len(cfg.psd.beams)}
    if cfg.fbg is not None:
        summary["fbg"] = {
            "legs": len(cfg.fbg.legs),
            "sensors": len(cfg.fbg.sensors),
            "temperature_sensors": len(cfg.fbg.temperature_sensors),
        }
    if cfg.encoders is not None:
        summary["encoders"] = {"channels": [k for k in "abcd" if getattr(cfg.encoders, k)]}
    if as_json:
        emit_json(summary)
    else:
        for w in warnings:
            click.echo(f"antmet: warning: {file}: {w}", err=True)
        click.echo(f"{file}: valid ({cfg.telescope.name}; sections: {', '.join(cfg.sections())})")


@config.command("merge")
@click.argument("base", type=click.Path(dir_okay=False, path_type=Path))
@click.argument(
    "fragments", nargs=-1, required=True, type=click.Path(dir_okay=False, path_type=Path)
)
@click.option("-o", "--output", required=True, type=TOML_OUT, help="The merged configuration.")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON document.")
def config_merge(base: Path, fragments: tuple[Path, ...], output: Path, as_json: bool) -> None:
    """Overlay FRAGMENTS (e.g. from fbg placement --propose -o, psd fit-beams -o) on BASE.

    Tables merge key by key; any other value of a fragment, arrays of tables such as
    [[fbg.sensors]] or [[psd.beams]] included, replaces the base's whole. The result is
    validated and compiled as by `config check` before it is written; comments of BASE
    are not kept (the fragments' header comments say where they came from).
    """
    from ..config.loader import merge_documents, parse_config, read_document

    with bad_input_exits():
        frags = [read_document(f) for f in fragments]  # each read once
        doc = merge_documents(read_document(base), *frags)
        sources = ", ".join(map(str, fragments))
        cfg = parse_config(doc, f"{base} + {sources}")
        warnings = _compile_sections(cfg, output)
        # what the fragments set: their tables' keys (fbg.sensors), or top-level values
        replaced = sorted(
            {
                f"{k}.{j}" if isinstance(v, dict) else k
                for frag in frags
                for k, v in frag.items()
                for j in (v if isinstance(v, dict) else [None])
            }
        )
        write_toml(output, doc, header=f"merged by antmet config merge: {base} + {sources}")
    if as_json:
        emit_json({"output": str(output), "replaced": replaced, "warnings": warnings})
        return
    for w in warnings:
        click.echo(f"antmet: warning: {output}: {w}", err=True)
    click.echo(
        f"{output}: valid ({cfg.telescope.name}; sections: {', '.join(cfg.sections())}); "
        f"from the fragments: {', '.join(replaced)}"
    )


def _compile_sections(cfg, file: Path) -> list[str]:
    """Build every chain's model from its section; return the warnings.

    Raises InputError naming the file and the section when a chain refuses it.
    """
    from .. import encoders, fbg, hexapod, psd
    from ..errors import InputError

    def _fbg(section) -> list[str]:
        fbg.SensorModel.from_config(section)
        return fbg.redundancy_warnings(fbg.PlatformModel.from_config(section))

    builders = {
        "psd": psd.Layout.from_config,
        "fbg": _fbg,
        "hexapod": hexapod.Hexapod.from_config,
        "encoders": encoders.EncoderSet.from_config,
    }
    warnings: list[str] = []
    for name, build in builders.items():
        section = getattr(cfg, name)
        if section is None:
            continue
        try:
            out = build(section)
        except InputError as exc:
            raise InputError(f"{file}: [{name}] {exc}") from None
        if isinstance(out, list):
            warnings += [f"[{name}] {w}" for w in out]
    return warnings


# --------------------------------------------------------------------------- twin


@cli.group()
def twin() -> None:
    """The digital twin: example set-ups and simulated sensors."""


twin.add_command(twin_poses_command)


@twin.command("init")
@click.argument("directory", type=click.Path(file_okay=False, path_type=Path))
@click.option("--force", is_flag=True, help="Overwrite existing files.")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON document.")
def twin_init(directory: Path, force: bool, as_json: bool) -> None:
    """Write the commented example configurations into DIRECTORY."""
    from ..config import EXAMPLES, write_examples

    try:
        paths = write_examples(directory, overwrite=force)
    except FileExistsError as exc:
        click.echo(f"antmet: error: {exc}", err=True)
        sys.exit(EXIT_BAD_INPUT)
    if as_json:
        emit_json({"written": [str(p) for p in paths]})
    else:
        for p in paths:
            click.echo(f"{p}  {EXAMPLES[p.stem]}")


# --------------------------------------------------------------------------- data


@cli.group()
def data() -> None:
    """Check data files against docs/formats.md."""


@data.command("check")
@click.argument(
    "kind",
    type=click.Choice(
        [
            "spots",
            "beams",
            "poses",
            "wavelengths",
            "temperatures",
            "encoders",
            "actuators",
            "strains",
            "elevations",
            "pitches",
            "legs",
        ]
    ),
)
@click.argument("file", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print a JSON document.")
def data_check(kind: str, file: Path, as_json: bool) -> None:
    """Validate FILE (CSV or Parquet) as a table of KIND.

    The file is read in chunks, by the same rules as the commands that stream
    it (rows in non-decreasing key order, e.g. ``frame`` or ``t_s``; duplicates
    found across chunks), so a file that passes here is accepted by them.
    """
    from ..io.formats import read_header, schema_for
    from ..io.tables import iter_table

    rows, columns = 0, []
    with bad_input_exits():  # a wide FBG table (t_s, <grating>_nm, ...) by its header
        for table in iter_table(file, schema_for(kind, read_header(file))):
            rows += len(table)
            columns = columns or list(table.columns)
    if as_json:
        emit_json(
            {"file": str(file), "kind": kind, "valid": True, "rows": rows, "columns": columns}
        )
    else:
        click.echo(
            f"{file}: valid {kind} table, {rows} row{'' if rows == 1 else 's'}, "
            f"columns {', '.join(columns)}"
        )


# --------------------------------------------------------------------------- chains


cli.add_command(monitor_command)
cli.add_command(dashboard_command)
cli.add_command(compare_command)
cli.add_command(export_command)
cli.add_command(reprocess_command)


# --------------------------------------------------------------------------- archive


def _duration_s(text: str | None) -> float | None:
    """``"1s"``, ``"250ms"``, ``"10min"``, ``"1h"``, ``"2d"`` or plain seconds."""
    import math
    import re

    from ..errors import InputError

    if text is None:
        return None
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][+-]?[0-9]+)?)\s*(ms|s|min|h|d)?\s*", text)
    if not m:
        raise InputError(f"--every: expected a duration such as 1s, 250ms, 10min, 1h; got {text!r}")
    scale = {"ms": 1e-3, "s": 1.0, None: 1.0, "min": 60.0, "h": 3600.0, "d": 86400.0}[m.group(2)]
    value = float(m.group(1)) * scale
    if not (math.isfinite(value) and value > 0):
        raise InputError(f"--every: expected a positive duration, got {text!r}")
    return value


@cli.group()
def archive() -> None:
    """The archive: Hive-partitioned Parquet per stream, queried with DuckDB (docs/formats.md)."""


@archive.command("import")
@click.argument("files", nargs=-1, required=True, type=click.Path(dir_okay=False, path_type=Path))
@click.option("--stream", required=True, help="The files' format: spots, poses, wavelengths, ...")
@click.option("--to", "to", required=True, type=click.Path(file_okay=False, path_type=Path))
@click.option(
    "--epoch",
    default="0",
    show_default=True,
    help="Unix time or ISO 8601 of the files' t_s = 0 (0: t_s are Unix seconds).",
)
@click.option("--json", "as_json", is_flag=True)
def archive_import(files, stream, to, epoch, as_json):
    """Add FILES (validated) to the archive at --to, split into UTC date/hour partitions."""
    from ..io.archive import import_files, parse_time

    with bad_input_exits():
        written = import_files(to, stream, files, epoch_s=parse_time(epoch, "--epoch"))
    doc = {"archive": str(to), "stream": stream, "files": len(files), "parts": len(written)}
    doc["written"] = [str(w) for w in written]
    if as_json:
        emit_json(doc)
    else:
        click.echo(f"{len(files)} file(s) into {len(written)} partition file(s) of {to}")


@archive.command("query")
@click.argument("archive_dir", type=click.Path(file_okay=False, path_type=Path))
@click.option("--stream", required=True)
@click.option("--since", help="Unix time or ISO 8601 (UTC if no zone); default: the start.")
@click.option("--until", help="Unix time or ISO 8601, exclusive; default: the end.")
@click.option("--every", help="Decimate into time buckets: 1s, 250ms, 10min, 1h.")
@click.option(
    "-o",
    "--output",
    type=TABLE_OUT,
    help="Write the rows (CSV or Parquet by suffix).",
)
@click.option("--json", "as_json", is_flag=True)
def archive_query(archive_dir, stream, since, until, every, output, as_json):
    """Rows of one stream over a time range, in time order (optionally decimated)."""
    from ..io.archive import query_archive

    with bad_input_exits():
        q = query_archive(archive_dir, stream, since=since, until=until, every_s=_duration_s(every))
        if output:
            _write_query(output, q.columns)
    doc = q.as_dict()
    doc["output"] = str(output) if output else None
    if as_json:
        emit_json(doc)
        return
    click.echo(
        f"{doc['rows']} rows of {stream} from {doc['files']} file(s)"
        + (f", {q.every_s:g} s buckets" if q.every_s else "")
    )
    rows = doc["first_rows"]
    for row in rows[:5]:
        click.echo("  " + ", ".join(_cell(k, v) for k, v in row.items()))
    if doc["rows"] > 5:
        click.echo(f"  ... {doc['rows'] - 5} more (-o FILE writes them all)")


def _cell(name: str, value) -> str:
    """One cell of a row on screen: times as UTC dates, numbers in engineering units."""
    import datetime as dt

    from .. import units

    if name == "t_s" and isinstance(value, int | float) and value == value:
        t = dt.datetime.fromtimestamp(float(value), dt.UTC)
        return f"t {t.isoformat(timespec='milliseconds').replace('+00:00', 'Z')}"
    if isinstance(value, float) and units.unit_of(name):
        return f"{name.rsplit('_', 1)[0]} {units.quantity(name, value)}"
    return f"{name}={value}"


def _write_query(path: Path, columns: dict) -> None:
    """The query's rows through the project's writer (atomic; CSV numbers in shortest
    round-trip text, text quoted only where it must be), under a schema of their own:
    a decimated query has columns (``n``) and NaN means no stored format has."""
    from ..io.tables import Column, TableSchema, write_table

    schema = TableSchema(
        "query result",
        tuple(
            Column(
                k,
                "str" if v.dtype == object else "int" if v.dtype.kind in "iu" else "float",
                nullable=True,
                finite=False,
            )
            for k, v in columns.items()
        ),
    )
    write_table(path, schema, columns)


cli.add_command(demo_command)
cli.add_command(psd_group)
cli.add_command(fbg_group)
cli.add_command(hexapod_group)
cli.add_command(encoders_group)
cli.add_command(pointing_group)
cli.add_command(tango_group)
guard_outputs(cli)  # no -o may name one of the command's inputs


def main(argv: list[str] | None = None) -> None:
    """Entry point of the ``antmet`` script."""
    try:
        cli.main(args=argv, prog_name="antmet", standalone_mode=True)
    except InputError as exc:  # pragma: no cover - commands catch their own
        click.echo(f"antmet: error: {exc}", err=True)
        sys.exit(EXIT_BAD_INPUT)
    except Exception as exc:  # the last resort: a bug, never the answer to bad input
        internal_error(exc)


if __name__ == "__main__":  # pragma: no cover
    main()
