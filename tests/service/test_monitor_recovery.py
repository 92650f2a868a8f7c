"""Checkpoints and recovery: the pipeline's state stored every checkpoint_s, the batches
after it re-read from the store and fed again after a restart (docs/monitor.md, "Store")."""

from __future__ import annotations

import asyncio
import json

import numpy as np
import pytest

from antenna_metrology.config import load_example
from antenna_metrology.pipeline.chains import Pipeline
from antenna_metrology.pipeline.twin_source import TwinSource
from antenna_metrology.service.monitor import INPUT_STREAMS, RECOVERY_KEY, Monitor
from antenna_metrology.service.store import Store

T0 = 1_765_000_000.0


@pytest.fixture(scope="module")
def cfg():
    return load_example("telescope-110m")


def _merged(arrival):
    return {k: v for k, v in arrival.readings.items() if len(v["seq"])}


def _state_doc(pipe):
    doc = json.loads(pipe.state()["pipeline"])
    # the encoder stream's block being filled is not in the state (EncoderStream's own
    # rule; its samples after next_sample are dropped at a restart): compared apart
    doc["encoders"].pop("stream")
    return doc


def test_recovery_feeds_the_logged_batches_and_gives_the_uninterrupted_state(cfg, tmp_path):
    now = [T0]
    pipe = Pipeline.from_config(cfg, checkpoint_s=1e9)  # only the first batch checkpoints
    twin = TwinSource.from_config(
        cfg, clock=lambda: now[0], pipeline=pipe, elevation_limits_deg=(85.0, 90.0)
    )
    asyncio.run(twin.start())
    store = Store(tmp_path / "m.db", {**INPUT_STREAMS, **pipe.output_streams})
    mon = Monitor(pipe, [twin], store)
    assert mon.checkpoint_s == 1e9
    for _ in range(60):  # 1.2 s of data, 60 transactions: one checkpoint, 59 logged
        now[0] += 0.02
        a = twin.drain_batch()
        mon._process(_merged(a), None, twin.state())
    rec = store.state()[RECOVERY_KEY]
    assert len(rec["batches"]) == 59 and mon.checkpoints == 1
    # the stored pipeline state is the first batch's, far behind the live one
    stored_t = json.loads(store.state()["pipeline"])["t_data"]
    assert stored_t < json.loads(pipe.state()["pipeline"])["t_data"] - 1.0
    # "kill -9" here: a new pipeline from the store, recovered by a new monitor
    pipe2 = Pipeline.from_config(cfg, state=store.state(), checkpoint_s=1e9)
    mon2 = Monitor(pipe2, [], store)
    assert mon2.recover() == 59
    assert mon2.recover() == 0  # once
    assert _state_doc(pipe2) == _state_doc(pipe)
    assert store.state()[RECOVERY_KEY]["batches"] == []  # recovered: a checkpoint
    assert json.loads(store.state()["pipeline"])["t_data"] == pytest.approx(
        json.loads(pipe.state()["pipeline"])["t_data"], abs=0
    )
    # and both go on giving the same outputs, row for row
    compared, streams = 0, set()
    for _ in range(30):
        now[0] += 0.02
        a = twin.drain_batch()  # asks pipe for the command in force, as live
        m = _merged(a)
        s1 = pipe.step(m, truth=None)
        s2 = pipe2.step_stored(m)  # asks pipe2 the same way
        assert s1.outputs.keys() == s2.outputs.keys()
        for k, cols in s1.outputs.items():
            streams.add(k)
            for c, v in cols.items():
                w = s2.outputs[k][c]
                if v.dtype.kind == "f":
                    np.testing.assert_array_equal(v, w, err_msg=f"{k}.{c}")
                else:
                    assert v.tolist() == w.tolist(), f"{k}.{c}"
                compared += v.size
    # every output stream (the twin's truth is not fed here), 546+ values over the 0.6 s
    assert streams == {
        "psd_poses",
        "platform_poses",
        "subreflector_poses",
        "struts",
        "elevation",
        "strain_windows",
    }
    assert compared > 300


