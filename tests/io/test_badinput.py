"""Issue 11 for the data files: strict numbers, Parquet types, NaN where allowed, writes.

One test per silent coercion or crash the issue lists that the older tests of
``test_tables.py`` did not pin down, the documented NaN columns against the
schemas, Parquet fuzzing per format, and ``kill -9`` during writes.
"""

from __future__ import annotations

import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from antenna_metrology.errors import DataFormatError, InputError
from antenna_metrology.io import (
    ELEVATIONS,
    FBG_WAVELENGTHS,
    SCHEMAS,
    SPOTS,
    read_table,
    write_table,
)
from antenna_metrology.io.formats import read_header, schema_for
from antenna_metrology.io.fuzz import mutate_parquet, valid_csv
from antenna_metrology.io.tables import TableWriter, iter_table

ROOT = Path(__file__).resolve().parents[2]


def _w(tmp_path, text, name="in.csv"):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def _both(path, schema):
    """read_table and iter_table: the same verdict."""
    out = read_table(path, schema)
    chunks = list(iter_table(path, schema, chunk_rows=2))
    assert sum(len(c) for c in chunks) == len(out)
    return out


# --------------------------------------------------------------------------- numbers


@pytest.mark.parametrize("cell", ["1e400", "-1e400", "9" * 400, "1" + "0" * 309 + ".5"])
def test_overflowing_number_is_out_of_range_not_inf(tmp_path, cell):
    p = _w(tmp_path, f"t_s,elevation_deg\n0,10\n1,{cell}\n")
    for reader in (read_table, lambda p, s: list(iter_table(p, s))):
        with pytest.raises(
            DataFormatError,
            match=r"line 3 \(row 2\), column 'elevation_deg': number .* is out of range",
        ):
            reader(p, ELEVATIONS)


def test_inf_written_as_inf_is_still_told_apart_from_an_overflow(tmp_path):
    from antenna_metrology.io.tables import Column, TableSchema

    free = TableSchema("free", (Column("t_s", "float", finite=False),))
    assert read_table(_w(tmp_path, "t_s\ninf\n-Infinity\n1\n"), free)["t_s"].tolist() == [
        np.inf,
        -np.inf,
        1.0,
    ]
    with pytest.raises(DataFormatError, match="out of range"):
        read_table(_w(tmp_path, "t_s\ninf\n1e999\n"), free)
    # a number that underflows to zero is refused like one that overflows (review of issue
    # 11: "1e-400 became 0" silently); a written zero with any exponent, and subnormals, are
    # values
    with pytest.raises(DataFormatError, match=r"'1e-400' is out of range \(it underflows"):
        read_table(_w(tmp_path, "t_s\n1e-400\n"), free)
    with pytest.raises(DataFormatError, match="underflows"):  # the fast path's plain digits
        read_table(_w(tmp_path, "t_s\n0." + "0" * 400 + "1\n2\n"), free)
    got = read_table(_w(tmp_path, "t_s\n0e-400\n-0.0\n1e-320\n"), free)["t_s"].tolist()
    assert got == [0.0, 0.0, 1e-320]


# --------------------------------------------------------------------------- Parquet


def _pq(tmp_path, table, name="t.parquet"):
    import pyarrow.parquet as pq

    p = tmp_path / name
    pq.write_table(table, p)
    return p


def test_parquet_integers_in_a_float_column_must_be_exact(tmp_path):
    import pyarrow as pa

    ok = pa.table({"t_s": pa.array([0, 2**53], pa.int64()), "elevation_deg": [1.0, 2.0]})
    assert _both(_pq(tmp_path, ok), ELEVATIONS)["t_s"].tolist() == [0.0, 2.0**53]
    small = pa.table({"t_s": pa.array([0, 2**32 - 1], pa.uint32()), "elevation_deg": [1.0, 2.0]})
    assert _both(_pq(tmp_path, small), ELEVATIONS)["t_s"][1] == 2**32 - 1
    for typ, v in ((pa.int64(), 2**53 + 1), (pa.uint64(), 2**64 - 1)):
        bad = pa.table({"t_s": pa.array([0, v], typ), "elevation_deg": [1.0, 2.0]})
        p = _pq(tmp_path, bad)
        with pytest.raises(DataFormatError, match=rf"row 2, column 't_s': integer {v} of a"):
            read_table(p, ELEVATIONS)
        with pytest.raises(DataFormatError, match="beyond 2\\*\\*53"):
            list(iter_table(p, ELEVATIONS))


