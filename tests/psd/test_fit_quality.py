"""Issue 10, PSD: fit quality, robust re-solve, plausibility, honest sigma."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.stats import kstest

from antenna_metrology.errors import InputError
from antenna_metrology.frames import compose
from antenna_metrology.psd import (
    PoseResult,
    SpotFrames,
    crlb,
    simulate_spots,
    solve_chunked,
    solve_poses,
)


def _slot_name(layout, frames, k):
    return f"{layout.detector_names[frames.slot_det[k]]}/{layout.beam_names[frames.slot_beam[k]]}"


def _frames(layout, n, seed=1, scale=(1.0, 0.01)):
    rng = np.random.default_rng(seed)
    delta = np.column_stack(
        [rng.uniform(-1, 1, (n, 3)) * scale[0], rng.uniform(-1, 1, (n, 3)) * scale[1]]
    )
    truth = compose(layout.body_nominal, delta)
    cols = simulate_spots(layout, truth, np.arange(n) * 0.1, seed=seed + 10)
    return truth, SpotFrames.from_columns(layout, cols)


def test_p_value_is_calibrated_on_clean_data(telescope):
    # clean frames: the p-value of chi2 on 2 x 12 - 6 = 18 dof is uniform. The
    # quantisation (1 um, in the noise as q^2/12) is not Gaussian, so test with a
    # Kolmogorov-Smirnov p > 1e-3 (observed 0.5) and the false poor-fit rate:
    # binomial(1000, 1e-3), more than 5 has probability 6e-4 (observed 0-1)
    _, frames = _frames(telescope, 1000)
    res = solve_poses(telescope, frames, init="start")
    assert (res.dof == 18).all()
    assert kstest(res.p_value, "uniform").pvalue > 1e-3
    assert (res.p_value < 1e-3).sum() <= 5
    assert (res.status == "ok").all()
    cols = res.columns()
    assert {"chi2", "dof", "p_value", "rejected"} <= set(cols)


def test_outlier_is_rejected_and_the_pose_recovered(telescope):
    truth, frames = _frames(telescope, 20)
    uv = frames.uv_mm.copy()
    uv[:, 4, 1] += 0.020  # 20 um on one spot: ~20 sigma
    bad = SpotFrames(frames.frame, frames.t_s, frames.slot_det, frames.slot_beam, uv,
                     frames.bad, frames.message)  # fmt: skip
    res = solve_poses(telescope, bad)
    name = _slot_name(telescope, frames, 4)
    assert (res.status == "ok").all() and (res.rejected == name).all()
    assert all(name in m and "rejected" in m for m in res.message)
    assert (res.dof == 2 * 11 - 6).all() and (res.p_value >= 1e-3).all()
    # the re-solved pose is within 5 sigma of the truth on every DOF
    err = np.abs(res.body2antenna - truth) / np.concatenate([res.sigma_mm, res.sigma_deg], 1)
    assert err.max() < 5
    # without the robust re-solve the frame is poor-fit and says why
    plain = solve_poses(telescope, bad, max_rejected=0)
    assert (plain.status == "poor-fit").all() and "p = " in plain.message[0]
    doc = plain.as_dict()
    json.dumps(doc, allow_nan=False)
    row = doc["poses"][0]
    assert {"t_s", "sx_mm", "srz_deg", "chi2", "dof", "p_value", "rejected"} <= set(row)
    assert row["p_value"] < 1e-3 and row["t_s"] == frames.t_s[0]


def test_two_outliers_and_not_enough_redundancy(table2, telescope):
    _, frames = _frames(telescope, 5)
    uv = frames.uv_mm.copy()
    uv[:, 1, 0] += 0.03
    uv[:, 7, 1] -= 0.03
    res = solve_poses(telescope, frames.slot_det, frames.slot_beam, uv)
    assert (res.status == "ok").all()
    assert all(len(r.split(";")) == 2 for r in res.rejected)
    # three spots: exactly determined, dof 0, no test (p NaN), stays ok
    sd, sb = table2.all_slots()
    uv3 = table2.predict(table2.body_nominal, sd, sb)[0][None]
    r3 = solve_poses(table2, sd, sb, uv3, method="ml")
    assert r3.dof[0] == 0 and np.isnan(r3.p_value[0])


def test_units_and_outside_spots_are_bad_input(telescope):
    _, frames = _frames(telescope, 3)
    metres = solve_poses(telescope, frames.slot_det, frames.slot_beam, frames.uv_mm * 1e-3)
    assert (metres.status == "bad-input").all()
    assert "metres" in metres.message[0] and np.isnan(metres.body2antenna).all()
    um = solve_poses(telescope, frames.slot_det, frames.slot_beam, frames.uv_mm * 1e3)
    assert (um.status == "bad-input").all() and "micrometres" in um.message[0]
    uv = frames.uv_mm.copy()
    uv[0, 2, 0] = 6.0  # a 10 mm detector: 1 mm past its edge
    out = solve_poses(telescope, frames.slot_det, frames.slot_beam, uv)
    assert out.status.tolist() == ["bad-input", "ok", "ok"]
    assert "outside its active area" in out.message[0]


def test_stuck_and_bit_flip_spots_are_caught(telescope):
    _, frames = _frames(telescope, 10, scale=(1.0, 0.01))
    uv = frames.uv_mm.copy()
    uv[1:, 3] = uv[0, 3]  # stuck at frame 0's value while the body moves ~1 mm
    res = solve_poses(telescope, frames.slot_det, frames.slot_beam, uv)
    name = _slot_name(telescope, frames, 3)
    assert (res.rejected[1:] == name).all()
    # bit 10 of the 1 um count: 1.024 mm, a rejected outlier; bit 14: off the detector
    uv = frames.uv_mm.copy()
    counts = np.round(uv[:, 0, 0] / 1e-3).astype(np.int64)
    for bit, want in ((10, "ok"), (14, "bad-input")):
        w = (counts & 0xFFFF) ^ (1 << bit)
        f = uv.copy()
        f[:, 0, 0] = np.where(w >= 0x8000, w - 0x10000, w) * 1e-3
        r = solve_poses(telescope, frames.slot_det, frames.slot_beam, f)
        assert (r.status == want).all(), (bit, r.status)
        if want == "ok":
            assert (r.rejected != "").all()


@pytest.mark.parametrize("method", ["rigid", "paper"])
def test_closed_form_sigma_is_their_own(telescope, method):
    # the sigma of rigid / paper is that of their own estimator (bootstrap through
    # the method), far larger than the ML bound (issue: true errors 50-2000x the
    # ML sigma); a 60-frame Monte Carlo: the RMS error over the RMS reported sigma
    # per DOF lies within a factor 3: the sigma itself is a 64-draw estimate (9 %)
    # and the estimator is heavy-tailed, so 60 frames scatter the ratio widely
    # (observed 0.9-1.7 on 300 frames), where the ML sigma is 6-9x too small
    truth, frames = _frames(telescope, 60, seed=4, scale=(0.3, 0.002))
    res = solve_poses(telescope, frames, method=method)
    ml = solve_poses(telescope, frames)
    assert res.sigma_source == "propagated" and ml.sigma_source == "fisher"
    sig = np.concatenate([res.sigma_mm, res.sigma_deg], 1)
    ok = np.isfinite(sig).all(1)
    assert ok.mean() > 0.9
    err = res.body2antenna - truth
    ratio = np.sqrt((err[ok] ** 2).mean(0)) / np.sqrt((sig[ok] ** 2).mean(0))
    assert np.all((ratio > 1 / 3) & (ratio < 3)), ratio
    ml_sig = np.concatenate([ml.sigma_mm, ml.sigma_deg], 1)
    assert np.median(sig[ok, 2] / ml_sig[ok, 2]) > 3  # z: not the ML bound


def test_paper_uses_every_detector(telescope):
    # exact spots: the joint Eq. 15-17 fit over 4 detectors differs from a fit
    # to the first detector alone; with one detector's spots removed it still solves
    truth = compose(telescope.body_nominal, [[0.2, 0.1, -0.1, 0.001, -0.001, 0.002]])
    sd, sb = telescope.all_slots()
    uv = telescope.predict(truth, sd, sb)[0]
    inside = telescope.predict(truth, sd, sb)[2]
    uv = np.where(inside[..., None], uv, np.nan)
    full = solve_poses(telescope, sd, sb, uv, method="paper")
    first = uv.copy()
    first[:, sd != 0] = np.nan
    one = solve_poses(telescope, sd, sb, first, method="paper")
    # the paper's linearisation error is tiny at 0.002 deg: both near the truth
    np.testing.assert_allclose(full.body2antenna, truth, atol=1e-3)
    assert not np.allclose(full.body2antenna, one.body2antenna, atol=1e-9, rtol=0)
    assert full.n_spots[0] == 12


def test_indexing_and_concatenate(telescope):
    _, frames = _frames(telescope, 6)
    one = frames[2]
    assert isinstance(one, SpotFrames) and len(one) == 1 and one.frame[0] == frames.frame[2]
    assert len(frames[-1]) == 1 and frames[-1].frame[0] == frames.frame[-1]
    with pytest.raises(InputError):
        frames[6]
    res = solve_poses(telescope, frames)
    r1 = res[3]
    assert isinstance(r1, PoseResult) and len(r1) == 1 and r1.frame[0] == res.frame[3]
    np.testing.assert_array_equal(r1.body2antenna, res.body2antenna[3:4])
    assert len(res[1:4]) == 3 and len(res[res.status == "ok"]) == 6
    whole = PoseResult.concatenate([res[:3], res[3:]])
    np.testing.assert_array_equal(whole.body2antenna, res.body2antenna)
    with pytest.raises(InputError, match="more than one"):
        PoseResult.concatenate([res[:3], res[2:]])
    other = solve_poses(telescope, frames[3:], method="rigid")
    with pytest.raises(InputError, match="mixed methods"):
        PoseResult.concatenate([res[:3], other])
    with pytest.raises(InputError):
        solve_chunked(telescope, frames, chunk_frames=1.5)


def test_fixed_mask_equals_names(telescope):
    _, frames = _frames(telescope, 3)
    a = solve_poses(telescope, frames, fixed=["rx_deg", "ry_deg"])
    b = solve_poses(telescope, frames, fixed=[False, False, False, True, True, False])
    np.testing.assert_array_equal(a.body2antenna, b.body2antenna)
    # held exactly at the start value (default: the nominal pose)
    assert (a.body2antenna[:, 3:5] == telescope.body_nominal[3:5]).all()
    with pytest.raises(InputError):
        solve_poses(telescope, frames, fixed=[True, False])


def test_bad_inputs_raise(telescope):
    nan_pose = [[np.nan, 0, 6000, 0, 0, 0]]
    with pytest.raises(InputError, match="frame"):
        simulate_spots(telescope, nan_pose, [0.0])
    with pytest.raises(InputError):
        simulate_spots(telescope, np.tile(telescope.body_nominal, (2, 1)), [0, 1], noise_um=-1)
    with pytest.raises(InputError):
        crlb(telescope, nan_pose[0])
    with pytest.raises(InputError):
        crlb(telescope, telescope.body_nominal, noise_um=-1)
    _, frames = _frames(telescope, 2)
    with pytest.raises(InputError, match="finite"):
        solve_poses(telescope, frames, init="start", start=nan_pose[0])
    with pytest.raises(InputError):
        telescope.spot_points_body(np.array([99]), np.zeros((1, 2)))
    from antenna_metrology.psd import Layout

    with pytest.raises(InputError, match=r"no \[psd\] section"):
        Layout.from_config(None)
    # a single pose (6,) is one frame, as crlb and predict accept
    cols = simulate_spots(telescope, telescope.body_nominal, 0.0)
    assert set(cols["frame"].tolist()) == {0}


def test_crlb_unobservable_is_json_safe(telescope):
    b = crlb(telescope, [100.0, 0, 6000, 0, 0, 0])  # every beam misses
    doc = b.as_dict()
    json.dumps(doc, allow_nan=False)
    assert doc["status"] == "unobservable" and "0 spot" in doc["reason"]
    good = crlb(telescope, telescope.body_nominal)
    assert isinstance(good.condition, float) and good.as_dict()["status"] == "ok"


def test_reading_times_stay_in_their_frame(telescope):
    pose = np.tile(telescope.body_nominal, (3, 1))
    for t in ([0.0, 1.0, 3.0], [5.0, 1.0, 3.0]):
        cols = simulate_spots(telescope, pose, t)
        ts = np.sort(t)
        for f, t0 in enumerate(t):
            got = cols["t_s"][cols["frame"] == f]
            nxt = ts[ts > t0]
            assert got.min() == t0
            if nxt.size:
                assert got.max() < nxt[0]
        res = solve_poses(telescope, cols)
        np.testing.assert_array_equal(res.t_s, t)


def test_quantised_spots_print_cleanly(telescope):
    cols = simulate_spots(telescope, np.tile(telescope.body_nominal, (20, 1)), np.arange(20.0))
    text = [repr(float(v)) for v in cols["u_mm"]]
    # 1 um resolution: at most 3 decimals, e.g. -0.102, never -0.10200000000000001
    assert all(len(t.split(".")[-1]) <= 3 for t in text), text[:5]


def test_namespace_is_clean():
    from antenna_metrology import psd

    names = dir(psd)
    assert "annotations" not in names and "_kernel" not in names
    assert set(psd.__all__) <= set(names)


def test_lost_spot_is_solved_from_the_rest(telescope):
    truth, frames = _frames(telescope, 4)
    uv = frames.uv_mm.copy()
    uv[:, 5] = np.nan  # beam blocked: the reading is kept as NaN
    res = solve_poses(telescope, frames.slot_det, frames.slot_beam, uv)
    full = solve_poses(telescope, frames)
    assert (res.status == "ok").all() and (res.n_spots == full.n_spots - 1).all()
    assert (res.dof == full.dof - 2).all() and (res.rejected == "").all()
    # one spot fewer: the reported sigma can only grow
    assert (res.sigma_mm >= full.sigma_mm * (1 - 1e-9)).all()
    err = np.abs(res.body2antenna - truth) / np.concatenate([res.sigma_mm, res.sigma_deg], 1)
    assert err.max() < 5


def test_chunked_with_a_fixed_mask(telescope):
    _, frames = _frames(telescope, 6)
    mask = [False, False, False, True, True, False]
    a = solve_chunked(telescope, frames, chunk_frames=2, fixed=mask)
    b = solve_poses(telescope, frames, fixed=mask)
    np.testing.assert_array_equal(a.body2antenna, b.body2antenna)
