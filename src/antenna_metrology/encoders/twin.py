"""Digital twin of the elevation mechanism: the four encoder count streams.

Motion (Xu et al. Sec. 3): from 5 to 90 deg at 1 deg/s, a 1 s pause, back to
5 deg (plus 1 s at rest at both ends). The elevation gear (true elevation, E)
follows the profile; each encoder reads it through its own error:

* ``D`` (scale on the gear): scale eccentricity (Eq. 1-2, exact form) and its
  channel delay;
* ``A`` / ``B`` (motors, referred to the axis through the gear ratio): the
  transmission error ``D - A``, backlash with elastic wind-up;
* ``C`` (shaft end): the bearing-deviation transmission error ``D - C``.

The seed gives measured curves, not a mechanism model, so the transmission
errors here are phenomenological, fitted to its reported statistics (the
"nonlinear elastic error": zero at 5 deg, growing to a maximum at 90 deg, back
to zero on the way down): ``e(E) = amp * s^p`` with ``s = (E - 5)/(90 - 5)``,
plus a small hysteresis on the way down. For ``e = amp s^p`` over a full
cycle, ``mean / max = 1 / (1 + p)``, which fixes ``p`` from the seed's mean and
maximum:

=====================  ======  ======  =====================================
error                   max     mean    law used
=====================  ======  ======  =====================================
backlash, single motor  0.40    0.21    amp = 0.40 (1 + 0.776 (J - 0.1)), p = 0.905
backlash, dual motor    0.13    0.06    amp = 0.13, p = 1.167
bearing, y1 = 0         0.063   0.03    amp = 0.063 + 0.1293 y1, p = 1.10 - 0.258 y1
bearing, y1 = 1.5 mm    0.257   0.15
=====================  ======  ======  =====================================

(0.776 per mm makes the backlash mean grow 1.9x from J = 0.1 to 1.26 mm, the
seed's Sec. 4.3.) Then quantisation to counts, Gaussian count noise, and
counter wrap-around at ``counter_bits``.
"""

from __future__ import annotations

import dataclasses
import numbers
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from ..results import Result
from .mechanism import eccentricity_error_exact_deg, jmin_from_y2_mm, minimum_backlash_mm
from .model import EncoderChannel, EncoderSet

__all__ = [
    "LAB_LAWS",
    "MechanismTwin",
    "TwinTruth",
    "counts_from_angle",
    "motion_profile",
    "simulate_log",
]

FloatArray = NDArray[np.float64]


def motion_profile(
    rate_hz: float,
    *,
    low_deg: float = 5.0,
    high_deg: float = 90.0,
    speed_deg_s: float = 1.0,
    pause_s: float = 1.0,
    rest_s: float = 1.0,
    cycles: int = 1,
) -> tuple[FloatArray, FloatArray]:
    """The seed's up-pause-down cycle(s) (Xu et al. Sec. 3).

    Parameters
    ----------
    rate_hz : float
        Sampling rate (Hz).
    low_deg, high_deg : float
        Elevation range (deg).
    speed_deg_s : float
        Slew speed (deg/s).
    pause_s, rest_s : float
        Pause at the top, rest at the bottom (s).
    cycles : int

    Returns
    -------
    t_s : ndarray, shape (n,)
        Times (s).
    elevation_deg : ndarray, shape (n,)
        True elevations (deg).
    """
    ramp = (high_deg - low_deg) / speed_deg_s
    period = rest_s + ramp + pause_s + ramp
    total = cycles * period + rest_s
    t = np.arange(round(total * rate_hz) + 1) / rate_hz
    tc = np.mod(t, period)
    e = np.where(
        tc < rest_s,
        low_deg,
        np.where(
            tc < rest_s + ramp,
            low_deg + speed_deg_s * (tc - rest_s),
            np.where(
                tc < rest_s + ramp + pause_s,
                high_deg,
                high_deg - speed_deg_s * (tc - rest_s - ramp - pause_s),
            ),
        ),
    )
    e = np.where(t >= cycles * period, low_deg, e)
    return t, np.clip(e, low_deg, high_deg)


#: largest bearing deviation / motor base shift the twin accepts (mm)
MAX_OFFSET_MM = 100.0

