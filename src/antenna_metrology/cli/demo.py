"""``antmet demo``: the main job on the built-in digital twin, told for an engineer.

1. the monitor on the telescope-110m twin (every chain live, a sensor fault
   half-way): each chain's accuracy against the twin's truth beside the sigma
   it reported (and, for the PSD, the Cramer-Rao bound), and how the fault was
   handled;
2.-5. the validation story (``twin/demo.py``): the paper's Table 2 case and
   its ambiguity, the optical chain at its bound, the contact chain and hexapod
   closing the loop, the elevation mechanism;
6. the pointing budget on the sky.

``--validation`` runs 2-5 alone (a few seconds). Numbers on screen go through
:mod:`antenna_metrology.units`; ``--json`` keeps full precision.
"""

from __future__ import annotations

import tempfile
import textwrap
import time
from pathlib import Path
from typing import Any

import click
import numpy as np

from .. import units as u
from .common import Integer, Number, bad_input_exits, emit_json

_FIELDS = u.POSE_FIELDS
_CHAIN_TITLE = {
    "psd": "psd (subreflector, optical)",
    "fbg": "fbg (fixed platform, strain)",
    "fusion": "fused subreflector",
}


@click.command()
@click.option(
    "--workdir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Where to write the store and the tables (default: a temporary folder).",
)
@click.option(
    "--duration",
    type=Number(0, lo_open=True, unit="s"),
    default=30.0,
    show_default=True,
    help="Length of the monitor's run on the twin (s).",
)
@click.option(
    "--no-fault", "no_fault", is_flag=True, help="Do not inject the stuck grating half-way."
)
@click.option(
    "--validation",
    is_flag=True,
    help="Only the validation story (Table 2, Monte Carlo, compensation, encoders): no monitor.",
)
@click.option(
    "--frames",
    type=Integer(1, 10_000_000),
    default=20000,
    show_default=True,
    help="Monte Carlo frames of the optical chain.",
)
@click.option("--seed", type=Integer(0), default=1, show_default=True)
@click.option("--json", "as_json", is_flag=True, help="Print a JSON document.")
def demo(
    workdir: Path | None,
    duration: float,
    no_fault: bool,
    validation: bool,
    frames: int,
    seed: int,
    as_json: bool,
) -> None:
    """Run the monitor on the digital twin (a sensor fault half-way), then the validation story.

    Per chain: the samples, solves and statuses, the RMS against the twin's
    truth beside the sigma the chain reported, the fault and how it was
    handled; then the paper's Table 2 case (four poses fit its three spots),
    the optical chain against its Cramer-Rao bound, the contact chain and
    hexapod closing the loop, the elevation mechanism and the pointing budget.
    The store goes to a temporary folder unless --workdir. --validation: the
    validation story alone.
    """
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="antmet-demo-") as tmp:
        wd = Path(tmp) if workdir is None else workdir
        wd.mkdir(parents=True, exist_ok=True)
        with bad_input_exits():
            doc: dict[str, Any] = {}
            if not validation:
                doc = _run_monitor(wd, duration, no_fault, seed, as_json)
                if workdir is None:
                    doc["store"] = "(temporary)"
            from ..twin.demo import run_demo

            if not as_json:
                click.echo("running the validation story ...", err=True)
            val = run_demo(wd / "validation", n_frames=frames, seed=seed, progress=None)
            if validation:
                doc.update(val)
            else:
                doc["validation"] = val
                doc["pointing"] = _pointing()
    doc["demo_wall_s"] = time.monotonic() - t0
    if as_json:
        emit_json(doc)
        return
    if not validation:
        _print_monitor(doc)
        _print_validation(doc["validation"], first=2)
        _print_pointing(doc["pointing"], number=6)
    else:
        click.echo("antenna-metrology validation story on the digital twin")
        _print_validation(doc, first=1)
    click.echo("")
    click.echo(f"demo finished in {u.duration_s(doc['demo_wall_s'])}")


def _run_monitor(wd: Path, duration: float, no_fault: bool, seed: int, as_json: bool):
    from ..service.demo import run_monitor_demo

    fault = None if no_fault else ("stuck", "leg1-a")
    if not as_json:
        click.echo(
            f"antmet demo: the monitor on the telescope-110m twin for {duration:g} s"
            + ("" if no_fault else f", grating leg1-a stuck from {duration / 2:g} s")
            + " ...",
            err=True,
        )
    return run_monitor_demo(wd, duration_s=duration, seed=seed, fault=fault)


