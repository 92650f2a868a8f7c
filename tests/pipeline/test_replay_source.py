"""ReplaySource: rows of several files released in time order, also as fast as possible."""

from __future__ import annotations

import asyncio

import numpy as np

from antenna_metrology.io.formats import ENCODER_LOG, FBG_WAVELENGTHS
from antenna_metrology.io.tables import write_table
from antenna_metrology.pipeline.replay import ReplaySource

T0 = 1_765_000_000.0


def test_flat_out_replay_keeps_the_streams_in_step(tmp_path):
    n = 50_000
    t = T0 + np.arange(n) * 1e-3
    write_table(tmp_path / "enc.parquet", ENCODER_LOG, {"t_s": t, "d_counts": np.arange(n)})
    tw = np.repeat(T0 + np.arange(n // 10) * 1e-2, 2)
    write_table(
        tmp_path / "wl.parquet",
        FBG_WAVELENGTHS,
        {"t_s": tw, "sensor": np.array(["A", "B"] * (n // 10), dtype=object),
         "wavelength_nm": np.full(tw.size, 1550.0)},
    )  # fmt: skip
    src = ReplaySource([tmp_path / "enc.parquet", tmp_path / "wl.parquet"], speed=None,
                       chunk_rows=4096)  # fmt: skip
    asyncio.run(src.start())
    seen = {"encoders": 0, "wavelengths": 0}
    while not src.finished:
        a = src.drain_batch()
        ends = [c["t_s"][-1] for c in a.readings.values()]
        starts = [c["t_s"][0] for c in a.readings.values()]
        if len(ends) == 2:
            # no stream runs ahead of another by more than one chunk of the denser one
            assert max(starts) <= min(ends) + 4096 * 1e-3
        for k, c in a.readings.items():
            seen[k] += len(c["t_s"])
    assert seen == {"encoders": n, "wavelengths": n // 5}


def test_a_replay_without_storing_its_rows_runs_them_once_across_a_restart(
    tmp_path, counting_pipeline
):
    """store_inputs=False: the pipeline gets every row, the store none of them; the rows
    released are in the source's state, so a second run on the same store skips them."""
    from antenna_metrology.service.monitor import INPUT_STREAMS, Monitor
    from antenna_metrology.service.store import Store

    n = 20_000
    t = T0 + np.arange(n) * 1e-3
    write_table(tmp_path / "enc.parquet", ENCODER_LOG, {"t_s": t, "d_counts": np.arange(n)})
    store = Store(tmp_path / "r.db", INPUT_STREAMS)

    def run(**kw):
        src = ReplaySource([tmp_path / "enc.parquet"], speed=None, chunk_rows=3000,
                           last_seq=store.last_seq(), store_inputs=False)  # fmt: skip
        mon = Monitor(counting_pipeline(store.state()), [src], store, **kw)
        assert src.as_fast_as_possible and mon.checkpoint_s == 0.0
        return asyncio.run(mon.run()), mon

    summary, mon = run()
    assert summary.stopped_by == "sources" and summary.readings == {"encoders": n}
    assert store.count("encoders") == 0  # not stored again
    assert mon.pipeline.seen == n == store.state()["counting"]["seen"]
    assert store.state()["replay_source"] == {"encoders|replay:enc.parquet": n - 1}
    summary2, mon2 = run()  # the same files again: nothing new
    assert summary2.readings == {} and mon2.pipeline.seen == n


def test_the_same_file_twice_is_refused(tmp_path):
    import pytest

    from antenna_metrology.errors import InputError
    from antenna_metrology.pipeline.replay import ReplaySource

    f = tmp_path / "spots.csv"
    f.write_text("frame,t_s,detector,beam,u_mm,v_mm\n")
    with pytest.raises(InputError, match="given twice"):
        ReplaySource([f, tmp_path / "." / "spots.csv"])


def test_an_encoder_log_at_another_rate_than_configured_is_refused(tmp_path):
    # review of issue 11: a 100 Hz log replayed under a 1 kHz configuration gave wrong
    # elevations and exit 0; encoders analyze refuses it, and so does the replay now
    import pytest

    from antenna_metrology.errors import InputError

    n = 2000
    for rate, ok in ((100.0, False), (1000.0, True)):
        p = tmp_path / f"enc{int(rate)}.parquet"
        write_table(p, ENCODER_LOG, {"t_s": T0 + np.arange(n) / rate, "d_counts": np.arange(n)})
        src = ReplaySource([p], speed=None, encoder_rate_hz=1000.0)
        if ok:
            asyncio.run(src.start())
        else:
            with pytest.raises(InputError, match=r"enc100.parquet: t_s: log sampled at about 100"):
                asyncio.run(src.start())


def test_an_actuators_table_replays_and_the_monitors_commands_are_refused(tmp_path):
    """The hexapod's readback (t_s, l1_mm..l6_mm) is the actuators stream; the monitor's
    own struts output (the commands it sent) has those columns too and is refused, by
    name: replaying it as the lengths in force would pair frames with commands at the
    wrong times. Without a [hexapod] an actuators table has nothing to go to."""
    import pytest

    from antenna_metrology.config import load_example
    from antenna_metrology.errors import DataFormatError, InputError
    from antenna_metrology.io.formats import ACTUATORS
    from antenna_metrology.pipeline.protocol import Vocabulary
    from antenna_metrology.pipeline.replay import detect_stream

    p = tmp_path / "act.csv"
    n = 5
    cols = {
        "t_s": T0 + np.arange(n) * 0.5,
        **{f"l{i}_mm": np.full(n, 0.1 * i) for i in range(1, 7)},
    }
    write_table(p, ACTUATORS, cols)
    assert detect_stream(p) == "actuators"
    voc = Vocabulary.from_config(load_example("telescope-110m"))
    src = ReplaySource([p], speed=None, vocabulary=voc)
    asyncio.run(src.start())
    got = src.drain_batch().readings["actuators"]
    np.testing.assert_array_equal(got["l3_mm"], cols["l3_mm"])  # as written (CSV: repr)
    np.testing.assert_array_equal(got["seq"], np.arange(n))
    cmd = tmp_path / "struts.csv"
    cmd.write_text("t_s,l1_mm,l2_mm,l3_mm,l4_mm,l5_mm,l6_mm,l1_target_mm,command\n")
    with pytest.raises(DataFormatError, match="the monitor's strut commands"):
        detect_stream(cmd)
    no_hex = Vocabulary.from_names(gratings=["L1_0"])
    with pytest.raises(InputError, match=r"act.csv: actuators, but .* no \[hexapod\]"):
        asyncio.run(ReplaySource([p], speed=None, vocabulary=no_hex).start())


def test_relative_files_of_one_recording_share_one_shift(tmp_path):
    """Files with times from 0 are one recording: all shifted by the same amount (review
    of issue 13: each was shifted to its own first row, so an actuators table starting
    at its first change, 2.76 s in, was paired with frames 2.76 s too early; the
    streams' first samples moved apart by tens of ms). A table stamped in milliseconds
    is refused."""
    import pytest

    from antenna_metrology.errors import InputError
    from antenna_metrology.io.formats import ACTUATORS

    n = 3000
    write_table(tmp_path / "enc.parquet", ENCODER_LOG,
                {"t_s": 0.664 + np.arange(n) * 1e-3, "d_counts": np.arange(n)})  # fmt: skip
    ta = np.array([2.76, 3.5])
    write_table(tmp_path / "act.csv", ACTUATORS,
                {"t_s": ta, **{f"l{i}_mm": np.zeros(2) for i in range(1, 7)}})  # fmt: skip
    for speed in (None, 1000.0):
        src = ReplaySource([tmp_path / "enc.parquet", tmp_path / "act.csv"], speed=speed)
        asyncio.run(src.start())
        got: dict = {}
        while not src.finished:
            for k, c in src.drain_batch().readings.items():
                got.setdefault(k, []).append(c["t_s"])
        enc, act = np.concatenate(got["encoders"]), np.concatenate(got["actuators"])
        shifts = set(src.shifts().values())
        assert len(shifts) == 1
        (s,) = shifts
        np.testing.assert_allclose(act, ta + s, rtol=0, atol=1e-6)
        np.testing.assert_allclose(enc[0], 0.664 + s, rtol=0, atol=1e-6)
    zeros = {f"l{i}_mm": np.zeros(2) for i in range(1, 7)}
    write_table(tmp_path / "ms.csv", ACTUATORS, {"t_s": 1.765e12 + ta, **zeros})
    with pytest.raises(
        InputError, match=r"ms.csv: row 1, column 't_s': 1.765e\+12 is after 2200.*milliseconds"
    ):
        asyncio.run(ReplaySource([tmp_path / "ms.csv"], speed=None).start())
