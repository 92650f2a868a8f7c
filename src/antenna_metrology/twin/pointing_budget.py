"""The twin's pointing and gain budget per elevation (issue 16, docs/pointing.md).

The structure sags with elevation (the FBG forward model), the chains measure it (FBG
platform pose, PSD subreflector pose, the encoders' elevation-axis error), the hexapod and
the pointing terms correct it; :mod:`antenna_metrology.pointing` turns every chain's
output and covariance into arcsec and per cent. The twin's pitch is measured from the
zenith (its gravity reference: ``elevation = 90 - pitch``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..errors import ConfigError, InputError
from ..frames import compose, pose_difference
from ..hexapod.kinematics import Hexapod, command_from_measured_subreflector, compensation_command
from ..pointing.budget import (
    Contribution,
    PointingBudget,
    axis_contribution,
    subreflector_contribution,
)
from ..pointing.model import ElevationModel, fit_elevation_terms
from ..pointing.optics import DualReflector
from ..results import Result

if TYPE_CHECKING:
    from ..config.models import MetrologyConfig

__all__ = ["TERMS", "GravityFit", "budget_report", "gravity_terms", "pointing_budget"]

#: contribution names
TERMS = {
    "truth": "structure (twin truth)",
    "fbg": "platform pose (fbg)",
    "psd": "subreflector pose (psd)",
    "axis": "elevation axis (encoder c)",
    "after_fbg": "hexapod residual after fbg",
    "after_both": "hexapod residual after fbg+psd",
    "axis_after": "elevation axis after IE/ECEC/ECES",
    "axis_dir": "elevation axis, direction (up-down)/2",
}

_STEPS = np.array([1e-3] * 3 + [1e-5] * 3)  # mm, deg: central differences


def _jacobian(fun: Callable[[np.ndarray], np.ndarray], x0: np.ndarray) -> np.ndarray:
    """d fun / d x at each row of ``x0`` (A, 6) -> (A, 6, 6), central differences."""
    e = np.eye(6) * _STEPS
    x = np.concatenate([x0[:, None, :] + e, x0[:, None, :] - e], axis=1)  # (A, 12, 6)
    y = fun(x)
    return np.swapaxes((y[:, :6] - y[:, 6:]) / (2.0 * _STEPS)[:, None], 1, 2)


def pointing_budget(
    cfg: MetrologyConfig, pitch_deg, *, seed: int = 0, harmonics: int = 3
) -> PointingBudget:
    """Pointing and gain per elevation on the twin, before and after each correction.

    Parameters
    ----------
    cfg : MetrologyConfig
        With ``[optics]``, ``[fbg]`` and ``[hexapod]``; ``[psd]`` and ``[encoders]`` add
        their terms.
    pitch_deg : array_like, shape (A,)
        The twin's pitch from the zenith (deg): elevation ``90 - pitch``.
    seed : int
        Seed of the sensors' noise (the configured FBG and PSD noise, the encoder twin).
    harmonics : int
        Harmonics of the encoders' correction fit (its TPOINT terms are the first).

    Returns
    -------
    PointingBudget
        Values from one noisy realisation of the twin, one-sigma from each chain's
        covariance; totals ``before`` (the FBG-measured sag + the uncorrected axis) and
        ``after`` (the best hexapod residual + the axis after its terms).

    Raises
    ------
    ConfigError
        ``[optics]``, ``[fbg]`` or ``[hexapod]`` is missing.
    """
    missing = [k for k in ("optics", "fbg", "hexapod") if getattr(cfg, k) is None]
    if missing:
        raise ConfigError(
            f"pointing budget needs [optics], [fbg] and [hexapod]; missing {missing} "
            "(e.g. telescope-110m.toml)"
        )
    pitch = np.atleast_1d(np.asarray(pitch_deg, dtype=float))
    elev = 90.0 - pitch
    optics, hx, f2a0, s2p0, s2a0, sim, meas = _fbg_twin(cfg, pitch, 1, seed)
    p_true = sim.truth.platform_displacement  # (A, 6)
    p_meas = meas.platform_displacement
    cov_p = meas.platform_displacement_covariance
    f2a_true = compose(p_true, f2a0)

    def sub_from_platform(p: np.ndarray) -> np.ndarray:
        return pose_difference(s2a0, compose(compose(p, f2a0), s2p0))

    def resid_fbg(pm: np.ndarray) -> np.ndarray:
        f2a = f2a_true[:, None, :] if pm.ndim == 3 else f2a_true
        return pose_difference(s2a0, compose(f2a, compensation_command(hx, f2a0, pm)))

    # the chains' subreflector displacements turn about their frame's origin (the hexapod
    # frame, from the FBG and hexapod geometry): re-expressed about the optics' pivot
    qz = float(s2a0[2])
    nz = cfg.fbg.noise
    src_fbg = f"fbg platform covariance ({nz.wavelength_pm:g} pm, {nz.temperature_k:g} K"
    src_fbg += f", model error {100 * nz.model_error_fraction:g} %)"
    contribs: list[Contribution] = [
        subreflector_contribution(
            optics, TERMS["truth"], "reference", sub_from_platform(p_true), turns_about_z_mm=qz
        ),
        subreflector_contribution(
            optics,
            TERMS["fbg"],
            "before",
            sub_from_platform(p_meas),
            cov_p,
            _jacobian(sub_from_platform, p_meas),
            source=src_fbg,
            seed=seed,
            turns_about_z_mm=qz,
        ),
        subreflector_contribution(
            optics,
            TERMS["after_fbg"],
            "after",
            resid_fbg(p_meas),
            cov_p,
            _jacobian(resid_fbg, p_meas),
            source=src_fbg,
            seed=seed + 1,
            turns_about_z_mm=qz,
        ),
    ]
    after_terms = [TERMS["after_fbg"]]
    notes = [
        "values: one noisy realisation of the twin (seed "
        f"{seed}); sigma: first order from each chain's covariance",
        "elevation = 90 - pitch (the twin's structure is referenced at the zenith)",
    ]
    if abs(qz - optics.pivot_z_mm) > 1.0:
        notes.append(
            f"frames: the chains' subreflector poses turn about z = {qz:.6g} mm (the hexapod "
            f"frame's origin); they are re-expressed about the optics' pivot z = "
            f"{optics.pivot_z_mm:.6g} mm before the ray trace (the same motion)"
        )
    if cfg.psd is not None:
        contribs += _psd_terms(
            cfg,
            optics,
            hx,
            s2a0,
            f2a0,
            f2a_true,
            sub_from_platform(p_true),
            p_meas,
            resid_fbg,
            seed,
        )
        if np.any(np.isfinite(contribs[-1].xel_arcsec)):
            after_terms = [TERMS["after_both"]]
    before_terms = [TERMS["fbg"]]  # the structure as the metrology measures it
    warnings: list[str] = []
    if cfg.encoders is not None:
        axis, axis_after, axis_dir, note, arc = _axis_terms(cfg, elev, seed, harmonics)
        contribs += [axis, axis_after, axis_dir]
        notes.append(note)
        before_terms += [axis.name, axis_dir.name]
        after_terms += [axis_after.name, axis_dir.name]
        out = elev[(elev < arc[0] - 1e-9) | (elev > arc[1] + 1e-9)]
        if out.size:
            warnings.append(
                f"elevation axis: the budget is evaluated at elevation "
                f"{', '.join(f'{v:g}' for v in out)} deg, outside the encoders' fitted arc "
                f"{arc[0]:g}-{arc[1]:g} deg: there the table is held at its end and the "
                "IE/ECEC/ECES terms extrapolate (use --pitch-deg within "
                f"{90 - arc[1]:g}:{90 - arc[0]:g})"
            )
    else:
        # the budget covers what the configuration measures; a verdict without the
        # axis term must say it is left out (review 5: "met" with no axis row, silently)
        warnings.append(
            "elevation axis: not in this budget (the configuration has no [encoders]): the "
            "totals and the verdict leave out the axis error, which on a telescope can "
            "exceed the requirement by itself (docs/pointing.md)"
        )
    return PointingBudget(
        elevation_deg=elev,
        pitch_deg=pitch,
        contributions=contribs,
        total_terms={"before": before_terms, "after": after_terms},
        requirement_arcsec=float(cfg.optics.pointing_requirement_arcsec),
        frequency_ghz=optics.frequency_ghz,
        beamwidth_arcsec=optics.beamwidth_arcsec,
        notes=notes,
        warnings=warnings,
    )


def _psd_terms(cfg, optics, hx, s2a0, f2a0, f2a_true, d_true, p_meas, resid_fbg, seed):
    """The PSD's subreflector pose (uncorrected) and the FBG + PSD residual."""
    from ..psd import Layout, SpotFrames, simulate_spots, solve_poses

    lay = Layout.from_config(cfg.psd)
    b0 = lay.body_nominal

    def measure(d_sub: np.ndarray, seed_k: int) -> tuple[np.ndarray, np.ndarray]:
        body = compose(b0, d_sub)
        cols = simulate_spots(lay, body, np.arange(len(body)) * 0.1, noise_um=None, seed=seed_k)
        res = solve_poses(lay, SpotFrames.from_columns(lay, cols), init="start")
        est = np.full((len(body), 6), np.nan)
        cov = np.full((len(body), 6, 6), np.nan)
        good = res.status == "ok"
        est[res.frame[good]] = res.body2antenna[good]
        cov[res.frame[good]] = res.covariance_mm_deg[good]
        return est, cov

    src = "psd pose covariance (configured spot noise)"
    est, cov = measure(d_true, seed + 11)
    ok = np.all(np.isfinite(est), axis=1)
    d_psd = np.where(ok[:, None], pose_difference(b0, np.where(ok[:, None], est, b0)), np.nan)
    jac_b = _jacobian(lambda b: pose_difference(b0, b), np.where(ok[:, None], est, b0))
    qz = float(s2a0[2])
    psd_before = subreflector_contribution(
        optics, TERMS["psd"], "before", d_psd, np.nan_to_num(cov), jac_b, source=src, seed=seed,
        turns_about_z_mm=qz,
    )  # fmt: skip
    # FBG first, then the PSD trims the residual (inside its range again)
    cmd_fbg = compensation_command(hx, f2a0, p_meas)
    est2, cov2 = measure(resid_fbg(p_meas), seed + 12)
    ok2 = np.all(np.isfinite(est2), axis=1)
    est2f = np.where(ok2[:, None], est2, b0)

    def resid_both(b: np.ndarray) -> np.ndarray:
        cur = cmd_fbg[:, None, :] if b.ndim == 3 else cmd_fbg
        f2a = f2a_true[:, None, :] if b.ndim == 3 else f2a_true
        s2a_meas = compose(s2a0, pose_difference(b0, b))
        cmd = command_from_measured_subreflector(hx, f2a0, s2a_meas, cur)
        return pose_difference(s2a0, compose(f2a, cmd))

    d_both = np.where(ok2[:, None], resid_both(est2f), np.nan)
    after = subreflector_contribution(
        optics,
        TERMS["after_both"],
        "after",
        d_both,
        np.nan_to_num(cov2),
        _jacobian(resid_both, est2f),
        source=src,
        seed=seed + 2,
        turns_about_z_mm=qz,
    )
    return [psd_before, after]


