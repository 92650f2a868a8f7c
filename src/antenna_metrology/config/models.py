"""Typed configuration of a telescope's metrology set-up (pydantic v2 models).

One TOML file describes the set-up; each chain's section is optional, but at
least one must be present. Lengths are mm, angles degrees, wavelengths nm;
every field name carries its unit. Unknown keys are errors (a misspelt key must
not be silently ignored). See ``docs/config.md`` and the commented examples that
``antmet twin init`` writes.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

import numpy as np
from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    PositiveFloat,
    model_validator,
)

from ..frames import POSE_FIELDS, transform_points

__all__ = [
    "Beam",
    "Detector",
    "ElevationEncoder",
    "EncodersSection",
    "FbgNoise",
    "FbgPlausibility",
    "FbgScreening",
    "FbgSection",
    "FbgTwin",
    "Fibre",
    "Gears",
    "HexapodLimits",
    "HexapodSection",
    "Leg",
    "Material",
    "MetrologyConfig",
    "OpticsSection",
    "PoseSpec",
    "PsdSection",
    "StrainSensor",
    "Telescope",
    "TemperatureSensor",
]


def _finite(v: float) -> float:
    if not math.isfinite(v):
        raise ValueError("must be a finite number")
    return v


Finite = Annotated[float, AfterValidator(_finite)]


def _exactly_int(v: object) -> object:
    # a Literal of integers also matches True and 1.0 (they compare equal): not here
    if type(v) is not int:
        raise ValueError(f"expected an integer, got {type(v).__name__} (a sign is 1 or -1)")
    return v


#: an integer that fits in 64 bits (counters are int64 arrays downstream)
Int64 = Annotated[int, Field(ge=-(2**63), le=2**63 - 1)]
#: a positive integer that fits in 64 bits
PositiveInt64 = Annotated[int, Field(gt=0, le=2**63 - 1)]


Sign = Annotated[Literal[1, -1], BeforeValidator(_exactly_int)]
Vec3 = tuple[Finite, Finite, Finite]
Name = Annotated[str, Field(pattern=r"^[A-Za-z0-9_.\-]+$", min_length=1, max_length=64)]


class _Model(BaseModel):
    # no NaN / infinity in any float; files are validated strictly (no str -> number,
    # bool -> int, float -> int) in JSON mode by loader.parse_config
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


def _unique(names: list[str], what: str) -> None:
    seen: set[str] = set()
    for n in names:
        if n in seen:
            raise ValueError(f"duplicate {what} name {n!r}")
        seen.add(n)


def _norm(v: tuple[float, float, float]) -> float:
    # hypot scales: no overflow for 1e200 components, where a sum of squares is inf
    return math.hypot(*(float(c) for c in v))


def _unit(v) -> np.ndarray | None:
    """``v`` scaled to unit length without overflow; None for the zero vector."""
    n = _norm(v)
    if n == 0 or not math.isfinite(n):
        return None
    return np.asarray(v, dtype=float) / n


class PoseSpec(_Model):
    """A pose ``child2parent`` (docs/conventions.md); omitted components are 0."""

    x_mm: Finite = 0.0
    y_mm: Finite = 0.0
    z_mm: Finite = 0.0
    rx_deg: Finite = 0.0
    ry_deg: Finite = 0.0
    rz_deg: Finite = 0.0

    def as_array(self) -> np.ndarray:
        """The pose vector ``(6,)``."""
        return np.array([getattr(self, k) for k in POSE_FIELDS])


class Telescope(_Model):
    """Which telescope (or lab model) the file describes."""

    name: Name
    description: str = ""


# --------------------------------------------------------------------------- PSD


class Detector(_Model):
    """A position-sensitive detector on the subreflector body.

    ``mount`` is ``detector2body``: the detector's active surface is its local
    z = 0 plane, spots are reported as ``(u_mm, v_mm)`` along its local x and y,
    the centre of the active area at u = v = 0.
    """

    name: Name
    mount: PoseSpec = PoseSpec()
    size_mm: tuple[PositiveFloat, PositiveFloat] = (10.0, 10.0)
    resolution_um: Annotated[float, Field(ge=0)] = 1.0
    noise_um: Annotated[float, Field(ge=0)] = 1.0
    readout: Literal["lateral-effect", "imaging"] = "lateral-effect"


class Beam(_Model):
    """A calibrated laser beam: a 3D line in the antenna frame.

    Give ``origin_mm`` and exactly one of ``direction`` (any length, towards the
    detectors) or ``through_mm`` (a second point on the beam). The unit
    direction is computed by ``antenna_metrology.psd.Layout.from_config``.
    """

    name: Name
    origin_mm: Vec3
    direction: Vec3 | None = None
    through_mm: Vec3 | None = None
    detector: Name | None = None

    @model_validator(mode="after")
    def _line(self) -> Beam:
        if (self.direction is None) == (self.through_mm is None):
            raise ValueError("give exactly one of 'direction' or 'through_mm'")
        if self.direction is not None and _norm(self.direction) == 0:
            raise ValueError("'direction' must not be the zero vector")
        if self.through_mm is not None and self.through_mm == self.origin_mm:
            raise ValueError("'through_mm' must differ from 'origin_mm'")
        return self


class PsdSection(_Model):
    """The optical chain: laser beams and the detectors on the subreflector."""

    body_nominal: PoseSpec = PoseSpec()
    firing: Literal["multiplexed", "simultaneous"] = "multiplexed"
    dropout_probability: Annotated[float, Field(ge=0, lt=1)] = 0.0
    #: Fit test of the pose solvers: a frame whose chi^2 p-value is below this is ``poor-fit``.
    poor_fit_p_value: Annotated[float, Field(ge=0, lt=1)] = 1e-3
    detectors: Annotated[list[Detector], Field(min_length=1)]
    beams: Annotated[list[Beam], Field(min_length=1)]

    @model_validator(mode="after")
    def _refs(self) -> PsdSection:
        _unique([d.name for d in self.detectors], "detector")
        _unique([b.name for b in self.beams], "beam")
        known = {d.name for d in self.detectors}
        for i, b in enumerate(self.beams):
            if b.detector is not None and b.detector not in known:
                raise ValueError(
                    f"beams[{i}] ({b.name!r}): detector {b.detector!r} is not one of "
                    f"{sorted(known)}"
                )
        return self


# --------------------------------------------------------------------------- FBG


class Material(_Model):
    """Isotropic leg material. The FBG seed prints E = 7300 MPa for its aluminium
    model, almost certainly a slip for 73 000 MPa; the examples use 73 000."""

    youngs_modulus_mpa: PositiveFloat
    poisson_ratio: Annotated[float, Field(gt=0, lt=0.5)]
    density_kg_m3: PositiveFloat
    thermal_expansion_per_k: Annotated[float, Field(ge=0, lt=1e-3)] = 23e-6
    shear_correction: Annotated[float, Field(gt=0, le=1)] = 0.887


class Fibre(_Model):
    """FBG fibre constants (Zhao et al. 2019, Eq. 16 and 19)."""

    photoelastic_pe: Annotated[float, Field(ge=0, lt=1)] = 0.22
    thermal_expansion_per_k: Annotated[float, Field(ge=0, lt=1e-4)] = 0.55e-6
    thermo_optic_per_k: Annotated[float, Field(ge=0, lt=1e-4)] = 6.7e-6


class Leg(_Model):
    """A support leg: a straight circular member from ``base_mm`` to ``end_mm``.

    Local x runs from base to end; ``y_axis`` (any length, perpendicular to x)
    fixes local y, and z = x cross y. The base is clamped. The compiled form
    (length, ``leg2global`` frame) is ``antenna_metrology.fbg.LegGeometry``.
    """

    name: Name
    base_mm: Vec3
    end_mm: Vec3
    y_axis: Vec3
    radius_mm: PositiveFloat
    n_elements: Annotated[int, Field(ge=1, le=64)] = 1
    element: Literal["linear", "higher-order"] = "higher-order"

    @model_validator(mode="after")
    def _frame(self) -> Leg:
        x = _unit(np.subtract(self.end_mm, self.base_mm, dtype=float))
        if x is None:
            raise ValueError("'end_mm' must differ from 'base_mm' (by a finite length)")
        y = _unit(self.y_axis)
        if y is None:
            raise ValueError("'y_axis' must not be the zero vector")
        # on unit vectors: a dot product of raw 1e200 components overflows to inf / inf
        cos = abs(float(np.dot(x, y)))
        if not cos <= 1e-6:
            raise ValueError(
                f"'y_axis' must be perpendicular to the leg axis (base -> end); "
                f"|cos(angle)| = {cos:.3g}, expected < 1e-6"
            )
        return self


class StrainSensor(_Model):
    """An FBG strain sensor on a leg's surface at ``(x, theta, beta)``.

    Position along the leg is ``x_mm`` from the base or ``x_frac`` of its length
    (exactly one). ``theta_deg`` is measured from local +y towards +z, ``beta_deg``
    from the leg axis towards increasing theta.
    """

    name: Name
    leg: Name
    x_mm: Finite | None = None
    x_frac: Annotated[float, Field(ge=0, le=1)] | None = None
    theta_deg: Finite
    beta_deg: Annotated[float, Field(ge=-90, le=90)]
    wavelength_ref_nm: Annotated[float, Field(gt=800, lt=1700)]
    band_nm: tuple[Finite, Finite] | None = None
    max_jump_pm: PositiveFloat | None = None
    temperature_sensor: Name | None = None

    @model_validator(mode="after")
    def _check(self) -> StrainSensor:
        if self.max_jump_pm is not None:
            raise ValueError(
                "'max_jump_pm' is no longer used: samples are screened by the spike "
                "detector of [fbg.screening] (a load step is not a fault); remove the key"
            )
        if (self.x_mm is None) == (self.x_frac is None):
            raise ValueError("give exactly one of 'x_mm' or 'x_frac'")
        if self.band_nm is not None:
            lo, hi = self.band_nm
            if not lo < hi:
                raise ValueError(
                    f"'band_nm' must be (low, high) with low < high, got {self.band_nm}"
                )
            if not lo <= self.wavelength_ref_nm <= hi:
                raise ValueError(
                    f"'wavelength_ref_nm' {self.wavelength_ref_nm} lies outside 'band_nm' "
                    f"{self.band_nm}"
                )
        return self


class TemperatureSensor(_Model):
    """A temperature reading assigned to a leg: an FBG temperature sensor (give its
    reference wavelength and sensitivity) or a thermometer reporting in deg C."""

    name: Name
    leg: Name | None = None
    kind: Literal["fbg", "thermometer"]
    wavelength_ref_nm: Annotated[float, Field(gt=800, lt=1700)] | None = None
    sensitivity_pm_per_k: PositiveFloat | None = None

    @model_validator(mode="after")
    def _check(self) -> TemperatureSensor:
        if self.kind == "fbg" and (
            self.wavelength_ref_nm is None or self.sensitivity_pm_per_k is None
        ):
            raise ValueError(
                "an FBG temperature sensor needs 'wavelength_ref_nm' and 'sensitivity_pm_per_k'"
            )
        if self.kind == "thermometer" and (
            self.wavelength_ref_nm is not None or self.sensitivity_pm_per_k is not None
        ):
            raise ValueError("a thermometer takes no 'wavelength_ref_nm' or 'sensitivity_pm_per_k'")
        return self


class FbgTwin(_Model):
    """Loads of the digital twin's forward model (the seed lab: 37.5 kg subreflector)."""

    payload_mass_kg: Annotated[float, Field(ge=0)] = 37.5
    platform_mass_kg: Annotated[float, Field(ge=0)] = 0.0
    payload_offset_mm: Vec3 = (0.0, 0.0, 0.0)
    gravity_m_s2: PositiveFloat = 9.80665
    elevation_axis: Vec3 = (1.0, 0.0, 0.0)
    platform_stiffness_factor: Annotated[float, Field(ge=1)] = 1000.0


