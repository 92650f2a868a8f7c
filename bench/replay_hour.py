"""Replay of a recorded hour (issue 13: ">= 20x real time for a recorded hour").

Records ``--minutes`` (60 by default) of the telescope-110m twin at its default rates
(36 gratings, temperature gratings among them, and 4 encoders at 1 kHz; 12 spots at 10 Hz; the
hexapod's readback at each change) into Parquet files of the standard formats
(docs/formats.md), on an injected clock (no waiting), closed-loop: a pipeline steps beside
the recording every 0.5 s of data so that its strut commands reach the twin, as in the
monitor (open-loop every spot leaves its detector within 30 s and the PSD chain has nothing
to solve; about 0.15 s of CPU per recorded second), then replays them through
``antmet monitor --source replay --as-fast-as-possible`` into a new store, with
``--no-store-inputs`` (the files are the record; only the outputs are stored) and
storing the rows again. The reference is real time itself: the recorded span over
the replay's wall time. A replay of the first 10 s gives the fixed cost (start-up,
imports, the compiled tracker's load), said apart.

    PYTHONPATH=src python bench/replay_hour.py [--minutes 60] [--recording DIR]

Writes nothing into the repository; everything goes to a temporary folder (the recording
to ``--recording DIR`` when given, reused by the next run with the same minutes).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from monitor_soak import replay_files  # bench/ is the script's folder


def record(config_name: str, minutes: float, work: Path) -> dict[str, Path]:
    """The twin's readings for ``minutes`` into one Parquet file per stream."""
    from antenna_metrology.config import load_example
    from antenna_metrology.io.tables import TableWriter
    from antenna_metrology.pipeline.chains import Pipeline
    from antenna_metrology.pipeline.twin_source import TwinSource
    from antenna_metrology.service.monitor import INPUT_STREAMS

    cfg = load_example(config_name)
    pipe = Pipeline.from_config(cfg)
    now = [float(np.floor(time.time() / 3600.0) * 3600.0 - 7200.0)]  # a past hour, aligned
    twin = TwinSource.from_config(cfg, clock=lambda: now[0], pipeline=pipe)
    asyncio.run(twin.start())
    paths = {s: work / f"{s}.parquet" for s in INPUT_STREAMS}
    writers = {s: TableWriter(p, INPUT_STREAMS[s]) for s, p in paths.items()}
    for w in writers.values():
        w.__enter__()
    pending: dict[str, list[dict]] = {s: [] for s in INPUT_STREAMS}
    loop: dict[str, list[dict]] = {s: [] for s in INPUT_STREAMS}
    batch_s = 0.02
    n = round(minutes * 60.0 / batch_s)
    try:
        for i in range(n):
            now[0] += batch_s
            a = twin.drain_batch()
            # the pipeline runs beside the recording, as the monitor does: its strut
            # commands reach the twin (which asks for the command in force), so the
            # loop is closed. Without it the subreflector sags uncorrected with the
            # elevation and every spot leaves its detector within 30 s (the PSD chain
            # then solves nothing: a replay of that measured a pipeline doing less).
            # Stepped every 0.5 s of data, not every 20 ms batch: 4x less CPU, and
            # the sag changes over minutes
            for s, cols in a.readings.items():
                if len(cols["seq"]):
                    loop[s].append(cols)
            if (i + 1) % 25 == 0 or i == n - 1:
                pipe.step(
                    {s: {k: np.concatenate([c[k] for c in cs]) for k in cs[0]}
                     for s, cs in loop.items() if cs},
                    truth=a.truth,
                )  # fmt: skip
                loop = {s: [] for s in INPUT_STREAMS}
            for s, cols in a.readings.items():
                if len(cols["seq"]):
                    pending[s].append(
                        {c.name: cols[c.name] for c in INPUT_STREAMS[s].columns if c.name in cols}
                    )
            if (i + 1) % 500 == 0 or i == n - 1:  # 10 s a row group
                for s, parts in pending.items():
                    if parts:
                        writers[s].write(
                            {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
                        )
                pending = {s: [] for s in INPUT_STREAMS}
    finally:
        for w in writers.values():
            w.__exit__(None, None, None)
    return {s: p for s, p in paths.items() if writers[s].rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--config", default="telescope-110m")
    ap.add_argument(
        "--outputs-only",
        action="store_true",
        help="only the --no-store-inputs replay (storing the rows again is SQLite-bound)",
    )
    ap.add_argument(
        "--recording",
        type=Path,
        help="keep the recording in this folder and reuse it when it is there already "
        "(recording an hour takes about 9 minutes)",
    )
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="antmet-replay-") as tmp:
        work = Path(tmp)
        from antenna_metrology.config.examples import example_text

        config = work / f"{args.config}.toml"
        config.write_text(example_text(args.config))
        t0 = time.time()
        full = args.recording or work / "full"
        full.mkdir(parents=True, exist_ok=True)
        done = full / "recorded.json"
        if done.exists() and json.loads(done.read_text()) == [args.config, args.minutes]:
            import pyarrow.parquet as pq

            files = {
                p.stem: p
                for p in sorted(full.glob("*.parquet"))
                if pq.ParquetFile(p).metadata.num_rows  # as record() returns them
            }
            print(f"== reusing the recording in {full}")
        else:
            files = record(args.config, args.minutes, full)
            done.write_text(json.dumps([args.config, args.minutes]))
        size = sum(p.stat().st_size for p in files.values()) / 1e6
        print(
            f"== recorded {args.minutes:g} min of the twin in {time.time() - t0:.0f} s "
            f"({size:.0f} MB of Parquet); load {os.getloadavg()[0]:.2f}"
        )
        short = work / "short"
        short.mkdir()
        head = record(args.config, 10.0 / 60.0, short)
        fixed = replay_files(config, list(head.values()), work, "fixed", store_inputs=False)
        print(f"== fixed cost: a replay of 10 s takes {fixed['wall_s']:.1f} s")
        res = {"fixed": fixed}
        runs = [("outputs-only", False), ("stored", True)]
        for name, store_inputs in runs[: 1 if args.outputs_only else 2]:
            r = replay_files(config, list(files.values()), work, name, store_inputs=store_inputs)
            res[name] = r
            print(
                f"== replay ({name}) of {r['recorded_s']:.0f} s: {r['wall_s']:.1f} s, "
                f"{r['times_real_time']:.1f}x real time (target >= 20x); load {r['load']:.2f}"
            )
        print(json.dumps(res, indent=1, default=str))


if __name__ == "__main__":
    main()
