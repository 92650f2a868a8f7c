"""init="track": each frame from the previous frame's pose, with its fallbacks."""

from __future__ import annotations

import numpy as np
import pytest

from antenna_metrology.frames import compose
from antenna_metrology.psd import SpotFrames, simulate_spots, solve_poses
from antenna_metrology.psd import lm as lm_module
from antenna_metrology.psd.solve import _solve_poses

OPTS = {
    "method": "ml",
    "start": None,
    "fixed": (),
    "prior_mean": None,
    "prior_sigma": None,
    "bad_input": None,
    "search_range": (50.0, 10.0),
    "max_iter": 50,
    "p_value_min": None,
    "max_rejected": 2,
    "propagate_sigma": True,
    "track_from": None,
}


@pytest.fixture(params=["numpy", "compiled"])
def path(request, monkeypatch):
    """Both LM paths: numpy (numba off) and the compiled kernel (loaded up front)."""
    from antenna_metrology import _compiled

    if request.param == "numpy":
        monkeypatch.setattr(_compiled, "_HAVE", False)
    elif not lm_module.prefer_compiled(10**9):
        pytest.skip("numba not installed (the 'fast' extra)")
    return request.param


def _walk(layout, n, seed=1, noise_um=None, frame=None):
    """A slow random walk of the body (0.05 mm, 5e-4 deg per frame) and its spots."""
    rng = np.random.default_rng(seed)
    steps = np.column_stack([rng.normal(0, 0.05, (n, 3)), rng.normal(0, 5e-4, (n, 3))])
    truth = compose(layout.body_nominal, np.cumsum(steps, 0))
    cols = simulate_spots(layout, truth, np.arange(n) * 0.1, noise_um=noise_um, seed=seed)
    if frame is not None:
        cols["frame"] = np.asarray(frame)[cols["frame"]]
    return SpotFrames.from_columns(layout, cols), truth


def _track(layout, frames, **extra):
    return _solve_poses(layout, frames, init="track", **{**OPTS, **extra})


def _sigma(res):
    return np.sqrt(np.diagonal(res.covariance_mm_deg, axis1=1, axis2=2))


def _assert_as_rigid(track, rigid, sigma_rtol=1e-6):
    np.testing.assert_array_equal(track.status, rigid.status)
    np.testing.assert_array_equal(track.rejected, rigid.rejected)
    # each solve stops when its Newton decrement is below 1e-8 (a step of 1e-4
    # sigma): two converged solves of one minimum agree to a small part of sigma
    # (observed 2e-5 sigma on 300 frames)
    ok = np.isfinite(rigid.body2antenna).all(1)
    np.testing.assert_array_less(
        np.abs(track.body2antenna[ok] - rigid.body2antenna[ok]), 1e-3 * _sigma(rigid)[ok] + 1e-12
    )
    np.testing.assert_allclose(_sigma(track)[ok], _sigma(rigid)[ok], rtol=sigma_rtol)
    np.testing.assert_allclose(track.chi2[ok], rigid.chi2[ok], rtol=1e-6, atol=1e-9)


def test_clean_data_equals_rigid_init(telescope, path):
    frames, _ = _walk(telescope, 60)
    track, end, fell_back = _track(telescope, frames)
    rigid = solve_poses(telescope, frames, init="rigid")
    assert (rigid.status == "ok").all()
    _assert_as_rigid(track, rigid)
    assert np.flatnonzero(fell_back).tolist() == [0]  # only the first frame
    assert end[1] == frames.frame[-1]
    np.testing.assert_array_equal(end[0], track.body2antenna[-1])
    assert (track.iterations[1:] <= 4).all()  # started a step away from the solution


def test_a_gap_in_frame_numbers_falls_back(telescope, path):
    frame = np.r_[np.arange(10), np.arange(20, 30)]
    frames, _ = _walk(telescope, 20, frame=frame)
    track, _, fell_back = _track(telescope, frames)
    assert np.flatnonzero(fell_back).tolist() == [0, 10]  # frame 0 and frame 20
    _assert_as_rigid(track, solve_poses(telescope, frames, init="rigid"))


