"""Pose solvers: the paper's set-ups, statuses, Monte Carlo against the bound."""

from __future__ import annotations

import numpy as np
import pytest

from antenna_metrology.errors import InputError, ShapeError
from antenna_metrology.frames import compose, pose_difference
from antenna_metrology.psd import crlb, simulate_spots, solve_poses, spots_to_frames

TABLE2 = np.array([1.0, 0.5, 1.5, 3.0, 2.0, 4.0])  # Lin et al. 2022, Table 2


def _sigma(res):
    """One-sigma of all six components (mm, deg), shape (F, 6)."""
    return np.hstack([res.sigma_mm, res.sigma_deg])


def _exact(layout, truth):
    sd, sb = layout.all_slots()
    uv, _, inside, _ = layout.predict(truth, sd, sb)
    keep = inside.reshape(-1, inside.shape[-1]).any(0)
    return sd[keep], sb[keep], np.atleast_3d(uv[..., keep, :]).reshape(-1, keep.sum(), 2)


@pytest.mark.parametrize("method", ["ml", "rigid"])
def test_table2_exact_recovery(table2, method):
    truth = compose(table2.body_nominal, TABLE2)
    sd, sb, uv = _exact(table2, truth)
    # started near the truth, the nearest exact solution is the truth
    res = solve_poses(table2, sd, sb, uv, method=method, start=truth)
    err = pose_difference(truth, res.body2antenna[0])
    assert np.abs(err[:3]).max() < 1e-6 and np.abs(err[3:]).max() < 1e-6
    # and the other exact solutions are reported: 4 solutions face the beams
    assert res.status[0] == "ambiguous"
    assert len(res.alternatives[0]) == 3


@pytest.mark.parametrize("init", ["start", "track"])
def test_exactly_determined_frames_are_never_ok_from_one_start(table2, init):
    # Three spots on one detector (dof 0): every root of Eq. 9-11 fits exactly, so a
    # solve from one start cannot tell which basin it is in. It used to say "ok" of the
    # root nearest the nominal start, (3.15, 2.26, 4.01) deg, not the true (3, 2, 4).
    # The four roots are those of docs/psd.md (an independent 400-start fsolve search).
    truth = compose(table2.body_nominal, TABLE2)
    sd, sb, uv = _exact(table2, truth)
    uv = np.repeat(uv, 3, axis=0)
    res = solve_poses(table2, sd, sb, uv, method="ml", init=init)
    assert list(res.status) == ["ambiguous"] * 3
    for f in range(3):
        found = np.vstack([res.body2antenna[f], res.alternatives[f]])
        rel = np.array([pose_difference(table2.body_nominal, q) for q in found])
        got = sorted(tuple(np.round(r[3:5], 2)) for r in rel)
        assert got == sorted([(3.0, 2.0), (3.15, 2.26), (-6.11, 0.68), (4.24, -5.23)])


def test_table2_paper_method_shows_small_angle_deviation(table2):
    truth = compose(table2.body_nominal, TABLE2)
    sd, sb, uv = _exact(table2, truth)
    res = solve_poses(table2, sd, sb, uv, method="paper", start=truth)
    # the linearised fit's angles: Table 3 prints 2.9968, 1.9996, 3.9547 deg
    np.testing.assert_allclose(res.body2antenna[0, 3:], [2.9968, 1.9996, 3.9547], atol=0.5e-4)


