"""The TANGO device (MetrologyMonitor): the store's snapshot as attributes with qualities and
State, change and archive events, the commands through the store and their write guard, the
command line, and the device registered in a real TANGO database (docs/monitor.md,
"Control system (TANGO)").

Every device server runs in a subprocess (``process=True``: mixing in-process and
subprocess servers in one pytest run aborts at exit); every wait is bounded.
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import re
import socket
import subprocess
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import pytest

tango = pytest.importorskip("tango")

from click.testing import CliRunner  # noqa: E402
from tango import AttrQuality, DevFailed, DevState, EventType  # noqa: E402
from tango.test_context import MultiDeviceTestContext  # noqa: E402

from antenna_metrology.cli.main import cli  # noqa: E402
from antenna_metrology.pipeline.base import Step  # noqa: E402
from antenna_metrology.pipeline.sources import Arrival  # noqa: E402
from antenna_metrology.service.monitor import INPUT_STREAMS, Monitor  # noqa: E402
from antenna_metrology.service.store import Store  # noqa: E402
from antenna_metrology.service.tango_device import (  # noqa: E402
    ATTRIBUTES,
    MetrologyMonitor,
    device_state,
    published_values,
)

RO, RW, NOSTORE = "test/antmet/ro", "test/antmet/rw", "test/antmet/nostore"
VALID, INVALID = AttrQuality.ATTR_VALID, AttrQuality.ATTR_INVALID
ANTMET = [sys.executable, "-c", "from antenna_metrology.cli.main import main; main()"]


def _snapshot(t_s: float | None = None, **sections) -> dict:
    """A snapshot as the monitor stores it (docs/monitor.md), every chain ok unless overridden."""
    t = time.time() if t_s is None else t_s
    snap = {
        "t_s": t,
        "subreflector": {
            "pose": [1.0, -2.0, 3.5, 0.01, -0.02, None],  # None: NaN in the JSON
            "sigma": [0.01, 0.01, 0.02, 1e-4, 1e-4, 2e-4],
            "status": "ok",
            "t_s": t - 0.5,
            "from": "fused",
        },
        "psd": {
            "pose": [1.1, -2.1, 3.4, 0.01, -0.02, 0.0],
            "sigma": [0.02] * 6,
            "status": "ok",
            "t_s": t - 0.5,
            "chi2": 3.1,
            "p_value": 0.5,
        },
        "platform": {"pose": [0.1] * 6, "sigma": [0.05] * 6, "status": "ok", "t_s": t - 0.2},
        "struts": {
            "correction_mm": [0.1, 0.2, 0.3, -0.1, -0.2, -0.3],
            "sigma_mm": [0.01] * 6,
            "status": "ok",
            "applied": False,
            "t_s": t - 0.1,
        },
        "elevation": {
            "elevation_deg": 45.0,
            "correction_deg": 0.002,
            "sigma_deg": 1e-4,
            "status": "ok",
            "t_s": t - 0.05,
        },
        "chains": {"psd": "ok", "fbg": "ok", "hexapod": "ok", "encoders": "ok"},
        "health": {
            "uptime_s": 100.0,
            "readings_per_s": 30000.0,
            "outputs_per_s": 60.0,
            "batches": 5000,
            "latency_p50_ms": 4.0,
            "latency_p99_ms": 12.5,
            "counters": {"malformed": 2},
        },
    }
    for k, v in sections.items():
        snap[k] = {**snap[k], **v} if isinstance(v, dict) and k != "chains" else v
    return snap


def _publish(writer: Store, snap: dict) -> None:
    writer.append({}, state={"snapshot": snap})


def _table(path: Path) -> dict:
    """Everything a command could change: the commands, the state rows and the events."""
    s = Store(path, {}, readonly=True)
    try:
        return {
            "commands": s._con.execute("SELECT * FROM commands ORDER BY id").fetchall(),
            "state": s._con.execute("SELECT name, value FROM state ORDER BY name").fetchall(),
            "events": s.events(),
        }
    finally:
        s.close()


def _until(check, timeout_s: float = 5.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        got = check()
        if got:
            return got
        time.sleep(0.05)
    return check()


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    """One server process with a read-only device, a writing one and one without a store."""
    path = tmp_path_factory.mktemp("tango") / "monitor.db"
    writer = Store(path, {})
    props = {"Store": str(path), "StaleAfterS": 5.0}
    info = [
        {
            "class": MetrologyMonitor,
            "devices": [
                {"name": RO, "properties": props},
                {
                    "name": RW,
                    "properties": {**props, "AllowWrites": True, "CommandTimeoutS": 1.0},
                },
                {"name": NOSTORE, "properties": {"Store": str(path.parent / "absent.db")}},
            ],
        }
    ]
    with MultiDeviceTestContext(info, process=True, timeout=30) as ctx:
        yield ctx, writer, path
    writer.close()


def _proxy(ctx, name):
    p = ctx.get_device(name)
    p.set_timeout_millis(5000)
    return p


# --------------------------------------------------------------------------- pure functions


def test_published_values_gate_on_status_and_age():
    now = 1.7e9
    snap = _snapshot(now - 1.0, platform={"status": "degraded"})
    vals = published_values(snap, now, 2.0)
    assert set(vals) == {a.name for a in ATTRIBUTES}
    pose, t, ok = vals["SubreflectorPose"]
    assert ok and t == now - 1.5 and pose[:5] == [1.0, -2.0, 3.5, 0.01, -0.02]
    assert math.isnan(pose[5])  # NaN passes through as NaN
    assert vals["PlatformPose"][2] is False and vals["PlatformStatus"] == (
        "degraded",
        now - 1.2,
        True,
    )
    assert vals["HexapodChainStatus"][0] == "ok"
    assert json.loads(vals["Health"][0])["counters"] == {"malformed": 2}
    assert vals["SnapshotAge"] == (1.0, now, True)
    stale = published_values(snap, now + 10.0, 2.0)
    assert [n for n, (_, _, ok) in stale.items() if ok] == ["SnapshotAge"]
    none = published_values(None, now, 2.0)
    assert not any(ok for _, _, ok in none.values())
    assert none["StrutStatus"][0] == "no-data" and math.isnan(none["SnapshotAge"][0])


def test_device_state_rules():
    now = 1.7e9
    ok = _snapshot(now)
    assert device_state(ok, now, 2.0)[0] == "ON"
    for status, want in (("degraded", "ALARM"), ("no-data", "ALARM"), ("fault", "FAULT")):
        snap = _snapshot(now, chains={"psd": "ok", "fbg": status})
        state, why = device_state(snap, now, 2.0)
        assert state == want and "fbg" in why
    # a chain absent from the snapshot is not configured: not a fault
    assert device_state(_snapshot(now, chains={"psd": "ok"}), now, 2.0)[0] == "ON"
    state, why = device_state(ok, now + 2.5, 2.0)
    assert state == "FAULT" and "stale (2.5 s old" in why
    assert device_state(None, now, 2.0)[0] == "FAULT"
    assert device_state(ok, now, 2.0, problem="cannot open")[0] == "FAULT"


# --------------------------------------------------------------------------- attributes


def test_ok_snapshot_values_units_quality_and_state(bench):
    ctx, writer, _ = bench
    snap = _snapshot()
    _publish(writer, snap)
    dev = _proxy(ctx, RO)
    assert dev.state() == DevState.ON, dev.status()
    a = dev.read_attribute("SubreflectorPose")
    assert a.quality == VALID
    assert list(a.value[:5]) == [1.0, -2.0, 3.5, 0.01, -0.02] and math.isnan(a.value[5])
    # the attribute's time is when its quantity was measured, not when it was read
    assert a.time.totime() == pytest.approx(snap["subreflector"]["t_s"], abs=1e-5)
    assert dev.SubreflectorSource == "fused" and dev.SubreflectorStatus == "ok"
    assert list(dev.StrutCorrections) == [0.1, 0.2, 0.3, -0.1, -0.2, -0.3]
    assert dev.CorrectionsApplied is False
    assert dev.ElevationDeg == 45.0 and dev.ElevationCorrection == 0.002
    assert dev.LatencyP99Ms == 12.5 and dev.ReadingsPerSecond == 30000.0
    assert json.loads(dev.Health)["batches"] == 5000
    assert 0.0 <= dev.SnapshotAge < 5.0
    for name in ("PsdChainStatus", "FbgChainStatus", "HexapodChainStatus", "EncodersChainStatus"):
        assert dev.read_attribute(name).value == "ok"
    cfg = dev.get_attribute_config("SubreflectorPose")
    assert cfg.unit == "mm, mm, mm, deg, deg, deg" and "rx_deg" in cfg.description
    assert dev.get_attribute_config("StrutSigma").unit == "mm"
    assert dev.get_attribute_config("ElevationCorrection").unit == "deg"
    assert dev.get_attribute_config("SnapshotAge").unit == "s"
    names = set(dev.get_attribute_list())
    assert {a.name for a in ATTRIBUTES} <= names


def test_degraded_chain_alarm_and_only_its_outputs_invalid(bench):
    ctx, writer, _ = bench
    _publish(
        writer,
        _snapshot(
            chains={"psd": "ok", "fbg": "degraded", "hexapod": "ok", "encoders": "ok"},
            platform={"status": "degraded", "pose": [None] * 6, "sigma": [None] * 6},
        ),
    )
    dev = _proxy(ctx, RO)
    assert dev.state() == DevState.ALARM and "fbg degraded" in dev.status()
    p = dev.read_attribute("PlatformPose")
    assert p.quality == INVALID and p.value is None  # never a number presented as current
    assert dev.read_attribute("PlatformSigma").quality == INVALID
    st = dev.read_attribute("PlatformStatus")
    assert st.quality == VALID and st.value == "degraded"
    assert dev.read_attribute("FbgChainStatus").value == "degraded"
    assert dev.read_attribute("SubreflectorPose").quality == VALID
    assert dev.read_attribute("StrutCorrections").quality == VALID


def test_fault_chain_is_fault_with_the_reason(bench):
    ctx, writer, _ = bench
    _publish(
        writer,
        _snapshot(
            chains={"psd": "ok", "fbg": "ok", "hexapod": "fault", "encoders": "ok"},
            struts={"status": "fault", "correction_mm": [None] * 6},
        ),
    )
    dev = _proxy(ctx, RO)
    assert dev.state() == DevState.FAULT and "chain in fault: hexapod" in dev.status()
    assert dev.read_attribute("StrutCorrections").quality == INVALID
    assert dev.StrutStatus == "fault" and dev.HexapodChainStatus == "fault"
    assert dev.read_attribute("ElevationCorrection").quality == VALID


def test_stale_snapshot_is_fault_and_every_value_invalid(bench):
    ctx, writer, _ = bench
    _publish(writer, _snapshot(time.time() - 60.0))
    dev = _proxy(ctx, RO)
    assert dev.state() == DevState.FAULT and "stale" in dev.status()
    quals = {a.name: dev.read_attribute(a.name).quality for a in ATTRIBUTES}
    assert [n for n, q in quals.items() if q == VALID] == ["SnapshotAge"]
    assert dev.SnapshotAge == pytest.approx(60.0, abs=5.0)  # 5 s: the StaleAfterS of the bench


def test_missing_store_is_fault_not_an_error(bench):
    ctx, _, _ = bench
    dev = _proxy(ctx, NOSTORE)
    assert dev.state() == DevState.FAULT and "no such store" in dev.status()
    assert dev.read_attribute("SubreflectorPose").quality == INVALID


# --------------------------------------------------------------------------- events


def test_change_and_archive_events_follow_the_snapshot(bench):
    ctx, writer, _ = bench
    _publish(writer, _snapshot())
    dev = _proxy(ctx, RO)
    seen: dict[str, list] = {"change": [], "archive": [], "state": []}

    def keep(kind):
        def cb(ev):
            if not ev.err and ev.attr_value is not None:
                seen[kind].append(ev.attr_value)

        return cb

    ids = [
        dev.subscribe_event("StrutCorrections", EventType.CHANGE_EVENT, keep("change")),
        dev.subscribe_event("StrutCorrections", EventType.ARCHIVE_EVENT, keep("archive")),
        dev.subscribe_event("State", EventType.CHANGE_EVENT, keep("state")),
    ]
    try:
        _publish(writer, _snapshot(struts={"correction_mm": [0.5] * 6}))

        def got(kind):
            return any(v.value is not None and list(v.value) == [0.5] * 6 for v in seen[kind])

        assert _until(lambda: got("change")), seen["change"]
        assert _until(lambda: got("archive")), seen["archive"]
        _publish(writer, _snapshot(chains={"psd": "fault"}))
        assert _until(lambda: any(v.value == DevState.FAULT for v in seen["state"]))
        # the quantity's failure is pushed too: an event with quality INVALID
        _publish(writer, _snapshot(struts={"status": "fault"}))
        assert _until(lambda: any(v.quality == INVALID for v in seen["change"]))
    finally:
        for i in ids:
            dev.unsubscribe_event(i)


def test_init_restarts_the_event_thread(bench):
    ctx, writer, _ = bench
    _publish(writer, _snapshot())
    dev = _proxy(ctx, RO)
    dev.Init()  # delete_device (thread stopped, store closed) then init_device
    assert dev.state() == DevState.ON
    seen: list = []
    i = dev.subscribe_event(
        "ElevationDeg", EventType.CHANGE_EVENT, lambda ev: seen.append(ev.attr_value)
    )
    try:
        _publish(writer, _snapshot(elevation={"elevation_deg": 30.0}))
        assert _until(lambda: any(v is not None and v.value == 30.0 for v in seen))
    finally:
        dev.unsubscribe_event(i)


# --------------------------------------------------------------------------- commands


def test_a_refused_command_changes_nothing(bench):
    ctx, writer, path = bench
    _publish(writer, _snapshot())
    dev = _proxy(ctx, RO)
    before = _table(path)
    for cmd in ("ResetReference", "EnableCorrections", "DisableCorrections"):
        with pytest.raises(DevFailed) as err:
            dev.command_inout(cmd)
        assert err.value.args[0].reason == "AntmetWritesRefused"
        assert "AllowWrites is false" in err.value.args[0].desc
    assert _table(path) == before


def test_no_monitor_command_times_out_and_is_withdrawn(bench):
    ctx, writer, path = bench
    _publish(writer, _snapshot())
    dev = _proxy(ctx, RW)
    with pytest.raises(DevFailed) as err:
        dev.ResetReference()
    assert err.value.args[0].reason == "AntmetCommandTimeout"
    reader = Store(path, {}, readonly=True)
    try:
        assert reader.pending_commands() == []  # a monitor started later will not run it
        (cid,) = [r[0] for r in reader._con.execute("SELECT id FROM commands").fetchall()[-1:]]
        assert reader.command_answer(cid)["ok"] is False
    finally:
        reader.close()


def test_a_stale_snapshot_refuses_commands_before_posting(bench):
    ctx, writer, path = bench
    _publish(writer, _snapshot(time.time() - 60.0))
    before = _table(path)["commands"]
    with pytest.raises(DevFailed) as err:
        _proxy(ctx, RW).EnableCorrections()
    assert err.value.args[0].reason == "AntmetMonitorDown" and "stale" in err.value.args[0].desc
    assert _table(path)["commands"] == before


class _TickSource:
    """A source with one empty batch per tick (so the monitor publishes a snapshot each batch)."""

    finished = False

    async def start(self):
        return None

    def drain_batch(self):
        return Arrival(readings={}, truth={"tick": {}})

    def confirm(self, arrival, ok, reason="store failed"):
        pass

    async def close(self):
        pass


class _CommandPipeline:
    """Publishes every chain ok; applies apply_corrections, refuses reset_reference."""

    def __init__(self):
        self.output_streams: dict = {}
        self.applied = False
        self.received: list = []

    def step(self, readings, *, truth, now_s):
        snap = _snapshot(now_s, struts={"applied": self.applied})
        del snap["t_s"]  # the monitor stamps the snapshot
        return Step(snapshot=snap)

    def state(self):
        return {}

    def command(self, name, **kw):
        self.received.append((name, kw))
        if name == "reset_reference":
            raise ValueError("no reference to reset yet")
        self.applied = bool(kw["enabled"])
        return {"ok": True, "applied": self.applied}


@contextmanager
def _running_monitor(path: Path, pipe):
    store = Store(path, INPUT_STREAMS)
    mon = Monitor(pipe, [_TickSource()], store, batch_s=0.02, duration_s=60.0)
    loop = asyncio.new_event_loop()
    th = threading.Thread(target=loop.run_until_complete, args=(mon.run(),), daemon=True)
    th.start()
    try:
        assert _until(lambda: mon.batches > 0, 10.0)
        yield mon
    finally:
        loop.call_soon_threadsafe(mon.stop)
        th.join(10.0)
        loop.close()
        store.close()


def test_commands_go_through_the_store_to_the_monitor(bench):
    ctx, _, path = bench
    pipe = _CommandPipeline()
    dev = _proxy(ctx, RW)
    with _running_monitor(path, pipe):
        assert dev.state() == DevState.ON, dev.status()
        assert json.loads(dev.EnableCorrections()) == {"ok": True, "applied": True}
        assert _until(lambda: dev.CorrectionsApplied is True)
        assert json.loads(dev.DisableCorrections())["applied"] is False
        with pytest.raises(DevFailed) as err:
            dev.ResetReference()
        assert err.value.args[0].reason == "AntmetCommandFailed"
        assert "no reference to reset yet" in err.value.args[0].desc
    assert pipe.received == [
        ("apply_corrections", {"enabled": True}),
        ("apply_corrections", {"enabled": False}),
        ("reset_reference", {}),
    ]
    events = [e for e in _table(path)["events"] if e["kind"] == "command"]
    assert [e["source"] for e in events[-3:]] == [f"tango {RW}"] * 3


# --------------------------------------------------------------------------- command line


def test_serve_without_the_extra_is_one_line_exit_2(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "tango", None)  # import tango -> ImportError
    monkeypatch.delitem(sys.modules, "antenna_metrology.service.tango_device", raising=False)
    r = CliRunner().invoke(cli, ["tango", "serve", str(tmp_path / "m.db"), "--instance", "x"])
    assert r.exit_code == 2
    assert r.stderr.strip().splitlines() == [
        "antmet: error: the TANGO device server needs PyTango: "
        "pip install 'antenna-metrology[service]'"
    ]


def test_serve_bad_arguments_exit_2(monkeypatch, tmp_path):
    monkeypatch.delenv("TANGO_HOST", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))  # no ~/.tangorc
    run = CliRunner().invoke
    store = str(tmp_path / "m.db")
    r = run(cli, ["tango", "serve", store, "--instance", "x", "--nodb", "a/b/c"])
    assert r.exit_code == 2 and "--nodb needs --port" in r.stderr
    r = run(cli, ["tango", "serve", store, "--instance", "x", "--nodb", "a/b", "--port", "1"])
    assert r.exit_code == 2 and "domain/family/member" in r.stderr
    r = run(cli, ["tango", "serve", store, "--instance", "x/y"])
    assert r.exit_code == 2 and "--instance" in r.stderr
    if not Path("/etc/tangorc").exists():
        r = run(cli, ["tango", "serve", store, "--instance", "x"])
        assert r.exit_code == 2 and "TANGO_HOST is not set" in r.stderr


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env(**extra) -> dict:
    src = str(Path(__file__).resolve().parents[2] / "src")
    path = os.pathsep.join([src, os.environ.get("PYTHONPATH", "")])
    return {**os.environ, "PYTHONPATH": path, **extra}


def _stop(proc: subprocess.Popen) -> str:
    proc.terminate()
    try:
        out, err = proc.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate(timeout=10)
    return (out or "") + (err or "")


def _client(code: str, env: dict, timeout_s: float = 30.0) -> str:
    r = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=timeout_s
    )
    assert r.returncode == 0, r.stderr
    return r.stdout


def test_serve_nodb_command_line(tmp_path):
    """The command line the monitor's --tango spawns, without a TANGO database."""
    path = tmp_path / "m.db"
    writer = Store(path, {})
    _publish(writer, _snapshot(time.time() + 30.0))  # fresh for the whole test
    port = _free_port()
    env = _env()
    env.pop("TANGO_HOST", None)
    proc = subprocess.Popen(
        [*ANTMET, "tango", "serve", str(path), "--instance", "t", "--nodb", "antmet/monitor/t",
         "--port", str(port)],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        out = _client(
            "import time, tango\n"
            f"d = tango.DeviceProxy('tango://127.0.0.1:{port}/antmet/monitor/t#dbase=no')\n"
            "for _ in range(100):\n"
            "    try:\n"
            "        d.ping(); break\n"
            "    except tango.DevFailed:\n"
            "        time.sleep(0.1)\n"
            "print(d.state(), d.ElevationDeg)\n"
            "try:\n"
            "    d.ResetReference()\n"
            "except tango.DevFailed as e:\n"
            "    print(e.args[0].reason)\n",
            env,
        )
        assert out.split() == ["ON", "45.0", "AntmetWritesRefused"]
    finally:
        log = _stop(proc)
        writer.close()
    assert "Traceback" not in log, log


def test_registered_in_a_tango_database(tmp_path):
    """PyTango's database server on SQLite; the device registered with Database().add_device
    (antmet tango register), served by antmet tango serve, read through TANGO_HOST."""
    path = tmp_path / "m.db"
    writer = Store(path, {})
    _publish(writer, _snapshot(time.time() + 60.0))
    db_env = _env(PYTANGO_DATABASE_NAME=str(tmp_path / "tango.db"))
    db_env.pop("TANGO_HOST", None)
    db = subprocess.Popen(
        [sys.executable, "-m", "tango.databaseds.database", "--host", "127.0.0.1", "--port", "0",
         "--print-host-port", "2"],
        env=db_env, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    server = None
    try:
        port = _read_port(db, 30.0)
        env = _env(TANGO_HOST=f"127.0.0.1:{port}")
        reg = subprocess.run(
            [*ANTMET, "tango", "register", str(path), "--instance", "dish1",
             "--device", "antmet/monitor/dish1", "--allow-writes"],
            env=env, capture_output=True, text=True, timeout=30,
        )  # fmt: skip
        assert reg.returncode == 0, reg.stderr
        server = subprocess.Popen(
            [*ANTMET, "tango", "serve", str(tmp_path / "other.db"), "--instance", "dish1"],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        out = _client(
            "import time, tango\n"
            "db = tango.Database()\n"
            "print(db.get_device_info('antmet/monitor/dish1').class_name)\n"
            "d = tango.DeviceProxy('antmet/monitor/dish1')\n"
            "for _ in range(150):\n"
            "    try:\n"
            "        d.ping(); break\n"
            "    except tango.DevFailed:\n"
            "        time.sleep(0.1)\n"
            "w = d.get_property('AllowWrites')['AllowWrites'][0]\n"
            "print(d.state(), d.SubreflectorSource, w)\n",
            env,
        )
        # the database's properties win over the command line's defaults: the registered store
        assert out.split() == ["MetrologyMonitor", "ON", "fused", "true"]
    finally:
        log = _stop(server) if server is not None else ""
        _stop(db)
        writer.close()
    assert "Traceback" not in log, log


def _read_port(proc: subprocess.Popen, timeout_s: float) -> int:
    """The port the database server prints on stderr (``--print-host-port``)."""
    found: list[int] = []

    def scan():
        for line in proc.stderr:
            m = re.search(r"port=(\d+)", line)
            if m:
                found.append(int(m.group(1)))
                return

    th = threading.Thread(target=scan, daemon=True)
    th.start()
    th.join(timeout_s)
    if not found:
        raise AssertionError(f"the TANGO database server did not start within {timeout_s} s")
    return found[0]
