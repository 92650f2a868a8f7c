"""Benchmark: batched ML pose solving against per-frame scipy least_squares.

Four beams on one detector, 6 m, 1 um noise, the body moving by up to 1 mm /
0.01 deg. Prints frames/s of ``solve_poses(..., init="start")`` (warm start
from the nominal pose, as in monitoring), of ``init="rigid"`` (all-solution
start), the single-frame latency, and a naive per-frame
``scipy.optimize.least_squares`` over the same model, all in this run.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

from _timing import best_of
from antenna_metrology.config.models import PsdSection
from antenna_metrology.frames import compose
from antenna_metrology.psd import Layout, SpotFrames, simulate_spots, solve_poses


def layout() -> Layout:
    az = np.deg2rad([90.0, 210.0, 330.0, 30.0])
    psd = PsdSection.model_validate(
        {
            "body_nominal": {"z_mm": 6000.0},
            "detectors": [{"name": "psd1", "mount": {"rx_deg": 180.0}}],
            "beams": [
                {
                    "name": f"b{i}",
                    "origin_mm": [600 * np.cos(a), 600 * np.sin(a), 0.0],
                    "through_mm": [2 * np.cos(a), 2 * np.sin(a), 6000.0],
                }
                for i, a in enumerate(az)
            ],
        }
    )
    return Layout.from_config(psd)


def main(n_batch: int = 50_000, n_base: int = 300) -> None:
    lay = layout()
    rng = np.random.default_rng(0)
    delta = np.column_stack(
        [rng.uniform(-1, 1, (n_batch, 3)), rng.uniform(-0.01, 0.01, (n_batch, 3))]
    )
    truth = compose(lay.body_nominal, delta)
    fd = SpotFrames.from_columns(lay, simulate_spots(lay, truth, np.arange(n_batch) * 0.1, seed=1))
    sd, sb, uv = fd.slot_det, fd.slot_beam, fd.uv_mm

    t_start = best_of(lambda: solve_poses(lay, sd, sb, uv, init="start"))
    n_r = n_batch // 10
    t_rigid = best_of(lambda: solve_poses(lay, sd, sb, uv[:n_r], init="rigid"), repeat=1)
    t_one = best_of(lambda: solve_poses(lay, sd, sb, uv[:1], init="start"), repeat=20)

    sigma = 1e-3

    def resid(p, f):
        return ((lay.predict(p, sd, sb)[0] - uv[f]) / sigma).ravel()

    def baseline():
        for f in range(n_base):
            least_squares(resid, lay.body_nominal, args=(f,), method="lm")

    t_base = best_of(baseline, repeat=1)
    rate_start, rate_rigid = n_batch / t_start, n_r / t_rigid
    rate_base = n_base / t_base
    print(f"ML batched, init=start : {rate_start:12,.0f} frames/s")
    print(f"ML batched, init=rigid : {rate_rigid:12,.0f} frames/s")
    print(f"single frame latency   : {t_one * 1e6:12,.0f} us")
    print(f"scipy least_squares    : {rate_base:12,.0f} frames/s (baseline, per frame)")
    print(f"ratio start / baseline : {rate_start / rate_base:12.1f} x")
    print(f"ratio rigid / baseline : {rate_rigid / rate_base:12.1f} x")


if __name__ == "__main__":
    main()
