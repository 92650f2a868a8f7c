"""The encoders' fault matrix (issue 10, item 11): faults injected into the twin's counters.

Every trial simulates one seed-lab cycle (``seed-elevation-lab``, single drive,
0.5 count noise, 17 301 samples at 100 Hz, a new noise seed per trial),
injects one fault into one channel's raw counter (or the time column) and runs
:func:`antenna_metrology.encoders.analyze_log` as a user would. Fault classes,
each on the channels A (motor), C (shaft) and D (scale, the reference):

* ``glitch``: 1-5 samples off by a log-uniform 1 ... 1e6 counts, then back;
* ``stuck``: the readout frozen for 0.03-3 s while the axis moves, then right again;
* ``slip``: a persistent count step of log-uniform 1 ... 1e5 counts;
* ``bit-flip``: one bit 8-31 of the 32-bit counter flipped for 1-3 samples;
* ``lost``: 1-200 consecutive samples missing (all channels);
* ``delay``: the channel 0.1-20 ms later than its configured ``delay_s``;
* ``edge-slip`` (review 3): a slip of log-uniform 1 ... 1e5 counts within 32 samples of a
  rest/motion edge (where a delay also steps the error);
* ``config`` (review 3): the channel's counter negated, or scaled by 2 or 1/2 (a wrong
  ``sign`` / ``counts_per_rev`` / ``ratio``): detected when the analysis refuses the log
  with an ``InputError`` naming the channel (for D, every error's reference: every
  channel disagreeing the same way names ``[encoders.d]``).

A trial is *detected* when an issue of the analysis names the channel (or
``"<x> or d"``) and overlaps the injected samples (a ``lost`` trial: a ``gap``).

**Sigma.** The statistics (mean, standard deviation, largest absolute value of
each error up, down and over the cycle) are computed from counts of two
channels; their resolution is one count of each in quadrature,
``sigma = hypot(count_D, count_X)`` (8.0e-4 deg for D - C, 9.6e-4 deg for
D - A). Their scatter between noise seeds is smaller (about 1e-5 deg for the
means, 3e-4 deg for the maxima), so a fault below 5 counts of the pair is
"not significant" even where it would be statistically visible.

**Effects.** The *significant* trials are those whose fault, left in the data
(the naive statistics of the injected log with no screening: the clean
analysis' errors plus the injected change), moves a statistic by more than
5 sigma. The *undetected* effect is what the user gets: the analysis' own
statistics of the faulty log against those of the same log without the fault.
The worst effect of a *detected* trial (after exclusion or re-referencing) is
given in ``how``.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib

import numpy as np

from ..config import example_text, parse_config
from ..encoders import EncoderSet, MechanismTwin, analyze_log, simulate_log
from ..errors import InputError
from .faults import SIGNIFICANT_SIGMA, FaultCase

__all__ = ["CHANNELS_TESTED", "FAULTS", "fault_matrix", "statistic_sigma_deg"]

#: the fault classes injected
FAULTS = ("glitch", "stuck", "slip", "bit-flip", "lost", "delay", "edge-slip", "config")
#: channels the faults go into (the seed lab's single drive has no B)
CHANNELS_TESTED = ("a", "c", "d")
_ERR_OF = {"a": "backlash", "c": "bearing"}


def _lab() -> EncoderSet:
    return EncoderSet.from_config(
        parse_config(tomllib.loads(example_text("seed-elevation-lab"))).encoders
    )


def statistic_sigma_deg(encoders: EncoderSet, error: str) -> float:
    """The sigma of an error's statistics: one count of D and of X in quadrature (deg).

    Parameters
    ----------
    encoders : EncoderSet
    error : {"backlash", "bearing", "motor_b"}

    Returns
    -------
    float
        ``hypot(count_D, count_X)`` (deg).
    """
    ch = {"backlash": "a", "bearing": "c", "motor_b": "b"}[error]
    return math.hypot(encoders.channel("d").count_deg, encoders.channel(ch).count_deg)


def _stats(errors: dict, valid, segment, cycles) -> dict[tuple[str, str, str], float]:
    """(error, kind, statistic) -> value (deg) over up, down and the cycle."""
    from ..encoders import error_statistics

    out = {}
    for name, summ in error_statistics(errors, valid, segment, cycles).items():
        for kind in ("up", "down", "cycle"):
            st = getattr(summ, kind)
            for key in ("mean_deg", "std_deg", "max_deg"):
                v = getattr(st, key)
                out[name, kind, key] = float("nan") if v is None else float(v)
    return out


def _effect_sigma(a: dict, b: dict, sigma: dict[str, float]) -> float:
    worst = 0.0
    for k, va in a.items():
        vb = b.get(k, float("nan"))
        if not (np.isfinite(va) and np.isfinite(vb)):
            continue
        worst = max(worst, abs(va - vb) / sigma[k[0]])
    return worst


def _inject(fault: str, ch: str, cols: dict, enc: EncoderSet, rng, moving: np.ndarray):
    """A faulty copy of ``cols``; the injected samples (first, last); a description."""
    n = cols["t_s"].size
    out = {k: v.copy() for k, v in cols.items()}
    col = f"{ch}_counts"
    full = np.int64(1) << np.int64(32)
    lo, hi = 200, n - 200
    if fault == "glitch":
        length = int(rng.integers(1, 6))
        a = int(rng.integers(lo, hi))
        size = round(10 ** rng.uniform(0, 6)) * int(rng.choice([-1, 1]))
        out[col][a : a + length] = np.mod(out[col][a : a + length] + size, full)
        return out, (a, a + length - 1), size
    if fault == "stuck":
        idx = np.flatnonzero(moving[lo:hi]) + lo
        a = int(rng.choice(idx))
        length = max(round(10 ** rng.uniform(math.log10(3), math.log10(300))), 2)
        b = min(a + length, n - 2)
        out[col][a + 1 : b + 1] = out[col][a]
        return out, (a, b), length
    if fault == "slip":
        a = int(rng.integers(lo, hi))
        size = round(10 ** rng.uniform(0, 5)) * int(rng.choice([-1, 1]))
        out[col][a:] = np.mod(out[col][a:] + size, full)
        return out, (a, n - 1), size
    if fault == "bit-flip":
        a = int(rng.integers(lo, hi))
        length = int(rng.integers(1, 4))
        bit = int(rng.integers(8, 32))
        out[col][a : a + length] = out[col][a : a + length] ^ (np.int64(1) << np.int64(bit))
        return out, (a, a + length - 1), bit
    if fault == "edge-slip":
        edges = [int(j) for j in np.flatnonzero(np.diff(moving.astype(np.int8)) != 0) + 1]
        j = int(rng.choice(edges))
        a = int(np.clip(j + rng.integers(-32, 33), 1, n - 2))
        size = round(10 ** rng.uniform(0, 5)) * int(rng.choice([-1, 1]))
        out[col][a:] = np.mod(out[col][a:] + size, full)
        return out, (a, n - 1), size
    if fault == "config":
        kind = int(rng.integers(0, 3))
        x = out[col].astype(np.int64)
        out[col] = (-x, 2 * x, x // 2)[kind]
        return out, (0, n - 1), kind
    if fault == "lost":
        a = int(rng.integers(lo, hi))
        length = int(rng.integers(1, 201))
        keep = np.ones(n, dtype=bool)
        keep[a : a + length] = False
        return {k: v[keep] for k, v in out.items()}, (a - 1, a), length
    raise ValueError(fault)  # pragma: no cover


def _naive_errors(an_clean, cols_faulty: dict, cols_clean: dict, enc: EncoderSet) -> dict:
    """The clean analysis' errors plus the injected change of the counters (deg),
    with nothing excluded or corrected: the fault "had it gone unflagged"."""
    from ..encoders import channel_degrees

    out = {}
    d_delta = channel_degrees(cols_faulty["d_counts"], enc.d) - channel_degrees(
        cols_clean["d_counts"], enc.d
    )
    for name, e in an_clean.errors_deg.items():
        ch = {"backlash": "a", "bearing": "c", "motor_b": "b"}[name]
        x_delta = channel_degrees(cols_faulty[f"{ch}_counts"], enc.channel(ch)) - channel_degrees(
            cols_clean[f"{ch}_counts"], enc.channel(ch)
        )
        out[name] = e + d_delta - x_delta
    return out


def _flagged(an, ch: str, span: tuple[int, int], kinds: tuple[str, ...] | None = None) -> bool:
    a, b = span
    for i in an.issues:
        names = i.channel.replace(" or ", " ").split()
        if ch not in names and i.channel != "t_s":
            continue
        if kinds is not None and i.kind not in kinds:
            continue
        if i.first_sample <= b + 2 and i.last_sample >= a - 2:
            return True
    return False


def fault_matrix(*, trials: int = 40, seed: int = 0) -> list[FaultCase]:
    """Inject every encoder fault class into the twin, per channel; one row each, plus ``clean``.

    Parameters
    ----------
    trials : int
        Trials per (fault, channel) row, and clean logs for the false-alarm row.
    seed : int
        Of the faults' sizes and places and of the twin's noise.

    Returns
    -------
    list of FaultCase
        ``clean`` first, then ``<fault> (<channel>)`` rows (``lost``: one row, all channels).
    """
    enc = _lab()
    rng = np.random.default_rng(seed)
    sigma = {e: statistic_sigma_deg(enc, e) for e in ("backlash", "bearing")}
    rows: list[FaultCase] = []
    # clean logs, each analysed once (the baseline of every faulty trial on it)
    base = []
    flagged_clean = 0
    for k in range(trials):
        cols, _ = simulate_log(enc, MechanismTwin(), seed=seed * 100_003 + k)
        an = analyze_log(cols, enc)
        flagged_clean += bool(an.issues)
        base.append((cols, an, _stats(an.errors_deg, an.valid, an.segment, an.cycles)))
    rows.append(
        FaultCase(
            "encoders",
            "clean",
            "seed-lab cycle, single drive, 0.5 count noise, a new seed per log",
            trials,
            flagged_clean / trials,
            0,
            None,
            None,
            "any issue listed on a clean log is a false alarm",
        )
    )
    how = {
        "glitch": "rate limit per channel (glitch / bit-flip, excluded); below it the "
        "error's sample-to-sample change (6 sigma)",
        "stuck": "a frozen readout that catches up (stuck, excluded); >= 0.5 s flat while "
        "D moves; short ones as glitches in the error",
        "slip": "rate limit (slip, re-referenced by a local fit); below it the window-mean "
        "step detector on the errors (6 sigma, >= 1 count of the pair)",
        "bit-flip": "rate limit: a jump of 2**bit counts (bit-flip, excluded or re-referenced)",
        "lost": "time gap (gap): the missing samples are simply absent",
        "delay": "steps of the error at the motion edges (delay, compensated: X read at "
        "t + tau; undetected below about 5 sigma_tau = 0.5 ms)",
        "edge-slip": "an edge's step off the other edges' delay signature (slip, "
        "re-referenced); beyond the rate limit the rate screen",
        "config": "plausibility against D: correlation sign, range ratio, 5 deg bound "
        "(InputError naming the channel)",
    }
    for fault in FAULTS:
        for ch in CHANNELS_TESTED if fault != "lost" else ("d",):
            detected = significant = sig_detected = 0
            worst_undet: float | None = None
            worst_det = 0.0
            for k in range(trials):
                cols, an0, st0 = base[k % len(base)]
                moving = an0.segment != 0
                if fault == "delay":
                    dly = 10 ** rng.uniform(math.log10(1e-4), math.log10(0.02))
                    ch_cfg = enc.channel(ch)
                    e_true = dataclasses.replace(
                        enc, **{ch: dataclasses.replace(ch_cfg, delay_s=ch_cfg.delay_s + dly)}
                    )
                    faulty, _ = simulate_log(e_true, MechanismTwin(), seed=seed * 100_003 + k)
                    span = (0, cols["t_s"].size - 1)
                    desc = "0.1-20 ms beyond the configured delay_s (log-uniform)"
                else:
                    faulty, span, _ = _inject(fault, ch, cols, enc, rng, moving)
                    desc = {
                        "glitch": "1-5 samples off by 1 ... 1e6 counts (log-uniform), then back",
                        "stuck": "readout frozen 3-300 samples (0.03-3 s) while moving, "
                        "then right again",
                        "slip": "persistent step of 1 ... 1e5 counts (log-uniform)",
                        "bit-flip": "bit 8-31 of the 32-bit counter flipped for 1-3 samples",
                        "lost": "1-200 consecutive samples missing",
                        "edge-slip": "persistent step of 1 ... 1e5 counts within 32 samples "
                        "of a rest/motion edge",
                        "config": "counter negated, doubled or halved (sign, counts_per_rev, "
                        "ratio)",
                    }[fault]
                if fault == "config":
                    try:
                        analyze_log(faulty, enc)
                        hit = False
                    except InputError as exc:
                        named = ("d",) if ch == "d" else (ch,)
                        msg = str(exc)
                        hit = any(f"[encoders.{c}]" in msg for c in named)
                    detected += hit
                    significant += 1  # a whole channel's scale: always beyond 5 sigma
                    sig_detected += hit
                    if not hit:
                        worst_undet = float("inf")
                    continue
                an = analyze_log(faulty, enc)
                st = _stats(an.errors_deg, an.valid, an.segment, an.cycles)
                if fault == "lost":
                    naive_eff = 0.0  # the remaining samples are right
                else:
                    naive = _naive_errors(an0, faulty, cols, enc)
                    with np.errstate(invalid="ignore"):
                        st_naive = _stats(naive, an0.valid, an0.segment, an0.cycles)
                    naive_eff = _effect_sigma(st_naive, st0, sigma)
                eff = _effect_sigma(st, st0, sigma) if fault != "lost" else 0.0
                hit = _flagged(an, ch, span)
                detected += hit
                if naive_eff > SIGNIFICANT_SIGMA:
                    significant += 1
                    sig_detected += hit
                if hit:
                    worst_det = max(worst_det, eff)
                else:
                    worst_undet = eff if worst_undet is None else max(worst_undet, eff)
            rows.append(
                FaultCase(
                    "encoders",
                    f"{fault} ({ch.upper()})" if fault != "lost" else "lost",
                    desc,
                    trials,
                    detected / trials,
                    significant,
                    sig_detected / significant if significant else None,
                    worst_undet,
                    f"{how[fault]}; worst effect of a detected trial after exclusion/"
                    f"re-referencing {worst_det:.2f} sigma",
                )
            )
    return rows
