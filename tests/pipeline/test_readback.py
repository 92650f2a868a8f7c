"""The hexapod's readback (the ``actuators`` stream): the command in force, from the hexapod.

A PSD frame measures the subreflector with whatever strut lengths were in force; the FBG
chain measures the fixed platform, and its subreflector estimate composes that motion
with those lengths. Live, the twin asks the pipeline for its command; a replay has only
the recorded readings, so without the readback it must assume its own commands were in
force, and the two estimates part as soon as the recorded commands differ from them.
"""

from __future__ import annotations

import asyncio
import json

import numpy as np
import pytest

from antenna_metrology.config import load_example
from antenna_metrology.pipeline.chains import Pipeline
from antenna_metrology.pipeline.twin_source import TwinSource

T0 = 1_765_000_000.0003


def _rows(t, changes):
    changes = np.atleast_2d(np.asarray(changes, dtype=float))
    cols = {f"l{i + 1}_mm": changes[:, i].copy() for i in range(6)}
    n = len(t)
    cols.update(t_s=np.asarray(t, dtype=float), seq=np.arange(n), source=np.full(n, "hx", object))
    return {"actuators": cols}


@pytest.fixture(scope="module")
def cfg():
    return load_example("telescope-110m")


def test_readback_rows_give_the_command_in_force_at_their_times(cfg):
    pipe = Pipeline.from_config(cfg)
    hx = pipe.hexapod
    c = np.array([0.12, -0.05, 0.03, 0.0, -0.2, 0.07])
    pipe.step(_rows([T0, T0 + 1.0, T0 + 2.0, T0 + 3.0], [np.zeros(6), c, c, np.zeros(6)]))
    s2f0 = hx.subreflector2platform_nominal
    # a row's lengths are in force for readings later than its t_s, until the next row
    np.testing.assert_array_equal(pipe._in_force_at(T0 + 0.5), s2f0)
    np.testing.assert_array_equal(pipe._in_force_at(T0 + 1.0), s2f0)
    # the pose in force has exactly those strut lengths: inverse kinematics (a closed
    # form, not the Newton iteration that found the pose) gives them back; the forward
    # kinematics stops at 1e-12 mm, the round trip seen to 3e-13 mm
    for t in (T0 + 1.5, T0 + 2.5):
        got = hx.lengths(pipe._in_force_at(t)) - hx.nominal_lengths
        np.testing.assert_allclose(got, c, rtol=0, atol=1e-11)
    np.testing.assert_array_equal(pipe._in_force_at(T0 + 3.5), s2f0)
    # asking for the command (the twin does at every drain) no longer sets it: the
    # readback says when a command took effect
    hist = json.dumps(pipe._force_hist)
    pipe.applied_command()
    assert json.dumps(pipe._force_hist) == hist
    # the state keeps it across a restart
    again = Pipeline.from_config(cfg, state=json.loads(json.dumps(pipe.state())))
    assert again._readback
    np.testing.assert_array_equal(again._in_force_at(T0 + 3.5), s2f0)


def test_an_implausible_readback_is_refused_and_said(cfg):
    pipe = Pipeline.from_config(cfg)
    hx = pipe.hexapod
    beyond = np.zeros(6)
    beyond[2] = hx.stroke_mm + 1.0  # 1 mm past the stroke (telescope-110m: 100 mm, which
    # binds before strut_max_mm, 150 mm above the nominal length)
    st = pipe.step(_rows([T0, T0 + 1.0, T0 + 1.5], [np.zeros(6), beyond, beyond]))
    ev = [e for e in st.events if e[2] == "hexapod" and e[1].startswith("fault")]
    assert len(ev) == 1 and ev[0][1] == "fault-detected"  # once for the run of bad rows
    assert ev[0][0] == T0 + 1.0 and ev[0][3]["kind"] == "implausible-readback"
    assert ev[0][3]["change_mm"][2] == beyond[2]
    assert ev[0][3]["why"] == "strut L3: change +101 mm beyond stroke_mm 100 mm"
    # the lengths in force stay the last plausible ones; the chain says so
    np.testing.assert_array_equal(pipe._in_force_at(T0 + 2.0), hx.subreflector2platform_nominal)
    assert pipe._readback_bad == 2
    assert pipe.step({}).snapshot["chains"]["hexapod"] != "ok"
    # no pose at all: NaN (a file refuses it; a bridge's bug must not pass either)
    assert "not a number" in pipe._readback_pose(np.full(6, np.nan))[1]
    # the state keeps the fault; the next plausible row ends it
    again = Pipeline.from_config(cfg, state=json.loads(json.dumps(pipe.state())))
    st = again.step(_rows([T0 + 3.0], [np.zeros(6)]))
    gone = [e for e in st.events if e[1] == "fault-gone" and e[2] == "hexapod"]
    assert len(gone) == 1 and gone[0][3]["since_s"] == T0 + 1.0