def _axis_terms(cfg, elev: np.ndarray, seed: int, harmonics: int):
    """The encoder twin's elevation-axis error before and after its IE/ECEC/ECES terms."""
    from .. import encoders

    enc = encoders.EncoderSet.from_config(cfg.encoders)
    cols, _ = encoders.simulate_log(enc, encoders.MechanismTwin(drive="dual"), seed=seed)
    try:
        cm = encoders.fit_correction(
            encoders.analyze_log(cols, enc), "bearing", harmonics=harmonics
        )
    except InputError as exc:  # name the configuration key the user can change
        lo, hi = cfg.encoders.elevation_range_deg
        raise ConfigError(
            f"[encoders] elevation_range_deg = [{lo:g}, {hi:g}]: the encoder twin's log over "
            f"it does not support the budget's {harmonics}-harmonic axis correction ({exc}); "
            "widen the range or drop [encoders]"
        ) from None
    grid = np.asarray(cm.elevation_deg)
    up, down = np.asarray(cm.table_deg["up"]), np.asarray(cm.table_deg["down"])
    table = 0.5 * (up + down)
    err = (np.interp(elev, grid, table) + cm.reference_deg) * 3600.0  # D - C, arcsec
    # the direction-dependent part (e.g. the bearing's hysteresis): +half when driving up,
    # -half down; no IE/ECEC/ECES term removes it
    half = np.interp(elev, grid, 0.5 * (up - down)) * 3600.0
    tp, sg = cm.tpoint_arcsec, cm.tpoint_sigma_arcsec
    names = ("IE", "ECEC", "ECES")
    e = np.deg2rad(elev)
    a = np.stack([np.ones_like(e), np.cos(e), np.sin(e)], axis=-1)
    model = a @ np.array([tp[k] for k in names])
    sig = np.array([sg[k] for k in names])
    cov = np.asarray(cm.tpoint_correlation) * np.outer(sig, sig)
    sigma_model = np.sqrt(np.einsum("ai,ij,aj->a", a, cov, a))
    src = "block-robust covariance of IE, ECEC, ECES (encoders.fit_correction)"
    step = float(np.median(np.diff(grid))) if grid.size > 1 else 0.0
    lo, hi = float(grid.min()) - step / 2.0, float(grid.max()) + step / 2.0
    rms_dir = float(np.sqrt(np.mean(np.square(0.5 * (up - down) * 3600.0))))
    note = (
        f"elevation axis: the encoder twin's bearing error (direction-averaged table, "
        f"{enc.sample_rate_hz:g} Hz log over {lo:g}-{hi:g} deg; outside it the table is "
        "held at its end and the terms extrapolate); its direction-dependent half "
        f"(up - down) / 2, RMS {rms_dir:.2f} arcsec over the arc, is a term of its own, "
        "added to the totals in the worse direction"
    )
    return (
        axis_contribution(TERMS["axis"], "before", err, None, source="the encoders' table"),
        axis_contribution(TERMS["axis_after"], "after", err - model, sigma_model, source=src),
        axis_contribution(
            TERMS["axis_dir"],
            "both",
            half,
            None,
            source="the encoders' up and down tables (no sigma: the table's bin noise)",
            direction_dependent=True,
        ),
        note,
        (lo, hi),
    )


