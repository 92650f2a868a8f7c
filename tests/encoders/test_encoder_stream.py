"""EncoderStream (issue 12): bounded memory, the result of a whole-log analyze_log.

The stream is cut into blocks in the middle of pauses, with context and the
carried counts, reference and steps; the blocks depend on the data only, so any
chunk size gives the same result. ``block_s=30`` makes the 3-cycle 100 Hz log
(51 706 samples, 517 s) six blocks, so the identity is tested across block
boundaries, not only within one.
"""

from __future__ import annotations

import dataclasses
import json
import re

import numpy as np
import pytest

import antenna_metrology as am
from antenna_metrology import encoders as E
from antenna_metrology.errors import InputError

ERRS = ("backlash", "bearing", "motor_b")
#: float tolerance of the statistics: the stream sums per segment and combines
#: (Chan et al.), numpy sums pairwise over the whole selection; observed 1.4e-17 deg
ROUND_DEG = 1e-12


@pytest.fixture(scope="module")
def enc():
    return E.EncoderSet.from_config(am.load_example("seed-elevation-lab").encoders)


@pytest.fixture(scope="module")
def cols(enc):
    return E.simulate_log(enc, E.MechanismTwin(drive="dual"), cycles=3, seed=2)[0]


@pytest.fixture(scope="module")
def faulty(cols):
    bad = {k: v.copy() for k, v in cols.items()}
    bad["a_counts"][10_000:] += 3000  # slip beyond the rate limit, in the first down
    bad["c_counts"][20_000:20_003] += 5000  # glitch
    bad["d_counts"][30_000:] += 25  # slip of D below the rate limit
    bad["a_counts"][38_000:38_080] = bad["a_counts"][38_000]  # stuck
    return bad


def _stream(enc, cols, chunk, **kw):
    kw.setdefault("block_s", 30.0)
    kw.setdefault("max_block_s", 240.0)
    p = E.EncoderStream(enc, **kw)
    n = cols["t_s"].size
    committed = 0
    for a in range(0, n, chunk):
        committed += p.process({k: v[a : a + chunk] for k, v in cols.items()}).samples
    committed += p.finish().samples
    assert committed == n
    return p


def _key(i):
    return (i["first_sample"], i["kind"], i["channel"])


def assert_same(got: dict, want: dict, tol: float = ROUND_DEG) -> None:
    """The stream's document against analyze_log's: statistics within ``tol``,
    every count, segment, issue (sorted: the stream lists them by sample), note
    and the reference exactly."""
    assert set(got) == set(want)
    for k in want:
        if k in ERRS:
            assert set(got[k]) == set(want[k])
            for kind, w in want[k].items():
                g = got[k][kind]
                pairs = zip(g, w, strict=True) if isinstance(w, list) else [(g, w)]
                for gs, ws in pairs:
                    assert gs["samples"] == ws["samples"], (k, kind)
                    for f in ("mean_deg", "std_deg", "max_deg", "peak_deg"):
                        if ws[f] is None:
                            assert gs[f] is None
                        else:
                            assert gs[f] == pytest.approx(ws[f], abs=tol), (k, kind, f)
        elif k == "issues":
            assert sorted(got[k], key=_key) == sorted(want[k], key=_key)
        else:
            assert got[k] == want[k], k


@pytest.mark.parametrize("chunk", [1, 7, 8650, 60_000])
def test_stream_equals_whole_log_for_any_chunk(enc, cols, chunk):
    # 1, a prime, 8650 (cuts the first pitch-up segment, 101-8599, and the top pause),
    # larger than the log (51 706 samples)
    want = E.analyze_log(cols, enc).as_dict()
    p = _stream(enc, cols, chunk)
    assert_same(p.summary().as_dict(), want)


@pytest.mark.parametrize("chunk", [1, 13, 8650, 60_000])
def test_stream_equals_whole_log_with_faults(enc, faulty, chunk):
    want = E.analyze_log(faulty, enc).as_dict()
    kinds = sorted((i["kind"], i["channel"], i["first_sample"]) for i in want["issues"])
    assert kinds == [("glitch", "c", 20000), ("slip", "a", 10000), ("slip", "d", 30000),
                     ("stuck", "a", 38000)]  # fmt: skip
    assert_same(_stream(enc, faulty, chunk).summary().as_dict(), want)


def test_one_block_is_analyze_log_exactly(enc, cols):
    # a log shorter than a block (default 600 s) is one analyze_log call
    want = E.analyze_log(cols, enc).as_dict()
    got = E.EncoderStream(enc)
    for a in range(0, cols["t_s"].size, 4999):
        got.process({k: v[a : a + 4999] for k, v in cols.items()})
    got.finish()
    assert_same(got.summary().as_dict(), want, tol=0.0 + 1e-15)
    # analyze_stream is the same processor
    st = E.analyze_stream(E.chunk_columns(cols, 3001), enc, block_s=30.0, max_block_s=240.0)
    assert_same(st.as_dict(), want)