def _pointing() -> dict[str, Any]:
    from ..config import load_example
    from ..twin.pointing_budget import pointing_budget

    # what the structure's errors do on the sky, against QiTai's 2.5 arcsec (issue 16)
    budget = pointing_budget(load_example("telescope-110m"), np.arange(0.0, 86.0, 5.0))
    return {"lines": budget.summary_lines(), "budget": budget.as_dict()}


# --------------------------------------------------------------------------- printing


def _say(text: str, indent: str = "   ") -> None:
    """One paragraph, wrapped at 100 columns, continuation lines indented."""
    heading = text[:1].isdigit()  # "2. ..." starts at the margin
    click.echo(
        textwrap.fill(
            text,
            100,
            initial_indent="" if heading else indent,
            subsequent_indent="   " if heading else indent + "  ",
            break_on_hyphens=False,
        )
    )


def _row(label: str, values, width: int = 15) -> str:
    cells = "".join(
        f"{u.quantity(f, v):>{width}s}" if v is not None else f"{'-':>{width}s}"
        for f, v in zip(_FIELDS, values, strict=True)
    )
    return f"   {label:26s}{cells}"


def _print_monitor(res: dict) -> None:
    echo = click.echo
    echo("antenna-metrology demo on the telescope-110m digital twin")
    echo("")
    echo(
        f"1. Live monitoring for {u.duration_s(res['duration_s'])}: every chain at its "
        "design rate, stored, a sensor fault half-way"
    )
    _say(
        f"latency from a reading's arrival to its output: p50 "
        f"{u.number(res['latency_p50_ms'], 3)} ms, p99 {u.number(res['latency_p99_ms'], 3)} ms; "
        f"the pipeline used {u.number(res['step_cpu_s_per_s'], 2)} s of CPU per s of data; "
        f"store {res['store']}"
    )
    echo("")
    echo(
        "   accuracy against the twin's truth: RMS of (estimate - truth), then the mean sigma "
        "the chain reported"
    )
    echo("   " + " " * 26 + "".join(f"{f.rsplit('_', 1)[0]:>15s}" for f in _FIELDS))
    for name, c in res["chains"].items():
        if "rms" not in c:
            continue
        title = _CHAIN_TITLE.get(name, name)
        echo(_row(f"{title}", c["rms"]))
        echo(_row("  reported sigma", c["mean_sigma"]))
        if c.get("crlb_sigma") is not None:
            echo(_row("  bound (CRLB, nominal)", c["crlb_sigma"]))
        st = ", ".join(f"{k} {v}" for k, v in sorted(c["statuses"].items()))
        samples = "" if c.get("samples") is None else f"{c['samples']:,} readings, "
        echo(
            f"   {'':26s}{samples}{c['solves']} poses ({c['compared']} of them at a time the "
            f"truth was sampled); statuses {st}"
        )
        if "fusion" in c:
            echo(f"   {'':26s}fused by covariance: " + _counts(c["fusion"]))
    hx = res["chains"].get("hexapod")
    if hx:
        sc = u.scale_for("mm", hx["last_correction_mm"])  # one unit for the six struts
        struts = ", ".join(
            f"{n} {sc(v)}" for n, v in zip(u.strut_names(), hx["last_correction_mm"], strict=True)
        )
        cmd = hx.get("commands", {})
        _say(
            f"hexapod: {hx['solves']} strut commands ("
            + _counts(cmd, {"moved": "moved", "dead-band": "in the dead band"})
            + f"); strut length changes from nominal now {struts}"
        )
    en = res["chains"].get("encoders")
    if en:
        rms = en.get("elevation_deg_rms")
        _say(
            f"encoders: {en['samples']:,} readings, elevation RMS against the truth "
            f"{u.angle_deg(rms) if rms is not None else 'n/a'}; elevation correction: "
            f"{en.get('correction_note') or 'none'} (the elevation rows' status is the "
            "correction's: no-data until the run has covered the arc; the elevation itself is "
            "measured)"
        )
    _say(
        "the FBG and fused rows have no separate bound: their reported sigma is the noise "
        "propagated through the linear estimator (iFEM + least squares) plus the strain "
        "model's own error (0.4 % of the displacement, spread evenly over the components: "
        "docs/fbg.md, 'Model error'); RMS and sigma agreeing is the check"
    )
    _print_fault(res.get("fault") or {})


