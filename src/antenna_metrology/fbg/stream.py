"""Streaming wavelength -> strain conversion in bounded memory (exactly the batch result).

:class:`StrainStream` takes the wavelength samples in batches (rows in
non-decreasing time, as :func:`~antenna_metrology.io.tables.iter_table` gives
them) and returns the rows whose status is final, in input order. The screening
of ``[fbg.screening]`` (:func:`~.sensors.screen_series`) looks at ``window``
samples around each one and the step test at the half windows of the samples
that are not spikes, so a sample is final once enough later samples of its
grating have arrived for every window it takes part in to be the one the
whole-file run sees; the stream keeps, per grating, the samples still pending
plus the context those windows need (a few windows' worth), the FBG temperature
sensors' readings back to the last one before the oldest pending strain sample,
and the reference of ``reference="first"``. Everything else is per sample, so
the rows and the notes equal the whole-file conversion bit for bit
(:func:`~.sensors.strains_from_wavelengths` is this class run on one batch).

A grating whose samples cannot become final (``reference="first"`` and no
usable sample yet) holds its rows until one arrives or :meth:`StrainStream.finish`.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from .. import _compiled
from ..errors import InputError, ShapeError
from .sensors import (
    _S_OK,
    _S_SPIKE,
    _S_STEP,
    STRAIN_STATUSES,
    SensorModel,
    StrainSamples,
    _hampel_spikes,
    _median_some,
    temperature_of,
    temperature_unit_hint,
    wavelength_unit_hint,
)

__all__ = ["COMPILED_AFTER_SAMPLES", "PlatformStream", "StrainStream"]

#: samples a stream screens with numpy before it loads the compiled kernel
#: (``StrainStream(compiled=None)``): numpy's passes cost about 0.37 us a sample
#: more (a batch of 36 gratings x 1 500 samples: 20.5 ms against 1.7 ms,
#: 2026-12-25), loading numba and the cached kernel about 0.5 s
COMPILED_AFTER_SAMPLES = 1_500_000

_OK, _STEP, _LOST, _IMPL, _OOB, _SPIKE, _NO_T = range(7)
_STATUS_OBJ = np.array(STRAIN_STATUSES, dtype=object)


def _nan_list(a: np.ndarray) -> list:
    return [None if (isinstance(v, float) and math.isnan(v)) else v for v in a.tolist()]


def _from_list(a: list, dtype=float) -> np.ndarray:
    if dtype is float:
        return np.array([np.nan if v is None else v for v in a], dtype=float)
    return np.array(a, dtype=dtype)


def _screen_segments(
    v: np.ndarray,
    seg: np.ndarray,
    nseg: int,
    *,
    noise: float,
    window: int,
    threshold_sigma: float,
    step: float,
    origin: np.ndarray,
    eof: bool,
    compiled: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`~.sensors._screen_codes` of every segment of ``v`` at once.

    ``seg`` (non-decreasing, in ``[0, nseg)``) says which series each value belongs
    to, ``origin`` (nseg,) whether that series' stretch starts at its first sample.
    Each window, median and test reads the values of its own segment only, with
    the same NaN padding at the segment's ends, so every code and every final flag
    equals that of ``_screen_codes`` run on the segment alone (tested), for the
    cost of one call instead of one per grating. ``compiled``: the same codes and
    flags from the compiled kernel (:mod:`._kernel`, tested equal).
    """
    if compiled:
        from ._kernel import screen_segments

        return screen_segments(
            v, seg, nseg, noise=noise, window=window, threshold_sigma=threshold_sigma,
            step=step, origin=origin, eof=eof,
        )  # fmt: skip
    n = v.size
    out = np.zeros(n, dtype=np.int8)
    final = np.zeros(n, dtype=bool)
    if n == 0:
        return out, final
    seg_len = np.bincount(seg, minlength=nseg)
    seg_start = np.concatenate([[0], np.cumsum(seg_len)[:-1]])
    p = np.arange(n) - seg_start[seg]  # position in the segment
    length = seg_len[seg]
    small = length < 3  # not screened: ok, final only at both ends of the series
    h = max(1, window // 2)
    dv = np.abs(np.diff(v))
    left = np.concatenate([[np.inf], dv])  # |v_i - v_{i-1}|
    right = np.concatenate([dv, [np.inf]])  # |v_i - v_{i+1}|
    left[p == 0] = np.inf
    right[p == length - 1] = np.inf
    floor = threshold_sigma * noise
    if np.isfinite(floor) and threshold_sigma >= 0 and noise >= 0:
        cand_m = (left > floor) & (right > floor)
    else:
        cand_m = np.ones(n, dtype=bool)
    cand = np.flatnonzero(cand_m & ~small)
    if cand.size:
        offs = np.arange(-h, h + 1)
        pc = p[cand][:, None] + offs
        inside = (pc >= 0) & (pc < length[cand][:, None])
        win = np.where(inside, v[np.clip(cand[:, None] + offs, 0, n - 1)], np.nan)
        spike = _hampel_spikes(win, v[cand], left[cand], right[cand], h, threshold_sigma, noise)
        out[cand[spike]] = _S_SPIKE
    good = np.flatnonzero((out == _S_OK) & ~small)
    sg = seg[good]
    m_seg = np.bincount(sg, minlength=nseg)
    k = np.arange(good.size) - np.concatenate([[0], np.cumsum(m_seg)[:-1]])[sg]
    m = m_seg[sg]
    if good.size >= 2:
        g = v[good]
        d = np.concatenate([[0.0], np.abs(np.diff(g))])  # d[k] = |g_k - g_{k-1}|
        d[k == 0] = 0.0
        offs = np.arange(-(h - 1), h + 1)  # _window_max(d, h - 1, h)
        kk = k[:, None] + offs
        inside = (kk >= 0) & (kk < m[:, None])
        idx = np.clip(np.arange(good.size)[:, None] + offs, 0, good.size - 1)
        local = np.where(inside, d[idx], -np.inf).max(axis=1)
        ks = np.flatnonzero((d >= local) & (k > 0) & (m >= 2))
        if ks.size:
            ob = np.arange(-h, 0)  # g[k-h : k]
            before = _median_some(
                np.where(k[ks][:, None] + ob >= 0, g[np.clip(ks[:, None] + ob, 0, None)], np.nan)
            )
            oa = np.arange(0, h)  # g[k : k+h]
            after = _median_some(
                np.where(
                    k[ks][:, None] + oa < m[ks][:, None],
                    g[np.clip(ks[:, None] + oa, None, good.size - 1)],
                    np.nan,
                )
            )
            out[good[ks[np.abs(after - before) > step]]] = _S_STEP
    org = origin[seg]
    lo = np.where(org, 0, h)
    hi = length - 1 if eof else length - 1 - h
    final = (p >= lo) & (p <= hi)
    if good.size:
        valid = final[good]
        vi = np.flatnonzero(valid)
        first = np.full(nseg, np.iinfo(np.int64).max)
        last = np.full(nseg, -1)
        np.minimum.at(first, sg[vi], k[vi])
        np.maximum.at(last, sg[vi], k[vi])
        has = last[sg] >= 0
        final[good] = (
            has & valid & (origin[sg] | (k - h >= first[sg])) & (eof | (k + h <= last[sg]))
        )
    final[small] = bool(eof) & org[small]
    return out, final


def name_codes(names: np.ndarray, lut: Mapping[str, int], memo: dict) -> np.ndarray:
    """The codes of ``names`` in ``lut`` (-1 for a name not in it), fast for rows in a
    repeating order.

    A batch of rows, one per sensor and sample in a fixed sensor order (the twin, a
    replayed file, a DAQ), is checked against the order learnt from an earlier batch
    (``memo``) with one vectorised comparison instead of a dictionary look-up per row
    (1 us a row); any other batch is looked up row by row and its order learnt. The
    codes are the same either way.

    Parameters
    ----------
    names : ndarray of object, shape (n,)
    lut : mapping of str -> int
        Code per name.
    memo : dict
        Kept by the caller between calls (empty at first).

    Returns
    -------
    ndarray of int64, shape (n,)
    """
    n = names.size
    pat = memo.get("pattern")
    if pat is not None and n:
        k = memo["index"].get(names[0])
        if k is not None:
            g = pat.size
            rp, rc = np.roll(pat, -k), np.roll(memo["codes"], -k)
            full = n // g
            rem = n - full * g
            if bool((names[: full * g].reshape(full, g) == rp).all()) and bool(
                (names[full * g :] == rp[:rem]).all()
            ):
                return np.concatenate([np.tile(rc, full), rc[:rem]])
    codes = np.fromiter((lut.get(s, -1) for s in names.tolist()), np.int64, n)
    if n:
        again = np.flatnonzero(codes[1:] == codes[0])
        g = int(again[0]) + 1 if again.size else n
        first = codes[:g]
        if first.min() >= 0 and np.unique(first).size == g:
            memo["pattern"] = names[:g].copy()
            memo["codes"] = first.copy()
            memo["index"] = {v: i for i, v in enumerate(names[:g].tolist())}
    return codes


class _Channel:
    """One grating's buffer: samples from ``start`` on, time order."""

    def __init__(self) -> None:
        self.t = np.zeros(0)
        self.lam = np.zeros(0)
        self.row = np.zeros(0, np.int64)
        self.n_res = 0  # leading samples already resolved (context only)
        self.origin = True  # the buffer starts at the grating's first sample
        self.st: np.ndarray | None = None  # statuses of the last screening


class StrainStream:
    """Wavelength samples -> strains, batch by batch, identical to the whole-file run.

    Parameters
    ----------
    sensors : SensorModel
        Compiled with :meth:`SensorModel.from_config`.
    temperatures : mapping, optional
        Thermometer histories ``name -> (t_s (k,), temperature_c (k,))``
        (:func:`~.sensors.temperature_histories`), whole: they are small.
    reference : {"config", "first"}
    model : {"bonded", "paper"}
        As :func:`~.sensors.strains_from_wavelengths`.
    source : str
        Named in messages.
    state : dict, optional
        :meth:`state` of an earlier stream over the same set-up: resume after its
        last batch.
    compiled : bool, optional
        Screen with the compiled kernel (:mod:`._kernel`, numba: the ``fast`` extra;
        8-12x faster than numpy's passes, the same codes bit for bit). ``None``
        (default): once numba is loaded anyway, or once this stream has screened
        :data:`COMPILED_AFTER_SAMPLES` samples with numpy (loading numba and the
        cached kernel costs about 0.5 s, what numpy's passes lose on 1.5 M
        samples). ``False``: never. Without numba, numpy's passes in every case.

    Notes
    -----
    Rows of later batches must not be earlier than those of earlier ones
    (non-decreasing ``t_s``, as the tables' readers guarantee); within a batch
    any order is accepted. :meth:`process` returns the rows that became final
    (input order), :meth:`finish` the rest with every note.
    """

    def __init__(
        self,
        sensors: SensorModel,
        *,
        temperatures: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None,
        reference: Literal["config", "first"] = "config",
        model: Literal["bonded", "paper"] = "bonded",
        source: str = "wavelengths",
        state: Mapping[str, Any] | None = None,
        compiled: bool | None = None,
    ) -> None:
        self.compiled = compiled
        self._screened = 0  # samples screened with numpy (compiled=None's switch)
        if reference not in ("config", "first"):
            raise InputError(f"reference: expected 'config' or 'first', got {reference!r}")
        if model not in ("bonded", "paper"):
            raise InputError(f"model: expected 'bonded' or 'paper', got {model!r}")
        self.sensors, self.reference, self.model, self.source = sensors, reference, model, source
        self._strain = list(sensors.strain)
        self._fbg_t = [c for c in sensors.temperature if c.kind == "fbg"]
        self._thermo = {c.name for c in sensors.temperature if c.kind == "thermometer"}
        self.names = tuple(c.name for c in self._strain) + tuple(c.name for c in self._fbg_t)
        self._names_obj = np.array(self.names, dtype=object)
        self._code = {n: i for i, n in enumerate(self.names)}
        self._code_memo: dict = {}  # name_codes' learnt row order
        self._n_strain = len(self._strain)
        self._h = max(1, sensors.window_samples // 2)
        self._pre_notes: list[str] = []
        lo_t, hi_t = sensors.temperature_range_c
        self._thermo_hist: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._thermo_bad: dict[str, np.ndarray] = {}
        for name, (th, tv) in dict(temperatures or {}).items():
            th, tv = np.asarray(th, dtype=float), np.asarray(tv, dtype=float)
            with np.errstate(invalid="ignore"):
                bad = np.isfinite(tv) & ((tv < lo_t) | (tv > hi_t))
            if bad.any():
                self._pre_notes.append(
                    f"temperatures: {name}: {int(bad.sum())} reading(s) outside "
                    f"{lo_t:g}..{hi_t:g} deg C, e.g. {tv[bad][0]:g}"
                    f"{temperature_unit_hint(tv[bad][0])}"
                )
            self._thermo_hist[name] = (th[~bad], tv[~bad])
            self._thermo_bad[name] = th[bad]
        self._ch = [_Channel() for _ in self.names]
        # per channel, for the vectorised passes: band (nm; +-inf: none), reference
        # wavelength (nm), temperature sensor (index into _tsens_names, -1: none)
        n_ch = len(self.names)
        self._band_lo = np.full(n_ch, -np.inf)
        self._band_hi = np.full(n_ch, np.inf)
        self._ref_nm = np.full(n_ch, np.nan)
        self._tsens_names = sorted({c.temperature_sensor for c in self._strain} - {None})
        self._tsens = np.full(n_ch, -1, dtype=np.int64)
        for j, c in enumerate(self._strain):
            if c.band_nm is not None:
                self._band_lo[j], self._band_hi[j] = c.band_nm
            self._ref_nm[j] = c.wavelength_ref_nm
            if c.temperature_sensor is not None:
                self._tsens[j] = self._tsens_names.index(c.temperature_sensor)
        self._deps = {
            c.name: [j for j, s in enumerate(self._strain) if s.temperature_sensor == c.name]
            for c in self._fbg_t
        }
        # a channel's resolved samples are trimmed once this many have gathered
        self._trim_at = 2 * sensors.window_samples + 16
        # FBG temperature sensors: usable (t, temperature) and implausible times, pruned
        self._th_t: dict[str, np.ndarray] = {c.name: np.zeros(0) for c in self._fbg_t}
        self._th_v: dict[str, np.ndarray] = {c.name: np.zeros(0) for c in self._fbg_t}
        self._th_bad: dict[str, np.ndarray] = {c.name: np.zeros(0) for c in self._fbg_t}
        self._th_last: dict[str, float] = {c.name: -np.inf for c in self._fbg_t}
        self._ref: dict[str, tuple[float, float]] = {}
        # notes: (kind, sensor) -> [count, first row, example value]
        self._counts: dict[str, list] = {}
        self._no_t_sensors: set[str] = set()
        self._no_t = 0
        self._rows = 0  # rows seen
        self._t_max = -np.inf
        self._done = np.zeros(0, np.int64)  # resolved rows not yet returned
        self._pending: list[tuple] = []
        self._done_cols = {
            "t": np.zeros(0),
            "code": np.zeros(0, np.int16),
            "strain": np.zeros(0),
            "dt": np.zeros(0),
            "status": np.zeros(0, np.int8),
        }
        if state is not None:
            self._load(state)

    # ------------------------------------------------------------------ input

    def process(self, t_s: ArrayLike, sensor: ArrayLike, wavelength_nm: ArrayLike) -> StrainSamples:
        """Take one batch of long rows; return the rows that became final.

        Parameters
        ----------
        t_s, sensor, wavelength_nm : array_like, shape (n,)
            The wavelengths table's columns (s, name, nm).

        Returns
        -------
        StrainSamples
            Final rows, input order (possibly of earlier batches), without notes
            (:meth:`notes`, :meth:`finish`).

        Raises
        ------
        InputError
            A sensor not in the configuration, a thermometer's readings, or a
            batch earlier than the previous one.
        ShapeError
            Columns of different lengths.
        """
        t = np.asarray(t_s)
        names = np.asarray(sensor)
        lam = np.asarray(wavelength_nm)
        for k, a in (("t_s", t), ("sensor", names), ("wavelength_nm", lam)):
            if a.ndim != 1 or a.shape != t.shape:
                raise ShapeError(
                    f"{k}: expected shape ({t.shape[0] if t.ndim else 'n'},), got {a.shape}"
                )
        names = names.astype(object)
        lut = self._code
        code = name_codes(names, lut, self._code_memo)
        if code.size and code.min() < 0:
            known = set(lut)
            unknown = sorted(set(names.tolist()) - known - self._thermo)
            if unknown:
                raise InputError(
                    f"{self.source}: sensor(s) {unknown} are not in the configuration"
                ) from None
            therm = [c.name for c in self.sensors.temperature if c.name in set(names.tolist())]
            raise InputError(
                f"{self.source}: {therm[0]} is a thermometer; its readings belong in "
                "the temperatures table"
            ) from None
        return self._process(t.astype(float), code.astype(np.int16), lam.astype(float), eof=False)

    def process_wide(self, t_s: ArrayLike, wavelength_nm: ArrayLike, names: tuple[str, ...]):
        """Take one batch of wide rows (one column per grating); return the final rows.

        Parameters
        ----------
        t_s : array_like, shape (n,)
            Instants (s).
        wavelength_nm : array_like, shape (n, g)
            Column ``j`` is grating ``names[j]`` (nm; NaN: lost).
        names : tuple of str, length g
            Gratings of the configuration.

        Returns
        -------
        StrainSamples
            As :meth:`process`; the rows are those of the long table with the
            gratings of an instant in ``names`` order.
        """
        t = np.asarray(t_s, dtype=float)
        lam = np.asarray(wavelength_nm, dtype=float)
        if t.ndim != 1 or lam.shape != (t.size, len(names)):
            raise ShapeError(
                f"wavelength_nm: expected shape ({t.size}, {len(names)}), got {lam.shape}"
            )
        unknown = sorted(set(names) - set(self._code))
        if unknown:
            raise InputError(f"{self.source}: sensor(s) {unknown} are not in the configuration")
        cols = np.array([self._code[n] for n in names], np.int16)
        code = np.tile(cols, t.size)
        return self._process(np.repeat(t, len(names)), code, lam.ravel(), eof=False)

    def add_temperatures(
        self, t_s: ArrayLike, sensor: ArrayLike, temperature_c: ArrayLike, *, keep_s: float = 600.0
    ) -> None:
        """Append thermometer readings as they arrive (live use).

        A strain sample is compensated with the temperature interpolated at its time,
        never extrapolated: feed the wavelengths up to the last thermometer reading
        (:attr:`thermometers_until_s`) and hold the rest. Readings outside the
        plausible range are kept out, as in the constructor.

        Parameters
        ----------
        t_s, sensor, temperature_c : array_like, shape (n,)
            Thermometer readings (s, name, deg C), in time order per sensor.
        keep_s : float
            History kept per sensor (s) behind its newest reading (memory).
        """
        t = np.asarray(t_s, dtype=float)
        names = np.asarray(sensor, dtype=object)
        v = np.asarray(temperature_c, dtype=float)
        lo_t, hi_t = self.sensors.temperature_range_c
        for name in set(names.tolist()) & self._thermo:
            m = names == name
            tt, vv = t[m], v[m]
            with np.errstate(invalid="ignore"):
                bad = np.isfinite(vv) & ((vv < lo_t) | (vv > hi_t))
            ot, ov = self._thermo_hist.get(name, (np.zeros(0), np.zeros(0)))
            nt, nv = np.concatenate([ot, tt[~bad]]), np.concatenate([ov, vv[~bad]])
            if nt.size:
                keep = nt >= nt[-1] - keep_s
                nt, nv = nt[keep], nv[keep]
            self._thermo_hist[name] = (nt, nv)
            ob = self._thermo_bad.get(name, np.zeros(0))
            self._thermo_bad[name] = np.concatenate([ob, tt[bad]])[-1000:]

    @property
    def thermometers_until_s(self) -> float:
        """Latest time every thermometer a strain sensor needs has a reading for (s);
        +inf when none is needed, -inf while one has none yet."""
        needed = {c.temperature_sensor for c in self._strain if c.temperature_sensor} & self._thermo
        if not needed:
            return np.inf
        last = [self._thermo_hist.get(n, (np.zeros(0), None))[0] for n in needed]
        return float(min((x[-1] if x.size else -np.inf) for x in last))

    def finish(self) -> StrainSamples:
        """End of input: every remaining row, with all notes.

        Returns
        -------
        StrainSamples
        """
        out = self._process(np.zeros(0), np.zeros(0, np.int16), np.zeros(0), eof=True)
        out.notes = self.notes()
        return out

    # ------------------------------------------------------------------ core

    def _process(self, t, code, lam, *, eof: bool) -> StrainSamples:
        n = t.size
        if n:
            lo = float(np.nanmin(t)) if np.isfinite(t).any() else -np.inf
            if lo < self._t_max:
                raise InputError(
                    f"{self.source}: row {self._rows + 1 + int(np.argmax(t < self._t_max))}: "
                    f"t_s {lo:g} is earlier than the previous batch's {self._t_max:g} (a stream "
                    "takes rows in non-decreasing time)"
                )
            self._t_max = max(self._t_max, float(np.nanmax(t)))
        rows = self._rows + np.arange(n, dtype=np.int64)
        self._rows += n
        n_ch = len(self.names)
        got = np.zeros(n_ch, dtype=bool)
        if n:
            order = np.argsort(code, kind="stable")
            bounds = np.searchsorted(code[order], np.arange(n_ch + 1))
            self._count_wavelengths(code, lam, rows)
            for j in np.flatnonzero(np.diff(bounds)).tolist():
                sel = order[bounds[j] : bounds[j + 1]]
                ch = self._ch[j]
                ts = t[sel]
                if ts.size > 1 and np.any(ts[1:] < ts[:-1]):
                    o = np.argsort(ts, kind="stable")
                    sel = sel[o]
                    ts = ts[o]
                if ch.t.size == 0:
                    ch.t, ch.lam, ch.row = ts, lam[sel], rows[sel]
                else:
                    ch.t = np.concatenate([ch.t, ts])
                    ch.lam = np.concatenate([ch.lam, lam[sel]])
                    ch.row = np.concatenate([ch.row, rows[sel]])
                got[j] = True
        # FBG temperature sensors first: the strain sensors need their readings. Every
        # channel with something new is screened in one vectorised pass per kind (the
        # per-channel cost was the stream's cost: 36 gratings, 8 ms per call)
        ch_all = self._ch
        temps = [
            j
            for j in range(self._n_strain, n_ch)
            if ch_all[j].t.size > ch_all[j].n_res and (got[j] or eof)
        ]
        changed: set[str] = set()
        if temps:
            screens = self._screen_many(temps, eof)
            for j, (st, n_final) in zip(temps, screens, strict=True):
                name = self._fbg_t[j - self._n_strain].name
                before = self._th_last[name]
                self._resolve_temperature(j, st, n_final)
                if self._th_last[name] != before:
                    changed.add(name)
        strains = [
            j
            for j in range(self._n_strain)
            if ch_all[j].t.size > ch_all[j].n_res
            and (got[j] or eof or self._strain[j].temperature_sensor in changed)
        ]
        if strains:
            self._resolve_strains(strains, self._screen_many(strains, eof), eof)
        self._flush()
        # rows final: those before the first unresolved row
        first_open = min(
            (int(ch.row[ch.n_res :].min()) for ch in ch_all if ch.t.size > ch.n_res),
            default=self._rows,
        )
        done = self._done
        emit = done < first_open
        idx = np.flatnonzero(emit)
        if idx.size > 1 and np.any(np.diff(done[idx]) < 0):
            idx = idx[np.argsort(done[idx], kind="stable")]
        c = self._done_cols
        out_code = c["code"][idx]
        res = StrainSamples(
            t_s=c["t"][idx],
            sensor=self._names_obj[out_code],
            strain=c["strain"][idx],
            delta_t_k=c["dt"][idx],
            status=_STATUS_OBJ[c["status"][idx]],
            is_strain_sensor=out_code < self._n_strain,
            notes=[],
        )
        if idx.size:
            keep = ~emit
            self._done = done[keep]
            self._done_cols = {k: v[keep] for k, v in c.items()}
        for j in temps + strains:
            ch = ch_all[j]
            if ch.n_res >= self._trim_at:  # trimming less often is exact: more context
                self._trim(ch)
        self._prune_temperatures()
        return res

    def _count(self, key: str, n: int, row: int, value: float) -> None:
        c = self._counts.setdefault(key, [0, row, value])
        c[0] += n
        if row < c[1]:
            c[1], c[2] = row, value

    def _count_wavelengths(self, code: np.ndarray, lam: np.ndarray, rows: np.ndarray) -> None:
        lo_w, hi_w = self.sensors.wavelength_range_nm
        with np.errstate(invalid="ignore"):
            bad = ~np.isnan(lam) & ((lam < lo_w) | (lam > hi_w))
        if not bad.any():
            return
        for j in np.unique(code[bad]).tolist():
            m = bad & (code == j)
            i = int(np.argmin(np.where(m, rows, np.iinfo(np.int64).max)))
            self._count(f"wl:{self.names[j]}", int(m.sum()), int(rows[i]), float(lam[i]))

    def _use_compiled(self, n: int) -> bool:
        """Whether to screen the next ``n`` samples with the compiled kernel
        (``compiled``; the codes are the same either way, so switching is exact)."""
        if self.compiled is False or not _compiled.available():
            return False
        if self.compiled or _compiled.loaded():
            return True
        self._screened += n
        return self._screened > COMPILED_AFTER_SAMPLES

    def _screen_many(self, js: list[int], eof: bool) -> list[tuple[np.ndarray, int]]:
        """Statuses of each channel's buffer and how many leading samples are final
        (the screening of every channel in ``js`` at once: :func:`_screen_segments`)."""
        sens = self.sensors
        chs = [self._ch[j] for j in js]
        lens = np.array([ch.lam.size for ch in chs], dtype=np.int64)
        off = np.concatenate([[0], np.cumsum(lens)[:-1]])
        lam_s = np.concatenate([ch.lam for ch in chs]) if len(chs) > 1 else chs[0].lam
        seg = np.repeat(np.arange(len(js)), lens)
        lo_w, hi_w = sens.wavelength_range_nm
        nan = np.isnan(lam_s)
        st = np.where(nan, _LOST, _OK).astype(np.int8)
        with np.errstate(invalid="ignore"):
            bad = ~nan & ((lam_s < lo_w) | (lam_s > hi_w))
            st[bad] = _IMPL
            jj = np.asarray(js)[seg]
            out = (lam_s < self._band_lo[jj]) | (lam_s > self._band_hi[jj])
        st[out & (st == _OK)] = _OOB
        good = np.flatnonzero(st == _OK)
        compiled = self._use_compiled(good.size)
        codes, final = _screen_segments(
            lam_s[good] * 1e3,
            seg[good],
            len(js),
            noise=sens.wavelength_noise_pm,
            window=sens.window_samples,
            threshold_sigma=sens.threshold_sigma,
            step=sens.step_pm,
            origin=np.array([ch.origin for ch in chs], dtype=bool),
            eof=eof,
            compiled=compiled,
        )
        st[good] = codes
        # final prefix: up to the first good sample not final, per channel
        nres = np.array([ch.n_res for ch in chs], dtype=np.int64)
        nf = good[~final]
        nf_seg = seg[nf]
        nf_loc = nf - off[nf_seg]
        k = nf_loc >= nres[nf_seg]
        n_final = lens.copy()
        segs, first = np.unique(nf_seg[k], return_index=True)
        n_final[segs] = nf_loc[k][first]
        res = []
        for i, ch in enumerate(chs):
            sti = st[off[i] : off[i] + lens[i]]
            ch.st = sti.copy()
            res.append((sti, int(n_final[i])))
        return res

    def _resolve_temperature(self, j: int, st: np.ndarray, n_final: int) -> None:
        ch, sens = self._ch[j], self.sensors
        ts = self._fbg_t[j - self._n_strain]
        a, b = ch.n_res, n_final
        if b <= a:
            return
        lam_s, st = ch.lam[a:b], st[a:b]
        d_t = (lam_s - ts.wavelength_ref_nm) * 1e3 / ts.sensitivity_pm_per_k
        temp_c = sens.reference_temperature_c + d_t
        lo_t, hi_t = sens.temperature_range_c
        with np.errstate(invalid="ignore"):
            bad = (st == _OK) & ((temp_c < lo_t) | (temp_c > hi_t))
        if bad.any():
            st[bad] = _IMPL
            self._count(f"temp:{ts.name}", int(bad.sum()), 0, 0.0)
        good = (st == _OK) | (st == _STEP)
        tt = ch.t[a:b]
        self._th_t[ts.name] = np.concatenate([self._th_t[ts.name], tt[good]])
        self._th_v[ts.name] = np.concatenate([self._th_v[ts.name], temp_c[good]])
        self._th_bad[ts.name] = np.concatenate([self._th_bad[ts.name], tt[bad]])
        if good.any():
            self._th_last[ts.name] = float(tt[good][-1])
        self._store(ch, a, b, j, np.full(b - a, np.nan), np.full(b - a, np.nan), st)

    def _store(self, ch, a, b, j, strain, dt, st) -> None:
        self._pending.append(
            (ch.row[a:b], ch.t[a:b], np.full(b - a, j, np.int16), strain, dt, st.astype(np.int8))
        )
        ch.n_res = b

    def _flush(self) -> None:
        """Move this batch's resolved rows into the store (one concatenation)."""
        if not self._pending:
            return
        c = self._done_cols
        parts = list(zip(*self._pending, strict=True))
        self._done = np.concatenate([self._done, *parts[0]])
        for k, col in zip(("t", "code", "strain", "dt", "status"), parts[1:], strict=True):
            c[k] = np.concatenate([c[k], *col])
        self._pending = []

    def _resolve_strains(
        self, js: list[int], screens: list[tuple[np.ndarray, int]], eof: bool
    ) -> None:
        """Strains of the final samples of every channel in ``js``, in one vectorised pass
        (per sample exactly the arithmetic of one channel at a time)."""
        sens = self.sensors
        parts = []
        for j, (st, n_final) in zip(js, screens, strict=True):
            ch, s = self._ch[j], self._strain[j]
            a, b = ch.n_res, n_final
            if s.temperature_sensor in self._th_t and not eof:
                # the temperature at t is final up to the last usable reading resolved
                last = self._th_last[s.temperature_sensor]
                b = a + int(np.searchsorted(ch.t[a:b], last, "right"))
            if b > a:
                parts.append((j, a, b, st[a:b]))
        if not parts:
            return
        lens = np.array([b - a for _, a, b, _ in parts], dtype=np.int64)
        pj = np.array([j for j, *_ in parts], dtype=np.int64)
        jj = np.repeat(pj, lens)
        tt = np.concatenate([self._ch[j].t[a:b] for j, a, b, _ in parts])
        lam = np.concatenate([self._ch[j].lam[a:b] for j, a, b, _ in parts])
        st = np.concatenate([p[3] for p in parts])
        usable = (st == _OK) | (st == _STEP)
        temp = np.full(tt.size, sens.reference_temperature_c)
        tsens = self._tsens[jj]  # the temperature sensor's index, -1: none
        for k in np.unique(tsens).tolist():
            if k < 0:
                continue
            name = self._tsens_names[k]
            m = tsens == k
            if name in self._th_t:
                hist = (self._th_t[name], self._th_v[name])
                bad_times = self._th_bad[name]
            else:
                hist = self._thermo_hist.get(name)
                bad_times = self._thermo_bad.get(name)
            tk = tt[m]
            temp_k = temperature_of(tk, *hist) if hist is not None else np.full(tk.size, np.nan)
            stk = st[m]
            no_t = ~np.isfinite(temp_k) & usable[m]
            if bad_times is not None and bad_times.size:
                imp = no_t & np.isin(tk, bad_times)
                stk[imp] = _IMPL
                no_t &= ~imp
            stk[no_t] = _NO_T
            st[m] = stk
            temp[m] = temp_k
        usable = (st == _OK) | (st == _STEP)
        skip = np.zeros(len(parts), dtype=bool)
        if self.reference == "first":
            ref_nm = np.empty(len(parts))
            ref_t = np.empty(len(parts))
            off = np.concatenate([[0], np.cumsum(lens)[:-1]])
            for i, (j, a, _, _) in enumerate(parts):
                name = self._strain[j].name
                if name not in self._ref:
                    u = np.flatnonzero(usable[off[i] : off[i] + lens[i]])
                    if u.size == 0:
                        skip[i] = not eof  # wait for the first usable sample
                        ref_nm[i] = ref_t[i] = np.nan  # at the end: no strain, no delta T
                        continue
                    q = int(u[0])
                    self._ref[name] = (float(self._ch[j].lam[a + q]), float(temp[off[i] + q]))
                ref_nm[i], ref_t[i] = self._ref[name]
            r_nm, r_t = np.repeat(ref_nm, lens), np.repeat(ref_t, lens)
        else:
            r_nm, r_t = self._ref_nm[jj], sens.reference_temperature_c
        d_t = temp - r_t
        rel = (lam - r_nm) / r_nm
        thermal = (
            sens.thermo_optic_per_k + sens.fibre_expansion_per_k
            if self.model == "paper"
            else sens.bonded_thermal_per_k
        )
        e = (rel - thermal * d_t) / (1.0 - sens.photoelastic_pe)
        with np.errstate(invalid="ignore"):
            huge = usable & (np.abs(e) > sens.strain_abs_max)
        if huge.any():
            st[huge] = _IMPL
            rr = np.concatenate([self._ch[j].row[a:b] for j, a, b, _ in parts])
            for j in np.unique(jj[huge]).tolist():
                m = huge & (jj == j)
                i = int(np.argmin(np.where(m, rr, np.iinfo(np.int64).max)))
                self._count(f"huge:{self._strain[j].name}", int(m.sum()), int(rr[i]), float(e[i]))
            usable &= ~huge
        strain = np.full(tt.size, np.nan)
        strain[usable] = e[usable]
        if skip.any():
            keep = ~np.repeat(skip, lens)
            parts = [p for p, sk in zip(parts, skip, strict=True) if not sk]
            jj, tt, st, strain, d_t = jj[keep], tt[keep], st[keep], strain[keep], d_t[keep]
            if not parts:
                return
        no_t = st == _NO_T
        if no_t.any():
            self._no_t += int(no_t.sum())
            for j in np.unique(jj[no_t]).tolist():
                self._no_t_sensors.add(self._strain[j].temperature_sensor)
        rows = np.concatenate([self._ch[j].row[a:b] for j, a, b, _ in parts])
        self._pending.append((rows, tt, jj.astype(np.int16), strain, d_t, st.astype(np.int8)))
        for j, _, b, _ in parts:
            self._ch[j].n_res = b

    def _trim(self, ch: _Channel) -> None:
        """Drop resolved samples no later window needs (exact: see the module docstring)."""
        if ch.n_res == 0 or ch.st is None or ch.st.size != ch.t.size:
            return
        h = self._h
        st = ch.st
        good = np.flatnonzero((st == _OK) | (st == _STEP) | (st == _SPIKE))
        n_good = good.size
        p = int(np.searchsorted(good, ch.n_res))  # first good position not resolved
        is_g = st[good] != _SPIKE
        g_pos = np.flatnonzero(is_g)  # good positions of the non-spike samples
        k0 = int(np.searchsorted(g_pos, p))  # g index of the first unresolved one
        if k0 - h < 0:
            return
        # the step test of g[k0] reads g[k0 - h:]; their spike tests read h more
        cut = min(p - h, int(g_pos[k0 - h]) - h, n_good - (2 * h + 2))
        if cut <= 0:
            return
        cut_sample = min(int(good[cut]), ch.n_res)
        if cut_sample <= 0:
            return
        ch.t, ch.lam, ch.row = ch.t[cut_sample:], ch.lam[cut_sample:], ch.row[cut_sample:]
        ch.st = ch.st[cut_sample:]
        ch.n_res -= cut_sample
        ch.origin = False

    def _prune_temperatures(self) -> None:
        for ts in self._fbg_t:
            deps = self._deps[ts.name]
            t_min = self._t_max
            for j in deps:
                ch = self._ch[j]
                if ch.t.size > ch.n_res:
                    t_min = min(t_min, float(ch.t[ch.n_res]))
            if not np.isfinite(t_min):
                continue
            tt = self._th_t[ts.name]
            k = int(np.searchsorted(tt, t_min, "right")) - 1
            if k > 0:
                self._th_t[ts.name] = tt[k:]
                self._th_v[ts.name] = self._th_v[ts.name][k:]
            bt = self._th_bad[ts.name]
            self._th_bad[ts.name] = bt[bt >= t_min]

    # ------------------------------------------------------------------ notes, state

    def notes(self) -> list[str]:
        """The notes so far (the whole-file run's, once :meth:`finish` is called).

        Returns
        -------
        list of str
        """
        out = list(self._pre_notes)
        lo_w, hi_w = self.sensors.wavelength_range_nm
        lo_t, hi_t = self.sensors.temperature_range_c
        src = self.source

        def wl(name):
            c = self._counts.get(f"wl:{name}")
            if c:
                out.append(
                    f"{src}: {c[0]} wavelength(s) outside {lo_w:g}..{hi_w:g} nm, e.g. "
                    f"{c[2]:g}{wavelength_unit_hint(c[2])}"
                )

        for ts in self._fbg_t:
            wl(ts.name)
            c = self._counts.get(f"temp:{ts.name}")
            if c:
                out.append(
                    f"{src}: FBG temperature sensor {ts.name}: {c[0]} reading(s) give "
                    f"temperatures outside {lo_t:g}..{hi_t:g} deg C"
                )
        for s in self._strain:
            wl(s.name)
            c = self._counts.get(f"huge:{s.name}")
            if c:
                out.append(
                    f"{src}: {s.name}: {c[0]} strain(s) beyond "
                    f"{self.sensors.strain_abs_max:g} (e.g. {c[2]:.3g}): a wrong reference "
                    "wavelength or a wavelength of another grating?"
                )
        if self._no_t:
            out.append(
                f"{src}: {self._no_t} sample(s) without a temperature from "
                f"{sorted(self._no_t_sensors)} (no strain): "
                "give the temperatures table or configure FBG temperature sensors"
            )
        return out

    def state(self) -> dict:
        """Everything needed to resume after the last batch, JSON-serialisable.

        Returns
        -------
        dict
            Per grating the pending samples and their window context, the FBG
            temperature readings still needed, the references, the note counts
            and the final rows not yet returned (normally none). NaN is None.
        """
        return {
            "version": 1,
            "reference": self.reference,
            "model": self.model,
            "names": list(self.names),
            "rows": self._rows,
            "t_max": None if not np.isfinite(self._t_max) else self._t_max,
            "channels": [
                {
                    "t": ch.t.tolist(),
                    "lam": _nan_list(ch.lam),
                    "row": ch.row.tolist(),
                    "n_res": ch.n_res,
                    "origin": ch.origin,
                }
                for ch in self._ch
            ],
            "temperature": {
                n: {
                    "t": self._th_t[n].tolist(),
                    "v": self._th_v[n].tolist(),
                    "bad": self._th_bad[n].tolist(),
                    "last": None if not np.isfinite(self._th_last[n]) else self._th_last[n],
                }
                for n in self._th_t
            },
            "ref": {k: list(v) for k, v in self._ref.items()},
            "counts": {k: list(v) for k, v in self._counts.items()},
            "no_t": self._no_t,
            "no_t_sensors": sorted(self._no_t_sensors),
            "done": self._done.tolist(),
            "done_cols": {
                k: (_nan_list(v) if v.dtype.kind == "f" else v.tolist())
                for k, v in self._done_cols.items()
            },
        }

    def _load(self, s: Mapping[str, Any]) -> None:
        if list(s.get("names", [])) != list(self.names) or s.get("reference") != self.reference:
            raise InputError(
                "StrainStream: the state is of another set-up (expected gratings "
                f"{list(self.names)} and reference {self.reference!r}, got "
                f"{s.get('names')} and {s.get('reference')!r})"
            )
        self._rows = int(s["rows"])
        self._t_max = -np.inf if s["t_max"] is None else float(s["t_max"])
        for ch, c in zip(self._ch, s["channels"], strict=True):
            ch.t = _from_list(c["t"])
            ch.lam = _from_list(c["lam"])
            ch.row = np.array(c["row"], dtype=np.int64)
            ch.n_res, ch.origin = int(c["n_res"]), bool(c["origin"])
        for n, c in s["temperature"].items():
            self._th_t[n], self._th_v[n] = _from_list(c["t"]), _from_list(c["v"])
            self._th_bad[n] = _from_list(c["bad"])
            self._th_last[n] = -np.inf if c["last"] is None else float(c["last"])
        self._ref = {k: (float(v[0]), float(v[1])) for k, v in s["ref"].items()}
        self._counts = {k: list(v) for k, v in s["counts"].items()}
        self._no_t = int(s["no_t"])
        self._no_t_sensors = set(s["no_t_sensors"])
        self._done = np.array(s["done"], dtype=np.int64)
        dc = s["done_cols"]
        self._done_cols = {
            "t": _from_list(dc["t"]),
            "code": np.array(dc["code"], dtype=np.int16),
            "strain": _from_list(dc["strain"]),
            "dt": _from_list(dc["dt"]),
            "status": np.array(dc["status"], dtype=np.int8),
        }


#: Frames solved at once: bounds the noise model's per-frame temporaries (~2 kB a frame).
_FRAMES_AT_ONCE = 8192


def _concat_platform(parts):
    """Result batches of consecutive frames as one (None when there are none)."""
    from dataclasses import fields, replace

    parts = [p for p in parts if p is not None]
    if not parts:
        return None
    if len(parts) == 1:
        return parts[0]
    first = parts[0]
    cat = {}
    for f in fields(first):
        v = getattr(first, f.name)
        if isinstance(v, np.ndarray) and f.name != "platform2antenna_nominal":
            cat[f.name] = np.concatenate([getattr(p, f.name) for p in parts])
    notes = list(dict.fromkeys(n for p in parts for n in p.notes))
    return replace(first, notes=notes, **cat)


class PlatformStream:
    """The ``strains`` table -> the platform, batch by batch (one frame per instant).

    Rows of one instant may arrive in two batches: the last instant of a batch is
    held until the next batch (or :meth:`finish`) shows it complete. Every frame
    is solved on its own except for the run test (:func:`~.solve.solve_platform`
    ``run_chi2``), whose verdict needs the sums over the whole run: a first pass
    (``stats_only=True``) accumulates them and :meth:`decision` gives the verdict
    that the second pass takes (``run_decision``). Without a decision and with
    the run test on, the stream decides per batch (a live monitor's choice).

    Parameters
    ----------
    model : PlatformModel
    noise : NoisePropagation, optional
    chi2_p_value, strain_abs_max : float
    elevation_t_s, elevation_deg : array_like, shape (k,), optional
        The elevations table (whole: one number per instant).
    elevation_bounds_deg : tuple of float
    source, elevation_source : str
    run_chi2 : bool
    run_decision : mapping, optional
        :meth:`decision` of a first pass over the same data.
    stats_only : bool
        First pass: accumulate the run test's sums, return no frames.
    state : dict, optional
        :meth:`state` of an earlier stream: resume after its last batch.
    elevation_unit_check : bool
        :func:`.solve.elevation_plausibility`'s "radians?" rule; off for elevations
        computed in degrees (the monitor's).
    """

    def __init__(
        self,
        model,
        *,
        noise=None,
        chi2_p_value: float = 1e-4,
        strain_abs_max: float = 5e-3,
        elevation_t_s: ArrayLike | None = None,
        elevation_deg: ArrayLike | None = None,
        elevation_bounds_deg: tuple[float, float] = (-10.0, 100.0),
        source: str = "strains",
        elevation_source: str = "elevations",
        run_chi2: bool = True,
        run_decision: Mapping[str, Any] | None = None,
        stats_only: bool = False,
        state: Mapping[str, Any] | None = None,
        elevation_unit_check: bool = True,
    ) -> None:
        self.model = model
        self._kw = dict(
            elevation_unit_check=elevation_unit_check,
            elevation_t_s=elevation_t_s, elevation_deg=elevation_deg, noise=noise,
            chi2_p_value=chi2_p_value, strain_abs_max=strain_abs_max,
            elevation_bounds_deg=elevation_bounds_deg, elevation_source=elevation_source,
            run_chi2=run_chi2, run_decision=run_decision, stats_only=stats_only,
        )  # fmt: skip
        self.source = source
        self._held: dict[str, np.ndarray] | None = None
        self._frames = 0
        self._stats: dict[str, dict] = {}
        self._notes: list[str] = []
        if state is not None:
            self._frames = int(state["frames"])
            self._stats = {k: dict(v) for k, v in state["stats"].items()}
            self._notes = list(state["notes"])
            h = state["held"]
            if h is not None:
                self._held = {
                    "t_s": _from_list(h["t_s"]),
                    "sensor": np.array(h["sensor"], dtype=object),
                    "strain": _from_list(h["strain"]),
                    "status": None if h["status"] is None else np.array(h["status"], object),
                    "delta_t_k": None if h["delta_t_k"] is None else _from_list(h["delta_t_k"]),
                }

    def process(self, t_s, sensor, strain, status=None, delta_t_k=None):
        """Take one batch of long strain rows; solve the instants it completes.

        Parameters
        ----------
        t_s, sensor, strain : array_like, shape (n,)
        status : array_like of str, shape (n,), optional
        delta_t_k : array_like, shape (n,), optional

        Returns
        -------
        PlatformResult or None
            The complete instants' frames (``first_frame`` numbering them), None
            when none is complete yet or in the first pass.
        """
        cols = {
            "t_s": np.asarray(t_s, dtype=float),
            "sensor": np.asarray(sensor, dtype=object),
            "strain": np.asarray(strain, dtype=float),
            "status": None if status is None else np.asarray(status, dtype=object),
            "delta_t_k": None if delta_t_k is None else np.asarray(delta_t_k, dtype=float),
        }
        if self._held is not None:
            h = self._held
            cols = {k: (None if cols[k] is None else np.concatenate([h[k], cols[k]])) for k in cols}
        t = cols["t_s"]
        if t.size == 0:
            self._held = None
            return None
        last = t[-1]
        cut = int(np.searchsorted(t, last, "left")) if np.all(np.diff(t) >= 0) else t.size
        self._held = {k: (None if v is None else v[cut:]) for k, v in cols.items()}
        return self._solve({k: (None if v is None else v[:cut]) for k, v in cols.items()})

    def process_frames(self, t_s, strains, delta_t_k=None):
        """Take whole frames: a strain matrix in the model's sensor order (wide input).

        Parameters
        ----------
        t_s : array_like, shape (F,)
            Distinct instants, increasing (s).
        strains : array_like, shape (F, m)
            NaN where a strain is missing or not usable.
        delta_t_k : array_like, shape (F, m), optional

        Returns
        -------
        PlatformResult or None
            As :meth:`process`.
        """
        from .solve import _solve_pivoted

        t = np.asarray(t_s, dtype=float)
        if t.size == 0:
            return None
        eps = np.array(strains, dtype=float)
        notes: list[str] = []
        lim = self._kw["strain_abs_max"]
        with np.errstate(invalid="ignore"):
            huge = np.abs(eps) > lim
        if huge.any():
            from .sensors import strain_unit_hint

            v = float(eps[huge][0])
            notes.append(
                f"{self.source}: {int(huge.sum())} strain(s) beyond {lim:g} treated as "
                f"implausible (e.g. {v:g}){strain_unit_hint(v)}"
            )
            eps[huge] = np.nan
        d_t = None
        if delta_t_k is not None:
            d_t = np.where(np.isfinite(eps), np.asarray(delta_t_k, dtype=float), np.nan)
        step = _FRAMES_AT_ONCE
        parts = []
        for a in range(0, t.size, step):  # the noise model's (F, J, 3, sources) temporaries
            res = _solve_pivoted(
                self.model, t[a : a + step], eps[a : a + step],
                None if d_t is None else d_t[a : a + step], notes if a == 0 else [], **self._kw,
            )  # fmt: skip
            parts.append(self._take(res, None))
        return _concat_platform(parts)

    def _solve(self, cols):
        from .solve import solve_strain_table

        if cols["t_s"].size == 0:
            return None
        res = solve_strain_table(
            self.model, cols["t_s"], cols["sensor"], cols["strain"], cols["status"],
            delta_t_k=cols["delta_t_k"], source=self.source, **self._kw,
        )  # fmt: skip
        return self._take(res, None)

    def _take(self, res, n):
        from .solve import _run_merge

        if self._kw["stats_only"]:
            for k, v in res.items():
                self._stats[k] = _run_merge(self._stats[k], v) if k in self._stats else v
            return None
        res.first_frame = self._frames
        self._frames += res.n_frames
        for line in res.notes:
            _add_note(self._notes, line)
        return res

    def finish(self):
        """End of input: the held instant's frame.

        Returns
        -------
        PlatformResult or None
        """
        h, self._held = self._held, None
        if h is None:
            return None
        return self._solve(h)

    def notes(self) -> list[str]:
        """Distinct notes of the batches so far (their counts are per batch).

        Returns
        -------
        list of str
        """
        return list(self._notes)

    def decision(self) -> dict:
        """The run test's verdict per leg from the first pass's sums.

        Returns
        -------
        dict
            ``leg name -> None or (kind, value, rule)``, for ``run_decision``.
        """
        from scipy.stats import chi2 as chi2_dist

        from .solve import _common_mode_groups, _run_decide

        out = {}
        noise = self._kw["noise"]
        for j, leg in enumerate(self.model.legs):
            st = self._stats.get(leg.name)
            if st is None:
                out[leg.name] = None
                continue
            cols = np.flatnonzero(self.model.sensor_leg == j)
            groups = [g for g, _ in _common_mode_groups(noise, cols)]
            out[leg.name] = _run_decide(leg, st, groups, self._kw["chi2_p_value"], chi2_dist)
        return out

    def state(self) -> dict:
        """Everything needed to resume after the last batch, JSON-serialisable.

        Returns
        -------
        dict
            Frames done, the held instant's rows, the first pass's sums, the notes.
        """
        h = self._held
        return {
            "frames": self._frames,
            "stats": self._stats,
            "notes": self._notes,
            "held": None
            if h is None
            else {
                "t_s": h["t_s"].tolist(),
                "sensor": h["sensor"].tolist(),
                "strain": _nan_list(h["strain"]),
                "status": None if h["status"] is None else h["status"].tolist(),
                "delta_t_k": None if h["delta_t_k"] is None else _nan_list(h["delta_t_k"]),
            },
        }


def _concat(parts: list[StrainSamples]) -> StrainSamples:
    """Concatenate result batches (notes of the last)."""
    return StrainSamples(
        t_s=np.concatenate([p.t_s for p in parts]),
        sensor=np.concatenate([p.sensor for p in parts]),
        strain=np.concatenate([p.strain for p in parts]),
        delta_t_k=np.concatenate([p.delta_t_k for p in parts]),
        status=np.concatenate([p.status for p in parts]),
        is_strain_sensor=np.concatenate([p.is_strain_sensor for p in parts]),
        notes=list(parts[-1].notes),
    )


_FRAMES_NOTE = re.compile(r"^(.*) in (\d+) frame\(s\)(.*)$")


def _add_note(notes: list[str], line: str) -> None:
    """Add a batch's note: a note counting frames ("... excluded in 9 frame(s) by ...")
    is summed with the same note of earlier batches, not listed once per batch."""
    m = _FRAMES_NOTE.match(line)
    if m:
        for i, old in enumerate(notes):
            o = _FRAMES_NOTE.match(old)
            if o and (o.group(1), o.group(3)) == (m.group(1), m.group(3)):
                total = int(o.group(2)) + int(m.group(2))
                notes[i] = f"{m.group(1)} in {total} frame(s){m.group(3)}"
                return
    if line not in notes:
        notes.append(line)