def test_ml_reaches_cramer_rao_bound(telescope, rng):
    # well-conditioned layout (normalised Fisher condition ~1): the ML RMS error
    # equals the bound within the Monte Carlo's own scatter: the RMS of n normal
    # errors is sigma (1 +- 1/sqrt(2n)), 1.3 % for n = 3000; allow 4 of those
    # (observed: within 2.2 %). The quantisation is in the bound (q^2/12).
    n = 3000
    delta = np.column_stack([rng.uniform(-1, 1, (n, 3)), rng.uniform(-0.01, 0.01, (n, 3))])
    truth = compose(telescope.body_nominal, delta)
    cols = simulate_spots(telescope, truth, np.arange(n) * 0.1, seed=5)
    res = solve_poses(telescope, spots_to_frames(telescope, cols))
    assert (res.status == "ok").all()
    err = pose_difference(truth, res.body2antenna)
    rms = np.sqrt(np.mean(err**2, axis=0))
    bound = crlb(telescope, telescope.body_nominal)
    assert bound.condition < 10
    np.testing.assert_allclose(rms, bound.sigma, rtol=4 / np.sqrt(2 * n))
    # the fit test flags p < 1e-3 on clean data about 1e-3 of the time (3 of 3000
    # expected, binomial: more than 12 has probability ~1e-4; observed 1); the
    # robust re-solve then drops a spot and the frame stays ok with fewer spots
    kept = res.rejected == ""
    assert (~kept).sum() <= 12
    # and the reported per-frame sigma is the bound at each frame: the same
    # Fisher matrix, whose change over +-1 mm / +-0.01 deg is a few 1e-6 (observed 2e-6)
    np.testing.assert_allclose(
        _sigma(res)[kept], crlb(telescope, res.body2antenna[kept]).sigma, rtol=1e-6
    )
    np.testing.assert_allclose(_sigma(res)[kept].mean(0), bound.sigma, rtol=1e-5)


def test_batched_equals_frame_by_frame(telescope, rng):
    delta = np.column_stack([rng.uniform(-1, 1, (6, 3)), rng.uniform(-0.05, 0.05, (6, 3))])
    truth = compose(telescope.body_nominal, delta)
    fd = spots_to_frames(telescope, simulate_spots(telescope, truth, np.arange(6.0), seed=1))
    batch = solve_poses(telescope, fd.slot_det, fd.slot_beam, fd.uv_mm)
    for f in range(6):
        one = solve_poses(telescope, fd.slot_det, fd.slot_beam, fd.uv_mm[f : f + 1])
        np.testing.assert_allclose(one.body2antenna[0], batch.body2antenna[f], atol=1e-10)


def test_statuses(telescope):
    truth = compose(telescope.body_nominal, [0.2, 0.1, 0.3, 0.01, 0.0, 0.02])
    sd, sb, uv = _exact(telescope, truth)
    uv = np.repeat(uv, 4, axis=0)
    uv[1, 2:] = np.nan  # only two spots left
    uv[2, 0, 0] = np.inf
    uv[3, 0] += [3.0, 0.0]  # a wrong spot no pose explains on its detector
    res = solve_poses(telescope, sd, sb, uv)
    assert res.status[0] == "ok"
    assert res.status[1] == "underdetermined" and np.isnan(res.body2antenna[1]).all()
    assert res.status[2] == "bad-input" and "infinite" in res.message[2]
    assert res.n_spots.tolist() == [12, 2, 11, 12]  # finite spots given
    # the wrong spot spoils the fit (chi2 ~ 1e7) and is the one the robust
    # re-solve drops: the rest fit exactly, the frame is ok with the rejection listed
    assert res.status[3] == "ok" and res.rejected[3] == (
        f"{telescope.detector_names[sd[0]]}/{telescope.beam_names[sb[0]]}"
    )
    assert res.rms_mm[3] < 1e-9 and res.dof[3] == 2 * 11 - 6
    np.testing.assert_allclose(res.body2antenna[3], truth, atol=1e-8)


def test_outside_when_solution_puts_a_spot_off_detector(table2):
    # spots reported where the 10 mm detector has no active area: the body
    # moved 6 mm in x puts two of the three beams past its edge (u < -5 mm)
    sd, sb = table2.all_slots()
    truth = compose(table2.body_nominal, [6.0, 0, 0, 0, 0, 0])
    uv = table2.predict(truth, sd, sb)[0][None]
    assert (uv[0, :, 0] < -5.0).sum() == 2
    fixed = ["y_mm", "z_mm", "rx_deg", "ry_deg", "rz_deg"]
    res = solve_poses(table2, sd, sb, uv, fixed=fixed, start=table2.body_nominal, init="start")
    # a detector cannot report a spot outside its active area: the plausibility
    # check refuses the frame before any solve (issue 10, item 1)
    assert res.status[0] == "bad-input" and "outside its active area" in res.message[0]
    assert np.isnan(res.body2antenna[0]).all()


