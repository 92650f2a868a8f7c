"""The fault matrix (issue 10, docs/faults.md): every sensor fault class injected into the twin.

Each chain's ``twin/faults_<chain>.py`` injects its faults and runs the chain as a
user would; this script collects their rows and prints one table: detection rate,
the detection rate among trials whose effect would exceed 5 sigma (target >= 95 %),
the false-alarm rate on clean data (target <= 1 %) and the worst effect of an
undetected fault in sigma. ``python bench/faults.py [--trials N] [--seed S] [--json]``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time

from antenna_metrology.twin.faults import SIGNIFICANT_SIGMA, FaultCase

CHAINS = ("psd", "fbg", "encoders")


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f} %"


def _upper95(k: int, n: int) -> float:
    """One-sided 95 % upper bound of a rate from k events in n trials (Clopper-Pearson)."""
    from scipy.stats import beta

    return 1.0 if n == 0 else (1.0 if k >= n else float(beta.ppf(0.95, k + 1, n - k)))


def collect(trials: int | None, seed: int) -> list[FaultCase]:
    rows: list[FaultCase] = []
    for chain in CHAINS:
        mod = importlib.import_module(f"antenna_metrology.twin.faults_{chain}")
        kwargs = {"seed": seed} if trials is None else {"seed": seed, "trials": trials}
        t0 = time.perf_counter()
        got = mod.fault_matrix(**kwargs)
        print(f"# {chain}: {len(got)} rows in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
        rows += got
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=None, help="trials per fault (chain default)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = collect(args.trials, args.seed)
    if args.json:
        print(json.dumps([r.as_dict() | {"meets_target": r.meets_target} for r in rows], indent=1))
        return 0
    head = (
        f"{'chain':9s} {'fault':26s} {'trials':>7s} {'flagged':>9s} {'(95 % up)':>9s} "
        f"{'>' + format(SIGNIFICANT_SIGMA, 'g') + ' sigma':>9s} {'flagged':>9s} "
        f"{'worst missed':>13s}  target"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        worst = "-" if r.worst_undetected_sigma is None else f"{r.worst_undetected_sigma:.2f} sigma"
        # the false-alarm rate's upper bound: 0 of 40 is not the same claim as 0 of 2000
        up = (
            _pct(_upper95(round(r.detected_fraction * r.trials), r.trials))
            if r.fault.startswith("clean")
            else ""
        )
        verdict = (
            "met" if r.meets_target else ("undetectable (set-up)" if r.undetectable else "MISSED")
        )
        print(
            f"{r.chain:9s} {r.fault:26s} {r.trials:7d} {_pct(r.detected_fraction):>9s} "
            f"{up:>9s} {r.significant_trials:9d} {_pct(r.detected_significant_fraction):>9s} "
            f"{worst:>13s}  {verdict}"
        )
    missed = [r for r in rows if not r.meets_target]
    print(f"\n{len(rows) - len(missed)} of {len(rows)} rows meet their target", end="")
    print(f" ({sum(bool(r.undetectable) for r in missed)} undetectable by the set-up)")
    for r in rows:
        extra = f" UNDETECTABLE: {r.undetectable}" if r.undetectable else ""
        print(f"- {r.chain} {r.fault}: {r.description}; {r.how}{extra}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