def _wl(start, n):
    t = T0 + np.arange(start, start + n) * 1e-3
    return {
        "wavelengths": {
            "source": np.full(n, "daq", dtype=object),
            "seq": np.arange(start, start + n),
            "arrived_s": t,
            "t_s": t,
            "sensor": np.full(n, "L1", dtype=object),
            "wavelength_nm": np.full(n, 1550.0),
        }
    }


def test_state_lags_between_checkpoints_and_recovery_catches_up(tmp_path, counting_pipeline):
    store = Store(tmp_path / "m.db", INPUT_STREAMS)
    mon = Monitor(counting_pipeline({}, checkpoint_s=0.05), [], store)
    mon.recover()  # a fresh store: a checkpoint of nothing
    for k in range(20):
        mon._process(_wl(10 * k, 10), None, {})
    mon._ck_wall = float("inf")  # no checkpoint due by time for the next ones
    for k in range(20, 25):
        mon._process(_wl(10 * k, 10), None, {})
    stored = store.state()["counting"]["seen"]
    logged = len(store.state()[RECOVERY_KEY]["batches"])
    assert store.count("wavelengths") == 250
    assert stored < 250 and logged >= 5
    mon2 = Monitor(counting_pipeline(store.state(), checkpoint_s=0.05), [], store)
    assert mon2.recover() == logged
    assert mon2.pipeline.seen == 250 and store.state()["counting"]["seen"] == 250
    assert [e["kind"] for e in store.events()][-1] == "recovered"


def test_a_heavy_step_leaves_its_checkpoint_to_a_lighter_batch(tmp_path, counting_pipeline):
    import time

    class Slow(counting_pipeline):
        delay_s = 0.0

        def step(self, readings, *, truth, now_s):
            time.sleep(self.delay_s)  # a step longer than half the 20 ms batch period
            return super().step(readings, truth=truth, now_s=now_s)

    store = Store(tmp_path / "m.db", INPUT_STREAMS)
    pipe = Slow({}, checkpoint_s=0.2)
    mon = Monitor(pipe, [], store, batch_s=0.02)
    mon.recover()
    mon._process(_wl(0, 10), None, {})  # the first batch checkpoints
    first = mon.checkpoints
    mon._ck_wall = time.time() - 0.25  # one is due
    pipe.delay_s = 0.015
    mon._process(_wl(10, 10), None, {})
    assert mon.checkpoints == first  # deferred: the step took 15 ms of 20
    pipe.delay_s = 0.0
    mon._process(_wl(20, 10), None, {})
    assert mon.checkpoints == first + 1  # the next, light batch takes it
    assert store.state()["counting"]["seen"] == 30
    mon._ck_wall = time.time() - 0.65  # past three periods: a heavy batch checkpoints too
    pipe.delay_s = 0.015
    mon._process(_wl(30, 10), None, {})
    assert mon.checkpoints == first + 2


def _cat(parts):
    from antenna_metrology.pipeline.sources import concat_columns

    return concat_columns(parts) if parts else None


