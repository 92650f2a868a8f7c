"""The live store: one transaction per batch, NaN as NULL, sequence lookups, roll-over."""

from __future__ import annotations

import datetime as dt
import sqlite3

import numpy as np
import pytest

from antenna_metrology.io.archive import query_archive
from antenna_metrology.service.monitor import INPUT_STREAMS
from antenna_metrology.service.store import Store, StoreError

T0 = dt.datetime(2026, 12, 12, 21, 59, 58, tzinfo=dt.UTC).timestamp()


class _Nothing:
    """A pipeline that derives nothing (the monitor's roll-over alone)."""

    output_streams: dict = {}  # noqa: RUF012

    def step(self, readings, *, truth, now_s):
        from antenna_metrology.pipeline.base import Step

        return Step()

    def state(self):
        return {}


def _wl(n, start=0, source="daq"):
    t = T0 + np.arange(start, start + n) * 0.5
    return {
        "source": np.full(n, source, dtype=object),
        "seq": np.arange(start, start + n),
        "arrived_s": t + 0.01,
        "t_s": t,
        "sensor": np.array(["L1"] * n, dtype=object),
        "wavelength_nm": np.where(np.arange(n) == 1, np.nan, 1550.0 + np.arange(n)),
    }


def test_append_read_back_with_nan_and_state(tmp_path):
    s = Store(tmp_path / "m.db", INPUT_STREAMS)
    assert s._con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    s.append(
        {"wavelengths": _wl(4)}, state={"fbg": {"ref": [1.5]}}, events=[(T0, "fault", "x", {})]
    )
    got = s.read("wavelengths", meta=True)
    assert list(got["seq"]) == [0, 1, 2, 3]
    assert np.isnan(got["wavelength_nm"][1]) and got["wavelength_nm"][2] == 1552.0
    assert s.state() == {"fbg": {"ref": [1.5]}}
    assert s.events()[0]["kind"] == "fault"
    assert s.find("wavelengths", "daq", 2)["wavelength_nm"] == 1552.0
    assert s.find("wavelengths", "daq", 9) is None
    assert s.last_seq() == {("wavelengths", "daq"): 3}
    assert s.integrity_check() == "ok"


def test_a_failed_batch_writes_nothing(tmp_path):
    s = Store(tmp_path / "m.db", INPUT_STREAMS)
    s.append({"wavelengths": _wl(2)})
    with pytest.raises(sqlite3.IntegrityError):  # seq 1 again: the whole batch is rolled back
        s.append({"wavelengths": _wl(3, start=1)}, state={"x": 1})
    assert s.count("wavelengths") == 2 and s.state() == {}
    with pytest.raises(StoreError, match="missing columns"):
        s.append({"wavelengths": {"seq": np.arange(1)}})
    with pytest.raises(StoreError, match="unknown stream"):
        s.append({"poses": _wl(1)})


def test_optional_columns_not_filled_read_back_absent(tmp_path):
    s = Store(tmp_path / "m.db", INPUT_STREAMS)
    n = 3
    s.append(
        {
            "encoders": {
                "source": np.full(n, "twin", dtype=object),
                "seq": np.arange(n),
                "arrived_s": np.full(n, T0),
                "t_s": T0 + np.arange(n) * 1e-3,
                "d_counts": np.array([1, 2, 2**62]),
            }
        }
    )
    got = s.read("encoders")
    assert set(got) == {"t_s", "d_counts"} and got["d_counts"][2] == 2**62


def test_not_a_store(tmp_path):
    p = tmp_path / "x.db"
    p.write_bytes(b"this is not sqlite" * 100)
    with pytest.raises(StoreError, match="not a usable store"):
        Store(p, INPUT_STREAMS)
    with pytest.raises(StoreError, match="no such store"):
        Store(tmp_path / "none.db", INPUT_STREAMS, readonly=True)