def test_state_resume_equals_one_processor(enc, faulty):
    n = faulty["t_s"].size
    one = _stream(enc, faulty, 997).summary().as_dict()
    p = E.EncoderStream(enc, block_s=30.0, max_block_s=240.0)
    for a in range(0, n // 2, 997):
        p.process({k: v[a : min(a + 997, n // 2)] for k, v in faulty.items()})
    st = json.loads(json.dumps(p.state(), allow_nan=False))  # JSON-serialisable
    assert 0 < st["next_sample"] < n // 2
    assert len(json.dumps(st)) < 20_000  # small: no samples in it
    q = E.EncoderStream(enc, block_s=30.0, max_block_s=240.0, state=st)
    for a in range(st["next_sample"], n, 1231):
        q.process({k: v[a : a + 1231] for k, v in faulty.items()})
    q.finish()
    assert q.summary().as_dict() == one
    # a state from another sampling rate is refused
    enc2 = dataclasses.replace(enc, sample_rate_hz=1000.0)
    with pytest.raises(InputError, match="1000 Hz"):
        E.EncoderStream(enc2, state=st)


def test_from_config_and_bad_chunks(enc, cols):
    p = E.EncoderStream.from_config(am.load_example("seed-elevation-lab").encoders)
    assert p.encoders == enc
    p.process({k: v[:100] for k, v in cols.items()})
    with pytest.raises(InputError, match="columns"):
        p.process({"t_s": cols["t_s"][100:200], "d_counts": cols["d_counts"][100:200]})
    with pytest.raises(InputError, match="t_s"):
        p.process({"d_counts": cols["d_counts"][100:200]})
    short = E.EncoderStream(enc)
    short.process({k: v[:10] for k, v in cols.items()})
    with pytest.raises(InputError, match="at least 21 samples"):
        short.finish()


def test_delay_per_block_within_its_standard_error(enc):
    # a delay is fitted to the motion edges: over the whole log by analyze_log, per
    # block by the stream (4 edges instead of 12), so the compensation differs by
    # (tau_block - tau_log) v. Bound: 5 sigma of a block's tau (sqrt(12 / 4) times the
    # log's sigma_tau) at the top speed, 1 deg/s; observed 3.3e-5 deg in the means,
    # 1.1e-4 deg in the maxima against a bound of 4.4e-4 deg
    late = dataclasses.replace(enc, a=dataclasses.replace(enc.a, delay_s=enc.a.delay_s + 0.005))
    log = E.simulate_log(late, E.MechanismTwin(), cycles=3, seed=4)[0]
    whole = E.analyze_log(log, enc)
    want = whole.as_dict()
    got = _stream(enc, log, 5000).summary().as_dict()
    assert [i["kind"] for i in got["issues"]] == ["delay"] == [i["kind"] for i in want["issues"]]
    note = next(n for n in whole.notes if "lags D" in n)
    s_tau = float(re.search(r"\+- ([0-9.]+) ms", note).group(1)) * 1e-3
    bound = 5.0 * np.sqrt(3.0) * s_tau * 1.0
    for kind in ("up", "down", "cycle"):
        g, w = got["backlash"][kind], want["backlash"][kind]
        assert g["samples"] == w["samples"]
        assert abs(g["mean_deg"] - w["mean_deg"]) < bound
        assert abs(g["max_deg"] - w["max_deg"]) < bound
    # the bearing (D - C) has no delay: the same to rounding
    for kind in ("up", "down", "cycle"):
        assert got["bearing"][kind]["mean_deg"] == pytest.approx(
            want["bearing"][kind]["mean_deg"], abs=ROUND_DEG
        )


def test_per_cycle_statistics_are_the_masked_ones(enc, cols):
    # Analysis.statistics() now slices each cycle (O(n) over all cycles); the values
    # are those of the full-length mask it used before, exactly
    an = E.analyze_log(cols, enc)
    st = an.statistics()["backlash"]
    e = an.errors_deg["backlash"]
    ok = an.valid & np.isfinite(e)
    assert len(st.cycles) == 3
    for (a, b), got in zip(an.cycles, st.cycles, strict=True):
        sel = ok.copy()
        sel[:a] = False
        sel[b + 1 :] = False
        assert got == E.ErrorStatistics.of(e[sel])


def test_correction_state_taken_as_it_grows_equals_one_taken_at_the_end():
    """The accumulator's TPOINT blocks are encoded once each (cached between states):
    states taken after every addition, and through a JSON round trip, are the states
    of an accumulator that never gave one."""
    from antenna_metrology.encoders.correction import CorrectionAccumulator

    rng = np.random.default_rng(5)
    parts = []
    for k in range(6):  # alternate pitch-up and pitch-down runs, each ending the last
        el = np.linspace(20, 80, 400) if k % 2 == 0 else np.linspace(80, 20, 400)
        parts.append((el, 1e-3 * np.sin(np.radians(el)) + 1e-5 * rng.normal(size=400),
                      np.full(400, 1 if k % 2 == 0 else -1)))  # fmt: skip
    often = CorrectionAccumulator("el", 2)
    once = CorrectionAccumulator("el", 2)
    states = []
    for el, e, seg in parts:
        often.add(el, e, seg)
        once.add(el, e, seg)
        states.append(json.dumps(often.state()))
        if len(states) == 3:  # resumed from its JSON half-way, as after a restart
            often = CorrectionAccumulator.from_state(json.loads(states[-1]))
    assert json.loads(states[-1])["blocks"], "runs ended: blocks to encode"
    assert json.loads(states[-1]) == json.loads(json.dumps(once.state()))
    assert len(json.loads(states[-1])["blocks"]) > len(json.loads(states[1])["blocks"])
