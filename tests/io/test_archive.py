"""The archive: import into Hive partitions, query with DuckDB, decimate (docs/formats.md)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("duckdb")

from antenna_metrology.errors import InputError
from antenna_metrology.io import ENCODER_LOG, FBG_WAVELENGTHS, Table, read_table
from antenna_metrology.io.archive import import_table, parse_time, query_archive

EPOCH = parse_time("2026-12-12T21:59:30Z")  # the data cross 22:00


def _encoders(n=6000, rate_hz=100.0):
    t = np.arange(n) / rate_hz
    cols = {
        "t_s": t,
        "a_counts": (t * 1000).astype(np.int64),
        "d_counts": (t * 77).astype(np.int64) - 5,
    }
    return Table(ENCODER_LOG, cols, "enc.csv")


def test_parse_time_both_forms():
    assert parse_time("1765573200") == 1765573200.0
    assert parse_time("2026-12-12T21:59:30Z") == parse_time("2026-12-12 21:59:30") == EPOCH
    assert parse_time("2026-12-12T22:59:30+01:00") == EPOCH
    with pytest.raises(InputError, match="--since: expected Unix seconds or an ISO 8601"):
        parse_time("yesterday", "--since")


def test_import_splits_into_utc_hour_partitions_of_valid_tables(tmp_path):
    written = import_table(tmp_path, "encoders", _encoders(), epoch_s=EPOCH)
    rel = sorted(str(p.relative_to(tmp_path).parent) for p in written)
    assert rel == [
        "stream=encoders/date=2026-12-12/hour=21",
        "stream=encoders/date=2026-12-12/hour=22",
    ]
    back = [read_table(p, ENCODER_LOG) for p in sorted(written)]
    assert [len(b) for b in back] == [3000, 3000]  # 30 s at 100 Hz either side of 22:00
    assert back[1]["t_s"][0] == EPOCH + 30.0  # absolute times in the archive


def test_query_returns_exactly_the_rows_of_the_range(tmp_path):
    src = _encoders()
    import_table(tmp_path, "encoders", src, epoch_s=EPOCH)
    lo, hi = EPOCH + 25.0, EPOCH + 40.005
    q = query_archive(tmp_path, "encoders", since=lo, until="2026-12-12T22:00:10.005Z")
    t = src["t_s"] + EPOCH
    keep = (t >= lo) & (t < hi)
    np.testing.assert_array_equal(q.columns["t_s"], t[keep])
    np.testing.assert_array_equal(q.columns["a_counts"], src["a_counts"][keep])
    assert list(q.columns) == ["t_s", "a_counts", "d_counts"] and q.files == 2


def test_decimation_is_the_bucket_mean_per_sensor(tmp_path):
    rng = np.random.default_rng(0)
    n = 400
    t = np.repeat(np.arange(n // 2) * 0.1, 2)
    sensor = np.tile(np.array(["leg1-a", "leg1-b"], dtype=object), n // 2)
    w = 1530.0 + rng.normal(0, 0.01, n)
    import_table(
        tmp_path,
        "wavelengths",
        Table(FBG_WAVELENGTHS, {"t_s": t, "sensor": sensor, "wavelength_nm": w}, "w.csv"),
        epoch_s=EPOCH,
    )
    q = query_archive(tmp_path, "wavelengths", every_s=2.0)
    tt = t + EPOCH
    bucket = np.floor(tt / 2.0) * 2.0
    expected = []
    for b in np.unique(bucket):
        for s in ("leg1-a", "leg1-b"):
            m = (bucket == b) & (sensor == s)
            expected.append((b, s, w[m].mean(), m.sum()))
    assert len(q) == len(expected) == 20
    np.testing.assert_array_equal(q.columns["t_s"], [e[0] for e in expected])
    assert list(q.columns["sensor"]) == [e[1] for e in expected]
    np.testing.assert_allclose(
        q.columns["wavelength_nm"], [e[2] for e in expected], rtol=0, atol=1e-9
    )
    assert q.columns["n"].tolist() == [e[3] for e in expected]


def test_bad_requests_are_input_errors(tmp_path):
    with pytest.raises(InputError, match=r"is not a Unix time .* give the epoch"):
        import_table(tmp_path, "encoders", Table(ENCODER_LOG, {"t_s": np.array([-5.0])}, "x.csv"))
    with pytest.raises(InputError, match="unknown stream 'nope'"):
        query_archive(tmp_path, "nope")
    with pytest.raises(InputError, match="no such archive folder"):
        query_archive(tmp_path / "missing", "encoders")
    with pytest.raises(InputError, match="must be before until"):
        query_archive(tmp_path, "encoders", since=EPOCH + 10, until=EPOCH)
    with pytest.raises(InputError, match="a encoder log table cannot go to stream 'wavelengths'"):
        import_table(tmp_path, "wavelengths", _encoders())
    assert len(query_archive(tmp_path, "spots")) == 0  # nothing archived yet: empty, not an error


def test_import_files_all_or_nothing_and_never_twice(tmp_path):
    from antenna_metrology.io import write_table
    from antenna_metrology.io.archive import import_files

    good = write_table(tmp_path / "good.csv", ENCODER_LOG, _encoders().columns)
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,a_counts\n0,1\n0.01,x\n")
    arch = tmp_path / "A"
    with pytest.raises(InputError, match=r"bad\.csv: line 3"):
        import_files(arch, "encoders", [good, bad], epoch_s=EPOCH)
    assert not list(arch.rglob("*.parquet"))  # the good file was not imported on its own
    assert len(import_files(arch, "encoders", [good], epoch_s=EPOCH)) == 2
    with pytest.raises(InputError, match="already imported"):
        import_files(arch, "encoders", [good], epoch_s=EPOCH)
    with pytest.raises(InputError, match="given twice"):
        other = write_table(tmp_path / "o.csv", ENCODER_LOG, _encoders(100).columns)
        import_files(arch, "encoders", [other, other], epoch_s=EPOCH + 7200)
    assert len(query_archive(arch, "encoders")) == 6000  # each row once


def test_relative_times_need_an_epoch(tmp_path):
    # t_s starting at 0 is 1970: a relative log, not a Unix time of this century
    with pytest.raises(InputError, match="not a Unix time of this century"):
        import_table(tmp_path, "encoders", _encoders())


def test_a_damaged_part_file_is_named_not_a_traceback(tmp_path):
    written = import_table(tmp_path, "encoders", _encoders(), epoch_s=EPOCH)
    raw = written[0].read_bytes()
    written[0].write_bytes(raw[: len(raw) // 2])
    with pytest.raises(InputError, match=r"stream encoders: .*part-"):
        query_archive(tmp_path, "encoders")


def test_written_files_follow_the_umask(tmp_path):
    import os

    written = import_table(tmp_path, "encoders", _encoders(), epoch_s=EPOCH)
    mask = os.umask(0o022)
    os.umask(mask)
    assert (written[0].stat().st_mode & 0o777) == 0o666 & ~mask  # not mkstemp's 0600
