"""``antmet hexapod ...``: inverse and forward kinematics, limits, workspace."""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from .common import (
    PLOT_OUT,
    Integer,
    OutputFile,
    bad_input_exits,
    config_section,
    emit_json,
    exit_refused,
    parse_numbers,
    pitch_option,
)

#: most pitches ``antmet hexapod compensate --pitch-deg`` runs
MAX_PITCHES = 1000


def _numbers(text: str, n: int, what: str) -> np.ndarray:
    return parse_numbers(text, n, what)


def _hexapod(config: Path):
    from ..hexapod import Hexapod

    return Hexapod.from_config(config_section(config, "hexapod"))


@click.group()
def hexapod() -> None:
    """Stewart platform: subreflector pose <-> strut lengths, limits, workspace."""


@hexapod.command()
@click.argument("config", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--pose",
    "pose_text",
    required=True,
    help="X,Y,Z,RX,RY,RZ (mm, deg): subreflector2platform, or a displacement "
    "about the pivot with --relative.",
)
@click.option("--relative", is_flag=True, help="The pose is a displacement from nominal.")
@click.option("--json", "as_json", is_flag=True)
def ik(config, pose_text, relative, as_json):
    """Strut lengths for a subreflector pose; refuses poses beyond the limits.

    Exit 3 (refused) when the pose is out of range: the result, with the
    violations and the nearest reachable pose, is still printed.
    """
    with bad_input_exits():
        hx = _hexapod(config)
        cmd = hx.command(_numbers(pose_text, 6, "--pose"), relative=relative)
    doc = cmd.as_dict()
    if as_json:
        emit_json(doc)
    else:
        _print_ik(cmd, doc)
    if not cmd.ok:
        worst = max(cmd.violations, key=lambda v: v.excess, default=None)
        what = f"worst: {worst.text()}" if worst is not None else "not finite"
        exit_refused(
            f"pose out-of-range ({len(cmd.violations)} limit violation(s), {what}); "
            "no lengths commanded"
        )


def _print_ik(cmd, doc) -> None:
    from ..units import length_mm, limited, number, pose, strut_names

    cond = doc["condition"]
    click.echo(
        f"status {doc['status']}, condition "
        + (number(cond) if cond is not None else "not finite (degenerate strut)")
        + (" (near a singularity)" if doc["near_singular"] else "")
    )
    if cmd.ok:
        click.echo(f"  {'strut':5s} {'length':>14s} {'change from nominal':>20s}")
        for name, ln, dl in zip(
            strut_names(), cmd.requested_lengths_mm, cmd.delta_lengths_mm, strict=True
        ):
            # the length to 7 digits (a commanded length: 0.1 µm of a metre strut shows);
            # the change in its own unit
            click.echo(f"  {name:5s} {length_mm(ln, digits=7):>14s} {length_mm(dl):>20s}")
    else:
        for line in limited([f"  {v.text()}" for v in cmd.violations], 10, what="more violations"):
            click.echo(line if line.startswith("  ") else f"  {line}")
        near = doc["nearest_reachable"]
        click.echo(
            f"  nearest reachable on the way: {number(100 * near['fraction'])} % of the way, "
            "pose " + pose(list(near["pose"].values()))
        )