def test_big_batches_give_the_outputs_of_live_20_ms_batches(cfg):
    """A replay's batches (here 1 s, 50 live batches each) give the same rows as the live
    20 ms batches, in every output stream (corrections disabled: with them on, the
    command in force is the twin's, which a replay does not have)."""
    now = [T0]
    live = Pipeline.from_config(cfg, enabled=False)
    twin = TwinSource.from_config(
        cfg, clock=lambda: now[0], pipeline=live, elevation_limits_deg=(85.0, 90.0)
    )
    asyncio.run(twin.start())
    got_live: dict[str, list] = {}
    batches = []
    for _ in range(150):  # 3 s
        now[0] += 0.02
        m = _merged(twin.drain_batch())
        batches.append(m)
        for k, cols in live.step(m, truth=None).outputs.items():
            got_live.setdefault(k, []).append(cols)
    replay = Pipeline.from_config(cfg, enabled=False)
    got_big: dict[str, list] = {}
    for i in range(0, len(batches), 50):
        chunk = batches[i : i + 50]
        m = {s: _cat([b[s] for b in chunk if s in b]) for s in {k for b in chunk for k in b}}
        for k, cols in replay.step(m, truth=None).outputs.items():
            got_big.setdefault(k, []).append(cols)
    # every output stream but the twin's truth (not fed: a replay has none)
    assert set(got_live) == set(got_big) == set(live.output_streams) - {"twin_truth"}
    for k in got_live:
        a, b = _cat(got_live[k]), _cat(got_big[k])
        n = min(len(a["t_s"]), len(b["t_s"]))  # the last big batch may hold a row back
        assert n >= len(a["t_s"]) - 3 and n > 10, k
        for c in a:
            x, y = a[c][:n], b[c][:n]
            if (k, c) == ("strain_windows", "strain"):
                # a window's mean strain summed over other chunkings of its 100 samples:
                # equal to the summation order's round-off (observed 2e-15 relative)
                np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-20, err_msg=f"{k}.{c}")
            elif x.dtype.kind == "f":
                np.testing.assert_array_equal(x, y, err_msg=f"{k}.{c}")
            else:
                assert x.tolist() == y.tolist(), f"{k}.{c}"


class _Silent:
    """A source that never has anything (an idle TCP listener)."""

    finished = False

    async def start(self):
        return None

    def drain_batch(self):
        from antenna_metrology.pipeline.sources import Arrival

        return Arrival({}, token=None)

    def confirm(self, arrival, ok, why=""):
        pass

    async def close(self):
        return None


def test_an_idle_monitor_keeps_publishing_its_snapshot(tmp_path, counting_pipeline):
    """No input at all: the snapshot is republished once a second (new t_s, ``idle``),
    so TANGO and HTTP readers tell an idle monitor from a dead one."""
    import asyncio
    import time

    store = Store(tmp_path / "m.db", INPUT_STREAMS)
    mon = Monitor(counting_pipeline({}, checkpoint_s=0.05), [_Silent()], store, duration_s=2.6)
    t0 = time.time()
    asyncio.run(mon.run())
    snap = store.snapshot()
    assert snap is not None and snap["idle"] is True
    assert snap["t_s"] > t0 + 1.5  # republished during the run, not only at its start
    assert snap["health"]["batches"] == 0


