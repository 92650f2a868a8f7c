"""The digital twin in real time: every configured sensor, on the wall clock.

:class:`TwinSource` implements the :class:`.sources.Source` interface. Each
:meth:`~TwinSource.drain_batch` returns every sample whose time has passed since
the previous drain (absolute Unix ``t_s`` on a fixed grid of each stream's rate,
``source = "twin"``, ``seq`` per stream), and the truth over the same span.

What drives it (docs/monitor.md, "Sources: the twin"):

* an elevation scan (:class:`ElevationProfile`): rest at the low limit, up at
  ``speed_deg_s``, rest at the top, down again; the FBG forward model's pitch is
  the zenith angle ``90 - elevation`` (:mod:`..fbg.gravity`: pitch 0 points at
  the zenith);
* gravity: the forward model (PyNite) is solved once, at start, on a pitch grid
  (``grid_step_deg``); its strains and end-node shifts are linear in the gravity
  vector, so they are interpolated exactly in the basis ``(1, sin a, cos a)``
  (the gravity change about the elevation axis) fitted over the grid;
* temperature: a slow sine about the reference (:class:`ThermalProfile`), the
  legs' free expansion as in :func:`..fbg.simulate.thermal_truth`;
* the subreflector = the fixed platform's rigid motion composed with the
  hexapod command in force: ``pipeline.applied_command()`` (six strut length
  changes from nominal, mm, or None: nothing applied) read at each drain and
  turned into a pose by the hexapod's forward kinematics; its readback, the
  ``actuators`` stream (the changes in force and the time they took effect:
  a row at each change, at the first drain and once a second), as a hexapod
  controller reports its actuators;
* the sensors: FBG wavelengths and FBG temperature gratings at 1 kHz
  (``fbg_rate_hz``), thermometers at 1 Hz, PSD frames at ``psd_rate_hz`` (10 Hz,
  :func:`..psd.simulate_spots` of the subreflector's displacement from nominal,
  as :mod:`..twin.closed_loop`), the encoders at their configured
  ``sample_rate_hz`` (the :class:`..encoders.twin.MechanismTwin` laws: backlash,
  second motor, bearing, scale eccentricity, channel delays, count noise);
* noise as configured (``[fbg.noise]``, each detector's ``noise_um``, the
  mechanism twin's ``noise_counts``), seeded per second of data, so the same
  seed gives the same readings however the drains cut them;
* faults injected on command (:meth:`TwinSource.inject`) or from a schedule.

Cost: the arrays of one drain only; nothing grows with time.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ConfigError, InputError
from .sources import Arrival

if TYPE_CHECKING:
    from ..config.models import MetrologyConfig

__all__ = [
    "FAULT_KINDS",
    "STATE_KEY",
    "ElevationProfile",
    "Fault",
    "ThermalProfile",
    "TwinSource",
    "fault_events",
]

log = logging.getLogger(__name__)

#: the faults :meth:`TwinSource.inject` knows
FAULT_KINDS = ("stuck", "spike", "step", "drift", "bitflip", "lost")
#: the key of the twin's resume state in the monitor's stored state
STATE_KEY = "twin_source"

# default fault sizes per kind and stream (units: docs/monitor.md)
_DEFAULT_SIZE = {
    "wavelengths": {"spike": 200.0, "step": 100.0, "drift": 5.0, "bitflip": 40},  # pm, pm/s
    "temperatures": {"spike": 20.0, "step": 5.0, "drift": 0.1, "bitflip": 40},  # K, K/s
    "spots": {"spike": 0.5, "step": 0.1, "drift": 0.01, "bitflip": 40},  # mm, mm/s
    "encoders": {"spike": 1000.0, "step": 1000.0, "drift": 100.0, "bitflip": 20},  # counts
}
_CODES = {"wavelengths": 1, "temperatures": 2, "spots": 3, "encoders": 4}


@dataclass(frozen=True)
class ElevationProfile:
    """A slow elevation scan: rest at the top, down, rest at the bottom, up, repeated.

    It starts at the high limit (near the zenith: the FBG chain's reference state,
    where the PSD sees the subreflector before any correction).

    Attributes
    ----------
    low_deg, high_deg : float
        Scan limits (deg of elevation).
    speed_deg_s : float
        Scan speed (deg/s).
    pause_s : float
        Rest at each end (s).
    t0_s : float
        Unix time the first cycle starts (at the high limit, resting).
    """

    low_deg: float
    high_deg: float
    speed_deg_s: float = 0.5
    pause_s: float = 10.0
    t0_s: float = 0.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.low_deg) and np.isfinite(self.high_deg)):
            raise InputError(
                f"elevation scan: expected finite limits, got {self.low_deg}, {self.high_deg}"
            )
        if not self.low_deg < self.high_deg:
            raise InputError(
                f"elevation scan: expected low < high, got {self.low_deg} >= {self.high_deg}"
            )
        if not (self.speed_deg_s > 0 and self.pause_s >= 0):
            raise InputError(
                "elevation scan: expected speed_deg_s > 0 and pause_s >= 0, got "
                f"{self.speed_deg_s} and {self.pause_s}"
            )

    @property
    def period_s(self) -> float:
        """One cycle (s): two rests and two ramps."""
        return 2.0 * (self.pause_s + (self.high_deg - self.low_deg) / self.speed_deg_s)

    def at(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Elevation and its rate at Unix times.

        Parameters
        ----------
        t_s : ndarray, shape (n,)

        Returns
        -------
        elevation_deg : ndarray, shape (n,)
        rate_deg_s : ndarray, shape (n,)
            Positive going up, negative going down, 0 at rest.
        """
        ramp = (self.high_deg - self.low_deg) / self.speed_deg_s
        tc = np.mod(np.asarray(t_s, dtype=float) - self.t0_s, self.period_s)
        p = self.pause_s
        down = (tc >= p) & (tc < p + ramp)
        bottom = (tc >= p + ramp) & (tc < 2 * p + ramp)
        up = tc >= 2 * p + ramp
        e = np.full(tc.shape, self.high_deg)
        e = np.where(down, self.high_deg - self.speed_deg_s * (tc - p), e)
        e = np.where(bottom, self.low_deg, e)
        e = np.where(up, self.low_deg + self.speed_deg_s * (tc - 2 * p - ramp), e)
        rate = np.where(up, self.speed_deg_s, np.where(down, -self.speed_deg_s, 0.0))
        return np.clip(e, self.low_deg, self.high_deg), rate


