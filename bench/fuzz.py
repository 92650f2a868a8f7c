"""Fuzz every reader with mutated inputs (issue 11): clean errors, accepted inputs, crashes.

Each format's valid CSV is damaged by ``io.fuzz.mutate_csv`` (and its Parquet by
byte flips); every input must be read (and then survive a write/read round trip
unchanged) or refused with a ``DataFormatError``. Anything else is a crash and is
printed with its seed. ``python bench/fuzz.py [--inputs N] [--seed S]``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np

from antenna_metrology.errors import DataFormatError
from antenna_metrology.io import SCHEMAS, read_table, write_table
from antenna_metrology.io.fuzz import mutate_csv, valid_csv


def _round_trip(t, schema, d: Path) -> bool:
    for suffix in (".csv", ".parquet"):
        back = read_table(write_table(d / f"back{suffix}", schema, t.columns), schema)
        for k in t.columns:
            a, b = t[k], back[k]
            same = (
                list(a) == list(b)
                if a.dtype == object
                else np.array_equal(a, b, equal_nan=a.dtype.kind == "f")
            )
            if not same:
                return False
    return True


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--inputs", type=int, default=20_000, help="mutated inputs in all")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    kinds = sorted(SCHEMAS)
    per = max(args.inputs // (2 * len(kinds)), 1)
    counts = {k: {"refused": 0, "accepted": 0, "changed": 0, "crashed": 0} for k in kinds}
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        for kind in kinds:
            schema = SCHEMAS[kind]
            good = read_table(
                _write(d / "g.csv", valid_csv(kind, np.random.default_rng(0))), schema
            )
            pq = write_table(d / "g.parquet", schema, good.columns).read_bytes()
            for i in range(2 * per):
                seed = args.seed * 1_000_003 + i
                rng = np.random.default_rng(seed)
                if i % 2 == 0:
                    raw = mutate_csv(valid_csv(kind, rng).encode(), rng)
                    p = d / "in.csv"
                else:
                    b = bytearray(pq)
                    for _ in range(int(rng.integers(1, 4))):
                        b[int(rng.integers(0, len(b)))] = int(rng.integers(0, 256))
                    raw, p = bytes(b), d / "in.parquet"
                p.write_bytes(raw)
                try:
                    t = read_table(p, schema)
                except DataFormatError:
                    counts[kind]["refused"] += 1
                    continue
                except Exception:  # a crash: what this bench is for
                    counts[kind]["crashed"] += 1
                    print(f"CRASH {kind} seed {seed} ({p.suffix}):", file=sys.stderr)
                    traceback.print_exc()
                    continue
                ok = _round_trip(t, schema, d)
                counts[kind]["accepted" if ok else "changed"] += 1
    total = {
        k: sum(c[k] for c in counts.values()) for k in ("refused", "accepted", "changed", "crashed")
    }
    print(f"{'format':14s} {'refused':>8s} {'accepted':>9s} {'changed':>8s} {'crashed':>8s}")
    for kind, c in counts.items():
        print(
            f"{kind:14s} {c['refused']:8d} {c['accepted']:9d} {c['changed']:8d} {c['crashed']:8d}"
        )
    n = sum(total.values())
    print(
        f"{'all':14s} {total['refused']:8d} {total['accepted']:9d} {total['changed']:8d} "
        f"{total['crashed']:8d}   ({n} inputs in {time.perf_counter() - t0:.0f} s)"
    )
    return 1 if total["crashed"] or total["changed"] else 0


def _write(p: Path, text: str) -> Path:
    p.write_text(text, encoding="utf-8")
    return p


if __name__ == "__main__":
    sys.exit(main())
