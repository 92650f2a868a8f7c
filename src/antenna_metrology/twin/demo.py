"""The validation story on the built-in digital twin (``antmet demo``, ``make demo``).

``antmet demo`` first runs the monitor on the twin (service/demo.py); then this
module runs what an engineer checks the chains against, on simulated data with
known truth (nothing here is canned):

1. optical chain, Lin et al. 2022 Table 2 set-up: moves the PSD by the paper's
   pose and computes the exact spots from the beam/plane geometry; shows that
   **four poses fit the three spots exactly** (the paper's case is ambiguous),
   the exact rigid fit (Umeyama) and the paper's linearised seven-parameter fit
   (Eq. 15-17), whose error is measured on the angles it prints;
2. the optical chain end to end on the telescope-scale twin: simulated 2D
   spots of a sagging subreflector, maximum-likelihood poses, errors against
   the truth beside the Cramer-Rao bound;
3. contact chain and hexapod: the lab structure sags with pitch (PyNite
   forward model), noisy FBG readings -> iFEM -> platform pose -> hexapod
   command; the subreflector's residual error against the uncorrected one;
4. elevation mechanism: the twin's four count streams, single and dual drive,
   backlash and bearing errors separated, the shaft encoder's correction.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from ..config import EXAMPLES, load_config, write_examples
from ..frames import (
    POSE_FIELDS,
    compose,
    euler_deg_from_rotation,
    helmert_fit,
    helmert_matrix,
    pose_difference,
    pose_to_dict,
    rotation_angle_deg,
    rotation_from_euler_deg,
    transform_points,
    umeyama,
)
from ..psd import Layout, SpotFrames, crlb, simulate_spots, solve_poses

__all__ = ["TABLE2_TRUTH", "run_demo"]

log = logging.getLogger(__name__)

#: Lin et al. 2022, Table 2: PSD translation (1, 0.5, 1.5) mm, rotation (3, 2, 4) deg.
TABLE2_TRUTH = np.array([1.0, 0.5, 1.5, 3.0, 2.0, 4.0])


def _pose_error(estimate: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """Translation error (mm, antenna frame) and rotation error angle (deg)."""
    d = pose_difference(truth, estimate)
    return {
        "translation_error_mm": float(np.linalg.norm(estimate[..., :3] - truth[..., :3])),
        "rotation_error_deg": float(rotation_angle_deg(rotation_from_euler_deg(d[3:]))),
    }


def run_demo(
    workdir: str | Path,
    *,
    n_frames: int = 20000,
    seed: int = 1,
    progress: Callable[[Iterable[Any], str], Iterable[Any]] | None = None,
) -> dict[str, Any]:
    """Run the demo; returns a JSON-serialisable dict of its results.

    Parameters
    ----------
    workdir : path
        Where configurations and tables are written (created if needed).
    n_frames : int
        Frames of the Monte Carlo.
    seed : int
        Seed of the noise generator.
    progress : callable, optional
        ``progress(iterable, label)`` wrapping the steps (a CLI progress bar).
    """
    wd = Path(workdir)
    steps = ["configs", "table2", "montecarlo", "compensation", "encoders"]
    it = progress(steps, "demo") if progress else steps
    out: dict[str, Any] = {}
    for step in it:
        if step == "configs":
            paths = write_examples(wd / "configs", overwrite=True)
            # the examples as files: the steps below read them as a user would
            out["configs"] = {p.stem: load_config(p).sections() for p in paths}
            missing = set(EXAMPLES) - set(out["configs"])
            if missing:  # pragma: no cover - write_examples writes every example
                raise RuntimeError(f"examples not written: {sorted(missing)}")
        elif step == "table2":
            out["table2"] = _table2(wd / "configs" / "seed-psd-table2.toml")
        elif step == "montecarlo":
            out["montecarlo"] = _montecarlo(wd / "configs" / "seed-psd-table2.toml", n_frames, seed)
        elif step == "compensation":
            out["compensation"] = _compensation(wd / "configs" / "seed-lab-compensation.toml", seed)
        elif step == "encoders":
            out["encoders"] = _encoders(wd / "configs" / "seed-elevation-lab.toml", seed)
    return out


def _spots_3d(lay: Layout, body2antenna: np.ndarray):
    """Exact spots on the Table 2 detector: 3D in body and antenna frames."""
    names, uv, inside = lay.spots_on_detector(lay.detector_names[0], body2antenna)
    if not np.all(inside):
        raise RuntimeError("demo geometry: a beam misses the detector")
    p_body = lay.spot_points_body(np.zeros(len(names), dtype=np.int64), uv)
    p_ant = transform_points(body2antenna, p_body)
    return names, uv, p_body, p_ant


def _table2(cfg_path: Path) -> dict[str, Any]:
    cfg = load_config(cfg_path)
    assert cfg.psd is not None
    nominal = cfg.psd.body_nominal.as_array()
    # The paper's displacement, in the body's axes about the PSD centre.
    truth = compose(nominal, TABLE2_TRUTH)
    names, uv, p_body, p_ant = _spots_3d(Layout.from_config(cfg.psd), truth)
    rigid = umeyama(p_body, p_ant)
    rigid_pose = rigid.pose
    # The paper's fit: P_T = dP + (1 + k) M(e) P with its Eq. 13 matrix, the
    # coordinate-frame convention M = I - [e]x, so the active angles are -e.
    hf = helmert_fit(p_body, p_ant, "coordinate_frame")
    eps = hf.params[4:]
    paper_pose = np.concatenate([hf.params[:3], np.rad2deg(-eps)])
    # M(e) itself maps body to antenna; orthonormalise it (nearest rotation)
    # only to measure its angular error against the truth.
    u, _, vt = np.linalg.svd(helmert_matrix(eps, "coordinate_frame"))
    paper_pose_proper = np.concatenate([hf.params[:3], euler_deg_from_rotation(u @ vt)])
    return {
        "solutions": _exact_solutions(cfg, truth, uv),
        "truth": pose_to_dict(truth),
        "truth_relative": pose_to_dict(TABLE2_TRUTH),
        "spots_uv_mm": {n: [float(a), float(b)] for n, (a, b) in zip(names, uv, strict=True)},
        "spots_antenna_mm": {n: [float(x) for x in p] for n, p in zip(names, p_ant, strict=True)},
        "rigid": {
            "pose": pose_to_dict(rigid_pose),
            **_pose_error(rigid_pose, truth),
            "rms_mm": float(rigid.rms_mm),
        },
        "paper_helmert": {
            "pose": pose_to_dict(paper_pose),
            "scale_k": float(hf.params[3]),
            # the error of the pose as printed (its angles read as the pose's angles)
            **_pose_error(paper_pose, truth),
            # and of its matrix M(e), re-orthogonalised (what Eq. 17 actually fits)
            "matrix_rotation_error_deg": _pose_error(paper_pose_proper, truth)[
                "rotation_error_deg"
            ],
            "rms_mm": float(hf.rms_mm),
        },
    }


def _exact_solutions(cfg, truth: np.ndarray, uv: np.ndarray) -> dict[str, Any]:
    """Every pose facing the beams that reproduces the three exact spots.

    The all-candidate solver (``init="rigid"``, Eq. 6-11 reconstruction of every
    real root) on the noise-free spots; each solution's spots are recomputed by
    the forward model and compared with the measured ones.
    """
    assert cfg.psd is not None
    lay = Layout.from_config(cfg.psd)
    frames = SpotFrames.from_columns(
        lay, simulate_spots(lay, truth[None], np.zeros(1), noise_um=0.0, seed=0)
    )
    res = solve_poses(lay, frames, init="rigid")
    poses = np.vstack([res.body2antenna[:1], res.alternatives.get(0, np.empty((0, 6)))])
    rel = np.array([pose_difference(lay.body_nominal, p) for p in poses])
    back = simulate_spots(lay, poses, np.zeros(len(poses)), noise_um=0.0, seed=0)
    duv = np.hypot(
        back["u_mm"] - np.tile(uv[:, 0], len(poses)), back["v_mm"] - np.tile(uv[:, 1], len(poses))
    )
    worst_um = duv.reshape(len(poses), -1).max(axis=1) * 1e3
    # what a solve from the nominal pose gives, and says (init="start": one LM start)
    start = solve_poses(lay, frames, init="start")
    start_rel = pose_difference(lay.body_nominal, start.body2antenna[0])
    return {
        "status": str(res.status[0]),
        "poses": [pose_to_dict(p) for p in rel],
        "spot_error_max_um": [float(w) for w in worst_um],
        "from_nominal": pose_to_dict(start_rel),
        "from_nominal_status": str(start.status[0]),
        "from_nominal_is_truth": bool(np.allclose(start_rel, TABLE2_TRUTH, atol=1e-6)),
    }


def _montecarlo(cfg_path: Path, n: int, seed: int) -> dict[str, Any]:
    """The optical chain end to end on the telescope-scale twin: simulated 2D
    spots (1 um noise, 1 um quantisation) of a subreflector sagging with
    elevation, solved by maximum likelihood, compared with the truth and the
    Cramer-Rao bound."""
    cfg = load_config(cfg_path.parent / "telescope-110m.toml")
    assert cfg.psd is not None
    lay = Layout.from_config(cfg.psd)
    rng = np.random.default_rng(seed)
    el = rng.uniform(5.0, 90.0, n)
    # a gravity-like sag: lateral droop ~ cos(el), axial ~ sin(el), a tilt with it,
    # plus 0.1 mm / 0.002 deg of random motion
    sag = np.column_stack(
        [
            np.zeros(n),
            -2.0 * np.cos(np.deg2rad(el)),
            -0.5 * np.sin(np.deg2rad(el)),
            0.02 * np.cos(np.deg2rad(el)),
            np.zeros(n),
            np.zeros(n),
        ]
    )
    sag += np.column_stack([rng.normal(0, 0.1, (n, 3)), rng.normal(0, 0.002, (n, 3))])
    truth = compose(lay.body_nominal, sag)
    cols = simulate_spots(lay, truth, np.arange(n) * 0.1, seed=seed)
    res = solve_poses(lay, SpotFrames.from_columns(lay, cols), init="start")
    ok = res.status == "ok"
    d = pose_difference(truth[ok], res.body2antenna[ok])
    rms = np.sqrt(np.mean(d**2, axis=0))
    bound = crlb(lay, lay.body_nominal)
    return {
        "frames": n,
        "detectors": len(lay.detector_names),
        "beams": len(lay.beam_names),
        "statuses": {
            k: int(v) for k, v in zip(*np.unique(res.status, return_counts=True), strict=True)
        },
        "rms": {k: float(v) for k, v in zip(POSE_FIELDS, rms, strict=True)},
        "crlb": {k: float(v) for k, v in zip(POSE_FIELDS, bound.sigma, strict=True)},
    }


def _compensation(cfg_path: Path, seed: int) -> dict[str, Any]:
    """Contact chain and hexapod end to end: the lab structure sags with
    elevation (PyNite forward model), FBG readings with 1 pm / 0.1 K noise,
    iFEM, platform pose, hexapod command, residual subreflector error."""
    from .closed_loop import closed_loop

    cfg = load_config(cfg_path)
    out = closed_loop(cfg, [0.0, 30.0, 60.0, 90.0], noise=True, repeats=20, seed=seed).as_dict()
    # telescope scale: FBG first, then the PSDs trim what is left
    tel = load_config(cfg_path.parent / "telescope-110m.toml")
    out["telescope"] = closed_loop(tel, [90.0], noise=True, repeats=10, seed=seed).rows[0].as_dict()
    return out


def _encoders(cfg_path: Path, seed: int) -> dict[str, Any]:
    """Elevation mechanism: twin count streams, single and dual drive, error
    separation, and the correction model of the shaft encoder."""
    from ..encoders import (
        EncoderSet,
        MechanismTwin,
        analyze_log,
        compare_runs,
        fit_correction,
        simulate_log,
    )

    section = load_config(cfg_path).encoders
    assert section is not None
    enc = EncoderSet.from_config(section)
    runs = {}
    for drive in ("single", "dual"):
        cols, _ = simulate_log(enc, MechanismTwin(drive=drive), seed=seed)
        runs[drive] = analyze_log(cols, enc)
    cm = fit_correction(runs["single"], "bearing")
    return {
        "runs": compare_runs(runs, "single").as_dict()["rows"],
        "tpoint_arcsec": cm.tpoint_arcsec,
        "tpoint_sigma_arcsec": cm.tpoint_sigma_arcsec,
        "round_trip_rms_arcsec": cm.round_trip_rms_arcsec,
        "warnings": cm.warnings,
        "issues": {drive: len(an.issues) for drive, an in runs.items()},
        "residual_rms_arcsec": {k: v * 3600 for k, v in cm.residual_rms_deg.items()},
    }