class FbgNoise(_Model):
    """Read-out noise the FBG solve reports its one-sigma from (and screens against), and
    the inverse model's own error.

    ``model_error_fraction``: the platform displacement's error from the strain model
    itself, the error vector's length as a fraction of the displacement's (translation
    and rotation alike), added to the read-out noise's covariance, a third of its
    square on each component. The iFEM's Timoshenko shear against a beam's Saint-Venant
    surface shear gives 0.37 % (translation) and 0.39-0.44 % (rotation) on the telescope
    example and 0.27-0.28 % on the laboratory one (docs/fbg.md, "Model error"): a lower
    bound for a real structure; 0 reports the read-out noise alone.
    """

    wavelength_pm: Annotated[float, Field(gt=0, lt=1e3)] = 1.0
    temperature_k: Annotated[float, Field(ge=0, lt=100)] = 0.1
    model_error_fraction: Annotated[float, Field(ge=0, lt=0.5)] = 0.004


class FbgScreening(_Model):
    """Per-sensor spike detection (a Hampel filter over a short centred window).

    A sample is a ``spike`` when it differs from the median of the
    ``window_samples`` centred on it by more than ``threshold_sigma`` times the
    larger of the window's robust scale (1.4826 MAD) and the configured
    wavelength noise. A persistent change passes the filter; it is flagged
    ``step`` (kept, a real load change) when the medians before and after differ
    by more than ``step_pm``.
    """

    window_samples: Annotated[int, Field(ge=3, le=101)] = 7
    threshold_sigma: Annotated[float, Field(gt=2, le=100)] = 6.0
    step_pm: Annotated[float, Field(gt=0)] = 50.0
    chi2_p_value: Annotated[float, Field(gt=0, lt=0.5)] = 1e-4


