"""The compiled elevation mechanism: gear train and encoder channels (Xu et al. 2023, Sec. 2).

:meth:`EncoderSet.from_config` reads an ``[encoders]`` section of the configuration
(docs/config.md) once and turns it into plain frozen dataclasses; every algorithm of
:mod:`antenna_metrology.encoders` takes an :class:`EncoderSet`, never the schema.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError

if TYPE_CHECKING:  # the schema is read by duck typing, never imported at run time
    from ..config.models import ElevationEncoder, EncodersSection, Gears

__all__ = ["CHANNELS", "EncoderChannel", "EncoderSet", "GearTrain"]

#: channel name -> where it sits (Xu et al. Fig. 3)
CHANNELS = {
    "a": "motor A's driving gear",
    "b": "motor B's driving gear",
    "c": "elevation shaft end",
    "d": "magnetic scale on the elevation gear (the reference)",
}


@dataclass(frozen=True)
class GearTrain:
    """Elevation gear and driving gear (Xu et al. Sec. 3.4, Table 2).

    Attributes
    ----------
    elevation_teeth, driving_teeth : int
        Tooth counts ``z2`` (elevation gear) and ``z1`` (driving gear).
    module_mm : float
        Normal module ``m_n`` (mm).
    """

    elevation_teeth: int
    driving_teeth: int
    module_mm: float

    @classmethod
    def from_config(cls, gears: Gears) -> GearTrain:
        """Compile an ``[encoders.gears]`` table."""
        return cls(int(gears.elevation_teeth), int(gears.driving_teeth), float(gears.module_mm))

    @property
    def ratio(self) -> float:
        """Driving-gear turns per elevation-gear turn, ``z2 / z1`` (dimensionless)."""
        return self.elevation_teeth / self.driving_teeth

    @property
    def center_distance_mm(self) -> float:
        """Standard centre distance ``a = m (z1 + z2) / 2`` (mm)."""
        return self.module_mm * (self.elevation_teeth + self.driving_teeth) / 2.0

    @property
    def reference_diameter_mm(self) -> float:
        """Reference diameter of the elevation gear, ``d = m z2`` (mm; Eq. 7's ``d``)."""
        return self.module_mm * self.elevation_teeth


@dataclass(frozen=True)
class EncoderChannel:
    """One encoder channel, referred to the elevation axis.

    A reading ``u`` (counts, unwrapped) is the axis angle
    ``sign (u - zero_offset_counts) 360 / counts_per_rev / ratio`` (deg).

    Attributes
    ----------
    name : str
        ``"a"``, ``"b"``, ``"c"`` or ``"d"``.
    counts_per_rev : float
        Counts per revolution of the shaft the encoder sits on (a ring scale:
        ``2 pi R / pitch``).
    sign : int
        +1 or -1 (mounting direction).
    zero_offset_counts : int
        Count at zero angle.
    counter_bits : int or None
        Hardware counter width (wrap-around); None for a counter that does not wrap.
    delay_s : float
        Reporting delay of the channel (s; Eq. 4).
    ratio : float
        Shaft turns per elevation-axis turn: the gear ratio for the motors A, B, 1 for C, D.
    scale_radius_mm : float or None
        Installation radius of a ring scale (mm; Eq. 1-3's ``R``), None for a rotary encoder.
    """

    name: str
    counts_per_rev: float
    sign: int = 1
    zero_offset_counts: int = 0
    counter_bits: int | None = None
    delay_s: float = 0.0
    ratio: float = 1.0
    scale_radius_mm: float | None = None

    @classmethod
    def from_config(cls, name: str, enc: ElevationEncoder, ratio: float = 1.0) -> EncoderChannel:
        """Compile one ``[encoders.<name>]`` table (``ratio``: the gear ratio for A and B)."""
        if enc.counts_per_rev is not None:
            cpr = float(enc.counts_per_rev)
        else:
            cpr = 2 * math.pi * float(enc.scale_radius_mm) * 1e3 / float(enc.line_pitch_um)
        return cls(
            name=name,
            counts_per_rev=cpr,
            sign=int(enc.sign),
            zero_offset_counts=int(enc.zero_offset_counts),
            counter_bits=None if enc.counter_bits is None else int(enc.counter_bits),
            delay_s=float(enc.delay_s),
            ratio=float(ratio),
            scale_radius_mm=None if enc.scale_radius_mm is None else float(enc.scale_radius_mm),
        )

    @property
    def count_deg(self) -> float:
        """One count as an elevation-axis angle, ``360 / counts_per_rev / ratio`` (deg)."""
        return 360.0 / self.counts_per_rev / self.ratio


@dataclass(frozen=True)
class EncoderSet:
    """The elevation mechanism's encoders (compiled from ``[encoders]``).

    A and B sit on the two motors' driving gears, C on the elevation shaft end, D is
    the magnetic-scale readhead on the elevation gear (Xu et al. Fig. 3).

    Attributes
    ----------
    gears : GearTrain
    bearing_span_mm : float
        Centre distance ``b`` of the shaft's bearings (mm; Eq. 5).
    sample_rate_hz : float
        Logging rate (Hz).
    elevation_range_deg : tuple of float
        ``(low, high)`` of the motion (deg).
    a, b, c, d : EncoderChannel or None
        The channels; None where not installed.
    max_axis_speed_deg_s : float
        Largest speed the elevation axis can reach (deg/s): each channel's physical
        rate limit (its counts per sample through the gear ratio) follows from it.
    reference_window_s : float
        Length of the window the errors are referenced to (s): the first rest of the
        log, averaged (not one sample).
    twin_laws : tuple of (str, float)
        ``[encoders.twin]``: the mechanism twin's law parameters at this scale
        (:class:`~.twin.MechanismTwin` takes any it is not given); empty: the
        seed lab's calibration.
    """

    gears: GearTrain
    bearing_span_mm: float
    sample_rate_hz: float
    elevation_range_deg: tuple[float, float]
    a: EncoderChannel | None = None
    b: EncoderChannel | None = None
    c: EncoderChannel | None = None
    d: EncoderChannel | None = None
    max_axis_speed_deg_s: float = 5.0
    reference_window_s: float = 1.0
    twin_laws: tuple[tuple[str, float], ...] = ()

    @classmethod
    def from_config(cls, section: EncodersSection) -> EncoderSet:
        """Compile an ``[encoders]`` section (``cfg.encoders`` of :func:`load_config`)."""
        gears = GearTrain.from_config(section.gears)
        chans: dict[str, Any] = {}
        for ch in CHANNELS:
            x = getattr(section, ch)
            chans[ch] = (
                None
                if x is None
                else EncoderChannel.from_config(ch, x, gears.ratio if ch in "ab" else 1.0)
            )
        lo, hi = section.elevation_range_deg
        tw = getattr(section, "twin", None)
        laws = tw.model_dump(exclude_none=True) if tw is not None else {}
        return cls(
            gears=gears,
            bearing_span_mm=float(section.bearing_span_mm),
            sample_rate_hz=float(section.sample_rate_hz),
            elevation_range_deg=(float(lo), float(hi)),
            **chans,
            max_axis_speed_deg_s=float(getattr(section, "max_axis_speed_deg_s", 5.0)),
            reference_window_s=float(getattr(section, "reference_window_s", 1.0)),
            twin_laws=tuple((k, float(v)) for k, v in laws.items()),
        )

    def rate_limit_counts(self, name: str, dt_s: ArrayLike) -> NDArray[np.float64]:
        """Largest plausible change of a channel's counter over ``dt_s`` (counts).

        ``1.5 max_axis_speed_deg_s dt / count_deg + 5``: the configured axis speed
        through the channel's ratio (a motor turns ``ratio`` times faster), with 50 %
        for timing jitter and acceleration and 5 counts for noise and rounding.

        Parameters
        ----------
        name : {"a", "b", "c", "d"}
            The channel.
        dt_s : array_like, shape (m,)
            Time between consecutive samples (s).

        Returns
        -------
        ndarray, shape (m,)
            The limit (counts).
        """
        ch = self.channel(name)
        dt = np.asarray(dt_s, dtype=float)
        return 1.5 * self.max_axis_speed_deg_s * dt / ch.count_deg + 5.0

    @property
    def period_s(self) -> float:
        """Sampling period ``1 / sample_rate_hz`` (s)."""
        return 1.0 / self.sample_rate_hz

    @property
    def channels(self) -> dict[str, EncoderChannel]:
        """The configured channels by name, in the order a, b, c, d."""
        return {ch: x for ch in CHANNELS if (x := getattr(self, ch)) is not None}

    def channel(self, name: str) -> EncoderChannel:
        """One configured channel.

        Parameters
        ----------
        name : {"a", "b", "c", "d"}
            The channel (A, B on the motors, C on the shaft, D the ring scale).

        Returns
        -------
        EncoderChannel

        Raises
        ------
        InputError
            Not a channel name, or the channel is not configured.
        """
        if name not in CHANNELS:
            raise InputError(f"encoder channel {name!r} is not one of {sorted(CHANNELS)}")
        x = getattr(self, name)
        if x is None:
            raise InputError(f"encoder channel {name!r} is not configured ([encoders.{name}])")
        return x
