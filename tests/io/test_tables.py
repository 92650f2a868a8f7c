"""Validating readers and atomic writers (antenna_metrology.io)."""

from __future__ import annotations

import numpy as np
import pytest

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
