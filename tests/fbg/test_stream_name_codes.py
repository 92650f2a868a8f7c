"""fbg.stream.name_codes: the learnt row order gives the codes of a dictionary look-up."""

from __future__ import annotations

import numpy as np

from antenna_metrology.fbg.stream import name_codes


def test_name_codes_equal_a_lookup_per_row_for_any_batch():
    rng = np.random.default_rng(7)
    names = [f"g{i}" for i in range(6)]
    lut = {n: 10 + i for i, n in enumerate(names)}
    order = np.array(names, dtype=object)
    rows = np.tile(order, 50)
    memo: dict = {}
    pos = 0
    for _ in range(40):
        # batches cut anywhere (mid-sample too), now and then a shuffled or unknown one
        k = int(rng.integers(0, 40))
        batch = rows[pos : pos + k].copy()
        pos = (pos + k) % 60
        r = rng.random()
        if r < 0.15 and k > 1:
            rng.shuffle(batch)
        elif r < 0.25 and k:
            batch[int(rng.integers(0, k))] = "nope"
        want = np.array([lut.get(s, -1) for s in batch.tolist()], dtype=np.int64)
        got = name_codes(batch, lut, memo)
        np.testing.assert_array_equal(got, want)
    assert "pattern" in memo  # the order was learnt (and used: the fast path)
