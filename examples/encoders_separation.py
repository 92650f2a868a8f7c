"""Separate gear backlash and bearing errors from four encoders (Xu et al. 2023).

Simulate a seed-lab dual-drive run with the twin (5 -> 90 deg at 1 deg/s and
back, four encoders with count noise, D's scale eccentricity and 0.6 ms delay),
analyse the log, and compare the separated backlash (D - A) and bearing (D - C)
errors with the twin's truth, sample by sample. The bound comes from the encoder
resolution by linear noise propagation: each channel X reads its angle with
``count_X sqrt(noise^2 + 1/12)`` of noise (Gaussian count noise plus rounding
to whole counts, ``count_X`` = one count in axis degrees), so each sample of
``D - X`` scatters by ``sigma = sqrt(s_D^2 + s_X^2)``: the residual's standard
deviation must be sigma (within 10 %), its largest deviation within
``sqrt(2 ln n) + 1.5`` sigma (Gaussian extremes of n samples, about 6 sigma), and
its mean, the noise of the reference (the mean of the first 1 s of rest, 101
samples), within 4 sigma / sqrt(101). D's configured 0.6 ms delay is compensated
by the analysis (D read at t + delay_s), so the truth needs no delay term.

Run: ``python examples/encoders_separation.py [OUTDIR]`` (writes
``encoders_separation.png``).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

import antenna_metrology as am
from antenna_metrology import encoders
from antenna_metrology.report.encoders import plot_hysteresis


def main(outdir: Path) -> dict:
    outdir.mkdir(parents=True, exist_ok=True)
    enc = encoders.EncoderSet.from_config(am.load_example("seed-elevation-lab").encoders)
    twin = encoders.MechanismTwin(drive="dual")
    columns, truth = encoders.simulate_log(enc, twin, seed=1)
    an = encoders.analyze_log(columns, enc)
    stats = an.statistics()

    assert an.issues == [], an.issues  # a clean log: nothing flagged
    summary: dict = {"samples": int(an.t_s.size)}
    window = an.reference_samples[1] - an.reference_samples[0] + 1
    for name, ch in (("backlash", enc.a), ("bearing", enc.c)):
        expected = truth.error_deg(name)
        residual = an.error(name) - expected
        residual = residual[np.isfinite(residual)]
        s_d = enc.d.count_deg * np.sqrt(twin.noise_counts**2 + 1 / 12)
        s_x = ch.count_deg * np.sqrt(twin.noise_counts**2 + 1 / 12)
        sigma = float(np.sqrt(s_d**2 + s_x**2))
        bound = float((np.sqrt(2 * np.log(residual.size)) + 1.5) * sigma)
        offset = float(residual.mean())
        worst = float(np.abs(residual - offset).max())
        std = float(residual.std())
        summary[name] = {
            "cycle_mean_deg": stats[name].cycle.mean_deg,
            "cycle_max_deg": stats[name].cycle.max_deg,
            "offset_deg": offset,
            "worst_residual_deg": worst,
            "std_residual_deg": std,
            "sigma_deg": sigma,
            "bound_deg": bound,
        }
        if worst > bound or abs(offset) > 4 * sigma / np.sqrt(window):
            raise SystemExit(
                f"{name}: separated error differs from the twin's truth by {worst:.3g} deg "
                f"(offset {offset:.3g} deg), beyond the resolution bound {bound:.3g} deg "
                f"(offset {4 * sigma / np.sqrt(window):.3g} deg)"
            )
        if not 0.9 * sigma < std < 1.1 * sigma:
            raise SystemExit(f"{name}: residual scatter {std:.3g} deg, expected {sigma:.3g} deg")

    fig = plot_hysteresis(an)
    for ax, name in zip(fig.get_axes(), an.errors_deg, strict=False):
        if name in ("backlash", "bearing"):
            # what D - X measures: the transmission error plus D's own eccentricity
            ax.plot(truth.elevation_deg, truth.error_deg(name), "k-", lw=0.6, label="twin truth")
            ax.legend(markerscale=8, fontsize=7)
    fig.savefig(outdir / "encoders_separation.png", dpi=100)
    for name in ("backlash", "bearing"):
        s = summary[name]
        print(
            f"{name:8s} cycle mean {s['cycle_mean_deg']:.4f} deg, max {s['cycle_max_deg']:.4f} "
            f"deg; vs truth: worst {s['worst_residual_deg']:.2e} deg (bound "
            f"{s['bound_deg']:.2e}), std {s['std_residual_deg']:.2e} (sigma {s['sigma_deg']:.2e})"
        )
    return summary


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path.cwd())
