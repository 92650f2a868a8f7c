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

from dataclasses import dataclass
from typing import Literal

import numpy as np

from ..config.models import ElevationEncoder, EncodersSection
from .mechanism import eccentricity_error_exact_deg, jmin_from_y2_mm, minimum_backlash_mm

__all__ = ["MechanismTwin", "motion_profile", "simulate_log"]


def motion_profile(
    rate_hz: float,
    *,
    low_deg: float = 5.0,
    high_deg: float = 90.0,
    speed_deg_s: float = 1.0,
    pause_s: float = 1.0,
    rest_s: float = 1.0,
    cycles: int = 1,
) -> tuple[np.ndarray, np.ndarray]:
    """Times (s) and true elevations (deg) of the seed's up-pause-down cycle(s)."""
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


@dataclass(frozen=True)
class MechanismTwin:
    """Parameters of the twin (the ``seed-lab`` preset by default)."""

    drive: Literal["single", "dual"] = "single"
    y1_mm: float = 0.0
    y2_mm: float = 0.0
    eccentricity_um: float = 10.0
    eccentricity_phase_deg: float = 30.0
    noise_counts: float = 0.5
    hysteresis: float = 0.08
    speed_deg_s: float = 1.0
    # Law parameters, calibrated so that the analysis of the twin's own log
    # (eccentricity, hysteresis, noise included) returns the seed's figures
    # (docs/encoders.md): the first-guess values of the table above, refined by
    # six fixed-point rounds.
    amp_single_deg: float = 0.38853
    p_single: float = 0.95680
    backlash_gain_per_mm: float = 0.79625
    amp_dual_deg: float = 0.11788
    p_dual: float = 1.25936
    amp_bearing_deg: float = 0.051617
    amp_bearing_per_mm: float = 0.12940
    q_bearing: float = 1.13422
    q_bearing_per_mm: float = -0.25833

    def backlash_mm(self, enc: EncodersSection) -> float:
        """J_min at this y2 (Eq. 6 at y2 = 0, Eq. 7 above)."""
        g = enc.gears
        a = g.module_mm * (g.elevation_teeth + g.driving_teeth) / 2.0
        if self.y2_mm == 0:
            return minimum_backlash_mm(a, g.module_mm)
        return float(jmin_from_y2_mm(self.y2_mm, a, g.module_mm * g.elevation_teeth))

    def errors(self, enc: EncodersSection, e_deg: np.ndarray, going_down: np.ndarray):
        """Transmission errors (deg): D - A, D - B, D - C at true elevations."""
        lo, hi = enc.elevation_range_deg
        s = np.clip((e_deg - lo) / (hi - lo), 0.0, 1.0)
        hyst = 1.0 + self.hysteresis * going_down * (1.0 - s) * 4 * s
        if self.drive == "single":
            j = self.backlash_mm(enc)
            amp = self.amp_single_deg * (1.0 + self.backlash_gain_per_mm * (j - 0.1))
            p = self.p_single
        else:
            amp, p = self.amp_dual_deg, self.p_dual
        e_a = amp * s**p * hyst
        e_b = -0.9 * e_a if self.drive == "dual" else np.zeros_like(e_a)
        amp_c = self.amp_bearing_deg + self.amp_bearing_per_mm * self.y1_mm
        q = self.q_bearing + self.q_bearing_per_mm * self.y1_mm
        e_c = amp_c * s**q * hyst
        return e_a, e_b, e_c


def _counts(angle_shaft_deg: np.ndarray, enc: ElevationEncoder, rng, noise: float):
    c = enc.sign * angle_shaft_deg / 360.0 * enc.counts_per_revolution()
    c = np.round(c + rng.normal(scale=noise, size=c.shape)).astype(np.int64)
    c = c + enc.zero_offset_counts
    if enc.counter_bits is not None:
        c = np.mod(c, np.int64(1) << np.int64(enc.counter_bits))
    return c


def simulate_log(
    enc: EncodersSection, twin: MechanismTwin | None = None, *, cycles: int = 1, seed: int = 0
) -> tuple[dict[str, np.ndarray], dict]:
    """Encoder log columns (docs/formats.md) and the truth used to make them."""
    twin = MechanismTwin() if twin is None else twin
    rng = np.random.default_rng(seed)
    lo, hi = enc.elevation_range_deg
    t, e = motion_profile(
        enc.sample_rate_hz, low_deg=lo, high_deg=hi, speed_deg_s=twin.speed_deg_s, cycles=cycles
    )
    ratio = enc.gears.ratio

    def at_delay(enc_x: ElevationEncoder | None, base_t):
        d = 0.0 if enc_x is None else enc_x.delay_s
        return np.interp(base_t - d, t, e)

    out: dict[str, np.ndarray] = {"t_s": t}
    truth = {"t_s": t, "elevation_deg": e}
    for ch in "abcd":
        x = getattr(enc, ch)
        if x is None:
            continue
        e_seen = at_delay(x, t)
        going_down = np.gradient(e_seen, t) < -1e-6
        e_a, e_b, e_c = twin.errors(enc, e_seen, going_down)
        if ch == "d":
            r = x.scale_radius_mm if x.scale_radius_mm is not None else 71.5
            ecc = eccentricity_error_exact_deg(
                e_seen, twin.eccentricity_um * 1e-3, r, twin.eccentricity_phase_deg
            )
            angle = e_seen + ecc
            truth["eccentricity_deg"] = ecc
        elif ch == "a":
            angle = (e_seen - e_a) * ratio
            truth["backlash_deg"] = e_a
        elif ch == "b":
            if twin.drive == "single":
                continue  # no second motor installed
            angle = (e_seen - e_b) * ratio
            truth["motor_b_deg"] = e_b
        else:
            angle = e_seen - e_c
            truth["bearing_deg"] = e_c
        out[f"{ch}_counts"] = _counts(angle, x, rng, twin.noise_counts)
    return out, truth
