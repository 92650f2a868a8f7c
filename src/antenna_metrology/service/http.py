"""The monitor's HTTP API and web dashboard (FastAPI, served by uvicorn).

Like the TANGO device, the HTTP server runs in its own process beside the monitor
and reads the store read-only (docs/monitor.md, "HTTP API and dashboard"): the
store is the bus. It serves

* ``GET /api/state``: the monitor's latest snapshot with its age;
* ``GET /api/health`` and ``GET /metrics`` (Prometheus text): per-chain status,
  lag, rates, latency, counters of refused input;
* ``GET /api/config``: the configuration in use;
* ``GET /api/streams`` and ``GET /api/series/{stream}``: time series over the
  store (SQLite, the live hour) and the archive (Parquet by DuckDB, the finished
  hours), decimated into time buckets for long ranges (:mod:`.series`);
* ``GET /api/hysteresis``: the elevation correction binned by elevation, one
  curve per direction of motion;
* ``GET /api/events``;
* ``GET /api/live``: server-sent events, at most one message per ``live_period_s``
  with the rows stored since the last one (at most ``live_max_rows`` per stream,
  evenly thinned): a slow browser gets fewer points, never a backlog;
* ``POST /api/commands/{name}``: the operator's actions, which need the token
  configured on the server (``Authorization: Bearer TOKEN``); without a configured
  token the API is read-only;
* ``/``: the dashboard (static files, uPlot vendored, no build step).

FastAPI and uvicorn are an optional extra (``pip install 'antenna-metrology[http]'``);
this module imports them, nothing else in the package does at import time.
"""

from __future__ import annotations

import asyncio
import enum
import hmac
import json
import logging
import math
import re
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from fastapi import Depends, FastAPI, HTTPException, Query, Request
from fastapi import Path as FastPath
from fastapi.responses import FileResponse, JSONResponse, PlainTextResponse, StreamingResponse
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from fastapi.staticfiles import StaticFiles
from pydantic import BeforeValidator
from starlette.concurrency import run_in_threadpool

from ..errors import InputError
from ..io.tables import NONZERO_MANTISSA_RE, PLAIN_INTEGER_RE, PLAIN_NUMBER_RE
from ..results import jsonable
from .monitor import NOT_REFUSED
from .series import query_series
from .store import Store, StoreError

__all__ = ["COMMANDS", "STATIC_DIR", "create_app"]

log = logging.getLogger(__name__)


def _plain(pattern: re.Pattern[str], what: str) -> BeforeValidator:
    """Refuse what Python's int()/float() also take: ``1_0``, other scripts' digits,
    surrounding spaces, ``nan``/``inf`` (the same grammar as the data files, docs/formats.md)."""

    def check(v: Any) -> Any:
        if isinstance(v, str) and not pattern.fullmatch(v):
            raise ValueError(f"expected {what} in plain ASCII digits, got {v[:40]!r}")
        if isinstance(v, str) and float(v) == 0.0 and NONZERO_MANTISSA_RE.match(v):
            raise ValueError(f"number {v[:40]!r} is out of range (it underflows to 0)")
        return v

    return BeforeValidator(check)


_Num = _plain(PLAIN_NUMBER_RE, "a number")
_Int = _plain(PLAIN_INTEGER_RE, "an integer")

#: the dashboard's files (HTML, JS, CSS, vendored uPlot)
STATIC_DIR = Path(__file__).with_name("static")
#: operator commands the API accepts (each needs the token); twin_* only on the twin
COMMANDS = ("reset_reference", "apply_corrections", "twin_fault", "twin_clear")
#: detected-fault kinds that set one reading aside rather than fail a sensor
TRANSIENT_KINDS = ("rejected",)
#: the streams the live feed sends (outputs; raw inputs are 1 kHz: query them instead)
LIVE_STREAMS = (
    "subreflector_poses",
    "psd_poses",
    "platform_poses",
    "struts",
    "elevation",
    "strain_windows",
    "twin_truth",
)


def _streams() -> dict[str, Any]:
    from ..pipeline.chains import OUTPUT_STREAMS
    from .monitor import INPUT_STREAMS

    return {**INPUT_STREAMS, **OUTPUT_STREAMS}