@pytest.mark.parametrize("cut", [600, 1150])
def test_a_restart_resumes_the_encoder_block_and_the_correction_fit(cfg, tmp_path, cut):
    # the correction's accumulators (state entry pipeline_encoders, stored when a block
    # changed them) and the block being filled (re-read from the store at recovery:
    # the last n encoder rows before the checkpoint) are resumed, so a restart gives
    # the elevation rows of the uninterrupted run bit for bit, the correction refit
    # from every block; without either it does not (the test can fail)
    from antenna_metrology.pipeline.chains import ENCODER_STATE_KEY

    enc_only = cfg.model_copy(update={"fbg": None, "psd": None, "hexapod": None})
    now = [T0]
    twin = TwinSource.from_config(
        enc_only, clock=lambda: now[0], elevation_limits_deg=(60.0, 90.0), speed_deg_s=3.0,
        pause_s=1.0,
    )  # fmt: skip
    asyncio.run(twin.start())
    drains = []
    for _ in range(round(27.0 / 0.02)):
        now[0] += 0.02
        drains.append(_merged(twin.drain_batch()))
    kw = {"encoder_block_s": 5.0, "correction_min_span_deg": 25.0, "checkpoint_s": 1e9}

    def rows(steps):
        el = [s.outputs["elevation"] for s in steps if "elevation" in s.outputs]
        return {c: np.concatenate([r[c] for r in el]) for c in el[0]}

    pipe = Pipeline.from_config(enc_only, **kw)
    store = Store(tmp_path / "m.db", {**INPUT_STREAMS, **pipe.output_streams})
    mon = Monitor(pipe, [], store)
    # a checkpoint at 12 s of data (blocks committed, one filling), or at 23 s (the
    # correction fitted since 22 s: its refits have closed the accumulators' open runs)
    kill = cut + 100
    for k in range(kill):
        if k == cut:
            mon._ck_due = True
        mon._process(drains[k], None, {})
    assert mon.checkpoints == 2
    stored = store.state()
    doc = json.loads(stored["pipeline"])["encoders"]
    assert doc["buffer"]["n"] > 1000  # the block being filled: in the store, not the state
    assert len(json.loads(stored[ENCODER_STATE_KEY])) == 3  # one per harmonic count tried
    later = [pipe.step(d, truth=None) for d in drains[kill:]]
    want = rows(later)
    assert (want["status"] == "ok").any()  # the correction fitted after the restart

    # the store as the kill left it, for the counter-checks below (a recovery writes)
    import sqlite3

    with sqlite3.connect(tmp_path / "m.db") as src, sqlite3.connect(tmp_path / "k.db") as dst:
        src.backup(dst)
    # the restart: from the store, recovered (the 99 logged batches fed again)
    pipe2 = Pipeline.from_config(enc_only, state=stored, **kw)
    assert pipe2.stored_inputs_needed()["encoders"]["n"] == doc["buffer"]["n"]
    assert Monitor(pipe2, [], store).recover() == kill - cut - 1
    got = rows([pipe2.step(d, truth=None) for d in drains[kill:]])
    for c in want:
        np.testing.assert_array_equal(got[c], want[c], err_msg=c)
    # and the accumulators themselves (the TPOINT blocks do not show in the rows)
    pipe._enc_drain(), pipe2._enc_drain()
    assert [a.state() for a in pipe2._accs] == [a.state() for a in pipe._accs]

    # without the accumulators, or without the block's rows, the rows differ
    for drop in ("accumulators", "block") if cut == 600 else ():
        st = dict(stored)
        if drop == "accumulators":
            del st[ENCODER_STATE_KEY]  # refit from the blocks after the restart only
        pipe3 = Pipeline.from_config(enc_only, state=st, **kw)
        if drop == "accumulators":  # the block re-read, as above
            killed = Store(tmp_path / "k.db", {**INPUT_STREAMS, **pipe.output_streams})
            assert Monitor(pipe3, [], killed).recover() == kill - cut - 1
            assert pipe3.stored_inputs_needed() == {}  # given back
        else:  # the logged batches fed without re-reading the block: it is lost
            for d in drains[cut + 1 : kill]:
                pipe3.step_stored(d)
        bad = rows([pipe3.step(d, truth=None) for d in drains[kill:]])
        assert not np.array_equal(bad["correction_deg"], want["correction_deg"], equal_nan=True)


class _SlowStart:
    """A pipeline whose warm-up takes 0.6 s (numba compiling after an install) and
    that derives nothing."""

    output_streams: dict = {}  # noqa: RUF012

    def warm_up(self):
        import time

        time.sleep(0.6)

    def step(self, readings, *, truth, now_s):
        from antenna_metrology.pipeline.base import Step

        return Step()

    def state(self):
        return {}


class _Clocked(_Silent):
    """An idle source that notes when it is drained."""

    def __init__(self):
        self.drained_at = []

    def drain_batch(self):
        import time

        self.drained_at.append(time.monotonic())
        return super().drain_batch()


def test_the_duration_counts_from_the_first_drain_and_the_collector_is_left_as_found(tmp_path):
    # a cold numba cache made the kernels compile inside --duration (a 20 s run held 11 s
    # of data); and the start-up's objects are frozen out of the cyclic collector for
    # the run only (a process running the monitor again collects them)
    import gc

    src = _Clocked()
    store = Store(tmp_path / "d.db", INPUT_STREAMS)
    frozen = gc.get_freeze_count()
    asyncio.run(Monitor(_SlowStart(), [src], store, duration_s=0.5).run())
    span = src.drained_at[-1] - src.drained_at[0]
    assert 0.45 <= span <= 1.0  # the 0.5 s of drains, not 0.5 s less the 0.6 s warm-up
    assert gc.get_freeze_count() == frozen == 0


