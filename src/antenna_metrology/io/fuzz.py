"""Mutated inputs for fuzzing the readers (tests/io/test_fuzz.py, bench/fuzz.py).

:func:`valid_csv` writes a small valid file of a format with random but legal
values; :func:`mutate_csv` damages it the ways files get damaged (a flipped or
lost byte, an inserted one, a cut or repeated line, a cell replaced by an
awkward value, a stray quote or separator).
"""

from __future__ import annotations

import numpy as np

from .formats import POSE_STATUSES, SCHEMAS
from .tables import TableSchema

__all__ = ["AWKWARD_CELLS", "mutate_csv", "valid_csv"]

#: Cells that have tripped parsers: digit separators, other scripts' digits, huge and tiny
#: numbers, special values in every spelling, whitespace, quotes, separators, control bytes.
AWKWARD_CELLS: tuple[str, ...] = (
    "",
    " ",
    "nan",
    "NaN",
    "-nan",
    "inf",
    "-Infinity",
    "1e309",
    "-1e-400",
    "1_000",
    "\u0661\u0662",
    "\uff11",
    "0x10",
    "9" * 5000,
    "-9223372036854775809",
    "9223372036854775807",
    "1.5e",
    '"1"',
    '"a,b"',
    "\t3",
    "3 4",
    "\u00a05",
    "\u200b",
    "null",
    "True",
    "\x00",
)


def _cell(schema: TableSchema, name: str, i: int, rng: np.random.Generator) -> str:
    col = schema.column(name)
    assert col is not None
    if col.kind == "int":
        return str(int(rng.integers(0, 10**6)) if col.minimum is not None else i)
    if col.kind == "float":
        if name == "t_s":
            return repr(0.001 * i)
        if name == "temperature_c":
            return repr(float(rng.uniform(-20, 40)))
        if name == "wavelength_nm":
            return repr(float(rng.uniform(1525, 1565)))
        if name == "elevation_deg":
            return repr(float(rng.uniform(5, 90)))
        if col.minimum is not None:
            return repr(float(abs(rng.normal())))
        return repr(float(rng.normal() * 10.0 ** rng.integers(-6, 3)))
    if col.choices:
        return "ok" if "ok" in col.choices else col.choices[0]
    if name in ("detector",):
        return f"psd{i % 3 + 1}"
    if name in ("beam",):
        return f"b{i}"
    return f"{name}{i}"


def valid_csv(kind: str, rng: np.random.Generator, rows: int = 6) -> str:
    """A small valid CSV file of format ``kind`` (a key of :data:`SCHEMAS`).

    Parameters
    ----------
    kind : str
        The format.
    rng : numpy.random.Generator
        Source of the values.
    rows : int
        Data rows.

    Returns
    -------
    str
        The file's text, header first; every key unique, every value legal.
    """
    schema = SCHEMAS[kind]
    names = [c.name for c in schema.columns]
    lines = [",".join(names)]
    for i in range(rows):
        lines.append(",".join(_cell(schema, n, i, rng) for n in names))
    assert "ok" in POSE_STATUSES
    return "\n".join(lines) + "\n"


def mutate_csv(raw: bytes, rng: np.random.Generator) -> bytes:
    """One to three random damages to a CSV file's bytes.

    Parameters
    ----------
    raw : bytes
        A file's content.
    rng : numpy.random.Generator

    Returns
    -------
    bytes
    """
    b = bytearray(raw)
    for _ in range(int(rng.integers(1, 4))):
        op = int(rng.integers(0, 8))
        pos = int(rng.integers(0, max(len(b), 1)))
        if op == 0 and b:  # flip a byte
            b[pos % len(b)] ^= 1 << int(rng.integers(0, 8))
        elif op == 1 and b:  # lose a byte
            del b[pos % len(b)]
        elif op == 2:  # insert a byte that means something to a CSV reader
            b[pos:pos] = bytes([int(rng.choice(list(b',"\n\r \t0.-e_')))])
        elif op == 3:  # cut the file
            del b[pos:]
        elif op == 4:  # repeat a line (a duplicate key)
            lines = bytes(b).split(b"\n")
            k = int(rng.integers(0, len(lines)))
            lines.insert(k, lines[k])
            b = bytearray(b"\n".join(lines))
        else:  # replace one cell by an awkward value
            lines = bytes(b).decode("utf-8", "replace").split("\n")
            k = int(rng.integers(0, len(lines)))
            cells = lines[k].split(",")
            j = int(rng.integers(0, len(cells)))
            cells[j] = AWKWARD_CELLS[int(rng.integers(0, len(AWKWARD_CELLS)))]
            lines[k] = ",".join(cells)
            b = bytearray("\n".join(lines).encode("utf-8"))
    return bytes(b)
