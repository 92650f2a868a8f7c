"""Chunked reading (iter_table) and incremental writing (TableWriter).

The reference is :func:`read_table` on the same file: the chunks, joined, must
be its table exactly, and a file it refuses must be refused too (with the same
message when the file is read as one block).
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from antenna_metrology.errors import DataFormatError
from antenna_metrology.io.formats import ENCODER_LOG, FBG_WAVELENGTHS, POSES, SPOTS
from antenna_metrology.io.fuzz import mutate_csv, valid_csv
from antenna_metrology.io.tables import TableWriter, iter_table, read_table, write_table


def _joined(chunks):
    chunks = list(chunks)
    names = list(chunks[0].columns)
    for c in chunks:
        assert list(c.columns) == names
    return {n: np.concatenate([c.columns[n] for c in chunks]) for n in names}, chunks


def _same(a, b):
    assert list(a) == list(b)
    for n in a:
        x, y = a[n], b[n]
        assert x.dtype == y.dtype, n
        if x.dtype.kind == "f":
            # bit for bit: -0.0 and every NaN payload read the same way by both
            assert np.array_equal(x.view(np.int64), y.view(np.int64)), n
        else:
            assert np.array_equal(x, y), n


def _spots_csv(path, frames=50, per=9, seed=0):
    rng = np.random.default_rng(seed)
    f = np.repeat(np.arange(frames), per)
    cols = {
        "frame": f,
        "t_s": f * 0.01,
        "detector": np.array([f"D{i % 3}" for i in range(f.size)], dtype=object),
        "beam": np.array([f"B{i % per}" for i in range(f.size)], dtype=object),
        "u_mm": rng.normal(size=f.size),
        "v_mm": rng.normal(size=f.size),
    }
    cols["u_mm"][5] = cols["v_mm"][5] = np.nan  # a lost spot: both coordinates
    write_table(path, SPOTS, cols)
    return cols


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
@pytest.mark.parametrize("chunk_rows", [1, 7, 9, 1000])
@pytest.mark.parametrize("block_bytes", [40, 333, 1 << 24])
def test_chunks_join_to_read_table(tmp_path, suffix, chunk_rows, block_bytes):
    p = tmp_path / f"spots{suffix}"
    _spots_csv(p)
    whole = read_table(p, SPOTS)
    joined, chunks = _joined(iter_table(p, SPOTS, chunk_rows=chunk_rows, block_bytes=block_bytes))
    _same(joined, whole.columns)
    assert all(len(c) <= chunk_rows for c in chunks)
    assert [c.first_row for c in chunks] == list(np.cumsum([0] + [len(c) for c in chunks[:-1]]))


def test_header_only_gives_one_empty_chunk(tmp_path):
    for suffix in (".csv", ".parquet"):
        p = tmp_path / f"e{suffix}"
        write_table(p, FBG_WAVELENGTHS, {"t_s": [], "sensor": [], "wavelength_nm": []})
        chunks = list(iter_table(p, FBG_WAVELENGTHS))
        assert len(chunks) == 1 and len(chunks[0]) == 0
        assert list(chunks[0].columns) == ["t_s", "sensor", "wavelength_nm"]
        assert chunks[0].columns["t_s"].dtype == np.float64


def test_quotes_and_blank_lines_in_a_late_block_take_the_reference_reader(tmp_path):
    p = tmp_path / "f.csv"
    lines = ["t_s,sensor,wavelength_nm"]
    for i in range(200):
        lines.append(f"{i * 0.001!r},S1,1550.{i:03d}")
        if i == 150:
            lines.append("")  # a blank line: no row, but it counts as a line
    lines[180] = lines[180].replace(",S1,", ',"S1",')  # a quoted cell far from the start
    p.write_text("\n".join(lines) + "\n")
    whole = read_table(p, FBG_WAVELENGTHS)
    joined, _ = _joined(iter_table(p, FBG_WAVELENGTHS, chunk_rows=13, block_bytes=64))
    _same(joined, whole.columns)


def test_a_bad_cell_late_in_the_file_is_named_by_its_file_line(tmp_path):
    p = tmp_path / "f.csv"
    lines = ["t_s,sensor,wavelength_nm"] + [f"{i}.0,S1,1550.0" for i in range(500)]
    lines.insert(300, "")  # line numbers count blank lines
    lines[420] = "419.0,S1,abc"
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataFormatError) as whole:
        read_table(p, FBG_WAVELENGTHS)
    with pytest.raises(DataFormatError) as chunked:
        list(iter_table(p, FBG_WAVELENGTHS, chunk_rows=10, block_bytes=100))
    assert str(chunked.value) == str(whole.value)
    assert "line 421 (row 419)" in str(whole.value)


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_duplicate_key_across_chunks_is_found_with_both_places(tmp_path, suffix):
    p = tmp_path / f"w{suffix}"
    t = np.repeat(np.arange(40) * 0.1, 3)
    sensor = np.array(["A", "B", "C"] * 40, dtype=object)
    sensor[61] = "A"  # (t=2.0, A) twice: rows 61 and 62 (1-based), one group
    cols = {"t_s": t, "sensor": sensor, "wavelength_nm": np.full(t.size, 1550.0)}
    # write_table would refuse the duplicate: write the file by hand
    if suffix == ".csv":
        body = "".join(f"{float(a)!r},{b},1550.0\n" for a, b in zip(t, sensor, strict=True))
        p.write_text("t_s,sensor,wavelength_nm\n" + body)
    else:
        import pyarrow as pa
        import pyarrow.parquet as pq

        pq.write_table(pa.table({k: list(v) for k, v in cols.items()}), p)
    with pytest.raises(DataFormatError) as whole:
        read_table(p, FBG_WAVELENGTHS)
    for chunk_rows in (1, 2, 61, 1000):
        with pytest.raises(DataFormatError) as chunked:
            list(iter_table(p, FBG_WAVELENGTHS, chunk_rows=chunk_rows, block_bytes=50))
        assert str(chunked.value) == str(whole.value), chunk_rows
    assert "duplicate key" in str(whole.value)


def test_rows_out_of_order_are_refused_by_the_chunked_reader_only(tmp_path):
    p = tmp_path / "s.csv"
    cols = _spots_csv(p, frames=5)
    order = np.r_[9:18, 0:9, 18:45]  # frame 1 before frame 0
    write_table(p, SPOTS, {k: v[order] for k, v in cols.items()})
    assert len(read_table(p, SPOTS)) == 45  # any order, read whole
    with pytest.raises(DataFormatError, match=r"line 11 \(row 10\), column 'frame': rows out"):
        list(iter_table(p, SPOTS, chunk_rows=4))


def test_no_key_no_order_rule(tmp_path):
    p = tmp_path / "enc.csv"
    p.write_text("t_s,a_counts\n2.0,1\n1.0,2\n")
    joined, _ = _joined(iter_table(p, ENCODER_LOG, chunk_rows=1))
    assert list(joined["t_s"]) == [2.0, 1.0]  # the analysis reports time order itself


def test_fuzzed_files_are_refused_exactly_when_read_table_refuses_them(tmp_path):
    """900 damaged files: the same verdict; the same message when read as one chunk."""
    rng = np.random.default_rng(3)
    p = tmp_path / "f.csv"
    agree = 0
    for kind, schema in (
        ("encoders", ENCODER_LOG),
        ("wavelengths", FBG_WAVELENGTHS),
        ("spots", SPOTS),
    ):
        for _ in range(300):
            raw = mutate_csv(valid_csv(kind, rng, rows=12).encode(), rng)
            p.write_bytes(raw)
            try:
                whole = read_table(p, schema)
                err = None
            except DataFormatError as exc:
                err = str(exc)
            # one block and one chunk: the same message; else the first problem of the
            # first chunk that has one (a chunk is checked whole, as read_table checks a file)
            for block, rows in ((1 << 24, 10**6), (int(rng.integers(8, 120)), 5)):
                try:
                    joined, _ = _joined(iter_table(p, schema, chunk_rows=rows, block_bytes=block))
                    got = None
                except DataFormatError as exc:
                    got = str(exc)
                if err is None and got is not None:
                    assert "rows out of order" in got, got  # the only extra rule
                    continue
                assert (got is None) == (err is None), (raw, err, got)
                if err is None:
                    _same(joined, whole.columns)
                elif block == 1 << 24 and "rows out of order" not in got:
                    # read_table decodes the whole file before it looks at the header
                    if "not UTF-8" not in err:
                        assert got == err
                agree += 1
    assert agree > 600


def test_float_text_reads_back_bit_for_bit(tmp_path):
    rng = np.random.default_rng(1)
    x = rng.integers(0, 2**64, 20000, dtype=np.uint64).view(np.float64)
    # every bit pattern within the allowed magnitude (1e100, io.tables.MAX_MAGNITUDE): the
    # exponents -324..100 exercise every path of the shortest-repr text
    x = x[np.isfinite(x) & (np.abs(x) <= 1e100)]
    x = np.concatenate([x, [0.0, -0.0, 5e-324, 1e-7, 1e22, 1e100, -1e100]])
    p = tmp_path / "x.csv"
    write_table(p, ENCODER_LOG, {"t_s": x, "a_counts": np.arange(x.size)})
    y = read_table(p, ENCODER_LOG)["t_s"]
    assert np.array_equal(x.view(np.int64), y.view(np.int64))


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_writer_appends_chunks_and_commits_atomically(tmp_path, suffix):
    p = tmp_path / f"out{suffix}"
    cols = _spots_csv(tmp_path / "in.csv")
    cols["beam"][3] = 'a "quoted", beam'
    with TableWriter(p, SPOTS) as w:
        for a in range(0, 450, 100):
            w.write({k: v[a : a + 100] for k, v in cols.items()})
            assert not p.exists()  # nothing appears before the end
    assert w.rows == 450
    _same(read_table(p, SPOTS).columns, {k: np.asarray(v) for k, v in cols.items()})
    assert [f for f in os.listdir(tmp_path) if f.endswith(".tmp")] == []


def test_writer_leaves_the_target_untouched_on_an_exception(tmp_path):
    p = tmp_path / "out.csv"
    p.write_text("old\n")
    with pytest.raises(RuntimeError), TableWriter(p, ENCODER_LOG) as w:
        w.write({"t_s": [0.0], "a_counts": [1]})
        raise RuntimeError("the producer failed")
    assert p.read_text() == "old\n"
    assert [f for f in os.listdir(tmp_path) if f.endswith(".tmp")] == []


def test_writer_refuses_a_chunk_with_other_columns_or_bad_values(tmp_path):
    p = tmp_path / "out.csv"
    with pytest.raises(DataFormatError, match="differ from the first chunk"):
        with TableWriter(p, ENCODER_LOG) as w:
            w.write({"t_s": [0.0], "a_counts": [1]})
            w.write({"t_s": [1.0], "b_counts": [1]})
    assert not p.exists()
    with pytest.raises(DataFormatError, match=r"row 2 on.*row 1, column 'status'"):
        with TableWriter(p, POSES) as w:
            good = {
                "frame": [0],
                "t_s": [0.0],
                **{n: [0.0] for n in ("x_mm", "y_mm", "z_mm", "rx_deg", "ry_deg", "rz_deg")},
                "status": ["ok"],
            }
            w.write(good)
            w.write({**good, "status": ["fine"]})
    assert not p.exists()


def test_writer_with_no_chunk_writes_a_header(tmp_path):
    for suffix in (".csv", ".parquet"):
        p = tmp_path / f"e{suffix}"
        with TableWriter(p, ENCODER_LOG, columns=["t_s", "d_counts"]):
            pass
        t = read_table(p, ENCODER_LOG)
        assert len(t) == 0 and list(t.columns) == ["t_s", "d_counts"]