def budget_report(cfg: MetrologyConfig, pitch_deg=None, *, seed: int = 0) -> list[str]:
    """The budget's totals against the requirement as text lines (for the demo).

    Parameters
    ----------
    cfg : MetrologyConfig
        As for :func:`pointing_budget` (e.g. ``load_example("telescope-110m")``).
    pitch_deg : array_like, optional
        Pitches (deg); default 0 to 85 in steps of 5 (elevations 90 to 5 deg).
    seed : int
        Seed of the twin's noise.

    Returns
    -------
    list of str
        One line per stage (``before``, ``after``): worst and RMS radial pointing with
        its one-sigma, the requirement met or not, the gain loss.
    """
    pitch = np.arange(0.0, 86.0, 5.0) if pitch_deg is None else pitch_deg
    return pointing_budget(cfg, pitch, seed=seed).summary_lines()


@dataclass
class GravityFit(Result):
    """Gravity pointing terms fitted from the metrology, tested at unseen elevations.

    Attributes
    ----------
    model : ElevationModel
        ``P7, P8, P11`` (and ``P1, P3, P4`` from the cross-elevation offset), fitted to
        the FBG chain's pointing (its platform pose through the optics) at the fit
        elevations, weighted by its propagated one-sigma.
    fit_elevation_deg, test_elevation_deg : ndarray
        Where the terms were fitted and where they are tested (deg).
    predicted_delta_el_arcsec, sigma_predicted_arcsec : ndarray, shape (T,)
        The terms' elevation correction at the test elevations and its one-sigma.
    true_delta_el_arcsec : ndarray, shape (T,)
        The twin's truth there: minus the beam offset of the true displacement (arcsec).
    normalised_error : ndarray, shape (T,)
        ``(predicted - true) / sigma``.
    predicted_delta_xel_arcsec, true_delta_xel_arcsec : ndarray, shape (T,)
        The same across elevation (``-a_x``, arcsec), from ``P1, P3, P4``.
    """

    model: ElevationModel
    fit_elevation_deg: np.ndarray
    test_elevation_deg: np.ndarray
    predicted_delta_el_arcsec: np.ndarray
    sigma_predicted_arcsec: np.ndarray
    true_delta_el_arcsec: np.ndarray
    normalised_error: np.ndarray
    predicted_delta_xel_arcsec: np.ndarray
    true_delta_xel_arcsec: np.ndarray


