"""The PSD chain's fault matrix: faults a real PSD has, injected into the twin.

The twin (``telescope-110m``: 4 PSDs, 3 beams each, 1 um noise and 1 um
resolution) simulates frames along a slow trajectory; each fault class is
injected into the readings of every trial frame and the frames are solved as a
user would (:func:`antenna_metrology.psd.solve_poses`, method ``ml``). A trial
is *detected* when the frame is not ``ok`` or the robust re-solve lists a
rejected spot. The *effect* of a fault is what it would do to the estimate had
nothing flagged it: the linearised ML shift ``G delta`` (``G = (J^T W J)^-1 J^T
W`` at the true pose, ``delta`` the change of the spots), per DOF in units of
that DOF's sigma, the largest over the six.

Fault classes:

``outlier``
    one spot coordinate off by 20 um (a reflection, a speckle);
``units``
    every spot of the frame written in metres instead of mm;
``outside``
    one spot reported 1 mm outside its detector's active area;
``stuck``
    one spot repeats its previous frame's value (frozen readout);
``lost``
    one spot missing (beam blocked, reading dropped): kept as NaN;
``bit-flip``
    one bit of one coordinate flipped, the coordinate being a 16-bit two's
    complement count of the 1 um resolution (a +-32.767 mm ADC word, which
    covers the 10 mm detector): bit k moves the spot by 2^k um.
"""

from __future__ import annotations

import numpy as np

from ..config import load_example
from ..frames import compose
from ..psd import Layout, SpotFrames, simulate_spots, solve_poses
from .faults import SIGNIFICANT_SIGMA, FaultCase

__all__ = ["fault_matrix"]

_DEG = np.pi / 180.0


def _twin(trials: int, seed: int):
    layout = Layout.from_config(load_example("telescope-110m").psd)
    rng = np.random.default_rng(seed)
    n = trials + 1  # frame 0 precedes the first trial (stuck needs a previous value)
    t = np.arange(n) * 0.1
    # a slow drift (about 0.02 mm and 0.0003 deg per frame) plus a random offset
    walk = np.cumsum(
        np.column_stack([rng.normal(0, 0.02, (n, 3)), rng.normal(0, 0.0003, (n, 3))]),
        axis=0,
    )
    delta = np.clip(walk, [-2, -2, -2, -0.02, -0.02, -0.02], [2, 2, 2, 0.02, 0.02, 0.02])
    truth = compose(layout.body_nominal, delta)
    frames = SpotFrames.from_columns(layout, simulate_spots(layout, truth, t, seed=seed + 1))
    return layout, truth, frames, rng


def _effect(layout: Layout, truth, sd, sb, clean, faulty) -> np.ndarray:
    """Linearised ML shift of each frame's pose, in sigma, largest over the DOFs."""
    _, _, _, jac = layout.predict(truth, sd, sb, jacobian=True)  # (F, S, 2, 6), rad columns
    jac = jac.copy()
    jac[..., 3:] *= _DEG  # per degree
    sig = np.sqrt(layout.noise_mm[sd] ** 2 + layout.resolution_mm[sd] ** 2 / 12.0)
    use = np.isfinite(clean).all(-1)
    delta = np.where(np.isfinite(faulty) & use[..., None], faulty - clean, 0.0)
    w = np.where(use, 1.0 / sig[None] ** 2, 0.0)  # (F, S)
    j = np.where(use[..., None, None], np.nan_to_num(jac), 0.0)
    fisher = np.einsum("fs,fsai,fsaj->fij", w, j, j)
    rhs = np.einsum("fs,fsai,fsa->fi", w, j, delta)
    cov = np.linalg.inv(fisher)
    shift = np.einsum("fij,fj->fi", cov, rhs)
    sigma = np.sqrt(np.einsum("fii->fi", cov))
    return np.abs(shift / sigma).max(-1)


def _case(fault, description, flagged, effect, how) -> FaultCase:
    n = int(flagged.size)
    sig = effect > SIGNIFICANT_SIGMA
    und = ~flagged
    return FaultCase(
        chain="psd",
        fault=fault,
        description=description,
        trials=n,
        detected_fraction=float(flagged.mean()) if n else 0.0,
        significant_trials=int(sig.sum()),
        detected_significant_fraction=float(flagged[sig].mean()) if sig.any() else None,
        worst_undetected_sigma=float(effect[und].max()) if und.any() else None,
        how=how,
    )


