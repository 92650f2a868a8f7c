"""The monitor's pipeline: every chain's streaming processor over what has arrived.

:class:`Pipeline` implements :class:`~.base.PipelineLike`: one :meth:`Pipeline.step`
per batch of readings (per input stream, in time order), state carried across
batches in bounded memory, a JSON state to resume from (:meth:`Pipeline.state`),
the operator's commands (:meth:`Pipeline.command`) and the hexapod command in
force for the twin (:meth:`Pipeline.applied_command`). docs/monitor.md
("Pipeline") describes each chain's path, the alignment and fusion rules, the
statuses and the measured cost.

* **PSD**: spot rows are grouped into whole frames (a frame is complete when a
  spot of a later frame arrives, or when the newest reading of any stream is
  ``psd_frame_timeout_s`` after the frame's time) and solved by one
  :class:`~antenna_metrology.psd.PoseProcessor` (ML, ``init="track"``). Output
  ``psd_poses``: the subreflector's displacement from nominal (its own axes).
* **FBG**: wavelengths -> :class:`~antenna_metrology.fbg.StrainStream` -> strains
  averaged per grating over ``fbg_window_s`` (100 ms) windows -> one
  :class:`~antenna_metrology.fbg.PlatformStream` frame per window, solved with
  the read-out noise divided by ``sqrt(N)`` (N samples averaged), so its sigma and
  chi-square tests are those of the average. The pitch for gravity is
  ``90 - elevation`` of the encoder chain at the window's time, else
  ``static_elevation_deg`` (``pitch_from = "static"``). A grating whose
  wavelength does not change over a window while the others scatter is
  ``stuck`` (excluded). Output ``platform_poses``.
* **Fusion**: the FBG estimate of the subreflector (platform motion composed
  with the hexapod command in force) and the PSD pose, fused by covariance
  (:func:`.fusion.fuse_poses`) at the PSD frame times, the FBG window nearest in
  time within ``fusion_max_dt_s``. Output ``subreflector_poses``.
* **Hexapod**: :class:`~antenna_metrology.hexapod.StrutCommander` from the best
  trusted estimate. Output ``struts``.
* **Encoders**: the elevation from the scale D (else the shaft C) at 10 Hz;
  :class:`~antenna_metrology.encoders.EncoderStream` blocks feed a
  :class:`~antenna_metrology.encoders.CorrectionAccumulator` of the bearing
  error (D - C); the correction is published once both directions cover
  ``correction_min_span_deg``. Output ``elevation``.
"""

from __future__ import annotations

import itertools
import json
import logging
import math
from collections import deque
from dataclasses import replace
from typing import Any

import numpy as np

from .. import _compiled
from ..errors import InputError
from ..frames import POSE_FIELDS, compose, invert, pose_difference
from ..io.formats import MONITOR_OUTPUTS
from ..io.tables import TableSchema
from .base import Step
from .fusion import fuse_poses

log = logging.getLogger(__name__)

__all__ = ["OUTPUT_STREAMS", "Pipeline"]

#: every output stream's format, by store table name (io.formats.MONITOR_OUTPUTS)
OUTPUT_STREAMS: dict[str, TableSchema] = dict(MONITOR_OUTPUTS)
#: reset_reference: the largest distance from the zenith (deg; 0.1 deg leaves 0.2 % of the
#: horizon sag's lateral part, far below the FBG chain's sigma) and the largest elevation
#: change over the last second that counts as at rest (deg)
RESET_PITCH_DEG = 0.1
RESET_REST_DEG = 0.001
#: frames in a row without a finite spot after which a PSD detector is reported lost
PSD_LOST_FRAMES = 5
#: rate of the stored twin truth (``twin_truth``), Hz: the plots' overlay, not the comparison
TRUTH_RATE_HZ = 10.0

#: version of :meth:`Pipeline.state`
STATE_VERSION = 1
#: the key of the pipeline's state in the monitor's stored state
STATE_KEY = "pipeline"
#: the state entry of the encoder correction's accumulators (stored when they change)
ENCODER_STATE_KEY = "pipeline_encoders"

_SIGMA = tuple(n.replace("_mm", "_sigma_mm").replace("_deg", "_sigma_deg") for n in POSE_FIELDS)
_NAN6 = [math.nan] * 6
_PSD_GOOD = ("ok", "ambiguous")
_CHAINS = ("psd", "fbg", "hexapod", "encoders")


def _f(x: Any) -> float:
    return float(x) if x is not None and np.isfinite(x) else math.nan


def _lst(a: Any) -> list[float]:
    return [_f(v) for v in np.asarray(a, dtype=float).reshape(-1)]


def _jacobian(fun: Any, x0: np.ndarray, h: float = 1e-4) -> np.ndarray:
    """d fun / d x at x0 (6 -> 6) by central differences, vectorised (fun takes (k, 6))."""
    steps = np.eye(6) * h
    up = fun(x0[None] + steps)
    down = fun(x0[None] - steps)
    return ((up - down) / (2 * h)).T