#: The seed lab's calibrated law parameters (:class:`MechanismTwin`), calibrated so that
#: the analysis of the twin's own log (eccentricity, hysteresis, noise included) returns
#: the seed's figures (docs/encoders.md): the first-guess values of the table above,
#: refined by six fixed-point rounds. ``[encoders.twin]`` overrides them per configuration.
LAB_LAWS = {
    "amp_single_deg": 0.38853,
    "p_single": 0.95680,
    "backlash_gain_per_mm": 0.79625,
    "amp_dual_deg": 0.11788,
    "p_dual": 1.25936,
    "amp_bearing_deg": 0.051617,
    "amp_bearing_per_mm": 0.12940,
    "q_bearing": 1.13422,
    "q_bearing_per_mm": -0.25833,
}


@dataclass(frozen=True)
class MechanismTwin:
    """Parameters of the twin (the ``seed-lab`` preset by default).

    Attributes
    ----------
    drive : {"single", "dual"}
        One motor, or two with anti-backlash preload (Xu et al. Sec. 4.1).
    y1_mm : float
        Bearing deviation (mm; Eq. 5, Table 1).
    y2_mm : float
        Motor base shift (mm; Eq. 7, Table 3), sets the backlash ``J_min``.
    eccentricity_um, eccentricity_phase_deg : float
        The scale's eccentricity ``e`` (um) and its direction (deg; Eq. 1-2), on D's
        ring scale of radius ``scale_radius_mm`` (none when D is a rotary encoder).
    noise_counts : float
        Gaussian count noise (counts, one sigma) on every channel.
    hysteresis : float
        Relative extra error on the way down (dimensionless).
    speed_deg_s : float
        Slew speed (deg/s).
    amp_single_deg, p_single, backlash_gain_per_mm : float or None
        Single-drive backlash law ``amp (1 + gain (J - 0.1)) s^p`` (deg, -, 1/mm).
    amp_dual_deg, p_dual : float or None
        Dual-drive backlash law ``amp s^p`` (deg, -).
    amp_bearing_deg, amp_bearing_per_mm, q_bearing, q_bearing_per_mm : float or None
        Bearing law ``(amp + k y1) s^(q + k' y1)`` (deg, deg/mm, -, 1/mm).

    A law parameter left None takes the configuration's ``[encoders.twin]`` value
    (:meth:`laws`), else :data:`LAB_LAWS`, the seed lab's calibration (module
    docstring; docs/encoders.md): with it the analysis of the twin's log returns
    the seed's figures by construction.
    """

    drive: Literal["single", "dual"] = "single"
    y1_mm: float = 0.0
    y2_mm: float = 0.0
    eccentricity_um: float = 10.0
    eccentricity_phase_deg: float = 30.0
    noise_counts: float = 0.5
    hysteresis: float = 0.08
    speed_deg_s: float = 1.0
    # Law parameters: None takes the configuration's [encoders.twin] value (the
    # EncoderSet's ``twin_laws``), else the seed lab's calibration (LAB_LAWS).
    amp_single_deg: float | None = None
    p_single: float | None = None
    backlash_gain_per_mm: float | None = None
    amp_dual_deg: float | None = None
    p_dual: float | None = None
    amp_bearing_deg: float | None = None
    amp_bearing_per_mm: float | None = None
    q_bearing: float | None = None
    q_bearing_per_mm: float | None = None

    def __post_init__(self) -> None:
        if self.drive not in ("single", "dual"):
            raise InputError(f"MechanismTwin: drive must be 'single' or 'dual', got {self.drive!r}")
        for f in dataclasses.fields(self):
            if f.name == "drive":
                continue
            v = getattr(self, f.name)
            if v is None and f.name in LAB_LAWS:
                continue
            if not (isinstance(v, numbers.Real) and np.isfinite(v)):
                raise InputError(f"MechanismTwin: {f.name} must be a finite number, got {v!r}")
        for name in ("y1_mm", "y2_mm"):
            if abs(getattr(self, name)) > MAX_OFFSET_MM:
                raise InputError(
                    f"MechanismTwin: |{name}| must be at most {MAX_OFFSET_MM:g} mm, "
                    f"got {getattr(self, name)!r}"
                )
        if self.speed_deg_s <= 0 or self.noise_counts < 0:
            raise InputError(
                "MechanismTwin: speed_deg_s must be > 0 and noise_counts >= 0, got "
                f"{self.speed_deg_s!r} and {self.noise_counts!r}"
            )

    def laws(self, encoders: EncoderSet) -> dict[str, float]:
        """The law parameters in use: this twin's, else the configuration's, else the lab's.

        Parameters
        ----------
        encoders : EncoderSet
            Its ``twin_laws`` (``[encoders.twin]``).

        Returns
        -------
        dict of str to float
            Every key of :data:`LAB_LAWS`.
        """
        cfg = dict(getattr(encoders, "twin_laws", ()))
        out = {}
        for k, lab in LAB_LAWS.items():
            v = getattr(self, k)
            out[k] = float(v) if v is not None else float(cfg.get(k, lab))
        return out

    def backlash_mm(self, encoders: EncoderSet) -> float:
        """Minimum backlash ``J_min`` at this ``y2_mm`` (mm): Eq. 6 at y2 = 0, Eq. 7 above.

        Parameters
        ----------
        encoders : EncoderSet
            For the gear train (module, teeth, centre distance).

        Returns
        -------
        float
            ``J_min`` (mm).
        """
        g = encoders.gears
        if self.y2_mm == 0:
            return minimum_backlash_mm(g.center_distance_mm, g.module_mm)
        return float(jmin_from_y2_mm(self.y2_mm, g.center_distance_mm, g.reference_diameter_mm))

    def errors(
        self, encoders: EncoderSet, e_deg: FloatArray, going_down: NDArray[np.bool_]
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Transmission errors at true elevations.

        Parameters
        ----------
        encoders : EncoderSet
        e_deg : ndarray, shape (n,)
            True elevations (deg).
        going_down : ndarray of bool, shape (n,)

        Returns
        -------
        d_minus_a, d_minus_b, d_minus_c : ndarray, shape (n,)
            Backlash, second motor and bearing errors (deg).
        """
        lo, hi = encoders.elevation_range_deg
        law = self.laws(encoders)
        s = np.clip((e_deg - lo) / (hi - lo), 0.0, 1.0)
        hyst = 1.0 + self.hysteresis * going_down * (1.0 - s) * 4 * s
        if self.drive == "single":
            j = self.backlash_mm(encoders)
            amp = law["amp_single_deg"] * (1.0 + law["backlash_gain_per_mm"] * (j - 0.1))
            p = law["p_single"]
        else:
            amp, p = law["amp_dual_deg"], law["p_dual"]
        e_a = amp * s**p * hyst
        e_b = -0.9 * e_a if self.drive == "dual" else np.zeros_like(e_a)
        amp_c = law["amp_bearing_deg"] + law["amp_bearing_per_mm"] * self.y1_mm
        q = law["q_bearing"] + law["q_bearing_per_mm"] * self.y1_mm
        e_c = amp_c * s**q * hyst
        return e_a, e_b, e_c


@dataclass
class TwinTruth(Result):
    """What :func:`simulate_log` used to make a log (arrays of shape (n,)).

    Attributes
    ----------
    t_s : ndarray
        Times (s).
    elevation_deg : ndarray
        True elevation (deg).
    backlash_deg, bearing_deg, motor_b_deg : ndarray or None
        The transmission errors D - A, D - C, D - B (deg) at each channel's delayed
        elevation; None where the channel is absent (``motor_b_deg`` with one motor).
    eccentricity_deg : ndarray or None
        D's scale error (deg, Eq. 2), None without D.
    """

    t_s: FloatArray
    elevation_deg: FloatArray
    backlash_deg: FloatArray | None = None
    bearing_deg: FloatArray | None = None
    motor_b_deg: FloatArray | None = None
    eccentricity_deg: FloatArray | None = None

    def error_deg(self, name: str) -> FloatArray:
        """The truth the analysis' error ``name`` estimates (deg), referenced like it.

        ``D - X`` carries D's own eccentricity too: the truth of ``backlash``
        is ``backlash_deg + eccentricity - eccentricity[0]`` (and so on).

        Parameters
        ----------
        name : str
            A key of :data:`ERRORS`.

        Returns
        -------
        ndarray, shape (n,)
            The true error (deg) per sample.
        """
        from ..errors import InputError

        law = (
            getattr(self, f"{name}_deg", None)
            if name in ("backlash", "bearing", "motor_b")
            else None
        )
        if law is None:
            raise InputError(f"the twin has no truth for error {name!r}")
        ecc = self.eccentricity_deg if self.eccentricity_deg is not None else np.zeros_like(law)
        return law + ecc - ecc[0] - law[0]


def _counts(angle_shaft_deg: FloatArray, ch: EncoderChannel, rng, noise: float):
    c = ch.sign * angle_shaft_deg / 360.0 * ch.counts_per_rev
    c = np.round(c + rng.normal(scale=noise, size=c.shape)).astype(np.int64)
    c = c + ch.zero_offset_counts
    if ch.counter_bits is not None:
        c = np.mod(c, np.int64(1) << np.int64(ch.counter_bits))
    return c


def counts_from_angle(
    angle_shaft_deg: FloatArray, channel: EncoderChannel, noise_counts: FloatArray | float = 0.0
) -> NDArray[np.int64]:
    """One channel's raw counter values for true shaft angles (what :func:`simulate_log` writes).

    For a sample-by-sample twin (the monitor's live source): sign and
    resolution, the given count noise added before rounding, the zero offset,
    then the wrap-around at ``counter_bits``.

    Parameters
    ----------
    angle_shaft_deg : ndarray, shape (n,)
        The angle the encoder turns through (deg): the axis angle for C and D,
        the axis angle times the gear ratio for the motors A and B.
    channel : EncoderChannel
    noise_counts : ndarray, shape (n,), or float
        Noise added to the exact counts before rounding (counts).

    Returns
    -------
    ndarray of int64, shape (n,)
    """
    c = channel.sign * np.asarray(angle_shaft_deg, dtype=float) / 360.0 * channel.counts_per_rev
    c = np.round(c + noise_counts).astype(np.int64) + channel.zero_offset_counts
    if channel.counter_bits is not None:
        c = np.mod(c, np.int64(1) << np.int64(channel.counter_bits))
    return c


def simulate_log(
    encoders: EncoderSet, twin: MechanismTwin | None = None, *, cycles: int = 1, seed: int = 0
) -> tuple[dict[str, np.ndarray], TwinTruth]:
    """The twin's encoder log and the truth used to make it.

    Parameters
    ----------
    encoders : EncoderSet
        Channels, gear ratio, sampling rate and elevation range.
    twin : MechanismTwin, optional
        Default: the seed-lab preset, single drive.
    cycles : int
        Up-pause-down cycles (:func:`motion_profile`).
    seed : int
        Of the count noise.

    Returns
    -------
    columns : dict of str -> ndarray, shape (n,)
        ``t_s`` (s) and ``<ch>_counts`` (int64) per channel: docs/formats.md, ``encoders``.
    truth : TwinTruth

    Raises
    ------
    InputError
        ``cycles`` < 1, or a dual drive without ``[encoders.b]``.
    """
    twin = MechanismTwin() if twin is None else twin
    if int(cycles) != cycles or cycles < 1:
        raise InputError(f"simulate_log: cycles must be an integer >= 1, got {cycles!r}")
    if twin.drive == "dual" and encoders.b is None:
        raise InputError(
            "simulate_log: drive 'dual' needs the second motor's encoder [encoders.b] "
            "in the configuration"
        )
    rng = np.random.default_rng(seed)
    lo, hi = encoders.elevation_range_deg
    t, e = motion_profile(
        encoders.sample_rate_hz,
        low_deg=lo,
        high_deg=hi,
        speed_deg_s=twin.speed_deg_s,
        cycles=cycles,
    )
    ratio = encoders.gears.ratio
    out: dict[str, np.ndarray] = {"t_s": t}
    truth = TwinTruth(t, e)
    for ch, x in encoders.channels.items():
        e_seen = np.interp(t - x.delay_s, t, e)
        going_down = np.gradient(e_seen, t) < -1e-6
        e_a, e_b, e_c = twin.errors(encoders, e_seen, going_down)
        if ch == "d":
            # the eccentricity is the ring scale's (Eq. 1-2, radius R of the scale); a
            # rotary encoder as D has no configured radius and gets none
            ecc = (
                np.zeros_like(e_seen)
                if x.scale_radius_mm is None
                else eccentricity_error_exact_deg(
                    e_seen,
                    twin.eccentricity_um * 1e-3,
                    x.scale_radius_mm,
                    twin.eccentricity_phase_deg,
                )
            )
            angle = e_seen + ecc
            truth.eccentricity_deg = ecc
        elif ch == "a":
            angle = (e_seen - e_a) * ratio
            truth.backlash_deg = e_a
        elif ch == "b":
            if twin.drive == "single":
                continue  # no second motor installed
            angle = (e_seen - e_b) * ratio
            truth.motor_b_deg = e_b
        else:
            angle = e_seen - e_c
            truth.bearing_deg = e_c
        out[f"{ch}_counts"] = _counts(angle, x, rng, twin.noise_counts)
    return out, truth
