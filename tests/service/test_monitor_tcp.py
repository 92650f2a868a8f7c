"""The monitor with a TCP source: acknowledged only after commit, refused lines counted,
re-sent readings stored once (docs/monitor.md)."""

from __future__ import annotations

import asyncio

import numpy as np

from antenna_metrology.pipeline.base import Step
from antenna_metrology.pipeline.protocol import Vocabulary
from antenna_metrology.pipeline.tcp import TcpSource
from antenna_metrology.service.monitor import INPUT_STREAMS, Monitor
from antenna_metrology.service.store import Store

VOC = Vocabulary.from_names(gratings=["L1", "L2"], encoder_channels="d")
T0 = 1_765_000_000.0


class CountingPipeline:
    """Stores nothing derived; counts what it saw (the monitor's plumbing only)."""

    def __init__(self, state=None):
        self.output_streams = {}
        self.seen = (state or {}).get("seen", 0)

    def step(self, readings, *, truth, now_s):
        self.seen += sum(len(c["seq"]) for c in readings.values())
        return Step(snapshot={"seen": self.seen})

    def state(self):
        return {"seen": self.seen}

    def command(self, name, **kw):
        return {"ok": True}


async def _session(store_path, lines, *, name="daq", voc=VOC):
    store = Store(store_path, INPUT_STREAMS)
    reader_store = Store(store_path, INPUT_STREAMS, readonly=True)
    src = TcpSource(voc, find=reader_store.find, last_seq=store.last_seq())
    pipe = CountingPipeline(store.state())
    mon = Monitor(pipe, [src], store, batch_s=0.01)
    task = asyncio.create_task(mon.run())
    while src.address is None:
        await asyncio.sleep(0.01)
    r, w = await asyncio.open_connection(*src.address)
    w.write(f"hello {name}\n".encode() + "".join(lines).encode())
    await w.drain()
    answers = []
    expect = sum(1 for ln in lines if not ln.startswith("hello"))
    while len(answers) < expect:
        answers.append((await asyncio.wait_for(r.readline(), 5)).decode().strip())
    w.close()
    mon.stop()
    summary = await task
    store.close()
    reader_store.close()
    return answers, summary, pipe


def test_acks_after_commit_naks_for_bad_lines_and_resends_stored_once(tmp_path):
    db = tmp_path / "m.db"
    good = [f"wl {i} {T0 + i * 0.001!r} L{1 + i % 2} 1550.{i:03d}\n" for i in range(200)]
    bad = [
        f"wl 500 {T0} L9 1550.0\n",  # unknown grating
        "wl nonsense\n",
        f"wl 3 {T0 + 9!r} L1 1550.0\n",  # seq 3 again, other values
        f"wl 501 {T0 - 1!r} L1 1550.0\n",  # time before the last L1 reading
        f"enc 0 {T0} - - - 5\n",
    ]
    lines = good[:100] + bad + good[100:]
    answers, summary, pipe = asyncio.run(_session(db, lines))
    acks = [a for a in answers if a.startswith("ack")]
    naks = [a for a in answers if a.startswith("nak")]
    assert len(acks) == 201 and len(naks) == 4, naks
    assert "nak 500 unknown grating 'L9'" in naks
    assert any(a.startswith("nak 3 seq reused") for a in naks)
    assert any(a.startswith("nak 501 t_s out of order") for a in naks)
    assert summary.readings == {"wavelengths": 200, "encoders": 1}
    assert summary.refused["malformed"] == 2 and summary.refused["time-order"] == 1
    s = Store(db, INPUT_STREAMS, readonly=True)
    assert s.count("wavelengths") == 200
    assert list(s.read("wavelengths", meta=True)["seq"]) == list(range(200))
    # a restart: the client re-sends the last 50 (it never saw their acks) and 10 new ones
    more = [f"wl {i} {T0 + i * 0.001!r} L{1 + i % 2} 1550.{i:03d}\n" for i in range(150, 210)]
    answers, summary, pipe = asyncio.run(_session(db, more))
    assert answers == [f"ack {i}" for i in range(150, 210)]
    assert summary.readings == {"wavelengths": 10}
    assert pipe.seen == 211  # resumed from the stored state, then 10 more
    s = Store(db, INPUT_STREAMS, readonly=True)
    seq = s.read("wavelengths", meta=True)["seq"]
    assert list(seq) == list(range(210)) and len(np.unique(seq)) == 210
    assert s.integrity_check() == "ok"


def test_actuator_readback_lines_are_stored_and_resent_ones_once(tmp_path):
    """``act`` lines (the hexapod's strut lengths in force) go to the actuators table,
    acknowledged after commit; a repeated time is refused, a re-sent one stored once."""
    voc = Vocabulary.from_names(gratings=["L1"], actuators=True)
    db = tmp_path / "m.db"
    lines = [f"act {i} {T0 + i * 0.1!r} {0.01 * i!r} 0 0 0 0 -0.5\n" for i in range(20)]
    lines.insert(10, f"act 50 {T0 + 0.9!r} 0 0 0 0 0 0\n")  # t_s of seq 9 again
    lines.insert(11, f"act 51 {T0 + 5!r} 0 0 0 0 0 nan\n")  # a length must be a number
    answers, summary, _ = asyncio.run(_session(db, lines, voc=voc))
    assert sorted(a for a in answers if a.startswith("ack")) == sorted(
        f"ack {i}" for i in range(20)
    )
    assert any(a.startswith("nak 50 t_s repeated") for a in answers)
    assert "nak 51 l6_mm: NaN not allowed" in answers
    assert summary.readings == {"actuators": 20}
    answers, summary, _ = asyncio.run(_session(db, lines[-3:], voc=voc))  # re-sent
    assert answers == [f"ack {i}" for i in range(17, 20)]
    assert summary.readings == {}
    s = Store(db, INPUT_STREAMS, readonly=True)
    got = s.read("actuators", meta=True)
    assert list(got["seq"]) == list(range(20))
    np.testing.assert_array_equal(got["l1_mm"], 0.01 * np.arange(20))
    np.testing.assert_array_equal(got["l6_mm"], np.full(20, -0.5))
    assert s.integrity_check() == "ok"
