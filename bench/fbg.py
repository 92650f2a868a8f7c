"""Benchmark: the FBG chain's batched solve against a fair baseline, and end to end.

1. Kernels (the paper's Table 1 layout, 24 gratings, 6 per leg), in this run:
   the library's ``solve_platform`` (per-leg operators cached on the model,
   batched rigid fit of the end nodes), its linear fast path (one precomputed
   6 x m map), and the baseline a competent user writes: plain batched numpy
   with each leg's inverse-element operator built once and cached
   (``strains_leg @ op.T``, then the same batched Umeyama fit).
2. End to end: 1 h of 24 gratings at 1 kHz (3.6e6 instants, wide Parquet, made
   under /tmp from the forward model's strains at a slowly varying elevation
   plus 1 pm noise; thermometers at 1 Hz, wide) through ``antmet fbg strain``
   and ``antmet fbg solve`` in child processes: wall time, instants/s and the
   child's peak RSS (its VmHWM, polled).

``python bench/fbg.py [instants]`` (default 3.6e6).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from antenna_metrology.fbg import (
    PlatformModel,
    SensorModel,
    StructureModel,
    solve_platform,
    solve_structure,
)
from antenna_metrology.fbg import solve as fbg_solve
from antenna_metrology.frames import pose_from_rt, umeyama
from antenna_metrology.twin.fbg_validation import seed_fbg

OUT = Path("/tmp/antmet-bench-fbg")


def kernels(n: int = 200_000) -> None:
    model = PlatformModel.from_config(seed_fbg(redundant=False))
    rng = np.random.default_rng(0)
    eps = rng.normal(scale=100e-6, size=(n, len(model.sensor_names)))
    p0 = model.end_points_mm
    cols = [np.flatnonzero(model.sensor_leg == j) for j in range(len(model.legs))]
    ops = [leg.end_operator() for leg in model.legs]  # built once, cached by the user

    def baseline():
        end = np.stack([eps[:, c] @ op.T for c, op in zip(cols, ops, strict=True)], axis=1)
        fit = umeyama(np.broadcast_to(p0, (n, *p0.shape)), p0 + end[..., :3])
        return pose_from_rt(fit.rotation, fit.translation_mm)

    g = model.linear_operator()

    def one_thread():
        keep, fbg_solve.SVD_THREAD_MIN = fbg_solve.SVD_THREAD_MIN, 1 << 62
        try:
            solve_platform(model, eps)
        finally:
            fbg_solve.SVD_THREAD_MIN = keep

    # interleaved repeats (a shared machine: load drifts), best and median of each
    fns = {
        "base": baseline,
        "lib": lambda: solve_platform(model, eps),
        "lib1": one_thread,
        "lin": lambda: eps @ g.T,
    }
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(5):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t0)
    t_base, t_lib, t_lib1, t_lin = (min(times[k]) for k in fns)
    med = {k: float(np.median(v)) for k, v in times.items()}
    r_base, r_lib = n / t_base, n / t_lib
    print(f"kernels, {n} frames of {len(model.sensor_names)} gratings:")
    print(f"  baseline: numpy, cached operators : {r_base:12,.0f} frames/s")
    print(f"  solve_platform (library)          : {r_lib:12,.0f} frames/s")
    print(f"  solve_platform, SVD in one thread : {n / t_lib1:12,.0f} frames/s")
    print(f"  linear map (library, 6 x m)       : {n / t_lin:12,.0f} frames/s")
    print(f"  ratio library / baseline          : {r_lib / r_base:12.2f} x (best of 5 interleaved)")
    print(f"                                      {med['base'] / med['lib']:12.2f} x (medians)")
    print(f"  ratio one-thread library / base   : {t_base / t_lib1:12.2f} x")


def _config() -> Path:
    """The seed lab configuration without the redundant gratings (Table 1: 24)."""
    from antenna_metrology.config import examples

    text = (Path(examples.__file__).parent / "seed-fbg-lab.toml").read_text()
    head, *blocks = text.split("[[fbg.sensors]]")
    keep = [b for b in blocks if not any(f'-{x}"' in b.split("\n", 2)[1] for x in "gh")]
    # the last sensor block may carry the sections after it: keep those
    tail = ""
    last = blocks[-1]
    if last not in keep:
        i = last.find("\n[", 1)
        tail = last[i:] if i >= 0 else ""
    out = OUT / "fbg24.toml"
    out.write_text(head + "".join("[[fbg.sensors]]" + b for b in keep) + tail)
    return out


def make_data(n: int) -> tuple[Path, Path, Path]:
    """Wide wavelengths (n instants at 1 kHz) and wide thermometers (1 Hz)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    OUT.mkdir(exist_ok=True)
    cfg = _config()
    sec = seed_fbg(redundant=False)
    st, se = StructureModel.from_config(sec), SensorModel.from_config(sec)
    grid = np.arange(0.0, 91.0, 5.0)
    strain_grid = solve_structure(st, grid).strain  # (k, 24), forward model (PyNite)
    w, tp = OUT / f"w{n}.parquet", OUT / f"t{n}.parquet"
    if w.exists() and tp.exists():
        return cfg, w, tp
    names = se.strain_names
    rng = np.random.default_rng(1)
    chunk = 65536
    schema = pa.schema([("t_s", pa.float64()), *((f"{g}_nm", pa.float64()) for g in names)])
    with pq.ParquetWriter(w, schema) as wr:
        for a in range(0, n, chunk):
            t = np.arange(a, min(a + chunk, n)) * 1e-3
            el = 45.0 + 40.0 * np.sin(2 * np.pi * t / 3600.0)
            eps = np.stack([np.interp(el, grid, strain_grid[:, j]) for j in range(len(names))], 1)
            lam = se.wavelength_nm(eps) + rng.normal(0, 1e-3, eps.shape)  # 1 pm
            cols = {"t_s": t, **{f"{g}_nm": lam[:, j] for j, g in enumerate(names)}}
            wr.write_table(pa.table(cols, schema=schema))
    t1 = np.arange(0.0, n * 1e-3 + 1.0, 1.0)
    therm = [c.name for c in se.temperature if c.kind == "thermometer"]
    pq.write_table(
        pa.table({"t_s": t1, **{f"{x}_c": 20.0 + rng.normal(0, 0.05, t1.size) for x in therm}}),
        tp,
    )
    return cfg, w, tp


