"""``antmet fbg ...``: the contact chain on the command line."""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from ..errors import InputError
from .common import Number, bad_input_exits, config_section, emit_json


def _fbg(config: Path):
    return config_section(config, "fbg")


def _angles(text: str) -> np.ndarray:
    """``30,45,60`` or ``0:90:5`` (start:stop:step, stop included; a descending
    range ``90:0:15`` runs downwards, the step given positive)."""
    try:
        if ":" in text:
            a, b, s = (float(v) for v in text.split(":"))
            if not (np.isfinite([a, b, s]).all() and s > 0):
                raise ValueError
            n = int(np.floor(abs(b - a) / s + 1e-9)) + 1
            out = a + np.sign(b - a) * s * np.arange(n)
        else:
            out = np.array([float(v) for v in text.split(",")])
        if not np.isfinite(out).all():
            raise ValueError
        return out
    except ValueError:
        raise InputError(
            f"--pitch-deg: expected finite A,B,... or START:STOP:STEP with STEP > 0, got {text!r}"
        ) from None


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


@fbg.command()
@click.argument("config", type=click.Path(dir_okay=False, path_type=Path))
@click.argument("wavelengths", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--temperatures",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Thermometer readings (t_s, sensor, temperature_c).",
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
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), required=True)
@click.option("--json", "as_json", is_flag=True)
def strain(config, wavelengths, temperatures, reference, model, output, as_json):
    """Bragg wavelengths -> strains with temperature compensation (Eq. 16, 19)."""
    from ..fbg import SensorModel, strains_from_wavelengths, temperature_histories
    from ..io import FBG_WAVELENGTHS, STRAINS, TEMPERATURES, read_table, write_table

    with bad_input_exits():
        sensors = SensorModel.from_config(_fbg(config))
        w = read_table(wavelengths, FBG_WAVELENGTHS)
        if len(w["t_s"]) == 0:
            raise InputError(f"{wavelengths}: no rows (header only?); nothing to convert")
        temps = None
        if temperatures:
            t = read_table(temperatures, TEMPERATURES)
            if len(t["t_s"]):
                temps = temperature_histories(t["t_s"], t["sensor"], t["temperature_c"])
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
        s = strains_from_wavelengths(
            sensors,
            w["t_s"],
            w["sensor"],
            w["wavelength_nm"],
            temperatures=temps,
            reference=reference,
            model=model,
            source=str(wavelengths),
        )
        if not np.isin(s.status[s.is_strain_sensor], ("ok", "step")).any():
            raise InputError(
                f"{wavelengths}: no usable strain sample ({s.status_counts()}); "
                + _wavelength_scale_hint(w["wavelength_nm"])
                + "check --temperatures and the configured temperature sensors"
            )
        write_table(output, STRAINS, s.strain_table())
    _warn(s.notes)
    counts = s.status_counts()
    n = int(s.is_strain_sensor.sum())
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
    type=click.Path(dir_okay=False, path_type=Path),
    help="Platform displacement per time (poses format).",
)
@click.option(
    "--legs",
    "legs_out",
    type=click.Path(dir_okay=False, path_type=Path),
    help="End-node displacement of every leg.",
)
@click.option(
    "--elevations",
    type=click.Path(dir_okay=False, path_type=Path),
    help="t_s, elevation_deg: accounts for the legs' own weight (docs/fbg.md).",
)
@click.option(
    "--strain-model",
    type=click.Choice(["end-load", "station"]),
    default="end-load",
    show_default=True,
)
@click.option(
    "--plot",
    type=click.Path(dir_okay=False, path_type=Path),
    help="PNG: strains per leg, leg deflection and platform displacement (docs/fbg.md).",
)
@click.option(
    "--no-run-chi2",
    "no_run_chi2",
    is_flag=True,
    help="Skip the run chi2 (the per-leg chi2 summed over the frames, for persistent "
    "faults: calibration bias, slow drift); docs/fbg.md.",
)
@click.option("--json", "as_json", is_flag=True)
def solve(config, strains, output, legs_out, elevations, strain_model, plot, no_run_chi2, as_json):
    """Strains -> legs' end nodes -> the fixed platform's shift (Eq. 18) and 6-DOF pose."""
    from ..fbg import PlatformModel, SensorModel, propagate_noise, solve_strain_table
    from ..io import ELEVATIONS, LEG_DISPLACEMENTS, POSES, STRAINS, read_table, write_table

    with bad_input_exits():
        section = _fbg(config)
        model = PlatformModel.from_config(section, strain_model)
        sensors = SensorModel.from_config(section)
        tab = read_table(strains, STRAINS)
        if len(tab["t_s"]) == 0:
            raise InputError(f"{strains}: no rows (header only?); nothing to solve")
        if not np.isin(tab["status"], ("ok", "step")).any():
            raise InputError(
                f"{strains}: no usable strain (statuses {sorted(set(tab['status'].tolist()))}); "
                "for no-temperature give --temperatures to 'fbg strain' or configure FBG "
                "temperature sensors"
            )
        el = read_table(elevations, ELEVATIONS) if elevations else None
        res = solve_strain_table(
            model,
            tab["t_s"],
            tab["sensor"],
            tab["strain"],
            tab["status"],
            elevation_t_s=None if el is None else el["t_s"],
            elevation_deg=None if el is None else el["elevation_deg"],
            delta_t_k=tab["delta_t_k"] if "delta_t_k" in tab else None,
            noise=propagate_noise(sensors, model),
            chi2_p_value=section.screening.chi2_p_value,
            strain_abs_max=sensors.strain_abs_max,
            elevation_bounds_deg=tuple(section.plausibility.elevation_deg),
            source=str(strains),
            elevation_source=str(elevations),
            run_chi2=not no_run_chi2,
        )
        if output:
            write_table(output, POSES, res.poses_table())
        if legs_out:
            write_table(legs_out, LEG_DISPLACEMENTS, res.legs_table())
        if plot:
            from ..report.fbg import plot_solution

            el_at = None
            if el is not None:
                from ..fbg.solve import _elevation_at

                el_at = _elevation_at(res.t_s, el["t_s"], el["elevation_deg"], str(elevations))
            kw = {} if el_at is None else {"x": el_at, "x_label": "elevation (deg)"}
            plot_solution(model, res, path=_plot_path(plot), **kw)
    _warn(res.notes)
    counts = res.status_counts()
    doc = {
        "frames": res.n_frames,
        "statuses": counts,
        "self_weight": res.self_weight,
        "thermal": res.thermal,
        "notes": res.notes,
        "legs": {
            leg.name: {"condition": leg.condition(), "redundancy": leg.redundancy()}
            for leg in model.legs
        },
    }
    if res.n_frames <= 100:
        doc["platform"] = [res.frame_summary(i) for i in range(res.n_frames)]
    if plot:
        doc["plot"] = str(plot)
    if as_json:
        emit_json(doc)
    else:
        click.echo(f"{res.n_frames} frames: " + ", ".join(f"{k} {v}" for k, v in counts.items()))
        for i in range(min(res.n_frames, 10)):
            m, sm = res.mean_end_shift_mm[i], res.mean_end_shift_sigma_mm[i]
            pd, sp = res.platform_displacement[i], res.platform_displacement_sigma[i]
            click.echo(
                f"  t={res.t_s[i]:g}: Eq. 18 mean end shift "
                + ", ".join(f"{v:+.4f}+-{e:.4f}" for v, e in zip(m, sm, strict=True))
                + " mm; rigid pose "
                + ", ".join(f"{v:+.4f}+-{e:.4f}" for v, e in zip(pd[:3], sp[:3], strict=True))
                + f" mm, rx={pd[3]:+.4f}+-{sp[3]:.4f} deg ({res.status[i]})"
            )
        if plot:
            click.echo(f"plot: {plot}")
    if res.n_frames and not np.isin(res.status, ("ok", "degraded")).any():
        # computed, but no frame gave a pose: say which legs failed, as a refusal
        from .common import exit_refused

        bad = {
            name: sorted({str(x) for x in res.leg_status[:, j]} - {"ok", "degraded"})
            for j, name in enumerate(res.leg_names)
        }
        legs = "; ".join(f"{k}: {', '.join(v)}" for k, v in bad.items() if v)
        exit_refused(f"no frame gave a platform pose ({legs or 'see the statuses'})")