class _Feeding(_Silent):
    """A source of ten wavelength rows per drain, for ``n`` drains, then finished."""

    def __init__(self, n):
        self.n, self.k, self.confirmed = n, 0, []

    def drain_batch(self):
        import time

        from antenna_metrology.pipeline.sources import Arrival

        if self.k >= self.n:
            self.finished = True
            return Arrival({}, token=None)
        cols = _wl(10 * self.k, 10)["wavelengths"]
        cols["arrived_s"] = np.full(10, time.time())
        self.k += 1
        return Arrival({"wavelengths": cols}, token=self.k)

    def confirm(self, arrival, ok, why=""):
        self.confirmed.append(arrival.token)


def test_a_checkpoint_follows_the_publication_of_its_batch(tmp_path, counting_pipeline):
    """The state is serialised after the batch that made the checkpoint due is stored,
    acknowledged and counted in the latency, never before (its 5-15 ms were in every
    checkpoint batch's latency), and before the next batch's step."""
    order = []

    class Noting(counting_pipeline):
        def step(self, readings, *, truth, now_s):
            order.append("step")
            return super().step(readings, truth=truth, now_s=now_s)

        def state(self):
            order.append("state")
            return super().state()

    src = _Feeding(6)
    store = Store(tmp_path / "m.db", INPUT_STREAMS)
    mon = Monitor(Noting({}, checkpoint_s=1000.0), [src], store, batch_s=0.01)
    add = mon.latency.add

    def noted(lat):
        order.append("published")
        add(lat)

    mon.latency.add = noted
    orig = src.confirm
    src.confirm = lambda a, ok, why="": (order.append("ack"), orig(a, ok, why))
    orig_recover = mon.recover

    def recover():
        n = orig_recover()
        mon._ck_due = True  # a command came: the next batch checkpoints
        return n

    mon.recover = recover
    asyncio.run(mon.run())
    assert src.confirmed[:6] == [1, 2, 3, 4, 5, 6]
    assert order[0] == "state"  # the recovery's checkpoint
    batches = order[1:]
    # the first batch's checkpoint (due) comes after its ack and publication, before the
    # next step; the stop's comes after the last batch, whose drain was empty
    assert batches[:5] == ["step", "ack", "published", "state", "step"]
    assert batches.count("state") == 2 and batches.count("step") == 6
    assert batches[-1] == "state" and batches[-2] == "ack"
    assert store.state()["counting"]["seen"] == 60
    assert RECOVERY_KEY in store.state() and store.state()[RECOVERY_KEY]["batches"] == []


def test_a_crash_between_a_batch_and_its_checkpoint_loses_nothing(tmp_path, counting_pipeline):
    """The batch is in the replay log before its checkpoint is written: a crash between
    the two transactions is recovered from the previous checkpoint and the log."""
    store = Store(tmp_path / "m.db", INPUT_STREAMS)
    mon = Monitor(counting_pipeline({}, checkpoint_s=1000.0), [], store)
    mon.recover()
    mon._ck_due = True
    mon._process(_wl(0, 10), None, {})  # a batch and its checkpoint
    assert store.state()["counting"]["seen"] == 10
    mon._ck_due = True
    _, due = mon._publish(_wl(10, 10), None, {})
    assert due  # ... and the process dies here, before mon._checkpoint()
    assert store.state()["counting"]["seen"] == 10  # the checkpoint's, one batch behind
    assert len(store.state()[RECOVERY_KEY]["batches"]) == 1
    again = Monitor(counting_pipeline(store.state(), checkpoint_s=1000.0), [], store)
    assert again.recover() == 1
    assert again.pipeline.seen == 20 and store.state()["counting"]["seen"] == 20