#: the write token's scheme in the published schema (checked by the command route itself)
BEARER = HTTPBearer(auto_error=False, description="the write token (--http-token-file)")
# the path parameters as enumerations: the published schema lists the valid values
StreamName = enum.Enum("StreamName", {k: k for k in _streams()}, type=str)
CommandName = enum.Enum("CommandName", {k: k for k in COMMANDS}, type=str)


class _Reader:
    """The store opened read-only on first use, one query at a time (one connection)."""

    def __init__(self, path: Path):
        self.path = path
        self.lock = threading.Lock()
        self._store: Store | None = None

    def __call__(self, fn: Callable[[Store], Any]) -> Any:
        with self.lock:
            if self._store is None:
                if not self.path.exists():
                    raise HTTPException(503, f"no store yet at {self.path}")
                streams = _streams()
                probe = Store(self.path, {}, readonly=True)
                try:
                    present = set(probe.tables())
                finally:
                    probe.close()
                self._store = Store(
                    self.path, {k: v for k, v in streams.items() if k in present}, readonly=True
                )
            return fn(self._store)

    def close(self) -> None:
        with self.lock:
            if self._store is not None:
                self._store.close()
                self._store = None


class _Faults:
    """Sensor faults detected by the chains and not yet gone, and the twin's injected
    ones, kept up to date from the store's events (read incrementally)."""

    def __init__(self) -> None:
        self.rowid = 0
        self.detected: dict[tuple[str, str, str], float] = {}
        self.injected: dict[tuple[str, str], float] = {}

    def update(self, store: Store) -> dict[str, Any]:
        self.rowid, evs = store.events_after(self.rowid)
        for e in evs:
            d = e["detail"] if isinstance(e["detail"], dict) else {}
            # a PSD spot rejected by the robust re-solve names its spot, not a sensor
            name = d.get("sensor", d.get("spot", ""))
            key = (str(e["source"]), str(name), str(d.get("kind", "")))
            if e["kind"] == "fault-detected":
                self.detected[key] = e["t_s"]
            elif e["kind"] == "fault-gone":
                self.detected.pop(key, None)
            elif e["kind"] == "fault-injected":
                self.injected[key[1:]] = e["t_s"]
            elif e["kind"] == "fault-cleared":
                self.injected.pop(key[1:], None)
            elif e["kind"] == "start" and e["source"] == "monitor":
                self.detected.clear()  # a restarted monitor detects afresh
                self.injected.clear()  # and the twin's faults are not carried over
        return {
            # severity: "fault" for a failed sensor (stuck, lost, ...); "transient" for
            # one reading set aside (a spot rejected by the robust re-solve): amber, not red
            "detected": [
                {
                    "chain": c,
                    "sensor": s,
                    "kind": k,
                    "since_s": t,
                    "severity": "transient" if k in TRANSIENT_KINDS else "fault",
                }
                for (c, s, k), t in sorted(self.detected.items())
            ],
            "injected": [
                {"sensor": s, "kind": k, "since_s": t}
                for (s, k), t in sorted(self.injected.items())
            ],
        }


def _json(doc: Any, status: int = 200) -> JSONResponse:
    # JSON has no NaN: a quantity not measured is null (results.jsonable)
    return JSONResponse(jsonable(doc), status_code=status)


