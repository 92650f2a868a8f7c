"""The live line protocol: one reading per line, with a sequence number (docs/monitor.md).

A DAQ or interrogator bridge connects over TCP and sends UTF-8 lines, each ended
by ``\\n`` (a ``\\r`` before it is accepted), fields separated by single spaces::

    hello <client>                                       optional first line: names the client
    spot <seq> <t_s> <frame> <detector> <beam> <u_mm> <v_mm>   one PSD spot; beam "-": unknown
    wl   <seq> <t_s> <sensor> <wavelength_nm>            one FBG Bragg peak
    temp <seq> <t_s> <sensor> <temperature_c>            one temperature sensor
    enc  <seq> <t_s> <a_counts> <b_counts> <c_counts> <d_counts>   one encoder sample
                                                         ("-": a channel not fitted)
    act  <seq> <t_s> <l1_mm> ... <l6_mm>                 the hexapod's strut length changes
                                                         in force after t_s (its readback)

and the service answers each reading with one line::

    ack <seq>               committed to the store (or found there already: a re-sent reading)
    nak <seq> <reason>      refused and not stored; the reason is a few words

``seq`` is an integer in [0, 2**63), strictly increasing per client and reading
kind; ``t_s`` is Unix seconds (UTC). Numbers follow the table grammar of
docs/formats.md (``nan`` where the table allows a lost value; never ``inf``,
digit separators or other scripts' digits). Sensor, detector and beam names must
be those of the configuration (:class:`Vocabulary`).

This module parses and formats lines; it holds no state of a connection (the
order rules are :mod:`antenna_metrology.pipeline.tcp`'s).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from ..errors import MAX_MAGNITUDE
from ..io.tables import NONZERO_MANTISSA_RE

__all__ = [
    "KINDS",
    "MAX_LINE_BYTES",
    "ProtocolError",
    "Reading",
    "Vocabulary",
    "format_reading",
    "parse_line",
]

#: Longest line accepted, bytes with its newline (a line longer than that is refused whole).
MAX_LINE_BYTES = 512
#: reading kind on the wire -> the stream (archive / store table) it goes to
KINDS: dict[str, str] = {
    "spot": "spots",
    "wl": "wavelengths",
    "temp": "temperatures",
    "enc": "encoders",
    "act": "actuators",
}
_FIELDS = {"spot": 8, "wl": 5, "temp": 5, "enc": 7, "act": 9}
_INT = re.compile(r"[+-]?[0-9]{1,19}")
_FLOAT = re.compile(
    r"[+-]?(?:(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|nan)", re.IGNORECASE
)
_NAME = re.compile(r"[A-Za-z0-9_.:/+-]{1,64}")
#: Unix seconds accepted (2000-01-01 .. 2200-01-01): a relative time is refused
T_MIN_S, T_MAX_S = 946_684_800.0, 7_258_118_400.0


class ProtocolError(ValueError):
    """A line that is not a valid reading; ``reason`` is the text of the ``nak``.

    Attributes
    ----------
    seq : int or None
        The sequence number, when it could be read (the ``nak`` names it).
    reason : str
    """

    def __init__(self, reason: str, seq: int | None = None):
        super().__init__(reason)
        self.reason = reason
        self.seq = seq


@dataclass(frozen=True)
class Vocabulary:
    """The names a reading may carry, from the configuration.

    Attributes
    ----------
    detectors, beams : frozenset of str
        PSD detector and beam names (``beam`` may also be ``-``: unknown).
    gratings : frozenset of str
        FBG grating (sensor) names.
    temperature_sensors : frozenset of str
        Temperature sensor names.
    encoder_channels : frozenset of str
        The channels fitted (``a``, ``b``, ``c``, ``d``): a sample must carry
        exactly those (``-`` for the others).
    actuators : bool
        A ``[hexapod]`` is configured: ``act`` readings are taken.
    """

    detectors: frozenset[str] = field(default_factory=frozenset)
    beams: frozenset[str] = field(default_factory=frozenset)
    gratings: frozenset[str] = field(default_factory=frozenset)
    temperature_sensors: frozenset[str] = field(default_factory=frozenset)
    encoder_channels: frozenset[str] = field(default_factory=frozenset)
    actuators: bool = False

    @classmethod
    def from_config(cls, cfg: Any) -> Vocabulary:
        """The names of a configuration's sections (absent sections: no names).

        Parameters
        ----------
        cfg : antenna_metrology.config.MetrologyConfig

        Returns
        -------
        Vocabulary
            FBG temperature sensors count as gratings (they report a wavelength)
            and as temperature sensors (a bridge may send their temperature).
        """
        psd, fbg, enc = cfg.psd, cfg.fbg, cfg.encoders
        temps = [] if fbg is None else list(fbg.temperature_sensors)
        return cls.from_names(
            detectors=[] if psd is None else [d.name for d in psd.detectors],
            beams=[] if psd is None else [b.name for b in psd.beams],
            gratings=([] if fbg is None else [s.name for s in fbg.sensors])
            + [t.name for t in temps if t.kind == "fbg"],
            temperature_sensors=[t.name for t in temps],
            encoder_channels=[] if enc is None else [k for k in "abcd" if getattr(enc, k)],
            actuators=getattr(cfg, "hexapod", None) is not None,
        )

    @classmethod
    def from_names(
        cls,
        *,
        detectors: Iterable[str] = (),
        beams: Iterable[str] = (),
        gratings: Iterable[str] = (),
        temperature_sensors: Iterable[str] = (),
        encoder_channels: Iterable[str] = (),
        actuators: bool = False,
    ) -> Vocabulary:
        """Build from plain iterables of names.

        Parameters
        ----------
        detectors, beams, gratings, temperature_sensors, encoder_channels : iterable of str
        actuators : bool

        Returns
        -------
        Vocabulary
        """
        return cls(
            frozenset(detectors),
            frozenset(beams),
            frozenset(gratings),
            frozenset(temperature_sensors),
            frozenset(encoder_channels),
            bool(actuators),
        )


@dataclass(frozen=True)
class Reading:
    """One parsed reading.

    Attributes
    ----------
    kind : {"spot", "wl", "temp", "enc", "act"}
    seq : int
    t_s : float
        Unix seconds.
    values : tuple
        The kind's fields after ``t_s``, typed: ``spot`` (frame, detector, beam,
        u_mm, v_mm) with beam ``""`` for ``-``; ``wl`` / ``temp`` (sensor, value);
        ``enc`` (a, b, c, d) with None for ``-``; ``act`` (l1_mm, ..., l6_mm).
    """

    kind: str
    seq: int
    t_s: float
    values: tuple[Any, ...]

    @property
    def stream(self) -> str:
        """The store / archive stream of this reading (``spots``, ``wavelengths``...)."""
        return KINDS[self.kind]


def _int(text: str, what: str, seq: int | None) -> int:
    if not _INT.fullmatch(text):
        raise ProtocolError(f"{what}: expected an integer, got {text[:24]!r}", seq)
    v = int(text)
    if not -(2**63) <= v < 2**63:
        raise ProtocolError(f"{what}: integer out of 64-bit range", seq)
    return v


def _float(text: str, what: str, seq: int | None, *, nan_ok: bool) -> float:
    if not _FLOAT.fullmatch(text):
        raise ProtocolError(f"{what}: expected a number, got {text[:24]!r}", seq)
    v = float(text)
    if math.isnan(v):
        if not nan_ok:
            raise ProtocolError(f"{what}: NaN not allowed", seq)
    elif not math.isfinite(v) or abs(v) > MAX_MAGNITUDE:
        # the table grammar (docs/formats.md): beyond 1e100 nothing measured here is near
        raise ProtocolError(f"{what}: out of range (at most {MAX_MAGNITUDE:g})", seq)
    elif v == 0.0 and NONZERO_MANTISSA_RE.match(text):  # "1e-400", as the tables refuse it
        raise ProtocolError(f"{what}: non-zero number underflows to 0", seq)
    return v


def _name(text: str, what: str, allowed: frozenset[str], seq: int | None) -> str:
    if not _NAME.fullmatch(text):
        raise ProtocolError(f"{what}: expected a name, got {text[:24]!r}", seq)
    if text not in allowed:
        raise ProtocolError(f"unknown {what} {text!r}", seq)
    return text


def parse_line(line: bytes | str, vocabulary: Vocabulary) -> Reading | str:
    """Parse one line of the protocol.

    Parameters
    ----------
    line : bytes or str
        The line, with or without its ``\\n`` (and ``\\r``).
    vocabulary : Vocabulary
        The configured names.

    Returns
    -------
    Reading or str
        The reading, or for a ``hello`` line the client's name.

    Raises
    ------
    ProtocolError
        Anything else: not UTF-8, too long, an unknown kind or name, a field
        count, a number or a range that is wrong. ``seq`` is set when it was read.
    """
    if isinstance(line, bytes):
        if len(line) > MAX_LINE_BYTES:
            raise ProtocolError(f"line longer than {MAX_LINE_BYTES} bytes")
        try:
            text = line.decode("utf-8")
        except UnicodeDecodeError:
            raise ProtocolError("not UTF-8") from None
    else:
        text = line
        if len(text.encode("utf-8", "surrogatepass")) > MAX_LINE_BYTES:
            raise ProtocolError(f"line longer than {MAX_LINE_BYTES} bytes")
    text = text.removesuffix("\n").removesuffix("\r")
    parts = text.split(" ")
    kind = parts[0]
    if kind == "hello":
        if len(parts) != 2 or not _NAME.fullmatch(parts[1]):
            raise ProtocolError("hello: expected 'hello <name>' (letters, digits, _.:/+-)")
        return parts[1]
    if kind not in _FIELDS:
        raise ProtocolError(f"unknown reading kind {kind[:16]!r}; expected one of {list(KINDS)}")
    seq = None
    if len(parts) >= 2 and _INT.fullmatch(parts[1]):
        seq = int(parts[1])
        if not 0 <= seq < 2**63:
            raise ProtocolError("seq: expected an integer in [0, 2**63)", None)
    if len(parts) != _FIELDS[kind]:
        raise ProtocolError(
            f"{kind}: expected {_FIELDS[kind]} space-separated fields, got {len(parts)}", seq
        )
    if seq is None:
        raise ProtocolError(f"seq: expected an integer in [0, 2**63), got {parts[1][:24]!r}")
    t = _float(parts[2], "t_s", seq, nan_ok=False)
    if not T_MIN_S <= t < T_MAX_S:
        raise ProtocolError("t_s: expected Unix seconds (2000..2200)", seq)
    v = vocabulary
    if kind == "spot":
        frame = _int(parts[3], "frame", seq)
        if frame < 0:
            raise ProtocolError("frame: expected >= 0", seq)
        det = _name(parts[4], "detector", v.detectors, seq)
        beam = "" if parts[5] == "-" else _name(parts[5], "beam", v.beams, seq)
        u = _float(parts[6], "u_mm", seq, nan_ok=True)
        w = _float(parts[7], "v_mm", seq, nan_ok=True)
        if math.isnan(u) != math.isnan(w):  # as the spots file format: a lost spot has both NaN
            raise ProtocolError("u_mm, v_mm: NaN in one only (a lost spot has both NaN)", seq)
        return Reading(kind, seq, t, (frame, det, beam, u, w))
    if kind in ("wl", "temp"):
        allowed = v.gratings if kind == "wl" else v.temperature_sensors
        sensor = _name(parts[3], "grating" if kind == "wl" else "temperature sensor", allowed, seq)
        what = "wavelength_nm" if kind == "wl" else "temperature_c"
        x = _float(parts[4], what, seq, nan_ok=True)
        if kind == "wl" and x <= 0:
            raise ProtocolError("wavelength_nm: expected > 0", seq)
        if kind == "temp" and x < -273.15:
            raise ProtocolError("temperature_c: below absolute zero", seq)
        return Reading(kind, seq, t, (sensor, x))
    if kind == "act":  # the six strut length changes in force (mm), all finite
        if not v.actuators:
            raise ProtocolError("act: the configuration has no [hexapod]", seq)
        return Reading(
            kind, seq, t,
            tuple(_float(c, f"l{i}_mm", seq, nan_ok=False) for i, c in enumerate(parts[3:], 1)),
        )  # fmt: skip
    counts: list[int | None] = []
    for ch, cell in zip("abcd", parts[3:7], strict=True):
        if cell == "-":
            if ch in v.encoder_channels:
                raise ProtocolError(f"{ch}_counts: missing (the channel is configured)", seq)
            counts.append(None)
        else:
            if ch not in v.encoder_channels:
                raise ProtocolError(f"{ch}_counts: the channel is not configured ('-')", seq)
            counts.append(_int(cell, f"{ch}_counts", seq))
    return Reading(kind, seq, t, tuple(counts))


def format_reading(r: Reading) -> str:
    """The protocol line of a reading (with its newline): the inverse of :func:`parse_line`.

    Parameters
    ----------
    r : Reading

    Returns
    -------
    str
    """
    if r.kind == "spot":
        frame, det, beam, u, v = r.values
        cells = [str(frame), det, beam or "-", repr(float(u)), repr(float(v))]
    elif r.kind in ("wl", "temp"):
        cells = [r.values[0], repr(float(r.values[1]))]
    elif r.kind == "act":
        cells = [repr(float(v)) for v in r.values]
    else:
        cells = ["-" if c is None else str(int(c)) for c in r.values]
    return " ".join([r.kind, str(r.seq), repr(float(r.t_s)), *cells]) + "\n"