class FbgPlausibility(_Model):
    """Physical bounds on every FBG input; a sample outside is ``implausible`` (with a
    hint at the likely unit mistake)."""

    strain_abs_max: Annotated[float, Field(gt=0, lt=1)] = 5e-3
    temperature_c: tuple[Finite, Finite] = (-60.0, 80.0)
    elevation_deg: tuple[Finite, Finite] = (-10.0, 100.0)
    wavelength_nm: tuple[Finite, Finite] = (800.0, 1700.0)

    @model_validator(mode="after")
    def _order(self) -> FbgPlausibility:
        for k in ("temperature_c", "elevation_deg", "wavelength_nm"):
            lo, hi = getattr(self, k)
            if not lo < hi:
                raise ValueError(f"'{k}' must be (low, high) with low < high, got {(lo, hi)}")
        return self


class FbgSection(_Model):
    """The contact chain: legs, strain and temperature sensors, constants."""

    material: Material
    fibre: Fibre = Fibre()
    reference_temperature_c: Finite = 20.0
    twin: FbgTwin = FbgTwin()
    noise: FbgNoise = FbgNoise()
    screening: FbgScreening = FbgScreening()
    plausibility: FbgPlausibility = FbgPlausibility()
    legs: Annotated[list[Leg], Field(min_length=1)]
    sensors: Annotated[list[StrainSensor], Field(min_length=1)]
    temperature_sensors: list[TemperatureSensor] = []

    @model_validator(mode="after")
    def _refs(self) -> FbgSection:
        _unique([leg.name for leg in self.legs], "leg")
        _unique(
            [s.name for s in self.sensors] + [t.name for t in self.temperature_sensors], "sensor"
        )
        legs = {leg.name: leg for leg in self.legs}
        temps = {t.name for t in self.temperature_sensors}
        for i, s in enumerate(self.sensors):
            if s.leg not in legs:
                raise ValueError(
                    f"sensors[{i}] ({s.name!r}): leg {s.leg!r} is not one of {sorted(legs)}"
                )
            leg = legs[s.leg]
            length = float(np.linalg.norm(np.subtract(leg.end_mm, leg.base_mm, dtype=float)))
            if s.x_mm is not None and not 0 <= s.x_mm <= length:
                raise ValueError(
                    f"sensors[{i}] ({s.name!r}): x_mm = {s.x_mm} lies outside the "
                    f"leg (0 to {length:.3f} mm)"
                )
            if s.temperature_sensor is not None and s.temperature_sensor not in temps:
                raise ValueError(
                    f"sensors[{i}] ({s.name!r}): temperature_sensor "
                    f"{s.temperature_sensor!r} is not one of {sorted(temps)}"
                )
        for i, t in enumerate(self.temperature_sensors):
            if t.leg is not None and t.leg not in legs:
                raise ValueError(
                    f"temperature_sensors[{i}] ({t.name!r}): leg {t.leg!r} is not "
                    f"one of {sorted(legs)}"
                )
        return self


