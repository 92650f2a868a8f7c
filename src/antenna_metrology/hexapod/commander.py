"""Live strut commands: the hexapod's target pose through a dead band, a rate limit and
the limits, one update per measurement (the monitor's corrections).

The measurement chains give, at each instant, the subreflector2platform pose that
would put the subreflector back at its nominal pose (:func:`.kinematics.compensation_command`
from the FBG platform motion, :func:`.kinematics.command_from_measured_subreflector` from the
PSD), with its covariance. Sending that target as it comes would chase noise
and could jerk the struts, so :class:`StrutCommander` moves the command only

* when the target's strut lengths differ from the current command's by more than
  a **dead band** (``dead_band_mm``; a few sigma of the measurement noise, so
  noise alone rarely moves the struts),
* at most ``rate_mm_s`` per strut: a larger step is cut, along the straight
  line in pose space from the current command to the target (every strut's
  change scaled by the same factor, so the direction is kept),
* within every limit of the hexapod (strut lengths, stroke, joint angles,
  :meth:`.kinematics.Hexapod.check`): a target beyond them is not sent; the command
  holds, status ``out-of-range``;
* from a measurement whose status is ``ok``: anything else holds the command
  (status ``hold``), never moves it on a doubtful number.

Applying can be switched off (``enabled=False``, the operator's command): the
commander still computes the target and its status, but the command sent stays.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..errors import InputError
from ..results import Result
from .kinematics import Hexapod

__all__ = ["CommandStep", "StrutCommander"]

#: statuses of a :class:`CommandStep`
STATUSES = ("moved", "rate-limited", "dead-band", "out-of-range", "hold", "disabled")


@dataclass
class CommandStep(Result):
    """One update of the strut command.

    Attributes
    ----------
    t_s : float
    status : str
        ``moved`` (the command reached the target), ``rate-limited`` (moved part of
        the way), ``dead-band`` (the target is within the dead band: no change),
        ``out-of-range`` (the target is beyond a limit: held), ``hold`` (the
        measurement was not ok: held), ``disabled`` (applying is switched off).
    command_pose : ndarray, shape (6,)
        The subreflector2platform pose now commanded (mm, deg).
    correction_mm : ndarray, shape (6,)
        Strut length changes of the command from the nominal lengths, L1..L6 (mm).
    target_correction_mm : ndarray, shape (6,)
        The same for the target (NaN when there was none).
    sigma_mm : ndarray, shape (6,)
        One-sigma of ``target_correction_mm`` from the target's covariance, through
        the Jacobian (mm; NaN when unknown).
    applied : bool
        The command is being applied (not disabled).
    """

    t_s: float
    status: str
    command_pose: np.ndarray
    correction_mm: np.ndarray
    target_correction_mm: np.ndarray
    sigma_mm: np.ndarray
    applied: bool


class StrutCommander:
    """Dead band, rate limit and limits between a target pose and the struts.

    Parameters
    ----------
    hexapod : Hexapod
    dead_band_mm : float
        No move while every strut of the target is within this of the command (mm).
    rate_mm_s : float
        Largest strut speed (mm/s).
    enabled : bool
        Apply the commands (the operator can switch this).
    state : dict, optional
        From :meth:`state`, to resume after a restart.
    """

    def __init__(
        self,
        hexapod: Hexapod,
        *,
        dead_band_mm: float = 0.005,
        rate_mm_s: float = 0.5,
        enabled: bool = True,
        state: dict[str, Any] | None = None,
    ):
        if not (np.isfinite(dead_band_mm) and dead_band_mm >= 0):
            raise InputError(f"dead_band_mm: expected >= 0, got {dead_band_mm}")
        if not (np.isfinite(rate_mm_s) and rate_mm_s > 0):
            raise InputError(f"rate_mm_s: expected > 0, got {rate_mm_s}")
        self.hexapod = hexapod
        self.dead_band_mm = float(dead_band_mm)
        self.rate_mm_s = float(rate_mm_s)
        self.enabled = bool(enabled)
        self.pose = np.array(hexapod.subreflector2platform_nominal, dtype=float)
        self.t_s: float | None = None
        if state:
            self.pose = np.asarray(state["command_pose"], dtype=float)
            self.t_s = state.get("t_s")
            self.enabled = bool(state.get("enabled", enabled))
            if self.pose.shape != (6,) or not np.isfinite(self.pose).all():
                raise InputError(f"strut commander state: bad command_pose {state['command_pose']}")

    def state(self) -> dict[str, Any]:
        """The command and the switch, JSON-serialisable.

        Returns
        -------
        dict
        """
        return {"command_pose": self.pose.tolist(), "t_s": self.t_s, "enabled": self.enabled}

    def correction_mm(self, pose: ArrayLike | None = None) -> np.ndarray:
        """Strut length changes from nominal of a pose (default: the current command).

        Parameters
        ----------
        pose : array_like, shape (6,), optional

        Returns
        -------
        ndarray, shape (6,)
        """
        p = self.pose if pose is None else np.asarray(pose, dtype=float)
        return self.hexapod.lengths(p) - self.hexapod.nominal_lengths

    def update(
        self,
        t_s: float,
        target_pose: ArrayLike | None,
        covariance: ArrayLike | None = None,
        *,
        ok: bool = True,
    ) -> CommandStep:
        """Move the command toward a new target.

        Parameters
        ----------
        t_s : float
            Time of the measurement (s); the rate limit uses the time since the
            previous update.
        target_pose : array_like, shape (6,), or None
            The subreflector2platform pose wanted (mm, deg); None or NaN: no target.
        covariance : array_like, shape (6, 6), optional
            Of the target (mm, deg), for ``sigma_mm``.
        ok : bool
            The measurement behind the target is trusted (status ``ok``).

        Returns
        -------
        CommandStep
        """
        dt = 0.0 if self.t_s is None else max(float(t_s) - self.t_s, 0.0)
        self.t_s = float(t_s)
        nan6 = np.full(6, np.nan)
        target = None if target_pose is None else np.asarray(target_pose, dtype=float)
        have = target is not None and target.shape == (6,) and bool(np.isfinite(target).all())
        tcorr = sigma = nan6
        nominal = self.hexapod.nominal_lengths
        if have:
            # the lengths of the target, of the central differences about it and of the
            # command now, in one call (14 rows). d lengths / d pose is in the pose's own
            # units (mm, deg: Euler angles, not the rotation vector of Hexapod.jacobian);
            # the step (1e-4 mm or deg) makes the truncation error ~1e-9 of the derivative
            h = 1e-4
            steps = np.eye(6) * h
            ln = self.hexapod.lengths(
                np.concatenate([target[None], target + steps, target - steps, self.pose[None]])
            )
            tcorr = ln[0] - nominal
            now_mm = ln[13] - nominal
            if covariance is not None:
                cov = np.asarray(covariance, dtype=float)
                if cov.shape == (6, 6) and np.isfinite(cov).all():
                    jac = ((ln[1:7] - ln[7:13]) / (2 * h)).T
                    sigma = np.sqrt(np.clip(np.einsum("ij,jk,ik->i", jac, cov, jac), 0, None))
        else:
            now_mm = self.correction_mm()

        def step(status: str) -> CommandStep:
            # the row lengths do not depend on the batch they are computed in (checked
            # on 2 000 poses): a target reached in full has the target's correction
            if status == "moved":
                corr = tcorr
            elif status == "rate-limited":  # a pose between: its own lengths
                corr = self.correction_mm()
            else:  # the command unchanged
                corr = now_mm
            return CommandStep(self.t_s, status, self.pose.copy(), corr, tcorr, sigma, self.enabled)

        if not have or not ok:
            return step("hold")
        if not bool(np.all(self.hexapod.check(target).ok)):
            return step("out-of-range")
        if not self.enabled:
            return step("disabled")
        change = tcorr - now_mm
        biggest = float(np.max(np.abs(change)))
        if biggest <= self.dead_band_mm:
            return step("dead-band")
        allowed = self.rate_mm_s * dt
        if biggest <= allowed:
            self.pose = target
            return step("moved")
        # cut the step: the same fraction of the way for every strut (straight in pose space)
        frac = allowed / biggest
        self.pose = self.pose + frac * (target - self.pose)
        return step("rate-limited")