def test_roll_over_moves_past_hours_once_even_when_repeated(tmp_path):
    s = Store(tmp_path / "m.db", INPUT_STREAMS)
    s.append({"wavelengths": _wl(10)})  # 21:59:58 .. 22:00:02.5
    boundary = dt.datetime(2026, 12, 12, 22, tzinfo=dt.UTC).timestamp()
    arch = tmp_path / "archive"

    class Killed(BaseException):  # a kill is not an error the roll-over handles
        pass

    real = s._con

    class DiesBeforeDelete:  # a roll-over killed between writing its files and deleting
        def execute(self, sql, *a):
            if sql.startswith("DELETE"):
                raise Killed
            return real.execute(sql, *a)

        def __getattr__(self, name):
            return getattr(real, name)

    s._con = DiesBeforeDelete()
    with pytest.raises(Killed):
        s.roll_over(arch, before_s=boundary)
    s._con = real
    assert s.count("wavelengths") == 10  # nothing deleted
    moved = s.roll_over(arch, before_s=boundary)  # writes the same file names again
    assert moved == {"wavelengths": 4}
    files = sorted(arch.rglob("*.parquet"))
    assert len(files) == 1 and "hour=21" in str(files[0])
    assert s.count("wavelengths") == 6
    assert s.find("wavelengths", "daq", 0) == {"rolled": True}
    assert s.last_seq()[("wavelengths", "daq")] == 9
    q = query_archive(arch, "wavelengths")
    assert len(q) == 4 and np.isnan(q.columns["wavelength_nm"][1])
    assert s.roll_over(arch, before_s=boundary) == {}


def test_roll_over_in_chunks_and_by_the_monitor_at_start(tmp_path):
    import asyncio

    from antenna_metrology.service.monitor import Monitor

    s = Store(tmp_path / "m.db", INPUT_STREAMS)
    s.append({"wavelengths": _wl(10)})  # 4 rows before 22:00, 6 after (all in the past now)
    s.close()
    store = Store(tmp_path / "m.db", INPUT_STREAMS)
    arch = tmp_path / "archive"
    mon = Monitor(_Nothing(), [], store, duration_s=0.05, archive=arch)
    summary = asyncio.run(mon.run())
    # every past hour rolled at start (the run's hour is the present one)
    assert summary.archived == {"wavelengths": 10}
    assert store.count("wavelengths") == 0
    assert len(query_archive(arch, "wavelengths")) == 10
    s2 = Store(tmp_path / "n.db", INPUT_STREAMS)
    s2.append({"wavelengths": _wl(10)})
    boundary = dt.datetime(2026, 12, 12, 22, tzinfo=dt.UTC).timestamp()
    assert s2.roll_over(tmp_path / "a2", before_s=boundary, chunk_rows=3) == {"wavelengths": 4}
    assert len(sorted((tmp_path / "a2").rglob("*.parquet"))) == 2  # 3 + 1 rows
    assert len(query_archive(tmp_path / "a2", "wavelengths")) == 4


def test_a_file_that_is_not_a_store_is_refused_at_open(tmp_path):
    (tmp_path / "c.toml").write_text("x = 1\n")
    with pytest.raises(StoreError, match="not a usable store"):
        Store(tmp_path / "c.toml", {}, readonly=True)


def test_a_shorter_roll_over_period_rolls_finished_minutes_into_hourly_partitions(tmp_path):
    import asyncio
    import time

    from antenna_metrology.errors import InputError
    from antenna_metrology.service.monitor import Monitor

    now = time.time()
    rows = _wl(6)
    # two rows older than any 60 s boundary to come, two far ahead of it: robust to a
    # minute changing while the test runs
    rows["t_s"] = np.array([now - 150, now - 130, now - 125, now - 61, now + 100, now + 200])
    s = Store(tmp_path / "m.db", INPUT_STREAMS)
    s.append({"wavelengths": rows})
    with pytest.raises(InputError, match="divisor of 3600"):
        Monitor(_Nothing(), [], s, archive=tmp_path / "a", rollover_every_s=700)
    mon = Monitor(_Nothing(), [], s, duration_s=0.05, archive=tmp_path / "a", rollover_every_s=60)
    summary = asyncio.run(mon.run())
    assert summary.archived == {"wavelengths": 4}
    assert s.count("wavelengths") == 2
    got = query_archive(tmp_path / "a", "wavelengths")
    assert sorted(got.columns["t_s"].tolist()) == sorted(rows["t_s"][:4].tolist())
    hours = {f.parent.name for f in (tmp_path / "a").rglob("*.parquet")}
    want = {f"hour={dt.datetime.fromtimestamp(t, dt.UTC):%H}" for t in rows["t_s"][:4]}
    assert hours == want  # the partitions stay hourly
    again = Monitor(_Nothing(), [], s, duration_s=0.05, archive=tmp_path / "a", rollover_every_s=60)
    assert asyncio.run(again.run()).archived == {}
    assert again._roller is None  # nothing older than the boundary: no process started


