"""FBG chain end to end on the digital twin: the seed lab's four legs sag as the
structure pitches, the FBGs read it with noise, the iFEM gives the legs' end
nodes and the fixed platform's displacement, checked against the forward
model's truth.

The bound is physics, not a fudge factor: the read-out noise (1 pm per
wavelength, 0.1 K per thermometer) goes through the linear chain (Eq. 19, Eq.
8-15, 18) to a predicted sigma per component (``fbg.propagate_noise``); the
forward model's exact strains through the same solve give the model error the
noise rides on (0.24 % of the largest shift, docs/fbg.md). Every sample's error
minus that model error must lie within z sigma, z the normal quantile at a
family-wise 1e-3 over all samples and components, and each pitch's mean within
z sigma / sqrt(repeats).

Run: ``python examples/fbg_platform.py [OUTDIR]`` (writes fbg_platform.png).
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
from scipy import stats

import antenna_metrology as am
from antenna_metrology.report.fbg import plot_solution

PITCH_DEG = np.arange(0.0, 91.0, 15.0)
NOISE_PM, NOISE_K, REPEATS, SEED = 1.0, 0.1, 40, 7


def main(outdir: Path) -> dict:
    fbg = am.fbg
    cfg = am.load_example("seed-fbg-lab")
    structure = fbg.StructureModel.from_config(cfg.fbg)  # PyNite forward model (truth)
    sensors = fbg.SensorModel.from_config(cfg.fbg)  # wavelength -> strain
    platform = fbg.PlatformModel.from_config(cfg.fbg)  # strain -> legs -> platform

    sim = fbg.simulate_readings(
        structure,
        sensors,
        PITCH_DEG,
        wavelength_noise_pm=NOISE_PM,
        temperature_noise_k=NOISE_K,
        repeats=REPEATS,
        seed=SEED,
    )
    # the read-out noise alone: the model error is taken out below from the exact solve
    # (the default sigma adds it too, [fbg.noise] model_error_fraction: docs/fbg.md)
    noise_only = dataclasses.replace(sensors, model_error_fraction=0.0)
    res = fbg.solve_readings(
        noise_only, platform, sim.wavelengths, sim.temperatures, sim.elevations
    )
    truth = sim.truth

    # the model error: exact strains through the same solve
    exact = fbg.solve_platform(platform, truth.strain, platform.gravity_change(PITCH_DEG))
    pred = fbg.propagate_noise(
        noise_only, platform, wavelength_noise_pm=NOISE_PM, temperature_noise_k=NOISE_K,
        thermal=True,
    )  # fmt: skip
    est = np.concatenate([res.mean_end_shift_mm, res.platform_displacement], axis=1)
    want = np.concatenate([truth.mean_end_shift_mm, truth.platform_displacement], axis=1)
    model_err = np.concatenate([exact.mean_end_shift_mm, exact.platform_displacement], axis=1)
    model_err = model_err - want
    sigma = np.concatenate([pred.mean_end_shift_sigma_mm, pred.platform_displacement_sigma])
    err = (est - np.repeat(want + model_err, REPEATS, axis=0)) / sigma
    n_checks = err.size
    z = stats.norm.ppf(1 - 1e-3 / (2 * n_checks))
    z_mean = stats.norm.ppf(1 - 1e-3 / (2 * len(PITCH_DEG) * sigma.size))
    worst = float(np.abs(err).max())
    mean_err = err.reshape(len(PITCH_DEG), REPEATS, -1).mean(axis=1) * np.sqrt(REPEATS)
    worst_mean = float(np.abs(mean_err).max())
    # the solve's own per-frame one-sigma agrees with the prediction (all sensors work)
    per_frame = np.concatenate([res.mean_end_shift_sigma_mm, res.platform_displacement_sigma], 1)
    if not np.allclose(per_frame, sigma, rtol=1e-9):
        raise SystemExit("fbg_platform: the per-frame sigma differs from propagate_noise")
    if not (res.status == "ok").all():
        raise SystemExit(f"fbg_platform: {int((res.status != 'ok').sum())} frames not solved")
    if worst > z:
        raise SystemExit(f"fbg_platform: a sample's error is {worst:.2f} sigma > {z:.2f}")
    if worst_mean > z_mean:
        raise SystemExit(f"fbg_platform: a pitch's mean error is {worst_mean:.2f} > {z_mean:.2f}")
    largest = float(np.abs(truth.end_shift_mm).max())
    rel_model = float(np.abs(exact.end_shift_mm - truth.end_shift_mm).max() / largest)
    if rel_model > 0.005:  # docs/fbg.md: 0.24 % surface-shear modelling
        raise SystemExit(f"fbg_platform: model error {100 * rel_model:.2f} % > 0.5 %")

    # one sample per pitch for the figure
    first = fbg.solve_platform(
        platform,
        res.strain[::REPEATS],
        res.gravity_change_m_s2[::REPEATS],
        t_s=res.t_s[::REPEATS],
    )
    outdir.mkdir(parents=True, exist_ok=True)
    png = outdir / "fbg_platform.png"
    plot_solution(
        platform,
        first,
        x=PITCH_DEG,
        x_label="pitch (deg)",
        truth=truth.platform_displacement,
        path=png,
    )
    sample_sigma = (
        (est - np.repeat(want, REPEATS, axis=0))
        .reshape(len(PITCH_DEG), REPEATS, -1)
        .std(axis=1)
        .mean(0)
    )
    summary = {
        "pitch_deg": PITCH_DEG.tolist(),
        "samples": int(res.n_frames),
        "largest_end_shift_mm": largest,
        "model_error_of_largest": rel_model,
        "predicted_sigma": sigma.tolist(),
        "observed_sigma": sample_sigma.tolist(),
        "worst_sample_error_sigma": worst,
        "bound_sigma": float(z),
        "png": str(png),
    }
    print(
        f"fbg_platform: {res.n_frames} samples at {len(PITCH_DEG)} pitches, largest end shift "
        f"{largest:.3f} mm, model error {100 * rel_model:.2f} %; mean end shift sigma "
        f"{1e3 * sigma[1]:.1f} um predicted, {1e3 * sample_sigma[1]:.1f} um observed (y); "
        f"worst sample {worst:.2f} sigma (bound {z:.2f}); plot {png}"
    )
    return summary


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path.cwd())
