"""Benchmark: the encoder analysis against a fair numpy baseline, and a 24 h log end to end.

1. ``analyze_log`` on a 10-cycle log at 1 kHz (1.7 M samples), in samples/s,
   beside the fair baseline measured in the same run: vectorised numpy doing only
   the core arithmetic (``channel_degrees`` of A, C and D, then D - A and D - C).
2. ``EncoderStream`` (what the CLI runs) over ``--stream-hours`` of that log fed in
   chunks of 65 536 rows, in this process (no file): samples/s.
3. End to end through the CLI: a 24 h log at 1 kHz (86.4 M samples; the twin's
   one cycle repeated with continuous time) written under /tmp as Parquet and as
   CSV by ``TableWriter``, then ``antmet encoders analyze LOG --json`` in a child
   process: wall time, samples/s and the child's peak RSS (``os.wait4``). The
   files are deleted afterwards (``--keep`` keeps them).

``python bench/encoders.py [--hours 24] [--stream-hours 2.4] [--skip-e2e] [--keep]``
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np

from _timing import best_of
from antenna_metrology.config import example_text, parse_config
from antenna_metrology.encoders import (
    EncoderSet,
    EncoderStream,
    MechanismTwin,
    analyze_log,
    channel_degrees,
    simulate_log,
)

RATE_HZ = 1000.0
CHUNK_ROWS = 65_536


def _config_text() -> str:
    text = example_text("seed-elevation-lab")
    assert "sample_rate_hz = 100.0" in text
    return text.replace("sample_rate_hz = 100.0", f"sample_rate_hz = {RATE_HZ}", 1)


def _enc() -> EncoderSet:
    return EncoderSet.from_config(parse_config(tomllib.loads(_config_text())).encoders)


def numpy_core(cols, enc) -> tuple[np.ndarray, np.ndarray]:
    """The fair baseline: counts to degrees (unwrap included), D - A and D - C."""
    d = channel_degrees(cols["d_counts"], enc.d)
    return d - channel_degrees(cols["a_counts"], enc.a), d - channel_degrees(
        cols["c_counts"], enc.c
    )


def _day_chunks(one: dict[str, np.ndarray], n_total: int, rows: int):
    """The one-cycle log repeated with continuous time, ``rows`` at a time."""
    m = one["t_s"].size
    period = float(one["t_s"][-1] - one["t_s"][0]) + 1.0 / RATE_HZ
    counts = [k for k in one if k.endswith("_counts")]
    for a in range(0, n_total, rows):
        k = np.arange(a, min(a + rows, n_total))
        idx, cyc = k % m, k // m
        yield {"t_s": one["t_s"][idx] + cyc * period, **{c: one[c][idx] for c in counts}}


def _child(args: list[str]) -> tuple[float, float, str]:
    """Run a command; (wall s, peak RSS MB of that child, stdout)."""
    # output to files, not pipes: a child blocked on a full pipe is never reaped
    with tempfile.TemporaryFile("w+") as out_f, tempfile.TemporaryFile("w+") as err_f:
        t0 = time.perf_counter()
        p = subprocess.Popen(args, stdout=out_f, stderr=err_f, text=True)
        _, status, usage = os.wait4(p.pid, 0)
        wall = time.perf_counter() - t0
        p.returncode = os.waitstatus_to_exitcode(status)
        out_f.seek(0)
        err_f.seek(0)
        out, err = out_f.read(), err_f.read()
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(args)}: exit {p.returncode}\n{err[-2000:]}")
    rss = usage.ru_maxrss / (1024.0 * (1024.0 if sys.platform == "darwin" else 1.0))
    return wall, rss, out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--hours", type=float, default=24.0)
    ap.add_argument("--stream-hours", type=float, default=2.4)
    ap.add_argument("--skip-e2e", action="store_true")
    ap.add_argument("--keep", action="store_true")
    opts = ap.parse_args()
    enc = _enc()
    print(f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {os.cpu_count()} cores (shared)")

    # 1. the kernel against the fair baseline, in the same run
    cols, _ = simulate_log(enc, MechanismTwin(), cycles=10)
    n = cols["t_s"].size
    t_core = best_of(lambda: numpy_core(cols, enc), repeat=5)
    t_lib = best_of(lambda: analyze_log(cols, enc).statistics(), repeat=5)
    print(f"numpy core (degrees, D-A, D-C) : {n / t_core:14,.0f} samples/s over {n:,} (baseline)")
    print(f"analyze_log + statistics       : {n / t_lib:14,.0f} samples/s")
    print(f"analyze_log / baseline time    : {t_lib / t_core:14.1f} x (target <= 2)")

    # 2. the streaming processor in this process, no file
    one, _ = simulate_log(enc, MechanismTwin(), cycles=1)
    n_s = int(opts.stream_hours * 3600 * RATE_HZ)
    t0 = time.perf_counter()
    proc = EncoderStream(enc)
    for c in _day_chunks(one, n_s, CHUNK_ROWS):
        proc.process(c)
    proc.finish()
    st = proc.summary()
    t_st = time.perf_counter() - t0
    print(
        f"EncoderStream, chunks of {CHUNK_ROWS:,} : {st.samples / t_st:14,.0f} samples/s "
        f"({st.samples:,} samples, {opts.stream_hours:g} h, generation included)"
    )
    if opts.skip_e2e:
        return

    # 3. end to end through the CLI
    from antenna_metrology.io import ENCODER_LOG
    from antenna_metrology.io.tables import TableWriter

    n_day = int(opts.hours * 3600 * RATE_HZ)
    tmp = Path(tempfile.mkdtemp(prefix="antmet-bench-enc-", dir="/tmp"))
    need_gb = n_day * 100 / 1e9
    free_gb = shutil.disk_usage(tmp).free / 1e9
    if free_gb < need_gb:
        raise SystemExit(f"/tmp: {free_gb:.0f} GB free, about {need_gb:.0f} GB needed")
    cfg = tmp / "enc-1khz.toml"
    cfg.write_text(_config_text())
    antmet = str(Path(sys.executable).with_name("antmet"))
    try:
        for suffix in ("parquet", "csv"):
            path = tmp / f"day.{suffix}"
            t0 = time.perf_counter()
            with TableWriter(path, ENCODER_LOG) as w:
                for c in _day_chunks(one, n_day, 1_000_000):
                    w.write(c)
            t_w = time.perf_counter() - t0
            size = path.stat().st_size / 1e9
            wall, rss, out = _child(
                [antmet, "encoders", "analyze", str(path), "--config", str(cfg), "--json"]
            )
            doc = json.loads(out)
            assert doc["samples"] == n_day, doc["samples"]
            print(
                f"CLI {suffix:7s} {n_day:,} samples ({size:.2f} GB, written in {t_w:.0f} s): "
                f"{wall:6.1f} s, {n_day / wall:12,.0f} samples/s, peak RSS {rss:6.0f} MB; "
                f"{(n_day / wall) / (n / t_core):.3f} of the baseline's rate"
            )
            print(
                f"    backlash cycle mean {doc['backlash']['cycle']['mean_deg']:.6f} deg over "
                f"{len(doc['backlash'].get('cycles', []))} cycles, {len(doc['issues'])} issues"
            )
            if not opts.keep:
                path.unlink()
    finally:
        if not opts.keep:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