def _fbg_twin(cfg, pitch: np.ndarray, repeats: int, seed: int):
    """The optics, the hexapod, the nominal frames and the FBG twin's readings and their
    solve at ``pitch`` (the configured noise, ``repeats`` noisy frames per pitch)."""
    from ..fbg import SensorModel, StructureModel, simulate_readings, solve_readings

    optics = DualReflector.from_config(cfg.optics)
    hx = Hexapod.from_config(cfg.hexapod)
    structure, sensors = StructureModel.from_config(cfg.fbg), SensorModel.from_config(cfg.fbg)
    f2a0 = structure.platform.platform2antenna_nominal
    s2p0 = hx.subreflector2platform_nominal
    sim = simulate_readings(
        structure,
        sensors,
        pitch,
        wavelength_noise_pm=float(cfg.fbg.noise.wavelength_pm),
        temperature_noise_k=float(cfg.fbg.noise.temperature_k),
        repeats=repeats,
        seed=seed,
    )
    # the pitches are the program's own degrees: no "radians?" guess (pitches of 0.1-0.3 deg
    # near the zenith were all refused as radians, and the budget failed "not finite")
    meas = solve_readings(
        sensors, structure.platform, sim.wavelengths, sim.temperatures, sim.elevations,
        elevation_unit_check=False,
    )  # fmt: skip
    return optics, hx, f2a0, s2p0, compose(f2a0, s2p0), sim, meas


