"""The twin as a live source (pipeline.twin_source): rates, seq, schemas, truth, faults,
corrections.

Every test drives the twin's clock (no sleeping); the scans are kept narrow so that
the forward model's grid is a few PyNite solves.
"""

from __future__ import annotations

import asyncio
import json

import numpy as np
import pytest

from antenna_metrology.config import load_example
from antenna_metrology.errors import InputError
from antenna_metrology.io.formats import (
    ACTUATORS,
    ENCODER_LOG,
    FBG_WAVELENGTHS,
    SPOTS,
    TEMPERATURES,
)
from antenna_metrology.io.tables import read_table, write_table
from antenna_metrology.pipeline.twin_source import STATE_KEY, TwinSource, fault_events

T0 = 1_765_000_000.0003  # not on any stream's grid
SCHEMAS = {
    "spots": SPOTS,
    "wavelengths": FBG_WAVELENGTHS,
    "temperatures": TEMPERATURES,
    "encoders": ENCODER_LOG,
    "actuators": ACTUATORS,
}


class Clock:
    """A settable clock (Unix s)."""

    def __init__(self, t: float = T0):
        self.t = t

    def __call__(self) -> float:
        return self.t


@pytest.fixture(scope="module")
def cfg():
    return load_example("telescope-110m")


@pytest.fixture(scope="module")
def lab():
    # fbg (with thermometers) and hexapod, no psd or encoders
    return load_example("seed-lab-compensation")


def make(cfg, clock, **kw):
    kw.setdefault("elevation_limits_deg", (85.0, 90.0))
    src = TwinSource.from_config(cfg, clock=clock, **kw)
    asyncio.run(src.start())
    return src


def run(src, clock, until_s, step_s=0.02):
    """Drain every step_s up to until_s (relative to T0); the arrivals concatenated."""
    out: dict[str, list] = {}
    truth: dict[str, list] = {}
    while clock.t < T0 + until_s - 1e-9:
        clock.t = min(clock.t + step_s, T0 + until_s)
        a = src.drain_batch()
        for s, c in a.readings.items():
            out.setdefault(s, []).append(c)
        for k, v in (a.truth or {}).items():
            truth.setdefault(k, []).append(v)
    cat = {  # columns every batch has (a lost encoder channel is absent from some)
        s: {k: np.concatenate([c[k] for c in cs]) for k in cs[0] if all(k in c for c in cs)}
        for s, cs in out.items()
    }
    tru = {s: {k: np.concatenate([c[k] for c in cs]) for k in cs[0]} for s, cs in truth.items()}
    return cat, tru


def test_rates_and_counts_per_stream(cfg):
    clock = Clock()
    src = make(cfg, clock)
    r, truth = run(src, clock, 5.0, step_s=0.037)
    n_gratings = 32 + 4  # strain gratings and FBG temperature gratings of telescope-110m
    assert len(src.grating_names) == n_gratings
    # 5 s at 1 kHz from T0 (off-grid), to T0 + 5 inclusive: 5000 samples each
    assert len(r["wavelengths"]["seq"]) == 5000 * n_gratings
    assert len(r["encoders"]["seq"]) == 5000
    assert set(c for c in r["encoders"] if c.endswith("_counts")) == {
        "a_counts",
        "b_counts",
        "c_counts",
        "d_counts",
    }
    # PSD frames at 10 Hz, each given once its 0.1 s have passed: frames at T0+0.1 .. T0+4.9
    frames = np.unique(r["spots"]["frame"])
    assert len(frames) == 49 and np.all(np.diff(frames) == 1)
    assert len(r["spots"]["seq"]) == 49 * 12  # 12 beams, multiplexed: one reading each
    assert len(truth["poses"]["t_s"]) == 500  # truth at 100 Hz
    assert "temperatures" not in r  # telescope-110m has FBG temperature gratings only
    # the hexapod's readback: nothing applied (no pipeline), so all-zero changes, in force
    # from the start (a row at T0: "after T0"), then at each whole second crossed (5)
    act = r.pop("actuators")
    assert act["t_s"][0] == T0 and np.all(np.diff(act["t_s"]) > 0.9)
    assert len(act["t_s"]) == 6 and all(np.all(act[f"l{i}_mm"] == 0) for i in range(1, 7))
    for c in r.values():
        assert np.all(c["t_s"] > T0) and np.all(c["t_s"] <= T0 + 5.0)
        assert np.all(c["arrived_s"] >= c["t_s"])  # given only once its time has passed
        assert np.all(c["source"] == "twin")
    # the sample grid is absolute Unix time at the stream's rate
    t = np.unique(r["encoders"]["t_s"])
    np.testing.assert_allclose(np.diff(t), 1e-3, atol=1e-6)
    np.testing.assert_allclose(t * 1000.0, np.round(t * 1000.0), atol=1e-3)


