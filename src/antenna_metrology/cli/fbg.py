"""``antmet fbg ...``: the contact chain on the command line."""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from ..errors import InputError
from .common import bad_input_exits, config_section, emit_json


def _fbg(config: Path):
    return config_section(config, "fbg")


def _angles(text: str) -> np.ndarray:
    """``30,45,60`` or ``0:90:5`` (start:stop:step, stop included)."""
    try:
        if ":" in text:
            a, b, s = (float(v) for v in text.split(":"))
            if s <= 0:
                raise ValueError
            return np.arange(a, b + s / 2, s)
        return np.array([float(v) for v in text.split(",")])
    except ValueError:
        raise InputError(
            f"--pitch-deg: expected A,B,... or START:STOP:STEP, got {text!r}"
        ) from None


@click.group()
def fbg() -> None:
    """Contact chain: FBG strains and iFEM -> fixed-platform pose."""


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
    from ..fbg.sensors import strains_from_wavelengths, temperature_histories
    from ..io import FBG_WAVELENGTHS, STRAINS, TEMPERATURES, read_table, write_table

    with bad_input_exits():
        cfg = _fbg(config)
        w = read_table(wavelengths, FBG_WAVELENGTHS)
        temps = None
        if temperatures:
            t = read_table(temperatures, TEMPERATURES)
            temps = temperature_histories(t["t_s"], t["sensor"], t["temperature_c"])
        s = strains_from_wavelengths(
            cfg,
            w["t_s"],
            w["sensor"],
            w["wavelength_nm"],
            temperatures=temps,
            reference=reference,
            model=model,
            source=str(wavelengths),
        )
        strain_names = {x.name for x in cfg.sensors}
        keep = np.array([n in strain_names for n in s.sensor], dtype=bool)
        write_table(
            output,
            STRAINS,
            {
                "t_s": s.t_s[keep],
                "sensor": s.sensor[keep],
                "strain": s.strain[keep],
                "status": s.status[keep],
            },
        )
    counts = {k: int((s.status[keep] == k).sum()) for k in sorted(set(s.status[keep]))}
    if as_json:
        emit_json({"output": str(output), "samples": int(keep.sum()), "statuses": counts})
    else:
        click.echo(
            f"{output}: {int(keep.sum())} strain samples: "
            + ", ".join(f"{k} {v}" for k, v in counts.items())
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
@click.option("--json", "as_json", is_flag=True)
def solve(config, strains, output, legs_out, elevations, strain_model, as_json):
    """Strains -> legs' end nodes -> the fixed platform's shift (Eq. 18) and 6-DOF pose."""
    from ..fbg.forward import gravity_change
    from ..fbg.model import PlatformModel
    from ..fbg.solve import pivot_strains, solve_platform
    from ..frames import POSE_FIELDS
    from ..io import ELEVATIONS, LEG_DISPLACEMENTS, POSES, STRAINS, read_table, write_table

    with bad_input_exits():
        cfg = _fbg(config)
        tab = read_table(strains, STRAINS)
        unknown = sorted(set(tab["sensor"].tolist()) - {s.name for s in cfg.sensors})
        if unknown:
            raise InputError(
                f"{strains}: sensor(s) {unknown} are not strain sensors of the configuration"
            )
        model = PlatformModel.from_config(cfg, strain_model)
        eps_vals = np.where(tab["status"] == "ok", tab["strain"], np.nan)
        times, eps = pivot_strains(model, tab["t_s"], tab["sensor"], eps_vals)
        dg = None
        if elevations:
            el = read_table(elevations, ELEVATIONS)
            idx = np.searchsorted(el["t_s"], times)
            match = (idx < len(el)) & (el["t_s"][np.minimum(idx, len(el) - 1)] == times)
            if not match.all():
                missing = times[~match][0]
                raise InputError(f"{elevations}: no elevation at t_s = {missing}")
            dg = gravity_change(cfg.twin, el["elevation_deg"][idx])
        res = solve_platform(model, eps, dg)
        if output:
            cols = {"frame": np.arange(times.size), "t_s": times}
            for i, k in enumerate(POSE_FIELDS):
                cols[k] = res.pose[:, i]
            cols["status"] = res.status
            write_table(output, POSES, cols)
        if legs_out:
            n_l = len(model.legs)
            ed = res.end_displacement.copy()
            ed[..., 3:] = np.rad2deg(ed[..., 3:])
            cols = {
                "t_s": np.repeat(times, n_l),
                "leg": np.tile(
                    np.array([leg.name for leg in model.legs], dtype=object), times.size
                ),
            }
            for i, k in enumerate(POSE_FIELDS):
                cols[k] = ed[:, :, i].ravel()
            cols["status"] = res.leg_status.ravel()
            write_table(legs_out, LEG_DISPLACEMENTS, cols)
    counts = {k: int((res.status == k).sum()) for k in sorted(set(res.status.tolist()))}
    doc = {
        "frames": int(times.size),
        "statuses": counts,
        "legs": {leg.name: {"condition": leg.condition()} for leg in model.legs},
    }
    if times.size <= 100:
        doc["platform"] = [
            {
                "t_s": float(times[i]),
                "status": str(res.status[i]),
                "mean_shift_mm": res.mean_shift_mm[i].tolist(),
                **{k: float(res.pose[i, j]) for j, k in enumerate(POSE_FIELDS)},
            }
            for i in range(times.size)
        ]
    if as_json:
        emit_json(doc)
    else:
        click.echo(f"{times.size} frames: " + ", ".join(f"{k} {v}" for k, v in counts.items()))
        for row in doc.get("platform", [])[:10]:
            click.echo(
                f"  t={row['t_s']:g}: shift "
                + ", ".join(f"{v:+.4f}" for v in row["mean_shift_mm"])
                + f" mm, rx={row['rx_deg']:+.4f} deg ({row['status']})"
            )


@fbg.command()
@click.argument("config", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--pitch-deg", "pitch", required=True, help="A,B,... or START:STOP:STEP.")
@click.option("--noise-pm", type=click.FloatRange(min=0), default=0.0, show_default=True)
@click.option("--temperature-noise-k", type=click.FloatRange(min=0), default=0.0, show_default=True)
@click.option(
    "--temperature-c", type=float, default=None, help="Leg temperature (default reference)."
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
    from ..fbg.simulate import simulate_readings
    from ..frames import POSE_FIELDS
    from ..io import ELEVATIONS, FBG_WAVELENGTHS, POSES, TEMPERATURES, write_table

    with bad_input_exits():
        cfg = _fbg(config)
        angles = _angles(pitch)
        sim = simulate_readings(
            cfg,
            angles,
            wavelength_noise_pm=noise_pm,
            temperature_noise_k=temperature_noise_k,
            temperature_c=temperature_c,
            seed=seed,
        )
        write_table(output, FBG_WAVELENGTHS, sim.wavelengths)
        if temperatures_out:
            write_table(temperatures_out, TEMPERATURES, sim.temperatures)
        if elevations_out:
            write_table(elevations_out, ELEVATIONS, sim.elevations)
        if truth_out:
            cols = {"frame": np.arange(angles.size), "t_s": sim.elevations["t_s"]}
            for i, k in enumerate(POSE_FIELDS):
                cols[k] = sim.truth.platform_pose[:, i]
            cols["status"] = ["ok"] * angles.size
            write_table(truth_out, POSES, cols)
    doc = {
        "output": str(output),
        "pitch_deg": angles.tolist(),
        "peak_strain_microstrain": float(np.abs(sim.truth.strain).max() * 1e6),
        "mean_shift_mm": sim.truth.end_displacement[..., :3].mean(1).tolist(),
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
@click.option("--json", "as_json", is_flag=True)
def placement(config, do_propose, as_json):
    """Per-leg conditioning of the sensor layout; optionally a proposed layout."""
    from ..fbg.model import PlatformModel
    from ..fbg.placement import propose, report

    with bad_input_exits():
        model = PlatformModel.from_config(_fbg(config))
    doc = {"legs": {}}
    for leg in model.legs:
        rep = report(leg)
        entry = {
            "condition": rep.condition,
            "smallest_singular_value": rep.smallest_singular_value,
            "singular": rep.singular,
            "layout": rep.layout,
        }
        if do_propose:
            best = propose(leg)
            entry["proposed"] = {"condition": best.condition, "layout": best.layout}
        doc["legs"][leg.name] = entry
    if as_json:
        emit_json(doc)
        return
    for name, e in doc["legs"].items():
        flag = "SINGULAR" if e["singular"] else "ok"
        click.echo(
            f"{name}: condition {e['condition']:.3g} ({flag})"
            + (f"; proposed {e['proposed']['condition']:.3g}" if do_propose else "")
        )


@fbg.command()
@click.option("--repeats", type=click.IntRange(1), default=300, show_default=True)
@click.option("--json", "as_json", is_flag=True)
def validate(repeats, as_json):
    """iFEM against the forward model, Monte Carlo, wrong temperature, the paper's Table 2."""
    from ..twin.fbg_validation import monte_carlo, noise_free, paper_table2, wrong_temperature

    doc = {
        "noise_free": noise_free(),
        "monte_carlo": monte_carlo(repeats=repeats),
        "wrong_temperature": wrong_temperature(),
        "paper_table2": paper_table2(),
    }
    if as_json:
        emit_json(doc)
        return
    nf = doc["noise_free"]
    click.echo(f"noise-free, largest end shift {nf['largest_end_shift_mm']:.3f} mm:")
    for k in ("end-load model", "with self-weight term"):
        click.echo(
            f"  {k:22s} max end-node error {nf[k]['max_end_error_mm']:.4f} mm "
            f"({100 * nf[k]['relative_to_largest']:.2f} % of the largest)"
        )
    mc = doc["monte_carlo"]
    click.echo(
        f"Monte Carlo, {mc['wavelength_noise_pm']} pm and {mc['temperature_noise_k']} K, "
        f"{mc['repeats']} repeats, peak strain {mc['peak_strain_microstrain']:.0f} ue:"
    )
    for p, v in mc["per_pitch"].items():
        click.echo(
            f"  {p:4.0f} deg: shift sigma "
            + ", ".join(f"{s * 1e3:.1f}" for s in v["shift_error_std_mm"])
            + " um; rotation sigma "
            + ", ".join(
                f"{v['pose_error_std'][k] * 3600:.1f}" for k in ("rx_deg", "ry_deg", "rz_deg")
            )
            + " arcsec"
        )
    wt = doc["wrong_temperature"]
    click.echo(
        f"temperature 1 K wrong on all legs: z shift error "
        f"{wt['all legs']['mean_shift_mm'][2] * 1e3:.1f} um"
    )
