"""Closed loop in the twin: the structure sags with elevation, a chain measures,
the hexapod corrects, and the subreflector's residual error is reported.

* truth: the FBG forward model (PyNite) gives the fixed platform's rigid motion
  ``(dU, R1)`` at each elevation; the subreflector rides on the hexapod, so
  uncorrected it moves with the platform;
* ``fbg`` chain: simulated wavelengths (noise optional) -> strains -> iFEM ->
  platform displacement -> :func:`compensation_command` (Eq. A1-A2);
* ``psd`` chain (when the configuration has ``[psd]``): simulated spots of the
  subreflector's displacement -> ML pose -> :func:`command_from_measured_subreflector`;
* ``fbg+psd``: the FBG correction first (it works at any sag), then the PSD
  measures what is left (now inside its small range) and the hexapod trims it;
* the corrected pose is the true platform motion composed with the command; the
  residual against the nominal subreflector pose is what is left.

The platform frame sits at the centre of the legs' end nodes with the antenna
frame's axes (``platform2antenna_nominal``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..config.models import MetrologyConfig
from ..errors import ConfigError
from ..frames import compose, pose_difference, rotation_angle_deg, rotation_from_euler_deg
from ..hexapod.kinematics import Hexapod, command_from_measured_subreflector, compensation_command

__all__ = ["closed_loop"]


def _error(s2a0: np.ndarray, s2a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Translation error (mm, norm) and rotation error (arcsec) of each pose."""
    d = pose_difference(s2a0, s2a)
    return (
        np.linalg.norm(d[..., :3], axis=-1),
        rotation_angle_deg(rotation_from_euler_deg(d[..., 3:])) * 3600.0,
    )


def closed_loop(
    cfg: MetrologyConfig, pitch_deg, *, noise: bool = False, repeats: int = 20, seed: int = 0
) -> dict[str, Any]:
    """Residual subreflector error per elevation, per measuring chain."""
    from ..fbg import SensorModel, StructureModel, simulate_readings, solve_readings

    if cfg.fbg is None or cfg.hexapod is None:
        raise ConfigError(
            "compensate needs a configuration with [fbg] and [hexapod] "
            "(e.g. seed-lab-compensation.toml or telescope-110m.toml)"
        )
    hx = Hexapod.from_config(cfg.hexapod)
    fbg = cfg.fbg
    angles = np.atleast_1d(np.asarray(pitch_deg, dtype=float))
    structure, sensors = StructureModel.from_config(fbg), SensorModel.from_config(fbg)
    model = structure.platform
    f2a0 = model.platform2antenna_nominal
    s2a0 = compose(f2a0, hx.subreflector2platform_nominal)
    reps = repeats if noise else 1
    sim = simulate_readings(
        structure,
        sensors,
        angles,
        wavelength_noise_pm=1.0 if noise else 0.0,
        temperature_noise_k=0.1 if noise else 0.0,
        repeats=reps,
        seed=seed,
    )
    true_disp = np.repeat(sim.truth.platform_displacement, reps, axis=0)  # (A*reps, 6)
    s2a_uncorrected = compose(compose(true_disp, f2a0), hx.subreflector2platform_nominal)
    meas = solve_readings(sensors, model, sim.wavelengths, sim.temperatures, sim.elevations)
    cmd_fbg = compensation_command(hx, f2a0, meas.platform_displacement)
    chk = hx.check(cmd_fbg)
    s2a_fbg = compose(compose(true_disp, f2a0), cmd_fbg)
    chains = {"fbg": (s2a_fbg, chk, cmd_fbg)}
    if cfg.psd is not None:
        from ..psd import Layout, SpotFrames, simulate_spots, solve_poses

        lay = Layout.from_config(cfg.psd)

        def psd_measure(s2a_true: np.ndarray, seed_k: int) -> np.ndarray:
            """The PSD's estimate of the subreflector pose (its body is the
            subreflector: it sees the displacement from nominal); NaN where the
            beams miss the detectors."""
            body = compose(lay.body_nominal, pose_difference(s2a0, s2a_true))
            cols = simulate_spots(
                lay, body, np.arange(len(body)) * 0.1, noise_um=None if noise else 0.0, seed=seed_k
            )
            res = solve_poses(lay, SpotFrames.from_columns(lay, cols), init="start")
            est = np.full((len(body), 6), np.nan)  # frames without rows stay NaN
            est[res.frame] = np.where((res.status == "ok")[:, None], res.body2antenna, np.nan)
            return compose(s2a0, pose_difference(lay.body_nominal, est))

        f2a_true = compose(true_disp, f2a0)
        # PSD alone, on the uncorrected subreflector
        cmd_psd = command_from_measured_subreflector(
            hx, f2a0, psd_measure(s2a_uncorrected, seed + 1), hx.subreflector2platform_nominal
        )
        chains["psd"] = (compose(f2a_true, cmd_psd), hx.check(cmd_psd), cmd_psd)
        # FBG first (coarse, any sag), then the PSD trims what is left: the
        # corrected subreflector is back inside the PSD's small measuring range
        cmd_both = command_from_measured_subreflector(
            hx, f2a0, psd_measure(s2a_fbg, seed + 2), cmd_fbg
        )
        chains["fbg+psd"] = (compose(f2a_true, cmd_both), hx.check(cmd_both), cmd_both)
    out: dict[str, Any] = {"noise": noise, "repeats": reps, "rows": []}
    e_t0, e_r0 = _error(s2a0, s2a_uncorrected)
    for a, pitch in enumerate(angles):
        sl = slice(a * reps, (a + 1) * reps)
        row = {
            "pitch_deg": float(pitch),
            "uncorrected": {
                "translation_mm": float(e_t0[sl].mean()),
                "rotation_arcsec": float(e_r0[sl].mean()),
            },
        }
        for name, (s2a, chk_c, cmd) in chains.items():
            e_t, e_r = _error(s2a0, s2a[sl])
            measured_ok = np.isfinite(e_t)
            if not measured_ok.any():
                row[name] = {
                    "status": "not measured",
                    "translation_mm": None,
                    "rotation_arcsec": None,
                    "in_range": None,
                    "max_strut_change_mm": None,
                }
                continue
            row[name] = {
                "status": "ok" if measured_ok.all() else "partly measured",
                "translation_mm": float(np.sqrt(np.mean(e_t[measured_ok] ** 2))),
                "rotation_arcsec": float(np.sqrt(np.mean(e_r[measured_ok] ** 2))),
                "in_range": bool(chk_c.ok[sl][measured_ok].all()),
                "max_strut_change_mm": float(
                    np.nanmax(np.abs(hx.lengths(cmd[sl][measured_ok]) - hx.nominal_lengths))
                ),
            }
        out["rows"].append(row)
    return out