def test_parquet_repeated_column_is_named(tmp_path):
    import pyarrow as pa

    t = pa.Table.from_arrays(
        [pa.array([0.0]), pa.array([0.0]), pa.array([1.0])], names=["t_s", "t_s", "elevation_deg"]
    )
    p = _pq(tmp_path, t)
    for reader in (read_table, lambda p, s: list(iter_table(p, s))):
        with pytest.raises(DataFormatError, match="column 't_s' appears twice"):
            reader(p, ELEVATIONS)


# --------------------------------------------------------------------------- NaN where allowed


def test_a_lost_spot_is_lost_whole(tmp_path):
    head = "frame,t_s,detector,beam,u_mm,v_mm\n"
    ok = _both(_w(tmp_path, head + "0,0,d1,b1,nan,nan\n0,0,d1,b2,1,2\n"), SPOTS)
    assert np.isnan(ok["u_mm"][0]) and np.isnan(ok["v_mm"][0])
    for row, col in (("0,0,d1,b1,nan,2", "u_mm"), ("0,0,d1,b1,1,", "v_mm")):
        with pytest.raises(DataFormatError, match=rf"column '{col}': NaN in one of u_mm, v_mm"):
            read_table(_w(tmp_path, head + row + "\n"), SPOTS)


def test_a_wavelength_is_positive(tmp_path):
    head = "t_s,sensor,wavelength_nm\n"
    with pytest.raises(DataFormatError, match=r"'wavelength_nm': expected a value > 0, got 0"):
        read_table(_w(tmp_path, head + "0,g1,0\n"), FBG_WAVELENGTHS)
    t = read_table(_w(tmp_path, head + "0,g1,1e-3\n1,g1,nan\n"), FBG_WAVELENGTHS)
    assert t["wavelength_nm"][0] == 1e-3 and np.isnan(t["wavelength_nm"][1])
    # the wide form carries the same rule
    wide = schema_for("wavelengths", ["t_s", "g1_nm"])
    with pytest.raises(DataFormatError, match="'g1_nm': expected a value > 0"):
        read_table(_w(tmp_path, "t_s,g1_nm\n0,0\n"), wide)


def _nan_columns_in_docs() -> dict[str, set[str]]:
    """The 'NaN allowed' list of docs/formats.md: kind -> columns."""
    text = (ROOT / "docs" / "formats.md").read_text(encoding="utf-8")
    sec = text.split("## Where NaN is allowed", 1)[1].split("\n## ", 1)[0]
    out = {}
    for m in re.finditer(r"^\| `(\w+)` \| (.*?) \|$", sec, re.M):
        cols = set(re.findall(r"`([^`]+)`", m.group(2)))
        out[m.group(1)] = cols - {"none"}
    return out


def test_docs_list_exactly_the_columns_where_nan_is_allowed():
    docs = _nan_columns_in_docs()
    for kind in ("spots", "beams", "poses", "wavelengths", "temperatures", "encoders", "strains",
                 "elevations", "legs"):  # fmt: skip
        schema = SCHEMAS[kind]
        nullable = {c.name for c in schema.columns if c.kind == "float" and c.nullable}
        nullable |= {"/" + p + "/" for p, c in schema.extra if c.kind == "float" and c.nullable}
        assert docs.get(kind) == nullable, (kind, docs.get(kind), nullable)


# --------------------------------------------------------------------------- writes


@pytest.mark.parametrize("name", ["out.txt", "out", "out.csv.bak", "out.json"])
def test_writers_refuse_unknown_suffixes(tmp_path, name):
    cols = {"t_s": [0.0], "elevation_deg": [1.0]}
    with pytest.raises(InputError, match=r"must end in \.csv, \.parquet, \.pq"):
        write_table(tmp_path / name, ELEVATIONS, cols)
    with pytest.raises(InputError, match=r"must end in \.csv, \.parquet, \.pq"):
        with TableWriter(tmp_path / name, ELEVATIONS) as w:
            w.write(cols)
    assert list(tmp_path.iterdir()) == []
    for ok in ("out.CSV", "out.pq", "out.Parquet"):
        assert len(read_table(write_table(tmp_path / ok, ELEVATIONS, cols), ELEVATIONS)) == 1