@dataclass(frozen=True)
class ThermalProfile:
    """The legs' temperature: ``reference + offset_k + amplitude_k sin(2 pi (t - t0) / period_s)``.

    Attributes
    ----------
    reference_c : float
        The FBG reference temperature (deg C).
    amplitude_k, period_s, offset_k : float
        The slow day-night-like change (K, s, K).
    t0_s : float
        Unix time of the phase origin.
    """

    reference_c: float
    amplitude_k: float = 2.0
    period_s: float = 1800.0
    offset_k: float = 0.0
    t0_s: float = 0.0

    def at(self, t_s: np.ndarray) -> np.ndarray:
        """Leg temperature (deg C) at Unix times.

        Parameters
        ----------
        t_s : ndarray, shape (n,)

        Returns
        -------
        ndarray, shape (n,)
        """
        ph = 2.0 * np.pi * (np.asarray(t_s, dtype=float) - self.t0_s) / self.period_s
        return self.reference_c + self.offset_k + self.amplitude_k * np.sin(ph)


@dataclass
class Fault:
    """One injected fault (:meth:`TwinSource.inject`).

    Attributes
    ----------
    kind : str
        One of :data:`FAULT_KINDS`.
    sensor : str
        A grating, thermometer, PSD detector or encoder channel (``a``..``d``).
    stream : str
        The input stream it is in (``wavelengths``, ``temperatures``, ``spots``,
        ``encoders``).
    start_s, end_s : float
        Unix times; ``end_s`` is inf for a fault until cleared; a spike or bit
        flip without a duration hits one sample.
    size : float
        Units per stream and kind (docs/monitor.md).
    """

    kind: str
    sensor: str
    stream: str
    start_s: float
    end_s: float
    size: float
    held: Any = None
    announced: bool = False

    def as_row(self) -> dict[str, Any]:
        """The fault as the ``faults`` truth columns hold it."""
        return {
            "kind": self.kind,
            "sensor": self.sensor,
            "stream": self.stream,
            "start_s": self.start_s,
            "end_s": self.end_s,
            "size": self.size,
        }


class _Noise:
    """Standard normal draws per absolute sample index, seeded per block of one second.

    The draw of sample ``i`` depends on ``(seed, stream, i)`` only, not on how
    the drains cut the samples; one block is cached (memory flat).
    """

    def __init__(self, seed: int, code: int, block: int, width: int):
        self.seed, self.code, self.block, self.width = int(seed), code, max(1, block), width
        self._k: int | None = None
        self._draws = np.zeros((0, width))

    def __call__(self, i0: int, i1: int) -> np.ndarray:
        out = np.empty((i1 - i0, self.width))
        i = i0
        while i < i1:
            k = i // self.block
            if k != self._k:
                rng = np.random.default_rng([self.seed, self.code, k])
                self._draws = rng.standard_normal((self.block, self.width))
                self._k = k
            j = min(i1, (k + 1) * self.block)
            out[i - i0 : j - i0] = self._draws[i - k * self.block : j - k * self.block]
            i = j
        return out


def _flip_float(x: np.ndarray, bit: int) -> np.ndarray:
    v = np.ascontiguousarray(x, dtype=np.float64).copy()
    return (v.view(np.int64) ^ np.int64(1 << bit)).view(np.float64)