def _value_and_jacobian(
    fun: Any, x0: np.ndarray, h: float = 1e-4, *, value_at: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """fun(x0) (or fun(value_at)) and :func:`_jacobian` at x0 from one call of ``fun``
    on 13 rows."""
    steps = np.eye(6) * h
    at = x0 if value_at is None else value_at
    v = fun(np.concatenate([at[None], x0[None] + steps, x0[None] - steps]))
    return v[0], ((v[1:7] - v[7:13]) / (2 * h)).T


class _Stats:
    """Running comparison of estimates with the twin's truth, per component."""

    def __init__(self, width: int, doc: dict[str, Any] | None = None):
        d = doc or {}
        self.n = np.asarray(d.get("n", [0] * width), dtype=float)
        self.s = np.asarray(d.get("sum", [0.0] * width), dtype=float)
        self.s2 = np.asarray(d.get("sum2", [0.0] * width), dtype=float)
        self.sig2 = np.asarray(d.get("sigma2", [0.0] * width), dtype=float)
        self.z2 = np.asarray(d.get("z2", [0.0] * width), dtype=float)
        self.nz = np.asarray(d.get("nz", [0] * width), dtype=float)

    def add(self, err: np.ndarray, sigma: np.ndarray) -> None:
        err = np.atleast_2d(err)
        sigma = np.broadcast_to(np.atleast_2d(sigma), err.shape)
        m = np.isfinite(err)
        e = np.where(m, err, 0.0)
        self.n += m.sum(0)
        self.s += e.sum(0)
        self.s2 += (e * e).sum(0)
        ms = m & np.isfinite(sigma) & (sigma > 0)
        sg = np.where(ms, sigma, 1.0)
        self.sig2 += np.where(ms, sg * sg, 0.0).sum(0)
        self.z2 += np.where(ms, (e / sg) ** 2, 0.0).sum(0)
        self.nz += ms.sum(0)

    def doc(self) -> dict[str, Any]:
        return {
            "n": self.n.tolist(),
            "sum": self.s.tolist(),
            "sum2": self.s2.tolist(),
            "sigma2": self.sig2.tolist(),
            "z2": self.z2.tolist(),
            "nz": self.nz.tolist(),
        }

    def summary(self) -> dict[str, Any]:
        with np.errstate(invalid="ignore", divide="ignore"):
            n = np.where(self.n > 0, self.n, np.nan)
            nz = np.where(self.nz > 0, self.nz, np.nan)
            mean = self.s / n
            return {
                "n": int(self.n.max()) if self.n.size else 0,
                "rms": _lst(np.sqrt(self.s2 / n)),
                "mean": _lst(mean),
                "std": _lst(np.sqrt(np.clip(self.s2 / n - mean**2, 0, None))),
                "mean_sigma": _lst(np.sqrt(self.sig2 / nz)),
                "z2_mean": _lst(self.z2 / nz),
            }


class Pipeline:
    """The monitor's chains over live batches (:class:`~.base.PipelineLike`).

    Build it with :meth:`from_config`. Chains are made for the configured
    sections (``[psd]``, ``[fbg]``, ``[hexapod]``, ``[encoders]``).

    Parameters
    ----------
    cfg : MetrologyConfig
    state : dict, optional
        The monitor's stored state (its :data:`STATE_KEY` entry): resume there.
    enabled : bool
        Apply the strut corrections from the start (the operator switches it
        with ``apply_corrections``).
    psd_frame_timeout_s : float
        The newest frame is complete once any stream's newest reading is this
        much later than the frame's time (s).
    fbg_window_s : float
        FBG averaging window (s): one platform solve per window.
    fbg_chunk_s, fbg_phase_s : float
        Wavelengths are handed to the strain stream when the newest one crosses a time
        ``k * fbg_chunk_s + fbg_phase_s`` (s; data time): every 0.1 s, 50 ms after the
        PSD frames' boundaries, so that the strain pass and the FBG window solves it
        releases do not fall in the batch of a PSD solve. The vectorised pass costs
        about 1.5 ms a call plus 0.7 us a row (0.1 s of 36 gratings at 1 kHz: 4 ms;
        fed every 20 ms batch, 0.1 s of CPU a second instead of 0.04). 0: every batch.
        The rows do not depend on it; the wavelengths held are in the state.
    compiled_tracker : bool
        :meth:`warm_up` loads the compiled PSD tracker (``antmet monitor`` sets it; off
        by default: loading it changes the path of every later PSD solve in the
        process, which agree with the numpy path to 1e-3 sigma, not bit for bit).
    checkpoint_s : float
        The monitor stores this pipeline's :meth:`state` every ``checkpoint_s`` of
        wall time (s) and recovers the batches after it from the store
        (:meth:`step_stored`; docs/monitor.md, "Store"); 0: with every batch.
    fusion_max_dt_s : float
        Largest |FBG window time - PSD frame time| fused (s).
    fusion_wait_s : float
        A PSD frame waits for the FBG chain at most this long in data time (s),
        then goes out alone (``single``).
    static_elevation_deg : float
        Elevation assumed for the FBG gravity term without an encoder elevation (deg).
    encoder_block_s : float
        :class:`~antenna_metrology.encoders.EncoderStream` block length (s).
    encoder_apply_delay_s : float
        The encoder stream's block analysis and the correction refit run in a thread
        of their own (``encoder_lane``), beside the batches; what a block gives (the
        refitted correction, its ``encoder-issue`` events) takes effect at the data
        time of the block's last sample plus this delay (s), for the elevation rows
        from that time on, however the batches cut the data and however long the
        analysis took. A batch reaching that data time before the analysis is done
        waits for it (live: only if the analysis takes longer than the delay).
    encoder_lane : bool
        Run the block analysis in that thread (the monitor); False: in the batch's
        own thread (the same outputs, bit for bit).
    correction_min_span_deg : float, optional
        The elevation correction is published once each direction's samples span
        this much (deg); default 80 % of the configured ``elevation_range_deg``.
    correction_harmonics : int
        Harmonics of the correction model (fewer when the arc covered does not
        support them: the design's condition number).
    stale_after_s : float
        A published quantity older than this in data time (s) is ``no-data`` (NaN).
    dead_band_mm, rate_mm_s : float
        :class:`~antenna_metrology.hexapod.StrutCommander` settings (mm, mm/s).
    """

    def __init__(
        self,
        cfg: Any,
        *,
        state: dict[str, Any] | None = None,
        enabled: bool = True,
        psd_frame_timeout_s: float = 0.1,
        fbg_window_s: float = 0.1,
        fbg_chunk_s: float = 0.1,
        fbg_phase_s: float = 0.05,
        checkpoint_s: float = 1.0,
        compiled_tracker: bool = False,
        fusion_max_dt_s: float = 0.1,
        fusion_wait_s: float = 1.0,
        static_elevation_deg: float = 90.0,
        encoder_block_s: float = 20.0,
        encoder_apply_delay_s: float = 1.0,
        encoder_lane: bool = True,
        correction_min_span_deg: float | None = None,
        correction_harmonics: int = 3,
        stale_after_s: float = 1.0,
        dead_band_mm: float = 0.005,
        rate_mm_s: float = 0.5,
    ):
        self.cfg = cfg
        self.output_streams = dict(OUTPUT_STREAMS)
        self.psd_frame_timeout_s = float(psd_frame_timeout_s)
        self.fbg_window_s = float(fbg_window_s)
        self.fbg_chunk_s = float(fbg_chunk_s)
        self.fbg_phase_s = float(fbg_phase_s)
        self.checkpoint_s = float(checkpoint_s)
        self.compiled_tracker = bool(compiled_tracker)
        self._actuators_said = False  # readback rows without a [hexapod]: said once
        self.fusion_max_dt_s = float(fusion_max_dt_s)
        self.fusion_wait_s = float(fusion_wait_s)
        self.static_elevation_deg = float(static_elevation_deg)
        self.encoder_block_s = float(encoder_block_s)
        self.encoder_apply_delay_s = float(encoder_apply_delay_s)
        self.encoder_lane = bool(encoder_lane)
        self.harmonics = int(correction_harmonics)
        self.stale_after_s = float(stale_after_s)
        raw = (state or {}).get(STATE_KEY) or {}
        st = dict(json.loads(raw) if isinstance(raw, str) else raw)
        if st and st.get("version") != STATE_VERSION:
            raise InputError(
                f"pipeline state: version {st.get('version')!r}, expected {STATE_VERSION}"
            )
        # a pipeline that never saw data stores t_data -inf, which JSON keeps as null
        t_data = st.get("t_data")
        self._t_data = -math.inf if t_data is None else float(t_data)
        self._status: dict[str, str] = dict(st.get("status", {}))
        self._last: dict[str, dict[str, Any]] = dict(st.get("last", {}))
        self._stats = {k: _Stats(len(v["n"]), v) for k, v in (st.get("stats") or {}).items()}
        self._truth: deque = deque()  # (t_s (n,), poses dict, elevation dict), a few seconds
        self._truth_t0: list[float] = []  # each drain's first truth time (bisect)
        self._truth_last: dict[str, Any] = {}
        self.step_cpu_s = 0.0
        self._build_psd(cfg, st.get("psd"))
        self._build_fbg(cfg, st.get("fbg"))
        self._build_hexapod(cfg, st.get("hexapod"), enabled, dead_band_mm, rate_mm_s)
        self._build_encoders(
            cfg, st.get("encoders"), correction_min_span_deg, (state or {}).get(ENCODER_STATE_KEY)
        )

    @classmethod
    def from_config(
        cls,
        cfg: Any,
        *,
        state: dict[str, Any] | None = None,
        source_path: Any = None,
        **kwargs: Any,
    ) -> Pipeline:
        """The pipeline of a configuration (what ``antmet monitor`` runs).

        Parameters
        ----------
        cfg : MetrologyConfig
        state : dict, optional
            The store's state (``Store.state()``): resume there.
        source_path : path, optional
            The configuration file (named in messages).
        **kwargs
            The options of :class:`Pipeline`.

        Returns
        -------
        Pipeline
        """
        pipe = cls(cfg, state=state, **kwargs)
        pipe.source_path = None if source_path is None else str(source_path)
        return pipe

    # ------------------------------------------------------------------ building

    def _build_psd(self, cfg: Any, st: dict[str, Any] | None) -> None:
        self.layout = None
        if cfg.psd is None:
            return
        from ..psd import Layout, PoseProcessor

        st = st or {}
        self.layout = Layout.from_config(cfg.psd)
        self._psd = PoseProcessor(self.layout, method="ml", init="track", state=st.get("processor"))
        self._spots_buf: dict[str, np.ndarray] | None = None
        if st.get("buffer"):
            b = st["buffer"]
            self._spots_buf = {
                "frame": np.asarray(b["frame"], dtype=np.int64),
                "t_s": np.asarray(b["t_s"], dtype=float),
                "detector": np.asarray(b["detector"], dtype=object),
                "beam": np.asarray(b["beam"], dtype=object),
                "u_mm": np.array([np.nan if v is None else v for v in b["u_mm"]], dtype=float),
                "v_mm": np.array([np.nan if v is None else v for v in b["v_mm"]], dtype=float),
            }
        self._pending: list[dict[str, Any]] = list(st.get("pending", []))
        body0 = np.asarray(self.layout.body_nominal, dtype=float)
        self._body0 = body0
        self._j_psd = _jacobian(lambda x: pose_difference(body0, x), body0)
        self._psd_rejected: set[str] = set(st.get("rejected", []))
        # detectors with no finite spot: consecutive frames, and those reported lost
        self._psd_silent: dict[str, int] = dict(st.get("silent", {}))
        self._psd_lost: set[str] = set(st.get("lost", []))

    def _build_fbg(self, cfg: Any, st: dict[str, Any] | None) -> None:
        self.platform_model = None
        self._f2a0 = np.zeros(6)
        if cfg.fbg is None:
            return
        from ..fbg import PlatformModel, SensorModel, StrainStream

        st = st or {}
        sec = cfg.fbg
        self.platform_model = PlatformModel.from_config(sec)
        self._f2a0 = np.asarray(self.platform_model.platform2antenna_nominal, dtype=float)
        sensors = SensorModel.from_config(sec)
        self._ref_override: dict[str, float] = dict(st.get("reference_nm", {}))
        if self._ref_override:
            sensors = self._with_references(sensors, self._ref_override)
        self.sensors = sensors
        ss = st.get("strain")
        self._strain = StrainStream(
            sensors, reference="config", state=json.loads(ss) if isinstance(ss, str) else ss
        )
        self._strain_cache: str | None = None
        self._plat_state = st.get("platform")
        self._fbg_kw = dict(
            chi2_p_value=sec.screening.chi2_p_value,
            strain_abs_max=sensors.strain_abs_max,
            elevation_bounds_deg=tuple(sec.plausibility.elevation_deg),
            run_chi2=False,
            # the pitch is computed here in degrees (90 - encoder elevation): the
            # "radians?" rule for tables would refuse every pitch near the zenith
            elevation_unit_check=False,
        )
        self._gratings = tuple(self._strain.names)
        self._gidx = {n: i for i, n in enumerate(self._gratings)}
        self._gidx_memo: dict = {}  # name_codes' learnt row orders (wavelengths, strains)
        self._gidx_memo_res: dict = {}
        self._snames = tuple(self.platform_model.sensor_names)
        self._scol = np.array([self._gidx[n] for n in self._snames], dtype=np.int64)
        legs = {s.name: s.leg for s in sec.sensors}
        self._grating_leg = tuple(legs.get(n, "") for n in self._gratings)
        self._noise_cache: dict[int, Any] = {}
        # open windows: index -> accumulators (strain sums over the final rows, raw ptp)
        self._win: dict[int, dict[str, Any]] = {}
        for k, w in (st.get("windows") or {}).items():
            self._win[int(k)] = {
                key: np.array([np.nan if v is None else v for v in val], dtype=float)
                for key, val in w.items()
            }  # JSON null (a NaN through strict JSON) back to NaN
        self._win_done = int(st.get("win_done", -(2**62)))
        # the FBG windows a PSD frame may be fused with: pruned by data time after each
        # step (_prune_fbg_recent), not to a fixed count: a replay's batch of 1.8 s solves
        # 18 windows at once, and a deque of 16 had dropped the windows of the frames
        # still waiting from the batch before (16 % of a replayed hour's frames "single")
        self._fbg_recent: deque = deque(st.get("recent", []))
        self._fbg_buf: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._fbg_fed_t = float(st.get("fed_t", -1e18))  # newest wavelength at the last feed
        if st.get("held"):
            h = st["held"]
            self._fbg_buf = [
                (
                    np.asarray(h["t_s"], dtype=float),
                    np.asarray(h["sensor"], dtype=object),
                    np.array([np.nan if v is None else v for v in h["wavelength_nm"]], float),
                )
            ]
        self._stuck: set[str] = set(st.get("stuck", []))
        self._strain_flags: set[str] = set(st.get("flags", []))

    def _held_json(self) -> dict[str, list] | None:
        """The wavelengths not yet handed to the strain stream (waiting for a thermometer)."""
        if not self._fbg_buf:
            return None
        t = np.concatenate([p[0] for p in self._fbg_buf])
        lam = np.concatenate([p[2] for p in self._fbg_buf])
        return {
            "t_s": t.tolist(),
            "sensor": [str(v) for p in self._fbg_buf for v in p[1].tolist()],
            "wavelength_nm": [None if not np.isfinite(v) else float(v) for v in lam.tolist()],
        }

    def _strain_json(self) -> str:
        # the strain stream changes only when fed (every fbg_chunk_s): encoded once then
        if self._strain_cache is None:
            self._strain_cache = json.dumps(self._strain.state(), default=_json_default)
        return self._strain_cache

    @staticmethod
    def _with_references(sensors: Any, ref: dict[str, float]) -> Any:
        strain = tuple(
            replace(c, wavelength_ref_nm=float(ref[c.name])) if c.name in ref else c
            for c in sensors.strain
        )
        temps = tuple(
            replace(c, wavelength_ref_nm=float(ref[c.name]))
            if c.name in ref and getattr(c, "wavelength_ref_nm", None) is not None
            else c
            for c in sensors.temperature
        )
        return replace(sensors, strain=strain, temperature=temps)

    def _build_hexapod(
        self, cfg: Any, st: dict[str, Any] | None, enabled: bool, dead_band: float, rate: float
    ) -> None:
        self.hexapod = None
        self._fbg_jac_for = None
        self._a2s0 = None
        if cfg.hexapod is None:
            return
        from ..hexapod import StrutCommander
        from ..hexapod.kinematics import Hexapod

        st = st or {}
        self.hexapod = Hexapod.from_config(cfg.hexapod)
        self._s2f0 = np.asarray(self.hexapod.subreflector2platform_nominal, dtype=float)
        self._s2a0 = compose(self._f2a0, self._s2f0)
        self.commander = StrutCommander(
            self.hexapod,
            dead_band_mm=dead_band,
            rate_mm_s=rate,
            enabled=enabled,
            state=st.get("commander"),
        )
        self._in_force = np.asarray(st.get("in_force", self._s2f0), dtype=float)
        # (since_s, pose): the command in force for readings later than since_s (data time)
        self._force_hist: list[list[Any]] = [list(h) for h in st.get("force_hist", [])]
        self._force_base = np.asarray(st.get("force_base", self._in_force), dtype=float)
        self._hooked = bool(st.get("hooked", False))
        # the hexapod's readback (the actuators stream) gives the command in force once
        # a row has come: then neither the twin's asking nor the command sent sets it
        self._readback = bool(st.get("readback", False))
        self._readback_bad = int(st.get("readback_bad", 0))
        # data time of the first implausible row of a run of them (None: the last was fine)
        self._readback_fault: float | None = st.get("readback_fault")
        self._fk_cache: dict[tuple[float, ...], tuple[np.ndarray | None, str]] = {}
        self._fbg_jac_for: np.ndarray | None = None

    def _build_encoders(
        self, cfg: Any, st: dict[str, Any] | None, span: float | None, acc_doc: Any = None
    ) -> None:
        self.encoders = None
        self._enc_restore: dict[str, Any] | None = None
        self._el_recent = deque(maxlen=200)  # no encoders: the FBG pitch is the static one
        if cfg.encoders is None:
            return
        from ..encoders import CorrectionAccumulator, EncoderSet, EncoderStream

        st = st or {}
        es = EncoderSet.from_config(cfg.encoders)
        self.encoders = es
        lo, hi = es.elevation_range_deg
        self.correction_min_span_deg = 0.8 * (hi - lo) if span is None else float(span)
        stream_state = st.get("stream")
        buf = st.get("buffer") or {}
        if stream_state is not None and int(buf.get("n", 0)) > 0:
            # the samples of the block being filled are not in the state (EncoderStream's
            # own rule): the monitor gives them back from its store (restore_inputs);
            # until it does, and if it cannot, continue at the next sample received
            self._enc_restore = {"n": int(buf["n"]), "t_s": buf["t_s"], "state": stream_state}
            stream_state = self._reset_stream_state(stream_state, int(st.get("samples", 0)))
        self._accs = [CorrectionAccumulator("bearing", k) for k in range(self.harmonics, 0, -1)]
        self._acc_dirty = True  # the accumulators in the next state()
        self._acc_text: str | None = None  # their JSON, made by the lane after a commit
        if acc_doc is not None and stream_state is not None:
            docs = json.loads(acc_doc) if isinstance(acc_doc, str) else acc_doc
            if len(docs) == len(self._accs):
                self._accs = [CorrectionAccumulator.from_state(d) for d in docs]
                self._acc_dirty = False
        self._span = {int(k): v for k, v in (st.get("span") or {}).items()}
        self._enc_stream = EncoderStream(
            es,
            source="encoders",
            block_s=self.encoder_block_s,
            state=stream_state,
            on_commit=self._feed_correction,
        )
        self._enc_samples = int(st.get("samples", 0))
        self._enc_columns: list[str] | None = st.get("columns")
        self._unwrap: dict[str, list[int]] = {
            k: list(v) for k, v in (st.get("unwrap") or {}).items()
        }
        self._el_bin = int(st.get("el_bin", -(2**62)))
        self._el_recent: deque = deque(st.get("el_recent", []), maxlen=200)
        self._direction = int(st.get("direction", 0))
        self._model: dict[str, Any] | None = st.get("model")
        self._model_note = str(st.get("model_note", "not enough coverage yet"))
        self._enc_committed = False
        # what the lane's block analyses gave, applied at their data time t_apply
        self._enc_pending: list[dict[str, Any]] = [dict(u) for u in st.get("pending", [])]
        self._enc_jobs: deque = deque()  # (first t_s of the chunk, future), in order
        self._enc_pool: Any = None

    @staticmethod
    def _reset_stream_state(stream_state: dict[str, Any], samples: int) -> dict[str, Any]:
        """The stream's state without its buffered samples: it continues at the next one."""
        stream_state = dict(stream_state)
        stream_state["start_counts"] = None
        stream_state["next_sample"] = stream_state["output_start"] = samples
        stream_state["columns"] = None
        return stream_state

    def stored_inputs_needed(self) -> dict[str, dict[str, Any]]:
        """The readings fed before the state was taken that the state leaves out.

        The encoder stream's block being filled: the last ``n`` encoder rows fed before
        the checkpoint, the first at ``t_s``. The monitor reads them from its store and
        gives them to :meth:`restore_inputs` before anything else.

        Returns
        -------
        dict of stream -> {"n": int, "t_s": float}
            Empty when nothing is missing.
        """
        if self._enc_restore is None:
            return {}
        return {"encoders": {"n": self._enc_restore["n"], "t_s": self._enc_restore["t_s"]}}

    def restore_inputs(self, stream: str, cols: dict[str, np.ndarray] | None) -> bool:
        """The rows asked for by :meth:`stored_inputs_needed` (None: not to be had).

        Parameters
        ----------
        stream : str
        cols : dict of column -> ndarray, optional
            The rows as stored, in the order they were fed.

        Returns
        -------
        bool
            True when the state was completed (rows the count and first time asked for);
            else the stream continues at the next sample received, as without them.
        """
        want = self._enc_restore
        if stream != "encoders" or want is None:
            return False
        self._enc_restore = None
        t = None if cols is None else np.asarray(cols.get("t_s", ()), dtype=float)
        if t is None or t.size != want["n"] or float(t[0]) != want["t_s"]:
            return False
        from ..encoders import EncoderStream

        stream_state = dict(want["state"])
        order = list(stream_state.get("columns") or [])
        if not order or any(k not in cols for k in order):
            return False
        chunk = {k: t if k == "t_s" else np.asarray(cols[k]) for k in order}
        self._enc_stream = EncoderStream(
            self.encoders,
            source="encoders",
            block_s=self.encoder_block_s,
            state=stream_state,
            on_commit=self._feed_correction,
        )
        self._enc_stream.process(chunk)
        return True

    # ------------------------------------------------------------------ interface

    def applied_command(self) -> np.ndarray | None:
        """The six strut length changes from nominal now applied (mm, L1..L6), or None.

        The twin calls it at every drain: the readings it then gives were taken
        with this command in force, and so the pipeline takes them.

        Returns
        -------
        ndarray, shape (6,), or None
            The commander's correction while corrections are enabled; None when
            disabled or without a ``[hexapod]``.
        """
        if self.hexapod is None:
            return None
        self._hooked = True
        pose = self.commander.pose if self.commander.enabled else self._s2f0
        if not self._readback:  # the readback says when it took effect
            self._set_in_force(pose)
        return self.commander.correction_mm() if self.commander.enabled else None

    def _set_in_force(self, pose: np.ndarray, since_s: float | None = None) -> None:
        """Record ``pose`` (subreflector2platform) in force for readings later than
        ``since_s`` (data time; default: the newest data time seen)."""
        if since_s is None:
            since_s = self._t_data if np.isfinite(self._t_data) else -1e300
        last = self._force_hist[-1][0] if self._force_hist else -math.inf
        if np.array_equal(pose, self._in_force) and since_s >= last:
            return
        if not self._force_hist:
            self._force_base = self._in_force.copy()
        entry = [float(since_s), [float(v) for v in pose]]
        if since_s >= last:
            self._force_hist.append(entry)
        else:  # a readback row older than the last change (two sources): in its place
            import bisect

            bisect.insort(self._force_hist, entry, key=lambda e: e[0])
        self._in_force = np.asarray(self._force_hist[-1][1], dtype=float)
        while len(self._force_hist) > 1 and self._force_hist[1][0] < self._t_data - 10.0:
            self._force_base = np.asarray(self._force_hist.pop(0)[1], dtype=float)

    def _step_actuators(self, cols: dict[str, np.ndarray] | None, events) -> None:
        """The hexapod's readback: each row's lengths in force after its ``t_s``.

        A row whose lengths are beyond the strut limits or the stroke, or whose
        forward kinematics does not converge, cannot be the hexapod's state: it is
        not used (counted); the first of a run of them is a ``fault-detected`` event
        (its reason: the strut and the limit), the next plausible row ``fault-gone``,
        and the hexapod chain is ``degraded`` in between. Rows at one ``t_s``: the
        later in the batch is in force."""
        if cols is None or not len(cols.get("t_s", ())):
            return
        t = np.asarray(cols["t_s"], dtype=float)
        ch = np.column_stack([np.asarray(cols[f"l{i}_mm"], dtype=float) for i in range(1, 7)])
        order = np.argsort(t, kind="stable")
        bad = 0
        for i in order.tolist():
            key = tuple(ch[i].tolist())
            if key not in self._fk_cache:
                if len(self._fk_cache) > 4096:
                    self._fk_cache.clear()
                self._fk_cache[key] = self._readback_pose(ch[i])
            pose, why = self._fk_cache[key]
            if pose is None:
                if self._readback_fault is None:  # said once, with the first row's reason
                    events.append(
                        (float(t[i]), "fault-detected", "hexapod",
                         {"kind": "implausible-readback", "change_mm": [float(v) for v in ch[i]],
                          "why": why})
                    )  # fmt: skip
                    self._readback_fault = float(t[i])
                bad += 1
                continue
            if self._readback_fault is not None:
                events.append(
                    (float(t[i]), "fault-gone", "hexapod",
                     {"kind": "implausible-readback", "since_s": self._readback_fault})
                )  # fmt: skip
                self._readback_fault = None
            self._readback = True
            self._set_in_force(pose, since_s=float(t[i]))
        self._readback_bad += bad

    def _readback_pose(self, change_mm: np.ndarray) -> tuple[np.ndarray | None, str]:
        """The pose (subreflector2platform) of nominal + ``change_mm``, or None and why."""
        hx = self.hexapod
        ln = hx.nominal_lengths + change_mm
        excess = hx.length_excess(ln)  # the limits of Hexapod.check, on lengths
        for j in range(6):
            name = f"strut L{j + 1}"
            if not np.isfinite(ln[j]):
                return None, f"{name}: change {change_mm[j]} mm is not a number"
            if excess["stroke_mm"][j] > 0:
                return None, (f"{name}: change {change_mm[j]:+.6g} mm beyond stroke_mm "
                              f"{hx.stroke_mm:g} mm")  # fmt: skip
            if excess["strut_max_mm"][j] > 0 or excess["strut_min_mm"][j] > 0:
                return None, (f"{name}: length {ln[j]:.6g} mm (change {change_mm[j]:+.6g} mm) "
                              f"outside strut_min_mm..strut_max_mm {hx.strut_min_mm:g}.."
                              f"{hx.strut_max_mm:g} mm")  # fmt: skip
        if not change_mm.any():
            return self._s2f0.copy(), ""
        try:
            fk = hx.forward(ln, start=self._in_force)
        except InputError as exc:
            return None, f"no pose has these lengths ({exc})"
        if not bool(np.all(fk.converged)):
            return None, "no pose has these lengths (the forward kinematics does not converge)"
        return np.asarray(fk.subreflector2platform, dtype=float).reshape(6), ""

    def _in_force_at(self, t_s: float) -> np.ndarray:
        """The command in force when a reading at ``t_s`` was taken: the last entry
        whose ``since`` is earlier (the history is in ``since`` order)."""
        import bisect

        k = bisect.bisect_left(self._force_hist, t_s, key=lambda e: e[0])
        pose = self._force_hist[k - 1][1] if k else self._force_base
        return np.asarray(pose, dtype=float)

    def command(self, name: str, **kwargs: Any) -> dict[str, Any]:
        """Apply an operator command.

        Parameters
        ----------
        name : {"reset_reference", "apply_corrections"}
        **kwargs
            ``apply_corrections``: ``enabled`` (bool).

        Returns
        -------
        dict
            ``ok`` and what was done.

        Raises
        ------
        InputError
            An unknown command or argument.
        """
        if name == "apply_corrections":
            if set(kwargs) != {"enabled"} or not isinstance(kwargs["enabled"], bool):
                raise InputError(
                    f"apply_corrections: expected one argument enabled (bool), got {kwargs}"
                )
            if self.hexapod is None:
                raise InputError("apply_corrections: the configuration has no [hexapod]")
            en = kwargs["enabled"]
            was = self.commander.enabled
            self.commander.enabled = en
            if not en:  # nothing applied: the struts at nominal, ramped up again when enabled
                self.commander.pose = self._s2f0.copy()
            return {"ok": True, "enabled": en, "was": was}
        if name == "reset_reference":
            if kwargs:
                raise InputError(f"reset_reference: takes no arguments, got {kwargs}")
            done = []
            if self.platform_model is not None:
                self._check_reference_attitude()
                ref = self._last.get("fbg_window_mean_nm")
                if ref:
                    self._ref_override = {k: float(v) for k, v in ref.items()}
                    from ..fbg import SensorModel, StrainStream

                    self.sensors = self._with_references(
                        SensorModel.from_config(self.cfg.fbg), self._ref_override
                    )
                    self._strain = StrainStream(self.sensors, reference="config")
                    self._strain_cache = None
                    self._plat_state = None
                    self._win.clear()
                    done.append("fbg reference wavelengths (the last window's means)")
            if self.encoders is not None:
                from ..encoders import CorrectionAccumulator, EncoderStream

                self._enc_drain()  # the lane idle before its objects are replaced
                self._enc_stream = EncoderStream(
                    self.encoders,
                    source="encoders",
                    block_s=self.encoder_block_s,
                    on_commit=self._feed_correction,
                )
                self._enc_samples = 0
                self._enc_columns = None
                self._accs = [
                    CorrectionAccumulator("bearing", k) for k in range(self.harmonics, 0, -1)
                ]
                self._acc_dirty = True
                self._acc_text = None
                self._enc_restore = None
                self._span = {}
                done.append("encoder reference (the next rest) and the correction fit")
            return {"ok": True, "reset": done}
        raise InputError(f"unknown command {name!r}: expected reset_reference or apply_corrections")

    def _check_reference_attitude(self) -> None:
        """The FBG reference wavelengths are those of the structure at the zenith (pitch 0,
        where the model's self-weight term is zero) and at rest: refused elsewhere, or the
        sag of that attitude would become every later pose's bias."""
        if not self._el_recent:
            return  # no encoders: the static elevation is the operator's statement
        recent = [r for r in self._el_recent if r[0] >= self._el_recent[-1][0] - 1.0]
        el = [r[1] for r in recent]
        pitch = 90.0 - el[-1]
        moving = len(el) > 1 and (max(el) - min(el)) > RESET_REST_DEG
        if abs(pitch) > RESET_PITCH_DEG or moving:
            state = "moving" if moving else "at rest"
            raise InputError(
                f"reset_reference: the FBG reference is the structure at the zenith and at rest "
                f"(the model's sag is zero there); the dish is at elevation {el[-1]:.3f} deg, "
                f"{state}: point it within {RESET_PITCH_DEG:g} deg of the zenith and stop it, "
                "then reset"
            )

    def warm_up(self) -> bool:
        """Load the compiled PSD tracker, the strain screening's kernel and the
        hexapod's forward kinematics now, when asked (``compiled_tracker``) and numba
        is there (the ``fast`` extra).

        The monitor calls it once before its first batch: a service running for
        hours repays the 0.4 s of loading within a minute (1.8 ms less per tracked
        frame, 10 frames a second), and every frame of the run, live or replayed,
        then takes the same path (the two agree to 1e-3 sigma, not bit for bit).

        Returns
        -------
        bool
            True when the compiled PSD kernel will be used (the strain stream screens
            with its kernel whenever numba is loaded: the same codes either way).
        """
        if self.platform_model is not None:
            # the FBG window solve's chi2 quantiles come from scipy.stats, 0.8 s to import:
            # imported here, not in the first window's batch
            import scipy.stats  # noqa: F401
        if not self.compiled_tracker:
            return False
        if self.platform_model is not None and _compiled.available():
            # the strain stream screens with the compiled kernel once numba is loaded
            # (StrainStream(compiled=None)): load it now too, not in the first batch
            from ..fbg._kernel import screen_segments

            screen_segments(
                np.zeros(3), np.zeros(3, np.int64), 1, noise=1.0, window=3,
                threshold_sigma=6.0, step=50.0, origin=np.ones(1, bool), eof=True,
            )  # fmt: skip
        if _compiled.load():
            # frames.compose/invert and the strut lengths take their compiled kernels
            # once numba is loaded (the per-frame pose algebra of the fusion and the
            # strut command: a tenth of a replay's batch thread in numpy's call
            # overhead); compiled or loaded from the cache now, not in a batch
            compose(invert(self._f2a0), self._f2a0)
            eye = np.eye(6)
            fuse_poses(np.zeros(6), eye, np.zeros(6), eye)
        if self.hexapod is not None and _compiled.available():
            # the hexapod's readback goes through the forward kinematics (compiled, as
            # the twin's): compiled here, not at the first actuators row (a fresh
            # checkout's demo had a p99 of 654 ms from that one batch)
            hx = self.hexapod
            hx.forward(hx.nominal_lengths + 1e-3, start=self._s2f0)
            hx.lengths(self._s2f0)
            hx.check(self._s2f0)
        if self.layout is None:
            return False
        from ..psd.lm import COMPILED_MIN_TRACKED, prefer_compiled

        if not prefer_compiled(COMPILED_MIN_TRACKED, tracked=True):
            return False
        # numba compiles a kernel at its first call (5.7 s with an empty cache, a fresh
        # checkout's first run: a batch of 5.7 s): solve two frames at the nominal pose
        # now, on a processor of their own (the pipeline's state is not touched)
        from ..psd import PoseProcessor, SpotFrames, simulate_spots

        cols = simulate_spots(
            self.layout, np.tile(self.layout.body_nominal, (2, 1)), [0.0, 0.1], seed=0
        )
        frames = SpotFrames.from_columns(self.layout, cols, source="warm-up")
        PoseProcessor(self.layout, method="ml", init="track").process(frames)
        return True

    def step_stored(self, readings: dict[str, dict[str, np.ndarray]]) -> Step:
        """Process again a batch stored after the last checkpoint (the monitor's recovery).

        As :meth:`step` without truth, preceded by the :meth:`applied_command` call a
        twin made before the batch was drained when one was asking, so that the
        commands in force are recorded at the same data times as in the first run.

        Parameters
        ----------
        readings : dict of stream -> dict of column -> ndarray
            The batch's rows as stored.

        Returns
        -------
        Step
        """
        if self.hexapod is not None and self._hooked:
            self.applied_command()
        return self.step(readings, truth=None)

    def state(self) -> dict[str, Any]:
        """Everything needed to resume, JSON-serialisable, under :data:`STATE_KEY`.

        Returns
        -------
        dict
            ``{"pipeline": "<JSON text>"}`` (one string, so that the monitor's
            per-batch serialisation does not walk it; :meth:`from_config` takes
            the string or the decoded dict): the processors' states (PSD tracker, FBG
            strain and platform streams, the open FBG windows, the reference
            wavelengths, the strut command, the encoder stream's references and
            the fitted correction), the pending frames, the statuses and the
            comparisons with the truth.
        """
        st: dict[str, Any] = {
            "version": STATE_VERSION,
            "t_data": self._t_data if np.isfinite(self._t_data) else None,
            "status": dict(self._status),
            "last": self._last,
            "stats": {k: v.doc() for k, v in self._stats.items()},
        }
        if self.layout is not None:
            b = self._spots_buf
            st["psd"] = {
                "processor": self._psd.state(),
                "buffer": None
                if b is None
                else {
                    "frame": b["frame"].tolist(),
                    "t_s": b["t_s"].tolist(),
                    "detector": [str(v) for v in b["detector"]],
                    "beam": ["" if v is None else str(v) for v in b["beam"]],
                    "u_mm": [None if not np.isfinite(v) else float(v) for v in b["u_mm"]],
                    "v_mm": [None if not np.isfinite(v) else float(v) for v in b["v_mm"]],
                },
                "pending": self._pending,
                "rejected": sorted(self._psd_rejected),
                "silent": self._psd_silent,
                "lost": sorted(self._psd_lost),
            }
        if self.platform_model is not None:
            st["fbg"] = {
                "strain": self._strain_json(),
                "platform": self._plat_state,
                "reference_nm": self._ref_override,
                "windows": {
                    str(k): {key: v.tolist() for key, v in w.items()} for k, w in self._win.items()
                },
                "win_done": self._win_done,
                "recent": list(self._fbg_recent),
                "stuck": sorted(self._stuck),
                "flags": sorted(self._strain_flags),
                "held": self._held_json(),
                "fed_t": self._fbg_fed_t,
            }
        if self.hexapod is not None:
            st["hexapod"] = {
                "commander": self.commander.state(),
                "in_force": self._in_force.tolist(),
                "force_hist": self._force_hist,
                "force_base": self._force_base.tolist(),
                "hooked": self._hooked,
                "readback": self._readback,
                "readback_bad": self._readback_bad,
                "readback_fault": self._readback_fault,
            }
        extra: dict[str, str] = {}
        if self.encoders is not None:
            self._enc_drain()  # the lane's objects at rest (the monitor defers when busy)
            if self._enc_restore is not None:  # never given back: as restarted without
                self.restore_inputs("encoders", None)
            n_buf, t_buf = self._enc_stream.buffered()
            if self._acc_dirty:  # tens of kB: only when a block changed them
                text = self._acc_text or json.dumps([a.state() for a in self._accs])
                extra[ENCODER_STATE_KEY] = self._acc_text = text
                self._acc_dirty = False
            st["encoders"] = {
                "buffer": {"n": n_buf, "t_s": t_buf},
                "pending": self._enc_pending,
                "stream": self._enc_stream.state(),
                "samples": self._enc_samples,
                "columns": self._enc_columns,
                "unwrap": self._unwrap,
                "el_bin": self._el_bin,
                "el_recent": list(self._el_recent),
                "direction": self._direction,
                "model": self._model,
                "model_note": self._model_note,
                "span": {str(k): v for k, v in self._span.items()},
            }
        return {STATE_KEY: json.dumps(st, default=_json_default, separators=(",", ":")), **extra}

    # ------------------------------------------------------------------ the step

    def step(
        self,
        readings: dict[str, dict[str, np.ndarray]],
        *,
        truth: dict[str, Any] | None = None,
        now_s: float | None = None,
    ) -> Step:
        """Process one batch.

        Parameters
        ----------
        readings : dict of stream -> dict of column -> ndarray
            ``spots``, ``wavelengths``, ``temperatures``, ``encoders`` (the store's
            columns), each in time order.
        truth : dict, optional
            The twin's truth (``poses``, ``elevation``, ``faults``).
        now_s : float, optional
            Wall time of the batch (s); unused by the chains, which run on data time.

        Returns
        -------
        Step
            ``outputs`` per output stream, ``events`` and the ``snapshot``.
        """
        import time as _time

        c0 = _time.process_time()
        out: dict[str, list[dict[str, Any]]] = {k: [] for k in OUTPUT_STREAMS}
        events: list[tuple[float, str, str, Any]] = []
        for cols in readings.values():
            t = cols.get("t_s")
            if t is not None and len(t):
                self._t_data = max(self._t_data, float(np.nanmax(t)))
        if truth:
            from .twin_source import fault_events

            self._take_truth(truth)
            self._truth_rows(truth, out)
            events += fault_events(truth)
        if self.hexapod is not None:  # first: the readings were taken with these lengths
            self._step_actuators(readings.get("actuators"), events)
        elif readings.get("actuators") is not None and not self._actuators_said:
            self._actuators_said = True
            log.warning("actuators: readback rows ignored (the configuration has no [hexapod])")
            events.append(
                (self._t_data, "input-ignored", "hexapod",
                 {"stream": "actuators", "why": "the configuration has no [hexapod]"})
            )  # fmt: skip
        if self.encoders is not None:
            self._step_encoders(readings.get("encoders"), out, events)
        if self.platform_model is not None:
            temps = readings.get("temperatures")
            if temps is not None and len(temps.get("t_s", ())):
                self._strain.add_temperatures(temps["t_s"], temps["sensor"], temps["temperature_c"])
            self._step_fbg(readings.get("wavelengths"), out, events)
        if self.layout is not None:
            self._step_psd(readings.get("spots"), out, events)
        self._step_subreflector(out, events)
        self._chain_statuses(events)
        outputs = {k: _columns(k, rows) for k, rows in out.items() if rows}
        snap = self._snapshot()
        self.step_cpu_s += _time.process_time() - c0
        return Step(outputs=outputs, events=events, snapshot=snap)

    # ------------------------------------------------------------------ truth

    def _take_truth(self, truth: dict[str, Any]) -> None:
        poses, el = truth.get("poses"), truth.get("elevation")
        if poses is not None and len(poses["t_s"]):
            tt = np.asarray(poses["t_s"], dtype=float)
            self._truth.append((tt, poses, el))
            self._truth_t0.append(float(tt[0]))
        while self._truth and self._truth[0][0][-1] < self._t_data - 5.0:
            self._truth.popleft()
            self._truth_t0.pop(0)

    def _truth_rows(self, truth: dict[str, Any], out) -> None:
        """The twin's truth stored at ``TRUTH_RATE_HZ`` (``twin_truth``), for plots over it."""
        poses, el = truth.get("poses"), truth.get("elevation")
        if poses is None or not len(poses["t_s"]):
            return
        t = np.asarray(poses["t_s"], dtype=float)
        k = t * TRUTH_RATE_HZ
        pick = np.flatnonzero(np.abs(k - np.round(k)) < 1e-3)
        sub = np.asarray(poses["subreflector_displacement"], dtype=float)
        plat = np.asarray(poses["platform_displacement"], dtype=float)
        for i in pick.tolist():
            row: dict[str, Any] = {"t_s": float(t[i]), "source": "twin"}
            row.update(
                {f"subreflector_{n}": float(v) for n, v in zip(POSE_FIELDS, sub[i], strict=True)}
            )
            row.update(
                {f"platform_{n}": float(v) for n, v in zip(POSE_FIELDS, plat[i], strict=True)}
            )
            if el is not None:
                row["elevation_deg"] = float(el["elevation_deg"][i])
                b = el.get("bearing_deg")
                row["bearing_deg"] = math.nan if b is None else float(b[i])
            out["twin_truth"].append(row)

    def _truth_at(self, t_s: float) -> tuple[dict[str, Any], dict[str, Any] | None, int] | None:
        # the first drain (in time order) whose grid holds t_s within 6 ms: one of the
        # last two starting before t_s + 6 ms (drains are consecutive, the grid 10 ms)
        import bisect

        k = bisect.bisect_right(self._truth_t0, t_s + 0.006)
        for j in range(max(k - 3, 0), k):
            tt, poses, el = self._truth[j]
            if tt[0] - 0.006 <= t_s <= tt[-1] + 0.006:
                i = int(np.argmin(np.abs(tt - t_s)))
                if abs(tt[i] - t_s) <= 0.006:
                    return poses, el, i
        return None

    def _compare(self, name: str, t_s: float, est: Any, sigma: Any, key: str) -> None:
        got = self._truth_at(t_s)
        if got is None:
            return
        poses, el, i = got
        src = poses if key in poses else el
        if src is None or key not in src:
            return
        tv = np.asarray(src[key])[i]
        err = np.asarray(est, dtype=float) - tv
        st = self._stats.get(name)
        if st is None:
            st = self._stats[name] = _Stats(np.size(err))
        st.add(np.atleast_1d(err), np.atleast_1d(np.asarray(sigma, dtype=float)))
        self._truth_last[name] = np.atleast_1d(tv).tolist()

    # ------------------------------------------------------------------ encoders

    def _feed_correction(self, el: np.ndarray, errors: dict[str, np.ndarray], seg: np.ndarray):
        self._enc_committed = True
        self._acc_dirty = True
        self._acc_text = None
        e = errors.get("bearing")
        if e is None:
            return
        for acc in self._accs:
            acc.add(el, e, seg)
        for sgn in (1, -1):
            m = (seg == sgn) & np.isfinite(el) & np.isfinite(e)
            if m.any():
                lo, hi = self._span.get(sgn, [math.inf, -math.inf])
                self._span[sgn] = [min(lo, float(el[m].min())), max(hi, float(el[m].max()))]

    def _step_encoders(self, cols, out, events) -> None:
        es = self.encoders
        self._enc_restore = None  # not given back before the first batch: continue without
        if cols is None or not len(cols.get("t_s", ())):
            return
        t = np.asarray(cols["t_s"], dtype=float)
        chans = [c for c in "abcd" if f"{c}_counts" in cols]
        # the elevation from the scale D, else the shaft C (unwrapped across batches)
        use = "d" if "d" in chans else ("c" if "c" in chans else None)
        st = "ok" if use == "d" else ("degraded" if use == "c" else "fault")
        if use is not None:
            ch = getattr(es, use)
            raw = np.asarray(cols[f"{use}_counts"], dtype=np.int64)
            el = self._elevation(use, ch, raw)
        # the error analysis: blocks of the stream (a batch without a channel is skipped)
        names = sorted(f"{c}_counts" for c in chans)
        if self._enc_columns is None:
            self._enc_columns = names
        if names == sorted(self._enc_columns):
            chunk = {"t_s": t, **{n: np.asarray(cols[n]) for n in names}}
            self._enc_submit(chunk)
            self._enc_samples += t.size
        else:
            missing = sorted(set(self._enc_columns) - set(names))
            self._last["encoders_lost"] = {"t_s": float(t[-1]), "channels": missing}
            st = "degraded" if st == "ok" else st
        # the block analyses whose results take effect by this batch's last sample
        self._enc_collect(float(t[-1]) - self.encoder_apply_delay_s)
        if use is not None:
            self._enc_elevation(t, el, st, out, events)
        self._enc_status = st

    # the encoder lane: EncoderStream.process, the correction accumulators and the refit
    # run in a thread of their own (their objects touched by it alone while it runs);
    # the batch thread applies what they give at data times

    def _enc_submit(self, chunk: dict[str, np.ndarray]) -> None:
        if not self.encoder_lane:
            upd = self._enc_work(chunk)
            if upd is not None:
                self._enc_pending.append(upd)
            return
        if self._enc_pool is None:
            from concurrent.futures import ThreadPoolExecutor

            self._enc_pool = ThreadPoolExecutor(1, thread_name_prefix="antmet-encoders")
        self._enc_jobs.append(
            (float(chunk["t_s"][0]), self._enc_pool.submit(self._enc_work, chunk))
        )

    def _enc_collect(self, need_t: float) -> None:
        """Results of the lane in order: every chunk starting at or before ``need_t``
        waited for (a block's result applies at its last sample's time + the delay; that
        sample is in the chunk that completed the block), the later ones taken if done."""
        jobs = self._enc_jobs
        while jobs and (jobs[0][0] <= need_t or jobs[0][1].done()):
            upd = jobs.popleft()[1].result()  # the lane's exceptions raise here
            if upd is not None:
                self._enc_pending.append(upd)

    def _enc_drain(self) -> None:
        self._enc_collect(math.inf)

    def busy(self) -> bool:
        """True while the encoder lane is analysing: a checkpoint now would wait for it.

        Returns
        -------
        bool
        """
        return any(not f.done() for _, f in self._enc_jobs)

    def _enc_work(self, chunk: dict[str, np.ndarray]) -> dict[str, Any] | None:
        """In the lane: one chunk into the encoder stream; what a committed block gave."""
        t_last = float(chunk["t_s"][-1])
        self._enc_committed = False
        try:
            batch = self._enc_stream.process(chunk)
        except InputError as exc:
            ev = [t_last, "fault-detected", "encoders", {"error": str(exc)}]
            return {"t_apply": t_last + self.encoder_apply_delay_s, "events": [ev]}
        if not (batch.issues or self._enc_committed):
            return None
        # the data time of the block's last sample: the chunking does not move it
        t_ready = float(self._enc_stream.block_end_s or t_last)
        upd: dict[str, Any] = {
            "t_apply": t_ready + self.encoder_apply_delay_s,
            "events": [  # the analysis' findings (delays, jumps, ...)
                [t_ready, "encoder-issue", "encoders", iss.as_dict()] for iss in batch.issues
            ],
        }
        if self._enc_committed:
            model, note = self._refit()
            # the accumulators' JSON for the next checkpoint, made here (the open run's
            # samples: up to 2.7 MB to compress), not in a batch; after the refit, which
            # closes their open run (CorrectionAccumulator.result)
            self._acc_text = json.dumps([a.state() for a in self._accs])
            upd["note"] = note
            if model is not None:
                upd["model"] = model
        return upd

    def _enc_apply(self, until_t: float, events) -> None:
        """The lane's results due at or before ``until_t`` (data time) take effect."""
        while self._enc_pending and self._enc_pending[0]["t_apply"] <= until_t:
            upd = self._enc_pending.pop(0)
            if "model" in upd:
                self._model = upd["model"]
            if "note" in upd:
                self._model_note = upd["note"]
            events += [tuple(e) for e in upd["events"]]

    def _elevation(self, name: str, ch: Any, raw: np.ndarray) -> np.ndarray:
        from ..encoders.analysis import unwrap_counts

        prev = self._unwrap.get(name)
        if ch.counter_bits is None:
            u = raw.astype(np.int64)
        elif prev is None:
            u = unwrap_counts(raw, ch.counter_bits, ch.zero_offset_counts)
        else:
            full = np.int64(1) << np.int64(ch.counter_bits)
            half = full >> np.int64(1)
            d = np.diff(np.concatenate([[prev[0]], raw]))
            d = np.mod(d + half, full) - half
            u = prev[1] + np.cumsum(d)
        self._unwrap[name] = [int(raw[-1]), int(u[-1])]
        return ch.sign * (u - ch.zero_offset_counts).astype(float) * 360.0 / ch.counts_per_rev

    def _enc_elevation(self, t: np.ndarray, el: np.ndarray, st: str, out, events) -> None:
        bins = _window_index(t, 0.1)
        new = np.flatnonzero(bins != np.concatenate([[self._el_bin], bins[:-1]]))
        for i in new.tolist():
            ti, ei = float(t[i]), float(el[i])
            if self._enc_pending:  # a block's result in force from its data time on
                self._enc_apply(ti, events)
            if self._el_recent:
                dv = ei - self._el_recent[-1][1]
                if abs(dv) > 1e-5:  # 0.1 s at 0.5 deg/s is 0.05 deg; at rest: noise
                    self._direction = 1 if dv > 0 else -1
            self._el_recent.append([ti, ei])
            corr, sig, cst = self._correction(ei)
            row = {
                "t_s": ti,
                "elevation_deg": ei,
                "correction_deg": corr,
                "sigma_deg": sig,
                "status": cst if st != "fault" else "fault",
                "direction": self._direction,
                "source": "encoders",
            }
            out["elevation"].append(row)
            self._last["elevation"] = row | {"elevation_status": st}
            self._compare("elevation_deg", ti, ei, math.nan, "elevation_deg")
            if np.isfinite(corr):
                self._compare("correction_deg", ti, corr, sig, "bearing_deg")
        self._el_bin = int(bins[-1])

    def _correction(self, el: float) -> tuple[float, float, str]:
        m = self._model
        if m is None or self._direction == 0:
            return math.nan, math.nan, "no-data"
        up = self._direction > 0
        key = "up" if up else "down"
        c = np.asarray(m["coefficients_deg"][key], dtype=float)
        k = int(m["harmonics"])
        x = math.radians(el)
        a = [1.0]
        for j in range(1, k + 1):
            a += [math.cos(j * x), math.sin(j * x)]
        lo, hi = m["range_deg"]
        st = "ok" if lo - 1.0 <= el <= hi + 1.0 else "degraded"  # outside the fitted arc
        # the model is of the referenced error: its reference added, the raw D - C
        corr = float(np.dot(a, c)) + float(m.get("reference_deg", 0.0))
        return corr, float(m["sigma_deg"][key]), st

    def _refit(self) -> tuple[dict[str, Any] | None, str]:
        """In the lane: the correction fitted to the blocks so far (None: not yet), its note."""
        span = {s: (v[1] - v[0]) for s, v in self._span.items()}
        need = self.correction_min_span_deg
        if min(span.get(1, 0.0), span.get(-1, 0.0)) < need:
            return None, (
                f"not enough coverage yet: up {span.get(1, 0.0):.1f} deg, down "
                f"{span.get(-1, 0.0):.1f} deg of the {need:.1f} deg needed per direction"
            )
        ref = (self._enc_stream.state().get("reference_deg") or {}).get("bearing", 0.0)
        cm, why = None, ""
        for acc in self._accs:  # the most harmonics the arc supports, up to correction_harmonics
            try:
                cm = acc.result(reference_deg=ref)
                break
            except InputError as exc:
                why = why or str(exc)
        if cm is None:
            return None, f"fit refused: {why}"
        r = cm.residual_rms_deg
        lo = max(self._span[1][0], self._span[-1][0])
        hi = min(self._span[1][1], self._span[-1][1])
        model = {
            "harmonics": cm.harmonics,
            "coefficients_deg": {k: list(v) for k, v in cm.coefficients_deg.items()},
            "sigma_deg": {"up": r["harmonic_up"], "down": r["harmonic_down"]},
            "range_deg": [lo, hi],
            "reference_deg": float(ref),
        }
        return model, f"fitted ({cm.harmonics} harmonics)"

    def _pitch_at(self, t_s: float) -> tuple[float, str]:
        if self._el_recent:
            tt = [r[0] for r in self._el_recent]
            if tt[0] - 0.2 <= t_s <= tt[-1] + 0.2:
                return 90.0 - float(np.interp(t_s, tt, [r[1] for r in self._el_recent])), (
                    "encoders"
                )
        return 90.0 - self.static_elevation_deg, "static"

    # ------------------------------------------------------------------ FBG

    def _noise(self, n: int) -> Any:
        from ..fbg import propagate_noise

        n = max(int(n), 1)
        if n not in self._noise_cache:
            s = self.sensors
            self._noise_cache[n] = propagate_noise(
                s,
                self.platform_model,
                wavelength_noise_pm=s.wavelength_noise_pm / math.sqrt(n),
                temperature_noise_k=s.temperature_noise_k / math.sqrt(n),
            )
        return self._noise_cache[n]

    def _step_fbg(self, cols, out, events) -> None:
        from ..fbg.stream import name_codes

        if cols is None or not len(cols.get("t_s", ())):
            self._close_windows(out, events, final_t=None)
            return
        t = np.asarray(cols["t_s"], dtype=float)
        sensor = np.asarray(cols["sensor"], dtype=object)
        lam = np.asarray(cols["wavelength_nm"], dtype=float)
        g = len(self._gratings)
        code = name_codes(sensor, self._gidx, self._gidx_memo)
        keep = code >= 0
        w = self.fbg_window_s
        # raw wavelength extremes per window and grating (the stuck test)
        order, groups = _window_groups(_window_index(t[keep], w))
        ck, xk = code[keep][order], lam[keep][order]
        for k, sl in groups:
            acc = self._window(k, g)
            c = ck[sl]
            x = xk[sl]
            fin = np.isfinite(x)
            np.fmin.at(acc["lo"], c[fin], x[fin])
            np.fmax.at(acc["hi"], c[fin], x[fin])
            acc["lam"] += np.bincount(c[fin], x[fin], minlength=g)
            acc["nlam"] += np.bincount(c[fin], minlength=g)
        # fed every fbg_chunk_s of data, half a chunk after the PSD frames' boundaries
        # (fbg_phase_s), so that its flush and window solves fall in another batch than
        # the PSD solve: the load of a batch is spread, the rows the same
        self._fbg_buf.append((t[keep], sensor[keep], lam[keep]))
        fed = False
        if keep.any():
            newest = float(t[keep][-1])
            c, ph = self.fbg_chunk_s, self.fbg_phase_s
            if c <= 0 or math.floor((newest - ph) / c) != math.floor((self._fbg_fed_t - ph) / c):
                # the windows an earlier feed made ready (none dropped as stale here: the
                # strains of this step's data are still to come)
                self._close_windows(out, events, final_t=None)
                self._flush_fbg()
                self._fbg_fed_t = newest
                fed = True
        # the windows this feed made ready are solved by the next step when this one is a
        # live batch (less data than a feed): the feed's pass (~3 ms) and the solves,
        # fusion and strut command (~4 ms) then fall in two batches, not one (a batch's
        # latency). A longer step (a replay's chunk) solves them now. The values are the
        # same either way: a window is solved from its own final strains
        if not fed or float(t[-1]) - float(t[0]) >= self.fbg_chunk_s:
            self._close_windows(out, events, final_t=float(t[-1]))

    def _flush_fbg(self) -> None:
        if not self._fbg_buf:
            return
        parts, self._fbg_buf = self._fbg_buf, []
        t = np.concatenate([p[0] for p in parts])
        sensor = np.concatenate([p[1] for p in parts])
        lam = np.concatenate([p[2] for p in parts])
        # thermometers compensate by interpolation, never extrapolation: hold the
        # wavelengths newer than the last reading of every thermometer needed
        until = self._strain.thermometers_until_s
        if until < np.inf:
            later = t > until
            if later.any():
                self._fbg_buf = [(t[later], sensor[later], lam[later])]
                t, sensor, lam = t[~later], sensor[~later], lam[~later]
            if t.size == 0:
                return
        self._strain_cache = None
        res = self._strain.process(t, sensor, lam)
        self._add_strains(res)

    def _window(self, k: int, g: int) -> dict[str, np.ndarray]:
        acc = self._win.get(k)
        if acc is None:
            acc = {
                "lo": np.full(g, np.inf),
                "hi": np.full(g, -np.inf),
                "lam": np.zeros(g),
                "nlam": np.zeros(g),
                "sum": np.zeros(g),
                "n": np.zeros(g),
                "dt": np.zeros(g),
                "bad": np.zeros(g),
                "t_max": np.full(1, -np.inf),
            }
            self._win[k] = acc
        return acc

    def _add_strains(self, res: Any) -> None:
        from ..fbg.stream import name_codes

        if res is None or len(res.t_s) == 0:
            return
        g = len(self._gratings)
        w = self.fbg_window_s
        code = name_codes(np.asarray(res.sensor, dtype=object), self._gidx, self._gidx_memo_res)
        st = np.asarray(res.status, dtype=object)
        usable = (st == "ok") | (st == "step")
        order, groups = _window_groups(_window_index(np.asarray(res.t_s), w))
        strain = np.asarray(res.strain, dtype=float)[order]
        dt_k = np.asarray(res.delta_t_k, dtype=float)[order]
        t_o = np.asarray(res.t_s, dtype=float)[order]
        code_o, usable_o = code[order], usable[order]
        good_o = usable_o & np.isfinite(strain)
        dt_o = np.where(np.isfinite(dt_k), dt_k, 0.0)
        for k, sl in groups:
            if k <= self._win_done:
                continue
            acc = self._window(k, g)
            c, u = code_o[sl], good_o[sl]
            acc["sum"] += np.bincount(c[u], strain[sl][u], minlength=g)
            acc["dt"] += np.bincount(c[u], dt_o[sl][u], minlength=g)
            acc["n"] += np.bincount(c[u], minlength=g)
            acc["bad"] += np.bincount(c[~usable_o[sl]], minlength=g)
            acc["t_max"][0] = max(acc["t_max"][0], float(np.max(t_o[sl])))
        bad = sorted({str(s) for s in res.sensor[~usable].tolist()})
        self._last["fbg_bad_rows"] = {s: str(st[res.sensor == s][0]) for s in bad}

    def _close_windows(self, out, events, final_t: float | None) -> None:
        """Solve the windows whose strains are all final: a later window has final rows."""
        if not self._win:
            return
        w = self.fbg_window_s
        newest = max(float(a["t_max"][0]) for a in self._win.values())
        if final_t is not None:  # bounded: a window whose strains never came is dropped;
            # not one that a later window's final rows close now (a batch of more than
            # 5 s of data, a replay's chunk of a few gratings, had dropped its first
            # windows unsolved)
            stale = [
                k for k in self._win
                if (k + 1) * w < final_t - 5.0 and (k + 2) * w > newest + 1e-9
            ]  # fmt: skip
            for k in stale:
                acc = self._win.pop(k)
                self._win_done = max(self._win_done, k)
                # said, never silent: a gap in the platform poses has a reason in the events
                events.append(
                    ((k + 0.5) * w, "fbg-window-dropped", "fbg",
                     {"wavelengths": int(acc["nlam"].sum()), "strains": int(acc["n"].sum()),
                      "why": "its strains did not come within 5 s of data"})
                )  # fmt: skip
        if not self._win:
            return
        ready = sorted(k for k in self._win if (k + 2) * w <= newest + 1e-9)
        if not ready:
            return
        frames_t, eps, dts, counts, info = [], [], [], [], []
        for k in ready:
            acc = self._win.pop(k)
            self._win_done = max(self._win_done, k)
            n = acc["n"]
            if not (n > 0).any():
                continue
            with np.errstate(invalid="ignore", divide="ignore"):
                mean = np.where(n > 0, acc["sum"] / n, np.nan)
                dtm = np.where(n > 0, acc["dt"] / n, np.nan)
                lam_mean = np.where(acc["nlam"] > 0, acc["lam"] / acc["nlam"], np.nan)
            ptp = acc["hi"] - acc["lo"]
            scatter = np.nanmedian(np.where(np.isfinite(ptp), ptp, np.nan))
            stuck = (acc["nlam"] >= 10) & (ptp == 0.0) & (scatter > 0)
            names_stuck = {self._gratings[i] for i in np.flatnonzero(stuck)}
            t_c = (k + 0.5) * w
            for s in sorted(names_stuck - self._stuck):
                events.append((t_c, "fault-detected", "fbg", {"sensor": s, "kind": "stuck"}))
            for s in sorted(self._stuck - names_stuck):
                events.append((t_c, "fault-gone", "fbg", {"sensor": s, "kind": "stuck"}))
            self._stuck = names_stuck
            self._strain_rows(out, t_c, mean, n, stuck)
            e = mean[self._scol].copy()
            d = dtm[self._scol].copy()
            e[stuck[self._scol]] = np.nan
            frames_t.append(t_c)
            eps.append(e)
            dts.append(np.where(np.isfinite(e), d, np.nan))
            counts.append(int(np.median(n[self._scol][n[self._scol] > 0])) if (n > 0).any() else 0)
            info.append(names_stuck)
            self._last["fbg_window_mean_nm"] = {
                self._gratings[i]: float(lam_mean[i]) for i in np.flatnonzero(np.isfinite(lam_mean))
            }
        if not frames_t:
            return
        self._solve_platform(
            np.asarray(frames_t), np.asarray(eps), np.asarray(dts), counts, info, out
        )

    def _strain_rows(self, out, t_c: float, mean, n, stuck) -> None:
        """One ``strain_windows`` row per grating: the window's mean strain (the dashboard's
        strains per leg), NaN and ``stuck`` where the stuck test left it out."""
        for i, name in enumerate(self._gratings):
            if not self._grating_leg[i]:
                continue  # a thermometer grating: its reading compensates, it is not a strain
            status = "stuck" if stuck[i] else ("ok" if n[i] > 0 else "no-data")
            out["strain_windows"].append(
                {
                    "t_s": t_c,
                    "sensor": name,
                    "leg": self._grating_leg[i],
                    "strain": float(mean[i]) if status == "ok" else math.nan,
                    "samples": int(n[i]),
                    "status": status,
                    "source": "fbg",
                }
            )

    def _solve_platform(self, t, eps, dts, counts, info, out) -> None:
        from ..fbg import PlatformStream

        pitch = [self._pitch_at(float(x)) for x in t]
        # one solve per run of equal averaging count (its noise model), in time order
        cnt = np.asarray(counts)
        cuts = [0, *(np.flatnonzero(np.diff(cnt) != 0) + 1).tolist(), cnt.size]
        for a, b in itertools.pairwise(cuts):
            sel = np.arange(a, b)
            n = int(cnt[a])
            tt, pp = t[sel], np.asarray([pitch[i][0] for i in sel])
            ee, dd = eps[sel], dts[sel]
            ps = PlatformStream(
                self.platform_model,
                noise=self._noise(n),
                elevation_t_s=tt,
                elevation_deg=pp,
                state=self._plat_state,
                **self._fbg_kw,
            )
            res = ps.process_frames(tt, ee, dd)
            self._plat_state = ps.state()
            if res is None:
                continue
            for j, i in enumerate(sel.tolist()):
                x = np.asarray(res.platform_displacement[j], dtype=float)
                cov = np.asarray(res.platform_displacement_covariance[j], dtype=float)
                sig = np.sqrt(np.clip(np.diag(cov), 0, None))
                status = str(res.status[j])
                excl = set(info[i]) | {
                    str(s) for s in np.asarray(res.excluded_sensor[j]).tolist() if s
                }
                if status == "ok" and (excl or self._last.get("fbg_bad_rows")):
                    status = "degraded"
                row = {
                    "t_s": float(t[i]),
                    **dict(zip(POSE_FIELDS, x.tolist(), strict=True)),
                    **dict(zip(_SIGMA, sig.tolist(), strict=True)),
                    "status": status,
                    "samples": int(n),
                    "pitch_deg": float(pitch[i][0]),
                    "pitch_from": pitch[i][1],
                    "excluded": ";".join(sorted(excl)),
                    "source": "fbg",
                }
                out["platform_poses"].append(row)
                self._last["platform"] = {
                    "pose": _lst(x),
                    "sigma": _lst(sig),
                    "status": status,
                    "t_s": float(t[i]),
                    "pitch_from": pitch[i][1],
                    "excluded": sorted(excl),
                }
                good = status in ("ok", "degraded") and np.isfinite(x).all()
                self._fbg_recent.append(
                    {
                        "t_s": float(t[i]),
                        "pose": _lst(x) if good else None,
                        "cov": cov.tolist() if good and np.isfinite(cov).all() else None,
                        "status": status,
                    }
                )
                if good:
                    self._compare("platform", float(t[i]), x, sig, "platform_displacement")

    # ------------------------------------------------------------------ PSD

    def _step_psd(self, cols, out, events) -> None:
        from ..psd import SpotFrames

        names = ("frame", "t_s", "detector", "beam", "u_mm", "v_mm")
        if cols is not None and len(cols.get("t_s", ())):
            new = {k: np.asarray(cols[k]) for k in names}
            b = self._spots_buf
            self._spots_buf = (
                new if b is None else {k: np.concatenate([b[k], new[k]]) for k in names}
            )
        b = self._spots_buf
        if b is None or not len(b["frame"]):
            return
        top = int(b["frame"].max())
        t_top = float(b["t_s"][b["frame"] == top].min())
        done = b["frame"] < top
        if self._t_data >= t_top + self.psd_frame_timeout_s - 1e-9:
            done |= b["frame"] == top
        if not done.any():
            return
        cols = {k: v[done] for k, v in b.items()}
        self._spots_buf = {k: v[~done] for k, v in b.items()} if (~done).any() else None
        order = np.lexsort((cols["t_s"], cols["frame"]))
        cols = {k: v[order] for k, v in cols.items()}
        cols["beam"] = np.asarray(["" if v is None else str(v) for v in cols["beam"]], dtype=object)
        self._psd_detectors(cols, events)
        frames = SpotFrames.from_columns(self.layout, cols, source="spots")
        res = self._psd.process(frames)
        for i in range(len(res)):
            body = np.asarray(res.body2antenna[i], dtype=float)
            cov_b = np.asarray(res.covariance_mm_deg[i], dtype=float)
            status = str(res.status[i])
            x = (
                pose_difference(self._body0, body)
                if np.isfinite(body).all()
                else np.full(6, np.nan)
            )
            cov = self._j_psd @ cov_b @ self._j_psd.T
            sig = np.sqrt(np.clip(np.diag(cov), 0, None))
            rej = str(res.rejected[i]) if res.rejected is not None else ""
            t_i = float(res.t_s[i])
            row = {
                "frame": int(res.frame[i]),
                "t_s": t_i,
                **dict(zip(POSE_FIELDS, np.asarray(x).tolist(), strict=True)),
                **dict(zip(_SIGMA, sig.tolist(), strict=True)),
                "status": status,
                "chi2": _f(res.chi2[i]),
                "dof": int(res.dof[i]) if res.dof is not None else 0,
                "p_value": _f(res.p_value[i]) if res.p_value is not None else math.nan,
                "rejected": rej,
                "source": "psd",
            }
            out["psd_poses"].append(row)
            good = status in _PSD_GOOD and np.isfinite(x).all()
            rset = {r for r in rej.split(";") if r}
            for r in sorted(rset - self._psd_rejected):
                events.append((t_i, "fault-detected", "psd", {"spot": r, "kind": "rejected"}))
            for r in sorted(self._psd_rejected - rset):  # used again in this frame
                events.append((t_i, "fault-gone", "psd", {"spot": r, "kind": "rejected"}))
            self._psd_rejected = rset
            self._last["psd"] = {
                "pose": _lst(x),
                "sigma": _lst(sig),
                "status": status
                if not ((rej or self._psd_lost) and status == "ok")
                else "degraded",
                "t_s": t_i,
                "chi2": row["chi2"],
                "p_value": row["p_value"],
            }
            self._pending.append(
                {
                    "t_s": t_i,
                    "pose": _lst(x) if good else None,
                    "cov": cov.tolist() if good else None,
                    "status": status,
                    "rejected": rej,
                }
            )
            if good:
                self._compare("psd", t_i, x, sig, "subreflector_displacement")

    def _psd_detectors(self, cols: dict[str, np.ndarray], events) -> None:
        """A detector that gave no finite spot for ``PSD_LOST_FRAMES`` frames in a row is
        reported lost (``fault-detected``, kind ``lost``) and the chain degraded while it
        is: the pose is still solved from the others, with their larger sigma, but an
        engineer must know a detector is dark. One spot again: ``fault-gone``."""
        fin = np.isfinite(np.asarray(cols["u_mm"], float)) & np.isfinite(
            np.asarray(cols["v_mm"], float)
        )
        det = np.asarray(cols["detector"], dtype=object)
        frame = np.asarray(cols["frame"])
        for f in np.unique(frame).tolist():
            m = frame == f
            t_f = float(np.min(np.asarray(cols["t_s"])[m]))
            seen = set(det[m & fin].tolist())
            for d in self.layout.detector_names:
                if d in seen:
                    self._psd_silent.pop(d, None)
                    if d in self._psd_lost:
                        self._psd_lost.discard(d)
                        events.append((t_f, "fault-gone", "psd", {"sensor": d, "kind": "lost"}))
                    continue
                n = self._psd_silent[d] = self._psd_silent.get(d, 0) + 1
                if n == PSD_LOST_FRAMES and d not in self._psd_lost:
                    self._psd_lost.add(d)
                    events.append(
                        (t_f, "fault-detected", "psd",
                         {"sensor": d, "kind": "lost", "frames": n})
                    )  # fmt: skip

    # ------------------------------------------------------------------ fusion, hexapod

    def _fbg_subreflector(
        self, p: np.ndarray, cov: np.ndarray, t_s: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """The FBG estimate of the subreflector's displacement: platform motion composed
        with the command in force at ``t_s`` (its covariance by the Jacobian there)."""
        s2f = self._in_force_at(t_s) if self.hexapod is not None else np.zeros(6)
        if self._a2s0 is None:  # invert(subreflector2antenna nominal), once
            self._a2s0 = invert(self._s2a0 if self.hexapod is not None else self._f2a0)
        a2s0 = self._a2s0

        def fun(q: np.ndarray) -> np.ndarray:  # = pose_difference(s2a0, ...)
            return compose(a2s0, compose(compose(q, self._f2a0), s2f))

        if self._fbg_jac_for is None or not np.array_equal(self._fbg_jac_for, s2f):
            # the value at p and the Jacobian at 0 in one call
            x, self._fbg_jac = _value_and_jacobian(fun, np.zeros(6), value_at=p)
            self._fbg_jac_for = s2f.copy()
        else:
            x = fun(p[None])[0]
        return x, self._fbg_jac @ cov @ self._fbg_jac.T

    def _nearest_fbg(self, t_s: float) -> tuple[dict[str, Any] | None, float]:
        best, dt = None, math.nan
        for r in self._fbg_recent:
            d = r["t_s"] - t_s
            if best is None or abs(d) < abs(dt):
                best, dt = r, d
        if best is None or abs(dt) > self.fusion_max_dt_s + 1e-9:
            return None, math.nan
        return best, dt

    def _step_subreflector(self, out, events) -> None:
        have_fbg = self.platform_model is not None
        if self.layout is None:
            # FBG only: the subreflector from the platform at every FBG window
            for r in out["platform_poses"]:
                self._emit_subreflector(r["t_s"], None, self._recent_at(r["t_s"]), 0.0, out)
            self._prune_fbg_recent()
            return
        fbg_t = self._fbg_recent[-1]["t_s"] if (have_fbg and self._fbg_recent) else -math.inf
        keep = []
        for p in self._pending:
            t = p["t_s"]
            wait = have_fbg and fbg_t < t + self.fusion_max_dt_s - 1e-9
            if wait and self._t_data - t < self.fusion_wait_s:
                keep.append(p)
                continue
            f, dt = self._nearest_fbg(t) if have_fbg else (None, math.nan)
            self._emit_subreflector(t, p, f, dt, out)
        self._pending = keep
        self._prune_fbg_recent()

    def _prune_fbg_recent(self, keep_last: int = 16) -> None:
        """Drop the FBG windows no frame can be fused with any more: older than the
        oldest frame still waiting, and than the data time less the longest wait, by
        more than ``fusion_max_dt_s`` (the newest ``keep_last`` are always kept)."""
        rec = getattr(self, "_fbg_recent", None)  # none without [fbg]
        if not rec or len(rec) <= keep_last:
            return
        floor = self._t_data - self.fusion_wait_s
        pending = getattr(self, "_pending", None)  # PSD frames (none without a layout)
        if pending:
            floor = min(floor, min(float(p["t_s"]) for p in pending))
        floor -= 2 * self.fusion_max_dt_s
        while len(rec) > keep_last and rec[0]["t_s"] < floor:
            rec.popleft()

    def _recent_at(self, t_s: float) -> dict[str, Any] | None:
        for r in reversed(self._fbg_recent):
            if r["t_s"] == t_s:
                return r
        return None

    def _emit_subreflector(self, t, p, f, dt, out) -> None:
        x1 = c1 = x2 = c2 = None
        if p is not None and p["pose"] is not None:
            x1, c1 = np.asarray(p["pose"]), np.asarray(p["cov"])
        if f is not None and f["pose"] is not None and f["cov"] is not None:
            x2, c2 = self._fbg_subreflector(np.asarray(f["pose"]), np.asarray(f["cov"]), t)
        fp = fuse_poses(x1, c1, x2, c2)
        src = {"ok": "fused", "inconsistent": "psd", "none": "none"}.get(fp.status)
        if fp.status == "single":
            src = "psd" if fp.used == ("1",) else "fbg"
        degraded_in = (p is not None and (p["status"] != "ok" or p.get("rejected"))) or (
            f is not None and f["status"] != "ok"
        )
        both = self.layout is not None and self.platform_model is not None
        if fp.status == "ok":
            status = "degraded" if degraded_in else "ok"
        elif fp.status == "single":
            status = "degraded" if (both or degraded_in) else "ok"
        elif fp.status == "inconsistent":
            status = "inconsistent"
        else:
            status = "no-data"
        sig = np.sqrt(np.clip(np.diag(fp.covariance), 0, None))
        row = {
            "t_s": float(t),
            **dict(zip(POSE_FIELDS, np.asarray(fp.pose).tolist(), strict=True)),
            **dict(zip(_SIGMA, sig.tolist(), strict=True)),
            "status": status,
            "fusion": fp.status,
            "estimate": src,
            "chi2": _f(fp.chi2),
            "dof": int(fp.dof),
            "p_value": _f(fp.p_value),
            "fbg_dt_s": _f(dt),
            "source": "fusion",
        }
        out["subreflector_poses"].append(row)
        self._last["subreflector"] = {
            "pose": _lst(fp.pose),
            "sigma": _lst(sig),
            "status": status,
            "t_s": float(t),
            "from": src,
            "fusion": fp.status,
        }
        if fp.status in ("ok", "single") and np.isfinite(fp.pose).all():
            self._compare("subreflector", float(t), fp.pose, sig, "subreflector_displacement")
        self._command(float(t), fp, src, status, f, out)

    def _command(self, t, fp, src, status, f, out) -> None:
        if self.hexapod is None:
            return
        from ..hexapod.kinematics import command_from_measured_subreflector, compensation_command

        target = cov = None
        trusted = fp.status in ("ok", "single") and np.isfinite(fp.pose).all()
        if trusted and src in ("fused", "psd"):
            in_force = self._in_force_at(t)

            def fun(x):
                s2a = compose(self._s2a0, x)
                cur = np.broadcast_to(in_force, s2a.shape)
                return command_from_measured_subreflector(self.hexapod, self._f2a0, s2a, cur)

            x = np.asarray(fp.pose, dtype=float)
            target, j = _value_and_jacobian(fun, x)
            cov = j @ fp.covariance @ j.T
        elif trusted and src == "fbg" and f is not None and f["pose"] is not None:

            def fun(q):
                return compensation_command(self.hexapod, self._f2a0, q)

            q = np.asarray(f["pose"], dtype=float)
            target, j = _value_and_jacobian(fun, q)
            cov = j @ np.asarray(f["cov"]) @ j.T
        step = self.commander.update(t, target, cov, ok=target is not None)
        cstat = {"hold": "degraded", "out-of-range": "fault"}.get(step.status, "ok")
        corr = np.asarray(step.correction_mm, dtype=float)
        row = {
            "t_s": t,
            **{f"l{i + 1}_mm": float(corr[i]) for i in range(6)},
            **{f"l{i + 1}_target_mm": _f(step.target_correction_mm[i]) for i in range(6)},
            **{f"l{i + 1}_sigma_mm": _f(step.sigma_mm[i]) for i in range(6)},
            "status": cstat,
            "command": step.status,
            "applied": int(self.commander.enabled),
            "estimate": src if target is not None else "none",
            "source": "hexapod",
        }
        out["struts"].append(row)
        self._last["struts"] = {
            "correction_mm": _lst(corr),
            "sigma_mm": _lst(step.sigma_mm),
            "target_mm": _lst(step.target_correction_mm),
            "status": cstat,
            "command": step.status,
            "applied": bool(self.commander.enabled),
            "t_s": t,
        }
        if not self._hooked and not self._readback:  # no twin asks, no readback: the
            # command sent is taken to be in force
            self._set_in_force(self.commander.pose if self.commander.enabled else self._s2f0)

    # ------------------------------------------------------------------ statuses, snapshot

    def _fresh(self, key: str) -> dict[str, Any] | None:
        v = self._last.get(key)
        if v is None:
            return None
        if self._t_data - float(v["t_s"]) > self.stale_after_s:
            return None
        return v

    def _chain_statuses(self, events) -> None:
        new: dict[str, str] = {}
        if self.layout is not None:
            p = self._fresh("psd")
            s = p["status"] if p else "no-data"
            new["psd"] = (
                "ok"
                if s == "ok"
                else "degraded"
                if s in ("ambiguous", "poor-fit", "degraded")
                else "no-data"
                if s == "no-data"
                else "fault"
            )
        if self.platform_model is not None:
            p = self._fresh("platform")
            s = p["status"] if p else "no-data"
            new["fbg"] = s if s in ("ok", "degraded", "no-data") else "fault"
        if self.hexapod is not None:
            p = self._fresh("struts")
            new["hexapod"] = p["status"] if p else "no-data"
            if self._readback_fault is not None and new["hexapod"] == "ok":
                new["hexapod"] = "degraded"  # the lengths in force are the last plausible
        if self.encoders is not None:
            p = self._fresh("elevation")
            if p is None:
                new["encoders"] = "no-data"
            else:
                lost = self._last.get("encoders_lost")
                s = p.get("elevation_status", "ok")
                if s == "ok" and lost and self._t_data - lost["t_s"] <= self.stale_after_s:
                    s = "degraded"
                new["encoders"] = s
        for k, v in new.items():
            old = self._status.get(k)
            if old != v:
                events.append((self._t_data, "status", k, {"from": old, "to": v}))
        self._status = new

    def _snapshot(self) -> dict[str, Any]:
        nan = math.nan

        def sec(key: str, fields: dict[str, Any]) -> dict[str, Any]:
            v = self._last.get(key)
            fresh = self._fresh(key)
            if v is None:
                return {**fields, "status": "no-data", "t_s": None}
            if fresh is None:  # never a stale number as current: NaN, the last time kept
                return {**fields, "status": "no-data", "t_s": v["t_s"]}
            return {k: fresh.get(k, d) for k, d in {**fields, "status": "", "t_s": None}.items()}

        snap: dict[str, Any] = {
            "chains": dict(self._status),
        }
        if self.layout is not None or self.platform_model is not None:
            snap["subreflector"] = sec(
                "subreflector", {"pose": _NAN6, "sigma": _NAN6, "from": "none", "fusion": "none"}
            )
        if self.layout is not None:
            snap["psd"] = sec("psd", {"pose": _NAN6, "sigma": _NAN6, "chi2": nan, "p_value": nan})
        if self.platform_model is not None:
            snap["platform"] = sec(
                "platform", {"pose": _NAN6, "sigma": _NAN6, "pitch_from": "", "excluded": []}
            )
        if self.hexapod is not None:
            s = sec(
                "struts",
                {"correction_mm": _NAN6, "sigma_mm": _NAN6, "target_mm": _NAN6, "command": ""},
            )
            s["applied"] = bool(self.commander.enabled)
            snap["struts"] = s
        if self.encoders is not None:
            e = sec(
                "elevation",
                # status: the correction's; elevation_status: the measured angle's (a new
                # user found the angle shown invalid for minutes while the arc was covered)
                {
                    "elevation_deg": nan,
                    "correction_deg": nan,
                    "sigma_deg": nan,
                    "elevation_status": "no-data",
                },
            )
            e["correction_note"] = self._model_note
            snap["elevation"] = e
        if self._truth:
            snap["truth"] = self._truth_snapshot(snap)
            snap["comparison"] = {k: v.summary() for k, v in self._stats.items()}
        return snap

    def _truth_snapshot(self, snap: dict[str, Any]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for key, tkey, skey in (
            ("subreflector", "subreflector_displacement", "subreflector"),
            ("psd", "subreflector_displacement", "psd"),
            ("platform", "platform_displacement", "platform"),
        ):
            t = (snap.get(skey) or {}).get("t_s")
            got = None if t is None else self._truth_at(float(t))
            if got is not None:
                out[key] = {"pose": _lst(got[0][tkey][got[2]]), "t_s": float(t)}
        t = (snap.get("elevation") or {}).get("t_s")
        got = None if t is None else self._truth_at(float(t))
        if got is not None and got[1] is not None:
            el, i = got[1], got[2]
            out["elevation"] = {
                "elevation_deg": _f(el["elevation_deg"][i]),
                "bearing_deg": _f(el["bearing_deg"][i]) if "bearing_deg" in el else math.nan,
                "t_s": float(t),
            }
        last = self._truth[-1][1]
        out["struts"] = {"correction_mm": _lst(last["strut_command_mm"][-1])}
        return out


def _json_default(x: Any) -> Any:
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.floating):
        return float(x)
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"not JSON-serialisable: {type(x).__name__}")


def _window_index(t_s: np.ndarray, width_s: float) -> np.ndarray:
    """``floor(t / width)`` with a tolerance of 1e-4 window: Unix times near 1.8e9 s
    carry 2e-7 s of rounding, so a sample on a boundary is not put in the window before."""
    return np.floor(np.asarray(t_s, dtype=float) / width_s + 1e-4).astype(np.int64)


def _window_groups(wi: np.ndarray) -> tuple[np.ndarray, list[tuple[int, slice]]]:
    """The rows in window order and ``(k, slice)`` per window ``k`` of that order.

    Stable, so each window's rows keep their own order: sums over ``x[order][sl]`` are
    those over ``x[wi == k]`` bit for bit, without a mask per window (18 windows of a
    1.8 s batch made 2 x 18 passes over its 65 000 rows). Rows in time order (the
    usual case) sort in one pass.
    """
    if wi.size == 0:
        return np.zeros(0, np.int64), []
    order = np.argsort(wi, kind="stable")
    ws = wi[order]
    cut = np.flatnonzero(ws[1:] != ws[:-1]) + 1
    lo = [0, *cut.tolist()]
    hi = [*cut.tolist(), int(ws.size)]
    return order, [(int(ws[a]), slice(a, b)) for a, b in zip(lo, hi, strict=True)]


def _columns(stream: str, rows: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    schema = OUTPUT_STREAMS[stream]
    cols: dict[str, np.ndarray] = {}
    for c in schema.columns:
        vals = [r.get(c.name) for r in rows]
        if c.kind == "float":
            cols[c.name] = np.array([math.nan if v is None else v for v in vals], dtype=float)
        elif c.kind == "int":
            cols[c.name] = np.array([0 if v is None else v for v in vals], dtype=np.int64)
        else:
            cols[c.name] = np.array(["" if v is None else str(v) for v in vals], dtype=object)
    cols["source"] = np.array([r.get("source", "pipeline") for r in rows], dtype=object)
    return cols
