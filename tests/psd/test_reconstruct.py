"""Spot reconstruction (Lin et al. 2022, Eq. 6-11): every real solution."""

from __future__ import annotations

import numpy as np
from scipy.optimize import fsolve

from antenna_metrology.frames import compose, transform_points
from antenna_metrology.psd.reconstruct import reconstruct_three


def _equations(s, o, d, dist):
    p = o + s[:, None] * d
    return [
        np.sum((p[0] - p[1]) ** 2) - dist[0] ** 2,
        np.sum((p[0] - p[2]) ** 2) - dist[1] ** 2,
        np.sum((p[1] - p[2]) ** 2) - dist[2] ** 2,
    ]


def _multistart(o, d, dist, rng, n=400, spread=300.0):
    """Independent reference: scipy fsolve from many random starts."""
    found = []
    for _ in range(n):
        x, _, ier, _ = fsolve(
            _equations,
            rng.normal(scale=spread, size=3),
            args=(o, d, dist),
            full_output=True,
            xtol=1e-13,
        )
        if ier == 1 and np.abs(_equations(x, o, d, dist)).max() < 1e-6:
            if all(np.abs(x - f).max() > 1e-5 for f in found):
                found.append(x)
    return np.array(found)


def test_all_solutions_match_multistart_reference(rng):
    for _ in range(6):
        o = rng.normal(scale=100, size=(3, 3))
        d = rng.normal(size=(3, 3))
        d /= np.linalg.norm(d, axis=1)[:, None]
        s_true = rng.normal(scale=50, size=3)
        p = o + s_true[:, None] * d
        dist = [
            np.linalg.norm(p[0] - p[1]),
            np.linalg.norm(p[0] - p[2]),
            np.linalg.norm(p[1] - p[2]),
        ]
        sol = reconstruct_three(o, d, dist)
        ours = sol.s_mm[0, : sol.count[0]]
        ref = _multistart(o, d, dist, rng)
        assert len(ours) == len(ref), (ours, ref)
        for r in ref:
            assert np.abs(ours - r).max(-1).min() < 1e-6
        assert np.abs(ours - s_true).max(-1).min() < 1e-8  # the truth is among them


def test_table2_has_eight_real_solutions(table2):
    # Lin et al. 2022 Table 2 set-up, true displacement (1, 0.5, 1.5) mm, (3, 2, 4) deg:
    # the three quadratics have the full Bezout count of 8 real solutions, the
    # truth among them to round-off.
    sd, sb = table2.all_slots()
    truth = compose(table2.body_nominal, [1.0, 0.5, 1.5, 3.0, 2.0, 4.0])
    uv = table2.predict(truth, sd, sb)[0]
    pts = transform_points(truth, np.column_stack([uv, np.zeros(3)]))
    dist = [
        np.linalg.norm(uv[0] - uv[1]),
        np.linalg.norm(uv[0] - uv[2]),
        np.linalg.norm(uv[1] - uv[2]),
    ]
    sol = reconstruct_three(table2.origins_mm, table2.directions, dist)
    assert sol.count[0] == 8
    err = np.abs(sol.points_mm[0, :8] - pts).max(axis=(-1, -2))
    assert err.min() < 1e-9


def test_batched_and_no_solution(rng):
    o = np.array([[0.0, 0, 0], [10, 0, 0], [0, 10, 0]])
    d = np.array([[0.01, 0, 1.0], [0, 0.01, 1.0], [0, 0, 1.0]])
    # distances far smaller than the lines' separation: no real solution
    sol = reconstruct_three(o, d, [[0.1, 0.1, 0.1], [10.0, 10.0, 14.142]])
    assert sol.count[0] == 0
    assert sol.count[1] >= 1
