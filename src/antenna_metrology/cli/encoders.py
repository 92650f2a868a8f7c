"""``antmet encoders ...``: the elevation mechanism on the command line."""

from __future__ import annotations

import tomllib
from pathlib import Path

import click

from ..units import angle_deg, duration_s, limited, number, quantity
from .common import (
    PLOT_OUT,
    TABLE_OUT,
    TOML_OUT,
    Integer,
    Number,
    OutputFile,
    bad_input_exits,
    config_section,
    emit_json,
    exit_refused,
    progress_steps,
    table_rows,
    write_toml,
)

#: ``--preset`` names: ``seed-lab`` is the example ``seed-elevation-lab`` (both accepted)
PRESETS = ("seed-lab", "seed-elevation-lab")

#: ``antmet encoders simulate`` warns above this many samples
LARGE_LOG_SAMPLES = 5_000_000


def _enc(config: Path | None, preset: str | None = None):
    from ..config import example_text, parse_config
    from ..encoders import EncoderSet
    from ..errors import ConfigError

    if config is None:
        if preset not in PRESETS:
            raise ConfigError("give --config CONFIG or --preset seed-lab")
        section = parse_config(tomllib.loads(example_text("seed-elevation-lab"))).encoders
    else:
        section = config_section(config, "encoders")
    return EncoderSet.from_config(section)


def _read_log(log: Path):
    from ..io import ENCODER_LOG, read_table

    return read_table(log, ENCODER_LOG)


#: rows per chunk read from a log (``--chunk-rows``)
CHUNK_ROWS = 65536


def _iter_log(log: Path, chunk_rows: int = CHUNK_ROWS):
    """The log's columns in chunks of at most ``chunk_rows`` rows (io's iter_table)."""
    from ..io import ENCODER_LOG
    from ..io.tables import iter_table

    for table in iter_table(log, ENCODER_LOG, chunk_rows=chunk_rows):
        yield table.columns


def _stream_log(log: Path, enc, chunk_rows: int = CHUNK_ROWS, on_commit=None, show=False):
    """The log analysed in chunks by an EncoderStream (bounded memory): its summary.
    ``on_commit`` receives each committed block's errors (a correction's accumulator);
    ``show``: a progress bar on a terminal over the log's rows."""
    from ..encoders import EncoderStream

    proc = EncoderStream(enc, source=str(log), on_commit=on_commit)
    rows = 0
    with progress_steps(show, lambda: table_rows(log), "analysing (rows read)") as bar:
        for columns in _iter_log(log, chunk_rows):
            rows += len(columns["t_s"])
            proc.process(columns)
            bar.update(len(columns["t_s"]))
    _no_rows(log, rows)
    proc.finish()
    return proc.summary()


def _no_rows(log: Path, rows: int) -> None:
    """A header-only log is bad input (exit 2), not a refused analysis."""
    from ..errors import InputError

    if rows == 0:
        raise InputError(f"{log}: no samples (header only?); nothing to analyse")


_CHUNK_OPTION = click.option(
    "--chunk-rows",
    type=Integer(1),
    default=CHUNK_ROWS,
    show_default=True,
    help="Rows read at a time (the analysis is the same for any value).",
)


@click.group()
def encoders() -> None:
    """Elevation mechanism: four encoders -> backlash and bearing errors -> correction."""


