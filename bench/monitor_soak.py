"""Soak and replay benchmarks of the monitoring service (issue 13, "Load and speed").

soak: ``antmet monitor`` on the twin at the default rates for ``--minutes`` (10 by
default), its resident memory sampled every second from /proc: the backlog
(readings produced by the twin minus readings stored, from the store), memory
growth between the first and last thirds of the run, the latency from a reading's
arrival to its published output (p50 / p99, the monitor's own histogram), the
readings stored per second, and the rest of the machine beside it (from /proc/stat:
the cores other jobs kept busy, the hypervisor's steal), which sets the tail on a
shared machine.

replay: the soak's own store exported and replayed with ``--as-fast-as-possible``
into a new store: the replay's speed against real time, twice: storing the rows
again (the default) and with ``--no-store-inputs`` (only the outputs stored: the
rows are kept in the export).

    python bench/monitor_soak.py [--minutes 10] [--config telescope-110m]

Writes nothing into the repository; everything goes to a temporary folder.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def _children_rss_mb(pid: int) -> float:
    """The resident memory of a process's direct children (the roll-over process, started
    from one of its threads: every thread's ``children`` is read)."""
    kids: list[str] = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            kids += (task / "children").read_text().split()
        except OSError:
            continue
    return sum(_rss_mb(int(k)) or 0.0 for k in kids)


def _lag_s(store: Path) -> float | None:
    """Backlog as time: now minus the newest stored wavelength (a store read-only)."""
    import sqlite3

    if not store.exists():
        return None
    try:
        con = sqlite3.connect(f"file:{store}?mode=ro", uri=True, timeout=1.0)
        (t,) = con.execute("SELECT max(t_s) FROM wavelengths").fetchone()
        con.close()
    except sqlite3.Error:
        return None
    return None if t is None else time.time() - t


def _cpu_jiffies(pid: int) -> tuple[int, int, int] | None:
    """The machine's busy and stolen jiffies (/proc/stat) and the monitor's own
    (utime + stime of its process, threads included), for the machine's load beside it."""
    try:
        f = Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]
        user, nice, system, _idle, _iow, irq, softirq, steal = (int(x) for x in f[:8])
        own = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return user + nice + system + irq + softirq, steal, int(own[11]) + int(own[12])
    except (OSError, ValueError, IndexError):
        return None


def _others(ticks: list[tuple[float, tuple[int, int, int]]]) -> dict[str, float]:
    """Per second: the cores the rest of the machine kept busy (busy less the monitor's)
    and the cores the hypervisor took (steal)."""
    hz = os.sysconf("SC_CLK_TCK")
    others, steal = [], []
    for (t0, a), (t1, b) in itertools.pairwise(ticks):
        dt = (t1 - t0) * hz
        if dt <= 0:
            continue
        others.append(max((b[0] - a[0]) - (b[2] - a[2]), 0) / dt)
        steal.append((b[1] - a[1]) / dt)
    if not others:
        return {}
    o = sorted(others)
    return {
        "others_cores_mean": sum(o) / len(o),
        "others_cores_p90": o[int(0.9 * (len(o) - 1))],
        "others_cores_max": o[-1],
        "busy_seconds_pct": 100 * sum(x > 0.5 for x in o) / len(o),
        "steal_cores_mean": sum(steal) / len(steal),
        "steal_cores_max": max(steal),
    }


def _antmet(*args: str) -> list[str]:
    return [sys.executable, "-m", "antenna_metrology.cli.main", *args]


