"""The monitor's cost per batch and per simulated second on the twin at its default rates.

telescope-110m (36 gratings at 1 kHz, encoders a-d at 1 kHz, PSD at 10 Hz), the default
scan from the top, 20 ms batches on an injected clock, each batch through the monitor's
own ``Monitor._publish`` (the pipeline's step, its checkpoint rule, the snapshot, the
store's transaction with the background WAL checkpoints) and, when one is due, its
``Monitor._checkpoint``: CPU time of this thread (``time.thread_time``, so other jobs on
the machine inflate it less than wall time) per part, per simulated second and per batch
(p50, p99, worst), the step's own parts, and the batches above 10 ms. ``publish_*`` is
the part a reading waits for (the batch without its checkpoint). The encoder lane's CPU
(the block analysis, in its own thread) is given apart (``encoder_lane``), not in the
batches' times.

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
from antenna_metrology.service.monitor import INPUT_STREAMS, Monitor
from antenna_metrology.service.store import Store

PARTS = ("twin", "step", "state", "store", "encoder_lane")
STEP_PARTS = (
    "_step_encoders",
    "_step_fbg",
    "_step_psd",
    "_step_subreflector",
    "_snapshot",
)


def main(seconds: float = 20.0, batch_s: float = 0.02) -> dict[str, float]:
    cfg = load_example("telescope-110m")
    pipe = Pipeline.from_config(cfg, compiled_tracker=True)  # as antmet monitor
    now = [1_765_000_000.0]
    twin = TwinSource.from_config(cfg, clock=lambda: now[0], pipeline=pipe)
    asyncio.run(twin.start())
    store = Store(
        os.path.join(tempfile.mkdtemp(), "m.db"), {**INPUT_STREAMS, **pipe.output_streams}
    )
    mon = Monitor(pipe, [twin], store, batch_s=batch_s)
    store.checkpoint_in_background()
    pipe.warm_up()  # as Monitor.run: the compiled PSD tracker when numba is there
    mon.recover()
    cost: dict[str, list[float]] = {k: [] for k in (*PARTS, *STEP_PARTS)}

    def timed(name, fun):
        def wrapper(*a, **kw):
            c = time.thread_time()
            try:
                return fun(*a, **kw)
            finally:
                cost[name][-1] += time.thread_time() - c

        return wrapper

    pipe.step = timed("step", pipe.step)
    pipe.state = timed("state", pipe.state)
    store.append = timed("store", store.append)
    for name in STEP_PARTS:
        setattr(pipe, name, timed(name, getattr(pipe, name)))
    # the encoder block analysis runs in the lane's thread (its CPU, not the batch's)
    pipe._enc_work = timed("encoder_lane", pipe._enc_work)
    total, publish = [], []
    for _ in range(round(seconds / batch_s)):
        for v in cost.values():
            v.append(0.0)
        now[0] += batch_s
        c = time.thread_time()
        a = twin.drain_batch()
        cost["twin"][-1] = time.thread_time() - c
        merged = {s: cols for s, cols in a.readings.items() if len(cols["seq"])}
        c1 = time.thread_time()
        _, checkpoint = mon._publish(merged, a.truth, twin.state())
        publish.append(time.thread_time() - c1)
        if checkpoint:  # as Monitor._batch: after the publication
            mon._checkpoint()
        total.append(time.thread_time() - c)  # this thread's: the lane's is apart
        time.sleep(batch_s / 2)  # the writer idle between batches, as live
    store.stop_checkpoints()
    t_ms = np.array(total[1:]) * 1e3  # the first batch: imports and the first checkpoint
    out = {f"{k}_cpu_s_per_s": float(np.sum(v[1:])) / seconds for k, v in cost.items()}
    out["batch_p50_ms"] = float(np.percentile(t_ms, 50))
    out["batch_p99_ms"] = float(np.percentile(t_ms, 99))
    out["batch_worst_ms"] = float(t_ms.max())
    out["batches_over_10_ms_pct"] = float(100 * np.mean(t_ms > 10.0))
    # a reading's latency: its batch's step and transaction (the checkpoint comes after)
    p_ms = np.array(publish[1:]) * 1e3
    out["publish_p50_ms"] = float(np.percentile(p_ms, 50))
    out["publish_p99_ms"] = float(np.percentile(p_ms, 99))
    out["publish_worst_ms"] = float(p_ms.max())
    for k, v in cost.items():
        out[f"{k}_p99_ms"] = float(np.percentile(np.array(v[1:]) * 1e3, 99))
    out["checkpoints"] = mon.checkpoints
    out["wal_checkpoints"] = store.checkpoints
    worst = np.argsort(t_ms)[-5:][::-1] + 1
    out["worst"] = [
        {"batch": int(i), "ms": round(total[i] * 1e3, 1)}
        | {k: round(v[i] * 1e3, 1) for k, v in cost.items() if v[i] > 1e-3}
        for i in worst
    ]
    return out


if __name__ == "__main__":
    res = main(float(sys.argv[1]) if len(sys.argv) > 1 else 20.0)
    for k, v in res.items():
        if k == "worst":
            for w in v:
                print("worst batch", w)
        else:
            print(f"{k:34s} {v:.3f}")