@encoders.command()
@click.option(
    "--preset",
    type=click.Choice(list(PRESETS)),
    default="seed-lab",
    show_default=True,
    help="The example seed-elevation-lab (seed-lab is its short name).",
)
@click.option(
    "--config",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Encoder configuration instead of the preset's.",
)
@click.option("--drive", type=click.Choice(["single", "dual"]), default="single", show_default=True)
@click.option(
    "--y1-mm",
    type=Number(-100, 100, unit="mm"),
    default=0.0,
    show_default=True,
    help="Bearing deviation.",
)
@click.option(
    "--y2-mm",
    type=Number(-100, 100, unit="mm"),
    default=0.0,
    show_default=True,
    help="Motor base shift (backlash).",
)
@click.option(
    "--speed-deg-s",
    type=Number(0, 90, lo_open=True, unit="deg/s"),
    default=1.0,
    show_default=True,
)
@click.option("--cycles", type=Integer(1), default=1, show_default=True)
@click.option("--seed", type=Integer(0), default=0, show_default=True)
@click.option("-o", "--output", type=TABLE_OUT, required=True)
@click.option("--json", "as_json", is_flag=True)
def simulate(preset, config, drive, y1_mm, y2_mm, speed_deg_s, cycles, seed, output, as_json):
    """The twin's four count streams (5 -> 90 deg at 1 deg/s, 1 s pause, back)."""
    from ..encoders import MechanismTwin, simulate_log
    from ..io import ENCODER_LOG, write_table

    with bad_input_exits():
        enc = _enc(config, preset)
        twin = MechanismTwin(drive=drive, y1_mm=y1_mm, y2_mm=y2_mm, speed_deg_s=speed_deg_s)
        cols, _ = simulate_log(enc, twin, cycles=cycles, seed=seed)
        write_table(output, ENCODER_LOG, cols)
    doc = {
        "output": str(output),
        "samples": int(cols["t_s"].size),
        "channels": [k[0] for k in cols if k.endswith("_counts")],
        "backlash_jmin_mm": twin.backlash_mm(enc),
    }
    if as_json:
        emit_json(doc)
    else:
        click.echo(f"{output}: {doc['samples']} samples, channels {', '.join(doc['channels'])}")
    if doc["samples"] > LARGE_LOG_SAMPLES:
        click.echo(
            f"antmet: warning: {doc['samples']:,} samples written ({speed_deg_s:g} deg/s over "
            f"{cycles} cycle(s) at {enc.sample_rate_hz:g} Hz)",
            err=True,
        )