# --------------------------------------------------------------------------- hexapod


class HexapodLimits(_Model):
    """Actuator and joint limits. ``stroke_mm`` bounds ``|L - L_nominal|``."""

    strut_min_mm: PositiveFloat
    strut_max_mm: PositiveFloat
    stroke_mm: PositiveFloat | None = None
    base_joint_max_deg: Annotated[float, Field(gt=0, le=90)]
    platform_joint_max_deg: Annotated[float, Field(gt=0, le=90)]

    @model_validator(mode="after")
    def _order(self) -> HexapodLimits:
        if not self.strut_min_mm < self.strut_max_mm:
            raise ValueError(
                f"'strut_min_mm' ({self.strut_min_mm}) must be below 'strut_max_mm' "
                f"({self.strut_max_mm})"
            )
        return self


class HexapodSection(_Model):
    """Stewart platform between the fixed platform (base) and the subreflector.

    ``base_joints_mm`` are in the fixed-platform frame, ``platform_joints_mm`` and
    ``pivot_mm`` in the subreflector frame; ``nominal`` is subreflector2platform.
    """

    base_joints_mm: Annotated[list[Vec3], Field(min_length=6, max_length=6)]
    platform_joints_mm: Annotated[list[Vec3], Field(min_length=6, max_length=6)]
    pivot_mm: Vec3 = (0.0, 0.0, 0.0)
    nominal: PoseSpec
    limits: HexapodLimits

    @model_validator(mode="after")
    def _geometry(self) -> HexapodSection:
        for key in ("base_joints_mm", "platform_joints_mm"):
            pts = np.asarray(getattr(self, key), dtype=float)
            d = np.linalg.norm(pts[:, None] - pts[None], axis=-1) + np.eye(6)
            if np.any(d < 1e-6):
                i, j = np.argwhere(d < 1e-6)[0]
                raise ValueError(f"{key}: joints {i + 1} and {j + 1} (of 6) coincide")
        p = transform_points(self.nominal.as_array(), np.asarray(self.platform_joints_mm, float))
        lengths = np.linalg.norm(p - np.asarray(self.base_joints_mm, float), axis=-1)
        lim = self.limits
        for i, length in enumerate(lengths):
            if not lim.strut_min_mm <= length <= lim.strut_max_mm:
                raise ValueError(
                    f"strut L{i + 1}: nominal length {length:.3f} mm lies outside limits "
                    f"[{lim.strut_min_mm}, {lim.strut_max_mm}] mm"
                )
        return self


