"""The monitor's pipeline (pipeline.chains) driven by the live twin on an injected clock.

Runs are short (a few simulated seconds of telescope-110m at the default rates,
a 85-90 deg scan so the forward model's grid is 3 PyNite solves) and seeded; each
is shared by the tests that look at it.
"""

from __future__ import annotations

import asyncio
import json
import math
import subprocess
import sys

import numpy as np
import pytest
from scipy import stats

from antenna_metrology.config import load_example
from antenna_metrology.errors import InputError
from antenna_metrology.io.formats import SCHEMAS
from antenna_metrology.pipeline.chains import OUTPUT_STREAMS, STATE_KEY, Pipeline
from antenna_metrology.pipeline.twin_source import TwinSource

T0 = 1_765_000_000.0003
SECONDS = 6.0
FAULT_AT = 3.0


class Clock:
    def __init__(self, t: float = T0):
        self.t = t

    def __call__(self) -> float:
        return self.t


def drive(cfg, seconds=SECONDS, *, enabled=True, faults=(), cut=None, pipe_kw=None, **twin_kw):
    """Twin -> Pipeline.step every 20 ms; returns the outputs per stream, events, snapshot.

    ``cut``: after that many seconds, the pipeline is rebuilt from its state (JSON
    round trip) at the next batch that leaves no FBG rows waiting.
    """
    clock = Clock()
    pipe = Pipeline.from_config(cfg, enabled=enabled, **(pipe_kw or {}))
    twin_kw.setdefault("elevation_limits_deg", (85.0, 90.0))
    twin_kw.setdefault("pause_s", 1.0)
    twin = TwinSource.from_config(cfg, clock=clock, pipeline=pipe, faults=faults, **twin_kw)
    asyncio.run(twin.start())
    outs: dict[str, list] = {}
    events, truth_sub = [], []
    cut_done = None
    for k in range(round(seconds / 0.02)):
        clock.t += 0.02
        a = twin.drain_batch()
        if a.truth and "poses" in a.truth:
            truth_sub.append(a.truth["poses"]["subreflector_displacement"])
        st = pipe.step(a.readings, truth=a.truth, now_s=clock.t)
        for name, cols in st.outputs.items():
            outs.setdefault(name, []).append(cols)
        events += st.events
        if cut is not None and cut_done is None and k * 0.02 >= cut and not pipe._fbg_buf:
            state = json.loads(json.dumps(pipe.state()))
            pipe = Pipeline.from_config(cfg, state=state, enabled=enabled, **(pipe_kw or {}))
            twin.pipeline = pipe
            cut_done = clock.t
    joined = {n: {c: np.concatenate([p[c] for p in v]) for c in v[0]} for n, v in outs.items()}
    return {
        "out": joined,
        "events": events,
        "snapshot": st.snapshot,
        "truth_sub": np.concatenate(truth_sub),
        "pipe": pipe,
        "cut_t": cut_done,
    }


@pytest.fixture(scope="module")
def cfg():
    return load_example("telescope-110m")


@pytest.fixture(scope="module")
def clean(cfg):
    return drive(cfg)


@pytest.fixture(scope="module")
def off(cfg):
    return drive(cfg, enabled=False)


@pytest.fixture(scope="module")
def stuck(cfg):
    return drive(cfg, enabled=False, faults=[("stuck", "leg1-a", FAULT_AT, None)])


def test_output_streams_in_schemas():
    for name, schema in OUTPUT_STREAMS.items():
        assert SCHEMAS[name] is schema
        assert schema.columns[0].name in ("t_s", "frame")


def test_rows_have_every_column_and_a_status(clean):
    for name, cols in clean["out"].items():
        for c in OUTPUT_STREAMS[name].columns:
            assert c.name in cols, (name, c.name)
        if "status" in cols:  # the twin's truth has none
            assert np.all(cols["status"] != "")
        d = np.diff(cols["t_s"])
        if OUTPUT_STREAMS[name].key == ("t_s",):
            assert np.all(d > 0), name  # time order, no repeats
        else:  # one row per grating and window
            assert np.all(d >= 0), name


