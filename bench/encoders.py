"""Benchmark: vectorised encoder analysis, and a 24-hour 1 kHz log in bounded memory.

1. ``analyze_log`` on a 10-cycle log at 1 kHz, in samples/s, beside a
   row-by-row pure-Python loop doing only the core per-sample work (unwrap,
   convert, difference, running statistics) on part of it, in this run.
2. ``analyze_stream`` over 86.4 million samples (24 h at 1 kHz) generated in
   chunks of 2 million, never held at once: samples/s and peak RSS.
"""

from __future__ import annotations

import resource
import sys
import time
import tomllib

import numpy as np

from _timing import best_of
from antenna_metrology.config import example_text, parse_config
from antenna_metrology.encoders import (
    EncoderSet,
    MechanismTwin,
    analyze_log,
    analyze_stream,
    simulate_log,
)


def _enc() -> EncoderSet:
    section = parse_config(tomllib.loads(example_text("seed-elevation-lab"))).encoders
    return EncoderSet.from_config(section.model_copy(update={"sample_rate_hz": 1000.0}))


def python_baseline(cols, enc, n):
    ratio = enc.gears.ratio
    cpr_a, cpr_d = enc.a.counts_per_rev, enc.d.counts_per_rev
    full, half = 1 << 32, 1 << 31
    prev_a = prev_d = None
    ua = ud = 0
    cnt = s = ss = mx = 0.0
    for i in range(n):
        a, d = int(cols["a_counts"][i]), int(cols["d_counts"][i])
        if prev_a is not None:
            ua += (a - prev_a + half) % full - half
            ud += (d - prev_d + half) % full - half
        prev_a, prev_d = a, d
        e = ud * 360.0 / cpr_d - ua * 360.0 / cpr_a / ratio
        cnt += 1
        s += e
        ss += e * e
        mx = max(mx, abs(e))
    return cnt, s, ss, mx


def main(n_stream: int = 86_400_000, chunk: int = 2_000_000) -> None:
    enc = _enc()
    cols, _ = simulate_log(enc, MechanismTwin(), cycles=10)
    n = cols["t_s"].size
    t_vec = best_of(lambda: analyze_log(cols, enc))
    n_b = 200_000
    t0 = time.perf_counter()
    python_baseline(cols, enc, n_b)
    t_py = time.perf_counter() - t0
    print(f"analyze_log (vectorised)      : {n / t_vec:14,.0f} samples/s over {n:,}")
    print(f"row-by-row Python (core only) : {n_b / t_py:14,.0f} samples/s (baseline)")
    print(f"ratio                         : {(n / t_vec) / (n_b / t_py):14,.1f} x")

    one, _ = simulate_log(enc, MechanismTwin(), cycles=1)
    period = one["t_s"][-1] + 1e-3
    m = one["t_s"].size

    def chunks():
        done = 0
        k = 0
        while done < n_stream:
            size = min(chunk, n_stream - done)
            idx = (np.arange(done, done + size)) % m
            cyc = (np.arange(done, done + size)) // m
            yield {
                "t_s": one["t_s"][idx] + cyc * period,
                **{c: one[c][idx] for c in one if c.endswith("_counts")},
            }
            done += size
            k += 1

    t0 = time.perf_counter()
    res = analyze_stream(chunks(), enc)
    t_s = time.perf_counter() - t0
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    if sys.platform == "darwin":  # pragma: no cover
        rss_mb /= 1024.0
    print(
        f"24 h at 1 kHz, chunked        : {res.samples / t_s:14,.0f} samples/s "
        f"({res.samples:,} samples in {t_s:.1f} s)"
    )
    print(f"peak RSS                      : {rss_mb:14,.0f} MB (chunks of {chunk:,})")
    print(f"backlash cycle mean, the day  : {res.errors['backlash']['cycle'].mean_deg:.4f} deg")


if __name__ == "__main__":
    main()