def _counts(d: dict, names: dict[str, str] | None = None) -> str:
    names = names or {}
    return ", ".join(f"{v} {names.get(k, k)}" for k, v in sorted(d.items(), key=lambda kv: -kv[1]))


def _print_fault(f: dict) -> None:
    if not f:
        return
    echo = click.echo
    t_inj = f.get("injected_t_s")
    echo("")
    echo(f"   fault: {f['sensor']} {f['kind']}, injected half-way")

    def rel(t) -> str:
        return "-" if t is None or t_inj is None else f"{u.duration_s(t - t_inj)} after"

    det = f.get("detected") or []
    if det:
        d = det[0]
        echo(f"     detected by the {d['source']} chain {rel(d['t_s'])} the injection")
    else:
        echo(f"     NOT detected as a fault of {f['sensor']}")
    for s in f.get("status_changes", [])[:6]:
        echo(f"     {s['chain']} status {s.get('from')} -> {s.get('to')} {rel(s['t_s'])}")
    after = f.get("statuses_after") or {}
    if after:
        echo("     rows after it: " + "; ".join(f"{ch} {_counts(st)}" for ch, st in after.items()))
    ex = {k: v for k, v in (f.get("excluded_after") or {}).items() if k}
    if ex:
        echo(
            "     left out of the FBG solves after it: "
            + ", ".join(f"{k} in {v}" for k, v in ex.items())
            + " (only the chains that use the grating are degraded)"
        )
    if f.get("other_detections"):
        echo(f"     ({f['other_detections']} fault event(s) of other sensors in the run)")


def _pose_line(p: dict[str, float]) -> str:
    return u.pose([p[k] for k in _FIELDS])