def _hwm_mb(pid: int) -> float:
    """The process's own peak RSS (VmHWM, MB) from /proc, 0 where unavailable."""
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return 0.0


def _child(args: list[str]) -> tuple[float, float, float]:
    """Wall time (s), CPU time (user + system, s) and peak RSS (MB) of one CLI run.

    The peak is the child's VmHWM read every 20 ms: ``ru_maxrss`` of a child on
    Linux keeps the parent's high-water mark across fork + exec (this script holds
    the kernels' arrays: it would report their 480 MB for any child).
    """
    exe = str(Path(sys.executable).with_name("antmet"))
    t0 = time.perf_counter()
    p = subprocess.Popen([exe, *args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    peak = 0.0
    while True:
        pid, status, ru = os.wait4(p.pid, os.WNOHANG)
        if pid:
            break
        peak = max(peak, _hwm_mb(p.pid))
        time.sleep(0.02)
    wall = time.perf_counter() - t0
    err = p.stderr.read().decode() if p.stderr else ""
    p.returncode = os.waitstatus_to_exitcode(status)
    if p.returncode not in (0, 3):
        raise SystemExit(f"antmet {' '.join(args)} failed ({p.returncode}): {err[-2000:]}")
    return wall, ru.ru_utime + ru.ru_stime, peak


def end_to_end(n: int) -> None:
    cfg, w, tp = make_data(n)
    s, p = OUT / f"s{n}.parquet", OUT / f"p{n}.parquet"
    wall_s, cpu_s, rss_s = _child(["fbg", "strain", str(cfg), str(w), "--temperatures", str(tp),
                                   "-o", str(s)])  # fmt: skip
    wall_p, cpu_p, rss_p = _child(["fbg", "solve", str(cfg), str(s), "-o", str(p)])
    size_mb = w.stat().st_size / 1e6
    print(f"end to end, {n:,} instants of 24 gratings (wide Parquet, {size_mb:.0f} MB);")
    print("  target (issue 12): >= 100,000 instants/s and <= 1024 MB peak RSS each")
    print(f"  antmet fbg strain : {wall_s:7.1f} s, {n / wall_s:10,.0f} instants/s "
          f"({cpu_s:.1f} s CPU: {n / cpu_s:,.0f} per CPU s), peak RSS {rss_s:6.0f} MB")  # fmt: skip
    print(f"  antmet fbg solve  : {wall_p:7.1f} s, {n / wall_p:10,.0f} instants/s "
          f"({cpu_p:.1f} s CPU: {n / cpu_p:,.0f} per CPU s), peak RSS {rss_p:6.0f} MB")  # fmt: skip
    tot = wall_s + wall_p
    print(f"  strain + solve    : {tot:7.1f} s, {n / tot:10,.0f} instants/s")


if __name__ == "__main__":
    n = int(float(sys.argv[1])) if len(sys.argv) > 1 else 3_600_000
    kernels()
    end_to_end(n)
