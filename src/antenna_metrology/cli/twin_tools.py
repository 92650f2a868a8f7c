"""``antmet twin poses`` (poses to simulate) and ``antmet compare`` (an estimate against
the truth): the path from the twin to a truth comparison (docs/psd.md)."""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from .common import (
    TABLE_OUT,
    Integer,
    Number,
    bad_input_exits,
    emit_json,
    parse_range,
    pitch_option,
)


@click.command("poses")
@click.option("--grid", help="Every combination: NAME=LO:HI:STEP[,NAME=VALUE...] (x_mm .. rz_deg).")
@click.option("--random", "n_random", type=Integer(1, 1_000_000), help="N uniform poses.")
@click.option("--range", "ranges", help="--random: NAME=LO:HI[,NAME=VALUE...].")
@pitch_option("elevation", what="The gravity profile at these pitches")
@click.option(
    "--config",
    "config_path",
    type=click.Path(dir_okay=False, exists=True, path_type=Path),
    help="--pitch-deg: [fbg] and [hexapod]; --absolute: [psd] body_nominal.",
)
@click.option(
    "--absolute",
    is_flag=True,
    help="Write body-to-antenna poses (compose(body_nominal, displacement)), as psd solve "
    "writes them; default: displacements from nominal (psd simulate --relative).",
)
@click.option("--dt-s", type=Number(0, 1e6, lo_open=True, unit="s"), default=0.1, show_default=True)
@click.option("--seed", type=Integer(0), default=0, show_default=True)
@click.option("-o", "--output", required=True, type=TABLE_OUT)
@click.option("--json", "as_json", is_flag=True)
def twin_poses(
    grid, n_random, ranges, elevation, config_path, absolute, dt_s, seed, output, as_json
):
    """Write a poses table for the twin: a grid, random poses or the gravity profile."""
    from ..config import load_config
    from ..errors import InputError
    from ..frames import POSE_FIELDS, compose
    from ..io import write_table
    from ..io.formats import SCHEMAS
    from ..twin.poses import elevation_poses, grid_poses, parse_ranges, random_poses

    with bad_input_exits():
        given = [x is not None for x in (grid, n_random, elevation)]
        if sum(given) != 1:
            raise InputError("give exactly one of --grid, --random N (with --range), --pitch-deg")
        if (ranges is not None) != (n_random is not None):
            raise InputError("--random N and --range go together")
        cfg = load_config(config_path) if config_path is not None else None
        if (elevation is not None or absolute) and cfg is None:
            raise InputError("--pitch-deg and --absolute need --config CONFIG")
        pitch = None
        if grid is not None:
            poses = grid_poses(parse_ranges(grid, steps=True))
        elif n_random is not None:
            poses = random_poses(n_random, parse_ranges(ranges, steps=False), seed)
        else:
            from .common import progress

            pitch = parse_range(elevation, "--pitch-deg", unit="deg")
            with progress(not as_json).stage(f"gravity poses at {pitch.size} pitches"):
                poses = elevation_poses(cfg, pitch)
        if absolute:
            if cfg.psd is None:
                raise InputError("--absolute needs a configuration with [psd] (its body_nominal)")
            from ..psd import Layout

            poses = compose(Layout.from_config(cfg.psd).body_nominal, poses)
        n = len(poses)
        # frame times to 1 ns: 3 * 0.1 is written as 0.3, not 0.30000000000000004
        cols = {"frame": np.arange(n), "t_s": np.round(np.arange(n) * dt_s, 9)}
        cols.update({k: poses[:, j] for j, k in enumerate(POSE_FIELDS)})
        cols["status"] = np.full(n, "ok", dtype=object)
        write_table(output, SCHEMAS["poses"], cols)
    doc = {
        "output": str(output),
        "poses": n,
        "relative": not absolute,
        "min": dict(zip(POSE_FIELDS, poses.min(axis=0).tolist(), strict=True)),
        "max": dict(zip(POSE_FIELDS, poses.max(axis=0).tolist(), strict=True)),
    }
    if pitch is not None:
        doc["pitch_deg"] = pitch.tolist()
    if as_json:
        emit_json(doc)
    else:
        from ..units import quantity

        kind = "displacements from nominal" if not absolute else "absolute (body to antenna)"
        click.echo(f"{n} poses ({kind}) -> {output}")
        for k in POSE_FIELDS:
            lo, hi = doc["min"][k], doc["max"][k]
            if lo != 0.0 or hi != 0.0:
                click.echo(f"  {k.split('_')[0]:3s} {quantity(k, lo)} .. {quantity(k, hi)}")