def _fbg_pointing(cfg, pitch: np.ndarray, repeats: int, seed: int):
    """Per frame: true and FBG-measured pointing of the uncorrected subreflector."""
    optics, _, f2a0, s2p0, s2a0, sim, meas = _fbg_twin(cfg, pitch, repeats, seed)

    def sub(p: np.ndarray) -> np.ndarray:
        return pose_difference(s2a0, compose(compose(p, f2a0), s2p0))

    p_true = np.repeat(sim.truth.platform_displacement, repeats, axis=0)
    p_meas = meas.platform_displacement
    qz = float(s2a0[2])
    truth = subreflector_contribution(
        optics, "truth", "reference", sub(p_true), turns_about_z_mm=qz
    )
    measured = subreflector_contribution(
        optics,
        TERMS["fbg"],
        "before",
        sub(p_meas),
        meas.platform_displacement_covariance,
        _jacobian(sub, p_meas),
        draws=2,
        seed=seed,
        turns_about_z_mm=qz,
    )
    return np.repeat(90.0 - pitch, repeats), truth, measured


def gravity_terms(
    cfg: MetrologyConfig, fit_pitch_deg, test_pitch_deg, *, repeats: int = 4, seed: int = 0
) -> GravityFit:
    """Fit the gravity pointing terms from the metrology and test them at other elevations.

    The FBG chain's platform pose, through the hexapod's nominal geometry and the optics,
    gives the beam offset of the subreflector's sag per frame with its one-sigma; a
    weighted fit of ``-a_y`` on ``P7 + P8 cos el + P11 sin el`` (and of ``a_x`` on
    ``P4 - P1 cos el - P3 sin el``) gives what a telescope would otherwise fit from stars
    (linear-elastic gravity is exactly of this form, docs/pointing.md).

    Parameters
    ----------
    cfg : MetrologyConfig
        With ``[optics]``, ``[fbg]`` and ``[hexapod]``.
    fit_pitch_deg, test_pitch_deg : array_like
        The twin's pitches (deg, elevation ``90 - pitch``) to fit on and to test at.
    repeats : int
        Noisy frames per fit elevation.
    seed : int
        Seed of the FBG noise.

    Returns
    -------
    GravityFit
    """
    missing = [k for k in ("optics", "fbg", "hexapod") if getattr(cfg, k) is None]
    if missing:
        raise ConfigError(f"gravity terms need [optics], [fbg] and [hexapod]; missing {missing}")
    fit_p = np.atleast_1d(np.asarray(fit_pitch_deg, dtype=float))
    test_p = np.atleast_1d(np.asarray(test_pitch_deg, dtype=float))
    el, _, meas = _fbg_pointing(cfg, fit_p, repeats, seed)
    model = fit_elevation_terms(
        el,
        -meas.el_arcsec,
        meas.sigma_el_arcsec,
        xel_arcsec=meas.xel_arcsec,
        sigma_xel_arcsec=meas.sigma_xel_arcsec,
        source=f"fbg platform pose through the optics, {el.size} frames",
    )
    test_el, truth, _ = _fbg_pointing(cfg, test_p, 1, seed + 1000)
    pred = model.delta_el_arcsec(test_el)
    sig = model.sigma_delta_el_arcsec(test_el)
    true = -truth.el_arcsec
    e = np.deg2rad(test_el)
    az = model.azimuth_arcsec
    pred_x = -(az["P4"] - az["P1"] * np.cos(e) - az["P3"] * np.sin(e))
    return GravityFit(
        model,
        np.unique(el)[::-1],
        test_el,
        pred,
        sig,
        true,
        (pred - true) / sig,
        pred_x,
        -truth.xel_arcsec,
    )