@fbg.command()
@click.argument("config", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--pitch-deg", "pitch", required=True, help="A,B,... or START:STOP:STEP.")
@click.option("--noise-pm", type=Number(0, 1e6, unit="pm"), default=0.0, show_default=True)
@click.option("--repeats", type=click.IntRange(1), default=1, show_default=True)
@click.option(
    "--temperature-noise-k", type=Number(0, 1e3, unit="K"), default=0.0, show_default=True
)
@click.option(
    "--temperature-c",
    type=Number(-273.15, 1e3, unit="deg C"),
    default=None,
    help="Leg temperature (default reference).",
)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), required=True)
@click.option("--temperatures-out", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--elevations-out", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--truth-out",
    type=click.Path(dir_okay=False, path_type=Path),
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
    from ..io import ELEVATIONS, FBG_WAVELENGTHS, POSES, TEMPERATURES, write_table

    with bad_input_exits():
        cfg = _fbg(config)
        angles = _angles(pitch)
        sim = simulate_readings(
            StructureModel.from_config(cfg),
            SensorModel.from_config(cfg),
            angles,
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
            write_table(elevations_out, ELEVATIONS, sim.elevations)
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
            f"{doc['peak_strain_microstrain']:.1f} microstrain)"
        )


@fbg.command()
@click.argument("config", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--propose", "do_propose", is_flag=True, help="Search a better-conditioned layout.")
@click.option(
    "--add-redundant",
    type=click.IntRange(0, 8),
    default=0,
    show_default=True,
    help="With --propose: gratings to add per leg (2 make faults identifiable).",
)
@click.option("--json", "as_json", is_flag=True)
def placement(config, do_propose, add_redundant, as_json):
    """Per-leg conditioning of the sensor layout; optionally a proposed layout."""
    from ..fbg import PlatformModel, placement

    with bad_input_exits():
        model = PlatformModel.from_config(_fbg(config))
    if add_redundant and not do_propose:
        click.echo("error: --add-redundant needs --propose", err=True)
        raise SystemExit(2)
    summary = placement(model, propose_layout=do_propose, add_redundant=add_redundant)
    if as_json:
        emit_json(summary.as_dict())
        return
    for name, e in summary.legs.items():
        flag = "SINGULAR" if e.singular else "ok"
        click.echo(
            f"{name}: condition {e.condition:.3g} ({flag}); {e.fault_note}"
            + (
                f"; proposed {e.proposed.condition:.3g} with {len(e.proposed.layout)} gratings"
                if e.proposed is not None
                else ""
            )
        )


@fbg.command()
@click.option("--repeats", type=click.IntRange(1), default=300, show_default=True)
@click.option("--json", "as_json", is_flag=True)
def validate(repeats, as_json):
    """iFEM against the forward model, Monte Carlo, wrong temperature, the paper's Table 2."""
    from ..twin.fbg_validation import monte_carlo, noise_free, paper_table2, wrong_temperature

    nf, mc = noise_free(), monte_carlo(repeats=repeats)
    wt, t2 = wrong_temperature(), paper_table2()
    if as_json:
        emit_json(
            {
                "noise_free": nf.as_dict(),
                "monte_carlo": mc.as_dict(),
                "wrong_temperature": wt.as_dict(),
                "paper_table2": t2.as_dict(),
            }
        )
        return
    click.echo(f"noise-free, largest end shift {nf.largest_end_shift_mm:.3f} mm:")
    for label, case in (
        ("end-load model", nf.end_load_model),
        ("with self-weight term", nf.with_self_weight),
    ):
        click.echo(
            f"  {label:22s} max end-node error {case.max_end_error_mm:.4f} mm "
            f"({100 * case.relative_to_largest:.2f} % of the largest)"
        )
    click.echo(
        f"Monte Carlo, {mc.wavelength_noise_pm} pm and {mc.temperature_noise_k} K, "
        f"{mc.repeats} repeats, peak strain {mc.peak_strain_microstrain:.0f} ue:"
    )
    for v in mc.per_pitch:
        click.echo(
            f"  {v.pitch_deg:4.0f} deg: mean end shift sigma "
            + ", ".join(f"{s * 1e3:.1f}" for s in v.mean_end_shift_error_std_mm)
            + " um; rotation sigma "
            + ", ".join(
                f"{v.displacement_error_std[k] * 3600:.1f}" for k in ("rx_deg", "ry_deg", "rz_deg")
            )
            + " arcsec"
        )
    click.echo(
        f"temperature {wt.error_k:g} K wrong on all legs: z shift error "
        f"{wt.all_legs.mean_end_shift_mm[2] * 1e3:.1f} um"
    )