def test_thermometers_at_1_hz(lab):
    clock = Clock()
    src = make(lab, clock)
    r, _ = run(src, clock, 5.0, step_s=0.25)
    th = src.thermometer_names
    assert len(th) == 4
    assert len(r["temperatures"]["seq"]) == 5 * len(th)
    # no [psd], no [encoders]; the [hexapod]'s readback
    assert set(r) == {"wavelengths", "temperatures", "actuators"}


def test_seq_continuous_across_drains_and_a_restart(cfg):
    clock = Clock()
    src = make(cfg, clock)
    first, _ = run(src, clock, 3.0, step_s=0.013)
    for c in first.values():
        np.testing.assert_array_equal(c["seq"], np.arange(len(c["seq"])))
    state = src.state()
    assert set(state) == {STATE_KEY}
    # restart 2 s later from the stored state: seq and frames continue, no time repeats
    clock2 = Clock(T0 + 5.0)
    src2 = make(cfg, clock2, state=state)
    second, _ = run_from(src2, clock2, T0 + 8.0)
    for s, c in second.items():
        assert c["seq"][0] == first[s]["seq"][-1] + 1
        np.testing.assert_array_equal(np.diff(c["seq"]), 1)
        assert c["t_s"][0] > first[s]["t_s"][-1]
    assert second["spots"]["frame"][0] == first["spots"]["frame"][-1] + 1
    # the same samples as an uninterrupted twin: the scan, the temperature and the
    # noise depend on absolute time only
    clock3 = Clock()
    src3 = make(cfg, clock3)
    whole, _ = run(src3, clock3, 8.0, step_s=0.5)
    for s in ("wavelengths", "encoders"):
        a, b = second[s], whole[s]
        sel = np.isin(b["t_s"], a["t_s"])
        assert sel.sum() == len(a["t_s"])
        for k in a:
            if k not in ("seq", "arrived_s", "source"):
                np.testing.assert_array_equal(a[k], b[k][sel])


def run_from(src, clock, until_abs_s, step_s=0.02):
    return run(src, clock, until_abs_s - T0, step_s)


def test_readings_follow_the_stream_schemas(cfg, tmp_path):
    clock = Clock()
    src = make(cfg, clock, elevation_limits_deg=(89.0, 90.0))
    r, _ = run(src, clock, 1.0, step_s=0.1)
    assert set(r) == {"wavelengths", "spots", "encoders", "actuators"}
    for s, c in r.items():
        schema = SCHEMAS[s]
        cols = {k: v for k, v in c.items() if schema.column(k) is not None}
        path = write_table(tmp_path / f"{s}.csv", schema, cols)
        back = read_table(path, schema)
        assert len(back) == len(c["seq"])
    assert np.isfinite(r["spots"]["u_mm"]).any()  # near the zenith the PSD sees the beams