def test_a_roll_over_killed_between_delete_slices_is_finished_without_a_second_file(tmp_path):
    s = Store(tmp_path / "m.db", INPUT_STREAMS)
    s.append({"wavelengths": _wl(40)})  # 21:59:58 .. 22:00:17.5: 4 rows before 22:00
    rows = _wl(40)
    boundary = T0 + 40.0  # all 40 rows before it
    arch = tmp_path / "archive"

    class Killed(BaseException):
        pass

    real = s._con
    calls = [0]

    class DiesAtTheThirdSlice:
        def execute(self, sql, *a):
            if sql.startswith('DELETE FROM "wavelengths"'):
                calls[0] += 1
                if calls[0] == 3:
                    raise Killed
            return real.execute(sql, *a)

        def __getattr__(self, name):
            return getattr(real, name)

    s._con = DiesAtTheThirdSlice()
    with pytest.raises(Killed):
        s.roll_over(arch, before_s=boundary, chunk_rows=25, delete_rows=10, pause_ratio=0)
    s._con = real
    assert calls[0] == 3  # two slices of 10 deleted, the third killed
    assert s.count("wavelengths") == 20
    assert real.execute("SELECT stream, lo FROM rolling").fetchall() == [("wavelengths", 1)]
    files = sorted(arch.rglob("*.parquet"))  # the first chunk (25 rows, two hours)
    moved = s.roll_over(arch, before_s=boundary, chunk_rows=25, delete_rows=10, pause_ratio=0)
    assert moved == {"wavelengths": 20}  # 5 left of the first chunk, then the last 15
    assert real.execute("SELECT count(*) FROM rolling").fetchone() == (0,)
    assert s.count("wavelengths") == 0
    assert set(files) <= set(arch.rglob("*.parquet"))  # the first chunk's files not rewritten
    q = query_archive(arch, "wavelengths")
    assert sorted(q.columns["t_s"].tolist()) == sorted(rows["t_s"].tolist())  # each row once


def test_the_roll_over_leaves_the_rows_the_recovery_re_reads(tmp_path, counting_pipeline):
    """Rows after the last checkpoint's marks, and the n before them that the pipeline's
    state leaves out (the encoder block being filled), stay in the store whatever their
    time: with a 60 s period they were rolled at every boundary and the restart lost them."""
    import time

    from antenna_metrology.service.monitor import Monitor

    class NeedsThree(counting_pipeline):
        def stored_inputs_needed(self):
            return {"wavelengths": {"n": 3, "t_s": 0.0}}

        def restore_inputs(self, stream, cols):
            return cols is not None and len(cols["seq"]) == 3

    s = Store(tmp_path / "m.db", INPUT_STREAMS)
    mon = Monitor(NeedsThree({}, checkpoint_s=1000.0), [], s, archive=tmp_path / "a")
    mon.recover()
    mon._ck_due = True
    mon._process({"wavelengths": _wl(10)}, None, {})  # checkpointed: marks at rowid 10
    mon._process({"wavelengths": _wl(10, start=10)}, None, {})  # logged after it
    assert mon._rows_recovery_needs() == {**{k: 0 for k in INPUT_STREAMS}, "wavelengths": 7}
    mon._roll(time.time())  # every row is hours old
    mon._roller.join()
    assert mon.summary().archived == {"wavelengths": 7}
    assert s.count("wavelengths") == 13  # the three before the mark and the ten after it
    again = Monitor(NeedsThree(s.state(), checkpoint_s=1000.0), [], s)
    assert again.recover() == 1  # the logged batch re-read, the block's three restored
    assert [e["kind"] for e in s.events()][-1] == "recovered"


def test_a_stream_that_cannot_roll_is_said_and_the_others_still_count(tmp_path):
    import asyncio

    from antenna_metrology.service.monitor import Monitor

    s = Store(tmp_path / "m.db", INPUT_STREAMS)
    s.append({"wavelengths": _wl(10)})
    s.append(
        {
            "temperatures": {
                "source": np.full(3, "daq", dtype=object),
                "seq": np.arange(3),
                "arrived_s": T0 + np.arange(3.0),
                "t_s": T0 + np.arange(3.0),
                "sensor": np.full(3, "T1", dtype=object),
                "temperature_c": np.array([10.0, 10.5, 11.0]),
            }
        }
    )
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "stream=wavelengths").write_text("a file where a folder should be\n")
    mon = Monitor(_Nothing(), [], s, duration_s=0.05, archive=tmp_path / "a")
    summary = asyncio.run(mon.run())
    assert summary.archived == {"temperatures": 3}  # the other stream did roll
    assert len(summary.rollover_errors) == 1 and "wavelengths" in summary.rollover_errors[0]
    assert s.count("wavelengths") == 10  # kept, for the next roll-over
    failed = [e for e in s.events() if e["kind"] == "roll-over-failed"]
    assert len(failed) == 1 and failed[0]["detail"]["moved"] == {"temperatures": 3}