# --------------------------------------------------------------------------- encoders


class ElevationEncoder(_Model):
    """One encoder channel.

    A rotary encoder gives ``counts_per_rev``; a linear scale on a ring (the
    magnetic scale, D) gives ``line_pitch_um`` (length per count) and
    ``scale_radius_mm`` instead. ``counter_bits`` is the hardware counter width
    (wrap-around is unwrapped); omit it for a counter that does not wrap.
    """

    counts_per_rev: PositiveInt64 | None = None
    line_pitch_um: PositiveFloat | None = None
    scale_radius_mm: PositiveFloat | None = None
    sign: Sign = 1
    zero_offset_counts: Int64 = 0
    counter_bits: Annotated[int, Field(ge=8, le=63)] | None = None
    delay_s: Annotated[float, Field(ge=0, lt=1)] = 0.0

    @model_validator(mode="after")
    def _kind(self) -> ElevationEncoder:
        rotary = self.counts_per_rev is not None
        linear = self.line_pitch_um is not None or self.scale_radius_mm is not None
        if rotary == linear:
            raise ValueError(
                "give either 'counts_per_rev' (rotary encoder) or both 'line_pitch_um' and "
                "'scale_radius_mm' (scale on a ring)"
            )
        if linear and (self.line_pitch_um is None or self.scale_radius_mm is None):
            raise ValueError("a ring scale needs both 'line_pitch_um' and 'scale_radius_mm'")
        return self


