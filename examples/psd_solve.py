"""PSD chain end to end: simulate a subreflector's motion, solve it, compare with the truth.

The bundled telescope-scale example (4 PSDs, 12 beams, 6 m) watches a
subreflector drifting through 0.5 mm and a few millidegrees over 60 s. The twin
simulates the spots (1 um noise, 1 um quantisation), the ML solver recovers
the pose of every frame from the previous one (the monitoring path), and the
errors are checked against the Cramer-Rao bound: the normalised error
``(estimate - truth) / sigma`` of each DOF must have an RMS near 1 and no
frame may stray beyond 5 sigma. A figure of the error with its one-sigma band
is written to ``OUTDIR/psd_solve.png``.

Run: ``python examples/psd_solve.py [OUTDIR]``
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

import antenna_metrology as am
from antenna_metrology import psd
from antenna_metrology.frames import POSE_FIELDS, compose
from antenna_metrology.report.psd import plot_pose_errors


def main(outdir: Path) -> dict:
    cfg = am.load_example("telescope-110m")
    layout = psd.Layout.from_config(cfg.psd)
    n = 600  # 60 s at 10 Hz
    t_s = np.arange(n) * 0.1
    rng = np.random.default_rng(2026)
    # a slow drift (mm, deg) plus a little vibration, relative to the nominal pose
    phase = 2 * np.pi * t_s / 60.0
    drift = np.column_stack(
        [
            0.5 * np.sin(phase),
            0.3 * (1 - np.cos(phase)),
            -0.2 * t_s / t_s[-1],
            0.002 * np.sin(phase),
            -0.001 * np.cos(phase),
            0.003 * t_s / t_s[-1],
        ]
    )
    drift += np.column_stack([rng.normal(0, 0.01, (n, 3)), rng.normal(0, 1e-4, (n, 3))])
    truth = compose(layout.body_nominal, drift)

    spots = psd.simulate_spots(layout, truth, t_s, seed=7)
    frames = psd.SpotFrames.from_columns(layout, spots)
    result = psd.PoseProcessor(layout, init="start", carry_start=True).process_all(
        frames, chunk_frames=100
    )
    if not (result.status == "ok").all():
        raise SystemExit(f"psd_solve: not every frame solved: {result.status_counts()}")

    truth_f = truth[result.frame]
    bound = psd.crlb(layout, truth_f)
    z = (result.body2antenna - truth_f) / bound.sigma
    rms_z = np.sqrt(np.mean(z**2, axis=0))
    # n unit normals per DOF: the RMS is 1 +- 1/sqrt(2n) (0.029 for 600); allow 5 of those.
    # 3600 normalised errors: P(any |z| > 5) = 3600 * 5.7e-7 = 2e-3.
    band = 5 / np.sqrt(2 * n)
    if np.any(np.abs(rms_z - 1.0) > band) or np.abs(z).max() > 5.0:
        raise SystemExit(
            f"psd_solve: errors do not match the Cramer-Rao bound: RMS(z) = {rms_z.round(3)}, "
            f"max |z| = {np.abs(z).max():.2f} (allowed 1 +- {band:.3f}, 5)"
        )

    outdir.mkdir(parents=True, exist_ok=True)
    png = outdir / "psd_solve.png"
    plot_pose_errors(
        result, truth_f, path=png, title="telescope-110m: PSD pose error, 1-sigma band"
    )
    rms_err = np.sqrt(np.mean((result.body2antenna - truth_f) ** 2, axis=0))
    summary = {
        "frames": len(result),
        "statuses": result.status_counts(),
        "rms_error": dict(zip(POSE_FIELDS, rms_err.tolist(), strict=True)),
        "crlb_sigma": dict(zip(POSE_FIELDS, bound.sigma.mean(0).tolist(), strict=True)),
        "rms_normalised_error": dict(zip(POSE_FIELDS, rms_z.tolist(), strict=True)),
        # fit test: on clean data the p-value is uniform, about 1e-3 of the
        # frames fall below the threshold and have one spot rejected (still ok)
        "median_p_value": float(np.nanmedian(result.p_value)),
        "frames_with_rejected_spots": int((result.rejected != "").sum()),
        "plot": str(png),
    }
    print(f"psd_solve: {len(result)} frames, {result.status_counts()}")
    for i, k in enumerate(POSE_FIELDS):
        unit, name = (1e3, "um") if k.endswith("_mm") else (3600.0, "arcsec")
        print(
            f"  {k:7s} RMS error {rms_err[i] * unit:8.3f} {name:6s} "
            f"bound {summary['crlb_sigma'][k] * unit:8.3f}  RMS(z) {rms_z[i]:.3f}"
        )
    print(
        f"  fit test: median p-value {summary['median_p_value']:.2f}, "
        f"{summary['frames_with_rejected_spots']} frame(s) with a rejected spot"
    )
    print(f"  figure: {png}")
    return summary


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path.cwd())
