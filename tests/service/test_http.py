"""The HTTP API (issue 14): series over store + archive, decimation, hysteresis, tokens.

The store is written here directly with known rows (no monitor), so every expected
value is computed from those rows with numpy, independently of the SQL of the
store and of DuckDB over the archive.
"""

from __future__ import annotations

import datetime as dt
import json
import threading
import time

import numpy as np
import pytest

pytest.importorskip("fastapi")
schemathesis = pytest.importorskip("schemathesis")

from fastapi.testclient import TestClient  # noqa: E402
from hypothesis import HealthCheck, settings  # noqa: E402

from antenna_metrology.errors import InputError  # noqa: E402
from antenna_metrology.io.formats import POSE_FIELDS  # noqa: E402
from antenna_metrology.pipeline.chains import OUTPUT_STREAMS  # noqa: E402
from antenna_metrology.service.http import create_app  # noqa: E402
from antenna_metrology.service.monitor import INPUT_STREAMS  # noqa: E402
from antenna_metrology.service.series import BUCKETS_S, bucket_width_s  # noqa: E402
from antenna_metrology.service.store import Store  # noqa: E402

TOKEN = "s3cret-token-of-24-chars"
#: an hour boundary: the first half of the rows is rolled into the archive
T_HOUR = dt.datetime(2026, 12, 12, 22, 0, 0, tzinfo=dt.UTC).timestamp()
N = 600  # 10 Hz over 60 s, 30 s either side of the hour


