"""``antmet pointing ...``: optics sensitivities, the twin's pointing budget, katpoint export,
gravity terms from the metrology (issue 16, docs/pointing.md)."""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from .common import (
    Integer,
    bad_input_exits,
    config_section,
    emit_json,
    parse_range,
    pitch_option,
    progress,
)

#: most elevations ``antmet pointing budget --pitch-deg`` runs
MAX_PITCHES = 200


#: image formats ``--plot`` writes
PLOT_SUFFIXES = (".png", ".pdf", ".svg")
#: seeds numpy accepts
SEED = Integer(0, 2**32 - 1)


def _pitches(text: str, option: str = "--pitch-deg") -> np.ndarray:
    """Pitches (deg from the zenith, 0..90) of an option, parsed by
    :func:`.common.parse_range` (its own messages: descending ranges allowed)."""
    from ..errors import InputError

    p = parse_range(text, option, unit="deg", max_values=MAX_PITCHES)
    if np.any((p < 0.0) | (p > 90.0)):
        raise InputError(
            f"{option}: expected pitches within 0..90 deg (from the zenith), got "
            f"{p.min():g} to {p.max():g} deg ({text!r})"
        )
    return p


def _output(path: Path | None, option: str, suffixes: tuple[str, ...] | None = None) -> None:
    """Refuse, before any work, an output whose folder is missing or whose format is unknown."""
    from ..errors import InputError

    if path is None:
        return
    if suffixes is not None and path.suffix.lower() not in suffixes:
        raise InputError(
            f"{option}: expected a file ending in {', '.join(suffixes)}, got {str(path)!r}"
        )
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise InputError(f"{option}: the folder {str(parent)!r} does not exist (create it first)")


def _warn(lines) -> None:
    for w in lines:
        click.echo(f"antmet: warning: {w}", err=True)


@click.group()
def pointing() -> None:
    """From structure to sky: pointing (arcsec) and gain loss (per cent)."""


