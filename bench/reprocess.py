"""antmet reprocess on 0, 1 and 2 local Dask workers over the same archive (issue 12, item 7).

The archive: ``--hours`` UTC hours of PSD spots of telescope-110m at ``--rate-hz``
frames per second (12 beams), simulated with the library and imported with
``antmet archive import``. Each run goes through the CLI (a child process): wall
time, the speed-up of 2 workers over 1, and the rows of every run compared.

    python bench/reprocess.py [--hours 4] [--rate-hz 2]
"""

from __future__ import annotations

import argparse
import datetime as dt
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _antmet(*args: str) -> list[str]:
    return [sys.executable, "-m", "antenna_metrology.cli.main", *args]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=int, default=4)
    ap.add_argument("--rate-hz", type=float, default=2.0)
    args = ap.parse_args()

    import antenna_metrology as am
    from antenna_metrology import psd
    from antenna_metrology.config.examples import example_text
    from antenna_metrology.frames import compose
    from antenna_metrology.io import POSES, SPOTS
    from antenna_metrology.io.tables import read_table, write_table

    with tempfile.TemporaryDirectory(prefix="antmet-reprocess-") as tmp:
        work = Path(tmp)
        cfg = work / "telescope-110m.toml"
        cfg.write_text(example_text("telescope-110m"))
        layout = psd.Layout.from_config(am.load_example("telescope-110m").psd)
        t0 = dt.datetime(2026, 12, 12, 20, tzinfo=dt.UTC).timestamp()
        n = int(args.hours * 3600 * args.rate_hz)
        rng = np.random.default_rng(0)
        drift = np.cumsum(rng.normal(scale=[2e-3, 2e-3, 1e-3, 2e-5, 2e-5, 1e-5], size=(n, 6)), 0)
        truth = compose(layout.body_nominal, drift)
        spots = psd.simulate_spots(layout, truth, t0 + np.arange(n) / args.rate_hz, seed=1)
        src = work / "spots.parquet"
        write_table(src, SPOTS, spots)
        arch = work / "archive"
        subprocess.run(
            _antmet("archive", "import", str(src), "--stream", "spots", "--to", str(arch)),
            check=True,
            capture_output=True,
        )
        print(
            f"== reprocess --chain psd: {n} frames over {args.hours} h ({time.ctime()}, "
            f"2-core shared machine)"
        )
        out = {}
        for workers in (0, 1, 2):
            path = work / f"poses-{workers}.parquet"
            before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
            t = time.perf_counter()
            subprocess.run(
                _antmet(
                    "reprocess",
                    str(arch),
                    str(cfg),
                    "--chain",
                    "psd",
                    "-o",
                    str(path),
                    "--workers",
                    str(workers),
                ),
                check=True,
                capture_output=True,
            )
            wall = time.perf_counter() - t
            rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
            out[workers] = (wall, read_table(path, POSES))
            print(
                f"  workers {workers}: {wall:6.1f} s, {n / wall:8.0f} frames/s"
                + ("" if rss <= before else f", driver peak RSS {rss / 1024:.0f} MB")
            )
        same = all(
            np.array_equal(out[0][1][k], out[w][1][k], equal_nan=True)
            if out[0][1][k].dtype.kind == "f"
            else np.array_equal(out[0][1][k], out[w][1][k])
            for w in (1, 2)
            for k in out[0][1].columns
        )
        print(
            f"  speed-up of 2 workers over 1: {out[1][0] / out[2][0]:.2f}x; rows identical: {same}"
        )


if __name__ == "__main__":
    main()
