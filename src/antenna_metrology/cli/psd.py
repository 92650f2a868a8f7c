"""``antmet psd ...``: the optical chain on the command line."""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import click
import numpy as np

from ..errors import InputError
from .common import (
    EXIT_BAD_INPUT,
    PLOT_OUT,
    TABLE_OUT,
    TOML_OUT,
    Integer,
    Number,
    OutputFile,
    bad_input_exits,
    config_section,
    emit_json,
    parse_integers,
    parse_numbers,
    progress,
    write_toml,
)

POSE_HELP = "X,Y,Z,RX,RY,RZ in mm and deg (body2antenna)"


def _parse_pose(text: str) -> np.ndarray:
    return parse_numbers(text, 6, f"--pose ({POSE_HELP})")


def _layout(config: Path):
    from ..psd import Layout

    return Layout.from_config(config_section(config, "psd"))


@click.group()
def psd() -> None:
    """Optical chain: laser beams and PSDs -> subreflector pose."""


@psd.command("fit-beams")
@click.argument("calibration", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--method", type=click.Choice(["tls", "paper"]), default="tls", show_default=True)
@click.option(
    "--towards",
    default="0,0,1",
    show_default=True,
    help="Direction the light travels (orients the fitted lines).",
)
@click.option(
    "--upstream-mm",
    type=Number(0, 1e7, lo_open=True, unit="mm"),
    default=1000.0,
    show_default=True,
    help="Written origins lie this far before the calibration points.",
)
@click.option("--outlier-sigma", type=Number(0, 1e3, lo_open=True), default=4.0, show_default=True)
@click.option(
    "--config",
    "config_path",
    type=click.Path(dir_okay=False, path_type=Path),
    help="The configuration these beams belong to: the fragment keeps each beam's "
    "'detector' (from CONFIG, else the detector the fitted beam reaches at body_nominal), "
    "so that it replaces CONFIG's [[psd.beams]] as it is.",
)
@click.option(
    "-o",
    "--output",
    type=TOML_OUT,
    help="Write the beams as a TOML [[psd.beams]] fragment (replaces a configuration's "
    "[[psd.beams]] tables).",
)
@click.option("--json", "as_json", is_flag=True)
def fit_beams(
    calibration, method, towards, upstream_mm, outlier_sigma, config_path, output, as_json
):
    """Fit a 3D line to each beam's calibration points (beam, x_mm, y_mm, z_mm)."""
    from ..io import BEAM_CALIBRATION, read_table
    from ..psd import fit_beams as fit
    from ..units import angle_deg, length_mm, number

    warnings: list[str] = []
    with bad_input_exits():
        table = read_table(calibration, BEAM_CALIBRATION)
        ref = parse_numbers(towards, 3, "--towards")
        if not np.any(ref):
            raise InputError("--towards: expected the direction the light travels, got 0,0,0")
        pts = np.column_stack([table["x_mm"], table["y_mm"], table["z_mm"]])
        fits = fit(
            table["beam"], pts, method=method, reference_direction=ref, outlier_sigma=outlier_sigma
        )
        detectors = _beam_detectors(config_path, fits, upstream_mm, warnings) if config_path else {}
    doc = {"method": method, "beams": {name: f.as_dict() for name, f in fits.items()}}
    for name, d in detectors.items():
        doc["beams"][name]["detector"] = d
    if output:
        beams = []
        for n, f in fits.items():
            b = {
                "name": n,
                "origin_mm": f.emitter_point(upstream_mm).tolist(),
                "direction": f.direction.tolist(),
            }
            if detectors.get(n):
                b["detector"] = detectors[n]
            beams.append(b)
        write_toml(
            output,
            {"psd": {"beams": beams}},
            header=f"Beams fitted ({method}) from {calibration}; origins {upstream_mm} mm "
            "upstream of the calibration points.\nReplace the configuration's [[psd.beams]] "
            "tables with these (same names"
            + (f", detectors as in {config_path}" if config_path else "")
            + ").",
        )
        doc["output"] = str(output)
        if not config_path:
            warnings.append(
                f"{output} has no 'detector' keys (which detector each beam is aimed at): "
                "give --config CONFIG to keep them"
            )
    if as_json:
        emit_json(doc)
    else:
        for name, b in doc["beams"].items():
            # the direction's one-sigma as an angle: |sigma of the unit vector| (rad)
            ang = float(np.degrees(np.sqrt(np.sum(np.square(b["sigma_direction"])))))
            click.echo(
                f"{name}: rms {length_mm(b['rms_mm'])} over {b['points']} points, "
                f"{b['outliers']} outliers; direction ("
                + ", ".join(number(v, 6) for v in b["direction"])
                + f") ± {angle_deg(ang)}"
                + (f", aimed at {b['detector']}" if b.get("detector") else "")
            )
        if output:
            click.echo(
                f"fragment: {output}"
                + (
                    f" (into the configuration: antmet config merge {config_path} {output} "
                    "-o NEW.toml)"
                    if config_path
                    else ""
                )
            )
    for w in warnings:
        click.echo(f"antmet: warning: {w}", err=True)


def _beam_detectors(config_path, fits, upstream_mm, warnings) -> dict[str, str]:
    """Each fitted beam's detector: the configuration's, else the one it reaches at the
    nominal pose (front face, on the active area), else none (with a warning)."""
    from dataclasses import replace

    from ..psd import Layout

    section = config_section(config_path, "psd")
    lay = Layout.from_config(section)
    known = {b.name: b.detector for b in section.beams}
    names = list(fits)
    fitted = replace(
        lay,
        beam_names=tuple(names),
        origins_mm=np.array([fits[n].emitter_point(upstream_mm) for n in names]),
        directions=np.array([fits[n].direction for n in names]),
        beam_detectors=(),
    )
    sd, sb = fitted.all_slots()
    _, _, inside, _ = fitted.predict(fitted.body_nominal, sd, sb)
    out: dict[str, str] = {}
    for j, n in enumerate(names):
        hits = [fitted.detector_names[d] for d in sd[(sb == j) & inside]]
        if known.get(n):
            out[n] = known[n]
            if hits and known[n] not in hits:
                warnings.append(
                    f"beam {n}: aimed at {known[n]} in {config_path}, but the fitted line "
                    f"reaches {', '.join(hits)} at body_nominal"
                )
        elif len(hits) == 1:
            out[n] = hits[0]
        elif n not in known:
            warnings.append(f"beam {n} is not in {config_path}: no detector written for it")
    missing = [n for n in known if n not in fits]
    if missing:
        warnings.append(
            f"{config_path} has beams without calibration points: {', '.join(missing)} "
            "(keep their tables when replacing)"
        )
    return out


@psd.command()
@click.argument("config", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--poses",
    "poses_file",
    type=click.Path(dir_okay=False, path_type=Path),
    required=True,
    help="Poses table (body2antenna, or displacements with --relative).",
)
@click.option("--relative", is_flag=True, help="Poses are displacements from body_nominal.")
@click.option(
    "--noise-um",
    type=Number(0, 1e4, unit="um"),
    default=None,
    help="Spot noise; default the detectors'. 0: exact spots.",
)
@click.option(
    "--dropout",
    type=Number(0, 1, hi_open=True),
    default=None,
    help="Probability a reading is lost (default: the config's).",
)
@click.option("--seed", type=Integer(0), default=0, show_default=True)
@click.option("-o", "--output", type=TABLE_OUT, required=True)
@click.option(
    "--plot",
    type=PLOT_OUT,
    help="Write a figure of the spots on each detector (PNG).",
)
@click.option("--json", "as_json", is_flag=True)
def simulate(config, poses_file, relative, noise_um, dropout, seed, output, plot, as_json):
    """Simulate spot readings for the poses in POSES (docs/formats.md)."""
    from ..frames import POSE_FIELDS, compose
    from ..io import POSES, SPOTS, read_table, write_table
    from ..psd import Layout, SpotFrames, simulate_spots

    with bad_input_exits():
        psd_cfg = config_section(config, "psd")
        lay = Layout.from_config(psd_cfg)
        table = read_table(poses_file, POSES)
        if len(table) == 0:
            raise InputError(f"no frames in {poses_file}")
        poses = np.column_stack([table[k] for k in POSE_FIELDS])
        if not np.isfinite(poses).all():
            raise InputError(f"{poses_file}: every pose to simulate needs six numbers")
        if relative:
            poses = compose(lay.body_nominal, poses)
        p = psd_cfg.dropout_probability if dropout is None else dropout
        cols = simulate_spots(
            lay, poses, table["t_s"], noise_um=noise_um, dropout_probability=p, seed=seed
        )
        if plot:
            from ..report.psd import plot_spots

            plot.parent.mkdir(parents=True, exist_ok=True)
            frames = SpotFrames.from_columns(lay, cols)  # frame = row of the poses table
            plot_spots(lay, frames, poses[frames.frame], path=plot)
        cols["frame"] = table["frame"][cols["frame"]]
        write_table(output, SPOTS, cols)
    counts = _spot_counts(lay, poses, cols)
    doc = {
        "output": str(output),
        "frames": len(table),
        "readings": len(cols["frame"]),
        "lost": counts["lost"],
        "off_detector": counts["off_detector"],
        "frames_off_detector": counts["frames_off_detector"],
        "spots_at_nominal": counts["spots_at_nominal"],
        "plot": str(plot) if plot else None,
    }
    if as_json:
        emit_json(doc)
    else:
        click.echo(
            f"{output}: {doc['readings']} readings for {doc['frames']} frames; "
            f"{doc['lost']} lost (dropout), {doc['off_detector']} spots off their detector "
            f"in {doc['frames_off_detector']} frames"
        )
    if doc["off_detector"]:
        hint = (
            "; are the poses displacements from nominal (give --relative)?"
            if not relative and counts["frames_off_detector"] == len(table)
            else ""
        )
        click.echo(
            f"antmet: warning: {doc['off_detector']} of {doc['spots_at_nominal'] * doc['frames']}"
            f" spots ({doc['spots_at_nominal']} per frame on the detectors at the nominal pose) "
            f"fell off the active area in {doc['frames_off_detector']} of {doc['frames']} "
            "frames: those poses lie "
            "outside the layout's measuring range and frames left with too few spots "
            f"cannot be solved (keep the poses within the range, or widen it){hint}",
            err=True,
        )


def _spot_counts(lay, poses: np.ndarray, cols: dict) -> dict[str, int]:
    """Readings lost to dropout, and spots the pose moved off their detector.

    A spot is off its detector when its (detector, beam) pair lands on the active
    area at the nominal pose but not at the frame's pose: the pose is outside the
    measuring range (not a lost reading, which dropout models).
    """
    sd, sb = lay.all_slots()
    _, _, inside, _ = lay.predict(poses, sd, sb)
    _, _, at_nominal, _ = lay.predict(lay.body_nominal, sd, sb)
    off = at_nominal[None, :] & ~inside
    # multiplexed firing writes an aimed beam that missed its detector as a NaN row:
    # those are off the detector, not lost
    missed = 0
    if lay.multiplexed and lay.beam_detectors:
        index = {n: i for i, n in enumerate(lay.detector_names)}
        aim = np.array([index.get(n, -1) for n in lay.beam_detectors])
        aimed = (aim[sb] == sd) & ~lay.imaging[sd]
        missed = int((aimed[None, :] & ~inside).sum())
    nan_rows = int(np.isnan(np.asarray(cols["u_mm"], dtype=float)).sum())
    return {
        "lost": max(nan_rows - missed, 0),
        "off_detector": int(off.sum()),
        "frames_off_detector": int(off.any(1).sum()),
        "spots_at_nominal": int(at_nominal.sum()),
    }


@psd.command()
@click.argument("config", type=click.Path(dir_okay=False, path_type=Path))
@click.argument("spots", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "-o",
    "--output",
    type=TABLE_OUT,
    help="Poses table to write (with one-sigma columns).",
)
@click.option(
    "--method", type=click.Choice(["ml", "rigid", "paper"]), default="ml", show_default=True
)
@click.option(
    "--no-sigma",
    is_flag=True,
    help="rigid/paper: skip the propagation of the noise through the method (64 runs per "
    "frame); sigma is then not given (NaN), never the ml bound in its place.",
)
@click.option(
    "--init",
    type=click.Choice(["track", "rigid", "start"]),
    default="track",
    show_default=True,
    help="Method ml: track = each frame from the previous frame's pose, the rigid start "
    "at the first frame, after a gap or a frame without a good pose, and when the tracked "
    "fit is poor (chi2 p-value < 1e-6: a wrong minimum or a bad spot; docs/psd.md); "
    "rigid = every frame from all rigid candidates (also lists alternative minima; "
    "40-130x slower); start = every frame from the nominal pose.",
)
@click.option(
    "--fix",
    default="",
    help="Pose components held exactly at the start value, which here is the nominal "
    "body pose (body_nominal), e.g. rx_deg,ry_deg. Method ml only.",
)
@click.option(
    "--chunk",
    type=Integer(1),
    default=5000,
    show_default=True,
    help="Frames per solver call (bounds the solver's memory).",
)
@click.option(
    "--chunk-rows",
    type=Integer(1),
    default=65536,
    show_default=True,
    help="Rows of SPOTS read at a time (bounds the memory; results do not depend on it).",
)
@click.option(
    "--plot",
    type=PLOT_OUT,
    help="Write a figure of the pose against time with its one-sigma band (PNG; keeps "
    "every frame's result in memory).",
)
@click.option(
    "--truth",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Poses table of the true poses (same frames): --plot then shows the errors.",
)
@click.option(
    "--relative",
    is_flag=True,
    help="Poses relative to the nominal: the poses written (-o, with their one-sigma) and "
    "the --truth read are displacements from body_nominal, as psd simulate --relative and "
    "antmet twin poses take them (default: body2antenna).",
)
@click.option(
    "--report",
    type=OutputFile((".html",)),
    help="Write a self-contained HTML report (metadata, per-DOF table, plots, issues).",
)
@click.option("--json", "as_json", is_flag=True)
def solve(
    config,
    spots,
    output,
    method,
    no_sigma,
    init,
    fix,
    chunk,
    chunk_rows,
    plot,
    truth,
    relative,
    report,
    as_json,
):
    """Solve the subreflector pose of every frame in SPOTS.

    SPOTS is read and solved chunk by chunk (its rows in frame order), and the
    poses are written as they come: memory stays bounded by the chunk sizes.
    """
    from ..io import POSES, SPOTS
    from ..io.tables import TableWriter, iter_table
    from ..psd import PoseProcessor, PoseResult, RunSummary, relative_poses
    from ..psd.lm import prefer_compiled

    with bad_input_exits():
        if fix and method != "ml":
            raise InputError(f"--fix applies to --method ml only, not {method}")
        if report is not None and report.suffix.lower() not in (".html", ".htm"):
            raise InputError(f"--report: expected a file ending in .html, got {str(report)!r}")
        if report is not None and not (report.parent if str(report.parent) else Path(".")).is_dir():
            raise InputError(f"--report: the folder {str(report.parent)!r} does not exist")
        lay = _layout(config)
        # the compiled kernel is loaded up front when the whole file is worth it,
        # so that every chunk takes the same path (docs/psd.md)
        frames_guess = _frames_estimate(spots, len(lay.beam_names))
        prefer_compiled(frames_guess, tracked=init == "track" and method == "ml")
        proc = PoseProcessor(
            lay,
            method=method,
            init=init,
            fixed=[f for f in fix.split(",") if f],
            propagate_sigma=not no_sigma,
        )
        summary = RunSummary()
        stats = _SigmaStats()
        kept: list[PoseResult] = []
        keep = bool(plot or truth or report)
        show = progress(not as_json)
        with TableWriter(output, POSES) if output else _NoWriter() as writer:
            chunks = _spot_chunks(lay, spots, SPOTS, iter_table, chunk_rows)
            for frames in show(_read_ahead(chunks), "solving (chunks)", stream=True):
                res = proc.process_all(frames, chunk_frames=chunk)
                out = res
                if relative:
                    d, c = relative_poses(lay.body_nominal, res.body2antenna, res.covariance_mm_deg)
                    out = replace(res, body2antenna=d, covariance_mm_deg=c)
                writer.write(out.columns())
                summary.add(res)
                stats.add(out)
                if keep:
                    kept.append(res)
            if summary.frames == 0:
                raise InputError(f"no frames in {spots}")
        res = PoseResult.concatenate(kept) if keep else None
        true_poses = _truth_poses(truth, res.frame) if truth else None
        if true_poses is not None and relative:
            from ..frames import compose

            true_poses = compose(lay.body_nominal, true_poses)
    if plot:
        from ..report.psd import plot_pose_errors

        with bad_input_exits():
            plot.parent.mkdir(parents=True, exist_ok=True)
            res_plot = res
            if relative:
                d, c = relative_poses(lay.body_nominal, res.body2antenna, res.covariance_mm_deg)
                res_plot = replace(res, body2antenna=d, covariance_mm_deg=c)
            t_plot = (
                None
                if true_poses is None
                else (relative_poses(lay.body_nominal, true_poses)[0] if relative else true_poses)
            )
            plot_pose_errors(res_plot, t_plot, path=plot)
    if report:
        from ..report.html import run_metadata
        from ..report.psd import solve_report

        with bad_input_exits():
            meta = run_metadata(
                config,
                parameters={
                    "spots": str(spots),
                    "method": method,
                    "init": init,
                    "truth": str(truth) if truth else "(none)",
                    "poses": "relative to body_nominal" if relative else "body2antenna",
                },
            )
            solve_report(
                res,
                meta,
                truth=true_poses,
                relative_to=lay.body_nominal if relative else None,
                path=report,
            )
    doc_all = summary.as_dict()
    doc = {
        **{k: doc_all.pop(k) for k in ("frames", "method", "statuses")},
        "output": str(output) if output else None,
        "plot": str(plot) if plot else None,
        "report": str(report) if report else None,
        "relative": bool(relative),
        "sigma_ok": stats.as_dict(),
        **doc_all,
    }
    if as_json:
        emit_json(doc)
    else:
        from ..units import limited

        click.echo(
            f"{doc['frames']} frames solved ({method}, sigma {doc['sigma_source']}): "
            + ", ".join(f"{k} {v}" for k, v in doc["statuses"].items())
        )
        for line in stats.lines(relative):
            click.echo(f"  {line}")
        if doc["rejected"]:
            click.echo(f"  {len(doc['rejected'])} frame(s) with rejected spots (robust re-solve)")
        problems = [f"  frame {f}: {m}" for f, m in doc["problems"].items()]
        for line in limited(problems, 10, what="more frames with a message (--json lists all)"):
            click.echo(line if line.startswith("  ") else f"  {line}")
        if report:
            click.echo(f"report: {report}")
    from ..units import length_mm

    if true_poses is not None:
        # a truth table of displacements read as absolute poses, or (with --relative) an
        # absolute one read as displacements: the whole body_nominal offset shows up as an
        # "error" (review 5: the second case was silent, a -6000 mm bias in the report)
        ok = np.isfinite(res.body2antenna).all(1)
        if ok.any():
            off = np.median(np.linalg.norm(res.body2antenna[ok, :3] - true_poses[ok, :3], axis=1))
            nom = float(np.linalg.norm(lay.body_nominal[:3]))
            if nom > 0 and abs(off - nom) < 0.1 * nom:
                doc["warnings"].append(
                    f"the estimates differ from --truth by {length_mm(off)}, the size of "
                    "body_nominal: "
                    + (
                        "is the truth absolute (body2antenna)? --relative reads it as "
                        "displacements from nominal"
                        if relative
                        else "is the truth relative to nominal (give --relative)?"
                    )
                )
    for w in doc["warnings"]:
        click.echo(f"antmet: warning: {w}", err=True)
    counts = doc["statuses"]
    if counts.get("bad-input", 0) == doc["frames"]:
        # nothing could be read as a spot: the file is wrong, not the frames
        first = next(iter(doc["problems"].values()), "")
        click.echo(f"antmet: error: {spots}: every frame is bad input; first: {first}", err=True)
        sys.exit(EXIT_BAD_INPUT)


class _SigmaStats:
    """Smallest and largest one-sigma per DOF over the ok frames of a run, chunk by chunk
    (order-independent: the same for any --chunk / --chunk-rows)."""

    def __init__(self) -> None:
        self.n = 0
        self.smallest = np.full(6, np.inf)
        self.largest = np.zeros(6)

    def add(self, res) -> None:
        ok = (np.asarray(res.status) == "ok") & np.isfinite(res.body2antenna).all(1)
        if not ok.any():
            return
        sig = np.sqrt(np.clip(np.diagonal(res.covariance_mm_deg[ok], axis1=-2, axis2=-1), 0, None))
        good = np.isfinite(sig).all(1)
        if not good.any():
            return
        self.n += int(good.sum())
        self.smallest = np.minimum(self.smallest, sig[good].min(0))
        self.largest = np.maximum(self.largest, sig[good].max(0))

    def as_dict(self) -> dict:
        from ..frames import POSE_FIELDS

        if self.n == 0:
            return {"frames": 0}
        return {
            "frames": self.n,
            "smallest": dict(zip(POSE_FIELDS, self.smallest.tolist(), strict=True)),
            "largest": dict(zip(POSE_FIELDS, self.largest.tolist(), strict=True)),
        }

    def lines(self, relative: bool) -> list[str]:
        from ..units import POSE_FIELDS, quantity

        if self.n == 0:
            return []

        def span(k: str, lo: float, hi: float) -> str:
            # one value when every frame has the same sigma (to the 4 digits shown)
            a, b = quantity(k, lo), quantity(k, hi)
            return a if a == b else f"{a} to {b}"

        return [
            f"one-sigma over the {self.n} ok frames: "
            + ", ".join(
                f"{k.split('_')[0]} {span(k, lo, hi)}"
                for k, lo, hi in zip(POSE_FIELDS, self.smallest, self.largest, strict=True)
            )
            + ("; poses written relative to body_nominal" if relative else "")
        ]


class _NoWriter:
    """Stands in for a TableWriter when no output is asked for."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def write(self, columns) -> None:
        pass


def _frames_estimate(path: Path, spots_per_frame: int) -> int:
    """About how many frames a spots file holds (Parquet: its row count; CSV: its
    size at about 40 bytes a row); 0 if it cannot be told."""
    try:
        if path.suffix.lower() in (".parquet", ".pq"):
            import pyarrow.parquet as pq

            rows = pq.ParquetFile(path).metadata.num_rows
        else:
            rows = path.stat().st_size // 40
    except Exception:  # the reader reports the real problem
        return 0
    return int(rows) // max(spots_per_frame, 1)


def _read_ahead(chunks, depth: int = 2):
    """The items of ``chunks``, produced by a thread up to ``depth`` ahead: the
    next chunk is read and converted while this one is solved (Arrow and the
    compiled kernel release the GIL). Order, results and errors are those of
    iterating ``chunks`` directly; memory is at most ``depth + 1`` chunks."""
    import queue
    import threading

    q: queue.Queue = queue.Queue(maxsize=depth)
    done = object()
    stop = threading.Event()

    def work() -> None:
        try:
            for item in chunks:
                while not stop.is_set():
                    try:
                        q.put((item, None), timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if stop.is_set():
                    return
        except BaseException as exc:  # handed to the consumer, raised there
            q.put((done, exc))
            return
        q.put((done, None))

    thread = threading.Thread(target=work, name="antmet-read-ahead", daemon=True)
    thread.start()
    try:
        while True:
            item, exc = q.get()
            if exc is not None:
                raise exc
            if item is done:
                return
            yield item
    finally:
        stop.set()
        thread.join(timeout=5)


def _spot_chunks(lay, path: Path, schema, iter_table, chunk_rows: int):
    """SpotFrames of the file chunk by chunk, every frame whole: the rows of a
    chunk's last frame are held back and go with the next chunk (the reader
    checks that the rows come in frame order)."""
    from ..psd import SpotFrames

    pending: dict[str, np.ndarray] | None = None
    pending_row = 0
    for table in iter_table(path, schema, chunk_rows=chunk_rows):
        if len(table) == 0:
            continue
        cols = {k: np.asarray(v) for k, v in table.columns.items()}
        first_row = table.first_row
        if pending is not None:
            cols = {k: np.concatenate([pending[k], cols[k]]) for k in cols}
            first_row = pending_row
        frame = cols["frame"]
        cut = int(np.searchsorted(frame, frame[-1], side="left"))
        pending = {k: v[cut:] for k, v in cols.items()}
        pending_row = first_row + cut
        if cut:
            yield SpotFrames.from_columns(
                lay, {k: v[:cut] for k, v in cols.items()}, source=str(path), first_row=first_row
            )
    if pending is not None:
        yield SpotFrames.from_columns(lay, pending, source=str(path), first_row=pending_row)


def _truth_poses(path: Path, frame: np.ndarray) -> np.ndarray:
    """The poses of a poses table for the given frame numbers (InputError if missing)."""
    from ..frames import POSE_FIELDS
    from ..io import POSES, read_table

    table = read_table(path, POSES)
    row = {int(f): i for i, f in enumerate(np.asarray(table["frame"]).tolist())}
    missing = [int(f) for f in frame if int(f) not in row]
    if missing:
        from ..units import limited

        raise InputError(
            f"{path}: no truth for frame(s) [{', '.join(limited(map(str, missing), 10))}]"
        )
    poses = np.column_stack([np.asarray(table[k], dtype=float) for k in POSE_FIELDS])
    return poses[[row[int(f)] for f in frame]]


@psd.command()
@click.argument("config", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--pose", "pose_text", required=True, help=POSE_HELP)
@click.option(
    "--relative",
    is_flag=True,
    help="Poses relative to the nominal: --pose is a displacement from body_nominal and "
    "the bound is that of the displacement's components (as psd solve --relative writes).",
)
@click.option(
    "--noise-um",
    type=Number(0, 1e4, lo_open=True, unit="um"),
    default=None,
    help="Spot noise per coordinate, without quantisation (default: the detectors' noise "
    "with the resolution's q^2/12, as the solvers use).",
)
@click.option("--fix", default="", help="Pose components known exactly.")
@click.option("--json", "as_json", is_flag=True)
def crlb(config, pose_text, relative, noise_um, fix, as_json):
    """Cramer-Rao lower bound of each pose DOF at POSE."""
    from ..frames import POSE_FIELDS
    from ..psd import crlb as bound
    from ..psd import relative_poses
    from ..units import number, quantity

    with bad_input_exits():
        lay = _layout(config)
        pose = _parse_pose(pose_text)
        if relative:
            from ..frames import compose

            pose = compose(lay.body_nominal, pose)
        fixed = [f for f in fix.split(",") if f]
        b = bound(lay, pose, noise_um=noise_um, fixed=fixed)
    doc = b.as_dict()
    hint = (
        "Likely cause: too few spots on the detectors at this pose (outside the measuring "
        "range, or the beams miss the detectors); check --pose"
        + ("" if relative else " (a displacement from body_nominal needs --relative)")
    )
    if all(v is None for v in doc["sigma"].values()):
        click.echo(f"antmet: error: no pose component is observable: {doc['reason']}. {hint}",
                   err=True)  # fmt: skip
        sys.exit(EXIT_BAD_INPUT)
    doc["relative"] = bool(relative)
    if relative and doc["status"] == "ok":
        _, cov = relative_poses(lay.body_nominal, pose[None], np.asarray(b.covariance)[None])
        sig = np.sqrt(np.clip(np.diag(cov[0]), 0, None))
        doc["sigma"] = {k: float(v) for k, v in zip(POSE_FIELDS, sig, strict=True)}
    if as_json:
        emit_json(doc)
    else:
        kind = "displacement from body_nominal" if relative else "body2antenna"
        click.echo(f"one-sigma lower bound ({kind}), {doc['n_spots']} spots:")
        for k, v in doc["sigma"].items():
            text = "not observable" if v is None else quantity(k, v)
            click.echo(f"  {k.split('_')[0]:3s} " + ("held fixed (--fix)" if k in fixed else text))
        cond = "inf" if doc["condition"] is None else number(doc["condition"])
        click.echo(f"  condition number {cond} (1: DOFs independent)")
    if doc["status"] != "ok":
        click.echo(
            f"antmet: warning: not observable at this pose: {doc['reason']}. {hint}, or hold "
            "those components with --fix",
            err=True,
        )
    else:
        # formally observable, but a one-sigma beyond what a subreflector moves (10 mm, 1 deg)
        # measures nothing (review 5: rx 279.4 deg, condition 1.7e6, said nowhere)
        weak = [
            f"{k.split('_')[0]} {quantity(k, v)}"
            for k, v in doc["sigma"].items()
            if v is not None and k not in fixed and v > (10.0 if k.endswith("_mm") else 1.0)
        ]
        if weak:
            click.echo(
                f"antmet: warning: weakly observable at this pose: one-sigma {', '.join(weak)} "
                f"(condition number {number(doc['condition'])}): the layout hardly sees these "
                "components (more beams or detectors, or hold them with --fix; docs/psd.md)",
                err=True,
            )


@psd.command()
@click.option(
    "--distance-mm", type=Number(0, 1e6, lo_open=True, unit="mm"), default=6000.0, show_default=True
)
@click.option(
    "--range-mm", type=Number(0, 1e3, lo_open=True, unit="mm"), default=5.0, show_default=True
)
@click.option(
    "--range-deg", type=Number(0, 10, lo_open=True, unit="deg"), default=0.1, show_default=True
)
@click.option(
    "--noise-um", type=Number(0, 1e4, lo_open=True, unit="um"), default=1.0, show_default=True
)
@click.option(
    "--resolution-um",
    type=Number(0, 1e4, unit="um"),
    default=1.0,
    show_default=True,
    help="The PSDs' read-out resolution (its q^2/12 adds to the noise, as in the solvers; "
    "written to the layout). 0: no quantisation.",
)
@click.option(
    "--detector-mm", type=Number(0, 1e3, lo_open=True, unit="mm"), default=10.0, show_default=True
)
@click.option("--detectors", default="3,4,6", show_default=True, help="Counts to try.")
@click.option(
    "--mount-radius-mm",
    type=Number(0, 1e5, lo_open=True, unit="mm"),
    default=600.0,
    show_default=True,
)
@click.option(
    "--max-inclination-deg",
    type=Number(0, 80, lo_open=True, unit="deg"),
    default=20.0,
    show_default=True,
)
@click.option(
    "--target-mm", type=Number(0, 1e3, lo_open=True, unit="mm"), default=0.005, show_default=True
)
@click.option(
    "--target-deg", type=Number(0, 10, lo_open=True, unit="deg"), default=0.0005, show_default=True
)
@click.option(
    "--spot-radius-mm",
    type=Number(0, 1e3, unit="mm"),
    default=1.0,
    show_default=True,
    help="Edge margin: spots count only this far inside the active area.",
)
@click.option(
    "--samples",
    type=Integer(65, 1_000_000),  # the bound of every pose is held at once: ~0.5 kB each
    default=10_064,
    show_default=True,
    help="Poses checked: the 64 corners of the range plus random inner poses "
    "(and the nominal pose besides).",
)
@click.option(
    "--reading-rate-hz",
    type=Number(0, 1e9, lo_open=True, unit="Hz"),
    default=10_000.0,
    show_default=True,
    help="Readings per second of one PSD (one beam per reading).",
)
@click.option(
    "--pose-rate-hz",
    type=Number(0, 1e9, lo_open=True, unit="Hz"),
    default=100.0,
    show_default=True,
    help="Required poses per second.",
)
@click.option(
    "-o",
    "--output",
    type=TOML_OUT,
    help="Write the chosen layout as a configuration file.",
)
@click.option("--json", "as_json", is_flag=True)
def design(
    distance_mm,
    range_mm,
    range_deg,
    noise_um,
    resolution_um,
    detector_mm,
    detectors,
    mount_radius_mm,
    max_inclination_deg,
    target_mm,
    target_deg,
    spot_radius_mm,
    samples,
    reading_rate_hz,
    pose_rate_hz,
    output,
    as_json,
):
    """Lay out a laser array that covers the motion range; report its worst-case bound.

    The claim is checked on the 64 corners of the range and --samples - 64
    seeded random poses, with spots a spot radius inside the edge. Exits 3
    (refused) when no layout meets the targets or the pose rate.
    """
    from ..psd import DesignSpec, design_array

    with bad_input_exits():
        counts = parse_integers(detectors, "--detectors", lo=1, hi=64)
        spec = DesignSpec(
            distance_mm=distance_mm,
            range_mm=range_mm,
            range_deg=range_deg,
            noise_um=noise_um,
            resolution_um=resolution_um,
            detector_size_mm=detector_mm,
            n_detectors=counts,
            mount_radius_mm=mount_radius_mm,
            max_inclination_deg=max_inclination_deg,
            target_sigma_mm=target_mm,
            target_sigma_deg=target_deg,
            spot_radius_mm=spot_radius_mm,
            n_samples=samples,
            psd_reading_rate_hz=reading_rate_hz,
            pose_rate_hz=pose_rate_hz,
        )
        if spot_radius_mm * 2 >= detector_mm:
            raise InputError(
                f"--spot-radius-mm {spot_radius_mm}: leaves no usable area on a "
                f"{detector_mm} mm detector"
            )
        res = design_array(spec, progress=progress(not as_json))
    if output and res.layout is not None and res.met:
        write_toml(
            output,
            {
                "schema_version": 1,
                "telescope": {"name": "designed-psd-array", "description": "antmet psd design"},
                "psd": res.layout.to_config(),
            },
            header="PSD laser array from antmet psd design",
        )
    targets = {
        "sigma_mm": target_mm,
        "sigma_deg": target_deg,
        "covered_fraction": 1.0,
        "min_spots_per_detector": spec.min_beams,
        "pose_rate_hz": pose_rate_hz,
        "plan_misses": 0,
    }
    doc = {**res.as_dict(), "targets": targets, "output": str(output) if output else None}
    c = doc["chosen"]
    default_samples = DesignSpec().n_samples
    if samples < default_samples:
        click.echo(
            f"antmet: warning: --samples {samples}: the claim is checked at {samples + 1} poses "
            f"only (default {default_samples + 1}); a worst case between them is less likely "
            "to be found, so the claim is weaker (use the default for a design to build)",
            err=True,
        )
    if as_json:
        emit_json(doc)
    elif c is None:
        click.echo("no layout covers the range with the given hardware")
    else:
        _print_design(c, targets, spec)
    if not doc["met"]:
        from .common import exit_refused

        exit_refused(
            (
                "no layout meets the targets over the whole range at the required pose rate"
                if c is not None
                else "no layout covers the range with the given hardware"
            )
            + (f"; {output} not written" if output else "")
        )


def _print_design(c: dict, targets: dict, spec) -> None:
    """The chosen layout with every target next to what it achieved."""
    from ..units import POSE_FIELDS, angle_deg, length_mm, number, quantity

    def mark(ok: bool) -> str:
        return "ok" if ok else "NOT MET"

    click.echo(
        f"{'meets' if c['meets_target'] else 'does NOT meet'} the targets: {c['n_detectors']} "
        f"detectors, {c['beams']} beams, inclination {angle_deg(c['inclination_deg'])}; "
        f"checked at {c['samples']} poses (the 64 corners of the range, "
        f"{max(c['samples'] - 65, 0)} random inner ones and the nominal pose)"
    )
    click.echo(
        f"  range ± {length_mm(spec.range_mm)} and ± {angle_deg(spec.range_deg)} at "
        f"{length_mm(spec.distance_mm)}; noise {length_mm(spec.noise_um * 1e-3)}, resolution "
        f"{length_mm(spec.resolution_um * 1e-3)}; spots counted "
        f"{length_mm(c['spot_radius_mm'])} inside the edge"
    )
    click.echo(f"  {'':28s} {'target':>16s} {'achieved':>16s}")
    for k in POSE_FIELDS:
        t = targets["sigma_mm"] if k.endswith("_mm") else targets["sigma_deg"]
        v = c["worst_sigma"][k]
        click.echo(
            f"  {'worst one-sigma ' + k.split('_')[0]:28s} {'<= ' + quantity(k, t):>16s} "
            f"{quantity(k, v):>16s}  {mark(v <= t)}"
        )
    rows = [
        (
            "range covered",
            "100 %",
            f"{number(100 * c['covered_fraction'])} %",
            c["covered_fraction"] >= 1.0,
        ),
        (
            "spots per detector (fewest)",
            f">= {targets['min_spots_per_detector']}",
            str(c["min_spots_per_detector"]),
            c["min_spots_per_detector"] >= targets["min_spots_per_detector"],
        ),
        (
            "pose rate",
            f">= {number(c['required_pose_rate_hz'])} Hz",
            f"{number(c['pose_rate_hz'])} Hz",
            c["pose_rate_hz"] >= c["required_pose_rate_hz"],
        ),
        ("firing-plan misses", "0", str(c["plan_misses"]), c["plan_misses"] == 0),
    ]
    for name, t, v, ok in rows:
        click.echo(f"  {name:28s} {t:>16s} {v:>16s}  {mark(ok)}")
    click.echo(
        f"  firing planned from the previous pose: <= {c['readings_per_psd_per_pose']} readings "
        f"per PSD per pose (mean {number(c['mean_readings_per_psd_per_pose'])}) at "
        f"{number(c['psd_reading_rate_hz'])} readings/s"
    )


@psd.command()
@click.option("--repeats", type=Integer(1), default=20, show_default=True)
@click.option("--json", "as_json", is_flag=True)
def validate(repeats, as_json):
    """Reproduce the paper's Table 2 simulation and its 41-position experiment."""
    from ..twin.psd_validation import experiment_protocol, table2_case
    from ..units import angle_deg, length_mm, quantity

    show = progress(not as_json)
    with show.stage("Table 2 case"):
        t2 = table2_case().as_dict()
    with show.stage(f"experiment ({repeats} repeats)"):
        ex = experiment_protocol(repeats=repeats).as_dict()
    doc = {"table2": t2, "experiment": ex}
    if as_json:
        emit_json(doc)
        return
    t = doc["table2"]
    click.echo(
        "Table 2 (exact spots): largest component of each method's pose difference from the "
        "truth (the demo's paper-fit figure is the rotation angle between them instead)"
    )
    for m in ("paper", "rigid", "ml"):
        e = t[m]["error"]
        click.echo(
            f"  {m:6s} {t[m]['status']:10s} translation "
            f"{length_mm(max(abs(e[k]) for k in ('x_mm', 'y_mm', 'z_mm')))}, rotation "
            f"{angle_deg(max(abs(e[k]) for k in ('rx_deg', 'ry_deg', 'rz_deg')))}, "
            f"{len(t[m]['alternatives'])} other solutions"
        )
    click.echo(f"Experiment ({repeats} repeats, 1 µm noise), RMS error over the last 10 positions:")
    for k, v in doc["experiment"].items():
        if isinstance(v, dict) and "rms" in v:
            r = v["rms"]
            click.echo(
                f"  {k:26s} " + ", ".join(f"{n.split('_')[0]} {quantity(n, r[n])}" for n in r)
            )