def test_strain_windows_one_row_per_strain_grating_and_the_stuck_one_marked(stuck, cfg):
    sw = stuck["out"]["strain_windows"]
    legs = {s.name: s.leg for s in cfg.fbg.sensors}
    assert set(sw["sensor"]) == set(legs)  # strain gratings only, no thermometers
    assert all(legs[s] == g for s, g in zip(sw["sensor"], sw["leg"], strict=True))
    mine = sw["sensor"] == "leg1-a"
    late = sw["t_s"] > sw["t_s"][0] + FAULT_AT + 1.0
    assert np.all(sw["status"][mine & late] == "stuck")
    assert np.all(np.isnan(sw["strain"][mine & late]))
    assert np.all(sw["status"][~mine & late] == "ok")


def test_twin_truth_is_stored_at_its_rate(clean):
    t = clean["out"]["twin_truth"]["t_s"]
    # 10 Hz (TRUTH_RATE_HZ), to the rounding of Unix times (2e-7 s near 1.8e9 s)
    np.testing.assert_allclose(np.diff(t), 0.1, atol=1e-6)


@pytest.mark.parametrize("quantity", ["psd", "platform", "subreflector"])
def test_estimates_agree_with_the_truth_within_sigma(clean, quantity):
    # mean of z^2 = ((estimate - truth) / sigma)^2 over n rows per component; if the
    # sigma is right it is chi2(n)/n (rows nearly independent: white noise per frame or
    # 100 ms window). Bound: the 0.999 quantile. Observed (seed 0): psd 0.6-1.2,
    # platform 0.5-0.8, subreflector 0.7-1.2 for n ~ 55
    c = clean["snapshot"]["comparison"][quantity]
    n = c["n"]
    assert n >= 40
    bound = stats.chi2.ppf(0.999, n) / n
    z2 = np.asarray(c["z2_mean"])
    assert np.all(z2 < bound), (quantity, z2, bound)
    # and not grossly pessimistic either (sigma more than 3x too large: z2 < 1/9)
    assert np.all(z2 > 1 / 9), (quantity, z2)


def test_elevation_follows_the_encoders(clean):
    c = clean["snapshot"]["comparison"]["elevation_deg"]
    # D's count is 360/2^26.. deg-scale; observed RMS 7e-5 deg (the scale's eccentricity)
    assert c["rms"][0] < 5e-4
    el = clean["out"]["elevation"]
    assert np.all(el["status"] == "no-data")  # a 6 s run never covers the correction's arc
    assert np.all(np.isnan(el["correction_deg"]))


def test_fusion_of_psd_and_fbg(clean):
    s = clean["out"]["subreflector_poses"]
    fused = s["fusion"] == "ok"
    # every PSD frame finds an FBG window within 0.1 s once both run (the first ~0.3 s: not)
    assert fused.mean() > 0.9
    assert np.all(np.abs(s["fbg_dt_s"][fused]) <= 0.1 + 1e-9)
    assert np.all(s["estimate"][fused] == "fused")
    # fused sigma at most the PSD's (information adds)
    p = clean["out"]["psd_poses"]
    assert np.nanmedian(s["z_sigma_mm"][fused]) <= np.nanmedian(p["z_sigma_mm"]) + 1e-12
    snap = clean["snapshot"]
    assert snap["subreflector"]["from"] == "fused" and snap["subreflector"]["status"] == "ok"
    assert snap["chains"] == {"psd": "ok", "fbg": "ok", "hexapod": "ok", "encoders": "ok"}


def test_corrections_move_the_subreflector_toward_nominal(clean, off):
    # the true subreflector displacement (mm) over the last second: uncorrected it rides
    # the sagging platform (observed 1.75 mm at 88.5 deg); corrected it lags by what the
    # 0.5 mm/s strut rate limit cannot follow while the scan moves (observed 0.21 mm)
    last = slice(-100, None)
    on_mm = np.abs(clean["truth_sub"][last, :3]).max()
    off_mm = np.abs(off["truth_sub"][last, :3]).max()
    assert off_mm > 1.0
    assert on_mm < 0.25 * off_mm
    # at rest (the first second, at the top) the corrected subreflector is at nominal
    # within a few PSD sigma (0.3 um x, y; 4.5 um z) and the dead band (5 um)
    assert np.abs(clean["truth_sub"][60:100, :3]).max() < 0.05
    assert np.all(off["out"]["struts"]["applied"] == 0)
    assert clean["snapshot"]["struts"]["applied"] is True
    # disabled: the commander computes targets, nothing is applied (the twin at nominal)
    assert np.all(off["out"]["struts"]["command"] != "moved")
    assert off["pipe"].applied_command() is None
    assert clean["pipe"].applied_command() is not None


