"""The TANGO device server that publishes the monitor's results to a telescope control system.

The store is the bus (docs/monitor.md, "Control system (TANGO)"): the monitor writes
a ``snapshot`` row after every committed batch and answers the commands posted in
the store between batches. This device runs in its own process, opens the store
read-only and

* exposes the snapshot as read attributes (:data:`ATTRIBUTES`: value, unit and
  description in the attribute properties; the timestamp of each attribute is the
  time its quantity was measured). An attribute whose quantity's status is not
  ``ok``, or read from a snapshot older than ``StaleAfterS``, has quality
  ``ATTR_INVALID``: a stale or failed number is never presented as current;
* sets its State: ``ON`` when every chain is ``ok``, ``ALARM`` when one is
  degraded (or has no data), ``FAULT`` when one is in fault, the snapshot is stale
  or the store cannot be read, with the reason in Status;
* pushes change and archive events from its own thread, at ``EventRateHz``, for
  every attribute whose value or quality changed (and for State and Status);
* has the commands ``ResetReference``, ``EnableCorrections`` and
  ``DisableCorrections``, which post to the store's ``commands`` table and wait
  for the monitor's answer, refused unless the device property ``AllowWrites``
  is true.

PyTango is an optional extra (``pip install 'antenna-metrology[service]'``): this
module imports it, nothing else in the package does at import time.
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tango
from tango import AttrQuality, DevState
from tango.server import Device, attribute, command, device_property

from .store import Store, StoreError

__all__ = [
    "ATTRIBUTES",
    "CHAINS",
    "MetrologyMonitor",
    "PublishedAttribute",
    "device_class",
    "device_state",
    "published_values",
    "server_args",
]

log = logging.getLogger(__name__)

#: the chains whose status the snapshot's ``chains`` entry carries
CHAINS = ("psd", "fbg", "hexapod", "encoders")

_NAN6 = [math.nan] * 6
_POSE_UNIT = "mm, mm, mm, deg, deg, deg"
_POSE_FIELDS = "x_mm, y_mm, z_mm, rx_deg, ry_deg, rz_deg"
_STRUT_FIELDS = "L1, L2, L3, L4, L5, L6"


@dataclass(frozen=True)
class PublishedAttribute:
    """One read attribute of the device and where its value comes from in the snapshot.

    Attributes
    ----------
    name : str
        TANGO attribute name.
    kind : str
        ``"float"`` (scalar double), ``"vector"`` (spectrum of 6 doubles), ``"str"`` or ``"bool"``.
    unit : str
        The attribute's unit property ("" when it has none).
    doc : str
        Its description property.
    section : str or None
        The snapshot's key (``subreflector``, ``psd``, ``platform``, ``struts``,
        ``elevation``, ``chains``, ``health``); None for the snapshot's age.
    key : str
        The entry of the section holding the value.
    gate : str
        When the value is valid (snapshot fresh in every case): ``"status"`` (the
        section's ``status`` is ``ok``), ``"fresh"`` (always) or ``"finite"`` (the
        value is a finite number).
    """

    name: str
    kind: str
    unit: str
    doc: str
    section: str | None
    key: str
    gate: str


def _pose_attrs(prefix: str, section: str, what: str) -> list[PublishedAttribute]:
    return [
        PublishedAttribute(
            f"{prefix}Pose", "vector", _POSE_UNIT, f"{what} ({_POSE_FIELDS})", section, "pose",
            "status",
        ),
        PublishedAttribute(
            f"{prefix}Sigma", "vector", _POSE_UNIT,
            f"{what}: standard deviation of each component ({_POSE_FIELDS})", section,
            "sigma", "status",
        ),
        PublishedAttribute(
            f"{prefix}Status", "str", "",
            f"{what}: status (ok when the pose is usable)", section, "status", "fresh",
        ),
    ]  # fmt: skip


#: every read attribute, in the order of docs/monitor.md
ATTRIBUTES: tuple[PublishedAttribute, ...] = (
    *_pose_attrs("Subreflector", "subreflector", "Subreflector pose (PSD, FBG or both fused)"),
    PublishedAttribute(
        "SubreflectorSource", "str", "",
        "Which chains gave the subreflector pose: fused, psd or fbg", "subreflector", "from",
        "fresh",
    ),
    *_pose_attrs("Psd", "psd", "Subreflector pose from the PSD chain alone"),
    *_pose_attrs("Platform", "platform", "Fixed-platform pose from the FBG chain"),
    PublishedAttribute(
        "StrutCorrections", "vector", "mm",
        f"Hexapod strut length corrections ({_STRUT_FIELDS})", "struts", "correction_mm",
        "status",
    ),
    PublishedAttribute(
        "StrutSigma", "vector", "mm",
        f"Hexapod strut corrections: standard deviation ({_STRUT_FIELDS})", "struts", "sigma_mm",
        "status",
    ),
    PublishedAttribute(
        "StrutStatus", "str", "", "Hexapod strut corrections: status", "struts", "status",
        "fresh",
    ),
    PublishedAttribute(
        "CorrectionsApplied", "bool", "",
        "True when the monitor applies the strut corrections (EnableCorrections)", "struts",
        "applied", "fresh",
    ),
    PublishedAttribute(
        "ElevationDeg", "float", "deg", "Elevation angle from the encoders", "elevation",
        "elevation_deg", "finite",
    ),
    PublishedAttribute(
        "ElevationCorrection", "float", "deg", "Elevation-axis correction (encoder model)",
        "elevation", "correction_deg", "status",
    ),
    PublishedAttribute(
        "ElevationSigma", "float", "deg", "Elevation correction: standard deviation",
        "elevation", "sigma_deg", "status",
    ),
    PublishedAttribute(
        "ElevationStatus", "str", "", "Elevation correction: status", "elevation", "status",
        "fresh",
    ),
    *(
        PublishedAttribute(
            f"{label}ChainStatus", "str", "",
            f"Status of the {chain} chain: ok, degraded, fault, no-data (absent: not configured)",
            "chains", chain, "fresh",
        )
        for chain, label in zip(CHAINS, ("Psd", "Fbg", "Hexapod", "Encoders"), strict=True)
    ),
    PublishedAttribute(
        "Health", "str", "", "The monitor's health (JSON): uptime_s, readings_per_s, "
        "outputs_per_s, batches, latency_p50_ms, latency_p99_ms, counters", "health", "", "fresh",
    ),
    PublishedAttribute(
        "ReadingsPerSecond", "float", "1/s", "Readings stored per second since the monitor started",
        "health", "readings_per_s", "finite",
    ),
    PublishedAttribute(
        "LatencyP99Ms", "float", "ms",
        "99th percentile of the latency from a reading's arrival to its published output",
        "health", "latency_p99_ms", "finite",
    ),
    PublishedAttribute(
        "SnapshotAge", "float", "s", "Seconds since the monitor's latest snapshot (its t_s)",
        None, "", "finite",
    ),
)  # fmt: skip

_BY_NAME = {a.name: a for a in ATTRIBUTES}


def _float(x: Any) -> float:
    try:
        return math.nan if x is None else float(x)
    except (TypeError, ValueError):
        return math.nan


def _default(kind: str) -> Any:
    return {"float": math.nan, "vector": list(_NAN6), "str": "", "bool": False}[kind]


def _convert(kind: str, x: Any) -> Any:
    if kind == "float":
        return _float(x)
    if kind == "vector":
        if not isinstance(x, Sequence) or isinstance(x, str) or len(x) != 6:
            return list(_NAN6)
        return [_float(v) for v in x]
    if kind == "bool":
        return bool(x) if isinstance(x, bool) else False
    if x is None:
        return ""
    return x if isinstance(x, str) else json.dumps(x, allow_nan=False, default=str)


def published_values(
    snapshot: Mapping[str, Any] | None, now_s: float, stale_after_s: float
) -> dict[str, tuple[Any, float, bool]]:
    """Every attribute's value from a snapshot, with its time and validity.

    Parameters
    ----------
    snapshot : mapping or None
        The monitor's snapshot (docs/monitor.md, JSON ``null`` for NaN); None when
        there is none yet (or the store cannot be read).
    now_s : float
        Unix seconds now.
    stale_after_s : float
        A snapshot older than this (s) is stale: every value from it is invalid.

    Returns
    -------
    dict of str -> (value, t_s, valid)
        Per attribute of :data:`ATTRIBUTES`: its value (float, list of 6 floats,
        str or bool; NaN where the snapshot has none), the Unix time it was
        measured (``now_s`` without a snapshot) and whether it may be presented as
        current (else its quality is ``ATTR_INVALID``).
    """
    out: dict[str, tuple[Any, float, bool]] = {}
    snap_t = _float(snapshot.get("t_s")) if snapshot else math.nan
    age = now_s - snap_t
    fresh = math.isfinite(age) and age <= stale_after_s
    for a in ATTRIBUTES:
        if a.section is None:  # the snapshot's age is current whenever there is a snapshot
            out[a.name] = (age, now_s, math.isfinite(age))
            continue
        if not snapshot:
            out[a.name] = (
                "no-data" if a.name.endswith("Status") else _default(a.kind),
                now_s,
                False,
            )
            continue
        sec = snapshot.get(a.section)
        sec = sec if isinstance(sec, Mapping) else {}
        if a.section == "chains":
            raw = sec.get(a.key, "absent")
        elif a.key == "":
            raw = sec
        else:
            raw = sec.get(a.key)
        value = _convert(a.kind, raw)
        t = _float(sec.get("t_s"))
        t = t if math.isfinite(t) else (snap_t if math.isfinite(snap_t) else now_s)
        if a.gate == "status":
            ok = sec.get("status") == "ok"
        elif a.gate == "finite":
            ok = math.isfinite(value)
        else:
            ok = True
        out[a.name] = (value, t, fresh and ok)
    return out


def device_state(
    snapshot: Mapping[str, Any] | None,
    now_s: float,
    stale_after_s: float,
    problem: str = "",
) -> tuple[str, str]:
    """The device's State and Status text from a snapshot.

    Parameters
    ----------
    snapshot : mapping or None
        The monitor's snapshot; None when there is none.
    now_s : float
        Unix seconds now.
    stale_after_s : float
        Age (s) beyond which the snapshot is stale.
    problem : str
        Why the store could not be read ("" when it could).

    Returns
    -------
    state : str
        ``"ON"`` (every chain ok), ``"ALARM"`` (a chain degraded, without data or
        with an unknown status), ``"FAULT"`` (a chain in fault, a stale or missing
        snapshot, an unreadable store).
    status : str
        The reason, one line per finding.
    """
    if problem:
        return "FAULT", problem
    if not snapshot:
        return "FAULT", "no snapshot in the store yet: the monitor has not published"
    age = now_s - _float(snapshot.get("t_s"))
    chains = snapshot.get("chains")
    chains = chains if isinstance(chains, Mapping) else {}
    listed = ", ".join(f"{c}: {chains[c]}" for c in CHAINS if c in chains) or "no chain"
    if not (math.isfinite(age) and age <= stale_after_s):
        how = f"{age:.1f} s old" if math.isfinite(age) else "without a time"
        return "FAULT", (
            f"snapshot stale ({how}, limit {stale_after_s:g} s): is the monitor running? "
            f"(last chains: {listed})"
        )
    faults = [c for c in CHAINS if chains.get(c) == "fault"]
    other = [c for c in CHAINS if c in chains and chains[c] not in ("ok", "fault")]
    if faults:
        return "FAULT", f"chain in fault: {', '.join(faults)} ({listed})"
    if other:
        return "ALARM", f"chain not ok: {', '.join(f'{c} {chains[c]}' for c in other)} ({listed})"
    if not chains:
        return "ALARM", "the snapshot lists no chain"
    return "ON", f"every chain ok ({listed})"


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return type(a) is type(b) and a == b


def _tango_value(kind: str, value: Any) -> Any:
    return [float(v) for v in value] if kind == "vector" else value


def _reader(name: str) -> Callable[[Any], Any]:
    def read(self: MetrologyMonitor) -> tuple[Any, float, AttrQuality]:
        return self._read(name)

    read.__name__ = f"read_{name}"
    return read


def _attribute(name: str) -> attribute:
    a = _BY_NAME[name]
    dtype = {"float": float, "vector": (float,), "str": str, "bool": bool}[a.kind]
    extra = {"max_dim_x": 6} if a.kind == "vector" else {}
    return attribute(
        name=name, dtype=dtype, unit=a.unit, doc=a.doc, label=name, fget=_reader(name), **extra
    )


class MetrologyMonitor(Device):
    """TANGO device publishing the metrology monitor's snapshot (read-only store reader).

    Device properties: ``Store`` (path of the monitor's store), ``AllowWrites``
    (accept the commands; false by default), ``StaleAfterS`` (2 s), ``EventRateHz``
    (10 Hz), ``CommandTimeoutS`` (2 s, below a client's default 3 s timeout).
    """

    Store = device_property(dtype=str, default_value="", doc="Path of the monitor's store file")
    AllowWrites = device_property(
        dtype=bool, default_value=False, doc="Accept ResetReference and Enable/DisableCorrections"
    )
    StaleAfterS = device_property(
        dtype=float, default_value=2.0, doc="A snapshot older than this (s) is stale: FAULT"
    )
    EventRateHz = device_property(
        dtype=float, default_value=10.0, doc="Rate (Hz) of the thread pushing change events"
    )
    CommandTimeoutS = device_property(
        dtype=float, default_value=2.0, doc="How long (s) a command waits for the monitor"
    )

    SubreflectorPose = _attribute("SubreflectorPose")
    SubreflectorSigma = _attribute("SubreflectorSigma")
    SubreflectorStatus = _attribute("SubreflectorStatus")
    SubreflectorSource = _attribute("SubreflectorSource")
    PsdPose = _attribute("PsdPose")
    PsdSigma = _attribute("PsdSigma")
    PsdStatus = _attribute("PsdStatus")
    PlatformPose = _attribute("PlatformPose")
    PlatformSigma = _attribute("PlatformSigma")
    PlatformStatus = _attribute("PlatformStatus")
    StrutCorrections = _attribute("StrutCorrections")
    StrutSigma = _attribute("StrutSigma")
    StrutStatus = _attribute("StrutStatus")
    CorrectionsApplied = _attribute("CorrectionsApplied")
    ElevationDeg = _attribute("ElevationDeg")
    ElevationCorrection = _attribute("ElevationCorrection")
    ElevationSigma = _attribute("ElevationSigma")
    ElevationStatus = _attribute("ElevationStatus")
    PsdChainStatus = _attribute("PsdChainStatus")
    FbgChainStatus = _attribute("FbgChainStatus")
    HexapodChainStatus = _attribute("HexapodChainStatus")
    EncodersChainStatus = _attribute("EncodersChainStatus")
    Health = _attribute("Health")
    ReadingsPerSecond = _attribute("ReadingsPerSecond")
    LatencyP99Ms = _attribute("LatencyP99Ms")
    SnapshotAge = _attribute("SnapshotAge")

    # ------------------------------------------------------------------ life cycle

    def init_device(self) -> None:
        """Read the properties, subscribe-able events, first snapshot, start the event thread."""
        super().init_device()
        self._lock = threading.Lock()
        self._store: Store | None = None
        self._problem = ""
        self._snapshot: dict[str, Any] | None = None
        self._values: dict[str, tuple[Any, float, bool]] = {}
        self._pushed: dict[str, Any] = {}
        for a in ATTRIBUTES:
            self.set_change_event(a.name, True, False)
            self.set_archive_event(a.name, True, False)
        for name in ("State", "Status"):
            self.set_change_event(name, True, False)
            self.set_archive_event(name, True, False)
        self._update()
        self._stop = threading.Event()
        self._thread = threading.Thread(
            target=self._events, name="antmet-tango-events", daemon=True
        )
        self._thread.start()

    def delete_device(self) -> None:
        """Stop the event thread and close the store."""
        stop = getattr(self, "_stop", None)
        if stop is not None:
            stop.set()
            self._thread.join(timeout=5.0)
        with self._lock:
            if self._store is not None:
                self._store.close()
                self._store = None

    def always_executed_hook(self) -> None:
        """Before every client request: read the latest snapshot."""
        self._update()

    # ------------------------------------------------------------------ reading

    def _open(self) -> Store | None:
        # called with the lock held; the store may appear after the device started
        if self._store is None:
            if not self.Store:
                self._problem = "device property Store is not set"
                return None
            try:
                self._store = Store(Path(self.Store), {}, readonly=True)
            except StoreError as exc:
                self._problem = f"cannot open the store: {exc}"
                return None
        return self._store

    def _update(self) -> tuple[str, str]:
        """Read the snapshot, recompute every value and the State; return (state, status)."""
        with self._lock:
            store = self._open()
            snap = None
            if store is not None:
                try:
                    snap = store.snapshot()
                    self._problem = ""
                except Exception as exc:  # sqlite3.Error, bad JSON: say so, never crash
                    self._problem = f"cannot read the store {self.Store}: {exc}"
            now = time.time()
            self._snapshot = snap
            self._values = published_values(snap, now, self.StaleAfterS)
            state, status = device_state(snap, now, self.StaleAfterS, self._problem)
        self.set_state(getattr(DevState, state))
        self.set_status(status)
        return state, status

    def _read(self, name: str) -> tuple[Any, float, AttrQuality]:
        value, t_s, ok = self._values[name]
        quality = AttrQuality.ATTR_VALID if ok else AttrQuality.ATTR_INVALID
        return _tango_value(_BY_NAME[name].kind, value), t_s, quality

    # ------------------------------------------------------------------ events

    def _events(self) -> None:
        period = 1.0 / max(float(self.EventRateHz), 0.1)
        with tango.EnsureOmniThread():
            while not self._stop.wait(period):
                try:
                    self._push_changes()
                except Exception:  # an event that cannot be pushed never stops the thread
                    log.exception("pushing TANGO events failed")

    def _push_changes(self) -> None:
        state, status = self._update()
        snap_t = self._snapshot.get("t_s") if self._snapshot else None
        for a in ATTRIBUTES:
            value, _, ok = self._values[a.name]
            # the age grows continuously: pushed when the snapshot or its validity changes
            key = (snap_t if a.section is None else value, ok)
            last = self._pushed.get(a.name)
            if last is not None and _same(last[0], key[0]) and last[1] == key[1]:
                continue
            self._pushed[a.name] = key
            v, t, q = self._read(a.name)
            self.push_change_event(a.name, v, t, q)
            self.push_archive_event(a.name, v, t, q)
        if self._pushed.get("State") != state:
            self._pushed["State"] = state
            self.push_change_event("State", getattr(DevState, state))
            self.push_archive_event("State", getattr(DevState, state))
        if self._pushed.get("Status") != status:
            self._pushed["Status"] = status
            self.push_change_event("Status", status)
            self.push_archive_event("Status", status)

    # ------------------------------------------------------------------ commands

    @command(dtype_out=str, doc_out="The monitor's answer (JSON)")
    def ResetReference(self) -> str:
        """Reset the chains' reference state (FBG reference wavelengths, encoder references)."""
        return self._post("reset_reference", {})

    @command(dtype_out=str, doc_out="The monitor's answer (JSON)")
    def EnableCorrections(self) -> str:
        """Start applying the hexapod strut corrections."""
        return self._post("apply_corrections", {"enabled": True})

    @command(dtype_out=str, doc_out="The monitor's answer (JSON)")
    def DisableCorrections(self) -> str:
        """Stop applying the hexapod strut corrections."""
        return self._post("apply_corrections", {"enabled": False})

    def _post(self, name: str, args: dict[str, Any]) -> str:
        where = f"MetrologyMonitor.{name}"
        if not self.AllowWrites:
            tango.Except.throw_exception(
                "AntmetWritesRefused",
                f"{name} refused: this device does not accept writes (device property "
                "AllowWrites is false; start it with --allow-writes or set the property); "
                "nothing was posted",
                where,
            )
        _, status = self._update()
        age = self._values["SnapshotAge"][0]
        if not (self._snapshot and math.isfinite(age) and age <= self.StaleAfterS):
            tango.Except.throw_exception(
                "AntmetMonitorDown", f"{name} refused, nothing was posted: {status}", where
            )
        with self._lock:
            store = self._store
        assert store is not None  # a snapshot was read from it
        cid = store.post_command(name, args, origin=f"tango {self.get_name()}")
        deadline = time.monotonic() + float(self.CommandTimeoutS)
        answer = None
        while answer is None and time.monotonic() < deadline:
            time.sleep(0.02)
            with self._lock:
                answer = store.command_answer(cid)
        if answer is None and store.withdraw_command(
            cid, {"ok": False, "error": f"withdrawn by {self.get_name()}: no answer in time"}
        ):
            tango.Except.throw_exception(
                "AntmetCommandTimeout",
                f"{name}: the monitor did not answer within {self.CommandTimeoutS:g} s; the "
                "command was withdrawn (not applied)",
                where,
            )
        if answer is None:  # answered between the last look and the withdrawal
            with self._lock:
                answer = store.command_answer(cid) or {"ok": False, "error": "no answer"}
        if not answer.get("ok", False):
            tango.Except.throw_exception(
                "AntmetCommandFailed",
                f"{name} refused by the monitor: {answer.get('error', answer)}",
                where,
            )
        return json.dumps(answer, default=str)


def device_class(store: str | Path, *, allow_writes: bool = False, **defaults: Any) -> type:
    """A :class:`MetrologyMonitor` whose property defaults are the server's command line.

    Properties set in the TANGO database override these defaults.

    Parameters
    ----------
    store : str or Path
        The store file (made absolute).
    allow_writes : bool
        Default of ``AllowWrites``.
    **defaults
        Defaults of ``StaleAfterS``, ``EventRateHz``, ``CommandTimeoutS`` (floats).

    Returns
    -------
    type
        A device class named ``MetrologyMonitor``.
    """
    ns: dict[str, Any] = {
        "__doc__": MetrologyMonitor.__doc__,
        "__module__": __name__,
        "Store": device_property(dtype=str, default_value=str(Path(store).absolute())),
        "AllowWrites": device_property(dtype=bool, default_value=bool(allow_writes)),
    }
    for key, value in defaults.items():
        if key not in ("StaleAfterS", "EventRateHz", "CommandTimeoutS"):
            raise TypeError(f"unknown device property {key!r}")
        ns[key] = device_property(dtype=float, default_value=float(value))
    return type("MetrologyMonitor", (MetrologyMonitor,), ns)


def server_args(
    instance: str,
    *,
    listen: str = "127.0.0.1",
    port: int = 0,
    nodb_device: str | None = None,
) -> list[str]:
    """The TANGO server's argument vector.

    Parameters
    ----------
    instance : str
        The server instance (``MetrologyMonitor/<instance>`` in the database).
    listen : str
        Address the server listens on (``0.0.0.0``: every interface).
    port : int
        TCP port (0: any free one; give one without a database).
    nodb_device : str, optional
        Run without a TANGO database, serving this one device name.

    Returns
    -------
    list of str
    """
    args = ["MetrologyMonitor", instance, "-ORBendPoint", f"giop:tcp:{listen}:{port or ''}"]
    if nodb_device is not None:
        args += ["-nodb", "-dlist", nodb_device]
    return args