def test_constraints_fix_and_prior(experiment):
    # The experiment's beams (Eq. 18-20) barely see rx and ry; with them fixed
    # the translation is well determined and the fixed components do not move.
    truth = compose(experiment.body_nominal, [1.0, 0.5, 1.5, 0, 0, 0])
    sd, sb, uv = _exact(experiment, truth)
    res = solve_poses(experiment, sd, sb, uv, fixed=["rx_deg", "ry_deg"], start=np.zeros(6))
    assert res.body2antenna[0, 3] == 0.0 and res.body2antenna[0, 4] == 0.0
    np.testing.assert_allclose(res.body2antenna[0], truth, atol=1e-7)
    assert res.sigma_deg[0, 0] == 0.0
    prior = solve_poses(
        experiment,
        sd,
        sb,
        uv,
        prior_mean=np.zeros(6),
        prior_sigma=[np.inf, np.inf, np.inf, 0.01, 0.01, np.inf],
        start=np.zeros(6),
    )
    assert prior.sigma_deg[0, 0] < 0.01 and prior.sigma_deg[0, 1] < 0.01


def test_bad_arguments(telescope):
    sd, sb = telescope.all_slots()
    with pytest.raises(ShapeError, match="expected uv of shape"):
        solve_poses(telescope, sd, sb, np.zeros((2, 3, 2)))
    with pytest.raises(InputError, match="method"):
        solve_poses(telescope, sd, sb, np.zeros((1, sd.size, 2)), method="magic")
    with pytest.raises(InputError, match="unknown pose component"):
        solve_poses(telescope, sd, sb, np.zeros((1, sd.size, 2)), fixed=["w_mm"])
    with pytest.raises(InputError, match="given twice"):
        solve_poses(telescope, [0, 0], [0, 0], np.zeros((1, 2, 2)))


@pytest.mark.parametrize(
    "options",
    [
        {},
        {"fixed": ["rz_deg"]},
        {
            "prior_mean": np.array([0, 0, 6000.0, 0, 0, 0]),
            "prior_sigma": [np.inf, np.inf, 1.0, 0.01, 0.01, np.inf],
        },
    ],
)
def test_compiled_kernel_matches_numpy_path(telescope, rng, monkeypatch, options):
    from antenna_metrology import _compiled
    from antenna_metrology.psd import lm as lm_module

    if not lm_module.prefer_compiled(10**9):  # loads the kernel (200 frames would not)
        pytest.skip("numba not installed (the 'fast' extra)")
    delta = np.column_stack([rng.uniform(-1, 1, (200, 3)), rng.uniform(-0.02, 0.02, (200, 3))])
    truth = compose(telescope.body_nominal, delta)
    fd = spots_to_frames(telescope, simulate_spots(telescope, truth, np.arange(200.0), seed=4))
    fast = solve_poses(telescope, fd.slot_det, fd.slot_beam, fd.uv_mm, init="start", **options)
    monkeypatch.setattr(_compiled, "_HAVE", False)
    slow = solve_poses(telescope, fd.slot_det, fd.slot_beam, fd.uv_mm, init="start", **options)
    assert (fast.status == slow.status).all()
    # both stop when a step is below 1e-4 sigma: they agree to a small part of sigma
    np.testing.assert_array_less(
        np.abs(fast.body2antenna - slow.body2antenna), 1e-3 * _sigma(slow) + 1e-12
    )
    np.testing.assert_allclose(_sigma(fast), _sigma(slow), rtol=1e-6)


@pytest.mark.parametrize("numba_off", [False, True])
def test_back_face_solution_is_outside(table2, monkeypatch, numba_off):
    # spots that only a detector turned 180 deg (beams on its back) explains
    from antenna_metrology import _compiled

    if numba_off:
        monkeypatch.setattr(_compiled, "_HAVE", False)
    else:
        from antenna_metrology.psd import lm as lm_module

        lm_module.prefer_compiled(10**9)  # load the kernel: one frame would not
    sd, sb = table2.all_slots()
    flipped = compose(table2.body_nominal, [0.0, 0.0, 0.0, 180.0, 0.0, 0.0])
    uv = table2.predict(flipped, sd, sb)[0][None]
    res = solve_poses(table2, sd, sb, uv, start=flipped, init="start", search_range=(50.0, 360.0))
    assert res.status[0] == "outside"


def test_no_frames_gives_an_empty_result(telescope):
    res = solve_poses(telescope, np.zeros(0, int), np.zeros(0, int), np.zeros((0, 0, 2)))
    assert res.body2antenna.shape == (0, 6) and res.status.size == 0
