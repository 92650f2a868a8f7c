"""Chunked processing (PoseProcessor) gives the whole-run result."""

from __future__ import annotations

import numpy as np
import pytest

from antenna_metrology.errors import InputError
from antenna_metrology.frames import compose
from antenna_metrology.psd import (
    PoseProcessor,
    PoseResult,
    SpotFrames,
    simulate_spots,
    solve_chunked,
    solve_poses,
)


def _run(layout, rng, n=23):
    delta = np.column_stack([rng.uniform(-1, 1, (n, 3)), rng.uniform(-0.05, 0.05, (n, 3))])
    truth = compose(layout.body_nominal, delta)
    cols = simulate_spots(layout, truth, np.arange(n) * 0.1, seed=3)
    # two frames the conversion marks bad (an unknown beam), one with too few spots
    cols["beam"][cols["frame"] == 4] = "nope"
    cols["beam"][cols["frame"] == 17] = "nope"
    few = np.flatnonzero(cols["frame"] == 9)[2:]
    cols = {k: np.delete(v, few) for k, v in cols.items()}
    return SpotFrames.from_columns(layout, cols)


def _assert_same(a: PoseResult, b: PoseResult):
    for name in ("status", "message", "frame", "n_spots", "iterations"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    for name in ("body2antenna", "covariance_mm_deg", "rms_mm", "chi2", "t_s"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.alternatives.keys() == b.alternatives.keys()
    for k in a.alternatives:
        np.testing.assert_array_equal(a.alternatives[k], b.alternatives[k])


@pytest.mark.parametrize("init", ["rigid", "start", "track"])
@pytest.mark.parametrize("chunk", [1, 4, 7, 23, 1000])
def test_chunked_equals_whole_run(telescope, rng, chunk, init):
    frames = _run(telescope, rng)
    whole = solve_poses(telescope, frames, init=init)
    assert whole.status[4] == whole.status[17] == "bad-input"
    assert "unknown beam 'nope'" in whole.message[4]
    assert whole.status[9] == "underdetermined"
    _assert_same(solve_chunked(telescope, frames, chunk_frames=chunk, init=init), whole)


@pytest.mark.parametrize("chunk", [1, 2])
def test_alternatives_are_reindexed(table2, chunk):
    # Table 2: every frame has 3 alternative exact solutions (docs/psd.md)
    truth = compose(table2.body_nominal, [[1.0, 0.5, 1.5, 3.0, 2.0, 4.0]] * 3)
    frames = SpotFrames.from_columns(
        table2, simulate_spots(table2, truth, [0.0, 0.1, 0.2], noise_um=0)
    )
    opts = {"start": truth[0], "method": "rigid"}
    whole = solve_poses(table2, frames, **opts)
    assert sorted(whole.alternatives) == [0, 1, 2]
    _assert_same(solve_chunked(table2, frames, chunk_frames=chunk, **opts), whole)
    assert list(whole.as_dict()["alternatives"]) == [0, 1, 2]  # frame numbers


def test_carry_start_follows_a_drift(telescope):
    # a 40 mm drift in 10 steps: from a fixed start (the nominal pose) the late
    # frames are beyond a 10 mm search range; carried from chunk to chunk they are not
    n = 10
    delta = np.zeros((n, 6))
    delta[:, 2] = np.linspace(0.0, 40.0, n)
    truth = compose(telescope.body_nominal, delta)
    frames = SpotFrames.from_columns(
        telescope, simulate_spots(telescope, truth, np.arange(n) * 0.1, noise_um=0)
    )
    opts = {"init": "start", "search_range": (10.0, 1.0)}
    fixed_start = solve_chunked(telescope, frames, chunk_frames=1, **opts)
    assert (fixed_start.status[delta[:, 2] > 10.0] == "outside").all()
    proc = PoseProcessor(telescope, carry_start=True, **opts)
    tracked = proc.process_all(frames, chunk_frames=1)
    assert (tracked.status == "ok").all()
    np.testing.assert_allclose(tracked.body2antenna, truth, atol=1e-8)
    np.testing.assert_allclose(proc.start, truth[-1], atol=1e-8)


@pytest.mark.parametrize("init", ["track", "rigid"])
@pytest.mark.parametrize("split", [1, 9, 16])
def test_state_resumes_where_it_stopped(telescope, rng, init, split):
    import json

    frames = _run(telescope, rng)
    one = PoseProcessor(telescope, init=init)
    whole = one.process_all(frames, chunk_frames=5)
    first = PoseProcessor(telescope, init=init)
    head = first.process_all(frames[:split], chunk_frames=5)
    state = json.loads(json.dumps(first.state()))  # what the service stores
    assert state["frames_done"] == split
    if init == "track":
        assert state["track_frame"] == frames.frame[split - 1]
    second = PoseProcessor(telescope, init=init, state=state)
    tail = second.process_all(frames[split:], chunk_frames=3)
    _assert_same(PoseResult.concatenate([head, tail]), whole)
    assert second.state() == one.state()


def test_bad_state_is_refused(telescope):
    with pytest.raises(InputError, match="state"):
        PoseProcessor(telescope, state={"version": 2})
    bad = {"version": 1, "frames_done": 0, "track_pose": [0.0] * 5, "track_frame": 3, "start": None}
    with pytest.raises(InputError, match="track_pose"):
        PoseProcessor(telescope, state=bad)


def test_processor_arguments(telescope, rng):
    with pytest.raises(InputError, match="method"):
        PoseProcessor(telescope, method="magic")
    with pytest.raises(InputError, match="init"):
        PoseProcessor(telescope, init="magic")
    with pytest.raises(InputError, match="chunk_frames"):
        PoseProcessor(telescope).process_all(_run(telescope, rng), chunk_frames=0)
    with pytest.raises(InputError, match="no results"):
        PoseResult.concatenate([])


@pytest.mark.parametrize("max_poses", [5, 100])
def test_run_summary_equals_the_whole_runs_as_dict(telescope, rng, max_poses):
    from antenna_metrology.psd import RunSummary

    frames = _run(telescope, rng)
    frames.uv_mm[12, 0, 0] += 0.05  # a spot the robust re-solve drops
    proc = PoseProcessor(telescope, init="track")
    parts = [proc.process(frames[s : s + 4]) for s in range(0, len(frames), 4)]
    summary = RunSummary(max_poses=max_poses)
    for part in parts:
        summary.add(part)
    whole = PoseResult.concatenate(parts)
    assert whole.rejected[12] != ""
    # a run of more than max_poses frames has no poses list; the rest is the same
    assert summary.as_dict() == whole.as_dict(max_poses=max_poses)