def fault_matrix(*, trials: int = 2000, seed: int = 0) -> list[FaultCase]:
    """Inject every PSD fault class into the twin and solve as a user would.

    Parameters
    ----------
    trials : int
        Frames per fault class (each with one injected fault).
    seed : int
        Seeds the trajectory, the noise and the injections.

    Returns
    -------
    list of FaultCase
        ``clean`` (the false-alarm rate on the same frames without faults),
        then ``outlier``, ``units``, ``outside``, ``stuck``, ``lost``,
        ``bit-flip`` (module docstring).
    """
    layout, truth, frames, rng = _twin(trials, seed)
    sd, sb = frames.slot_det, frames.slot_beam
    uv_all = frames.uv_mm
    prev, uv, tr = uv_all[:-1], uv_all[1:], truth[1:]
    n = uv.shape[0]
    rows = np.arange(n)
    valid = np.isfinite(uv).all(-1)
    # one slot per trial among the observed ones
    slot = np.array([rng.choice(np.flatnonzero(v)) for v in valid])
    coord = rng.integers(0, 2, n)

    def solve(u):
        res = solve_poses(layout, sd, sb, u)
        flagged = (res.status != "ok") | (res.rejected != "")
        return res, flagged

    out: list[FaultCase] = []
    _, clean_flag = solve(uv)
    out.append(
        _case(
            "clean",
            f"{n} frames of 12 spots, 1 um noise and 1 um resolution, no fault",
            clean_flag,
            np.zeros(n),
            "false alarms: status not ok (poor-fit at p < 1e-3) or a spot rejected",
        )
    )

    def inject(name, description, faulty, how):
        res, flagged = solve(faulty)
        effect = _effect(layout, tr, sd, sb, uv, faulty)
        out.append(_case(name, description, flagged, effect, how))
        return res

    f = uv.copy()
    f[rows, slot, coord] += 0.020
    res = inject(
        "outlier",
        "one spot coordinate +20 um per frame",
        f,
        "chi2 p-value < 1e-3, then the robust re-solve drops the spot (ok, rejected listed)",
    )
    right = np.array(
        [
            res.rejected[i]
            == f"{layout.detector_names[sd[slot[i]]]}/{layout.beam_names[sb[slot[i]]]}"
            for i in range(n)
        ]
    )
    out[-1].how += f"; the rejected spot is the faulty one in {100 * right.mean():.1f} % of frames"

    inject(
        "units",
        "every spot of the frame in metres (1000x too small)",
        uv * 1e-3,
        "plausibility: bad-input, 'metres written as mm?'",
    )

    f = uv.copy()
    half = layout.half_size_mm[sd[slot], coord]
    sign = np.where(rng.random(n) < 0.5, -1.0, 1.0)
    f[rows, slot, coord] = sign * (half + 1.0)
    inject(
        "outside",
        "one spot 1 mm outside its detector's active area",
        f,
        "plausibility: bad-input, 'outside its active area'",
    )

    f = uv.copy()
    f[rows, slot] = prev[rows, slot]
    keep = np.isfinite(prev[rows, slot]).all(-1)
    f[~keep] = uv[~keep]
    inject(
        "stuck",
        "one spot repeats its previous frame's value (body drifting ~0.02 mm/frame)",
        f,
        "chi2 p-value < 1e-3 and robust re-solve; a stuck spot whose true motion is "
        "below the noise cannot be seen, and then moves the estimate little",
    )

    f = uv.copy()
    f[rows, slot] = np.nan
    res_lost, _ = solve(f)
    flagged = res_lost.n_spots == valid.sum(1) - 1
    out.append(
        _case(
            "lost",
            "one spot missing (NaN reading)",
            flagged,
            np.zeros(n),
            "seen by construction: n_spots is one less and the frame is solved from the rest "
            "(no bias, the reported sigma grows); status ok",
        )
    )

    q = layout.resolution_mm[sd[slot]]
    counts = np.round(uv[rows, slot, coord] / q).astype(np.int64)
    bit = rng.integers(0, 16, n)
    word = (counts & 0xFFFF) ^ (1 << bit)
    flipped = np.where(word >= 0x8000, word - 0x10000, word) * q
    f = uv.copy()
    f[rows, slot, coord] = flipped
    inject(
        "bit-flip",
        "one bit (uniform over 16) of one coordinate's 16-bit count of 1 um",
        f,
        "bits >= 13 leave the detector (bad-input), bits 3-12 fail the chi2 test and "
        "are rejected; bits 0-2 (1-4 um) stay within the noise",
    )
    return out
