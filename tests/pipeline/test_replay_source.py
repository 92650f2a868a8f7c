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
