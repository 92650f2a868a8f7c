"""``antmet fbg ...``: the contact chain on the command line."""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from ..errors import InputError
from ..units import limited, number, quantity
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
    parse_range,
    pitch_option,
    progress,
    progress_steps,
    table_rows,
)


def _fbg(config: Path):
    return config_section(config, "fbg")


def _angles(text: str) -> np.ndarray:
    """``30,45,60`` or ``0:90:5`` (start:stop:step, stop included; ``90:0:5`` and
    ``90:0:-5`` run downwards): :func:`.common.parse_range` (finite; each command
    bounds its own)."""
    return parse_range(text, "--pitch-deg", unit="deg")


def _plot_path(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def _warn(lines) -> None:
    for line in lines:
        click.echo(f"antmet: warning: {line}", err=True)


@click.group()
def fbg() -> None:
    """Contact chain: FBG strains and iFEM -> fixed-platform pose."""


def _wavelength_scale_hint(lam_nm) -> str:
    """ "wavelengths look like micrometres (...); " or "" from the median reading."""
    lam = np.asarray(lam_nm, dtype=float)
    lam = lam[np.isfinite(lam)]
    if lam.size == 0:
        return ""
    v = float(np.median(np.abs(lam)))
    for scale, unit, fix in (
        (1e-9, "metres", "x 1e9"),
        (1e-3, "micrometres", "x 1000"),
        (1e3, "picometres", "/ 1000"),
    ):
        if 800 <= v / scale <= 1700:
            return f"wavelengths look like {unit} (median {v:g}; expected nm: {fix}); "
    return ""


def _header_of(path: Path) -> list[str]:
    """Column names of a CSV or Parquet table (for the wide/long detection)."""
    from ..errors import DataFormatError

    if not path.exists():
        raise DataFormatError(f"{path}: no such file")
    try:
        if path.suffix.lower() in (".parquet", ".pq"):
            import pyarrow.parquet as pq

            return [str(n) for n in pq.read_schema(path).names]
        with path.open("r", encoding="utf-8-sig", newline="") as f:
            return [h.strip().strip('"') for h in f.readline().rstrip("\r\n").split(",")]
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise DataFormatError(f"{path}: cannot read the header ({exc})") from None


_CHUNK = click.option(
    "--chunk-rows",
    type=Integer(1),
    default=None,
    help="Rows read at once (memory bound; the results do not depend on it). Default "
    "65536 for long tables, about 2.6e5 cells' worth for wide ones.",
)


def _chunk_rows(chunk_rows: int | None, n_columns: int) -> int:
    """The chunk size: given, or 65536 rows of a long table / ~2.6e5 cells of a wide one."""
    if chunk_rows is not None:
        return chunk_rows
    return 65536 if n_columns <= 8 else max(1024, (1 << 18) // n_columns)


def _read_temperatures(path: Path, sensors, chunk_rows: int):
    """Thermometer histories from a long or wide temperatures table (read whole: small)."""
    from ..fbg import temperature_histories
    from ..io import TEMPERATURES
    from ..io.formats import is_wide, temperatures_wide_schema, wide_names
    from ..io.tables import iter_table

    hdr = _header_of(path)
    if is_wide(hdr):
        names = [c.name for c in sensors.temperature if c.kind == "thermometer"]
        given = wide_names(hdr, "_c")
        schema = temperatures_wide_schema(names or given)
        parts = list(iter_table(path, schema, chunk_rows=chunk_rows))
        t = np.concatenate([p["t_s"] for p in parts])
        if t.size == 0:
            return None
        return {n: (t, np.concatenate([p[f"{n}_c"] for p in parts])) for n in (names or given)}
    parts = list(iter_table(path, TEMPERATURES, chunk_rows=chunk_rows))
    cols = {k: np.concatenate([p[k] for p in parts]) for k in ("t_s", "sensor", "temperature_c")}
    if cols["t_s"].size == 0:
        return None
    return temperature_histories(cols["t_s"], cols["sensor"], cols["temperature_c"])


def _check_thermometers(path: Path, temps: dict, sensors) -> None:
    """A thermometer id the configuration does not know is bad input (exit 2), as an
    unknown grating is: its rows were dropped silently and its gratings then had no
    temperature ("no-temperature" samples, NaN poses downstream)."""
    known = [c.name for c in sensors.temperature if c.kind == "thermometer"]
    unknown = [n for n in temps if n not in known]
    if unknown:
        wanted = sorted({c.temperature_sensor for c in sensors.strain if c.temperature_sensor})
        missing = [n for n in wanted if n in known and n not in temps]
        raise InputError(
            f"{path}: thermometer(s) {unknown} are not in the configuration (configured "
            f"thermometers: {known or 'none'})"
            + (f"; no readings of {missing}: misspelt ids?" if missing else "")
            + "; rename them in the file or add them to [[fbg.temperature_sensors]]"
        )


class _WideStrains:
    """Collects emitted long rows into whole instants of the wide strains table."""

    def __init__(self, per_instant: int, strain_names: tuple[str, ...]):
        self.per, self.names = per_instant, strain_names
        self.rest = None

    def take(self, s) -> dict | None:
        cols = {
            "t_s": s.t_s, "strain": s.strain, "status": s.status, "dt": s.delta_t_k,
            "is": s.is_strain_sensor,
        }  # fmt: skip
        if self.rest is not None:
            cols = {k: np.concatenate([self.rest[k], v]) for k, v in cols.items()}
        n = (cols["t_s"].size // self.per) * self.per
        self.rest = {k: v[n:] for k, v in cols.items()}
        if n == 0:
            return None
        k = cols["is"][:n]
        m = len(self.names)
        t = cols["t_s"][:n][k].reshape(-1, m)[:, 0]
        out = {"t_s": t}
        st = cols["strain"][:n][k].reshape(-1, m)
        ss = cols["status"][:n][k].reshape(-1, m)
        dd = cols["dt"][:n][k].reshape(-1, m)
        for i, name in enumerate(self.names):
            out[f"{name}_strain"] = st[:, i]
            out[f"{name}_status"] = ss[:, i]
            out[f"{name}_delta_t_k"] = dd[:, i]
        return out


@fbg.command()
@click.argument("config", type=click.Path(dir_okay=False, path_type=Path))
@click.argument("wavelengths", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--temperatures",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Thermometer readings (t_s, sensor, temperature_c; or wide: t_s, <sensor>_c).",
)
@click.option(
    "--reference",
    type=click.Choice(["config", "first"]),
    default="config",
    show_default=True,
    help="Reference wavelengths: the config's, or each sensor's first.",
)
@click.option(
    "--model",
    type=click.Choice(["bonded", "paper"]),
    default="bonded",
    show_default=True,
    help="Temperature compensation (docs/fbg.md).",
)
@click.option("-o", "--output", type=TABLE_OUT, required=True)
@_CHUNK
@click.option("--json", "as_json", is_flag=True)
def strain(config, wavelengths, temperatures, reference, model, output, chunk_rows, as_json):
    """Bragg wavelengths -> strains with temperature compensation (Eq. 16, 19).

    Long (t_s, sensor, wavelength_nm) or wide (t_s, <grating>_nm) input, read in
    chunks; a wide input gives the wide strains table (docs/formats.md).
    """
    from ..fbg import SensorModel, StrainStream
    from ..io import FBG_WAVELENGTHS, STRAINS
    from ..io.formats import fbg_strains_wide_schema, fbg_wide_schema, is_wide
    from ..io.tables import TableWriter, iter_table

    with bad_input_exits():
        sensors = SensorModel.from_config(_fbg(config))
        wide = is_wide(_header_of(wavelengths))
        gratings = sensors.strain_names + tuple(
            c.name for c in sensors.temperature if c.kind == "fbg"
        )
        schema = fbg_wide_schema(gratings) if wide else FBG_WAVELENGTHS
        chunk_rows = _chunk_rows(chunk_rows, len(schema.columns))
        temps = _read_temperatures(temperatures, sensors, chunk_rows) if temperatures else None
        if temps:
            _check_thermometers(temperatures, temps, sensors)
        needs = sorted(
            {c.temperature_sensor for c in sensors.strain if c.temperature_sensor}
            - {c.name for c in sensors.temperature if c.kind == "fbg"}
        )
        if needs and not temps:
            raise InputError(
                f"the strain sensors are compensated by thermometer(s) {needs} and no "
                "temperature readings were given: give --temperatures (t_s, sensor, "
                "temperature_c) or configure FBG temperature sensors"
            )
        stream = StrainStream(
            sensors, temperatures=temps, reference=reference, model=model, source=str(wavelengths)
        )
        out_schema = fbg_strains_wide_schema(sensors.strain_names) if wide else STRAINS
        counts: dict[str, int] = {}
        n_rows = 0
        hint_lam: list[float] = []
        collect = _WideStrains(len(gratings), sensors.strain_names) if wide else None

        pending: list[dict] = []
        pending_rows = [0]

        def put(s, w, last_call: bool = False) -> None:
            from collections import Counter

            st = s.status[s.is_strain_sensor]
            ok = st == "ok"  # the common case by one comparison, the rest counted
            n_ok = int(ok.sum())
            if n_ok:
                counts["ok"] = counts.get("ok", 0) + n_ok
            for k, v in Counter(st[~ok].tolist()).items():
                counts[k] = counts.get(k, 0) + v
            cols = collect.take(s) if collect is not None else s.strain_table()
            if cols is not None and len(cols["t_s"]):
                pending.append(cols)
                pending_rows[0] += len(cols["t_s"])
            if pending and (pending_rows[0] >= chunk_rows or last_call):
                # row groups of a whole chunk (the stream emits uneven pieces): a
                # reader's chunks then fill (iter_table reads the statuses as dictionaries)
                w.write(
                    pending[0]
                    if len(pending) == 1
                    else {k: np.concatenate([p[k] for p in pending]) for k in pending[0]}
                )
                pending.clear()
                pending_rows[0] = 0

        with (
            TableWriter(output, out_schema) as w,
            progress_steps(
                not as_json, lambda: table_rows(wavelengths), "converting (rows read)"
            ) as bar,
        ):
            for chunk in iter_table(wavelengths, schema, chunk_rows=chunk_rows):
                n_rows += len(chunk)
                bar.update(len(chunk))
                if wide:
                    lam = np.column_stack([chunk[f"{g}_nm"] for g in gratings])
                    res = stream.process_wide(chunk["t_s"], lam, gratings)
                    if len(hint_lam) < 1000:
                        hint_lam += lam.ravel()[:1000].tolist()
                else:
                    res = stream.process(chunk["t_s"], chunk["sensor"], chunk["wavelength_nm"])
                    if len(hint_lam) < 1000:
                        hint_lam += chunk["wavelength_nm"][:1000].tolist()
                put(res, w)
            if n_rows == 0:
                raise InputError(f"{wavelengths}: no rows (header only?); nothing to convert")
            last = stream.finish()
            put(last, w, last_call=True)
            if not (counts.get("ok", 0) or counts.get("step", 0)):
                raise InputError(
                    f"{wavelengths}: no usable strain sample "
                    f"({dict(sorted(counts.items()))}); "
                    + _wavelength_scale_hint(hint_lam)
                    + "check --temperatures and the configured temperature sensors"
                )
    _warn(last.notes)
    counts = dict(sorted(counts.items()))
    n = sum(counts.values())
    if as_json:
        emit_json({"output": str(output), "samples": n, "statuses": counts})
    else:
        click.echo(
            f"{output}: {n} strain samples: " + ", ".join(f"{k} {v}" for k, v in counts.items())
        )


@fbg.command()
@click.argument("config", type=click.Path(dir_okay=False, path_type=Path))
@click.argument("strains", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "-o",
    "--output",
    type=TABLE_OUT,
    help="Platform displacement per time (poses format).",
)
@click.option(
    "--legs",
    "legs_out",
    type=TABLE_OUT,
    help="End-node displacement of every leg.",
)
@click.option(
    "--pitches",
    "--elevations",
    "elevations",
    type=click.Path(dir_okay=False, path_type=Path),
    help="t_s, pitch_deg (from the zenith: 90 - elevation; docs/conventions.md): accounts "
    "for the legs' own weight (docs/fbg.md). A file with the old column name "
    "elevation_deg (which held the pitch) is read as before, with a warning.",
)
@click.option(
    "--strain-model",
    type=click.Choice(["end-load", "station"]),
    default="end-load",
    show_default=True,
)
@click.option(
    "--plot",
    type=PLOT_OUT,
    help="PNG: strains per leg, leg deflection and platform displacement (docs/fbg.md); "
    "keeps every frame in memory.",
)
@click.option(
    "--report",
    type=OutputFile((".html",)),
    help="Self-contained HTML report: run metadata, the pose per frame with sigma, status "
    "counts, strain and deflection plots, data issues; keeps every frame in memory.",
)
@click.option(
    "--no-run-chi2",
    "no_run_chi2",
    is_flag=True,
    help="Skip the run chi2 (the per-leg chi2 summed over the frames, for persistent "
    "faults: calibration bias, slow drift); docs/fbg.md.",
)
@_CHUNK
@click.option("--json", "as_json", is_flag=True)
def solve(
    config, strains, output, legs_out, elevations, strain_model, plot, report, no_run_chi2,
    chunk_rows, as_json,
):  # fmt: skip
    """Strains -> legs' end nodes -> the fixed platform's shift (Eq. 18) and 6-DOF pose.

    Long or wide strains (docs/formats.md), read in chunks; with the run chi2 on
    and a leg that can test it, the file is read twice (the run's sums first).
    """
    import contextlib

    from ..fbg import PlatformModel, PlatformStream, SensorModel, propagate_noise
    from ..fbg.solve import _run_eligible
    from ..io import LEG_DISPLACEMENTS, POSES, STRAINS
    from ..io.formats import fbg_strains_wide_schema, is_wide
    from ..io.tables import TableWriter, iter_table

    with bad_input_exits():
        section = _fbg(config)
        model = PlatformModel.from_config(section, strain_model)
        sensors = SensorModel.from_config(section)
        wide = is_wide(_header_of(strains))
        names = model.sensor_names
        schema = fbg_strains_wide_schema(names) if wide else STRAINS
        chunk_rows = _chunk_rows(chunk_rows, len(schema.columns))
        el = _read_pitches(elevations) if elevations else None
        noise = propagate_noise(sensors, model)
        kw = dict(
            noise=noise, chi2_p_value=section.screening.chi2_p_value,
            strain_abs_max=sensors.strain_abs_max,
            elevation_t_s=None if el is None else el["t_s"],
            elevation_deg=None if el is None else el["pitch_deg"],
            elevation_bounds_deg=tuple(section.plausibility.elevation_deg),
            source=str(strains), elevation_source=str(elevations), run_chi2=not no_run_chi2,
        )  # fmt: skip

        def feed(stream, chunk):
            if wide:
                eps = np.column_stack([chunk[f"{g}_strain"] for g in names])
                st = np.column_stack([chunk[f"{g}_status"] for g in names])
                usable = st == "ok"
                rest = ~usable
                if rest.any():  # object cells: the second comparison only where needed
                    usable[rest] = st[rest] == "step"
                eps = np.where(usable, eps, np.nan)
                dt = None
                have = [f"{g}_delta_t_k" in chunk for g in names]
                if any(have) and not all(have):  # all or none (docs/formats.md)
                    missing = [f"{g}_delta_t_k" for g, h in zip(names, have, strict=True) if not h]
                    more = f" ... {len(missing) - 4} more" if len(missing) > 4 else ""
                    raise InputError(
                        f"{strains}: the <grating>_delta_t_k columns are all or none; missing "
                        f"{missing[:4]}{more}"
                    )
                if all(have):
                    dt = np.column_stack([chunk[f"{g}_delta_t_k"] for g in names])
                return stream.process_frames(chunk["t_s"], eps, dt), bool(usable.any())
            ok = bool(np.isin(chunk["status"], ("ok", "step")).any())
            return stream.process(
                chunk["t_s"], chunk["sensor"], chunk["strain"], chunk["status"],
                chunk["delta_t_k"] if "delta_t_k" in chunk else None,
            ), ok  # fmt: skip

        decision = None
        two_pass = not no_run_chi2 and any(
            _run_eligible(leg, np.ones((1, len(leg.sensor_names)), bool)) for leg in model.legs
        )
        stack_bar = contextlib.ExitStack()  # closed with the writers below
        bar = stack_bar.enter_context(
            progress_steps(
                not as_json,
                lambda: table_rows(strains) * (2 if two_pass else 1),
                "solving (rows read)",
            )
        )
        if two_pass:
            first = PlatformStream(model, stats_only=True, **kw)
            for chunk in iter_table(strains, schema, chunk_rows=chunk_rows):
                feed(first, chunk)
                bar.update(len(chunk))
            first.finish()
            decision = first.decision()
        stream = PlatformStream(model, run_decision=decision, **kw)
        summary = _SolveSummary(model, keep_all=bool(plot or report))
        n_rows, any_usable = 0, False
        with contextlib.ExitStack() as stack:
            stack.enter_context(stack_bar)
            w_pose = stack.enter_context(TableWriter(output, POSES)) if output else None
            w_legs = (
                stack.enter_context(TableWriter(legs_out, LEG_DISPLACEMENTS)) if legs_out else None
            )

            def put(res):
                if res is None:
                    return
                summary.add(res)
                if w_pose is not None:
                    w_pose.write(res.poses_table())
                if w_legs is not None:
                    w_legs.write(res.legs_table())

            for chunk in iter_table(strains, schema, chunk_rows=chunk_rows):
                n_rows += len(chunk)
                bar.update(len(chunk))
                res, ok = feed(stream, chunk)
                any_usable |= ok
                put(res)
            if n_rows == 0:
                raise InputError(f"{strains}: no rows (header only?); nothing to solve")
            if not any_usable:
                seen = summary.input_statuses(strains, schema)
                raise InputError(
                    f"{strains}: no usable strain (statuses {seen}); "
                    "for no-temperature give --temperatures to 'fbg strain' or configure FBG "
                    "temperature sensors"
                )
            put(stream.finish())
        res = summary.result()
        notes = stream.notes()
        if (plot or report) and res is not None:
            from ..report.fbg import plot_solution, write_report

            el_at = None
            if el is not None:
                from ..fbg.solve import _elevation_at

                el_at = _elevation_at(res.t_s, el["t_s"], el["pitch_deg"], str(elevations))
            kw_p = {} if el_at is None else {"x": el_at, "x_label": "pitch (deg)"}
            if plot:
                plot_solution(model, res, path=_plot_path(plot), **kw_p)
            if report:
                from ..report.html import run_metadata

                meta = run_metadata(
                    config,
                    parameters={
                        "strains": str(strains),
                        "pitches": str(elevations)
                        if elevations
                        else "none (self-weight not modelled)",
                        "strain model": strain_model,
                        "run chi2": "off" if no_run_chi2 else "on",
                    },
                )
                write_report(model, res, _plot_path(report), metadata=meta, notes=notes, **kw_p)
    _warn(notes)
    counts = summary.counts
    doc = {
        "frames": summary.n_frames,
        "statuses": counts,
        "frames_with_degraded_leg": summary.degraded_leg_frames,
        "degraded_legs": summary.degraded_legs,
        "self_weight": summary.self_weight,
        "thermal": summary.thermal,
        "notes": notes,
        "legs": {
            leg.name: {"condition": leg.condition(), "redundancy": leg.redundancy()}
            for leg in model.legs
        },
    }
    if summary.n_frames <= 100:
        doc["platform"] = summary.frames
    if plot:
        doc["plot"] = str(plot)
    if report:
        doc["report"] = str(report)
    if as_json:
        emit_json(doc)
    else:
        click.echo(summary.count_text())
        for line in limited(
            summary.lines,
            SHOWN_FRAMES,
            what="more frames (-o writes every frame, --json the first 100)",
            total=summary.n_frames,
        ):
            click.echo(line)
        if plot:
            click.echo(f"plot: {plot}")
        if report:
            click.echo(f"report: {report}")
    if summary.n_frames and not summary.any_pose:
        # computed, but no frame gave a pose: say which legs failed, as a refusal
        from .common import exit_refused

        legs = "; ".join(f"{k}: {', '.join(sorted(v))}" for k, v in summary.bad_legs.items() if v)
        exit_refused(f"no frame gave a platform pose ({legs or 'see the statuses'})")


#: frames ``fbg solve`` prints (the rest are counted: "... N more frames")
SHOWN_FRAMES = 10

_SHIFT_FIELDS = ("x_mm", "y_mm", "z_mm")


def frame_lines(res, i: int) -> str:
    """One frame of ``fbg solve`` for a person: the Eq. 18 mean end-node shift and the
    platform's 6-DOF pose, each with its one-sigma, in engineering units (two lines)."""
    from ..units import pose, quantity

    shift = pose(res.mean_end_shift_mm[i], res.mean_end_shift_sigma_mm[i], fields=_SHIFT_FIELDS)
    rigid = pose(res.platform_displacement[i], res.platform_displacement_sigma[i])
    return (
        f"  t {quantity('t_s', res.t_s[i])} ({res.status[i]}): mean end-node shift "
        f"(Eq. 18) {shift}\n"
        f"    platform pose (6-DOF rigid displacement about the antenna origin): {rigid}"
    )


def _read_pitches(path: Path) -> dict:
    """``t_s``, ``pitch_deg`` from a ``pitches`` table, or from an ``elevations`` table of
    before, whose ``elevation_deg`` held the pitch (read as the pitch, with a warning)."""
    from ..io import ELEVATIONS, read_table
    from ..io.formats import PITCHES

    if "pitch_deg" in _header_of(path) or "elevation_deg" not in _header_of(path):
        return dict(read_table(path, PITCHES).columns)
    old = read_table(path, ELEVATIONS)
    _warn([
        f"{path}: column elevation_deg is read as the pitch (deg from the zenith, "
        "elevation = 90 - pitch; docs/conventions.md), as before: the name is deprecated "
        "(it held the pitch); rename the column pitch_deg, and if it holds true "
        "elevations write 90 - elevation"
    ])  # fmt: skip
    return {"t_s": old["t_s"], "pitch_deg": old["elevation_deg"]}


class _SolveSummary:
    """What ``fbg solve`` prints, gathered batch by batch (bounded: the first frames)."""

    def __init__(self, model, keep_all: bool):
        self.model, self.keep_all = model, keep_all
        self.parts: list = []
        self.counts: dict[str, int] = {}
        self.n_frames = 0
        self.frames: list[dict] = []
        self.lines: list[str] = []
        self.any_pose = False
        self.bad_legs = {name: set() for name in model.leg_names}
        # frames whose pose is "ok" though a leg was solved without a sensor ("degraded"):
        # said beside the counts, or 'ok 20' hides a lost or excluded grating
        self.degraded_leg_frames = 0
        self.degraded_legs = dict.fromkeys(model.leg_names, 0)
        self.self_weight = self.thermal = None

    def add(self, res) -> None:
        if self.keep_all:
            self.parts.append(res)
        from collections import Counter

        for k, v in Counter(res.status.tolist()).items():
            self.counts[k] = self.counts.get(k, 0) + v
        self.counts = dict(sorted(self.counts.items()))
        self.self_weight, self.thermal = res.self_weight, res.thermal
        for i in range(res.n_frames):
            if len(self.frames) > 100:
                break
            self.frames.append(res.frame_summary(i))
        for i in range(res.n_frames):
            if len(self.lines) > SHOWN_FRAMES:  # one more than shown: units.limited
                break
            self.lines.append(frame_lines(res, i))
        self.n_frames += res.n_frames
        self.any_pose |= bool(np.isin(res.status, ("ok", "degraded")).any())
        for j, name in enumerate(res.leg_names):
            self.bad_legs[name] |= {str(x) for x in res.leg_status[:, j]} - {"ok", "degraded"}
            self.degraded_legs[name] += int((res.leg_status[:, j] == "degraded").sum())
        self.degraded_leg_frames += int((res.leg_status == "degraded").any(axis=1).sum())

    def count_text(self) -> str:
        """``20 frames: ok 20 (11 with a leg solved without a sensor: leg1 10, leg2 1)``."""
        text = f"{self.n_frames} frames: " + ", ".join(f"{k} {v}" for k, v in self.counts.items())
        if self.degraded_leg_frames:
            legs = ", ".join(f"{k} {v}" for k, v in self.degraded_legs.items() if v)
            text += (
                f" ({self.degraded_leg_frames} of them with a leg solved without one of its "
                f"gratings, leg status degraded: {legs})"
            )
        return text

    def input_statuses(self, path, schema) -> list[str]:
        from ..io.tables import iter_table

        seen: set[str] = set()
        for chunk in iter_table(path, schema):
            for k, v in chunk.columns.items():
                if k == "status" or k.endswith("_status"):
                    seen |= set(np.unique(v.astype(str)).tolist())
        return sorted(seen)

    def result(self):
        """Every frame (only with ``keep_all``: the plot)."""
        if not self.parts:
            return None
        if len(self.parts) == 1:
            return self.parts[0]
        from dataclasses import fields, replace

        first = self.parts[0]
        cat = {}
        for f in fields(first):
            v = getattr(first, f.name)
            if isinstance(v, np.ndarray) and f.name not in ("platform2antenna_nominal",):
                cat[f.name] = np.concatenate([getattr(p, f.name) for p in self.parts])
        return replace(first, **cat)


#: pitch angles solved by PyNite at once in ``fbg simulate`` (about 33 ms an angle on the
#: lab model: a progress step every ~0.4 s; each block solves the reference pitch again)
FORWARD_BLOCK = 12


def _forward(structure, angles: np.ndarray, step):
    """The forward model at ``angles``, in blocks with a progress bar when there are many
    (the same numbers: each angle's solve is independent of the others)."""
    from dataclasses import fields

    from ..fbg import solve_structure
    from ..fbg.forward import ForwardResult

    if angles.size <= FORWARD_BLOCK:
        return solve_structure(structure, angles)
    blocks = [angles[i : i + FORWARD_BLOCK] for i in range(0, angles.size, FORWARD_BLOCK)]
    parts = [solve_structure(structure, b) for b in step(blocks, "forward model (PyNite)")]
    return ForwardResult(
        **{f.name: np.concatenate([getattr(p, f.name) for p in parts]) for f in fields(parts[0])}
    )


@fbg.command()
@click.argument("config", type=click.Path(dir_okay=False, path_type=Path))
@pitch_option(required=True)
@click.option("--noise-pm", type=Number(0, 1e6, unit="pm"), default=0.0, show_default=True)
@click.option("--repeats", type=Integer(1), default=1, show_default=True)
@click.option(
    "--temperature-noise-k", type=Number(0, 1e3, unit="K"), default=0.0, show_default=True
)
@click.option(
    "--temperature-c",
    type=Number(-273.15, 1e3, unit="deg C"),
    default=None,
    help="Leg temperature (default reference).",
)
@click.option("--seed", type=Integer(0), default=0, show_default=True)
@click.option("-o", "--output", type=TABLE_OUT, required=True)
@click.option("--temperatures-out", type=TABLE_OUT)
@click.option(
    "--pitches-out",
    "--elevations-out",
    "elevations_out",
    type=TABLE_OUT,
    help="t_s, pitch_deg of every sample (for fbg solve --pitches); --elevations-out is "
    "its old name.",
)
@click.option(
    "--truth-out",
    type=TABLE_OUT,
    help="True platform displacement (poses format).",
)
@click.option("--json", "as_json", is_flag=True)
def simulate(
    config,
    pitch,
    noise_pm,
    repeats,
    temperature_noise_k,
    temperature_c,
    seed,
    output,
    temperatures_out,
    elevations_out,
    truth_out,
    as_json,
):
    """Wavelengths from the forward model (PyNite) at the given pitch angles."""
    from ..fbg import SensorModel, StructureModel, simulate_readings
    from ..frames import POSE_FIELDS
    from ..io import FBG_WAVELENGTHS, POSES, TEMPERATURES, write_table
    from ..io.formats import PITCHES

    with bad_input_exits():
        cfg = _fbg(config)
        angles = _angles(pitch)
        structure = StructureModel.from_config(cfg)
        sim = simulate_readings(
            structure,
            SensorModel.from_config(cfg),
            angles,
            truth=_forward(structure, angles, progress(not as_json)),
            wavelength_noise_pm=noise_pm,
            temperature_noise_k=temperature_noise_k,
            temperature_c=temperature_c,
            repeats=repeats,
            seed=seed,
        )
        write_table(output, FBG_WAVELENGTHS, sim.wavelengths)
        if temperatures_out:
            write_table(temperatures_out, TEMPERATURES, sim.temperatures)
        if elevations_out:
            write_table(elevations_out, PITCHES, sim.pitches)
        if truth_out:
            n = sim.elevations["t_s"].size
            cols = {"frame": np.arange(n), "t_s": sim.elevations["t_s"]}
            for i, k in enumerate(POSE_FIELDS):
                cols[k] = np.repeat(sim.truth.platform_displacement[:, i], repeats)
            cols["status"] = ["ok"] * n
            write_table(truth_out, POSES, cols)
    doc = {
        "output": str(output),
        "pitch_deg": angles.tolist(),
        "peak_strain_microstrain": float(np.abs(sim.truth.strain).max() * 1e6),
        "mean_end_shift_mm": sim.truth.mean_end_shift_mm.tolist(),
    }
    if as_json:
        emit_json(doc)
    else:
        click.echo(
            f"{output}: {len(sim.wavelengths['t_s'])} wavelengths at "
            f"{angles.size} pitch angles (peak strain "
            f"{quantity('strain_ue', doc['peak_strain_microstrain'])})"
        )


@fbg.command()
@click.argument("config", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--propose", "do_propose", is_flag=True, help="Search a better-conditioned layout.")
@click.option(
    "--add-redundant",
    type=Integer(0, 8),
    default=0,
    show_default=True,
    help="With --propose: gratings to add per leg (2 make faults identifiable).",
)
@click.option(
    "-o",
    "--output",
    type=TOML_OUT,
    help="With --propose: the proposed layout as a [[fbg.sensors]] fragment that replaces "
    "the configuration's (docs/fbg.md 'Sensor placement').",
)
@click.option("--json", "as_json", is_flag=True)
def placement(config, do_propose, add_redundant, output, as_json):
    """Per-leg conditioning of the sensor layout; optionally a proposed layout.

    Warns (stderr) of a grating whose strain carries no information and of a
    singular layout, naming the parameters it cannot see.
    """
    from dataclasses import replace

    from ..fbg import PlatformModel, placement, propose
    from ..fbg.placement import ALIKE_COS

    with bad_input_exits():
        section = _fbg(config)
        model = PlatformModel.from_config(section)
        if add_redundant and not do_propose:
            raise InputError("--add-redundant needs --propose")
        if output and not do_propose:
            raise InputError("-o/--output writes the proposed layout: it needs --propose")
    summary = placement(model)
    if do_propose:  # leg by leg, with a progress bar (4-7 s a leg on the lab model)
        step = progress(not as_json)
        legs = dict(summary.legs)
        for leg in step(model.legs, "proposing layouts (per leg)"):
            legs[leg.name] = replace(
                legs[leg.name], proposed=propose(leg, add_redundant=add_redundant)
            )
        summary = replace(summary, legs=legs)
    for name, e in summary.legs.items():
        if e.uninformative:
            _warn([
                f"{name}: grating(s) {', '.join(e.uninformative)} measure nothing (their strain "
                "depends on none of the six parameters: a gauge angle where the axial and "
                "Poisson strains cancel?); move or re-angle them (--propose)"
            ])  # fmt: skip
        if e.singular:
            _warn([
                f"{name}: singular layout, the gratings cannot see "
                + (", ".join(e.unobservable) or "every parameter")
                + "; e.g. all gratings parallel to the axis miss the torsion a6: angle some "
                "(beta != 0) or run --propose"
            ])  # fmt: skip
    if do_propose and output:
        with bad_input_exits():
            _write_layout(output, config, section, model, summary)
    if as_json:
        doc = summary.as_dict()
        if output:
            doc["output"] = str(output)
        emit_json(doc)
        return
    for name, e in summary.legs.items():
        flag = "SINGULAR" if e.singular else "ok"
        note = e.fault_note.split("; residuals alike")[0]  # the list follows, limited
        click.echo(f"{name}: condition {number(e.condition)} ({flag}); {note}")
        alike = [f"{g} like {o} (|cos| {c:.3f})" for g, (o, c) in e.alike.items() if c > ALIKE_COS]
        if alike and e.redundancy >= 2:
            click.echo("  residuals alike (a fault there cannot always be identified):")
            for line in limited(alike, 4, what="more gratings (--json lists all)"):
                click.echo(f"    {line}")
        if e.proposed is not None:
            click.echo(
                f"  proposed: condition {number(e.proposed.condition)} with "
                f"{len(e.proposed.layout)} gratings"
            )
    if do_propose:
        click.echo("proposed layout:")
        for line in _layout_table(model, summary):
            click.echo(f"  {line}")
        if output:
            click.echo(f"written: {output} (replaces the [[fbg.sensors]] of {config})")


def _layout_rows(model, summary) -> list[tuple[str, str, float, float, float, float]]:
    """(leg, grating, x_frac, x_mm, theta_deg, beta_deg) of every proposed grating."""
    rows = []
    for leg in model.legs:
        rep = summary.legs[leg.name].proposed
        for g, (xf, th, be) in zip(rep.sensor_names, rep.layout, strict=True):
            rows.append((leg.name, g, xf, xf * leg.length_mm, th, be))
    return rows


def _layout_table(model, summary) -> list[str]:
    """The proposal as aligned text: leg, grating, station, angle, gauge angle (units)."""
    from ..units import angle_scale, length_scale

    rows = _layout_rows(model, summary)
    # one unit per column (a table), chosen by the column's largest magnitude
    ux = length_scale([r[3] for r in rows])
    ut, ub = angle_scale([r[4] for r in rows]), angle_scale([r[5] for r in rows])
    head = ("leg", "grating", "station x", "x / length", "angle theta", "gauge angle beta")
    body = [(leg, g, ux(x), number(xf), ut(th), ub(be)) for leg, g, xf, x, th, be in rows]
    widths = [max(len(r[i]) for r in [head, *body]) for i in range(len(head))]
    out = ["  ".join(h.ljust(w) for h, w in zip(head, widths, strict=True))]
    for r in body:
        out.append(
            "  ".join(
                c.ljust(w) if i < 2 else c.rjust(w)
                for i, (c, w) in enumerate(zip(r, widths, strict=True))
            )
        )
    return out


def _write_layout(output: Path, config: Path, section, model, summary) -> None:
    """The proposal as a TOML fragment: the whole ``[[fbg.sensors]]`` array, every key
    of an existing grating kept (wavelength, band, thermometer) and its position and
    angles replaced; an added grating gets a free 5 nm wavelength slot."""
    from .common import write_toml

    cfg = {s.name: s for s in section.sensors}
    used = [s.wavelength_ref_nm for s in section.sensors]
    next_nm = max(used) + 5.0 if used else 1530.0
    sensors, added = [], []
    for leg_name, g, xf, _x, th, be in _layout_rows(model, summary):
        if g in cfg:
            entry = cfg[g].model_dump(exclude_none=True)
            entry.pop("x_mm", None)
        else:
            like = next((s for s in section.sensors if s.leg == leg_name), None)
            entry = {"name": g, "leg": leg_name, "wavelength_ref_nm": next_nm,
                     "band_nm": [next_nm - 2.0, next_nm + 2.0]}  # fmt: skip
            if like is not None and like.temperature_sensor:
                entry["temperature_sensor"] = like.temperature_sensor
            added.append(g)
            next_nm += 5.0
        entry.update(x_frac=float(xf), theta_deg=float(th), beta_deg=float(be))
        sensors.append({k: (list(v) if isinstance(v, tuple) else v) for k, v in entry.items()})
    conds = ", ".join(f"{n} {number(e.proposed.condition)}" for n, e in summary.legs.items())
    header = (
        f"Proposed FBG layout for {config} (antmet fbg placement --propose): condition "
        f"{conds}.\nThis [[fbg.sensors]] array replaces the configuration's: "
        f"antmet config merge {config} {output} -o NEW.toml"
    )
    if added:
        header += (
            f"\nAdded gratings {', '.join(added)}: wavelength_ref_nm and band_nm are free "
            "5 nm slots above the configured ones; set the installed gratings' values."
        )
    write_toml(output, {"fbg": {"sensors": sensors}}, header=header)


@fbg.command()
@click.option("--repeats", type=Integer(1), default=300, show_default=True)
@click.option("--json", "as_json", is_flag=True)
def validate(repeats, as_json):
    """iFEM against the forward model, Monte Carlo, wrong temperature, the paper's Table 2."""
    from ..twin.fbg_validation import monte_carlo, noise_free, paper_table2, wrong_temperature
    from ..units import angle_deg, angle_scale, length_mm, length_scale

    steps = {
        "noise_free": noise_free,
        "monte_carlo": lambda: monte_carlo(repeats=repeats),
        "wrong_temperature": wrong_temperature,
        "paper_table2": paper_table2,
    }
    done = {k: f() for k, f in progress(not as_json)(list(steps.items()), "validating (4 cases)")}
    nf, mc, wt = done["noise_free"], done["monte_carlo"], done["wrong_temperature"]
    if as_json:
        emit_json({k: v.as_dict() for k, v in done.items()})
        return
    click.echo(f"noise-free, largest end-node shift {length_mm(nf.largest_end_shift_mm)}:")
    for label, case in (
        ("end-load model", nf.end_load_model),
        ("with self-weight term", nf.with_self_weight),
    ):
        click.echo(
            f"  {label:22s} max end-node error {length_mm(case.max_end_error_mm)} "
            f"({quantity('r_pct', 100 * case.relative_to_largest)} of the largest)"
        )
    click.echo(
        f"Monte Carlo, {quantity('n_pm', mc.wavelength_noise_pm)} and "
        f"{number(mc.temperature_noise_k)} K, {mc.repeats} repeats, peak strain "
        f"{quantity('e_ue', mc.peak_strain_microstrain)}:"
    )
    # one unit per column over the pitches (a table)
    ul = length_scale([v.mean_end_shift_error_std_mm for v in mc.per_pitch])
    rot = ("rx_deg", "ry_deg", "rz_deg")
    ua = angle_scale([[v.displacement_error_std[k] for k in rot] for v in mc.per_pitch])
    for v in mc.per_pitch:
        click.echo(
            f"  pitch {_pitch_text(v.pitch_deg)}: sigma of the mean end-node shift "
            + ", ".join(ul(s) for s in v.mean_end_shift_error_std_mm)
            + "; of the platform rotation "
            + ", ".join(ua(v.displacement_error_std[k]) for k in rot)
        )
    click.echo(
        f"temperature {number(wt.error_k)} K wrong on all legs: z shift error "
        f"{length_mm(wt.all_legs.mean_end_shift_mm[2])}"
    )
    lo = wt.leg1_only.platform_displacement
    click.echo(
        f"temperature {number(wt.error_k)} K wrong on leg1 only: platform shift x "
        f"{length_mm(lo['x_mm'])}, y {length_mm(lo['y_mm'])}, z {length_mm(lo['z_mm'])}, "
        f"tilt rx {angle_deg(lo['rx_deg'])}, ry {angle_deg(lo['ry_deg'])}"
    )
    pt = done["paper_table2"]
    t1 = pt.table1_placement
    click.echo(
        "the paper's Table 2 strains (pitch 30 deg) with Table 1's placement: mean end-node "
        "shift (Eq. 18) "
        + ", ".join(length_mm(v) for v in t1.mean_end_shift_mm)
        + f" (legs' condition {number(max(t1.condition))}); the paper prints "
        + ", ".join(f"{v:g} mm" for v in pt.paper_table3_ifem_30deg_mm)
        + " (Table 3): the paper's leg frames are unknown (docs/fbg.md); with the placement as "
        f"Table 2's rows label it the legs are singular (condition "
        f"{number(max(pt.table2_labels.condition))})"
    )


def _pitch_text(value_deg: float) -> str:
    """A pitch angle as set (deg), not rescaled by magnitude: ``15.00 deg``, ``0 deg``."""
    return f"{number(value_deg)} deg"
