"""Benchmark: batched rigid fits (Umeyama) against a per-frame scipy baseline.

Prints frames/s of ``frames.umeyama`` over a batch of frames beside scipy's
``Rotation.align_vectors`` called once per frame, both in this run, and their
ratio (the machine is shared: quote the ratio, not the absolute figure).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from _timing import best_of
from antenna_metrology.frames import umeyama


def main(n_batch: int = 200_000, n_base: int = 5_000, n_points: int = 4) -> None:
    rng = np.random.default_rng(0)
    src = rng.normal(scale=100.0, size=(n_points, 3))
    rot = Rotation.random(n_batch, random_state=1).as_matrix()
    dst = np.einsum("fij,nj->fni", rot, src) + rng.normal(size=(n_batch, 1, 3))

    t_batch = best_of(lambda: umeyama(src, dst))

    def baseline():
        for f in range(n_base):
            c_s, c_d = src.mean(0), dst[f].mean(0)
            Rotation.align_vectors(dst[f] - c_d, src - c_s)

    t_base = best_of(baseline, repeat=1)
    rate_batch, rate_base = n_batch / t_batch, n_base / t_base
    print(f"umeyama batched ({n_points} points): {rate_batch:12,.0f} frames/s")
    print(f"scipy align_vectors per frame : {rate_base:12,.0f} frames/s (baseline)")
    print(f"ratio                         : {rate_batch / rate_base:12.1f} x")


if __name__ == "__main__":
    main()