def _health(snap: dict[str, Any] | None, now: float, stale_after_s: float) -> dict[str, Any]:
    if not snap:
        return {"status": "no-data", "reason": "the monitor has published nothing yet"}
    age = now - float(snap.get("t_s", 0.0))
    chains = snap.get("chains") or {}
    h = snap.get("health") or {}
    counters = h.get("counters") or {}
    # by reason; "refused" is their total, "duplicate" a re-send acknowledged, "paused"
    # a back-pressure pause: none of those is a refusal
    refused = {k: v for k, v in counters.items() if k not in NOT_REFUSED}
    if age > stale_after_s:
        status, reason = "stale", f"last snapshot {age:.1f} s old (> {stale_after_s:g} s)"
    elif any(v == "fault" for v in chains.values()):
        status, reason = "fault", "a chain is in fault"
    elif any(v != "ok" for v in chains.values()):
        status, reason = "degraded", "a chain is not ok"
    else:
        status, reason = "ok", ""
    return {
        "status": status,
        "reason": reason,
        "snapshot_age_s": age,
        "chains": chains,
        "readings_per_s": h.get("readings_per_s"),
        "outputs_per_s": h.get("outputs_per_s"),
        "latency_p50_ms": h.get("latency_p50_ms"),
        "latency_p99_ms": h.get("latency_p99_ms"),
        "uptime_s": h.get("uptime_s"),
        "batches": h.get("batches"),
        "refused": refused,
        "duplicates": counters.get("duplicate", 0) + counters.get("already-stored", 0),
        "counters": counters,
        "note": "rates are the monitor's since its start, as of the last snapshot",
    }


def _hysteresis(el: dict[str, np.ndarray], truth: dict[str, np.ndarray], bin_deg: float):
    """Correction and truth binned by elevation, per direction of motion."""
    out: dict[str, Any] = {"bin_deg": bin_deg}
    e = np.asarray(el.get("elevation_deg", ()), dtype=float)
    if e.size == 0:
        return {**out, "elevation_deg": [], "up_arcsec": [], "down_arcsec": []}
    lo = math.floor(np.nanmin(e) / bin_deg) * bin_deg if np.isfinite(e).any() else 0.0
    hi = math.ceil(np.nanmax(e) / bin_deg) * bin_deg if np.isfinite(e).any() else 0.0
    nb = max(1, round((hi - lo) / bin_deg))
    centres = lo + (np.arange(nb) + 0.5) * bin_deg

    def binned(x, y, sel):
        k = np.floor((x[sel] - lo) / bin_deg).astype(int).clip(0, nb - 1)
        ok = np.isfinite(y[sel])
        s = np.bincount(k[ok], y[sel][ok], minlength=nb)
        n = np.bincount(k[ok], minlength=nb)
        with np.errstate(invalid="ignore"):
            return np.where(n > 0, s / np.maximum(n, 1), np.nan) * 3600.0

    c = np.asarray(el.get("correction_deg", np.full(e.size, np.nan)), dtype=float)
    d = np.asarray(el.get("direction", np.zeros(e.size)), dtype=float)
    moving = _moving(np.asarray(el.get("t_s", np.arange(e.size)), dtype=float), e)
    out["elevation_deg"] = centres
    # samples at rest are left out of both curves and of the truth's alike (a rest
    # keeps the last direction: it would mix a parked error into one direction's bin)
    out["up_arcsec"] = binned(e, c, (d > 0) & moving)
    out["down_arcsec"] = binned(e, c, (d < 0) & moving)
    te = np.asarray(truth.get("elevation_deg", ()), dtype=float)
    tb = np.asarray(truth.get("bearing_deg", ()), dtype=float)
    if te.size > 1:
        # the truth's direction from its own motion (the twin's profile)
        tt = np.asarray(truth.get("t_s", np.arange(te.size)), dtype=float)
        v = np.gradient(te, tt) if np.all(np.diff(tt) > 0) else np.gradient(te)
        mv = np.abs(v) > MOVING_DEG_S
        out["truth_up_arcsec"] = binned(te, tb, (v > 0) & mv)
        out["truth_down_arcsec"] = binned(te, tb, (v < 0) & mv)
    return out


#: slower than this the axis is at rest for the hysteresis curves (deg/s; sidereal
#: tracking is 0.004 deg/s at most)
MOVING_DEG_S = 1e-3


def _moving(t: np.ndarray, e: np.ndarray) -> np.ndarray:
    if e.size < 2 or not np.all(np.diff(t) > 0):
        return np.ones(e.size, dtype=bool)
    return np.abs(np.gradient(e, t)) > MOVING_DEG_S