def test_stuck_grating_degrades_only_what_depends_on_it(off, stuck):
    t_f = T0 + FAULT_AT
    plat = stuck["out"]["platform_poses"]
    after = plat["t_s"] > t_f + 0.2
    assert np.all(plat["status"][after] == "degraded")
    assert np.all(plat["excluded"][after] == "leg1-a")
    assert np.all(plat["status"][plat["t_s"] < t_f - 0.1] == "ok")
    sub = stuck["out"]["subreflector_poses"]
    assert np.all(sub["status"][sub["t_s"] > t_f + 0.3] == "degraded")
    # the PSD poses and the elevation: identical to the clean run (same readings)
    for name in ("psd_poses", "elevation"):
        a, b = off["out"][name], stuck["out"][name]
        for col in ("t_s", "x_mm", "elevation_deg", "status"):
            if col in a:
                np.testing.assert_array_equal(a[col], b[col])
    kinds = [(e[1], e[2]) for e in stuck["events"]]
    assert ("fault-injected", "twin") in kinds
    det = [e for e in stuck["events"] if e[1] == "fault-detected" and e[2] == "fbg"]
    assert det and det[0][3] == {"sensor": "leg1-a", "kind": "stuck"}
    assert t_f <= det[0][0] <= t_f + 0.2  # the first whole window after it
    snap = stuck["snapshot"]
    assert snap["chains"]["fbg"] == "degraded"
    assert snap["chains"]["psd"] == "ok" and snap["chains"]["encoders"] == "ok"
    # still measured within its (larger) sigma without the grating; bound as above
    c = snap["comparison"]["platform"]
    assert np.all(np.asarray(c["z2_mean"]) < stats.chi2.ppf(0.999, c["n"]) / c["n"])


def test_resume_from_state_gives_the_same_outputs(cfg, clean):
    got = drive(cfg, cut=3.0)
    t_cut = got["cut_t"]
    assert t_cut is not None
    for name, a in clean["out"].items():
        b = got["out"][name]
        assert len(a["t_s"]) == len(b["t_s"]), name
        for col, va in a.items():
            if va.dtype.kind == "f":
                np.testing.assert_allclose(b[col], va, rtol=1e-9, atol=1e-12, err_msg=name + col)
            else:
                np.testing.assert_array_equal(b[col], va, err_msg=name + col)


def test_state_is_json_and_small(clean):
    st = clean["pipe"].state()
    text = json.dumps(st)
    assert len(text) < 200_000  # observed 45 kB: bounded by the windows kept, not the run
    assert isinstance(st[STATE_KEY], str)


def test_commands(cfg):
    pipe = Pipeline.from_config(cfg)
    assert pipe.command("apply_corrections", enabled=False)["enabled"] is False
    assert pipe.applied_command() is None
    assert pipe.command("apply_corrections", enabled=True)["was"] is False
    assert np.allclose(pipe.applied_command(), 0.0)  # ramps from nominal
    r = pipe.command("reset_reference")
    assert r["ok"] and any("encoder" in x for x in r["reset"])
    with pytest.raises(InputError, match="unknown command"):
        pipe.command("launch")
    with pytest.raises(InputError, match="enabled"):
        pipe.command("apply_corrections", enabled="yes")


def test_elevation_correction_once_the_arc_is_covered(cfg):
    # encoders (and the hexapod) only: a 3 deg/s scan 60-90 deg, 1 s rests: both
    # directions covered after ~21 s; the correction is then the bearing error D - C
    enc_only = cfg.model_copy(update={"fbg": None, "psd": None})
    got = drive(
        enc_only,
        seconds=26.0,
        elevation_limits_deg=(60.0, 90.0),
        speed_deg_s=3.0,
        pipe_kw={"encoder_block_s": 5.0, "correction_min_span_deg": 25.0},
    )
    el = got["out"]["elevation"]
    ok = el["status"] == "ok"
    assert ok.any(), got["snapshot"]["elevation"]
    c = got["snapshot"]["comparison"]["correction_deg"]
    # the correction against the true D - C error: its mean differs by D's own scale
    # eccentricity at the reference rest (observed 6.6e-5 deg; the truth's D - C is of the
    # mechanism alone), so compared about the mean: within 3 of the fit's residual RMS
    # sigma (observed 1.5e-6 deg against 6.2e-7: 2 harmonics on a 30 deg arc)
    assert abs(c["mean"][0]) < 2e-4, c
    assert c["std"][0] < 3 * c["mean_sigma"][0], c