class Gears(_Model):
    """Elevation gear and driving gear (all required: the seed's are 198 and 38 teeth,
    module 1 mm, stated in ``seed-elevation-lab.toml``). The compiled form with the
    ratio is :class:`antenna_metrology.encoders.GearTrain`."""

    elevation_teeth: PositiveInt64
    driving_teeth: PositiveInt64
    module_mm: PositiveFloat


class EncoderTwinLaws(_Model):
    """``[encoders.twin]``: the mechanism twin's transmission-error laws at this scale.

    Each key overrides the seed-lab calibration of
    :class:`antenna_metrology.encoders.MechanismTwin` (docs/encoders.md "Twin"); a
    key left out keeps it. The errors are ``amp s^p`` over the arc (``s`` from 0 at
    the low end to 1 at the high end), in degrees at the elevation axis.
    """

    amp_single_deg: Annotated[float, Field(ge=0, le=10)] | None = None
    p_single: Annotated[float, Field(gt=0, le=10)] | None = None
    backlash_gain_per_mm: Annotated[float, Field(ge=0, le=100)] | None = None
    amp_dual_deg: Annotated[float, Field(ge=0, le=10)] | None = None
    p_dual: Annotated[float, Field(gt=0, le=10)] | None = None
    amp_bearing_deg: Annotated[float, Field(ge=0, le=10)] | None = None
    amp_bearing_per_mm: Annotated[float, Field(ge=-10, le=10)] | None = None
    q_bearing: Annotated[float, Field(gt=0, le=10)] | None = None
    q_bearing_per_mm: Annotated[float, Field(ge=-10, le=10)] | None = None


class EncodersSection(_Model):
    """The elevation mechanism's four encoders.

    A and B sit on the two motors' driving gears, C on the elevation shaft end,
    D is the magnetic-scale readhead on the elevation gear. A channel left out is
    unconfigured: a log that carries it is refused. The lab's values (gears, bearing
    span, sampling rate, elevation range) are required, not defaulted. Compiled by
    :meth:`antenna_metrology.encoders.EncoderSet.from_config`.
    """

    gears: Gears
    bearing_span_mm: PositiveFloat
    sample_rate_hz: PositiveFloat
    elevation_range_deg: tuple[Finite, Finite]
    a: ElevationEncoder | None = None
    b: ElevationEncoder | None = None
    c: ElevationEncoder | None = None
    d: ElevationEncoder | None = None
    #: largest speed of the elevation axis (deg/s): every channel's physical rate
    #: limit (counts per sample, through the gear ratio for the motors) follows
    max_axis_speed_deg_s: PositiveFloat = 5.0
    #: the errors are referenced to their mean over this window of the first rest (s)
    reference_window_s: PositiveFloat = 1.0
    #: the mechanism twin's laws at this scale (default: the seed lab's calibration)
    twin: EncoderTwinLaws | None = None

    @model_validator(mode="after")
    def _check(self) -> EncodersSection:
        lo, hi = self.elevation_range_deg
        if not lo < hi:
            raise ValueError(f"'elevation_range_deg' must be (low, high), got {(lo, hi)}")
        if all(getattr(self, k) is None for k in "abcd"):
            raise ValueError("configure at least one of the encoders 'a', 'b', 'c', 'd'")
        return self