def test_wavelengths_match_the_forward_model_at_one_instant(cfg):
    from antenna_metrology.fbg import simulate_readings

    clock = Clock()
    src = make(cfg, clock, noise=False, elevation_limits_deg=(80.0, 90.0), pause_s=1.0)
    r, truth = run(src, clock, 6.0, step_s=0.05)  # going down since T0 + 1
    el = truth["elevation"]
    k = 400  # T0 + 4.0x s: on the way down, an off-grid pitch
    t, pitch, temp = el["t_s"][k], el["pitch_deg"][k], el["temperature_c"][k]
    assert 0.5 < pitch < 5.0 and pitch not in src.pitch_grid_deg
    sim = simulate_readings(src.structure, src.sensors, [pitch], temperature_c=[temp])
    w = r["wavelengths"]
    sel = w["t_s"] == t
    assert list(w["sensor"][sel]) == list(sim.wavelengths["sensor"])
    # the (1, sin, cos) gravity basis is exact for the linear forward model: measured
    # 1e-13 in strain (1e-10 nm); a linear interpolation on the 5 deg grid would err 3e-7
    np.testing.assert_allclose(w["wavelength_nm"][sel], sim.wavelengths["wavelength_nm"], atol=1e-9)
    # and the fixed platform's motion is that of the forward model with thermal expansion,
    # to the FE solution's round-off (x is 0 by symmetry; 5e-9 mm observed, 7e-8 mm the
    # largest over the full 5-90 deg scan)
    np.testing.assert_allclose(
        truth["poses"]["platform_displacement"][k], sim.truth.platform_displacement[0], atol=1e-7
    )


def test_spots_match_simulate_spots_at_the_true_pose(cfg):
    from antenna_metrology.frames import compose
    from antenna_metrology.psd import simulate_spots

    clock = Clock()
    src = make(cfg, clock, noise=False, elevation_limits_deg=(89.0, 90.0), pause_s=0.5)
    r, truth = run(src, clock, 2.0, step_s=0.05)
    sp = r["spots"]
    k_truth = {round(t * 100): i for i, t in enumerate(truth["poses"]["t_s"])}
    n_checked = 0
    for f in np.unique(sp["frame"]):
        rows = sp["frame"] == f
        t_f = sp["t_s"][rows].min()
        disp = truth["poses"]["subreflector_displacement"][k_truth[round(t_f * 100)]]
        body = compose(src.layout.body_nominal, disp)
        ref = simulate_spots(src.layout, body[None], [t_f], noise_um=0.0, frame_period_s=0.1)
        np.testing.assert_array_equal(sp["beam"][rows], ref["beam"])
        np.testing.assert_allclose(sp["u_mm"][rows], ref["u_mm"], atol=1e-12)
        np.testing.assert_allclose(sp["v_mm"][rows], ref["v_mm"], atol=1e-12)
        n_checked += int(np.isfinite(ref["u_mm"]).sum())
    assert n_checked > 100


def test_encoder_counts_decode_to_the_true_elevation_and_errors(cfg):
    clock = Clock()
    src = make(cfg, clock, noise=False, elevation_limits_deg=(80.0, 90.0), pause_s=1.0)
    r, truth = run(src, clock, 4.0, step_s=0.05)
    el = truth["elevation"]
    enc = r["encoders"]
    sel = np.isin(enc["t_s"], el["t_s"])
    assert sel.sum() == len(el["t_s"])
    es = src.encoders
    c = es.channels["c"]
    # C on the shaft end reads E - bearing error, to one count (no delay configured)
    angle_c = enc["c_counts"][sel] * 360.0 / c.counts_per_rev * c.sign
    tol = 360.0 / c.counts_per_rev
    np.testing.assert_allclose(angle_c, el["elevation_deg"] - el["bearing_deg"], atol=tol)
    a = es.channels["a"]
    full = np.int64(1) << np.int64(a.counter_bits)
    want = np.mod(
        np.round(
            (el["elevation_deg"] - el["backlash_deg"]) * es.gears.ratio / 360 * a.counts_per_rev
        ),
        full,
    )
    assert np.abs(enc["a_counts"][sel] - want).max() <= 1
    assert np.ptp(el["elevation_deg"]) > 1.0  # the scan moved
    assert np.all(np.diff(el["elevation_deg"]) <= 1e-12)  # down from the top