def _print_validation(res: dict, first: int) -> None:
    echo = click.echo
    n = first
    t = res["table2"]
    s = t["solutions"]
    echo("")
    _say(
        f"{n}. The paper's optical case (Lin et al. 2022, Table 2: 3 beams from 6 m on one PSD), "
        "exact spots"
    )
    echo(f"   true PSD displacement: {_pose_line(t['truth_relative'])}")
    echo(
        f"   {len(s['poses'])} poses facing the beams fit the three spots exactly "
        f"(to round-off: {u.length_mm(max(s['spot_error_max_um']) * 1e-3)} at worst):"
    )
    for p in s["poses"]:
        echo(
            "     rx "
            + u.angle_deg(p["rx_deg"])
            + ", ry "
            + u.angle_deg(p["ry_deg"])
            + ", rz "
            + u.angle_deg(p["rz_deg"])
        )
    pick = s["from_nominal"]
    _say(
        "three spots (6 numbers) for 6 unknowns: the spots do not determine the pose. "
        f"Every solver says so (status {s['from_nominal_status']}, the other poses listed); "
        "from the nominal start it gives rx "
        + u.angle_deg(pick["rx_deg"])
        + ", ry "
        + u.angle_deg(pick["ry_deg"])
        + (" (here the truth: the root nearest the start)" if s["from_nominal_is_truth"] else "")
        + ". The paper reports one solution without saying how it was chosen; a telescope "
        "needs more beams (telescope-110m: 12 beams on 4 PSDs, 18 degrees of freedom to spare)."
    )
    r, h = t["rigid"], t["paper_helmert"]
    _say(
        "exact rigid fit of the 3D spots (Umeyama): error "
        f"{u.length_mm(r['translation_error_mm'])}, {u.angle_deg(r['rotation_error_deg'])} "
        "(round-off)"
    )
    hp = h["pose"]
    _say(
        "the paper's linearised fit (Eq. 15-17) prints rx "
        + f"{hp['rx_deg']:.4f}, ry {hp['ry_deg']:.4f}, rz {hp['rz_deg']:.4f} deg (its Table 3): "
        + f"{u.angle_deg(h['rotation_error_deg'])} from the truth, "
        + f"{u.length_mm(h['translation_error_mm'])} in position; the small-angle model's bias"
    )
    m = res["montecarlo"]
    n += 1
    echo("")
    _say(
        f"{n}. Optical chain at its bound: telescope-110m twin, {m['detectors']} PSDs and "
        f"{m['beams']} beams at 6 m, {m['frames']:,} frames of a sagging subreflector, "
        "1 µm spot noise"
    )
    echo("   " + " " * 26 + "".join(f"{f.rsplit('_', 1)[0]:>15s}" for f in _FIELDS))
    echo(_row("RMS of ML poses - truth", [m["rms"][k] for k in _FIELDS]))
    echo(_row("Cramer-Rao bound", [m["crlb"][k] for k in _FIELDS]))
    echo("   statuses: " + _counts(m["statuses"]))
    c = res["compensation"]
    n += 1
    echo("")
    _say(
        f"{n}. Contact chain + hexapod, the seed lab model (four 1 m legs, 37.5 kg subreflector): "
        "PyNite sag -> FBG readings (1 pm / 0.1 K noise) -> iFEM -> platform pose -> strut "
        f"command; subreflector error, RMS of {c['repeats']} samples"
    )
    rows = c["rows"]
    # one unit per column: the largest number of the column chooses it
    cols = {
        (k, q): u.scale_for("mm" if q == "translation_mm" else "arcsec", [r[k][q] for r in rows])
        for k in ("uncorrected", "fbg")
        for q in ("translation_mm", "rotation_arcsec")
    }
    echo(f"   {'pitch':>9s}  {'uncorrected':>26s}  {'after correction':>26s}")
    for row in rows:
        cells = [
            f"{cols[k, 'translation_mm'](row[k]['translation_mm'])} / "
            f"{cols[k, 'rotation_arcsec'](row[k]['rotation_arcsec'])}"
            for k in ("uncorrected", "fbg")
        ]
        echo(f"   {row['pitch_deg']:>5g} deg  {cells[0]:>26s}  {cells[1]:>26s}")
    _say(
        "pitch 0 is the zenith, where the twin is undeformed (docs/conventions.md): there a "
        "correction can only add the chain's noise"
    )
    tr = c["telescope"]
    _say(
        "telescope-110m at pitch 90 (25 m legs, with noise): uncorrected "
        + _err(tr["uncorrected"])
        + ", after the FBG correction "
        + _err(tr["fbg"])
        + ", then trimmed by the PSDs "
        + _err(tr["fbg+psd"])
    )
    e = res["encoders"]
    n += 1
    echo("")
    _say(
        f"{n}. Elevation mechanism, the seed lab twin (5 -> 90 -> 5 deg at 1 deg/s), "
        "encoders A, B, C, D"
    )
    runs = e["runs"]
    # one unit per quantity across the runs (the largest value chooses it)
    bl = u.scale_for("deg", [r[k] for r in runs for k in ("backlash_mean_deg", "backlash_max_deg")])
    br = u.scale_for("deg", [r["bearing_mean_deg"] for r in runs])
    for row in runs:
        line = (
            f"   {row['run']:6s} drive: backlash D-A mean {bl(row['backlash_mean_deg'])}, "
            f"max {bl(row['backlash_max_deg'])}; bearing D-C mean {br(row['bearing_mean_deg'])}"
        )
        if row["run"] != "single":
            line += f" (backlash {row['backlash_mean_change_pct']:+.1f} % of the single drive's)"
        echo(line)
    tp, rt, rr = e["tpoint_arcsec"], e["round_trip_rms_arcsec"], e["residual_rms_arcsec"]
    _say(
        "shaft-encoder correction (TPOINT terms): "
        + ", ".join(f"{k} {u.angle_deg(tp[k] / 3600)}" for k in ("IE", "ECEC", "ECES"))
        + f"; residual RMS over both directions {u.angle_deg(rt['uncorrected'] / 3600)} -> "
        + f"{u.angle_deg(rt['tpoint_applied'] / 3600)} with the three terms "
        + f"({u.angle_deg(rr['harmonic_up'] / 3600)} going up with the harmonic model; the "
        + "rest is the direction-dependent part no term removes)"
    )


def _err(d: dict) -> str:
    return f"{u.length_mm(d['translation_mm'])} / {u.angle_deg(d['rotation_arcsec'] / 3600)}"


def _print_pointing(p: dict, number: int) -> None:
    echo = click.echo
    echo("")
    _say(
        f"{number}. Pointing on the sky (docs/pointing.md): telescope-110m, elevations 5-90 deg, "
        "against QiTai's 2.5 arcsec"
    )
    for line in p["lines"]:
        _say(line)
    _say(
        "the elevation mechanism in this budget is the twin's telescope-scale estimate "
        "([encoders.twin]: 60 arcsec backlash, 3 arcsec bearing error; docs/encoders.md), not a "
        "measurement: with the lab-scale mechanism the requirement is not met (docs/pointing.md)"
    )