class TwinSource:
    """The digital twin as a live source (the :class:`.sources.Source` interface).

    Build it with :meth:`from_config`. Every stream's samples sit on the grid
    ``t_s = i / rate`` of Unix time; a drain returns those with ``t_s`` at or
    before the clock, after the previous drain's.

    Parameters
    ----------
    cfg : MetrologyConfig
        Streams are made for the sections present: ``[fbg]`` (wavelengths,
        thermometers; with the forward model), ``[psd]`` (spots), ``[encoders]``
        (counts), ``[hexapod]`` (the applied corrections move the subreflector).
    state : dict, optional
        The monitor's stored state (``store.state()``); its :data:`STATE_KEY` entry
        (written by :meth:`state`) resumes the sequence numbers, the PSD frame
        counter and the scan's phase after a restart.
    pipeline : object, optional
        Anything with ``applied_command() -> array (6,) or None``: the hexapod strut
        length changes from nominal (mm, L1..L6) currently applied. None or without
        that method: the subreflector rides uncorrected on the platform.
    seed : int
        Seed of all sensor noise.
    noise : bool
        False: exact readings (no noise, no PSD quantisation).
    clock : callable
        Returns Unix time (s); default :func:`time.time` (tests drive it).
    faults : iterable of tuples
        A schedule: ``(kind, sensor, start_s, duration_s[, size])`` with ``start_s``
        relative to :meth:`start` (s); duration None: until the end.
    elevation_limits_deg : (float, float), optional
        Scan limits (deg); default the ``[encoders]`` ``elevation_range_deg``, else (15, 90).
    speed_deg_s, pause_s : float
        Scan speed (deg/s) and rest at each end (s).
    temperature_amplitude_k, temperature_period_s, temperature_offset_k : float
        The leg temperature's slow change about the FBG reference (K, s, K).
    fbg_rate_hz, thermometer_rate_hz, psd_rate_hz, encoder_rate_hz, truth_rate_hz : float
        Stream rates (Hz); encoder default the configured ``sample_rate_hz``.
    grid_step_deg : float
        Pitch step of the forward model's precomputed grid (deg).
    drive : {"single", "dual"}, optional
        The mechanism twin's drive; default dual when ``[encoders.b]`` is configured.
    """

    def __init__(
        self,
        cfg: MetrologyConfig,
        *,
        state: Mapping[str, Any] | None = None,
        pipeline: Any = None,
        seed: int = 0,
        noise: bool = True,
        clock: Callable[[], float] = time.time,
        faults: Iterable[Sequence[Any]] = (),
        elevation_limits_deg: tuple[float, float] | None = None,
        speed_deg_s: float = 0.5,
        pause_s: float = 10.0,
        temperature_amplitude_k: float = 2.0,
        temperature_period_s: float = 1800.0,
        temperature_offset_k: float = 0.0,
        fbg_rate_hz: float = 1000.0,
        thermometer_rate_hz: float = 1.0,
        psd_rate_hz: float = 10.0,
        encoder_rate_hz: float | None = None,
        truth_rate_hz: float = 100.0,
        grid_step_deg: float = 5.0,
        drive: str | None = None,
    ):
        if cfg.fbg is None and cfg.psd is None and cfg.encoders is None:
            raise ConfigError(
                "the twin source needs at least one of [fbg], [psd], [encoders] in the "
                "configuration (telescope-110m.toml has all four sections)"
            )
        self.cfg = cfg
        self.pipeline = pipeline
        self.seed = int(seed)
        self.noise = bool(noise)
        self.clock = clock
        self.finished = False
        self.counters: dict[str, int] = {}  # input lost (not stored), as the monitor counts
        self.stats: dict[str, int] = {}  # batches without a lost encoder channel's column
        st = dict((state or {}).get(STATE_KEY) or {})
        self._resume = st
        for name, v in (
            ("fbg_rate_hz", fbg_rate_hz),
            ("thermometer_rate_hz", thermometer_rate_hz),
            ("psd_rate_hz", psd_rate_hz),
            ("truth_rate_hz", truth_rate_hz),
            ("grid_step_deg", grid_step_deg),
        ):
            if not (np.isfinite(v) and v > 0):
                raise InputError(f"twin source: {name} must be > 0, got {v}")
        enc_cfg = cfg.encoders
        if elevation_limits_deg is None:
            elevation_limits_deg = (
                tuple(enc_cfg.elevation_range_deg) if enc_cfg is not None else (15.0, 90.0)
            )
        lo, hi = (float(v) for v in elevation_limits_deg)
        if lo < -1e-9 or hi > 90.0 + 1e-9:
            raise InputError(
                f"twin source: elevation limits must lie in [0, 90] deg, got {lo}, {hi}"
            )
        self._profile_args = {"low_deg": lo, "high_deg": hi, "speed_deg_s": speed_deg_s}
        self.profile = ElevationProfile(lo, hi, speed_deg_s, pause_s, float(st.get("t0_s", 0.0)))
        t_ref = cfg.fbg.reference_temperature_c if cfg.fbg is not None else 10.0
        self.thermal = ThermalProfile(
            float(t_ref),
            float(temperature_amplitude_k),
            float(temperature_period_s),
            float(temperature_offset_k),
            float(st.get("t0_s", 0.0)),
        )
        self.rates = {"truth": float(truth_rate_hz)}
        self._schedule = [tuple(f) for f in faults]
        self.faults: list[Fault] = []
        self._fault_log: list[dict[str, Any]] = []
        self._build_fbg(cfg, float(fbg_rate_hz), float(thermometer_rate_hz), float(grid_step_deg))
        self._build_psd(cfg, float(psd_rate_hz))
        self._build_encoders(cfg, encoder_rate_hz, drive)
        self._build_hexapod(cfg)
        # per stream: the last sample index emitted (absolute, i = t_s * rate), seq
        self._last_i: dict[str, int] = {}
        self._seq = {k: int(v) for k, v in (st.get("seq") or {}).items()}
        self._frame = int(st.get("frame", -1))
        self._started_s: float | None = None
        self._now_s: float | None = None
        self._drained: dict[str, Any] = {}

    # ------------------------------------------------------------------ building

    @classmethod
    def from_config(
        cls,
        cfg: MetrologyConfig,
        *,
        state: Mapping[str, Any] | None = None,
        pipeline: Any = None,
        **kwargs: Any,
    ) -> TwinSource:
        """The twin of a configuration (what ``antmet monitor --source twin`` runs).

        Parameters
        ----------
        cfg : MetrologyConfig
        state : dict, optional
            The store's state (resume after a restart).
        pipeline : object, optional
            Gives ``applied_command()`` (the hexapod strut changes in force, mm).
        **kwargs
            The options of :class:`TwinSource` (``seed``, ``faults``, rates, scan).

        Returns
        -------
        TwinSource
        """
        return cls(cfg, state=state, pipeline=pipeline, **kwargs)

    def _build_fbg(self, cfg: Any, rate: float, t_rate: float, step: float) -> None:
        self.structure = None
        self.grating_names: tuple[str, ...] = ()
        self.thermometer_names: tuple[str, ...] = ()
        if cfg.fbg is None:
            return
        from ..fbg import SensorModel, StructureModel
        from ..fbg.forward import solve_structure

        structure = StructureModel.from_config(cfg.fbg)
        sensors = SensorModel.from_config(cfg.fbg)
        self.structure, self.sensors = structure, sensors
        pm = structure.platform
        names = tuple(pm.sensor_names)
        missing = sorted(set(names) - set(sensors.strain_names))
        if missing:
            raise ConfigError(f"twin source: sensor(s) {missing} have no read-out constants")
        by = {s.name: s for s in sensors.strain}
        self._lam0 = np.array([by[n].wavelength_ref_nm for n in names])
        self._k_pe = 1.0 - sensors.photoelastic_pe
        self._bonded = sensors.bonded_thermal_per_k
        tg = [t for t in sensors.temperature if t.kind == "fbg"]
        self._tg_ref = np.array([t.wavelength_ref_nm for t in tg])
        self._tg_sens_nm = np.array([t.sensitivity_pm_per_k * 1e-3 for t in tg])
        self.grating_names = names + tuple(t.name for t in tg)
        self.thermometer_names = tuple(t.name for t in sensors.temperature if t.kind != "fbg")
        self._n_strain = len(names)
        self.rates["wavelengths"] = rate
        if self.thermometer_names:
            self.rates["temperatures"] = t_rate
        self.wavelength_noise_nm = cfg.fbg.noise.wavelength_pm * 1e-3
        self.temperature_noise_k = cfg.fbg.noise.temperature_k
        self._grating_obj = np.array(self.grating_names, dtype=object)
        self._thermo_obj = np.array(self.thermometer_names, dtype=object)
        # the gravity response on a pitch grid covering the scan, fitted in (1, sin, cos)
        p_lo = 90.0 - self._profile_args["high_deg"]
        p_hi = 90.0 - self._profile_args["low_deg"]
        # at least three pitches 2 steps apart, so that the basis is well posed
        p_lo = min(p_lo, p_hi - 2 * step)
        grid = np.linspace(p_lo, p_hi, math.ceil((p_hi - p_lo) / step - 1e-9) + 1)
        t0 = time.process_time()
        res = solve_structure(structure, grid)
        self.precompute_cpu_s = time.process_time() - t0
        self.pitch_grid_deg = grid
        b = self._basis(grid)
        j = len(pm.legs)
        y = np.concatenate([res.strain, res.end_shift_mm.reshape(grid.size, 3 * j)], axis=1)
        self._coef, *_ = np.linalg.lstsq(b, y, rcond=None)
        self._n_legs = j
        self._alpha = float(structure.thermal_expansion_per_k)
        self._leg_axes = np.array([leg.local2global[:, 0] * leg.length_mm for leg in pm.legs])
        self._p0 = pm.end_points_mm
        self._f2a0 = pm.platform2antenna_nominal
        self._noise_wl = _Noise(self.seed, 1, int(rate), len(self.grating_names))
        self._noise_t = _Noise(self.seed, 2, int(t_rate), max(1, len(self.thermometer_names)))

    @staticmethod
    def _basis(pitch_deg: np.ndarray) -> np.ndarray:
        a = np.radians(np.asarray(pitch_deg, dtype=float))
        return np.stack([np.ones_like(a), np.sin(a), np.cos(a)], axis=-1)

    def _build_psd(self, cfg: Any, rate: float) -> None:
        self.layout = None
        self.detector_names: tuple[str, ...] = ()
        if cfg.psd is None:
            return
        from ..psd import Layout

        self.layout = Layout.from_config(cfg.psd)
        self.detector_names = tuple(self.layout.detector_names)
        self.rates["spots"] = rate

    def _build_encoders(self, cfg: Any, rate: float | None, drive: str | None) -> None:
        self.encoders = None
        self.channels: tuple[str, ...] = ()
        if cfg.encoders is None:
            return
        from ..encoders import EncoderSet
        from ..encoders.twin import MechanismTwin

        es = EncoderSet.from_config(cfg.encoders)
        self.encoders = es
        drive = drive or ("dual" if es.b is not None else "single")
        self.mechanism = MechanismTwin(drive=drive, speed_deg_s=self._profile_args["speed_deg_s"])
        self.channels = tuple(
            ch for ch, x in es.channels.items() if not (ch == "b" and drive == "single")
        )
        r = float(es.sample_rate_hz if rate is None else rate)
        if not (np.isfinite(r) and r > 0):
            raise InputError(f"twin source: encoder_rate_hz must be > 0, got {rate}")
        self.rates["encoders"] = r
        self._noise_enc = _Noise(self.seed, 4, int(r), len(self.channels))

    def _build_hexapod(self, cfg: Any) -> None:
        self.hexapod = None
        self._s2f_nominal = np.zeros(6)
        if cfg.hexapod is not None:
            from ..hexapod.kinematics import Hexapod

            self.hexapod = Hexapod.from_config(cfg.hexapod)
            self._s2f_nominal = self.hexapod.subreflector2platform_nominal
        self._cmd_mm: np.ndarray | None = None
        self._s2f = self._s2f_nominal.copy()
        # (since_s, subreflector2platform): the commands in force, for readings made later
        # than their time (a PSD frame is given one period after it was taken)
        self._s2f_hist: list[tuple[float, np.ndarray]] = []
        if self.structure is None:
            self._f2a0 = np.zeros(6)
        from ..frames import compose

        self._s2a0 = compose(self._f2a0, self._s2f_nominal)

    # ------------------------------------------------------------------ the model

    def pitch_deg(self, elevation_deg: np.ndarray) -> np.ndarray:
        """The forward model's pitch for an elevation: the zenith angle ``90 - elevation`` (deg).

        Parameters
        ----------
        elevation_deg : ndarray

        Returns
        -------
        ndarray
        """
        return 90.0 - np.asarray(elevation_deg, dtype=float)

    def strain(self, pitch_deg: np.ndarray, temperature_c: np.ndarray) -> np.ndarray:
        """Total surface strain at the gratings (gravity + free thermal expansion).

        Parameters
        ----------
        pitch_deg : ndarray, shape (n,)
        temperature_c : ndarray, shape (n,)
            Leg temperature (deg C).

        Returns
        -------
        ndarray, shape (n, m)
            Dimensionless, the structure's ``sensor_names`` order.
        """
        y = self._basis(pitch_deg) @ self._coef[:, : self._n_strain]
        d_t = np.asarray(temperature_c) - self.thermal.reference_c
        return y + self._alpha * d_t[:, None]

    def platform_displacement(self, pitch_deg: np.ndarray, temperature_c: np.ndarray) -> np.ndarray:
        """The fixed platform's rigid motion ``(dU, R1)``: the rigid fit of the end nodes.

        Parameters
        ----------
        pitch_deg : ndarray, shape (n,)
        temperature_c : ndarray, shape (n,)

        Returns
        -------
        ndarray, shape (n, 6)
            Antenna frame (mm, deg); zeros without ``[fbg]``.
        """
        n = np.asarray(pitch_deg).size
        if self.structure is None:
            return np.zeros((n, 6))
        from ..frames import pose_from_rt, umeyama

        j = self._n_legs
        shift = (self._basis(pitch_deg) @ self._coef[:, self._n_strain :]).reshape(n, j, 3)
        d_t = np.asarray(temperature_c) - self.thermal.reference_c
        shift = shift + self._alpha * d_t[:, None, None] * self._leg_axes[None]
        p0 = self._p0
        fit = umeyama(np.broadcast_to(p0, (n, *p0.shape)), p0 + shift)
        return pose_from_rt(fit.rotation, fit.translation_mm)

    def subreflector(
        self, platform_displacement: np.ndarray, t_s: np.ndarray | None = None
    ) -> np.ndarray:
        """The true subreflector pose: platform motion composed with the applied command.

        Parameters
        ----------
        platform_displacement : ndarray, shape (n, 6)
        t_s : ndarray, shape (n,), optional
            The samples' times: each takes the command in force then (default: the
            command in force now).

        Returns
        -------
        ndarray, shape (n, 6)
            subreflector2antenna (mm, deg).
        """
        from ..frames import compose

        s2f = self._s2f
        if t_s is not None and self._s2f_hist:
            s2f = np.broadcast_to(self._s2f, (len(t_s), 6)).copy()
            times = np.array([h[0] for h in self._s2f_hist])
            k = np.searchsorted(times, np.asarray(t_s), side="left") - 1
            # entry (since, pose): in force for t > since; before the first, its predecessor
            for j, kk in enumerate(k.tolist()):
                s2f[j] = self._s2f_hist[kk][1] if kk >= 0 else self._s2f_before
        return compose(compose(platform_displacement, self._f2a0), s2f)

    def _read_command(self, since_s: float | None = None) -> None:
        old = self._s2f.copy()
        self._read_command_now()
        if since_s is None or np.array_equal(old, self._s2f):
            return
        if not self._s2f_hist:
            self._s2f_before = old
        self._s2f_hist.append((float(since_s), self._s2f.copy()))
        while len(self._s2f_hist) > 1 and self._s2f_hist[1][0] < since_s - 10.0:
            self._s2f_before = self._s2f_hist.pop(0)[1]

    def _actuators(
        self, prev: float, now: float, before: np.ndarray | None
    ) -> dict[str, np.ndarray] | None:
        """The hexapod's readback (the ``actuators`` stream): one row whenever the
        strut lengths change, at the time they took effect (the readings after it
        were taken with them), at the first drain, and once a second as a
        heartbeat; the lengths as nominal plus changes (mm)."""
        if self.hexapod is None:
            return None
        first = "actuators" not in self._seq
        changed = not (
            (before is None and self._cmd_mm is None)
            or (before is not None and self._cmd_mm is not None
                and np.array_equal(before, self._cmd_mm))
        )  # fmt: skip
        if not (first or changed or math.floor(now) != math.floor(prev)):
            return None
        c = np.zeros(6) if self._cmd_mm is None else self._cmd_mm
        s0 = self._seq.get("actuators", -1) + 1
        self._seq["actuators"] = s0
        cols: dict[str, np.ndarray] = {
            "t_s": np.array([prev]),
            **{f"l{i + 1}_mm": np.array([float(c[i])]) for i in range(6)},
            "source": np.full(1, "twin", dtype=object),
            "seq": np.array([s0], dtype=np.int64),
        }
        return cols

    def _read_command_now(self) -> None:
        get = getattr(self.pipeline, "applied_command", None)
        cmd = None
        if callable(get):
            cmd = get()
        if cmd is None or self.hexapod is None:
            if self._cmd_mm is not None:
                self._cmd_mm, self._s2f = None, self._s2f_nominal.copy()
            return
        c = np.asarray(cmd, dtype=float).reshape(6)
        if self._cmd_mm is not None and np.array_equal(c, self._cmd_mm):
            return
        if not np.isfinite(c).all():
            log.warning("twin: applied strut command %s is not finite; ignored", c.tolist())
            return
        fk = self.hexapod.forward(self.hexapod.nominal_lengths + c, start=self._s2f)
        if not bool(np.all(fk.converged)):
            log.warning("twin: strut command %s: forward kinematics did not converge", c.tolist())
        self._cmd_mm, self._s2f = c, np.asarray(fk.subreflector2platform, dtype=float)

    # ------------------------------------------------------------------ faults

    def _stream_of(self, sensor: str) -> str:
        hits = []
        if sensor in self.grating_names:
            hits.append("wavelengths")
        if sensor in self.thermometer_names:
            hits.append("temperatures")
        if sensor in self.detector_names:
            hits.append("spots")
        ch = sensor[:-7] if sensor.endswith("_counts") else sensor
        if ch in self.channels:
            hits.append("encoders")
        if len(hits) != 1:
            known = [
                *self.grating_names,
                *self.thermometer_names,
                *self.detector_names,
                *self.channels,
            ]
            why = "is ambiguous" if hits else "is not a sensor of the twin"
            raise InputError(f"fault: sensor {sensor!r} {why}; expected one of {known}")
        return hits[0]

    def inject(
        self,
        kind: str,
        sensor: str,
        start_s: float | None = None,
        duration_s: float | None = None,
        size: float | None = None,
    ) -> Fault:
        """Inject a fault on one sensor.

        Parameters
        ----------
        kind : {"stuck", "spike", "step", "drift", "bitflip", "lost"}
        sensor : str
            A grating or thermometer name, a PSD detector, an encoder channel
            (``a``..``d`` or ``a_counts``).
        start_s : float, optional
            Seconds after :meth:`start`; None: now.
        duration_s : float, optional
            None: until the end (a spike or bit flip: one sample).
        size : float, optional
            ``spike``/``step``: pm (gratings), K, mm (spots), counts; ``drift``: the
            same per second; ``bitflip``: the bit flipped (float64 bits of a
            wavelength, temperature or spot; the counter's bits of an encoder);
            ignored by ``stuck`` and ``lost``. Defaults: docs/monitor.md.

        Returns
        -------
        Fault

        Raises
        ------
        InputError
            Unknown kind or sensor, a negative duration, a bad bit.
        """
        if kind not in FAULT_KINDS:
            raise InputError(f"fault: kind must be one of {list(FAULT_KINDS)}, got {kind!r}")
        stream = self._stream_of(sensor)
        if sensor.endswith("_counts"):
            sensor = sensor[:-7]
        base = self._started_s if self._started_s is not None else self.clock()
        now = self._now_s if self._now_s is not None else base
        t0 = now if start_s is None else base + float(start_s)
        if duration_s is not None and not (np.isfinite(duration_s) and duration_s > 0):
            raise InputError(f"fault: duration_s must be > 0 (s), got {duration_s}")
        if size is None:
            size = _DEFAULT_SIZE[stream].get(kind, 0.0)
        size = float(size)
        if kind == "bitflip":
            top = 64 if stream != "encoders" else self._counter_bits(sensor)
            if size != int(size) or not 0 <= size < top:
                raise InputError(f"fault: bitflip bit must be an integer in [0, {top}), got {size}")
        if duration_s is None:
            end = t0 + 1.0 / self.rates[stream] if kind in ("spike", "bitflip") else math.inf
        else:
            end = t0 + float(duration_s)
        f = Fault(kind, sensor, stream, t0, end, size)
        self.faults.append(f)
        log.info("twin: fault %s on %s from %.3f to %s", kind, sensor, t0, end)
        return f

    def command(self, name: str, **kwargs: Any) -> dict[str, Any]:
        """An operator's command to the twin (through the store: the HTTP API, tests).

        Parameters
        ----------
        name : {"twin_fault", "twin_clear"}
        **kwargs
            ``twin_fault``: ``kind``, ``sensor`` and optionally ``duration_s``,
            ``size`` (as :meth:`inject`, starting now); ``twin_clear``: none.

        Returns
        -------
        dict
            ``ok`` and what was done.

        Raises
        ------
        InputError
            An unknown command or argument.
        """
        if name == "twin_clear":
            if kwargs:
                raise InputError(f"twin_clear: takes no arguments, got {kwargs}")
            self.clear_faults()
            return {"ok": True, "cleared": len(self.faults)}
        if name == "twin_fault":
            allowed = {"kind", "sensor", "duration_s", "size"}
            if not {"kind", "sensor"} <= set(kwargs) <= allowed:
                raise InputError(
                    f"twin_fault: expected kind, sensor and optionally duration_s, size; "
                    f"got {sorted(kwargs)}"
                )
            for k in ("kind", "sensor"):
                if not isinstance(kwargs[k], str):
                    raise InputError(f"twin_fault: {k} must be a string, got {kwargs[k]!r}")
            for k in ("duration_s", "size"):
                v = kwargs.get(k)
                if v is not None and (isinstance(v, bool) or not isinstance(v, int | float)):
                    raise InputError(f"twin_fault: {k} must be a number, got {v!r}")
            f = self.inject(
                kwargs["kind"], kwargs["sensor"], None, kwargs.get("duration_s"), kwargs.get("size")
            )
            return {"ok": True, "fault": f.as_row(), "start_s": f.start_s}
        raise InputError(f"unknown twin command {name!r}; expected twin_fault or twin_clear")

    def clear_faults(self) -> None:
        """End every injected fault now."""
        # the clock now, not the last drain's time: the end must fall after that drain
        # for the next one to announce it (fault-cleared)
        now = self.clock()
        for f in self.faults:
            f.end_s = min(f.end_s, now)

    def _counter_bits(self, ch: str) -> int:
        x = self.encoders.channels[ch] if self.encoders is not None else None
        return 63 if x is None or x.counter_bits is None else int(x.counter_bits)

    def _apply(
        self,
        stream: str,
        sensor: str,
        t: np.ndarray,
        x: np.ndarray,
        scale: float = 1.0,
        key: Any = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Faults of (stream, sensor) on the values ``x`` (n,) or (n, 2) at times ``t``;
        returns the new values and where a ``lost`` fault hit. ``key``: which of the
        sensor's readings a stuck value is held for (a PSD detector's beam)."""
        lost = np.zeros(t.shape, dtype=bool)
        for f in self.faults:
            if f.stream != stream or f.sensor != sensor:
                continue
            m = (t >= f.start_s) & (t < f.end_s)
            if not m.any():
                continue
            mm = m[:, None] if x.ndim > 1 else m
            if f.kind == "stuck":
                if f.held is None:
                    f.held = {}
                if key not in f.held:
                    f.held[key] = np.array(x[int(np.argmax(m))], copy=True)
                x = x.copy()
                x[m] = f.held[key]
            elif f.kind in ("spike", "step"):
                x = x + np.where(mm, f.size * scale, 0).astype(x.dtype)
            elif f.kind == "drift":
                dt = (t - f.start_s)[:, None] if x.ndim > 1 else t - f.start_s
                d = np.where(mm, f.size * scale * dt, 0.0)
                x = x + (np.round(d).astype(x.dtype) if x.dtype.kind == "i" else d)
            elif f.kind == "bitflip":
                x = x.copy()
                if x.dtype.kind == "i":
                    x[m] = x[m] ^ np.int64(1 << int(f.size))
                else:
                    x[m] = _flip_float(x[m], int(f.size))
            else:
                lost |= m
                if x.dtype.kind == "f":
                    x = np.where(mm, np.nan, x)
        return x, lost

    # ------------------------------------------------------------------ the interface

    async def start(self) -> None:
        """Start the clock: streams begin at the next sample of their grid after now."""
        self._start(self.clock())

    def _start(self, now: float) -> None:
        self._started_s = now
        self._now_s = now
        if "t0_s" not in self._resume:  # a fresh run starts at the top of the scan
            self.profile = ElevationProfile(
                self.profile.low_deg,
                self.profile.high_deg,
                self.profile.speed_deg_s,
                self.profile.pause_s,
                now,
            )
            self.thermal = ThermalProfile(
                self.thermal.reference_c,
                self.thermal.amplitude_k,
                self.thermal.period_s,
                self.thermal.offset_k,
                now,
            )
        last = self._resume.get("last_t_s") or {}
        for stream, rate in self.rates.items():
            i = math.floor(now * rate)  # the first sample is the next one after now
            if stream in last:  # never again a time already given before the restart
                i = max(i, round(float(last[stream]) * rate))
            self._last_i[stream] = i
        for f in self._schedule:
            self.inject(*f)
        self._drained = self._state_now()

    def drain_batch(self) -> Arrival:
        """Every sample whose time has passed since the last drain, and the truth.

        Returns
        -------
        Arrival
            ``readings`` per stream with ``source``, ``seq``, ``arrived_s`` and the
            stream's columns; ``truth``: ``poses``, ``elevation`` (at ``truth_rate_hz``)
            and ``faults`` (faults that began or ended in this span), or None when
            nothing was due.
        """
        if self._started_s is None:
            self._start(self.clock())
        now = float(self.clock())
        prev = self._now_s
        self._now_s = now
        before = self._cmd_mm
        self._read_command(prev)
        readings: dict[str, dict[str, np.ndarray]] = {}
        act = self._actuators(prev, now, before)
        if act is not None:
            readings["actuators"] = act
        spans = {}
        for stream, rate in self.rates.items():
            i0 = self._last_i[stream] + 1
            i1 = math.floor(now * rate + 1e-6)
            if stream == "spots":  # a frame is given once its whole period has passed
                i1 = math.floor(now * rate + 1e-6) - 1
            if i1 >= i0:
                spans[stream] = (i0, i1 + 1)
                self._last_i[stream] = i1
        for stream, (i0, i1) in spans.items():
            if stream == "truth":
                continue
            cols = getattr(self, f"_make_{stream}")(i0, i1)
            if cols is None or len(cols["t_s"]) == 0:
                continue
            n = len(cols["t_s"])
            s0 = self._seq.get(stream, -1) + 1
            self._seq[stream] = s0 + n - 1
            cols["source"] = np.full(n, "twin", dtype=object)
            cols["seq"] = np.arange(s0, s0 + n, dtype=np.int64)
            readings[stream] = cols
        truth: dict[str, dict[str, np.ndarray]] = {}
        if "truth" in spans:
            truth.update(self._make_truth(*spans["truth"]))
        events = self._fault_events(prev, now)
        if events:
            truth["faults"] = events
        self.faults = [f for f in self.faults if f.end_s > now]
        self._drained = self._state_now()
        # the readings arrive when the drain hands them over: the twin's own simulation
        # (it stands for the sensors and their DAQ) is not the monitor's latency
        handed = float(self.clock())
        for cols in readings.values():
            cols["arrived_s"] = np.full(len(cols["t_s"]), handed)
        return Arrival(readings, token=None, truth=truth or None)

    def confirm(self, arrival: Arrival, ok: bool, reason: str = "store failed") -> None:
        """The twin cannot send again: a batch not stored is counted and lost.

        Parameters
        ----------
        arrival : Arrival
        ok : bool
        reason : str
        """
        if not ok:
            self.counters["not-stored"] = self.counters.get("not-stored", 0) + len(arrival)

    async def close(self) -> None:
        """Stop (nothing to release)."""
        self.finished = True

    def state(self) -> dict[str, Any]:
        """The resume state as of the last drain, under :data:`STATE_KEY` (JSON).

        The monitor stores it with the batch holding that drain's readings; after a
        restart :meth:`from_config` continues the sequence numbers, the PSD frame
        counter, the scan and the temperature cycle from it.

        Returns
        -------
        dict
            ``{STATE_KEY: {"seq", "frame", "last_t_s", "t0_s"}}``.
        """
        return {STATE_KEY: self._drained}

    def _state_now(self) -> dict[str, Any]:
        return {
            "seq": dict(self._seq),
            "frame": self._frame,
            "last_t_s": {k: i / self.rates[k] for k, i in self._last_i.items()},
            "t0_s": self.profile.t0_s,
        }

    # ------------------------------------------------------------------ the streams

    def _conditions(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        e, _ = self.profile.at(t)
        return e, self.pitch_deg(e), self.thermal.at(t)

    def _make_wavelengths(self, i0: int, i1: int) -> dict[str, np.ndarray]:
        rate = self.rates["wavelengths"]
        t = np.arange(i0, i1, dtype=np.int64) / rate
        _, pitch, temp = self._conditions(t)
        d_t = temp - self.thermal.reference_c
        lam = self._lam0 * (
            1.0 + self._k_pe * self.strain(pitch, temp) + self._bonded * d_t[:, None]
        )
        tg = self._tg_ref + self._tg_sens_nm * d_t[:, None]
        wl = np.concatenate([lam, tg], axis=1)
        if self.noise:
            wl = wl + self.wavelength_noise_nm * self._noise_wl(i0, i1)
        for j, name in enumerate(self.grating_names):
            if any(f.sensor == name and f.stream == "wavelengths" for f in self.faults):
                wl[:, j], _ = self._apply("wavelengths", name, t, wl[:, j], 1e-3)
        m = wl.shape[1]
        return {
            "t_s": np.repeat(t, m),
            "sensor": np.tile(self._grating_obj, t.size),
            "wavelength_nm": wl.reshape(-1),
        }

    def _make_temperatures(self, i0: int, i1: int) -> dict[str, np.ndarray]:
        rate = self.rates["temperatures"]
        t = np.arange(i0, i1, dtype=np.int64) / rate
        temp = np.repeat(self.thermal.at(t)[:, None], len(self.thermometer_names), axis=1)
        if self.noise:
            temp = temp + self.temperature_noise_k * self._noise_t(i0, i1)[:, : temp.shape[1]]
        for j, name in enumerate(self.thermometer_names):
            temp[:, j], _ = self._apply("temperatures", name, t, temp[:, j])
        m = temp.shape[1]
        return {
            "t_s": np.repeat(t, m),
            "sensor": np.tile(self._thermo_obj, t.size),
            "temperature_c": temp.reshape(-1),
        }

    def _make_spots(self, i0: int, i1: int) -> dict[str, np.ndarray]:
        from ..frames import compose, pose_difference
        from ..psd import simulate_spots

        rate = self.rates["spots"]
        t = np.arange(i0, i1, dtype=np.int64) / rate
        _, pitch, temp = self._conditions(t)
        s2a = self.subreflector(self.platform_displacement(pitch, temp), t)
        body = compose(self.layout.body_nominal, pose_difference(self._s2a0, s2a))
        parts = []
        for k in range(t.size):
            ss = np.random.SeedSequence([self.seed, 3, i0 + k]).generate_state(1)[0]
            cols = simulate_spots(
                self.layout,
                body[k : k + 1],
                t[k : k + 1],
                noise_um=None if self.noise else 0.0,
                frame_period_s=1.0 / rate,
                seed=int(ss),
            )
            self._frame += 1
            cols["frame"] = np.full(len(cols["t_s"]), self._frame, dtype=np.int64)
            parts.append(cols)
        out = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
        out["detector"] = out["detector"].astype(object)
        out["beam"] = out["beam"].astype(object)
        for name in self.detector_names:
            if not any(f.sensor == name and f.stream == "spots" for f in self.faults):
                continue
            sel = np.flatnonzero(out["detector"] == name)
            for beam in np.unique(out["beam"][sel]):
                rows = sel[out["beam"][sel] == beam]
                uv = np.stack([out["u_mm"][rows], out["v_mm"][rows]], axis=1)
                uv, _ = self._apply("spots", name, out["t_s"][rows], uv, key=beam)
                out["u_mm"][rows], out["v_mm"][rows] = uv[:, 0], uv[:, 1]
        return out

    def _make_encoders(self, i0: int, i1: int) -> dict[str, np.ndarray]:
        from ..encoders.mechanism import eccentricity_error_exact_deg
        from ..encoders.twin import counts_from_angle

        es, tw = self.encoders, self.mechanism
        rate = self.rates["encoders"]
        t = np.arange(i0, i1, dtype=np.int64) / rate
        draws = self._noise_enc(i0, i1) if self.noise else np.zeros((t.size, len(self.channels)))
        out: dict[str, np.ndarray] = {"t_s": t}
        for j, ch in enumerate(self.channels):
            x = es.channels[ch]
            e, v = self.profile.at(t - x.delay_s)
            e_a, e_b, e_c = tw.errors(es, e, v < -1e-6)
            if ch == "d":
                ecc = (
                    np.zeros_like(e)
                    if x.scale_radius_mm is None
                    else eccentricity_error_exact_deg(
                        e, tw.eccentricity_um * 1e-3, x.scale_radius_mm, tw.eccentricity_phase_deg
                    )
                )
                angle = e + ecc
            elif ch == "a":
                angle = (e - e_a) * es.gears.ratio
            elif ch == "b":
                angle = (e - e_b) * es.gears.ratio
            else:
                angle = e - e_c
            c = counts_from_angle(angle, x, tw.noise_counts * draws[:, j])
            c, lost = self._apply("encoders", ch, t, c)
            if x.counter_bits is not None:
                c = np.mod(c, np.int64(1) << np.int64(x.counter_bits))
            if lost.any():  # integer counts cannot say NaN: the channel is absent
                self.stats["encoder-channel-lost"] = self.stats.get("encoder-channel-lost", 0) + 1
                continue
            out[f"{ch}_counts"] = c
        return out

    def _make_truth(self, i0: int, i1: int) -> dict[str, dict[str, np.ndarray]]:
        from ..frames import pose_difference

        rate = self.rates["truth"]
        t = np.arange(i0, i1, dtype=np.int64) / rate
        e, pitch, temp = self._conditions(t)
        disp = self.platform_displacement(pitch, temp)
        from ..frames import compose

        s2a = self.subreflector(disp)
        poses = {
            "t_s": t,
            "subreflector": s2a,
            "subreflector_displacement": pose_difference(self._s2a0, s2a),
            "platform": compose(disp, self._f2a0),
            "platform_displacement": disp,
            "subreflector2platform": np.broadcast_to(self._s2f, (t.size, 6)).copy(),
            "strut_command_mm": np.broadcast_to(
                np.zeros(6) if self._cmd_mm is None else self._cmd_mm, (t.size, 6)
            ).copy(),
        }
        el = {"t_s": t, "elevation_deg": e, "pitch_deg": pitch, "temperature_c": temp}
        if self.encoders is not None:
            es, tw = self.encoders, self.mechanism
            _, v = self.profile.at(t)
            e_a, e_b, e_c = tw.errors(es, e, v < -1e-6)
            el["backlash_deg"] = e_a
            el["motor_b_deg"] = e_b
            el["bearing_deg"] = e_c
            d = es.channels.get("d")
            el["eccentricity_deg"] = (
                np.zeros_like(e)
                if d is None or d.scale_radius_mm is None
                else _ecc(e, tw, d.scale_radius_mm)
            )
        return {"poses": poses, "elevation": el}

    def _fault_events(self, prev: float | None, now: float) -> dict[str, np.ndarray] | None:
        rows = []
        for f in self.faults:
            lo = -math.inf if prev is None else prev
            if not f.announced and f.start_s <= now:
                rows.append({"t_s": f.start_s, "event": "start", **f.as_row()})
                f.announced = True
            if f.announced and lo < f.end_s <= now:
                rows.append({"t_s": f.end_s, "event": "end", **f.as_row()})
        if not rows:
            return None
        keys = rows[0].keys()
        return {
            k: np.array(
                [r[k] for r in rows], dtype=object if isinstance(rows[0][k], str) else float
            )
            for k in keys
        }


def _ecc(e: np.ndarray, tw: Any, radius_mm: float) -> np.ndarray:
    from ..encoders.mechanism import eccentricity_error_exact_deg

    return eccentricity_error_exact_deg(
        e, tw.eccentricity_um * 1e-3, radius_mm, tw.eccentricity_phase_deg
    )


def fault_events(truth: Mapping[str, Any] | None) -> list[tuple[float, str, str, dict[str, Any]]]:
    """The twin's fault records of one arrival as store events (JSON-safe).

    Parameters
    ----------
    truth : dict or None
        ``Arrival.truth`` of a :class:`TwinSource` drain.

    Returns
    -------
    list of (t_s, kind, source, detail)
        ``kind`` ``fault-injected`` (the fault began) or ``fault-cleared`` (it
        ended); ``source`` ``twin``; ``detail`` the fault (``kind``, ``sensor``,
        ``stream``, ``start_s``, ``end_s`` (None: until cleared), ``size``).
    """
    cols = (truth or {}).get("faults")
    if not cols:
        return []
    out = []
    for i in range(len(cols["t_s"])):
        end = float(cols["end_s"][i])
        detail = {
            "kind": str(cols["kind"][i]),
            "sensor": str(cols["sensor"][i]),
            "stream": str(cols["stream"][i]),
            "start_s": float(cols["start_s"][i]),
            "end_s": end if math.isfinite(end) else None,
            "size": float(cols["size"][i]),
        }
        kind = "fault-injected" if cols["event"][i] == "start" else "fault-cleared"
        out.append((float(cols["t_s"][i]), kind, "twin", detail))
    return out