# --------------------------------------------------------------------------- top level


class MetrologyConfig(_Model):
    """A whole metrology configuration file."""

    schema_version: Literal[1] = 1
    telescope: Telescope
    psd: PsdSection | None = None
    fbg: FbgSection | None = None
    hexapod: HexapodSection | None = None
    encoders: EncodersSection | None = None
    optics: OpticsSection | None = None

    @model_validator(mode="after")
    def _some(self) -> MetrologyConfig:
        if not self.chains():
            raise ValueError(
                "no section: give at least one of [psd], [fbg], [hexapod], [encoders]"
                " ([optics] alone has no chain to feed it)"
            )
        return self

    def chains(self) -> list[str]:
        """Names of the measuring chains' sections present (at least one is required)."""
        return [k for k in ("psd", "fbg", "hexapod", "encoders") if getattr(self, k) is not None]

    def sections(self) -> list[str]:
        """Names of the sections present: the chains', then ``optics`` when given."""
        return self.chains() + (["optics"] if getattr(self, "optics", None) is not None else [])


# --------------------------------------------------------------------------- optics (issue 16)


class OpticsSection(_Model):
    """A symmetric dual-reflector antenna's optics (issue 16, docs/pointing.md).

    Compiled by :meth:`antenna_metrology.pointing.DualReflector.from_config`. Exactly one
    of ``magnification`` (its magnitude ``|M| > 1``: a signed Gregorian ``-12.83`` is
    accepted as 12.83; the sign follows ``geometry``) or
    ``eccentricity`` (> 1 Cassegrain, < 1 Gregorian) is given.
    """

    geometry: Literal["cassegrain", "gregorian"]
    primary_focal_length_mm: PositiveFloat
    primary_diameter_mm: PositiveFloat
    interfocal_distance_mm: PositiveFloat
    magnification: Finite | None = None  # |M| > 1; a negative Gregorian M is taken as |M|
    eccentricity: Annotated[float, Field(gt=0)] | None = None
    frequency_ghz: Annotated[float, Field(gt=0, le=1000)]
    edge_taper_db: Annotated[float, Field(ge=0, le=40)] = 12.0
    blockage_diameter_mm: Annotated[float, Field(ge=0)] = 0.0
    subreflector_origin_z_mm: Finite | None = None
    feed_offset_mm: Vec3 = (0.0, 0.0, 0.0)
    pointing_requirement_arcsec: PositiveFloat = 2.5
    rings: Annotated[int, Field(ge=4, le=512)] = 64
    spokes: Annotated[int, Field(ge=8, le=512)] = 64

    @model_validator(mode="after")
    def _check(self) -> OpticsSection:
        if (self.magnification is None) == (self.eccentricity is None):
            raise ValueError("give exactly one of 'magnification' or 'eccentricity'")
        m = self.magnification
        if m is not None and not abs(m) > 1:
            raise ValueError(f"'magnification': expected |M| > 1, got {m}")
        e = self.eccentricity
        if e is not None and (e == 1 or (e > 1) != (self.geometry == "cassegrain")):
            raise ValueError(
                f"'eccentricity' {e} does not fit geometry {self.geometry!r} "
                "(> 1: cassegrain hyperboloid, < 1: gregorian ellipsoid)"
            )
        if self.blockage_diameter_mm >= self.primary_diameter_mm:
            raise ValueError("'blockage_diameter_mm' must be below 'primary_diameter_mm'")
        return self
