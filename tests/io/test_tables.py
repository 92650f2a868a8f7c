"""Validating readers and atomic writers (antenna_metrology.io)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from antenna_metrology.errors import DataFormatError
from antenna_metrology.io import (
    BEAM_CALIBRATION,
    ENCODER_LOG,
    FBG_WAVELENGTHS,
    POSES,
    SPOTS,
    TEMPERATURES,
    read_table,
    write_table,
)

SPOTS_OK = """frame,t_s,detector,beam,u_mm,v_mm
0,0.0,psd1,l1,-2.5,-1.6666
0,0.0,psd1,l2,2.5,-1.6666
0,0.0,psd1,,0.1,0.2
0,0.0,psd1,,0.3,0.4
1,0.1,psd1,l1,nan,nan
"""

POSES_OK = """frame,t_s,x_mm,y_mm,z_mm,rx_deg,ry_deg,rz_deg,status,sx_mm
0,0.0,1,2,3,0.1,0.2,0.3,ok,0.001
1,0.1,nan,nan,nan,nan,nan,nan,underdetermined,nan
"""


def _w(tmp_path, text, name="t.csv"):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def test_spots_read_in_order_with_unknown_beams(tmp_path):
    t = read_table(_w(tmp_path, SPOTS_OK), SPOTS)
    assert len(t) == 5
    assert list(t.columns) == ["frame", "t_s", "detector", "beam", "u_mm", "v_mm"]
    assert t["frame"].dtype == np.int64
    assert list(t["beam"]) == ["l1", "l2", "", "", "l1"]  # unknown ids kept, not dropped
    assert np.isnan(t["u_mm"][4])  # a lost spot stays NaN


def test_poses_with_sigma_columns_and_failed_frames(tmp_path):
    t = read_table(_w(tmp_path, POSES_OK), POSES)
    assert list(t["status"]) == ["ok", "underdetermined"]
    assert t["sx_mm"][0] == 0.001


def test_columns_reordered_in_file_are_accepted(tmp_path):
    text = "sensor,t_s,wavelength_nm\nleg1-a,0.0,1530.1\nleg1-b,0.0,1535.2\n"
    t = read_table(_w(tmp_path, text), FBG_WAVELENGTHS)
    assert list(t.columns) == ["t_s", "sensor", "wavelength_nm"]
    assert list(t["sensor"]) == ["leg1-a", "leg1-b"]


# kind -> (schema, text, words the error must hold). Line numbers count the
# header as line 1.
BAD = {
    "missing column": (
        SPOTS,
        "frame,t_s,detector,beam,u_mm\n0,0,psd1,l1,1\n",
        ["missing column(s) ['v_mm']", "expected columns"],
    ),
    "unknown column": (
        SPOTS,
        SPOTS_OK.replace("v_mm", "v_mm,w_mm").replace("-1.6666\n", "-1.6666,0\n"),
        ["unknown column 'w_mm'"],
    ),
    "duplicate header": (BEAM_CALIBRATION, "beam,x_mm,x_mm,y_mm,z_mm\n", ["'x_mm' appears twice"]),
    "not a number": (
        BEAM_CALIBRATION,
        "beam,x_mm,y_mm,z_mm\nl1,1,2,3\nl1,1,two,3\n",
        ["line 3 (row 2)", "column 'y_mm'", "expected a number, got 'two'"],
    ),
    "NaN not allowed": (
        BEAM_CALIBRATION,
        "beam,x_mm,y_mm,z_mm\nl1,1,2,3\nl1,1,2,nan\n",
        ["line 3 (row 2)", "column 'z_mm'", "NaN"],
    ),
    "empty cell": (
        BEAM_CALIBRATION,
        "beam,x_mm,y_mm,z_mm\nl1,,2,3\n",
        ["line 2 (row 1)", "column 'x_mm'", "NaN or an empty cell"],
    ),
    "infinite": (
        SPOTS,
        SPOTS_OK.replace("psd1,l2,2.5", "psd1,l2,inf"),
        ["line 3 (row 2)", "column 'u_mm'", "finite"],
    ),
    "duplicate key": (
        SPOTS,
        SPOTS_OK + "0,0.0,psd1,l2,2.5,-1.6\n",
        [
            "line 7 (row 6)",
            "duplicate key (frame=0, detector='psd1', beam='l2')",
            "first seen at line 3 (row 2)",
        ],
    ),
    "ragged row": (SPOTS, SPOTS_OK + "2,0.2,psd1,l1,1.0\n", ["line 7", "5 fields, expected 6"]),
    "not an integer": (
        SPOTS,
        SPOTS_OK.replace("1,0.1,psd1", "1.5,0.1,psd1"),
        ["line 6 (row 5)", "column 'frame'", "expected an integer, got '1.5'"],
    ),
    "negative frame": (
        SPOTS,
        SPOTS_OK.replace("1,0.1,psd1", "-1,0.1,psd1"),
        ["column 'frame'", "expected a value >= 0"],
    ),
    "bad status": (
        POSES,
        POSES_OK.replace("underdetermined", "fine"),
        ["line 3 (row 2)", "column 'status'", "expected one of ['ok'", "'fine'"],
    ),
    "NaN pose marked ok": (
        POSES,
        POSES_OK.replace("underdetermined", "ok"),
        ["line 3 (row 2)", "column 'x_mm'", "status 'ok'"],
    ),
    "empty required string": (
        SPOTS,
        SPOTS_OK.replace("0,0.0,psd1,l2", "0,0.0,,l2"),
        ["line 3 (row 2)", "column 'detector'", "empty cell"],
    ),
    "empty file": (SPOTS, "", ["empty file", "expected a header line"]),
    "counts not integer": (
        ENCODER_LOG,
        "t_s,a_counts\n0.0,12\n0.01,1e3\n",
        ["line 3 (row 2)", "column 'a_counts'", "expected an integer"],
    ),
    "negative sigma": (
        POSES,
        POSES_OK.replace("ok,0.001", "ok,-0.001"),
        ["column 'sx_mm'", ">= 0"],
    ),
    "below absolute zero": (
        TEMPERATURES,
        "t_s,sensor,temperature_c\n0,t1,-300\n",
        ["column 'temperature_c'", ">= -273.15"],
    ),
    "duplicate wavelength sample": (
        FBG_WAVELENGTHS,
        "t_s,sensor,wavelength_nm\n0,a,1530\n0,a,1531\n",
        ["line 3 (row 2)", "duplicate key (t_s=0.0, sensor='a')"],
    ),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_malformed_files_named_precisely(case, tmp_path):
    schema, text, words = BAD[case]
    path = _w(tmp_path, text)
    with pytest.raises(DataFormatError) as exc:
        read_table(path, schema)
    msg = str(exc.value)
    assert msg.startswith(str(path))
    assert "\n" not in msg  # one line
    for w in words:
        assert w in msg, f"{case}: {w!r} not in {msg!r}"


def test_missing_file_and_bad_encoding(tmp_path):
    with pytest.raises(DataFormatError, match="no such file"):
        read_table(tmp_path / "nope.csv", SPOTS)
    p = tmp_path / "x.csv"
    p.write_bytes(b"frame,t_s\n\xff\n")
    with pytest.raises(DataFormatError, match="not UTF-8"):
        read_table(p, SPOTS)


def test_bom_and_crlf_accepted(tmp_path):
    p = tmp_path / "b.csv"
    p.write_bytes(("\ufeff" + SPOTS_OK.replace("\n", "\r\n")).encode("utf-8"))
    assert len(read_table(p, SPOTS)) == 5


def _pose_columns(n, rng):
    cols = {"frame": np.arange(n), "t_s": np.linspace(0, 1, n)}
    for k in ("x_mm", "y_mm", "z_mm", "rx_deg", "ry_deg", "rz_deg"):
        cols[k] = rng.normal(size=n) * 10 ** rng.uniform(-9, 3, n)
    cols["status"] = ["ok"] * n
    cols["srz_deg"] = np.abs(rng.normal(size=n))
    return cols


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_round_trip_is_exact(tmp_path, rng, suffix):
    cols = _pose_columns(50, rng)
    cols["status"][3] = "underdetermined"
    cols["x_mm"][3] = np.nan
    path = write_table(tmp_path / f"poses{suffix}", POSES, cols)
    back = read_table(path, POSES)
    for k, v in cols.items():
        a = back[k]
        if k == "status":
            assert list(a) == list(v)
        else:
            np.testing.assert_array_equal(a, v)  # bit-exact, NaN included


def test_spots_parquet_round_trip(tmp_path):
    t = read_table(_w(tmp_path, SPOTS_OK), SPOTS)
    p = write_table(tmp_path / "s.parquet", SPOTS, t.columns)
    back = read_table(p, SPOTS)
    assert list(back["beam"]) == list(t["beam"])
    np.testing.assert_array_equal(back["v_mm"], t["v_mm"])


def test_parquet_type_errors(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    p = tmp_path / "e.parquet"
    pq.write_table(pa.table({"t_s": [0.0, 1.0], "a_counts": [1.5, 2.0]}), p)
    with pytest.raises(DataFormatError, match="column 'a_counts': expected an integer column"):
        read_table(p, ENCODER_LOG)
    pq.write_table(pa.table({"t_s": [0.0, None], "a_counts": [1, 2]}), p)
    with pytest.raises(DataFormatError, match=r"row 2, column 't_s': expected a number"):
        read_table(p, ENCODER_LOG)
    (tmp_path / "junk.parquet").write_bytes(b"not parquet")
    with pytest.raises(DataFormatError, match="not a readable Parquet file"):
        read_table(tmp_path / "junk.parquet", ENCODER_LOG)


def test_writer_validates_and_leaves_no_partial_file(tmp_path, rng):
    cols = _pose_columns(5, rng)
    target = tmp_path / "poses.csv"
    target.write_text("previous content\n")
    cols["x_mm"][2] = np.nan  # NaN in an 'ok' pose
    with pytest.raises(DataFormatError, match="status 'ok'"):
        write_table(target, POSES, cols)
    assert target.read_text() == "previous content\n"  # untouched
    assert list(tmp_path.iterdir()) == [target]  # no temporary left behind
    with pytest.raises(DataFormatError, match="missing column"):
        write_table(target, POSES, {"frame": [0]})
    with pytest.raises(DataFormatError, match="differ in length"):
        write_table(
            tmp_path / "b.csv",
            BEAM_CALIBRATION,
            {"beam": ["a"], "x_mm": [1.0, 2.0], "y_mm": [0.0], "z_mm": [0.0]},
        )


def test_large_counts_exact(tmp_path):
    big = 2**62 + 12345
    p = write_table(
        tmp_path / "e.csv",
        ENCODER_LOG,
        {"t_s": [0.0, 0.001], "d_counts": np.array([big, -big], dtype=np.int64)},
    )
    back = read_table(p, ENCODER_LOG)
    assert back["d_counts"].tolist() == [big, -big]
    with pytest.raises(DataFormatError, match="does not fit in 64 bits"):
        read_table(_w(tmp_path, f"t_s,d_counts\n0,{2**64}\n"), ENCODER_LOG)


# --------------------------------------------------------------------------- strict numbers


@pytest.mark.parametrize(
    ("cell", "column"),
    [
        ("1_000", "a_counts"),  # Python's int() takes digit separators
        ("1_0.5", "t_s"),  # ... and float() too
        ("\u0661\u0662", "a_counts"),  # Arabic-Indic digits
        ("\uff11.5", "t_s"),  # a fullwidth digit
        ("0x10", "a_counts"),
        ("1.5e", "t_s"),
    ],
)
def test_numbers_are_plain_ascii(tmp_path, cell, column):
    other = "t_s" if column == "a_counts" else "a_counts"
    text = f"{column},{other}\n{cell},0\n"
    with pytest.raises(
        DataFormatError,
        match=rf"line 2 \(row 1\), column '{column}': expected an? (integer|number), got",
    ):
        read_table(_w(tmp_path, text), ENCODER_LOG)


def test_integer_of_thousands_of_digits_is_a_clean_error(tmp_path):
    # int() refuses more than 4300 digits with a ValueError of its own
    digits = "9" * 5000
    with pytest.raises(DataFormatError, match=r"column 'd_counts': integer '9999.*64 bits"):
        read_table(_w(tmp_path, f"t_s,d_counts\n0,{digits}\n"), ENCODER_LOG)
    # leading zeros are not magnitude: this one fits
    assert (
        read_table(_w(tmp_path, f"t_s,d_counts\n0,{'0' * 30}42\n"), ENCODER_LOG)["d_counts"][0]
        == 42
    )


def test_parquet_unsigned_counts_beyond_int64_are_refused(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    p = tmp_path / "u.parquet"
    ok = np.array([0, 2**63 - 1], dtype=np.uint64)
    pq.write_table(pa.table({"t_s": [0.0, 1.0], "d_counts": pa.array(ok)}), p)
    assert read_table(p, ENCODER_LOG)["d_counts"].tolist() == [0, 2**63 - 1]
    bad = np.array([0, 2**64 - 1], dtype=np.uint64)  # would read as -1
    pq.write_table(pa.table({"t_s": [0.0, 1.0], "d_counts": pa.array(bad)}), p)
    with pytest.raises(
        DataFormatError, match=r"row 2, column 'd_counts': integer 18446744073709551615"
    ):
        read_table(p, ENCODER_LOG)


def test_parquet_with_a_non_utf8_column_name(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    p = tmp_path / "n.parquet"
    pq.write_table(pa.table({"t_s": [0.0], "zq_counts": [1]}), p)
    raw = p.read_bytes()
    assert raw.count(b"zq_counts") >= 1
    p.write_bytes(raw.replace(b"zq_counts", b"z\xff_counts"))  # same length: footer stays valid
    with pytest.raises(DataFormatError, match=r"n\.parquet: "):
        read_table(p, ENCODER_LOG)


# --------------------------------------------------------------------------- fast path


def test_fast_path_reads_plain_files_and_defers_the_rest(tmp_path):
    from antenna_metrology.io.tables import _read_csv_arrow

    assert _read_csv_arrow(SPOTS_OK.encode(), SPOTS, "s") is not None
    quoted = SPOTS_OK.replace("psd1,l1,-2.5", '"psd1",l1,-2.5')
    assert _read_csv_arrow(quoted.encode(), SPOTS, "s") is None
    t = read_table(_w(tmp_path, quoted), SPOTS)  # the reference reader takes it
    assert list(t["detector"]) == ["psd1"] * 5


_CELL = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(2**64), 2**64).map(str),
    st.text(alphabet="0123456789+-.eE_ nafiNItyx()p\u0661\uff11", max_size=8),
)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(
    t_cells=st.lists(_CELL, min_size=1, max_size=4), counts=st.lists(_CELL, min_size=1, max_size=4)
)
def test_fast_path_accepts_only_what_the_reference_accepts_with_equal_values(t_cells, counts):
    from antenna_metrology.io.tables import _read_csv_arrow, read_csv_text

    n = min(len(t_cells), len(counts))
    text = "t_s,a_counts\n" + "".join(
        f"{a},{b}\n" for a, b in zip(t_cells[:n], counts[:n], strict=True)
    )
    fast = _read_csv_arrow(text.encode(), ENCODER_LOG, "f")
    if fast is None:
        return  # deferred: read_table then gives the reference reader's answer
    ref = read_csv_text(text, ENCODER_LOG, "f")
    np.testing.assert_array_equal(fast["t_s"], ref["t_s"])
    assert fast["a_counts"].tolist() == ref["a_counts"].tolist()


@settings(max_examples=200, deadline=None, derandomize=True)
@given(
    keys=st.lists(
        st.tuples(
            st.integers(0, 3),
            st.sampled_from(["a", "b", "", " "]),
            st.sampled_from([0.0, -0.0, 1.5]),
        ),
        max_size=12,
    )
)
def test_duplicate_keys_found_as_a_row_by_row_scan_would(keys):
    from antenna_metrology.io.tables import TableSchema, _first_duplicate

    schema = TableSchema(
        "k", SPOTS.columns, key=("frame", "beam", "t_s"), key_requires_nonempty="beam"
    )
    cols = {
        "frame": np.array([k[0] for k in keys], dtype=np.int64),
        "beam": np.array([k[1] for k in keys], dtype=object),
        "t_s": np.array([k[2] for k in keys], dtype=float),
    }
    seen: dict = {}
    expected = None
    for i, k in enumerate(keys):
        if k[1].strip() == "":
            continue
        if k in seen:  # Python: 0.0 == -0.0
            expected = (i, seen[k])
            break
        seen[k] = i
    assert _first_duplicate(schema, cols) == expected


@settings(max_examples=200, deadline=None, derandomize=True)
@given(
    keys=st.lists(
        st.tuples(st.sampled_from([-1.0, -0.0, 0.0, 2.5, 7.0]), st.sampled_from(["L1", "L2"])),
        max_size=14,
    ),
    in_order=st.booleans(),
)
def test_duplicate_keys_of_a_file_in_time_order_found_as_a_scan_would(keys, in_order):
    """A float first key in non-decreasing order takes the run-numbering path (no sort);
    out of order, the general one: both against a row-by-row scan."""
    from antenna_metrology.io.formats import FBG_WAVELENGTHS
    from antenna_metrology.io.tables import _first_duplicate

    if in_order:
        keys = sorted(keys, key=lambda k: k[0])  # -0.0 and 0.0 stay in their given order
    cols = {
        "t_s": np.array([k[0] for k in keys], dtype=float),
        "sensor": np.array([k[1] for k in keys], dtype=object),
    }
    seen: dict = {}
    expected = None
    for i, k in enumerate(keys):
        if k in seen:  # Python: 0.0 == -0.0
            expected = (i, seen[k])
            break
        seen[k] = i
    assert _first_duplicate(FBG_WAVELENGTHS, cols) == expected
    # the sensor's codes from an encoding already made, as the Parquet reader's
    # dictionary may give it: each value twice in the dictionary, the cells split
    # between the two entries (equal names, different indices: still one key)
    names = sorted(set(cols["sensor"].tolist()))
    values = np.array(names + names, dtype=object)
    idx = np.array([names.index(v) + len(names) * (i % 2) for i, v in enumerate(cols["sensor"])])
    assert _first_duplicate(FBG_WAVELENGTHS, cols, {"sensor": (values, idx)}) == expected


# --------------------------------------------------------------------------- durable writes


def test_atomic_write_syncs_and_removes_stale_temporaries(tmp_path, rng, monkeypatch):
    import os

    target = tmp_path / "poses.csv"
    stale = tmp_path / ".poses.csv.antmet-abc123.tmp"  # left by a write killed with -9
    stale.write_text("half a file")
    other = tmp_path / ".other.csv.antmet-x.tmp"  # another target's: not ours to remove
    other.write_text("x")
    synced = []
    real = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: (synced.append(fd), real(fd))[1])
    write_table(target, POSES, _pose_columns(3, rng))
    assert len(synced) == 2  # the file's data, then the folder's entry for the rename
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([target.name, other.name])
    assert len(read_table(target, POSES)) == 3


def test_atomic_write_failure_leaves_target_and_no_temporary(tmp_path):
    from antenna_metrology.io import atomic_write

    target = tmp_path / "x.txt"
    target.write_text("old")

    def boom(tmp):
        tmp.write_text("partial")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        atomic_write(target, boom)
    assert [p.name for p in tmp_path.iterdir()] == ["x.txt"] and target.read_text() == "old"


def test_fast_path_takes_ordinary_numbers_exactly(rng):
    from antenna_metrology.io.tables import Column, TableSchema, _read_csv_arrow, read_csv_text

    schema = TableSchema(
        "numbers", (Column("t_s", "float", nullable=True, finite=False), Column("a_counts", "int"))
    )
    x = rng.normal(size=500) * 10.0 ** rng.integers(-300, 300, 500)
    n = rng.integers(-(2**63), 2**63 - 1, 500, dtype=np.int64)
    cells = [repr(float(v)) for v in x]
    cells[:4] = ["nan", "-inf", " 1.5 ", "1e-5"]
    text = "t_s,a_counts\n" + "".join(f"{a},{b}\n" for a, b in zip(cells, n, strict=True))
    fast = _read_csv_arrow(text.encode(), schema, "f")
    assert fast is not None
    ref = read_csv_text(text, schema, "f")
    np.testing.assert_array_equal(fast["t_s"], ref["t_s"])  # bit-exact, NaN included
    assert fast["a_counts"].tolist() == ref["a_counts"].tolist() == n.tolist()


def test_parquet_string_cell_that_is_not_utf8(tmp_path):
    # found by bench/fuzz.py: a damaged string page crashed pyarrow's conversion
    import pyarrow as pa
    import pyarrow.parquet as pq

    p = tmp_path / "b.parquet"
    t = pa.table(
        {"beam": ["l1", "zzzz"], "x_mm": [0.0, 1.0], "y_mm": [0.0, 1.0], "z_mm": [0.0, 1.0]}
    )
    pq.write_table(t, p, compression="none", use_dictionary=False, write_statistics=False)
    raw = p.read_bytes()
    assert raw.count(b"zzzz") >= 1
    p.write_bytes(raw.replace(b"zzzz", b"z\xffzz"))
    with pytest.raises(DataFormatError, match=r"row 2, column 'beam': expected UTF-8 text"):
        read_table(p, BEAM_CALIBRATION)
