"""Closed loop in the twin: the structure sags with elevation, a chain measures,
the hexapod corrects, and the subreflector's residual error is reported.

* truth: the FBG forward model (PyNite) gives the fixed platform's rigid motion
  ``(dU, R1)`` at each elevation; the subreflector rides on the hexapod, so
  uncorrected it moves with the platform;
* ``fbg`` chain: simulated wavelengths (noise optional) -> strains -> iFEM ->
  platform displacement -> :func:`compensation_command` (Eq. A1-A2);
* ``psd`` chain (when the configuration has ``[psd]``): simulated spots of the
  subreflector's displacement -> ML pose -> :func:`command_from_measured_subreflector`;
* ``fbg+psd``: the FBG correction first (it works at any sag), then the PSD
  measures what is left (now inside its small range) and the hexapod trims it;
* the corrected pose is the true platform motion composed with the command; the
  residual against the nominal subreflector pose is what is left.

The platform frame sits at the centre of the legs' end nodes with the antenna
frame's axes (``platform2antenna_nominal``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..config.models import MetrologyConfig
from ..errors import ConfigError, InputError
from ..frames import compose, pose_difference, rotation_angle_deg, rotation_from_euler_deg
from ..hexapod.kinematics import (
    Hexapod,
    Violation,
    command_from_measured_subreflector,
    compensation_command,
)
from ..results import Result

__all__ = ["ChainResidual", "ClosedLoopResult", "ClosedLoopRow", "closed_loop", "growth_notes"]


@dataclass
class ChainResidual(Result):
    """What is left of the subreflector's error at one elevation after one chain's correction.

    Attributes
    ----------
    status : str
        ``ok``, ``partly measured``, ``not measured``, ``uncorrected``,
        ``refused (out of range)`` or ``partly refused (out of range)``.
        ``not measured``: the chain saw nothing (e.g. the PSD outside its range);
        ``refused``: the command exceeded the hexapod's limits and was not sent, so
        the residual is the uncorrected error (in the repeats where it was refused).
    translation_mm : float or None
        RMS over the repeats of the translation error's norm (mm); the mean for
        ``uncorrected``.
    rotation_arcsec : float or None
        The same for the rotation angle (arcsec).
    in_range : bool or None
        Every commanded strut length within the hexapod's limits.
    max_strut_change_mm : float or None
        Largest commanded change of a strut length from nominal (mm).
    lengths_mm : list of float or None
        The commanded strut lengths L1-L6, mean over the measured repeats (mm).
    violations : list of Violation
        Each limit a commanded strut exceeded in some repeat, with the largest excess.
    """

    status: str
    translation_mm: float | None
    rotation_arcsec: float | None
    in_range: bool | None = None
    max_strut_change_mm: float | None = None
    lengths_mm: list[float] | None = None
    violations: list = field(default_factory=list)


@dataclass
class ClosedLoopRow(Result):
    """One elevation: the uncorrected error and the residual per correcting chain.

    Attributes
    ----------
    pitch_deg : float
    uncorrected : ChainResidual
    chains : dict of str to ChainResidual
        ``"fbg"``, and with a ``[psd]`` section ``"psd"`` and ``"fbg+psd"``.
    """

    pitch_deg: float
    uncorrected: ChainResidual
    chains: dict[str, ChainResidual]

    def as_dict(self) -> dict[str, Any]:
        """``{"pitch_deg", "uncorrected": {...}, "<chain>": {...}, ...}`` (the CLI's JSON)."""
        unc = self.uncorrected
        doc: dict[str, Any] = {
            "pitch_deg": self.pitch_deg,
            "uncorrected": {
                "translation_mm": unc.translation_mm,
                "rotation_arcsec": unc.rotation_arcsec,
            },
        }
        doc.update({k: v.as_dict() for k, v in self.chains.items()})
        return doc


@dataclass
class ClosedLoopResult(Result):
    """The closed loop over a set of elevations (:func:`closed_loop`).

    Attributes
    ----------
    noise : bool
        Whether the sensors were noisy.
    repeats : int
        Noisy repeats per elevation (1 without noise).
    rows : list of ClosedLoopRow
        One per elevation, in the order asked.
    notes : list of str
        Why a residual is larger than the uncorrected error where it is
        (:func:`growth_notes`).
    """

    noise: bool
    repeats: int
    rows: list[ClosedLoopRow] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def row(self, pitch_deg: float) -> ClosedLoopRow:
        """The row of one elevation.

        Parameters
        ----------
        pitch_deg : float
            One of the elevations asked for (deg).

        Returns
        -------
        ClosedLoopRow

        Raises
        ------
        InputError
            No row at that elevation.
        """
        for r in self.rows:
            if r.pitch_deg == pitch_deg:
                return r
        raise InputError(
            f"no row at pitch {pitch_deg} deg (have {[r.pitch_deg for r in self.rows]})"
        )


def _error(s2a0: np.ndarray, s2a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Translation error (mm, norm) and rotation error (arcsec) of each pose."""
    d = pose_difference(s2a0, s2a)
    return (
        np.linalg.norm(d[..., :3], axis=-1),
        rotation_angle_deg(rotation_from_euler_deg(d[..., 3:])) * 3600.0,
    )


def closed_loop(
    cfg: MetrologyConfig, pitch_deg, *, noise: bool = False, repeats: int = 20, seed: int = 0
) -> ClosedLoopResult:
    """Residual subreflector error per elevation, per measuring chain.

    Parameters
    ----------
    cfg : MetrologyConfig
        A configuration with ``[fbg]`` and ``[hexapod]`` (and ``[psd]`` for the
        PSD and the chained FBG + PSD corrections).
    pitch_deg : array_like, shape (A,)
        Pitches (deg from the zenith: elevation = 90 - pitch, docs/conventions.md); the
        twin's sag is zero at pitch 0.
    noise : bool
        Simulate the sensors' noise (1 pm, 0.1 K for the FBG; the configured
        PSD noise).
    repeats : int
        Noisy repeats per elevation; the residuals are RMS over them.
    seed : int
        Seed of the simulated noise.

    Returns
    -------
    ClosedLoopResult

    Raises
    ------
    ConfigError
        ``[fbg]`` or ``[hexapod]`` is missing.
    """
    from ..fbg import SensorModel, StructureModel, simulate_readings, solve_readings

    if cfg.fbg is None or cfg.hexapod is None:
        raise ConfigError(
            "compensate needs a configuration with [fbg] and [hexapod] "
            "(e.g. seed-lab-compensation.toml or telescope-110m.toml)"
        )
    hx = Hexapod.from_config(cfg.hexapod)
    fbg = cfg.fbg
    angles = np.atleast_1d(np.asarray(pitch_deg, dtype=float))
    structure, sensors = StructureModel.from_config(fbg), SensorModel.from_config(fbg)
    model = structure.platform
    f2a0 = model.platform2antenna_nominal
    s2a0 = compose(f2a0, hx.subreflector2platform_nominal)
    reps = repeats if noise else 1
    sim = simulate_readings(
        structure,
        sensors,
        angles,
        wavelength_noise_pm=1.0 if noise else 0.0,
        temperature_noise_k=0.1 if noise else 0.0,
        repeats=reps,
        seed=seed,
    )
    true_disp = np.repeat(sim.truth.platform_displacement, reps, axis=0)  # (A*reps, 6)
    s2a_uncorrected = compose(compose(true_disp, f2a0), hx.subreflector2platform_nominal)
    # the pitches are the program's own degrees: no "radians?" guess on them
    meas = solve_readings(
        sensors, model, sim.wavelengths, sim.temperatures, sim.elevations,
        elevation_unit_check=False,
    )  # fmt: skip
    cmd_fbg = compensation_command(hx, f2a0, meas.platform_displacement)
    chk = hx.check(cmd_fbg)
    s2a_fbg = compose(compose(true_disp, f2a0), cmd_fbg)
    chains = {"fbg": (s2a_fbg, chk, cmd_fbg)}
    if cfg.psd is not None:
        from ..psd import Layout, SpotFrames, simulate_spots, solve_poses

        lay = Layout.from_config(cfg.psd)

        def psd_measure(s2a_true: np.ndarray, seed_k: int) -> np.ndarray:
            """The PSD's estimate of the subreflector pose (its body is the
            subreflector: it sees the displacement from nominal); NaN where the
            beams miss the detectors."""
            body = compose(lay.body_nominal, pose_difference(s2a0, s2a_true))
            cols = simulate_spots(
                lay, body, np.arange(len(body)) * 0.1, noise_um=None if noise else 0.0, seed=seed_k
            )
            res = solve_poses(lay, SpotFrames.from_columns(lay, cols), init="start")
            est = np.full((len(body), 6), np.nan)  # frames without rows stay NaN
            est[res.frame] = np.where((res.status == "ok")[:, None], res.body2antenna, np.nan)
            return compose(s2a0, pose_difference(lay.body_nominal, est))

        f2a_true = compose(true_disp, f2a0)
        # PSD alone, on the uncorrected subreflector
        cmd_psd = command_from_measured_subreflector(
            hx, f2a0, psd_measure(s2a_uncorrected, seed + 1), hx.subreflector2platform_nominal
        )
        chains["psd"] = (compose(f2a_true, cmd_psd), hx.check(cmd_psd), cmd_psd)
        # FBG first (coarse, any sag), then the PSD trims what is left: the
        # corrected subreflector is back inside the PSD's small measuring range
        cmd_both = command_from_measured_subreflector(
            hx, f2a0, psd_measure(s2a_fbg, seed + 2), cmd_fbg
        )
        chains["fbg+psd"] = (compose(f2a_true, cmd_both), hx.check(cmd_both), cmd_both)
    out = ClosedLoopResult(noise=noise, repeats=reps)
    e_t0, e_r0 = _error(s2a0, s2a_uncorrected)
    for a, pitch in enumerate(angles):
        sl = slice(a * reps, (a + 1) * reps)
        uncorrected = ChainResidual("uncorrected", float(e_t0[sl].mean()), float(e_r0[sl].mean()))
        residuals: dict[str, ChainResidual] = {}
        for name, (s2a, chk_c, cmd) in chains.items():
            e_t, e_r = _error(s2a0, s2a[sl])
            measured_ok = np.isfinite(e_t)
            if not measured_ok.any():
                residuals[name] = ChainResidual("not measured", None, None)
                continue
            lengths = hx.lengths(cmd[sl][measured_ok])
            worst: dict[tuple[str, int], Violation] = {}
            for i in np.flatnonzero(measured_ok) + a * reps:
                for v in chk_c.violations(int(i)):
                    key = (v.limit, v.strut)
                    if key not in worst or v.excess > worst[key].excess:
                        worst[key] = v
            # a command beyond the hexapod's limits is refused, never sent (docs/hexapod.md):
            # the subreflector then keeps its uncorrected error (review 5: it was scored as
            # applied, "ok" with a 1e-12 mm residual while every strut was past its stroke)
            sent = np.asarray(chk_c.ok[sl], dtype=bool)
            e_t = np.where(sent, e_t, e_t0[sl])
            e_r = np.where(sent, e_r, e_r0[sl])
            if not sent[measured_ok].any():
                status = "refused (out of range)"
            elif not sent[measured_ok].all():
                status = "partly refused (out of range)"
            else:
                status = "ok" if measured_ok.all() else "partly measured"
            residuals[name] = ChainResidual(
                status,
                float(np.sqrt(np.mean(e_t[measured_ok] ** 2))),
                float(np.sqrt(np.mean(e_r[measured_ok] ** 2))),
                bool(chk_c.ok[sl][measured_ok].all()),
                float(np.nanmax(np.abs(lengths - hx.nominal_lengths))),
                lengths.mean(0).tolist(),
                sorted(worst.values(), key=lambda v: (v.strut, v.limit)),
            )
        out.rows.append(ClosedLoopRow(float(pitch), uncorrected, residuals))
    out.notes = growth_notes(out)
    return out


def growth_notes(result: ClosedLoopResult) -> list[str]:
    """Why "correcting" leaves a larger error than no correction, where it does.

    The hexapod applies what the chain measured: the true sag plus the chain's
    measurement error (the sensors' noise, and the model's error). Where the sag is
    smaller than that error, the correction adds more than it removes; at pitch 0
    the twin's sag is zero by construction (its reference, docs/conventions.md),
    so there the residual is the measurement error alone: the chain's noise floor.

    Parameters
    ----------
    result : ClosedLoopResult

    Returns
    -------
    list of str
        One line per chain whose residual exceeds the uncorrected error somewhere.
    """
    from ..units import angle_deg, length_mm

    notes = []
    chains = dict.fromkeys(k for r in result.rows for k in r.chains)
    for name in chains:
        noise = {"fbg": "1 pm / 0.1 K FBG noise", "psd": "the PSDs' configured spot noise"}
        noise["fbg+psd"] = f"{noise['fbg']}, then {noise['psd']}"
        cause = (
            f"the measurement's noise ({noise.get(name, 'the sensors')})"
            if result.noise
            else "the chain's model error (noise-free sensors)"
        )
        worse = []
        for r in result.rows:
            c, u = r.chains.get(name), r.uncorrected
            if c is None or c.translation_mm is None:
                continue
            if c.translation_mm > u.translation_mm or c.rotation_arcsec > u.rotation_arcsec:
                worse.append((r, c))
        if not worse:
            continue
        r, c = worse[0]
        u = r.uncorrected
        pitches = ", ".join(f"{w.pitch_deg:g}" for w, _ in worse)
        zero = u.translation_mm < 1e-9 and u.rotation_arcsec < 1e-6
        why = (
            "the twin's sag is zero at pitch 0 (its reference: no deformation there), so "
            "nothing needs correcting and the command is the measurement error alone"
            if zero
            else "the sag there is smaller than the measurement error the command carries"
        )
        notes.append(
            f"{name}: the correction increases the error at pitch {pitches} deg (at "
            f"{r.pitch_deg:g} deg: {length_mm(u.translation_mm)} / "
            f"{angle_deg(u.rotation_arcsec / 3600.0)} uncorrected -> "
            f"{length_mm(c.translation_mm)} / {angle_deg(c.rotation_arcsec / 3600.0)}): {why}, "
            f"i.e. {cause}; that residual is the chain's floor. Correct only where the "
            "uncorrected error exceeds it (or average more readings to lower it)."
        )
    return notes