@hexapod.command()
@click.argument("config", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--lengths", "lengths_text", required=True, help="L1,...,L6 in mm.")
@click.option("--json", "as_json", is_flag=True)
def fk(config, lengths_text, as_json):
    """Subreflector pose from six strut lengths (Newton-Raphson from the nominal pose).

    Exit 3 (refused) when Newton does not converge (no pose has these lengths)
    or the pose is beyond a limit; the result is still printed.
    """
    with bad_input_exits():
        hx = _hexapod(config)
        sol = hx.solve_pose(_numbers(lengths_text, 6, "--lengths"))
    doc = sol.as_dict()
    if as_json:
        emit_json(doc)
    else:
        from ..frames import pose_difference
        from ..units import length_mm, pose

        p = np.array(list(doc["pose"].values()), dtype=float)
        click.echo(
            f"status {sol.status} after {sol.iterations} iterations, "
            f"largest strut-length mismatch {length_mm(sol.residual_mm)}"
        )
        click.echo("pose (subreflector2platform): " + pose(p))
        click.echo(
            "change from nominal (in the nominal subreflector's axes): "
            + pose(pose_difference(hx.subreflector2platform_nominal, p))
        )
        for v in sol.violations:
            click.echo(f"  {v.text()}")
    if sol.status == "no-convergence":
        from ..units import length_mm

        exit_refused(
            f"forward kinematics did not converge after {sol.iterations} iterations "
            f"(strut-length mismatch {length_mm(sol.residual_mm)}): no pose has these strut "
            "lengths"
        )
    if sol.status != "ok":
        exit_refused(
            f"the pose of these lengths is {sol.status} ({len(sol.violations)} violation(s))"
        )


@hexapod.command("workspace")
@click.argument("config", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--plot",
    type=PLOT_OUT,
    help="PNG with the ranges and the x-y reachable region.",
)
@click.option("--json", "as_json", is_flag=True)
def workspace_cmd(config, plot, as_json):
    """Reachable range of each DOF alone (about the pivot)."""
    from ..hexapod import workspace

    with bad_input_exits():
        hx = _hexapod(config)
    from .common import progress

    show = progress(not as_json)
    with show.stage("workspace"):
        ws = workspace(hx)
    if plot:
        from ..report.hexapod import plot_workspace

        with bad_input_exits(), show.stage("workspace plot"):
            plot_workspace(ws, hx, path=plot)
    doc = {**ws.as_dict(), "plot": str(plot) if plot else None}
    if as_json:
        emit_json(doc)
        return
    from ..units import quantity

    click.echo("reachable range of each DOF alone (about the pivot):")
    for k, (lo, hi) in ws.ranges.items():
        click.echo(f"  {k.split('_')[0]:3s} {quantity(k, lo):>14s} .. {quantity(k, hi):>14s}")


@hexapod.command()
@click.argument("config", type=click.Path(dir_okay=False, path_type=Path))
@pitch_option(default="0:90:5")
@click.option(
    "--repeats",
    type=Integer(1),
    default=20,
    show_default=True,
    help="Noisy samples per pitch (the noisy run).",
)
@click.option("--seed", type=Integer(0), default=0, show_default=True)
@click.option(
    "--report",
    type=OutputFile((".html",)),
    help="Write a self-contained HTML report (metadata, residuals, strut lengths L1-L6 "
    "with the limits, violations, plots).",
)
@click.option("--json", "as_json", is_flag=True)
def compensate(config, pitch, repeats, seed, report, as_json):
    """Closed loop in the twin: sag with elevation, measure, correct, report the residual.

    Runs noise-free and with 1 pm / 0.1 K FBG noise (and the PSDs' configured
    noise when the configuration has [psd]). Where correcting leaves more error than
    no correction (at pitch 0 the twin's sag is zero), a note says why.
    """
    from ..config import load_config
    from ..errors import InputError
    from ..twin.closed_loop import closed_loop
    from .common import progress
    from .fbg import _angles

    with bad_input_exits():
        if report is not None and report.suffix.lower() not in (".html", ".htm"):
            raise InputError(f"--report: expected a file ending in .html, got {str(report)!r}")
        if report is not None and not (report.parent if str(report.parent) else Path(".")).is_dir():
            raise InputError(f"--report: the folder {str(report.parent)!r} does not exist")
        cfg = load_config(config)
        angles = _angles(pitch)
        if angles.size > MAX_PITCHES or np.any((angles < -90.0) | (angles > 180.0)):
            raise InputError(
                f"--pitch-deg: expected at most {MAX_PITCHES} pitches within -90..180 deg, "
                f"got {angles.size} from {angles.min():g} to {angles.max():g} deg ({pitch!r})"
            )
        results = {}
        show = progress(not as_json)
        for label in show(["noise-free", "noisy"], "closed loop"):
            results[label] = closed_loop(
                cfg, angles, noise=label == "noisy", repeats=repeats, seed=seed
            )
        runs = {k: v.as_dict() for k, v in results.items()}
        if report is not None:
            from ..hexapod import Hexapod
            from ..report.hexapod import compensate_report
            from ..report.html import run_metadata

            meta = run_metadata(
                config,
                parameters={"pitch (deg)": pitch, "repeats (noisy)": repeats, "seed": seed},
            )
            compensate_report(results, Hexapod.from_config(cfg.hexapod), meta, path=report)
    if as_json:
        emit_json(runs)
        return
    _print_compensate(runs, results)
    if report is not None:
        click.echo(f"report: {report}")


def _print_compensate(runs, results) -> None:
    from ..units import number, scale_for

    chains = [k for k in runs["noise-free"]["rows"][0] if k not in ("pitch_deg", "uncorrected")]
    for label, run in runs.items():
        reps = results[label].repeats
        what = "" if reps <= 1 else f" (RMS over {reps} repeats; uncorrected: their mean)"
        click.echo(
            f"{label}: subreflector error (translation / rotation){what}, uncorrected and left "
            "after each chain's correction ('!': a strut beyond its limits: the command is "
            "refused and the error stays)"
        )
        # one unit per column: the column's largest value chooses it (review 5: 251.2 arcsec
        # above 0.1348 deg)
        scales = {}
        for c in ("uncorrected", *chains):
            vals = [row[c] for row in run["rows"] if row[c]["translation_mm"] is not None]
            scales[c] = (
                scale_for("mm", [v["translation_mm"] for v in vals] or [0.0]),
                scale_for("arcsec", [v["rotation_arcsec"] for v in vals] or [0.0]),
            )

        def cell(c, t_mm, r_arcsec, scales=scales) -> str:
            st, sr = scales[c]
            return f"{st(t_mm)} / {sr(r_arcsec)}"

        click.echo(
            f"  {'pitch':>10s}  {'uncorrected':>26s}" + "".join(f"  {c:>26s}" for c in chains)
        )
        unmeasured = False
        for row in run["rows"]:
            u = row["uncorrected"]
            line = (
                f"  {number(row['pitch_deg']) + ' deg':>10s}  "
                f"{cell('uncorrected', u['translation_mm'], u['rotation_arcsec']):>26s}"
            )
            for c in chains:
                r = row[c]
                unmeasured |= r["translation_mm"] is None
                line += (
                    f"  {'not measured':>26s}"
                    if r["translation_mm"] is None
                    else f"  {cell(c, r['translation_mm'], r['rotation_arcsec']):>26s}"
                    + ("" if r["in_range"] else " !")
                )
            click.echo(line)
        if unmeasured:
            click.echo(
                "  not measured: the chain saw nothing there (the PSDs see only a few mm about "
                "the nominal pose, docs/psd.md: the uncorrected sag is beyond it; after the FBG "
                "correction, fbg+psd is back in range)"
            )
        for note in results[label].notes:
            click.echo(f"  note: {note}")