_WRITER = textwrap.dedent(
    """
    import sys
    import numpy as np
    from antenna_metrology.io import ELEVATIONS, write_table
    n = 200_000
    cols = {"t_s": np.arange(n) * 1e-3, "elevation_deg": np.full(n, 45.0)}
    print("ready", flush=True)
    while True:
        write_table(sys.argv[1], ELEVATIONS, cols)
    """
)


@pytest.mark.slow
@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_kill_9_during_writes_leaves_the_target_whole_and_no_temporary_after(tmp_path, suffix):
    import os
    import signal
    import time

    target = tmp_path / f"out{suffix}"
    rng = np.random.default_rng(11)
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    partial = 0
    for _ in range(4):
        proc = subprocess.Popen(
            [sys.executable, "-c", _WRITER, str(target)],
            stdout=subprocess.PIPE,
            env=env,
        )
        assert proc.stdout is not None and proc.stdout.readline().strip() == b"ready"
        time.sleep(float(rng.uniform(0.05, 0.4)))
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
        proc.stdout.close()
        if target.exists():  # never half a file: complete or the previous complete one
            assert len(read_table(target, ELEVATIONS)) == 200_000
        partial += len([p for p in tmp_path.iterdir() if p.name.endswith(".tmp")])
        for p in tmp_path.iterdir():
            assert p == target or re.fullmatch(
                rf"\.out{re.escape(suffix)}\.antmet-\w+\.tmp", p.name
            ), p.name  # a temporary has a recognisable name
    # the next write to the same target removes what the kills left behind
    write_table(target, ELEVATIONS, {"t_s": [0.0], "elevation_deg": [1.0]})
    assert [p.name for p in tmp_path.iterdir()] == [target.name]
    assert len(read_table(target, ELEVATIONS)) == 1


# --------------------------------------------------------------------------- fuzzing Parquet


def _same(a, b) -> bool:
    if list(a.columns) != list(b.columns) or len(a) != len(b):
        return False
    for k in a.columns:
        x, y = a[k], b[k]
        if x.dtype == object or y.dtype == object:
            if list(x) != list(y):
                return False
        elif not np.array_equal(x, y, equal_nan=x.dtype.kind == "f"):
            return False
    return True


@pytest.fixture(scope="module")
def parquet_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("pq")
    out = {}
    for kind in sorted(SCHEMAS):
        p = d / f"{kind}.csv"
        p.write_text(valid_csv(kind, np.random.default_rng(5)), encoding="utf-8")
        t = read_table(p, SCHEMAS[kind])
        out[kind] = write_table(d / f"{kind}.parquet", SCHEMAS[kind], t.columns).read_bytes()
    return lambda: out  # a function: hypothesis would print the bytes of a failing example


