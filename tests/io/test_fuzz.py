"""Fuzzing the readers: mutated files give a Table or a DataFormatError, nothing else.

For every format, a valid CSV and Parquet file is mutated (bytes flipped, inserted,
deleted, lines duplicated or cut, cells replaced by awkward values). Whatever
``read_table`` accepts must survive a write/read round trip unchanged (nothing was
silently coerced into something the writer would not reproduce); whatever it
refuses must be refused with the project's own error. ``bench/fuzz.py`` runs the
same mutations by the ten thousand.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from antenna_metrology.errors import DataFormatError
from antenna_metrology.io import SCHEMAS, read_table, write_table
from antenna_metrology.io.fuzz import AWKWARD_CELLS, mutate_csv, valid_csv

KINDS = sorted(SCHEMAS)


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


def check_one(path, kind: str, tmp_path) -> str:
    """'accepted' or 'refused'; raises on anything else."""
    schema = SCHEMAS[kind]
    try:
        t = read_table(path, schema)
    except DataFormatError as exc:
        assert "\n" not in str(exc) and str(exc).startswith(str(path)), str(exc)
        return "refused"
    for suffix in (".csv", ".parquet"):
        back = read_table(write_table(tmp_path / f"back{suffix}", schema, t.columns), schema)
        assert _same(t, back), f"{kind}: accepted input not reproduced through {suffix}"
    return "accepted"


@pytest.mark.parametrize("kind", KINDS)
@settings(
    max_examples=60,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(data=st.data())
def test_mutated_csv_is_read_or_refused_cleanly(kind, data, tmp_path):
    seed = data.draw(st.integers(0, 2**32 - 1))
    text = valid_csv(kind, np.random.default_rng(seed))
    raw = mutate_csv(text.encode(), np.random.default_rng(seed + 1))
    p = tmp_path / "in.csv"
    p.write_bytes(raw)
    check_one(p, kind, tmp_path)


@pytest.mark.parametrize("kind", KINDS)
def test_awkward_cells_in_every_column(kind, tmp_path):
    text = valid_csv(kind, np.random.default_rng(0))
    header, first, *rest = text.splitlines()
    outcome = {}
    for cell in AWKWARD_CELLS:
        for j, name in enumerate(header.split(",")):
            row = first.split(",")
            row[j] = cell
            p = tmp_path / "in.csv"
            p.write_text("\n".join([header, ",".join(row), *rest]) + "\n", encoding="utf-8")
            outcome[cell, name] = check_one(p, kind, tmp_path)
    # the strict grammar: none of these is a number in any numeric column
    for cell in ("1_000", "\u0661\u0662", "\uff11", "0x10", "9" * 5000, "1.5e", "null", "True"):
        for name in header.split(","):
            if SCHEMAS[kind].column(name).kind != "str":
                assert outcome[cell, name] == "refused", (cell, name)


@pytest.mark.parametrize("kind", KINDS)
def test_mutated_parquet_is_read_or_refused_cleanly(kind, tmp_path):
    rng = np.random.default_rng(7)
    schema = SCHEMAS[kind]
    good = read_table(_csv(tmp_path, valid_csv(kind, rng)), schema)
    src = write_table(tmp_path / "good.parquet", schema, good.columns).read_bytes()
    counts = {"accepted": 0, "refused": 0}
    for _ in range(25):
        raw = bytearray(src)
        for _ in range(int(rng.integers(1, 4))):
            raw[int(rng.integers(0, len(raw)))] = int(rng.integers(0, 256))
        p = tmp_path / "m.parquet"
        p.write_bytes(bytes(raw))
        counts[check_one(p, kind, tmp_path)] += 1
    assert sum(counts.values()) == 25


def _csv(tmp_path, text):
    p = tmp_path / "v.csv"
    p.write_text(text, encoding="utf-8")
    return p