def test_noise_is_as_configured_and_seeded(cfg):
    clock, clock0 = Clock(), Clock()
    noisy = make(cfg, clock, seed=3)
    exact = make(cfg, clock0, noise=False)
    r, _ = run(noisy, clock, 2.0, step_s=0.1)
    r0, _ = run(exact, clock0, 2.0, step_s=0.1)
    d_pm = (r["wavelengths"]["wavelength_nm"] - r0["wavelengths"]["wavelength_nm"]) * 1e3
    n = d_pm.size
    # [fbg.noise] wavelength_pm = 1: the sample sigma of n = 72 000 draws is within
    # 5 / sqrt(2 n) = 1.3 % of it (observed 0.998 pm)
    assert abs(d_pm.std() / 1.0 - 1) < 5 / np.sqrt(2 * n)
    assert abs(d_pm.mean()) < 5 / np.sqrt(n)
    again = make(cfg, Clock(), seed=3)
    r2, _ = run(again, again.clock, 2.0, step_s=0.3)
    np.testing.assert_array_equal(
        r2["wavelengths"]["wavelength_nm"], r["wavelengths"]["wavelength_nm"]
    )
    np.testing.assert_array_equal(r2["encoders"]["d_counts"], r["encoders"]["d_counts"])


# one sensor per kind of stream, the six kinds one after another (s after the start)
PLAN = [
    ("stuck", 1.0, 1.0),
    ("spike", 2.5, None),
    ("step", 3.0, 1.0),
    ("drift", 4.0, 1.0),
    ("bitflip", 5.5, None),
    ("lost", 6.0, 1.0),
]


@pytest.mark.parametrize(
    "sensor,stream", [("leg2-c", "wavelengths"), ("psd2", "spots"), ("c", "encoders")]
)
def test_each_fault_shows_in_the_readings(cfg, sensor, stream):
    clock, clock0 = Clock(), Clock()
    kw = {"elevation_limits_deg": (89.0, 90.0), "pause_s": 0.5}
    faulty = make(cfg, clock, faults=[(k, sensor, s, d) for k, s, d in PLAN], **kw)
    clean = make(cfg, clock0, **kw)
    if stream == "encoders":  # drained in its own pattern (check_encoder_faults)
        _, truth = run(faulty, clock, 7.5, step_s=0.25)
        r = r0 = None
    else:
        r, truth = run(faulty, clock, 7.5, step_s=0.1)
        r0, _ = run(clean, clock0, 7.5, step_s=0.1)
    ev = truth["faults"]
    assert sorted(set(ev["kind"])) == sorted(k for k, _, _ in PLAN)
    assert set(ev["sensor"]) == {sensor} and set(ev["stream"]) == {stream}
    assert list(ev["event"]).count("start") == 6
    events = fault_events({"faults": ev})  # as the monitor stores them: JSON-safe
    assert [e[1] for e in events].count("fault-injected") == 6
    json.dumps([e[3] for e in events], allow_nan=False)
    rel = {k: (T0 + s, T0 + s + (d or 0)) for k, s, d in PLAN}
    if stream == "encoders":
        check_encoder_faults(cfg, sensor, rel)
        return
    if stream == "wavelengths":
        sel = r["wavelengths"]["sensor"] == sensor
        t = r["wavelengths"]["t_s"][sel]
        x = r["wavelengths"]["wavelength_nm"][sel]
        x0 = r0["wavelengths"]["wavelength_nm"][sel]
        unit = 1e-3  # pm in nm
        size = {"spike": 200.0, "step": 100.0, "drift": 5.0}
        other = r["wavelengths"]["sensor"] != sensor
        np.testing.assert_array_equal(
            r["wavelengths"]["wavelength_nm"][other], r0["wavelengths"]["wavelength_nm"][other]
        )
    else:
        sel = (r["spots"]["detector"] == sensor) & (r["spots"]["beam"] == "b21")
        t = r["spots"]["t_s"][sel]
        x = r["spots"]["u_mm"][sel]
        x0 = r0["spots"]["u_mm"][sel]
        unit = 1.0
        size = {"spike": 0.5, "step": 0.1, "drift": 0.01}
        other = r["spots"]["detector"] != sensor
        np.testing.assert_array_equal(r["spots"]["u_mm"][other], r0["spots"]["u_mm"][other])
        assert np.isfinite(x0).all()
    d = x - x0
    inside = {k: (t >= a) & (t < b) for k, (a, b) in rel.items()}
    first = {k: int(np.argmax(t >= a)) for k, (a, _) in rel.items()}
    clean_span = ~np.any([m for m in inside.values()], axis=0)
    for k in ("spike", "bitflip"):
        clean_span[first[k]] = False
    np.testing.assert_array_equal(d[clean_span], 0.0)
    m = inside["stuck"]
    assert np.all(x[m] == x[first["stuck"]]) and np.ptp(x0[m]) > 0
    assert d[first["spike"]] == pytest.approx(size["spike"] * unit)
    assert d[first["spike"] + 1] == 0  # one sample
    np.testing.assert_allclose(d[inside["step"]], size["step"] * unit, rtol=1e-9)
    np.testing.assert_allclose(
        d[inside["drift"]],
        size["drift"] * unit * (t[inside["drift"]] - rel["drift"][0]),
        atol=1e-12,
    )
    fb = first["bitflip"]
    assert d[fb] != 0 and np.count_nonzero(d[fb - 1 : fb + 2]) == 1
    assert np.isnan(x[inside["lost"]]).all() and np.isfinite(x0[inside["lost"]]).all()


