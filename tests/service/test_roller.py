"""The roll-over in a child process: rows moved once, a stop at a chunk, the lock, an orphan."""

from __future__ import annotations

import datetime as dt
import fcntl
import time

import numpy as np

from antenna_metrology.io.archive import query_archive
from antenna_metrology.service.monitor import INPUT_STREAMS
from antenna_metrology.service.roller import RollOverProcess, lock_path, roll_over_locked
from antenna_metrology.service.store import Store

T0 = dt.datetime(2026, 12, 12, 20, 59, 0, tzinfo=dt.UTC).timestamp()
BOUNDARY = dt.datetime(2026, 12, 12, 22, tzinfo=dt.UTC).timestamp()


def _store(tmp_path, n=1000, sources=("daq", "bridge")):
    """n rows per source over 20:59-22:01 (two past hours and the present one)."""
    s = Store(tmp_path / "m.db", INPUT_STREAMS)
    rng = np.random.default_rng(7)
    for src in sources:
        t = T0 + np.sort(rng.uniform(0, 2 * 3600 + 60, n))
        s.append(
            {
                "wavelengths": {
                    "source": np.full(n, src, dtype=object),
                    "seq": np.arange(n) * 3 + 5,  # gaps: the largest seq is not the count
                    "arrived_s": t + 0.01,
                    "t_s": t,
                    "sensor": rng.choice(["L1", "L2", "L3"], n).astype(object),
                    "wavelength_nm": np.where(rng.random(n) < 0.05, np.nan, 1550 + rng.random(n)),
                }
            }
        )
    before = s.read("wavelengths", meta=True)
    s.close()
    return before


def _rows(cols):
    """Rows as a sorted list of tuples (NaN as None), to compare tables whatever the order."""
    out = []
    for i in range(len(cols["t_s"])):
        w = cols["wavelength_nm"][i]
        out.append(
            (
                float(cols["t_s"][i]),
                str(cols["sensor"][i]),
                None if np.isnan(w) else float(w),
            )
        )
    return sorted(out)


def test_a_child_process_moves_every_past_row_once(tmp_path):
    before = _store(tmp_path)
    past = before["t_s"] < BOUNDARY
    res = RollOverProcess(
        tmp_path / "m.db", INPUT_STREAMS, tmp_path / "arch", before_s=BOUNDARY, chunk_rows=300
    ).wait()
    assert res.error is None and not res.stopped
    assert res.moved == {"wavelengths": int(past.sum())}
    assert res.peak_rss_mb is not None and res.peak_rss_mb > 10  # the child's own, measured
    got = query_archive(tmp_path / "arch", "wavelengths").columns
    assert _rows(got) == _rows({k: v[past] for k, v in before.items()})
    s = Store(tmp_path / "m.db", INPUT_STREAMS)
    assert s.count("wavelengths") == int((~past).sum())
    # the largest seq per source is remembered (the resume rule of a re-sent reading)
    for src in ("daq", "bridge"):
        top = int(before["seq"][past & (before["source"] == src)].max())
        assert s.find("wavelengths", src, top) == {"rolled": True}
        assert s.last_seq()[("wavelengths", src)] == int(
            before["seq"][before["source"] == src].max()
        )


def test_a_stop_between_chunks_leaves_whole_chunks_and_the_next_roll_takes_the_rest(tmp_path):
    before = _store(tmp_path)
    past = before["t_s"] < BOUNDARY
    import pyarrow.parquet as pq

    def archived():
        return sum(pq.read_metadata(f).num_rows for f in (tmp_path / "arch").rglob("*.parquet"))

    res = roll_over_locked(
        tmp_path / "m.db",
        INPUT_STREAMS,
        tmp_path / "arch",
        before_s=BOUNDARY,
        chunk_rows=250,
        should_stop=lambda: (tmp_path / "arch").exists() and archived() >= 750,
    )
    assert res.stopped and res.moved == {"wavelengths": 750}  # three whole chunks of 250
    s = Store(tmp_path / "m.db", INPUT_STREAMS)
    assert s.count("wavelengths") == len(before["t_s"]) - 750
    s.close()
    rest = roll_over_locked(tmp_path / "m.db", INPUT_STREAMS, tmp_path / "arch", before_s=BOUNDARY)
    assert not rest.stopped and rest.moved == {"wavelengths": int(past.sum()) - 750}
    got = query_archive(tmp_path / "arch", "wavelengths").columns
    assert _rows(got) == _rows({k: v[past] for k, v in before.items()})  # each row once


def test_the_child_waits_for_the_lock_of_another_roll_over(tmp_path):
    before = _store(tmp_path, n=200)
    past = int((before["t_s"] < BOUNDARY).sum())
    with open(lock_path(tmp_path / "m.db"), "a+") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)  # another roll-over of this store holds it
        proc = RollOverProcess(
            tmp_path / "m.db", INPUT_STREAMS, tmp_path / "arch", before_s=BOUNDARY
        )
        proc.start()
        time.sleep(1.5)  # time to start and take the lock, were it free
        s = Store(tmp_path / "m.db", INPUT_STREAMS, readonly=True)
        assert s.count("wavelengths") == len(before["t_s"])  # nothing moved meanwhile
        s.close()
        assert proc._proc.poll() is None
    res = proc.wait()
    assert res.error is None and res.moved == {"wavelengths": past}


def test_an_orphan_child_stops_before_its_first_chunk(tmp_path):
    before = _store(tmp_path, n=200)
    proc = RollOverProcess(tmp_path / "m.db", INPUT_STREAMS, tmp_path / "arch", before_s=BOUNDARY)
    proc.request["parent"] = -1  # not its parent: as after the monitor was killed
    res = proc.wait()
    assert res.stopped and res.moved == {} and res.error is None
    s = Store(tmp_path / "m.db", INPUT_STREAMS, readonly=True)
    assert s.count("wavelengths") == len(before["t_s"])


def test_a_failing_roll_over_reports_its_error_and_keeps_the_rows(tmp_path):
    before = _store(tmp_path, n=50)
    (tmp_path / "arch").write_text("a file where the archive folder should be\n")
    res = RollOverProcess(
        tmp_path / "m.db", INPUT_STREAMS, tmp_path / "arch", before_s=BOUNDARY
    ).wait()
    assert res.error is not None and "arch" in res.error and res.moved == {}
    s = Store(tmp_path / "m.db", INPUT_STREAMS, readonly=True)
    assert s.count("wavelengths") == len(before["t_s"])