def soak(config: Path, minutes: float, work: Path, roll_every_s: float | None = None) -> dict:
    store = work / "soak.db"
    out = work / "soak.json"
    cmd = _antmet(
        "monitor", str(config), "--source", "twin", "--store", str(store),
        "--duration", str(minutes * 60), "--json",
        *([] if roll_every_s is None else ["--roll-over-every", str(roll_every_s)]),
    )  # fmt: skip
    t0 = time.time()
    with open(out, "w") as fh, open(work / "soak.err", "w") as err:
        proc = subprocess.Popen(cmd, stdout=fh, stderr=err, env={**os.environ})
        samples, lags, loads, kids, ticks = [], [], [], [0.0], []
        while proc.poll() is None:
            tick = _cpu_jiffies(proc.pid)
            if tick is not None:
                ticks.append((time.time(), tick))
            rss = _rss_mb(proc.pid)
            if rss is not None:
                samples.append((time.time() - t0, rss))
            kids.append(_children_rss_mb(proc.pid))
            loads.append(os.getloadavg()[0])
            lag = _lag_s(store)
            if lag is not None:
                lags.append(lag)
            time.sleep(1.0)
    wall = time.time() - t0
    if proc.returncode != 0:
        raise SystemExit(f"monitor failed ({proc.returncode}): {(work / 'soak.err').read_text()}")
    doc = json.loads(out.read_text())
    n = len(samples)
    first = [r for t, r in samples[n // 6 : n // 3]] or [samples[0][1]]
    last = [r for t, r in samples[-n // 6 :]] or [samples[-1][1]]
    stored = sum(doc["readings"].values())
    # the last seconds are the stop's (the batch flushed; a roll-over running at the end
    # is waited for, up to 10 s): no readings come, and "now" runs away from the newest
    lags = lags[:-15] if len(lags) > 60 else lags
    m = len(lags)
    return {
        "lag_s_early": sum(lags[m // 6 : m // 3]) / max(len(lags[m // 6 : m // 3]), 1),
        "lag_s_late": sum(lags[-m // 6 :]) / max(len(lags[-m // 6 :]), 1),
        "minutes": minutes,
        "wall_s": wall,
        "readings_stored": stored,
        "readings_per_s": stored / doc["duration_s"],
        "outputs": doc["outputs"],
        "latency_p50_ms": doc["latency_p50_ms"],
        "latency_p99_ms": doc["latency_p99_ms"],
        "rss_mb_early": sum(first) / len(first),
        "rss_mb_late": sum(last) / len(last),
        "rss_growth_pct": 100 * (sum(last) / len(last) / (sum(first) / len(first)) - 1),
        "rss_peak_mb": max(r for _, r in samples),
        "rss_children_peak_mb": max(kids),  # sampled each second: the roll-over process
        "rollover_peak_rss_mb": doc.get("rollover_peak_rss_mb"),  # its own high-water mark
        "rss_timeline_mb": [(round(t), round(r)) for t, r in samples[::30]],
        "load1_min": min(loads),
        "load1_max": max(loads),
        "load1_mean": sum(loads) / len(loads),
        "refused": doc["refused"],
        "archived": doc.get("archived", {}),
        "rollover_s": doc.get("rollover_s", 0.0),
        "rollover_latency_p50_ms": doc.get("rollover_latency_p50_ms"),
        "rollover_latency_p99_ms": doc.get("rollover_latency_p99_ms"),
        "loadavg_end": os.getloadavg(),
        # the rest of the machine beside the monitor: other jobs' cores (busy_seconds_pct:
        # the seconds they kept more than half a core busy) and the hypervisor's steal
        **_others(ticks[5:]),
        "store": str(store),
        "duration_s": doc["duration_s"],
    }


def replay_files(
    config: Path, files: list[str], work: Path, name: str, *, store_inputs: bool = True
) -> dict:
    """``antmet monitor --source replay FILES --as-fast-as-possible`` into ``work/name.db``:
    the recorded span over the wall time (the reference is real time itself)."""
    import pyarrow.parquet as pq

    spans = [pq.read_table(f, columns=["t_s"]).column("t_s").to_numpy() for f in files]
    recorded_s = max(float(x.max()) for x in spans) - min(float(x.min()) for x in spans)
    t0 = time.time()
    r = subprocess.run(
        _antmet(
            "monitor", str(config), "--source", "replay", *map(str, files),
            "--as-fast-as-possible", "--store", str(work / f"{name}.db"), "--json",
            *([] if store_inputs else ["--no-store-inputs"]),
        ),
        capture_output=True,
        text=True,
    )  # fmt: skip
    wall = time.time() - t0
    if r.returncode != 0:
        raise SystemExit(f"replay failed: {r.stderr[-2000:]}")
    doc = json.loads(r.stdout)
    return {
        "recorded_s": recorded_s,
        "wall_s": wall,
        "times_real_time": recorded_s / wall,
        "readings": sum(doc["readings"].values()),
        "outputs": doc["outputs"],
        "store_inputs": store_inputs,
        "load": os.getloadavg()[0],
    }


def replay(
    config: Path, soak_store: Path, soak_s: float, work: Path, *, store_inputs: bool = True
) -> dict:
    """The soak's store exported, then replayed (what the roll-over left in the store)."""
    exported = work / "exported"
    if not exported.exists():
        subprocess.run(
            _antmet("export", str(soak_store), "-o", str(exported)),
            check=True,
            capture_output=True,
        )
    files = sorted(
        str(p)
        for p in exported.glob("*.parquet")
        if p.stem in ("spots", "wavelengths", "temperatures", "encoders")
    )
    name = "replay" if store_inputs else "replay-outputs"
    return {"soak_s": soak_s} | replay_files(config, files, work, name, store_inputs=store_inputs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--config", default="telescope-110m")
    ap.add_argument(
        "--roll-over-every",
        type=float,
        default=None,
        help="the monitor's --roll-over-every (s): several roll-overs within one soak",
    )
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="antmet-soak-") as tmp:
        work = Path(tmp)
        from antenna_metrology.config.examples import example_text

        config = work / f"{args.config}.toml"
        config.write_text(example_text(args.config))
        print(
            f"== soak: the twin at its default rates for {args.minutes:g} min ({time.ctime()}; "
            f"load average {os.getloadavg()})"
        )
        s = soak(config, args.minutes, work, args.roll_over_every)
        print(
            f"  stored {s['readings_per_s']:.0f} readings/s; "
            f"latency p50 {s['latency_p50_ms']:.1f} ms, "
            f"p99 {s['latency_p99_ms']:.1f} ms (target < 20 ms)"
        )
        print(
            f"  RSS {s['rss_mb_early']:.0f} MB early, {s['rss_mb_late']:.0f} MB late "
            f"({s['rss_growth_pct']:+.1f} %, target within 10 %), peak {s['rss_peak_mb']:.0f} MB"
        )
        print(
            f"  backlog (now - newest stored reading): {s['lag_s_early']:.3f} s early, "
            f"{s['lag_s_late']:.3f} s late (no growth expected)"
        )
        print(f"  outputs {s['outputs']}, refused {s['refused']}")
        print(
            f"  load average (1 min) during the soak: {s['load1_min']:.2f}-{s['load1_max']:.2f}, "
            f"mean {s['load1_mean']:.2f}"
        )
        if "others_cores_mean" in s:
            print(
                f"  the rest of the machine: {s['others_cores_mean']:.2f} cores busy on average "
                f"(p90 {s['others_cores_p90']:.2f}, max {s['others_cores_max']:.2f}; more than "
                f"half a core in {s['busy_seconds_pct']:.0f} % of the seconds), steal "
                f"{s['steal_cores_mean']:.3f} cores (max {s['steal_cores_max']:.2f})"
            )
        if s["rollover_s"]:
            print(
                f"  roll-over into the archive: {sum(s['archived'].values())} rows in "
                f"{s['rollover_s']:.1f} s; latency meanwhile p50 "
                f"{s['rollover_latency_p50_ms']} ms, p99 {s['rollover_latency_p99_ms']} ms; "
                f"the roll-over process's peak RSS {s['rollover_peak_rss_mb']} MB (apart from "
                "the monitor's)"
            )
        else:
            print("  no roll-over in this run (start it shortly before a UTC hour to have one)")
        print(f"  load average at the end: {os.getloadavg()}")
        reps = []
        for store_inputs in (False, True):
            r = replay(config, Path(s["store"]), s["duration_s"], work, store_inputs=store_inputs)
            reps.append(r)
            what = "rows stored again" if store_inputs else "--no-store-inputs"
            print(
                f"== replay of the soak's {r['recorded_s']:.0f} s as fast as possible ({what}): "
                f"{r['wall_s']:.1f} s, {r['times_real_time']:.1f}x real time (target >= 20x); "
                f"load {os.getloadavg()[0]:.2f}"
            )
        print(json.dumps({"soak": s, "replay": reps}, indent=1, default=str))


if __name__ == "__main__":
    main()