@encoders.command()
@click.argument("log", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--config", type=click.Path(dir_okay=False, path_type=Path), required=True)
@click.option("--report", type=OutputFile((".html",)), help="HTML report.")
@click.option("--plot", type=PLOT_OUT, help="PNG of the hysteresis loops.")
@click.option("--json", "as_json", is_flag=True)
@_CHUNK_OPTION
def analyze(log, config, report, plot, as_json, chunk_rows):
    """Separate backlash (D-A), bearing (D-C) and second-motor (D-B) errors.

    The log is read and analysed in chunks (bounded memory, the result of a
    whole-log analysis; docs/encoders.md); --report and --plot need the whole
    log's arrays and read it at once. Exit 3 (refused) when no error could be
    separated (no good sample of D with another channel); the result is still
    printed.
    """
    from ..encoders import analyze_log

    with bad_input_exits():
        enc = _enc(config)
        if report or plot:
            an = analyze_log(_read_log(log).columns, enc, source=str(log))
        else:
            an = _stream_log(log, enc, chunk_rows, show=not as_json)
    if report or plot:
        from ..report.encoders import plot_hysteresis, write_report

        with bad_input_exits():
            if report:
                from ..report.html import run_metadata

                meta = run_metadata(config, parameters={"log": str(log)})
                write_report(
                    an,
                    report,
                    title=f"Elevation mechanism errors: {log.name}",
                    metadata=meta,
                    rate_hz=enc.sample_rate_hz,
                )
            if plot:
                plot_hysteresis(an, path=plot)
    doc = an.as_dict()
    if as_json:
        emit_json(doc)
        _refuse_if_empty(an)
        return
    for line in analysis_lines(doc, enc):
        click.echo(line)
    _refuse_if_empty(an)


def _stats(k: dict) -> str:
    """mean, std, max of one segment, each in arcsec or deg by its magnitude."""
    return (
        f"mean {angle_deg(k['mean_deg'])}  std {angle_deg(k['std_deg'])}  "
        f"max {angle_deg(k['max_deg'])}"
    )


def excluded_line(doc: dict) -> str:
    """How many samples the statistics left out, per error, and why (the issues' kinds)."""
    n, ex = doc["samples"], doc["excluded_samples"]
    if not ex:
        return f"{n} samples, none excluded"
    by_err = ", ".join(f"{k} {v}" for k, v in doc.get("excluded_samples_by_error", {}).items() if v)
    why: dict[str, int] = {}
    for i in doc["issues"]:
        if i.get("action") == "excluded":
            key = f"{i['kind']} on {i['channel']}"
            why[key] = why.get(key, 0) + int(i["samples"])
    reason = ", ".join(f"{k} {v}" for k, v in why.items()) or "their time or D is not usable"
    return (
        f"{n} samples, {ex} ({number(100.0 * ex / max(n, 1))} %) excluded from the statistics"
        + (f" (by error: {by_err})" if by_err else "")
        + f"; why (samples per issue): {reason}"
    )


def time_text(t_s: float, rate_hz: float) -> str:
    """A time in s to the sample (digits for one sample period, at least 4 significant)."""
    import math

    t, r = abs(float(t_s)), float(rate_hz)
    if not (math.isfinite(t) and t > 0 and math.isfinite(r) and r > 0):
        return quantity("t_s", t_s)
    # integer digits of t, plus the decimals of one sample period (0.01 s at 100 Hz)
    digits = math.floor(math.log10(t)) + 1 + max(math.ceil(math.log10(r) - 1e-9), 0)
    return quantity("t_s", t_s, digits=max(4, digits))


def issue_line(i: dict, rate_hz: float) -> str:
    """One issue for a person: kind, channel, times (s), samples, size, action."""
    if i.get("start_s") is None:
        when = f"samples {i['first_sample']}-{i['last_sample']}"
    elif i["end_s"] is None or i["end_s"] == i["start_s"]:
        when = time_text(i["start_s"], rate_hz)
    else:
        when = f"{time_text(i['start_s'], rate_hz)} - {time_text(i['end_s'], rate_hz)}"
    size = ""
    if i.get("size_counts") is not None:
        v = float(i["size_counts"])
        size = f", {int(v):+d} counts" if v.is_integer() else f", {number(v)} counts"
    delay = f", delay {duration_s(i['delay_s'])}" if i.get("delay_s") is not None else ""
    n = f"{i['samples']} sample{'s' if i['samples'] != 1 else ''}{size}{delay}"
    return f"  {i['kind']} on {i['channel']}: {when} ({n}), {i['action']}"


def analysis_lines(doc: dict, enc) -> list[str]:
    """What ``encoders analyze`` prints: each error's cycle statistics, the excluded
    samples with their reasons, the issues (the first 10, then "... N more") and notes."""
    from ..encoders import ERRORS

    out = []
    for name, (ch, _) in ERRORS.items():
        if name not in doc:
            if getattr(enc, ch) is not None:
                out.append(
                    f"{name:9s} not separated ({ch}_counts not in the log or no good sample)"
                )
            continue
        c = doc[name]["cycle"]
        if c["mean_deg"] is None:
            parts = [
                f"{kind} mean {angle_deg(doc[name][kind]['mean_deg'])} max "
                f"{angle_deg(doc[name][kind]['max_deg'])}"
                for kind in ("up", "down")
                if doc[name][kind]["mean_deg"] is not None
            ]
            out.append(
                f"{name:9s} no complete cycle"
                + (": " + ", ".join(parts) if parts else ": no moving sample")
            )
            continue
        out.append(f"{name:9s} {_stats(c)}")
    out.append(excluded_line(doc) + f"; {len(doc['issues'])} issues")
    shown = limited(
        [issue_line(i, enc.sample_rate_hz) for i in doc["issues"]],
        10,
        what="more issues (--json lists all)",
    )
    out += [x if x.startswith("  ") else f"  {x}" for x in shown]
    out += [f"  note: {note}" for note in doc["notes"]]
    return out


def _refuse_if_empty(an) -> None:
    """Exit 3 when no error could be separated (e.g. D stuck over the whole log)."""
    if not (an.errors_deg if hasattr(an, "errors_deg") else an.errors):
        exit_refused(
            "no error separated: no good sample of the reference D with another channel "
            "(see the issues)"
        )


@encoders.command("model")
@click.argument("log", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--config", type=click.Path(dir_okay=False, path_type=Path), required=True)
@click.option(
    "--error",
    "which",
    type=click.Choice(["bearing", "backlash", "motor_b"]),
    default="bearing",
    show_default=True,
    help="Which error to model (bearing: the shaft encoder C the control system reads).",
)
@click.option("--harmonics", type=Integer(1, 8), default=3, show_default=True)
@click.option("-o", "--output", type=TOML_OUT, required=True)
@click.option("--plot", type=PLOT_OUT, help="PNG of the correction.")
@click.option("--json", "as_json", is_flag=True)
@_CHUNK_OPTION
def model(log, config, which, harmonics, output, plot, as_json, chunk_rows):
    """Correction model: table and harmonic fit per direction, TPOINT IE/ECEC/ECES.

    The log is read and analysed in chunks, the fit accumulated block by block
    (bounded memory; --plot needs the whole log's arrays and reads it at once).
    """
    from ..encoders import CorrectionAccumulator, analyze_log, fit_correction
    from ..errors import InputError

    with bad_input_exits():
        enc = _enc(config)
        if plot:
            an = analyze_log(_read_log(log).columns, enc, source=str(log))
            if which not in an.errors_deg:
                raise InputError(f"{log}: the log has no {which} error (channel missing)")
            cm = fit_correction(an, which, harmonics=harmonics)
            from ..report.encoders import plot_correction

            plot_correction(cm, an, path=plot)
        else:
            acc = CorrectionAccumulator(which, harmonics)

            def feed(el, errors, segment):
                if which in errors:
                    acc.add(el, errors[which], segment)

            summary = _stream_log(log, enc, chunk_rows, on_commit=feed, show=not as_json)
            if which not in summary.errors:
                raise InputError(f"{log}: the log has no {which} error (channel missing)")
            ref = (summary.reference or {}).get("reference_deg", {}).get(which, 0.0)
            try:
                cm = acc.result(reference_deg=ref)
            except InputError as exc:  # "too few good pitch-down samples": of this log
                raise InputError(f"{log}: {exc}") from None
        missing = _non_finite(cm.as_dict())
        if missing:
            # review of issue 11: a NaN became None and tomli_w refused the file
            raise InputError(
                f"{log}: the log does not determine {', '.join(missing[:6])}"
                + (f" ... {len(missing) - 6} more" if len(missing) > 6 else "")
                + " (not finite): a correction needs both directions over the arc; "
                "no file written"
            )
        write_toml(
            output,
            {"correction": cm.as_dict()},
            header=f"Elevation correction from {log} ({which} = D - X); degrees unless "
            "the key says arcsec; [correction.labels] says what each array is.\n"
            "TPOINT terms: el_encoder = el - IE - ECEC cos(el) - ECES sin(el), el the "
            "true elevation (D read at t + its delay_s), C and D the raw readings "
            "(IE includes reference_deg);\ntpoint_sigma_arcsec: their block-robust "
            "standard errors, "
            "tpoint_correlation: their correlation (order IE, ECEC, ECES).",
        )
    doc = {"output": str(output), **{k: v for k, v in cm.as_dict().items() if k != "table"}}
    if as_json:
        emit_json(doc)
    else:
        tp, sg = cm.tpoint_arcsec, cm.tpoint_sigma_arcsec
        rms, rt = cm.residual_rms_deg, cm.round_trip_rms_arcsec
        terms = "  ".join(
            f"{k} {quantity('t_arcsec', tp[k], sg[k])}" for k in ("IE", "ECEC", "ECES")
        )
        click.echo(f"{output}: {terms} (± one standard error)")
        click.echo(
            f"  residual RMS after the harmonic model {angle_deg(rms['harmonic_up'])} up, "
            f"{angle_deg(rms['harmonic_down'])} down; the TPOINT formula applied to the log: "
            f"RMS {quantity('r_arcsec', rt['uncorrected'])} -> "
            f"{quantity('r_arcsec', rt['tpoint_applied'])}"
        )
    for w in cm.warnings:
        click.echo(f"antmet: warning: {w}", err=True)


def _non_finite(doc, path: str = "") -> list[str]:
    """Keys of a (nested) document whose numbers are NaN or infinite."""
    import math

    out: list[str] = []
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _non_finite(v, f"{path}.{k}" if path else str(k))
    elif isinstance(doc, (list, tuple)):
        bad = [i for i, v in enumerate(doc) if _non_finite(v)]
        if bad:
            out.append(f"{path}[{bad[0]}]" + (f" (+{len(bad) - 1} more)" if len(bad) > 1 else ""))
    elif isinstance(doc, float) and not math.isfinite(doc):
        out.append(path)
    return out


@encoders.command()
@click.argument("logs", nargs=-1, required=True, type=click.Path(dir_okay=False, path_type=Path))
@click.option("--config", type=click.Path(dir_okay=False, path_type=Path), required=True)
@click.option(
    "--baseline",
    type=Integer(),
    default=0,
    show_default=True,
    help="Index (0-based, in the order given) of the run the changes are relative to.",
)
@click.option("--plot", type=PLOT_OUT, help="PNG of the runs compared.")
@click.option("--json", "as_json", is_flag=True)
def compare(logs, config, baseline, plot, as_json):
    """One table over runs: cycle mean and max of each error, change in percent."""
    from ..encoders import analyze_log, compare_runs
    from ..errors import InputError

    with bad_input_exits():
        if not 0 <= baseline < len(logs):
            raise InputError(
                f"--baseline: expected a run index 0..{len(logs) - 1} (the logs in order), "
                f"got {baseline}"
            )
        seen = [str(p) for p in logs]
        dup = sorted({p for p in seen if seen.count(p) > 1})
        if dup:
            raise InputError(f"the same log given more than once: {dup}")
        enc = _enc(config)
        runs = {
            str(p): analyze_log(_read_log(p).columns, enc, source=str(p)).statistics() for p in logs
        }
        table = compare_runs(runs, str(logs[baseline]))
        if plot:
            from ..report.encoders import plot_comparison

            plot_comparison(table, path=plot)
    if as_json:
        emit_json(table.as_dict())
        return
    # one row per run, one column per statistic, one unit per column (the largest value
    # of the column chooses it; review 5: 0.2104 deg above 214.3 arcsec, as a line of text)
    from ..units import scale_for, unit_of

    keys = list(dict.fromkeys(k for r in table.rows for k in r if k != "run"))
    scales = {
        k: scale_for(unit_of(k), [r[k] for r in table.rows if r.get(k) is not None]) for k in keys
    }
    heads = [f"{k.rsplit('_', 1)[0]} ({scales[k].unit})" for k in keys]
    width = max(len(h) for h in heads) + 1

    def cell(r, k):
        v = r.get(k)
        return "-" if v is None else number(scales[k].values(v).item())

    # statistics as rows and runs as columns: ten statistics do not fit across a terminal
    runs = [str(r["run"]) for r in table.rows]
    col_w = max(12, *(len(x) + 2 for x in runs))
    click.echo(f"{'':{width}s}" + "".join(f"{x:>{col_w}s}" for x in runs))
    for k, h in zip(keys, heads, strict=True):
        click.echo(f"{h:{width}s}" + "".join(f"{cell(r, k):>{col_w}s}" for r in table.rows))