def _record(cfg, seconds):
    """The twin closed-loop with a pipeline stepping every 20 ms (as the monitor does):
    the readings of every stream, per drain."""
    now = [T0]
    pipe = Pipeline.from_config(cfg)
    twin = TwinSource.from_config(
        cfg, clock=lambda: now[0], pipeline=pipe, elevation_limits_deg=(85.0, 90.0), pause_s=1.0
    )
    asyncio.run(twin.start())
    drains = []
    for _ in range(round(seconds / 0.02)):
        now[0] += 0.02
        a = twin.drain_batch()
        pipe.step(a.readings, truth=a.truth)
        drains.append(a.readings)
    return drains


def _replay(cfg, drains, *, batch, streams):
    """A fresh pipeline fed the recorded readings ``batch`` drains at a time (a replay)."""
    pipe = Pipeline.from_config(cfg)
    fusion = []
    for i in range(0, len(drains), batch):
        part = drains[i : i + batch]
        cols = {}
        for s in streams:
            got = [d[s] for d in part if s in d]
            if got:
                cols[s] = {k: np.concatenate([g[k] for g in got]) for k in got[0]}
        fusion += _fused(pipe.step(cols))
    # a step of less than an FBG feed (0.1 s) leaves the windows its feed made ready to
    # the next step: one without data stands for the next batch of a live run
    return fusion + _fused(pipe.step({}))


def _fused(st):
    if "subreflector_poses" not in st.outputs:
        return []
    sp = st.outputs["subreflector_poses"]
    return list(
        zip(sp["fusion"].tolist(), sp["chi2"].tolist(), sp["fbg_dt_s"].tolist(),
            sp["t_s"].tolist(), strict=True)
    )  # fmt: skip


@pytest.fixture(scope="module")
def drains(cfg):
    return _record(cfg, 8.0)


def test_a_replay_with_the_readback_fuses_what_the_live_run_fused(cfg, drains):
    assert sum("actuators" in d for d in drains) >= 40  # the struts moved (a row per change)
    base = ("spots", "wavelengths", "temperatures", "encoders")
    with_rb = _replay(cfg, drains, batch=50, streams=(*base, "actuators"))
    without = _replay(cfg, drains, batch=50, streams=base)
    f1 = np.array([f for f, *_ in with_rb])
    f0 = np.array([f for f, *_ in without])
    fused = f1 == "ok"
    # with the lengths in force the two estimates agree as the live run's do: every
    # frame fused (observed: all 76);
    # the agreement's chi2 (6 dof) has its expected mean (observed 5.3 over 76 frames) ...
    assert (f1 == "inconsistent").sum() == 0
    assert fused.mean() > 0.9
    chi2 = np.array([c for f, c, *_ in with_rb if f == "ok"])
    # 6 +- 5 standard errors of a mean of 76 chi2(6) draws (sqrt(12 / 76) = 0.40)
    assert 4.0 < chi2.mean() < 8.0
    # ... without it, the replay's own commands stand for those of the recording, and
    # the estimates part within seconds (observed: 76 % of the frames inconsistent)
    assert (f0 == "inconsistent").mean() > 0.3


def test_a_replay_fuses_the_same_frames_whatever_its_batches(cfg, drains):
    # a flat-out replay steps whole chunks (1.8 s of a recorded hour); the FBG windows
    # solved in one such batch (18) had pushed those of the frames still waiting from the
    # batch before out of a 16-window buffer: 16 % of a replayed hour's frames came out
    # "single" (PSD only), the rest sometimes fused with a window 0.1 s away instead of
    # 0.05 s. The frames, their windows (fbg_dt_s) and statuses must not depend on the
    # batching; their numbers only through the order of sums (strain windows: 1e-19)
    streams = ("spots", "wavelengths", "temperatures", "encoders", "actuators")
    runs = [_replay(cfg, drains, batch=b, streams=streams) for b in (5, 50, 125, 400)]
    ref = runs[0]
    assert len(ref) >= 70 and all(f == "ok" for f, *_ in ref)
    for other in runs[1:]:
        assert [(f, dt, t) for f, _, dt, t in other] == [(f, dt, t) for f, _, dt, t in ref]
        np.testing.assert_allclose([c for _, c, *_ in other], [c for _, c, *_ in ref], rtol=1e-9)