def check_encoder_faults(cfg, ch, rel):
    # rerun both over the same span with the drains cut so that the lost window is
    # one batch: the batches overlapping it lack the channel, every other is there
    clock, clock0 = Clock(), Clock()
    kw = {"elevation_limits_deg": (89.0, 90.0), "pause_s": 0.5}
    f = make(cfg, clock, faults=[(k, ch, s, d) for k, s, d in PLAN], **kw)
    c = make(cfg, clock0, **kw)
    col = f"{ch}_counts"
    t_all, x_all, x0_all, lost_t = [], [], [], []
    edges = np.arange(0.25, 7.51, 0.25)
    for e in edges:
        clock.t = clock0.t = T0 + e
        a, a0 = f.drain_batch(), c.drain_batch()
        enc, enc0 = a.readings["encoders"], a0.readings["encoders"]
        np.testing.assert_array_equal(enc["d_counts"], enc0["d_counts"])  # others untouched
        if col not in enc:
            lost_t.append(enc["t_s"])
            continue
        t_all.append(enc["t_s"])
        x_all.append(enc[col])
        x0_all.append(enc0[col])
    t, x, x0 = (np.concatenate(v) for v in (t_all, x_all, x0_all))
    lost_t = np.concatenate(lost_t)
    a, b = rel["lost"]
    assert lost_t.min() >= a - 0.25 and lost_t.max() <= b + 0.25 and np.any(lost_t >= a)
    assert not np.any((t >= a) & (t < b))
    d = x - x0
    inside = {k: (t >= s) & (t < e) for k, (s, e) in rel.items()}
    first = {k: int(np.argmax(t >= s)) for k, (s, _) in rel.items()}
    m = inside["stuck"]
    assert np.all(x[m] == x[first["stuck"]])
    assert d[first["spike"]] == 1000
    np.testing.assert_array_equal(d[inside["step"]], 1000)
    drift = np.round(100.0 * (t[inside["drift"]] - rel["drift"][0]))
    np.testing.assert_array_equal(d[inside["drift"]], drift)
    fb = first["bitflip"]
    assert abs(int(d[fb])) == 1 << 20 and np.count_nonzero(d[fb - 1 : fb + 2]) == 1
    quiet = ~np.any(list(inside.values()), axis=0)
    quiet[[first["spike"], fb]] = False
    np.testing.assert_array_equal(d[quiet], 0)


def test_fault_commands_are_checked(cfg):
    src = make(cfg, Clock())
    with pytest.raises(InputError, match="not a sensor"):
        src.inject("stuck", "nope")
    with pytest.raises(InputError, match="kind"):
        src.inject("melt", "leg1-a")
    with pytest.raises(InputError, match="duration"):
        src.inject("step", "psd1", duration_s=-1.0)
    with pytest.raises(InputError, match="bit"):
        src.inject("bitflip", "a", size=40)  # a 32-bit counter
    f = src.inject("drift", "a_counts", start_s=0.5, duration_s=0.5)
    assert (f.sensor, f.stream) == ("a", "encoders")
    clock = src.clock
    clock.t = T0 + 2.0
    src.drain_batch()
    assert src.faults == []  # ended faults are dropped: nothing grows


