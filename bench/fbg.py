"""Benchmark: the precomputed iFEM map against assembling and solving per frame.

Seed lab model (32 gratings: Table 1 plus two redundant per leg) -> platform.
Prints frames/s of the linear fast path (one precomputed 6 x m matrix), of
``solve_platform`` (per-leg operators and a batched rigid fit of the end nodes),
of the same with the noise model (per-frame sigma and the per-leg chi2 test, on
strains consistent with the strain model plus 1 pm noise), and of the naive per-frame solve that
re-assembles each leg's inverse elements and solves them for every frame, all in
this run, plus the single-frame latency.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from _timing import best_of
from antenna_metrology.fbg import PlatformModel, SensorModel, propagate_noise, solve_platform
from antenna_metrology.frames import umeyama
from antenna_metrology.twin.fbg_validation import seed_fbg


def main(n: int = 1_000_000, n_base: int = 100) -> None:
    fbg = seed_fbg()
    model = PlatformModel.from_config(fbg)
    rng = np.random.default_rng(0)
    eps = rng.normal(scale=100e-6, size=(n, len(model.sensor_names)))
    g = model.linear_operator()
    t_lin = best_of(lambda: eps @ g.T)
    n_r = n // 10
    t_rigid = best_of(lambda: solve_platform(model, eps[:n_r]), repeat=2)
    t_one = best_of(lambda: solve_platform(model, eps[:1]), repeat=20)
    noise = propagate_noise(SensorModel.from_config(fbg), model)
    consistent = (
        np.concatenate(
            [rng.normal(size=(n_r, 6)) * 1e-5 @ leg.sensor_matrix().T for leg in model.legs],
            axis=1,
        )
        + rng.normal(size=(n_r, len(model.sensor_names)))
        @ noise.strain_noise_factor[:, : len(model.sensor_names)].T
    )
    t_noise = best_of(lambda: solve_platform(model, consistent, noise=noise), repeat=2)
    p0 = model.end_points_mm

    def baseline():
        for f in range(n_base):
            # replace() runs __post_init__: the inverse elements are re-assembled
            fresh = [replace(leg, _ops={}) for leg in model.legs]
            end = np.stack(
                [leg.end_operator() @ eps[f, model.sensor_leg == j] for j, leg in enumerate(fresh)]
            )
            umeyama(p0, p0 + end[:, :3])

    t_base = best_of(baseline, repeat=1)
    r_lin, r_rigid, r_base = n / t_lin, n_r / t_rigid, n_base / t_base
    print(f"linear map (6 x {len(model.sensor_names)})        : {r_lin:14,.0f} frames/s")
    print(f"solve_platform (rigid fit) : {r_rigid:14,.0f} frames/s")
    print(f"  with sigma and chi2      : {n_r / t_noise:14,.0f} frames/s")
    print(f"single frame latency       : {t_one * 1e6:14,.0f} us")
    print(f"assemble + solve per frame : {r_base:14,.0f} frames/s (baseline)")
    print(f"ratio linear / baseline    : {r_lin / r_base:14,.0f} x")
    print(f"ratio rigid / baseline     : {r_rigid / r_base:14,.0f} x")


if __name__ == "__main__":
    main()
