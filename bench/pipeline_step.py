"""The monitor pipeline's cost per simulated second on the twin at its default rates.

telescope-110m (36 gratings at 1 kHz, encoders a-d at 1 kHz, PSD at 10 Hz), the default
scan from the top, 20 ms batches on an injected clock: CPU of the twin's drain, the
pipeline's step, its state (as the monitor serialises it) and the store's transaction.

    PYTHONPATH=src python bench/pipeline_step.py [SECONDS]
"""

from __future__ import annotations

import asyncio
import os
import sys
import tempfile
import time

import numpy as np

from antenna_metrology.config import load_example
from antenna_metrology.pipeline.chains import Pipeline
from antenna_metrology.pipeline.twin_source import TwinSource
from antenna_metrology.results import jsonable
from antenna_metrology.service.monitor import INPUT_STREAMS
from antenna_metrology.service.store import Store


def main(seconds: float = 20.0) -> dict[str, float]:
    cfg = load_example("telescope-110m")
    pipe = Pipeline.from_config(cfg)
    now = [1_765_000_000.0]
    twin = TwinSource.from_config(cfg, clock=lambda: now[0], pipeline=pipe)
    asyncio.run(twin.start())
    store = Store(
        os.path.join(tempfile.mkdtemp(), "m.db"), {**INPUT_STREAMS, **pipe.output_streams}
    )
    cpu = dict(twin=0.0, step=0.0, state=0.0, store=0.0)
    worst = 0.0
    for k in range(round(seconds / 0.02)):
        now[0] += 0.02
        c = time.process_time()
        a = twin.drain_batch()
        cpu["twin"] += time.process_time() - c
        c = time.process_time()
        st = pipe.step(a.readings, truth=a.truth, now_s=now[0])
        dt = time.process_time() - c
        cpu["step"] += dt
        worst = max(worst, dt)
        c = time.process_time()
        s = jsonable(pipe.state())
        s["snapshot"] = jsonable(st.snapshot)
        cpu["state"] += time.process_time() - c
        c = time.process_time()
        rows = dict(a.readings)
        for n, cols in st.outputs.items():
            m = len(cols["t_s"])
            rows[n] = {
                **cols,
                "seq": np.arange(k * 100, k * 100 + m),
                "arrived_s": np.full(m, now[0]),
            }
        store.append(rows, state=s, events=st.events)
        cpu["store"] += time.process_time() - c
    out = {f"{k}_cpu_s_per_s": v / seconds for k, v in cpu.items()}
    out["step_worst_ms"] = worst * 1e3
    return out


if __name__ == "__main__":
    res = main(float(sys.argv[1]) if len(sys.argv) > 1 else 20.0)
    for k, v in res.items():
        print(f"{k:24s} {v:.3f}")
