"""Benchmark of the PSD chain: the ML solver against a fair baseline, and the CLI end to end.

* Library: frames/s of ``solve_poses`` batched (``init="start"``, the compiled
  kernel), ``init="track"`` (the CLI's default), ``init="rigid"``, ``rigid``
  with its propagated sigma, and the single-frame latency; beside them the fair
  baseline, ``scipy.optimize.least_squares`` per frame on the same model, with
  the same analytic Jacobian and the same start (the nominal pose).
* CLI end to end (``antmet psd solve`` in a child process, wall time and peak
  RSS from ``resource.getrusage(RUSAGE_CHILDREN)``): 1e6 frames of 9 spots
  (telescope-110m, detectors psd1-psd3) with the default options from Parquet
  (and CSV unless ``--no-csv``), generated under /tmp with the library's
  simulator; its rate against the batched kernel's rate measured in this run;
  and 10 frames with a warm and with a cold (empty) numba cache.

``python bench/psd.py [--frames N] [--no-csv]``; the figures go into docs/psd.md.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from _timing import best_of
from antenna_metrology.config import example_text, parse_config
from antenna_metrology.frames import compose
from antenna_metrology.io import SPOTS
from antenna_metrology.io.tables import TableWriter
from antenna_metrology.psd import Layout, SpotFrames, simulate_spots, solve_poses
from antenna_metrology.psd.lm import prefer_compiled

TMP = Path(os.environ.get("ANTMET_BENCH_TMP", "/tmp/antmet-bench-psd"))
CONFIG = "telescope-110m"
DETECTORS = ("psd1", "psd2", "psd3")  # 3 detectors x 3 beams: 9 spots a frame


def layout() -> Layout:
    import tomllib

    return Layout.from_config(parse_config(tomllib.loads(example_text(CONFIG))).psd)


def walk(lay: Layout, n: int, seed: int = 0) -> np.ndarray:
    """The subreflector's slow motion at 1 kHz: per component a sum of three
    sinusoids (periods 5-60 s) of up to 1 mm / 0.01 deg, random phases."""
    rng = np.random.default_rng(seed)
    t = np.arange(n)[:, None] * 1e-3
    amp = np.array([1.0, 1.0, 1.0, 0.01, 0.01, 0.01]) / 3.0
    delta = np.zeros((n, 6))
    for _ in range(3):
        period = rng.uniform(5.0, 60.0, 6)
        phase = rng.uniform(0, 2 * np.pi, 6)
        delta += amp * np.sin(2 * np.pi * t / period + phase)
    return compose(lay.body_nominal, delta)


def spots(lay: Layout, truth: np.ndarray, first_frame: int = 0, seed: int = 1) -> dict:
    cols = simulate_spots(lay, truth, (first_frame + np.arange(len(truth))) * 1e-3, seed=seed)
    keep = np.isin(cols["detector"], DETECTORS)
    cols = {k: np.asarray(v)[keep] for k, v in cols.items()}
    cols["frame"] = cols["frame"] + first_frame
    return cols


def write_spots(lay: Layout, path: Path, n: int, block: int = 50_000) -> Path:
    """n frames of 9 spots into path (written block by block: bounded memory)."""
    if path.exists():
        return path
    path.parent.mkdir(parents=True, exist_ok=True)
    truth = walk(lay, n)
    with TableWriter(path, SPOTS) as w:
        for i in range(0, n, block):
            w.write(spots(lay, truth[i : i + block], first_frame=i, seed=i + 1))
    return path


def cli(*args: str, env: dict | None = None) -> tuple[float, float]:
    """Wall time (s) and peak RSS (MB) of ``antmet ARGS`` in a fresh child
    (its own ``ru_maxrss``, from ``os.wait4``)."""
    t0 = time.perf_counter()
    child = subprocess.Popen(
        [sys.executable, "-m", "antenna_metrology.cli.main", *args],
        stdout=subprocess.DEVNULL,
        env={**os.environ, **(env or {})},
    )
    _, status, usage = os.wait4(child.pid, 0)
    wall = time.perf_counter() - t0
    child.returncode = os.waitstatus_to_exitcode(status)
    if child.returncode != 0:
        raise RuntimeError(f"antmet {' '.join(args)}: exit {child.returncode}")
    return wall, usage.ru_maxrss / 1024.0


def library(lay: Layout, n_batch: int, n_base: int) -> float:
    truth = walk(lay, n_batch, seed=3)
    fr = SpotFrames.from_columns(lay, spots(lay, truth, seed=4))
    sd, sb, uv = fr.slot_det, fr.slot_beam, fr.uv_mm
    prefer_compiled(10**9)
    solve_poses(lay, fr[:10], init="track")  # load the kernel (cache)
    t_start = best_of(lambda: solve_poses(lay, fr, init="start"))
    t_track = best_of(lambda: solve_poses(lay, fr, init="track"))
    n_r = n_batch // 20
    t_rigid = best_of(lambda: solve_poses(lay, fr[:n_r], init="rigid"), repeat=1)
    n_s = 200
    t_sig = best_of(lambda: solve_poses(lay, fr[:n_s], method="rigid"), repeat=1)
    t_sig_p = best_of(lambda: solve_poses(lay, fr[:n_s], method="paper"), repeat=1)
    one = fr[:1]
    solve_poses(lay, one, init="start")
    t_one = best_of(lambda: solve_poses(lay, one, init="start"), repeat=200)

    sigma = np.sqrt(lay.noise_mm[sd] ** 2 + lay.resolution_mm[sd] ** 2 / 12.0)
    deg = np.where(np.arange(6) < 3, 1.0, np.pi / 180.0)

    def resid(p, f):
        return ((lay.predict(p, sd, sb)[0] - uv[f]) / sigma[:, None]).ravel()

    def jac(p, f):
        j = lay.predict(p, sd, sb, jacobian=True)[3]  # (S, 2, 6), per rad
        return (j / sigma[:, None, None]).reshape(-1, 6) * deg

    def baseline():
        for f in range(n_base):
            least_squares(resid, lay.body_nominal, jac=jac, args=(f,), method="lm")

    t_base = best_of(baseline, repeat=1)
    rate_start, rate_base = n_batch / t_start, n_base / t_base
    rows = [
        ("ML batched, init=start (kernel)", rate_start),
        ("ML, init=track (CLI default)", n_batch / t_track),
        ("ML batched, init=rigid", n_r / t_rigid),
        ("rigid with propagated sigma", n_s / t_sig),
        ("paper with propagated sigma", n_s / t_sig_p),
        ("scipy least_squares, analytic J", rate_base),
    ]
    for name, rate in rows:
        print(f"{name:34s}: {rate:12,.0f} frames/s  ({rate / rate_base:7.1f} x baseline)")
    print(f"{'single frame latency (start)':34s}: {t_one * 1e6:12,.0f} us")
    return rate_start


def end_to_end(lay: Layout, n: int, rate_kernel: float, csv: bool) -> None:
    cfg = TMP / "cfg"
    if not (cfg / f"{CONFIG}.toml").exists():
        subprocess.run(
            [sys.executable, "-m", "antenna_metrology.cli.main", "twin", "init", str(cfg)],
            check=True,
            stdout=subprocess.DEVNULL,
        )
    conf = str(cfg / f"{CONFIG}.toml")
    small = write_spots(lay, TMP / "spots-10.csv", 10)
    cli("psd", "solve", conf, str(small))  # warm the cache
    warm = min(
        cli("psd", "solve", conf, str(small), "-o", str(TMP / "p10.csv"))[0] for _ in range(3)
    )
    with tempfile.TemporaryDirectory() as empty:
        cold = cli("psd", "solve", conf, str(small), "-o", str(TMP / "p10.csv"),
                   env={"NUMBA_CACHE_DIR": empty})[0]  # fmt: skip
    print(f"{'CLI 10 frames, warm cache':34s}: {warm:12.2f} s (target <= 1 s)")
    print(f"{'CLI 10 frames, cold numba cache':34s}: {cold:12.2f} s (target <= 3 s)")
    kinds = [".parquet", ".csv"] if csv else [".parquet"]
    for kind in kinds:
        path = write_spots(lay, TMP / f"spots-{n}{kind}", n)
        wall, rss = cli("psd", "solve", conf, str(path), "-o", str(TMP / f"poses-{n}{kind}"))
        rate = n / wall
        print(
            f"CLI {n:,} frames {kind[1:]:8s}     : {rate:12,.0f} frames/s, {wall:7.1f} s, "
            f"peak RSS {rss:6.0f} MB; {100 * rate / rate_kernel:5.1f} % of the kernel's rate "
            "(targets <= 1024 MB, >= 50 %)"
        )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=1_000_000)
    ap.add_argument("--batch", type=int, default=50_000)
    ap.add_argument("--baseline", type=int, default=300)
    ap.add_argument("--no-csv", action="store_true")
    args = ap.parse_args()
    print(f"date {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {os.cpu_count()} cores")
    lay = layout()
    rate = library(lay, args.batch, args.baseline)
    end_to_end(lay, args.frames, rate, not args.no_csv)


if __name__ == "__main__":
    main()
