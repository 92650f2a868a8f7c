"""The PSD paper's two set-ups, reproduced (docs/psd.md, tests/psd/test_validation.py).

* :func:`table2_case`: the simulation of Lin et al. 2022, Table 2 (exact spots).
* :func:`experiment_protocol`: the 41-position experiment of Sec. 8 with beams
  like Eq. 18-20: the PSD on an X-Z stage, the first 31 positions calibrate the
  beams (stage position + 2D spot = 3D point on the beam), the last 10 are
  solved and compared with the stage. The paper's figures of the stage path
  are missing; the path used here is stated in :data:`STAGE_PATH_NOTE`.
"""

from __future__ import annotations

import dataclasses
import tomllib
from typing import Any

import numpy as np

from ..config import example_text, parse_config
from ..frames import POSE_FIELDS, compose, pose_difference, transform_points
from ..psd.calibration import fit_beams
from ..psd.crlb import crlb
from ..psd.data import spots_to_frames
from ..psd.model import Layout
from ..psd.simulate import simulate_spots
from ..psd.solve import solve_poses

__all__ = ["STAGE_PATH_NOTE", "experiment_protocol", "stage_path", "table2_case"]

TABLE2_DISPLACEMENT = np.array([1.0, 0.5, 1.5, 3.0, 2.0, 4.0])
STAGE_PATH_NOTE = (
    "41 stage positions: Z from -20 to +20 mm in 1 mm steps, X cycling through "
    "-2, -1, 0, 1, 2 mm; no rotation (the paper's Fig. 13 is missing)"
)


def _layout(name: str) -> Layout:
    return Layout.from_config(parse_config(tomllib.loads(example_text(name))).psd)


def _summary(err: np.ndarray) -> dict[str, float]:
    rms = np.sqrt(np.nanmean(err**2, axis=0))
    return {k: float(v) for k, v in zip(POSE_FIELDS, rms, strict=True)}


def table2_case() -> dict[str, Any]:
    """Every method on the exact Table 2 spots; errors and alternatives."""
    lay = _layout("seed-psd-table2")
    truth = compose(lay.body_nominal, TABLE2_DISPLACEMENT)
    sd, sb = lay.all_slots()
    uv = lay.predict(truth, sd, sb)[0][None]
    out: dict[str, Any] = {"truth": truth.tolist()}
    for method in ("paper", "rigid", "ml"):
        res = solve_poses(lay, sd, sb, uv, method=method, start=truth)
        err = pose_difference(truth, res.pose[0])
        out[method] = {
            "pose": res.pose[0].tolist(),
            "error": {k: float(v) for k, v in zip(POSE_FIELDS, err, strict=True)},
            "status": str(res.status[0]),
            "alternatives": res.alternatives.get(0, np.zeros((0, 6))).tolist(),
        }
    out["crlb_1um"] = crlb(lay, truth, noise_um=1.0).as_dict()
    return out


def stage_path(n: int = 41) -> np.ndarray:
    """Stage displacements (n, 6) of the experiment protocol."""
    k = np.arange(n)
    x = (k % 5) - 2.0
    z = -20.0 + 40.0 * k / max(n - 1, 1)
    return np.column_stack([x, np.zeros(n), z, np.zeros((n, 3))])


def experiment_protocol(
    *,
    noise_um: float = 1.0,
    seed: int = 0,
    n_fit: int = 31,
    n_eval: int = 10,
    repeats: int = 1,
) -> dict[str, Any]:
    """Simulate the Sec. 8 experiment and evaluate every method.

    Returns RMS errors per pose component over the evaluation positions (and
    repeats), per calibration method, with the statuses seen and the CRLB.
    """
    truth_lay = _layout("seed-psd-experiment")
    path = stage_path(n_fit + n_eval)
    poses = compose(truth_lay.body_nominal, path)
    results: dict[str, Any] = {
        "stage_path": STAGE_PATH_NOTE,
        "noise_um": noise_um,
        "repeats": repeats,
    }
    errs: dict[str, list[np.ndarray]] = {}
    statuses: dict[str, list[str]] = {}
    rng = np.random.default_rng(seed)
    for _ in range(repeats):
        cols = simulate_spots(
            truth_lay,
            poses,
            np.arange(len(poses)) * 0.1,
            noise_um=noise_um,
            seed=int(rng.integers(1 << 31)),
        )
        fd = spots_to_frames(truth_lay, cols)
        # calibration points: the stage's known position carries the 2D spot to 3D
        fit_f = fd.frame < n_fit
        body = transform_points(
            truth_lay.mounts[fd.slot_det][None],
            np.concatenate([fd.uv_mm[fit_f], np.zeros((*fd.uv_mm[fit_f].shape[:-1], 1))], -1)[
                ..., None, :
            ],
        )[..., 0, :]
        pts = transform_points(poses[fd.frame[fit_f]][:, None], body[:, :, None, :])[:, :, 0]
        names = np.array([truth_lay.beam_names[b] for b in fd.slot_beam], dtype=object)
        for calib in ("paper", "tls"):
            fits = fit_beams(np.tile(names, fit_f.sum()), pts.reshape(-1, 3), method=calib)
            lay = dataclasses.replace(
                truth_lay,
                origins_mm=np.array(
                    [
                        fits[b].emitter_point(5780.0)  # lasers 5.78 m away
                        for b in truth_lay.beam_names
                    ]
                ),
                directions=np.array([fits[b].direction for b in truth_lay.beam_names]),
            )
            ev = ~fit_f
            for method in ("paper", "rigid", "ml", "ml-no-rotation"):
                # the stage does not rotate: "ml-no-rotation" holds the three
                # angles at zero, the constrained solve for DOFs the layout
                # cannot see
                fixed = ("rx_deg", "ry_deg", "rz_deg") if method == "ml-no-rotation" else ()
                res = solve_poses(
                    lay,
                    fd.slot_det,
                    fd.slot_beam,
                    fd.uv_mm[ev],
                    method="ml" if fixed else method,
                    fixed=fixed,
                    start=lay.body_nominal,
                    init="start" if fixed else "rigid",
                )
                key = f"{calib}-lines/{method}"
                errs.setdefault(key, []).append(pose_difference(poses[fd.frame[ev]], res.pose))
                statuses.setdefault(key, []).extend(res.status.tolist())
    for key, e in errs.items():
        results[key] = {
            "rms": _summary(np.concatenate(e)),
            "statuses": {s: statuses[key].count(s) for s in sorted(set(statuses[key]))},
        }
    results["crlb"] = crlb(truth_lay, poses[n_fit], noise_um=noise_um).as_dict()
    return results