@pointing.command()
@click.argument("config", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--json", "as_json", is_flag=True)
def optics(config, as_json):
    """The [optics] geometry and its sensitivities: ray trace against closed forms."""
    from ..pointing import DualReflector

    with bad_input_exits():
        o = DualReflector.from_config(config_section(config, "optics"))
        rt, cf, lo = (
            o.ray_trace_sensitivity(),
            o.closed_form_sensitivity(),
            o.closed_form_sensitivity("lo"),
        )
        agree = o.agreement()
    if agree["status"] != "ok":
        _warn(
            [
                f"the ray trace and the closed forms disagree by {agree['max_rel_diff']:.3g} "
                f"(relative, at {agree['worst']}) beyond the closed forms' accuracy "
                f"({agree['rtol']:g}): one of them is outside its validity for this geometry"
            ]
        )
    doc = {
        "agreement": agree,
        "geometry": o.summary(),
        "columns": list(rt.columns),
        "ray_trace_arcsec": rt.matrix,
        "closed_form_arcsec": cf.matrix,
        "closed_form_lo_arcsec": lo.matrix,
        "labels": {
            "ray_trace_arcsec": "rows: beam offset cross-elevation, elevation (arcsec) per mm "
            "or deg of the columns' displacement",
        },
    }
    if as_json:
        emit_json(doc)
        return
    from ..units import number, quantity, unit_of

    for k, v in o.summary().items():
        # the name without its unit: the value carries the unit it is shown in
        label = k.rsplit("_", 1)[0] if unit_of(k) in ("mm", "deg", "arcsec", "m") else k
        click.echo(f"{label:28s} {v if isinstance(v, str) else quantity(k, v)}")
    click.echo("beam offset per unit displacement (arcsec per mm or per deg of the displacement):")
    click.echo(f"  {'displacement':12s} {'ray trace':>24s} {'closed form':>24s} {'Lo BDF':>24s}")
    for j, name in enumerate(rt.columns):
        i = 0 if name.endswith(("x_mm", "ry_deg")) else 1
        unit = f"arcsec/{name.rsplit('_', 1)[1]}"

        def q(v: float, unit: str = unit) -> str:
            return f"{number(v)} {unit}"

        click.echo(
            f"  {name:12s} {q(rt.matrix[i, j]) + (' (xel)' if i == 0 else ' (el) '):>24s} "
            f"{q(cf.matrix[i, j]):>24s} {q(lo.matrix[i, j]):>24s}"
        )
    click.echo(
        f"ray trace against closed form: largest relative difference "
        f"{number(agree['max_rel_diff'])} (accuracy {number(agree['rtol'])}): {agree['status']}"
    )


@pointing.command()
@click.argument("config", type=click.Path(dir_okay=False, path_type=Path))
@pitch_option(default="0:90:5", what="The twin's pitches")
@click.option("--seed", type=SEED, default=0, show_default=True)
@click.option("--json", "as_json", is_flag=True)
@click.option(
    "--plot",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Write the figure (.png, .pdf or .svg; the folder must exist).",
)
def budget(config, pitch, seed, as_json, plot):
    """Pointing and gain budget per elevation on the twin, before and after correction.

    Every chain's output (FBG platform pose, PSD subreflector pose, the hexapod residual
    after each correction, the elevation-axis error before and after its IE/ECEC/ECES)
    through the [optics] model, with one-sigma from the chain's covariance.
    """
    from ..config import load_config
    from ..twin.pointing_budget import pointing_budget

    with bad_input_exits():
        pitches = _pitches(pitch)
        _output(plot, "--plot", PLOT_SUFFIXES)
        if plot is not None:
            try:
                from ..report.pointing import plot_budget
            except ImportError:
                from ..errors import InputError

                raise InputError(
                    "--plot needs matplotlib: pip install 'antenna-metrology[report]'"
                ) from None
        cfg = load_config(config)
        with progress(not as_json).stage(f"pointing budget at {pitches.size} pitches"):
            b = pointing_budget(cfg, pitches, seed=seed)
            if plot is not None:
                plot_budget(b, path=plot)
    _warn(b.warnings)
    doc = b.as_dict()
    doc["rows"] = b.rows()
    doc["summary"] = b.summary_lines()
    if plot is not None:
        doc["plot"] = str(plot)
    if as_json:
        emit_json(doc)
        return
    from ..units import angle_deg, number, quantity

    def el(e: float) -> str:
        return f"{number(e)} deg"

    def pm(name: str, v: float, sig: float) -> str:
        return quantity(name, v) + (f" ± {quantity(name, sig)}" if np.isfinite(sig) else " ± -")

    click.echo(
        "beam offset ± one-sigma; gain loss after re-pointing at "
        f"{number(b.frequency_ghz)} GHz; elevation = 90 deg - pitch"
    )
    click.echo(
        f"{'elevation':>10s} {'stage':9s} {'term':38s} {'cross-elevation':>30s} "
        f"{'elevation':>30s} {'gain loss':>20s}"
    )
    for r in b.rows():
        if not np.isfinite(r["xel_arcsec"]):
            continue
        click.echo(
            f"{el(r['elevation_deg']):>10s} {r['stage']:9s} {r['name']:38s} "
            f"{pm('xel_arcsec', r['xel_arcsec'], r['sigma_xel_arcsec']):>30s} "
            f"{pm('el_arcsec', r['el_arcsec'], r['sigma_el_arcsec']):>30s} "
            f"{pm('loss_pct', r['gain_loss_pct'], r['sigma_gain_loss_pct']):>20s}"
        )
    click.echo(
        f"{'elevation':>10s} {'total':9s} {'radial ± 2-D sigma':>30s}  meets "
        f"{angle_deg(b.requirement_arcsec / 3600.0)} (value + sigma)"
    )
    for stage, t in b.totals.items():
        for i, e in enumerate(b.elevation_deg):
            click.echo(
                f"{el(e):>10s} {stage:9s} "
                f"{pm('r_arcsec', t['radial_arcsec'][i], t['sigma_radial_arcsec'][i]):>30s}  "
                f"{t['verdict'][i]}"
            )
    for line in b.summary_lines() + b.notes:
        click.echo(line)
    if plot is not None:
        click.echo(f"plot: {plot}")


@pointing.command()
@click.argument("model_file", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--katpoint",
    "katpoint_file",
    type=click.Path(dir_okay=False, path_type=Path),
    required=True,
    help="Where to write the katpoint model file (PointingModel().fromfile reads it).",
)
@click.option(
    "--with-8el",
    "with_8el",
    is_flag=True,
    help="Also fit P19 (HECE8) and P20 (HESE8): all five terms fitted to the file's "
    "direction-averaged table (standard errors assume independent bins: optimistic).",
)
@click.option("--json", "as_json", is_flag=True)
def export(model_file, katpoint_file, with_8el, as_json):
    """The elevation correction of MODEL_FILE (`antmet encoders model -o`) as katpoint terms.

    Writes P7 (IE), P8 (ECEC), P11 (ECES) in katpoint's sense (added to the requested
    elevation: minus the file's IE/ECEC/ECES) with their standard errors and correlation;
    warns on stderr where the arc does not separate them. With --with-8el, P19 and P20
    too, fitted with the three to the file's table.
    """
    import tomllib

    from ..errors import InputError
    from ..io import atomic_write
    from ..pointing import from_correction, from_correction_table

    with bad_input_exits():
        _output(katpoint_file, "--katpoint")
        try:
            doc = tomllib.loads(Path(model_file).read_text(encoding="utf-8"))
        except tomllib.TOMLDecodeError as exc:
            raise InputError(f"{model_file}: not a TOML correction model ({exc})") from None
        doc = doc.get("correction", doc)
        model = from_correction_table(doc) if with_8el else from_correction(doc)
        text = model.katpoint_text()
        atomic_write(katpoint_file, lambda tmp: tmp.write_text(text, encoding="utf-8"))
    _warn(
        [
            f"the terms hold over elevation {model.arc_deg[0]:g}-{model.arc_deg[1]:g} deg "
            "(the log's arc); outside it they extrapolate",
            *model.warnings,
        ]
    )
    out = model.as_dict()
    out["katpoint_file"] = str(katpoint_file)
    if as_json:
        emit_json(out)
        return
    from ..units import number, quantity

    for p in model.parameters:
        click.echo(
            f"{p:4s} ({model.tpoint_names[p]:5s}) "
            f"{quantity('v_arcsec', model.values_arcsec[p], model.sigma_arcsec[p])}"
        )
    click.echo(
        f"condition number over {model.arc_deg[0]:g}-{model.arc_deg[1]:g} deg: "
        f"{number(model.condition)}"
    )
    click.echo(f"katpoint model: {katpoint_file}")


@pointing.command()
@click.argument("config", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--fit-pitch-deg",
    "fit_pitch",
    default="0:80:10",
    show_default=True,
    help="Pitches to fit on (at least 3 distinct elevations over a wide enough arc).",
)
@click.option("--test-pitch-deg", "test_pitch", default="5:85:10", show_default=True)
@click.option("--repeats", type=Integer(1, 100), default=4, show_default=True)
@click.option("--seed", type=SEED, default=0, show_default=True)
@click.option(
    "--katpoint",
    "katpoint_file",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Write the fitted terms as a katpoint model file (the folder must exist).",
)
@click.option("--json", "as_json", is_flag=True)
def gravity(config, fit_pitch, test_pitch, repeats, seed, katpoint_file, as_json):
    """Gravity pointing terms fitted from the FBG metrology, tested at unseen elevations."""
    from ..config import load_config
    from ..errors import InputError
    from ..io import atomic_write
    from ..twin.pointing_budget import gravity_terms

    with bad_input_exits():
        fit_p = _pitches(fit_pitch, "--fit-pitch-deg")
        test_p = _pitches(test_pitch, "--test-pitch-deg")
        n = np.unique(fit_p).size
        if n < 3:
            raise InputError(
                f"--fit-pitch-deg: the three terms P7, P8, P11 need at least 3 distinct "
                f"elevations, got {n} ({fit_pitch!r})"
            )
        _output(katpoint_file, "--katpoint")
        cfg = load_config(config)
        try:
            with progress(not as_json).stage("fitting the gravity terms"):
                g = gravity_terms(cfg, fit_p, test_p, repeats=repeats, seed=seed)
        except InputError as exc:
            if str(exc).startswith("fit:"):
                raise InputError(f"--fit-pitch-deg {fit_pitch!r}: {exc}") from None
            raise
        if katpoint_file is not None:
            text = g.model.katpoint_text()
            atomic_write(katpoint_file, lambda tmp: tmp.write_text(text, encoding="utf-8"))
    lo, hi = g.model.arc_deg
    outside = g.test_elevation_deg[(g.test_elevation_deg < lo) | (g.test_elevation_deg > hi)]
    _warn(
        g.model.warnings
        + (
            [
                f"tested at elevation {', '.join(f'{v:g}' for v in np.unique(outside))} deg, "
                f"outside the fitted arc {lo:g}-{hi:g} deg: extrapolation"
            ]
            if outside.size
            else []
        )
    )
    if as_json:
        emit_json(g.as_dict())
        return
    from ..units import number, quantity

    m = g.model
    for p in m.parameters:
        click.echo(
            f"{p:4s} ({m.tpoint_names[p]:5s}) "
            f"{quantity('v_arcsec', m.values_arcsec[p], m.sigma_arcsec[p])}"
        )
    kept = m.significant_azimuth_terms()
    for p, v in m.azimuth_arcsec.items():
        click.echo(
            f"{p:4s} {quantity('v_arcsec', v, m.azimuth_sigma_arcsec[p])}"
            + ("" if p in kept else "  (consistent with zero: not written to --katpoint)")
        )
    click.echo(
        "elevation correction to command (minus the sag's beam offset): fitted terms against "
        "the twin's truth"
    )
    click.echo(
        f"{'elevation':>10s} {'correction':>16s} {'sigma':>16s} {'true correction':>16s} "
        f"{'(c - t) / sigma':>16s}"
    )
    for i, e in enumerate(g.test_elevation_deg):
        click.echo(
            f"{number(e) + ' deg':>10s} "
            f"{quantity('c_arcsec', g.predicted_delta_el_arcsec[i]):>16s} "
            f"{quantity('s_arcsec', g.sigma_predicted_arcsec[i]):>16s} "
            f"{quantity('t_arcsec', g.true_delta_el_arcsec[i]):>16s} "
            f"{number(g.normalised_error[i]):>16s}"
        )