def test_applied_corrections_move_the_subreflector(cfg):
    from antenna_metrology.hexapod.kinematics import compensation_command

    class Pipe:
        cmd = None

        def applied_command(self):
            return self.cmd

    pipe = Pipe()
    clock = Clock()
    # rest at 90, down to 85 (10 s), rest at 85 from T0 + 11 to T0 + 12
    src = make(cfg, clock, pipeline=pipe, noise=False, pause_s=1.0, temperature_amplitude_k=0.0)
    _, truth = run(src, clock, 11.5, step_s=0.25)
    before = truth["poses"]["subreflector_displacement"][-1]
    disp = truth["poses"]["platform_displacement"][-1]
    assert np.linalg.norm(before[:3]) > 1.0  # pitch 5 deg: the subreflector has sagged (mm)
    hx = src.hexapod
    s2f = compensation_command(hx, src.structure.platform.platform2antenna_nominal, disp)
    pipe.cmd = hx.lengths(s2f) - hx.nominal_lengths
    r, truth = run_from(src, clock, T0 + 11.9, step_s=0.1)
    after = truth["poses"]["subreflector_displacement"]
    # the forward kinematics solves the struts to 1e-12 mm: the subreflector is back
    # at nominal to 1e-9 mm / deg (observed 1e-11)
    np.testing.assert_allclose(after, 0.0, atol=1e-9)
    np.testing.assert_allclose(truth["poses"]["strut_command_mm"][-1], pipe.cmd)
    # a PSD frame is given one period after it was taken, with the command in force then:
    # those taken after the first drain that read the command (at T0 + 11.6, in force
    # since the previous drain, T0 + 11.5) have every beam on its detector; the one
    # taken before (at 11.5, given at 11.6) still sees the sagged subreflector
    frames, first = np.unique(r["spots"]["frame"], return_inverse=True)
    frame_t = np.array([r["spots"]["t_s"][first == i].min() for i in range(frames.size)])
    after_cmd = frame_t[first] > T0 + 11.5  # spots are spread over their frame's period
    assert after_cmd.any() and (~after_cmd).any()
    assert np.isfinite(r["spots"]["u_mm"][after_cmd]).all()
    assert not np.isfinite(r["spots"]["u_mm"][~after_cmd]).all()
    pipe.cmd = None  # corrections withdrawn: sagged again
    _, truth = run_from(src, clock, T0 + 11.95, step_s=0.05)
    np.testing.assert_allclose(truth["poses"]["subreflector_displacement"][-1], before, atol=1e-9)


def test_state_resumes_scan_phase(cfg):
    clock = Clock()
    src = make(cfg, clock, pause_s=1.0)
    run(src, clock, 3.0)
    st = src.state()[STATE_KEY]
    assert st["t0_s"] == T0
    src2 = make(cfg, Clock(T0 + 4.0), state={STATE_KEY: st}, pause_s=1.0)
    assert src2.profile.t0_s == T0


def test_the_monitor_stores_the_twin_and_resumes_its_seq(cfg, tmp_path):
    from antenna_metrology.pipeline.base import Step
    from antenna_metrology.service.monitor import INPUT_STREAMS, Monitor
    from antenna_metrology.service.store import Store

    class Plain:
        def __init__(self):
            self.output_streams = {}

        def step(self, readings, *, truth, now_s):
            return Step(snapshot={"truth_seen": truth is not None})

        def state(self):
            return {}

        def command(self, name, **kw):
            return {"ok": True}

    path = tmp_path / "m.db"
    for _ in range(2):  # a run, then a restart on the same store
        store = Store(path, INPUT_STREAMS)
        state = store.state()
        src = TwinSource.from_config(
            cfg, state=state, pipeline=None, elevation_limits_deg=(89.0, 90.0)
        )
        mon = Monitor(Plain(), [src], store, batch_s=0.02, duration_s=0.4)
        summary = asyncio.run(mon.run())
        assert summary.stopped_by == "duration" and summary.readings["wavelengths"] > 0
        last = store.last_seq()
        stored = store.state()[STATE_KEY]
        for stream in ("wavelengths", "encoders", "spots"):
            # every stored row once, seq 0..n-1 over both runs, and the state agrees
            n = store.count(stream)
            assert last[(stream, "twin")] == n - 1 == stored["seq"][stream]
        assert store.integrity_check() == "ok"
        store.close()