def _sub_rows(n: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(14)
    t = T_HOUR - 30.0 + np.arange(n) * 0.1
    cols: dict[str, np.ndarray] = {
        "source": np.full(n, "fusion", dtype=object),
        "seq": np.arange(n),
        "arrived_s": t + 0.01,
        "t_s": t,
    }
    for j, name in enumerate(POSE_FIELDS):
        cols[name] = rng.normal(j, 1.0, n)
        cols[name.replace("_mm", "_sigma_mm").replace("_deg", "_sigma_deg")] = np.full(n, 0.1)
    cols["x_mm"][5] = np.nan  # a quantity not measured: null in JSON, skipped by the means
    cols["status"] = np.where(np.arange(n) % 50 == 7, "degraded", "ok").astype(object)
    cols["fusion"] = np.full(n, "ok", dtype=object)
    cols["estimate"] = np.full(n, "fused", dtype=object)
    cols["chi2"] = np.full(n, 1.0)
    cols["dof"] = np.full(n, 6)
    cols["p_value"] = np.full(n, 0.5)
    cols["fbg_dt_s"] = np.zeros(n)
    return cols


def _elevation_rows() -> dict[str, np.ndarray]:
    # up from 10 to 50 deg then down: correction = 0.001 deg * el up, 0.002 * el down
    up = np.linspace(10.0, 50.0, 401)
    down = up[::-1]
    e = np.concatenate([up, down])
    d = np.concatenate([np.ones(401), -np.ones(401)]).astype(int)
    c = np.where(d > 0, 1e-3 * e, 2e-3 * e)
    n = e.size
    t = T_HOUR + 60.0 + np.arange(n) * 0.1
    return {
        "source": np.full(n, "encoders", dtype=object),
        "seq": np.arange(n),
        "arrived_s": t,
        "t_s": t,
        "elevation_deg": e,
        "correction_deg": c,
        "sigma_deg": np.full(n, 1e-4),
        "status": np.full(n, "ok", dtype=object),
        "direction": d,
    }


def _strain_rows() -> dict[str, np.ndarray]:
    t = np.repeat(T_HOUR + 5.0 + np.arange(100) * 0.2, 3)
    sensor = np.tile(np.array(["leg1-a", "leg1-b", "leg2-a"], dtype=object), 100)
    leg = np.array([s.split("-")[0] for s in sensor], dtype=object)
    n = t.size
    return {
        "source": np.full(n, "fbg", dtype=object),
        "seq": np.arange(n),
        "arrived_s": t,
        "t_s": t,
        "sensor": sensor,
        "leg": leg,
        "strain": np.arange(n) * 1e-6,
        "samples": np.full(n, 200),
        "status": np.full(n, "ok", dtype=object),
    }


SNAPSHOT = {
    "t_s": 0.0,  # set at write time
    "chains": {"psd": "ok", "fbg": "degraded"},
    "health": {"readings_per_s": 10.0, "counters": {"accepted": 5, "refused": 2}},
}


@pytest.fixture(scope="module")
def store_path(tmp_path_factory):
    d = tmp_path_factory.mktemp("http")
    path = d / "m.db"
    s = Store(path, {**INPUT_STREAMS, **OUTPUT_STREAMS})
    sub = _sub_rows(N)
    s.append(
        {
            "subreflector_poses": sub,
            "elevation": _elevation_rows(),
            "strain_windows": _strain_rows(),
        },
        state={"snapshot": {**SNAPSHOT, "t_s": time.time()}},
        events=[
            (T_HOUR, "fault-detected", "fbg", {"sensor": "leg1-a", "kind": "stuck"}),
            (T_HOUR + 1, "status", "fbg", {"from": "ok", "to": "degraded"}),
        ],
    )
    moved = s.roll_over(d / "m-archive", before_s=T_HOUR)
    assert moved["subreflector_poses"] == 300  # the first half is now in the archive
    s.close()
    return path


@pytest.fixture(scope="module")
def client(store_path):
    app = create_app(store_path, token=TOKEN, command_timeout_s=0.3)
    with TestClient(app) as c:
        yield c


@pytest.fixture(scope="module")
def readonly_client(store_path):
    with TestClient(create_app(store_path)) as c:
        yield c


def _nan(a):
    return np.array([np.nan if v is None else v for v in a], dtype=float)


def test_series_joins_archive_and_store_rows_unchanged(client):
    r = client.get(
        "/api/series/subreflector_poses",
        params={"since": T_HOUR - 100, "until": T_HOUR + 100, "max_points": 5000},
    )
    assert r.status_code == 200
    doc = r.json()
    assert doc["every_s"] is None and doc["rows"] == {"archive": 300, "store": 300}
    want = _sub_rows(N)
    np.testing.assert_array_equal(_nan(doc["columns"]["t_s"]), want["t_s"])
    np.testing.assert_array_equal(_nan(doc["columns"]["y_mm"]), want["y_mm"])  # bit for bit
    assert doc["columns"]["x_mm"][5] is None  # NaN travels as null
    assert doc["columns"]["status"][7] == "degraded"


def test_series_decimates_into_bucket_means_across_the_hour(client):
    lo, hi = T_HOUR - 30.0, T_HOUR + 30.0
    r = client.get(
        "/api/series/subreflector_poses",
        params={"since": lo, "until": hi, "max_points": 20, "columns": "y_mm,status"},
    )
    doc = r.json()
    w = doc["every_s"]
    assert w == bucket_width_s(60.0, 20) == 5.0 and 3600.0 % w == 0  # never straddles the hour
    assert set(doc["columns"]) == {"t_s", "n", "y_mm", "status"}
    want = _sub_rows(N)
    k = np.floor(want["t_s"] / w)
    buckets = np.unique(k)
    mean = np.array([want["y_mm"][k == b].mean() for b in buckets])
    # the means of 50 rows in SQLite / DuckDB against numpy: round-off only (1e-15 relative)
    np.testing.assert_allclose(_nan(doc["columns"]["y_mm"]), mean, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(doc["columns"]["n"], [int((k == b).sum()) for b in buckets])
    status = ["mixed" if (want["status"][k == b] != "ok").any() else "ok" for b in buckets]
    assert doc["columns"]["status"] == status
    assert sum(doc["rows"].values()) == N


def test_series_filters_a_leg_and_refuses_bad_queries(client):
    p = {"since": T_HOUR, "until": T_HOUR + 100}
    doc = client.get("/api/series/strain_windows", params={**p, "leg": "leg1"}).json()
    assert set(doc["columns"]["sensor"]) == {"leg1-a", "leg1-b"} and doc["points"] == 200
    assert client.get("/api/series/nope", params=p).status_code == 422  # not in the enumeration
    r = client.get("/api/series/strain_windows", params={**p, "columns": "bogus"})
    assert r.status_code == 422 and "bogus" in r.json()["detail"]
    r = client.get("/api/series/strain_windows", params={"since": 5, "until": 1})
    assert r.status_code == 422 and "since < until" in r.json()["detail"]
    r = client.get("/api/series/strain_windows", params={"since": "nan", "until": 1})
    assert r.status_code == 422


def test_hysteresis_bins_each_direction(client):
    doc = client.get(
        "/api/hysteresis", params={"since": T_HOUR, "until": T_HOUR + 3600, "bin_deg": 5}
    ).json()
    centres = np.asarray(doc["elevation_deg"])
    np.testing.assert_allclose(centres, np.arange(12.5, 50.1, 5.0))
    # the bin means of c = 1e-3 el (up) and 2e-3 el (down) over an evenly sampled bin are
    # the values at the bin's mean elevation; the last bin also holds el = 50 exactly
    e = np.linspace(10.0, 50.0, 401)
    k = np.floor((e - 10.0) / 5.0).clip(0, 7)
    mean_e = np.array([e[k == b].mean() for b in range(8)])
    np.testing.assert_allclose(doc["up_arcsec"], 1e-3 * mean_e * 3600, rtol=1e-12)
    np.testing.assert_allclose(doc["down_arcsec"], 2e-3 * mean_e * 3600, rtol=1e-12)


def test_state_health_metrics_and_faults(client):
    st = client.get("/api/state").json()
    assert st["health"] == "degraded" and st["writable"] is True and not st["twin"]
    assert st["faults"]["detected"] == [
        {
            "chain": "fbg",
            "sensor": "leg1-a",
            "kind": "stuck",
            "since_s": T_HOUR,
            "severity": "fault",
        }
    ]
    h = client.get("/api/health").json()
    # "refused" is the sources' total, not a reason: nothing by reason here
    assert h["refused"] == {} and h["chains"]["fbg"] == "degraded"
    m = client.get("/metrics").text
    assert 'antmet_chain_ok{chain="fbg"} 0' in m and 'antmet_chain_ok{chain="psd"} 1' in m
    assert client.get("/api/config").status_code == 404  # started without one: said so
    ev = client.get("/api/events", params={"limit": 1}).json()
    assert len(ev) == 1 and ev[0]["kind"] == "status"
    streams = client.get("/api/streams").json()
    sub = streams["subreflector_poses"]
    assert sub["archived"] and sub["store_rows"] == 300


def _commands(store_path):
    s = Store(store_path, {}, readonly=True)
    try:
        return s._con.execute("SELECT name, args, done_s FROM commands").fetchall()
    finally:
        s.close()


def test_without_a_configured_token_every_command_is_refused(readonly_client, store_path):
    before = _commands(store_path)
    for headers in ({}, {"Authorization": f"Bearer {TOKEN}"}):
        r = readonly_client.post("/api/commands/reset_reference", headers=headers)
        assert r.status_code == 403 and "read-only" in r.json()["detail"]
    assert _commands(store_path) == before


def test_a_missing_or_wrong_token_is_refused_and_changes_nothing(client, store_path):
    before = _commands(store_path)
    for headers in (
        {},
        {"Authorization": "Bearer wrong-token-wrong-token"},
        {"Authorization": TOKEN[:-1]},
        {"Authorization": f"Bearer {TOKEN}x"},
    ):
        r = client.post("/api/commands/apply_corrections", json={"enabled": False}, headers=headers)
        assert r.status_code == 401
    assert _commands(store_path) == before


def test_the_right_token_posts_the_command_and_returns_the_monitors_answer(client, store_path):
    auth = {"Authorization": f"Bearer {TOKEN}"}

    def monitor():  # stands in for the monitor's loop: answers the first waiting command
        s = Store(store_path, {})
        try:
            for _ in range(200):
                pending = s.pending_commands()
                if pending:
                    cid, name, args, origin = pending[0]
                    s.finish_command(cid, {"ok": True, "name": name, "args": args, "by": origin})
                    return
                time.sleep(0.01)
        finally:
            s.close()

    th = threading.Thread(target=monitor)
    th.start()
    r = client.post("/api/commands/apply_corrections", json={"enabled": False}, headers=auth)
    th.join()
    assert r.status_code == 200
    doc = r.json()
    assert doc["ok"] and doc["args"] == {"enabled": False} and doc["by"] == "http"
    # no monitor: withdrawn after the timeout (never run later), 504
    r = client.post("/api/commands/reset_reference", headers=auth)
    assert r.status_code == 504
    last = _commands(store_path)[-1]
    assert last[0] == "reset_reference" and last[2] is not None  # answered: withdrawn
    assert client.post("/api/commands/format_disk", headers=auth).status_code == 422
    r = client.post("/api/commands/reset_reference", content=b"[1]", headers=auth)
    assert r.status_code == 422


def test_a_short_token_is_refused(store_path):
    with pytest.raises(InputError, match="16 characters"):
        create_app(store_path, token="short")


def test_bucket_widths_divide_the_hour():
    for w in BUCKETS_S:  # a whole number of buckets per hour, or of hours per bucket
        k = 3600.0 / w if w <= 3600.0 else w / 3600.0
        assert abs(k - round(k)) < 1e-9, w
    assert bucket_width_s(7 * 86400.0, 10) == 86400.0
    assert bucket_width_s(70 * 86400.0, 10) == 7 * 86400.0  # beyond the list: whole days
    assert bucket_width_s(1.0, 2000) == 0.001


def test_openapi_schema_is_published(client):
    doc = client.get("/openapi.json").json()
    assert "/api/series/{stream}" in doc["paths"] and "/api/commands/{name}" in doc["paths"]
    cmd = doc["paths"]["/api/commands/{name}"]["post"]
    assert {"401", "403", "409", "503", "504"} <= set(cmd["responses"])
    assert "HTTPBearer" in doc["components"]["securitySchemes"]
    json.dumps(doc)


def test_fuzzed_requests_from_the_openapi_schema_get_no_server_error(store_path):
    """schemathesis generates requests from the published schema (every operation;
    types and edge values: NaN, huge, negative, empty, unicode): none may get a 5xx
    (a command's answer timeout, 504, is documented and not a server error). The
    live feed, an endless stream, is tested on a real server (tests/browser)."""
    from antenna_metrology.config.examples import write_examples

    cfg = next(p for p in write_examples(store_path.parent / "cfg") if "110m" in p.name)
    app = create_app(store_path, token=TOKEN, command_timeout_s=0.05, config_path=cfg)
    schema = schemathesis.openapi.from_asgi("/openapi.json", app).exclude(path="/api/live")
    ops = [r.ok() for r in schema.get_all_operations()]
    assert len(ops) >= 9  # every published operation but the live feed
    seen: dict[str, set[int]] = {}
    for op in ops:
        _fuzz_operation(op, seen.setdefault(f"{op.method} {op.path}", set()))
    # the fuzzer reached past validation: real answers, not only 422s
    assert 200 in seen["get /api/series/{stream}"] and 200 in seen["get /api/config"]


def _fuzz_operation(op, statuses: set[int]) -> None:
    from hypothesis import given

    @settings(max_examples=40, deadline=None, derandomize=True, database=None,
              suppress_health_check=list(HealthCheck))  # fmt: skip
    @given(op.as_strategy())
    def check(case):
        r = case.call()
        statuses.add(r.status_code)
        assert r.status_code < 500 or r.status_code == 504, (
            case.formatted_path, case.query, r.status_code, r.text[:300],
        )  # fmt: skip

    check()


def test_the_live_feed_sends_at_most_its_limit_evenly_thinned_ending_at_the_newest(tmp_path):
    s = Store(tmp_path / "live.db", {**INPUT_STREAMS, **OUTPUT_STREAMS})
    s.append({"subreflector_poses": _sub_rows(1000)})
    top, cols = s.read_after("subreflector_poses", -1, 200)  # a new client: the newest 200
    t = _sub_rows(1000)["t_s"]
    np.testing.assert_array_equal(cols["t_s"], t[-200:])
    more = _sub_rows(1700)
    s.append({"subreflector_poses": {k: v[1000:] for k, v in more.items()}})
    top2, cols = s.read_after("subreflector_poses", top, 200)  # 700 new rows, limit 200
    assert top2 == top + 700 and len(cols["t_s"]) == 175  # every 4th: ceil(700 / 200) = 4
    assert cols["t_s"][-1] == more["t_s"][-1]  # the newest is always sent
    # evenly thinned (Unix times near 1.8e9 s carry 2.4e-7 s of rounding)
    np.testing.assert_allclose(np.diff(cols["t_s"]), 0.4, atol=1e-6)
    assert s.read_after("subreflector_poses", top2, 200) == (top2, {})  # nothing new
    s.close()


def test_open_ended_ranges_follow_the_data_and_wide_buckets_merge_store_and_archive(tmp_path):
    """Three hours at 1 Hz from 21:00 UTC (a 3 h bucket boundary): two rolled into the
    archive, one in the store. One point asked: one 3 h bucket holding every row, its
    mean the mean of all rows (the store's and the archive's parts merged by n)."""
    t0 = dt.datetime(2026, 12, 12, 21, 0, 0, tzinfo=dt.UTC).timestamp()
    s = Store(tmp_path / "m.db", {**INPUT_STREAMS, **OUTPUT_STREAMS})
    rows = _sub_rows(3 * 3600)
    rows["t_s"] = t0 + np.arange(3 * 3600, dtype=float)
    rows["arrived_s"] = rows["t_s"]
    s.append({"subreflector_poses": rows})
    s.roll_over(tmp_path / "m-archive", before_s=t0 + 7200.0)
    s.close()
    with TestClient(create_app(tmp_path / "m.db")) as c:
        doc = c.get(
            "/api/series/subreflector_poses",
            params={"since": -1e308, "until": 1e308, "max_points": 1, "columns": "y_mm"},
        ).json()
    assert doc["every_s"] == 10800.0 and doc["points"] == 1
    assert doc["rows"] == {"archive": 7200, "store": 3600}
    assert doc["columns"]["n"] == [3 * 3600] and doc["columns"]["t_s"] == [t0]
    # the weighted merge of two means against the mean of all rows: round-off only
    assert doc["columns"]["y_mm"][0] == pytest.approx(np.mean(rows["y_mm"]), rel=1e-12)
    # the range is answered where the rows are: since/until cut to the data
    assert doc["since_s"] == t0 and doc["until_s"] > t0 + 3 * 3600 - 1


def test_a_command_to_a_monitor_that_stopped_is_refused_at_once(tmp_path):
    s = Store(tmp_path / "m.db", {**INPUT_STREAMS, **OUTPUT_STREAMS})
    s.append({}, state={"snapshot": {**SNAPSHOT, "t_s": time.time() - 600.0}})
    s.close()
    with TestClient(create_app(tmp_path / "m.db", token=TOKEN)) as c:
        t = time.monotonic()
        r = c.post("/api/commands/reset_reference", headers={"Authorization": f"Bearer {TOKEN}"})
        assert r.status_code == 503 and "not running" in r.json()["detail"]
        assert time.monotonic() - t < 2.0  # not the 5 s answer timeout
        assert c.get("/api/health").json()["status"] == "stale"
    assert _commands(tmp_path / "m.db") == []  # nothing posted


def test_rejected_spots_are_transient_and_restarts_forget_injected_faults(tmp_path):
    s = Store(tmp_path / "m.db", {**INPUT_STREAMS, **OUTPUT_STREAMS})
    s.append(
        {},
        state={"snapshot": {**SNAPSHOT, "t_s": time.time()}},
        events=[
            (1.0, "fault-injected", "twin", {"kind": "stuck", "sensor": "leg1-a"}),
            (2.0, "fault-detected", "psd", {"spot": "psd2/b23", "kind": "rejected"}),
        ],
    )
    with TestClient(create_app(tmp_path / "m.db")) as c:
        st = c.get("/api/state").json()["faults"]
        assert st["detected"][0]["sensor"] == "psd2/b23"
        assert st["detected"][0]["severity"] == "transient"
        assert st["injected"] == [{"sensor": "leg1-a", "kind": "stuck", "since_s": 1.0}]
        s.append({}, events=[(3.0, "start", "monitor", {})])
        assert c.get("/api/state").json()["faults"] == {"detected": [], "injected": []}
    s.close()


@pytest.mark.parametrize(
    "query",
    [
        "since=1_0&until=20",  # int()/float() take digit separators
        "since=10&until=20&max_points=1_000",
        "since=%200&until=20",  # a leading space
        "since=nan&until=20",
        "since=\u0661&until=20",  # Arabic-Indic digit one
        "since=1e-400&until=20",  # underflows to 0, as the files refuse it
    ],
)
def test_numbers_in_queries_are_plain_ascii(client, query):
    # review of issue 11: FastAPI's int/float parsing took "1_0" as 10
    r = client.get(f"/api/series/psd_poses?{query}")
    assert r.status_code == 422, r.text
    assert "plain ASCII digits" in r.text or "underflows" in r.text
    ok = client.get("/api/series/psd_poses?since=1e9&until=2.5e9&max_points=10")
    assert ok.status_code == 200


@pytest.mark.parametrize("max_points", [1, 2, 5, 7])
def test_series_never_answers_more_than_max_points(client, max_points):
    # review 5: buckets aligned to whole widths touched one more than span / width
    r = client.get(
        "/api/series/subreflector_poses",
        params={"since": 0, "until": 2e9, "max_points": max_points},
    )
    assert r.status_code == 200
    doc = r.json()
    assert 1 <= len(doc["columns"]["t_s"]) <= max_points
    assert sum(doc["columns"]["n"]) == doc["rows"]["archive"] + doc["rows"]["store"]