def test_track_from_a_previous_call(telescope, path):
    frames, _ = _walk(telescope, 20)
    whole, end, _ = _track(telescope, frames)
    first, mid, _ = _track(telescope, frames[:8])
    rest, end2, fell_back = _track(telescope, frames[8:], track_from=mid)
    assert not fell_back.any()  # frame 8 continues from frame 7
    np.testing.assert_array_equal(np.r_[first.body2antenna, rest.body2antenna], whole.body2antenna)
    np.testing.assert_array_equal(end2[0], end[0])
    # the public function takes the same state
    again = solve_poses(telescope, frames[8:], init="track", track_from=mid)
    np.testing.assert_array_equal(again.body2antenna, rest.body2antenna)


def test_a_jump_beyond_the_tracking_basin_falls_back(experiment, path):
    # seed-psd-experiment (3 beams, one detector): a 1 deg turn about z between
    # frames 1 and 2; LM started from frame 1's pose ends in another minimum
    # (observed: one that puts a spot off the detector, "outside")
    jump = [-0.403, -0.232, 0.348, -0.019, 0.111, -1.069]
    delta = np.zeros((4, 6))
    delta[2:] = jump
    truth = compose(experiment.body_nominal, delta)
    frames = SpotFrames.from_columns(
        experiment, simulate_spots(experiment, truth, np.arange(4) * 0.1, noise_um=0)
    )
    from_previous = solve_poses(experiment, frames[2:3], init="start", start=truth[1])
    assert from_previous.status[0] in ("outside", "poor-fit")  # beyond the basin
    track, _, fell_back = _track(experiment, frames)
    assert np.flatnonzero(fell_back).tolist() == [0, 2]
    assert (track.status == "ok").all()
    np.testing.assert_allclose(track.body2antenna, truth, atol=1e-6)
    # this layout's Fisher matrix is nearly singular (sigma rx 280 deg): there a
    # pose 1e-4 sigma away changes sigma by up to 7e-6 relative (observed)
    _assert_as_rigid(track, solve_poses(experiment, frames, init="rigid"), sigma_rtol=1e-4)


def test_a_bad_frame_falls_back_and_so_does_the_next(telescope, path):
    frames, _ = _walk(telescope, 12)
    frames.uv_mm[5, 2, 0] += 0.5  # one spot 0.5 mm off (hundreds of sigma)
    frames.bad[8] = True  # and a frame the conversion marked bad
    frames.message[8] = "unknown beam 'x' on psd1"
    track, _, fell_back = _track(telescope, frames)
    # 5: its tracked fit is poor; 6: frame 5 had no good pose before the robust
    # re-solve; 9: frame 8 had none at all
    assert np.flatnonzero(fell_back).tolist() == [0, 5, 6, 9]
    assert track.status[8] == "bad-input"
    assert track.status[5] == "ok" and track.rejected[5] != ""  # the robust re-solve
    _assert_as_rigid(track, solve_poses(telescope, frames, init="rigid"))


def test_track_arguments(telescope):
    frames, _ = _walk(telescope, 2)
    from antenna_metrology.errors import InputError

    with pytest.raises(InputError, match="init"):
        solve_poses(telescope, frames, init="follow")
    with pytest.raises(InputError, match="track_from"):
        solve_poses(telescope, frames, init="track", track_from=([0.0] * 5, 3))


def test_numba_is_not_imported_until_a_batch_is_worth_it(telescope, imports_numba):
    # the 10-frame CLI must not pay numba's import and cache loading (docs/psd.md)
    code = (
        "import numpy as np\n"
        "import antenna_metrology.cli.main, antenna_metrology.psd as psd\n"
        "from antenna_metrology import load_example\n"
        "lay = psd.Layout.from_config(load_example('telescope-110m').psd)\n"
        "cols = psd.simulate_spots(lay, np.tile(lay.body_nominal, (10, 1)), np.arange(10.0))\n"
        "psd.solve_poses(lay, cols, init='track')\n"
    )
    assert imports_numba(code) is False