@pytest.mark.parametrize("kind", sorted(SCHEMAS))
@settings(
    max_examples=25,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(seed=st.integers(0, 2**32 - 1))
def test_mutated_parquet_tables_are_read_unchanged_or_refused(kind, seed, parquet_files, tmp_path):
    schema = SCHEMAS[kind]
    good = parquet_files()[kind]
    p = tmp_path / "m.parquet"
    p.write_bytes(mutate_parquet(good, np.random.default_rng(seed)))
    try:
        t = read_table(p, schema)
    except DataFormatError as exc:
        assert "\n" not in str(exc) and str(exc).startswith(str(p)), str(exc)
        with pytest.raises(DataFormatError):  # the chunked reader agrees
            for _ in iter_table(p, schema, chunk_rows=3):
                pass
        return
    try:
        joined = list(iter_table(p, schema, chunk_rows=3))
    except DataFormatError as exc:  # the one rule of chunked reading (docs/formats.md)
        assert "rows out of order" in str(exc), str(exc)
    else:
        assert sum(len(c) for c in joined) == len(t)
    for suffix in (".csv", ".parquet"):
        back = read_table(write_table(tmp_path / f"back{suffix}", schema, t.columns), schema)
        assert _same(t, back), f"{kind}: accepted Parquet not reproduced through {suffix}"


def test_read_header_of_damaged_files(tmp_path):
    p = tmp_path / "x.parquet"
    p.write_bytes(b"PAR1 not really")
    # pyarrow's reason whole (review of issue 11: it was cut at 80 characters mid-word)
    with pytest.raises(DataFormatError, match=r"not a readable Parquet file: .*\S\)?$") as e:
        read_header(p)
    assert "[...]" not in str(e.value)
    with pytest.raises(DataFormatError, match="no such file"):
        read_header(tmp_path / "none.csv")
    assert read_header(_w(tmp_path, "\ufefft_s,elevation_deg\n0,1\n")) == ["t_s", "elevation_deg"]


def test_the_tcp_protocol_agrees_on_lost_spots():
    from antenna_metrology.pipeline.protocol import ProtocolError, Vocabulary, parse_line

    voc = Vocabulary(detectors=frozenset({"D1"}), beams=frozenset({"B1"}))
    t = 1.8e9
    r = parse_line(f"spot 1 {t} 2 D1 B1 nan nan", voc)
    assert np.isnan(r.values[3]) and np.isnan(r.values[4])
    for u, v in (("0.5", "nan"), ("nan", "-1")):
        with pytest.raises(ProtocolError, match="NaN in one only"):
            parse_line(f"spot 1 {t} 2 D1 B1 {u} {v}", voc)
    with pytest.raises(ProtocolError, match="wavelength_nm: expected > 0"):
        parse_line(f"wl 1 {t} L1 0", Vocabulary(gratings=frozenset({"L1"})))


def test_a_last_line_without_line_end_is_warned_about(tmp_path, caplog):
    # review of issue 11: "9486,116508,62" cut from "...,6235" was read as a value. The
    # file may be hand-typed, so it is a warning (naming the line), not a refusal
    from antenna_metrology.io.formats import POSES

    head = "frame,t_s,x_mm,y_mm,z_mm,rx_deg,ry_deg,rz_deg,status\n"
    cut = _w(tmp_path, head + "0,0,1,0,0,0,0,0,ok\n1,1,0,0,0,0,0,0,6", "cut.csv")
    with caplog.at_level("WARNING", logger="antenna_metrology.io.tables"):
        with pytest.raises(DataFormatError):  # "6" is not a status
            read_table(cut, POSES)
    assert "the last line (line 3) has no line end" in caplog.text
    for reader in (read_table, lambda p, s: list(iter_table(p, s, block_bytes=16))):
        caplog.clear()
        ok = _w(tmp_path, head + "0,0,1,0,0,0,0,0,ok\n1,1,0,0,0,0,0,0,ok", "ok.csv")
        with caplog.at_level("WARNING", logger="antenna_metrology.io.tables"):
            reader(ok, POSES)
        assert caplog.text.count("the last line (line 3) has no line end") == 1
        # one row typed by hand without a final line end: no warning
        caplog.clear()
        one = _w(tmp_path, head + "0,0,1,0,0,0,0,0,ok", "one.csv")
        with caplog.at_level("WARNING", logger="antenna_metrology.io.tables"):
            reader(one, POSES)
        assert "no line end" not in caplog.text


def test_a_dictionary_encoded_string_column_is_read(tmp_path):
    # review of issue 11: pandas' categorical (a dictionary-encoded Parquet column) was refused
    import pyarrow as pa
    import pyarrow.parquet as pq

    from antenna_metrology.io.formats import POSES

    names = [c.name for c in POSES.columns if c.required]
    cols = {k: pa.array([0.0, 1.0]) for k in names if k not in ("frame", "status")}
    status = pa.array(["ok", "degraded"]).dictionary_encode()
    path = tmp_path / "cat.parquet"
    pq.write_table(pa.table({"frame": pa.array([0, 1]), **cols, "status": status}), path)
    assert read_table(path, POSES)["status"].tolist() == ["ok", "degraded"]
    assert [t["status"].tolist() for t in iter_table(path, POSES)] == [["ok", "degraded"]]
    bad = tmp_path / "bad.parquet"
    status = pa.array(["ok", "nonsense"]).dictionary_encode()
    pq.write_table(pa.table({"frame": pa.array([0, 1]), **cols, "status": status}), bad)
    with pytest.raises(DataFormatError, match="'nonsense'"):  # the values are still checked
        read_table(bad, POSES)


def test_magnitudes_beyond_1e100_are_refused_by_row_and_column(tmp_path):
    # review 5: a pose with x_mm = 1e300 was valid, and compare overflowed in its squares
    from antenna_metrology.io.formats import POSES

    head = "frame,t_s,x_mm,y_mm,z_mm,rx_deg,ry_deg,rz_deg,status\n"
    p = _w(tmp_path, head + "0,0,1e100,0,0,0,0,0,ok\n1,1,1e300,0,0,0,0,0,ok\n")
    with pytest.raises(DataFormatError, match=r"row 2\), column 'x_mm': number 1e\+300 is out"):
        read_table(p, POSES)
