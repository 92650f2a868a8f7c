"""Benchmark: batched hexapod IK and FK against per-pose scipy fsolve FK.

Telescope-scale preset, random poses within +-50 mm / +-3 deg of nominal.
Prints poses/s of batched IK, batched FK (Newton on the analytic Jacobian,
from the nominal pose) and a per-pose ``scipy.optimize.fsolve`` FK baseline,
all measured in this run, and their ratio.
"""

from __future__ import annotations

import tomllib

import numpy as np
from scipy.optimize import fsolve

from _timing import best_of
from antenna_metrology.config import example_text, parse_config
from antenna_metrology.hexapod import Hexapod


def main(n: int = 200_000, n_base: int = 300) -> None:
    hx = Hexapod.from_config(parse_config(tomllib.loads(example_text("telescope-110m"))).hexapod)
    rng = np.random.default_rng(0)
    d = np.column_stack([rng.uniform(-50, 50, (n, 3)), rng.uniform(-3, 3, (n, 3))])
    poses = hx.pose_from_displacement(d)
    lengths = hx.lengths(poses)
    t_ik = best_of(lambda: hx.lengths(poses))
    t_fk = best_of(lambda: hx.forward(lengths))

    def baseline():
        for i in range(n_base):
            fsolve(
                lambda p, i=i: hx.lengths(p) - lengths[i],
                hx.subreflector2platform_nominal,
                xtol=1e-12,
            )

    t_base = best_of(baseline, repeat=1)
    r_ik, r_fk, r_base = n / t_ik, n / t_fk, n_base / t_base
    print(f"IK batched            : {r_ik:12,.0f} poses/s")
    print(f"FK batched (Newton)   : {r_fk:12,.0f} poses/s")
    print(f"FK scipy fsolve, loop : {r_base:12,.0f} poses/s (baseline)")
    print(f"ratio FK / baseline   : {r_fk / r_base:12.1f} x")


if __name__ == "__main__":
    main()