@click.command("compare")
@click.argument("truth_path", metavar="TRUTH", type=click.Path(dir_okay=False, path_type=Path))
@click.argument(
    "estimate_path", metavar="ESTIMATE", type=click.Path(dir_okay=False, path_type=Path)
)
@click.option(
    "--config",
    "config_path",
    type=click.Path(dir_okay=False, exists=True, path_type=Path),
    help="For --truth-relative / --estimate-relative: [psd] body_nominal.",
)
@click.option("--truth-relative", is_flag=True, help="TRUTH holds displacements from nominal.")
@click.option("--estimate-relative", is_flag=True, help="ESTIMATE holds displacements.")
@click.option(
    "--status",
    "statuses",
    default="ok",
    show_default=True,
    help="The estimate's statuses that count, comma-separated.",
)
@click.option("--json", "as_json", is_flag=True)
def compare(truth_path, estimate_path, config_path, truth_relative, estimate_relative,
            statuses, as_json):  # fmt: skip
    """Compare ESTIMATE poses (psd solve's output) with TRUTH poses, frame by frame.

    Per pose component: bias, RMS, max, the estimate's mean reported sigma and its
    coverage (fraction within one sigma; 68.3 % for an honest sigma), in µm and arcsec.
    """
    from ..config import load_config
    from ..errors import InputError
    from ..io import read_table
    from ..io.formats import SCHEMAS
    from ..twin.compare import compare_poses

    with bad_input_exits():
        nominal = None
        if truth_relative != estimate_relative:
            if config_path is None:
                raise InputError(
                    "one table is relative and the other absolute: give --config CONFIG "
                    "(its [psd] body_nominal composes them)"
                )
            cfg = load_config(config_path)
            if cfg.psd is None:
                raise InputError(f"{config_path}: no [psd] section (its body_nominal is needed)")
            from ..psd import Layout

            nominal = Layout.from_config(cfg.psd).body_nominal
        truth = read_table(truth_path, SCHEMAS["poses"])
        est = read_table(estimate_path, SCHEMAS["poses"])
        res = compare_poses(
            truth.columns,
            est.columns,
            statuses=_statuses(statuses),
            truth_nominal=nominal if truth_relative else None,
            estimate_nominal=nominal if estimate_relative else None,
        )
        if res.n == 0:
            raise InputError(
                f"no pose to compare: every matched estimate was left out {res.excluded}"
            )
    dt = res.max_time_difference_s
    if dt is not None and dt > 1e-3:  # 1 ms: far beyond the writers' round-off of t_s
        from ..units import duration_s

        click.echo(
            f"antmet: warning: frames are matched by number, but a frame's t_s differs by up "
            f"to {duration_s(dt)} between the truth and the estimate: are they of the same run?",
            err=True,
        )
    off = max((abs(d.bias) for d in res.dofs[:3] if d.bias == d.bias), default=0.0)
    if off > 1e5:  # > 100 mm (the biases are in µm): a relative table beside an absolute one
        from ..units import length_mm

        flags = []
        if truth_relative:
            flags.append("--truth-relative")
        if estimate_relative:
            flags.append("--estimate-relative")
        given = ", ".join(flags) if flags else "neither --truth-relative nor --estimate-relative"
        click.echo(
            f"antmet: warning: a bias of {length_mm(off / 1000)} (given: {given}): is one "
            "table relative to nominal and the other absolute? (--truth-relative / "
            "--estimate-relative with --config)",
            err=True,
        )
    if as_json:
        emit_json(res.as_dict())
    else:
        click.echo(res.text())


def _statuses(text: str) -> list[str]:
    """``--status``: known pose statuses only (a misspelt one matched nothing, silently)."""
    from ..errors import InputError
    from ..io.formats import POSE_STATUSES

    got = [x.strip() for x in text.split(",") if x.strip()]
    bad = [x for x in got if x not in POSE_STATUSES]
    if bad or not got:
        raise InputError(
            f"--status {text!r}: expected statuses of the poses format, comma-separated, from "
            f"{list(POSE_STATUSES)}" + (f"; unknown: {bad}" if bad else "")
        )
    return got