@pytest.mark.slow
def test_monitor_cli_end_to_end_then_export(tmp_path):
    from importlib.resources import files

    cfg_path = str(files("antenna_metrology.config") / "examples" / "telescope-110m.toml")
    store = tmp_path / "m.db"
    cmd = [sys.executable, "-m", "antenna_metrology.cli.main"]
    run = [*cmd, "monitor", cfg_path, "--source", "twin", "--duration", "3", "--json"]
    r = subprocess.run([*run, "--store", str(store)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    doc = json.loads(r.stdout)
    for name in OUTPUT_STREAMS:
        assert doc["outputs"].get(name, 0) > 0, name
    out = tmp_path / "sub.parquet"
    r = subprocess.run(
        [*cmd, "export", str(store), "--stream", "subreflector_poses", "-o", str(out)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    import pyarrow.parquet as pq

    t = pq.read_table(out)
    assert t.num_rows == doc["outputs"]["subreflector_poses"]
    assert "fusion" in t.column_names


def test_thermometer_compensated_fbg_gives_platform_poses():
    """seed-fbg-lab compensates with thermometers (1 Hz): a new user found no FBG output at
    all because the pipeline never read the temperatures stream."""
    import asyncio

    import antenna_metrology as am
    from antenna_metrology.pipeline.chains import Pipeline
    from antenna_metrology.pipeline.twin_source import TwinSource

    cfg = am.load_example("seed-fbg-lab")
    pipe = Pipeline.from_config(cfg)
    clock = [1.8e9]
    src = TwinSource.from_config(cfg, pipeline=pipe, clock=lambda: clock[0], seed=1)
    asyncio.run(src.start())
    rows = 0
    for _ in range(300):  # 6 s of data
        clock[0] += 0.02
        a = src.drain_batch()
        step = pipe.step(a.readings, truth=a.truth, now_s=clock[0])
        rows += len(step.outputs.get("platform_poses", {}).get("t_s", ()))
    # 100 ms windows: none before the first thermometer reading (no extrapolation), and
    # the last second waits for the next one: about 40 of the 60 (observed 38)
    assert rows >= 30


def test_a_dark_psd_detector_is_reported_lost_and_degrades_only_the_psd(cfg):
    from antenna_metrology.pipeline.chains import PSD_LOST_FRAMES

    r = drive(cfg, enabled=False, faults=[("lost", "psd1", FAULT_AT, 1.5)])
    ev = [(t, k, s, d) for t, k, s, d in r["events"] if s == "psd" and k.startswith("fault")]
    det = [e for e in ev if e[1] == "fault-detected" and e[3].get("sensor") == "psd1"]
    gone = [e for e in ev if e[1] == "fault-gone" and e[3].get("sensor") == "psd1"]
    assert len(det) == 1 and det[0][3] == {"sensor": "psd1", "kind": "lost", "frames": 5}
    assert len(gone) == 1 and gone[0][0] > det[0][0]
    t0 = r["out"]["psd_poses"]["t_s"][0]
    # detected after PSD_LOST_FRAMES frames at the twin's 10 Hz, gone when the fault ends
    assert det[0][0] - (t0 + FAULT_AT) == pytest.approx(PSD_LOST_FRAMES * 0.1, abs=0.15)
    assert gone[0][0] - (t0 + FAULT_AT + 1.5) == pytest.approx(0.0, abs=0.15)
    changes = [d for t, k, s, d in r["events"] if k == "status" and s == "psd"]
    assert {"from": "ok", "to": "degraded"} in changes and changes[-1]["to"] == "ok"
    fbg = [d for t, k, s, d in r["events"] if k == "status" and s == "fbg"]
    assert all(d["to"] == "ok" for d in fbg if d["from"] is not None)  # only the start-up


def test_reset_reference_is_refused_away_from_the_zenith_or_while_moving(cfg):
    """The FBG reference wavelengths are the structure at the zenith, at rest: a reset at
    60 deg would make that attitude's sag every later pose's bias (seen in a review: a
    reset while moving left gratings excluded and poses biased for the rest of the run)."""
    pipe = Pipeline.from_config(cfg)
    t = np.arange(0.0, 2.0, 0.1)
    pipe._el_recent.extend((ti, 60.0) for ti in t)
    with pytest.raises(InputError, match=r"elevation 60\.000 deg, at rest"):
        pipe.command("reset_reference")
    pipe._el_recent.clear()
    pipe._el_recent.extend((ti, 89.95 + 0.02 * ti) for ti in t)  # near the zenith, moving
    with pytest.raises(InputError, match="moving"):
        pipe.command("reset_reference")
    pipe._el_recent.clear()
    pipe._el_recent.extend((ti, 89.97) for ti in t)  # within 0.1 deg of the zenith, at rest
    assert pipe.command("reset_reference")["ok"]


def test_a_stored_state_with_no_data_time_resumes(cfg):
    """A pipeline that never saw data has t_data -inf, which a JSON state keeps as null
    (a replay of spots only, restarted): it resumes instead of failing on float(None)."""
    st = json.loads(Pipeline.from_config(cfg).state()[STATE_KEY])
    st["t_data"] = None
    pipe = Pipeline.from_config(cfg, state={STATE_KEY: st})
    assert pipe._t_data == -math.inf


def test_encoder_lane_results_apply_at_a_data_time_whatever_the_batches(cfg):
    # the block analysis and the refit run in the encoder lane's thread; what they give
    # takes effect at the block's last sample's data time + encoder_apply_delay_s, so
    # the elevation rows are the same bit for bit: in the lane or inline, in 20 ms or
    # 1 s batches (a batch that reaches that time waits for the lane)
    from antenna_metrology.pipeline.sources import concat_columns

    enc_only = cfg.model_copy(update={"fbg": None, "psd": None, "hexapod": None})
    clock = Clock()
    twin = TwinSource.from_config(
        enc_only, clock=clock, elevation_limits_deg=(60.0, 90.0), speed_deg_s=3.0, pause_s=1.0
    )
    asyncio.run(twin.start())
    drains = []
    for _ in range(round(26.0 / 0.02)):
        clock.t += 0.02
        drains.append(twin.drain_batch().readings["encoders"])

    def run(lane, per_batch):
        pipe = Pipeline.from_config(
            enc_only,
            encoder_lane=lane,
            encoder_block_s=5.0,
            correction_min_span_deg=25.0,
        )
        rows, events = [], []
        for k in range(0, len(drains), per_batch):
            st = pipe.step({"encoders": concat_columns(drains[k : k + per_batch])})
            if "elevation" in st.outputs:
                rows.append(st.outputs["elevation"])
            events += st.events
        el = {c: np.concatenate([r[c] for r in rows]) for c in rows[0]}
        return el, [e for e in events if e[1] == "encoder-issue"], pipe

    ref, ref_ev, pipe = run(False, 1)
    ok = ref["status"] == "ok"
    assert ok.any()  # the correction was fitted within the run (observed from 22.1 s)
    # it takes effect at a block's end + 1 s: never in the first block's 6 s
    t_first_ok = ref["t_s"][ok][0]
    assert t_first_ok - T0 > 5.0 + pipe.encoder_apply_delay_s
    for lane, per_batch in ((True, 1), (True, 50), (False, 50)):
        got, ev, _ = run(lane, per_batch)
        for c in ref:
            np.testing.assert_array_equal(got[c], ref[c], err_msg=f"{c} {lane} {per_batch}")
        assert ev == ref_ev


def test_warm_up_compiles_the_tracker_before_the_first_batch():
    """numba compiles at a kernel's first call: a fresh checkout's first PSD frame took
    5.7 s inside a batch; warm_up makes that call (in a fresh interpreter: a test process
    may have compiled it already)."""
    pytest.importorskip("numba")
    code = (
        "from antenna_metrology.config import load_example\n"
        "from antenna_metrology.pipeline.chains import Pipeline\n"
        "from antenna_metrology.psd import _kernel\n"
        "p = Pipeline.from_config(load_example('telescope-110m'), compiled_tracker=True)\n"
        "before = len(_kernel._lm_frames.signatures)\n"
        "assert p.warm_up()\n"
        "print(before, len(_kernel._lm_frames.signatures), len(p.state()))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    before, after, _ = map(int, r.stdout.split())
    assert before == 0 and after >= 1