def _prometheus(health: dict[str, Any]) -> str:
    lines = []

    def metric(name: str, value: Any, help_: str, labels: str = "") -> None:
        if value is None or (isinstance(value, float) and not math.isfinite(value)):
            return
        if f"# HELP antmet_{name} " not in "".join(lines):
            lines.append(f"# HELP antmet_{name} {help_}\n# TYPE antmet_{name} gauge\n")
        lines.append(f"antmet_{name}{labels} {float(value):.6g}\n")

    metric("snapshot_age_seconds", health.get("snapshot_age_s"), "age of the last snapshot")
    metric("readings_per_second", health.get("readings_per_s"), "readings stored per second")
    metric("outputs_per_second", health.get("outputs_per_s"), "outputs stored per second")
    p99 = health.get("latency_p99_ms")
    metric("latency_p99_seconds", None if p99 is None else p99 / 1e3, "arrival to published")
    for chain, st in (health.get("chains") or {}).items():
        metric("chain_ok", 1.0 if st == "ok" else 0.0, "1: chain ok", f'{{chain="{chain}"}}')
    for k, v in (health.get("counters") or {}).items():
        metric("input_total", v, "input counters by kind", f'{{kind="{k}"}}')
    return "".join(lines)


def create_app(
    store_path: str | Path,
    *,
    archive: str | Path | None = None,
    config_path: str | Path | None = None,
    token: str | None = None,
    stale_after_s: float = 2.0,
    command_timeout_s: float = 5.0,
    live_period_s: float = 0.2,
    live_max_rows: int = 200,
) -> FastAPI:
    """The HTTP API and dashboard over a monitor's store.

    Parameters
    ----------
    store_path : str or Path
        The monitor's ``--store`` (opened read-only; commands are posted to it).
    archive : str or Path, optional
        The monitor's ``--archive`` (finished hours); default: beside the store.
    config_path : str or Path, optional
        The configuration in use (served by ``/api/config``).
    token : str, optional
        The write token; None: the API is read-only (every command refused, 403).
    stale_after_s : float
        A snapshot older than this is ``stale`` in ``/api/health`` (s).
    command_timeout_s : float
        How long a command waits for the monitor's answer before it is withdrawn (s).
    live_period_s : float
        The live feed's period (s): at most one message per period.
    live_max_rows : int
        Rows per stream per live message at most (evenly thinned beyond).

    Returns
    -------
    fastapi.FastAPI
    """
    store_path = Path(store_path)
    if archive is None:
        archive = store_path.with_name(store_path.stem + "-archive")
    archive = Path(archive)
    if token is not None and len(token) < 16:
        raise InputError("the HTTP write token must have at least 16 characters")
    reader = _Reader(store_path)
    faults = _Faults()
    config_doc: dict[str, Any] | None = None
    if config_path is not None:
        from ..config import load_config

        config_doc = {
            "path": str(config_path),
            "config": load_config(config_path).model_dump(mode="json"),
        }

    app = FastAPI(
        title="antenna-metrology monitor",
        version=_version(),
        description="The live metrology of a radio telescope: the monitor's store and archive.",
        # the interactive pages load their scripts from a CDN: offline they are blank, so
        # only the schema itself is served (/openapi.json)
        docs_url=None,
        redoc_url=None,
    )

    @app.exception_handler(InputError)
    async def _bad_request(request: Request, exc: InputError) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=422)

    @app.exception_handler(StoreError)
    async def _store_error(request: Request, exc: StoreError) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=503)

    async def read(fn: Callable[[Store], Any]) -> Any:
        return await run_in_threadpool(reader, fn)

    @app.get("/", include_in_schema=False)
    async def index() -> FileResponse:
        return FileResponse(STATIC_DIR / "index.html", media_type="text/html")

    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")

    @app.get("/api/state", summary="The monitor's latest snapshot")
    async def state() -> JSONResponse:
        return _json(await read(state_doc))

    def state_doc(s: Store) -> dict[str, Any]:
        snap, active = s.snapshot(), faults.update(s)
        now = time.time()
        h = _health(snap, now, stale_after_s)
        return {
            "snapshot": snap,
            "faults": active,
            "age_s": None if not snap else now - float(snap.get("t_s", 0.0)),
            "health": h["status"],
            "health_reason": h["reason"],
            "writable": token is not None,
            "twin": bool(snap and snap.get("truth")),
            "now_s": now,
        }

    @app.get("/api/health", summary="Per-chain status, lag, rates, refused input")
    async def health() -> JSONResponse:
        snap = await read(lambda s: s.snapshot())
        return _json(_health(snap, time.time(), stale_after_s))

    @app.get("/metrics", summary="Health as Prometheus text", response_class=PlainTextResponse)
    async def metrics() -> PlainTextResponse:
        snap = await read(lambda s: s.snapshot())
        return PlainTextResponse(_prometheus(_health(snap, time.time(), stale_after_s)))

    @app.get("/api/config", summary="The configuration in use")
    async def config() -> JSONResponse:
        if config_doc is None:
            raise HTTPException(404, "the server was started without the configuration")
        return _json(config_doc)

    @app.get("/api/streams", summary="Streams, their columns and where their rows are")
    async def streams() -> JSONResponse:
        def work(s: Store) -> dict[str, Any]:
            out = {}
            for name, schema in s.streams.items():
                out[name] = {
                    "description": schema.name,
                    "columns": [
                        {"name": c.name, "kind": c.kind, "description": c.description}
                        for c in schema.columns
                    ],
                    "store_rows": s.count(name),
                    "archived": (archive / f"stream={name}").is_dir(),
                }
            return out

        return _json(await read(work))

    @app.get("/api/series/{stream}", summary="A stream over a range, decimated if long")
    async def series(
        stream: Annotated[StreamName, FastPath(description="a stream of the store")],
        since: Annotated[float, Query(description="Unix seconds"), _Num],
        until: Annotated[float, Query(description="Unix seconds, exclusive"), _Num],
        max_points: Annotated[int, Query(ge=1, le=100_000), _Int] = 2000,
        columns: Annotated[str | None, Query(description="comma-separated")] = None,
        sensor: str | None = None,
        leg: str | None = None,
    ) -> JSONResponse:
        stream_s = str(stream.value)
        match = {k: v for k, v in (("sensor", sensor), ("leg", leg)) if v is not None}
        cols = None if columns is None else [c for c in columns.split(",") if c]

        def work(s: Store) -> Any:
            if stream_s not in s.streams:
                have = sorted(s.streams)
                raise HTTPException(404, f"no stream {stream_s!r} in this store: {have}")
            return query_series(
                stream_s,
                store=s,
                archive=archive,
                since_s=since,
                until_s=until,
                max_points=max_points,
                columns=cols,
                match=match or None,
            )

        res = await read(work)
        return _json({**res.as_dict(), "points": len(res)})

    @app.get("/api/hysteresis", summary="Elevation correction against elevation, per direction")
    async def hysteresis(
        since: Annotated[float, Query(description="Unix seconds"), _Num],
        until: Annotated[float, Query(description="Unix seconds, exclusive"), _Num],
        bin_deg: Annotated[
            float, Query(ge=0.01, le=90.0, description="bin width (deg)"), _Num
        ] = 1.0,
    ) -> JSONResponse:
        if not math.isfinite(bin_deg):
            raise InputError(f"bin_deg: expected a finite width (deg), got {bin_deg}")

        def work(s: Store) -> Any:
            kw = dict(store=s, archive=archive, since_s=since, until_s=until, max_points=50_000)
            el = query_series("elevation", **kw).columns if "elevation" in s.streams else {}
            tr = query_series("twin_truth", **kw).columns if "twin_truth" in s.streams else {}
            return _hysteresis(el, tr, bin_deg)

        return _json(await read(work))

    @app.get("/api/events", summary="The latest events (faults, commands, starts, stops)")
    async def events(
        since: Annotated[float | None, Query(description="Unix seconds"), _Num] = None,
        limit: Annotated[int, Query(ge=1, le=10_000), _Int] = 200,
    ) -> JSONResponse:
        if since is not None and not math.isfinite(since):
            raise InputError(f"since: expected finite Unix seconds, got {since}")
        evs = await read(lambda s: s.events())
        if since is not None:
            evs = [e for e in evs if e["t_s"] is not None and e["t_s"] >= since]
        return _json(evs[-limit:])

    @app.get("/api/live", summary="Server-sent events: new rows and the snapshot")
    async def live(request: Request) -> StreamingResponse:
        async def gen():
            cursors: dict[str, int] = {}
            last_snap, last_sent = None, -math.inf
            while True:
                if await request.is_disconnected():
                    break

                def work(s: Store) -> tuple[Any, dict[str, Any]]:
                    rows = {}
                    for name in LIVE_STREAMS:
                        if name not in s.streams:
                            continue
                        top, cols = s.read_after(name, cursors.get(name, -1), live_max_rows)
                        cursors[name] = top
                        if cols and len(cols.get("t_s", ())):
                            rows[name] = cols
                    return state_doc(s), rows

                try:
                    doc, rows = await read(work)
                except HTTPException:
                    doc, rows = None, {}
                snap = (doc or {}).get("snapshot")
                now = time.monotonic()
                # a new snapshot, or once a second anyway: the page sees a monitor that
                # stopped publishing turn stale (its age grows) instead of a frozen "live"
                if doc is not None and (
                    (snap or {}).get("t_s") != last_snap or now - last_sent >= 1.0
                ):
                    last_snap, last_sent = (snap or {}).get("t_s"), now
                    yield f"event: state\ndata: {json.dumps(jsonable(doc))}\n\n"
                if rows:
                    yield f"event: rows\ndata: {json.dumps(jsonable(rows))}\n\n"
                await asyncio.sleep(live_period_s)

        return StreamingResponse(
            gen(),
            media_type="text/event-stream",
            headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"},
        )

    @app.post(
        "/api/commands/{name}",
        summary="An operator command (needs the write token)",
        responses={
            200: {"description": "done: the monitor's answer"},
            401: {"description": "missing or wrong token"},
            403: {"description": "read-only server (no token configured)"},
            409: {"description": "the monitor refused it (its error)"},
            503: {"description": "the monitor is not running (no recent snapshot)"},
            504: {"description": "no answer in time: withdrawn, never run later"},
        },
    )
    async def post_command(
        name: Annotated[CommandName, FastPath(description="the command")],
        request: Request,
        credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(BEARER)] = None,
    ) -> JSONResponse:
        if token is None:
            raise HTTPException(403, "read-only: the server has no write token (--http-token-file)")
        given = credentials.credentials if credentials is not None else ""
        if not given or not hmac.compare_digest(given.encode(), token.encode()):
            raise HTTPException(
                401, "missing or wrong token (Authorization: Bearer TOKEN)",
                headers={"WWW-Authenticate": "Bearer"},
            )  # fmt: skip
        name_s = str(name.value)
        body = await request.body()
        try:
            args = json.loads(body) if body.strip() else {}
        except (ValueError, UnicodeDecodeError):
            raise HTTPException(422, "the body must be a JSON object of arguments") from None
        if not isinstance(args, dict):
            raise HTTPException(422, f"the body must be a JSON object, got {type(args).__name__}")
        snap = await read(lambda s: s.snapshot())
        age = None if not snap else time.time() - float(snap.get("t_s", 0.0))
        if age is None or age > max(10.0, 5 * stale_after_s):
            why = "no snapshot yet" if age is None else f"last snapshot {age:.0f} s ago"
            raise HTTPException(503, f"the monitor is not running ({why}): nothing posted")
        cid = await read(lambda s: s.post_command(name_s, args, "http"))
        deadline = time.monotonic() + command_timeout_s
        while time.monotonic() < deadline:
            answer = await read(lambda s: s.command_answer(cid))
            if answer is not None:
                return _json({"id": cid, **answer}, 200 if answer.get("ok") else 409)
            await asyncio.sleep(0.05)
        timeout = {"ok": False, "error": f"no answer from the monitor in {command_timeout_s:g} s"}
        withdrawn = await read(lambda s: s.withdraw_command(cid, timeout))
        if not withdrawn:  # answered just now
            answer = await read(lambda s: s.command_answer(cid)) or timeout
            return _json({"id": cid, **answer}, 200 if answer.get("ok") else 409)
        return _json({"id": cid, **timeout}, 504)

    return app


def _version() -> str:
    from .. import __version__

    return str(__version__)
