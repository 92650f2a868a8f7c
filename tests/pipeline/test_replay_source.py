"""ReplaySource: rows of several files released in time order, also as fast as possible."""

from __future__ import annotations

import asyncio

import numpy as np

from antenna_metrology.io.formats import ENCODER_LOG, FBG_WAVELENGTHS
from antenna_metrology.io.tables import write_table
from antenna_metrology.pipeline.replay import ReplaySource

T0 = 1_765_000_000.0


def test_flat_out_replay_keeps_the_streams_in_step(tmp_path):
    n = 50_000
    t = T0 + np.arange(n) * 1e-3
    write_table(tmp_path / "enc.parquet", ENCODER_LOG, {"t_s": t, "d_counts": np.arange(n)})
    tw = np.repeat(T0 + np.arange(n // 10) * 1e-2, 2)
    write_table(
        tmp_path / "wl.parquet",
        FBG_WAVELENGTHS,
        {"t_s": tw, "sensor": np.array(["A", "B"] * (n // 10), dtype=object),
         "wavelength_nm": np.full(tw.size, 1550.0)},
    )  # fmt: skip
    src = ReplaySource([tmp_path / "enc.parquet", tmp_path / "wl.parquet"], speed=None,
                       chunk_rows=4096)  # fmt: skip
    asyncio.run(src.start())
    seen = {"encoders": 0, "wavelengths": 0}
    while not src.finished:
        a = src.drain_batch()
        ends = [c["t_s"][-1] for c in a.readings.values()]
        starts = [c["t_s"][0] for c in a.readings.values()]
        if len(ends) == 2:
            # no stream runs ahead of another by more than one chunk of the denser one
            assert max(starts) <= min(ends) + 4096 * 1e-3
        for k, c in a.readings.items():
            seen[k] += len(c["t_s"])
    assert seen == {"encoders": n, "wavelengths": n // 5}
