"""Validating readers and atomic writers for the long-format data tables.

A table is read whole into a :class:`Table` of numpy columns, in file order.
CSV is parsed by ``pyarrow.csv`` and checked with vectorised rules; a file the
fast path cannot take as it is (quoted cells, a cell it does not parse, any
rule broken) is read again by the line-by-line reader, which is the reference:
it names the exact line, and both readers accept the same cells with the same
values (``tests/io/test_tables.py`` compares them). Numbers are plain ASCII
decimal or scientific notation (``1``, ``-2.5``, ``.5``, ``3e-4``), ``nan`` and
``inf``/``infinity`` in any case; digit separators (``1_000``), other scripts'
digits and integers beyond 64 bits are refused. Every problem raises
:class:`~antenna_metrology.errors.DataFormatError` naming the file, the line
(CSV, 1-based, the header is line 1) or the row (1-based data row), the column
and what was expected; nothing is dropped, filled in or reordered. The
formats themselves are in :mod:`antenna_metrology.io.formats` and
``docs/formats.md``.
"""

from __future__ import annotations

import contextlib
import csv
import io
import math
import os
import re
import tempfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from glob import escape as glob_escape
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ..errors import DataFormatError, InputError

__all__ = ["Column", "Table", "TableSchema", "atomic_write", "read_table", "write_table"]

Kind = Literal["int", "float", "str"]
_NAN_TEXT = {"", "nan", "NaN", "NAN"}
# ASCII only: Python's int() and float() also take "1_000" and other scripts' digits.
_INT_RE = re.compile(r"[+-]?[0-9]+")
_FLOAT_RE = re.compile(
    r"[+-]?(?:(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|inf|infinity|nan)",
    re.IGNORECASE,
)
_INT64_DIGITS = 19  # 2**63 - 1 has 19 digits: longer text cannot fit, whatever its value


@dataclass(frozen=True)
class Column:
    """One column of a table schema.

    Attributes
    ----------
    name : str
        Column name, with its unit (``u_mm``, ``t_s``).
    kind : {"int", "float", "str"}
    required : bool
        A required column must be present; an optional one may be absent.
    nullable : bool
        float: NaN (written ``nan`` or an empty cell) is allowed. str: the empty
        string is allowed. int: never nullable.
    finite : bool
        float: +-inf is refused.
    minimum : float, optional
        Smallest allowed value (int and float).
    choices : tuple of str, optional
        Allowed values of a str column.
    """

    name: str
    kind: Kind
    required: bool = True
    nullable: bool = False
    finite: bool = True
    minimum: float | None = None
    choices: tuple[str, ...] | None = None
    description: str = ""


RowCheck = Callable[[Mapping[str, np.ndarray]], tuple[np.ndarray, str, str] | None]


@dataclass(frozen=True)
class TableSchema:
    """A table format: its columns, its key and any cross-column rule.

    Attributes
    ----------
    name : str
        Format name (``"spots"``, ``"poses"``...).
    columns : tuple of Column
    key : tuple of str
        Columns whose combination must be unique (empty: no key).
    key_requires_nonempty : str, optional
        A str key column for which rows with an empty value are exempt from the
        uniqueness rule (spots with an unknown beam id).
    extra : tuple of (regex, Column template)
        Optional extra columns allowed by name pattern (one-sigma columns of
        poses); the template gives kind and rules.
    checks : tuple of callables
        Row rules over whole columns: each returns ``None`` or
        ``(bad_row_mask, column, message)``.
    """

    name: str
    columns: tuple[Column, ...]
    key: tuple[str, ...] = ()
    key_requires_nonempty: str | None = None
    extra: tuple[tuple[str, Column], ...] = ()
    checks: tuple[RowCheck, ...] = field(default=())

    def column(self, name: str) -> Column | None:
        """The column of that name (an extra column matched by pattern), else None."""
        for c in self.columns:
            if c.name == name:
                return c
        for pattern, template in self.extra:
            if re.fullmatch(pattern, name):
                return Column(
                    name,
                    template.kind,
                    False,
                    template.nullable,
                    template.finite,
                    template.minimum,
                    template.choices,
                    template.description,
                )
        return None

    def expected(self) -> str:
        """Human description of the columns, for messages."""
        parts = [c.name + ("" if c.required else " (optional)") for c in self.columns]
        parts += [f"/{p}/ (optional)" for p, _ in self.extra]
        return ", ".join(parts)


@dataclass
class Table:
    """A validated table: columns in file order, plus where it came from."""

    schema: TableSchema
    columns: dict[str, np.ndarray]
    source: str = "<memory>"

    def __len__(self) -> int:
        return len(next(iter(self.columns.values()))) if self.columns else 0

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def __contains__(self, name: object) -> bool:
        return name in self.columns


# --------------------------------------------------------------------------- helpers


class _Where:
    """Turns a 0-based data-row index into the text of a location."""

    def __init__(self, source: str, lines: list[int] | None):
        self.source = source
        self.lines = lines  # file line of each data row (CSV), None for Parquet

    def row(self, i: int) -> str:
        if self.lines is not None:
            return f"line {self.lines[i]} (row {i + 1})"
        return f"row {i + 1}"

    def fail(self, i: int | None, col: str | None, msg: str) -> DataFormatError:
        loc = []
        if i is not None:
            loc.append(self.row(i))
        if col is not None:
            loc.append(f"column {col!r}")
        prefix = f"{self.source}: {', '.join(loc)}" if loc else self.source
        return DataFormatError(f"{prefix}: {msg}")


def _short(text: Any) -> str:
    s = repr(text)
    return s if len(s) <= 40 else s[:37] + "..."


def _convert_text(values: list[str], col: Column, where: _Where) -> np.ndarray:
    """Strings of one CSV column -> typed numpy array, with row-precise errors."""
    if col.kind == "str":
        return np.array(values, dtype=object)
    if col.kind == "int":
        out = np.empty(len(values), dtype=np.int64)
        for i, v in enumerate(values):
            t = v.strip()
            if not _INT_RE.fullmatch(t):
                what = "an empty cell" if t == "" else _short(v)
                raise where.fail(i, col.name, f"expected an integer, got {what}")
            # the length first: int() of thousands of digits is slow or refused
            too_long = len(t.lstrip("+-").lstrip("0")) > _INT64_DIGITS
            n = 0 if too_long else int(t)
            if too_long or not -(2**63) <= n < 2**63:
                raise where.fail(i, col.name, f"integer {_short(t)} does not fit in 64 bits")
            out[i] = n
        return out
    out = np.empty(len(values), dtype=np.float64)
    for i, v in enumerate(values):
        t = v.strip()
        if t in _NAN_TEXT:
            out[i] = math.nan
            continue
        if not _FLOAT_RE.fullmatch(t):
            raise where.fail(i, col.name, f"expected a number, got {_short(v)}")
        out[i] = float(t)
    return out


def _validate(
    schema: TableSchema, cols: dict[str, np.ndarray], where: _Where, present: list[str]
) -> None:
    """Value rules of each column, then the key, then the cross-column checks."""
    for name in present:
        col = schema.column(name)
        assert col is not None
        a = cols[name]
        if col.kind == "float":
            nan = np.isnan(a)
            if not col.nullable and nan.any():
                i = int(np.argmax(nan))
                raise where.fail(
                    i,
                    name,
                    "expected a number, got NaN or an empty cell (not allowed in this column)",
                )
            inf = np.isinf(a)
            if col.finite and inf.any():
                i = int(np.argmax(inf))
                raise where.fail(i, name, f"expected a finite number, got {a[i]}")
        if col.kind == "str":
            if not col.nullable:
                empty = _blank(a)
                if empty.any():
                    i = int(np.argmax(empty))
                    raise where.fail(i, name, "expected a value, got an empty cell")
            if col.choices is not None:
                bad = ~np.isin(a, np.array(col.choices, dtype=object))
                if bad.any():
                    i = int(np.argmax(bad))
                    raise where.fail(
                        i, name, f"expected one of {list(col.choices)}, got {_short(a[i])}"
                    )
        if col.minimum is not None and col.kind in ("int", "float"):
            with np.errstate(invalid="ignore"):
                low = a < col.minimum
            if low.any():
                i = int(np.argmax(low))
                raise where.fail(i, name, f"expected a value >= {col.minimum:g}, got {a[i]}")
    if schema.key:
        dup = _first_duplicate(schema, cols)
        if dup is not None:
            i, first = dup
            desc = ", ".join(f"{n}={_item(cols[n][i])!r}" for n in schema.key)
            raise where.fail(i, None, f"duplicate key ({desc}); first seen at {where.row(first)}")
    for check in schema.checks:
        res = check(cols)
        if res is not None:
            mask, name, msg = res
            if mask.any():
                raise where.fail(int(np.argmax(mask)), name, msg)


def _item(v: Any) -> Any:
    return v.item() if isinstance(v, np.generic) else v


def _blank(a: np.ndarray) -> np.ndarray:
    """Cells of a str column that are empty or only whitespace, (n,) bool."""
    if len(a) == 0:
        return np.zeros(0, dtype=bool)
    pa, pc = _arrow_compute()
    s = pc.utf8_trim_whitespace(pa.array(a, type=pa.string()))
    return pc.equal(pc.utf8_length(s), 0).to_numpy(zero_copy_only=False)


def _codes(a: np.ndarray) -> tuple[np.ndarray, int]:
    """Integer codes of a key column's values (equal values, equal codes) and their count."""
    if a.dtype == object:
        pa, pc = _arrow_compute()
        enc = pc.dictionary_encode(pa.array(a, type=pa.string()))
        return enc.indices.to_numpy(zero_copy_only=False).astype(np.int64), len(enc.dictionary)
    _, inv = np.unique(a, return_inverse=True)
    return inv.reshape(-1).astype(np.int64), int(inv.max(initial=-1)) + 1


def _first_duplicate(schema: TableSchema, cols: Mapping[str, np.ndarray]) -> tuple[int, int] | None:
    """The first row (file order) whose key was seen before, and where; None if unique.

    Rows with a NaN in a key column are never duplicates (NaN equals nothing),
    nor rows whose ``key_requires_nonempty`` cell is blank.
    """
    n = len(cols[schema.key[0]])
    if n < 2:
        return None
    keep = np.ones(n, dtype=bool)
    if schema.key_requires_nonempty:
        keep &= ~_blank(cols[schema.key_requires_nonempty])
    code = np.zeros(n, dtype=np.int64)
    radix = 1
    for k in schema.key:
        a = cols[k]
        if a.dtype.kind == "f":
            keep &= ~np.isnan(a)
            a = np.where(np.isnan(a), 0.0, a) + 0.0  # -0.0 and 0.0 are one key, as in Python
        c, m = _codes(a)
        if radix * max(m, 1) >= 2**62:  # re-code the combined key before it overflows
            code, radix = _codes(code)
        code = code * max(m, 1) + c
        radix *= max(m, 1)
    rows = np.flatnonzero(keep)
    if rows.size < 2:
        return None
    order = rows[np.argsort(code[rows], kind="stable")]
    same = code[order[1:]] == code[order[:-1]]
    if not same.any():
        return None
    later = order[1:][same]  # each is a repeat of an earlier row of its group
    i = int(later.min())
    first = int(np.flatnonzero(keep & (code == code[i]))[0])
    return i, first


def _header(schema: TableSchema, header: list[str], source: str) -> None:
    seen = set()
    for h in header:
        if h in seen:
            raise DataFormatError(f"{source}: column {h!r} appears twice in the header")
        seen.add(h)
        if schema.column(h) is None:
            raise DataFormatError(
                f"{source}: unknown column {h!r} for a {schema.name} table; expected columns: "
                f"{schema.expected()}"
            )
    missing = [c.name for c in schema.columns if c.required and c.name not in seen]
    if missing:
        raise DataFormatError(
            f"{source}: missing column(s) {missing} for a {schema.name} table; expected "
            f"columns: {schema.expected()}"
        )


def _order(schema: TableSchema, present: list[str]) -> list[str]:
    """Schema columns first, in schema order, then extra columns in file order."""
    known = [c.name for c in schema.columns if c.name in present]
    return known + [p for p in present if p not in known]


# --------------------------------------------------------------------------- reading


def _is_parquet(path: Path) -> bool:
    return path.suffix.lower() in (".parquet", ".pq")


def read_table(path: str | Path, schema: TableSchema) -> Table:
    """Read and validate a CSV or Parquet file (by suffix) against ``schema``.

    Parameters
    ----------
    path : str or Path
        ``.csv`` (UTF-8, a BOM and CRLF line ends accepted) or ``.parquet`` / ``.pq``.
    schema : TableSchema
        The format (:mod:`antenna_metrology.io.formats`).

    Returns
    -------
    Table
        Columns in schema order, then extra columns in file order; rows in file order.

    Raises
    ------
    DataFormatError
        Naming file, line/row and column of the first problem.
    """
    p = Path(path)
    if not p.exists():
        raise DataFormatError(f"{p}: no such file")
    if _is_parquet(p):
        return _read_parquet(p, schema)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise DataFormatError(f"{p}: cannot read ({exc.strerror})") from None
    fast = _read_csv_arrow(raw, schema, str(p))
    if fast is not None:
        return fast
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise DataFormatError(f"{p}: not UTF-8 text (byte {exc.start})") from None
    return read_csv_text(text, schema, str(p))


def _read_csv_arrow(raw: bytes, schema: TableSchema, source: str) -> Table | None:
    """The fast path: ``pyarrow.csv`` block by block, the cells checked against the
    reference grammar and converted by Arrow, then the vectorised rules.

    Returns None whenever the file is not plainly valid (quotes anywhere, a cell
    Arrow does not parse, a broken rule), so that :func:`read_csv_text` reads it
    and names the exact line; the two agree on every cell Arrow accepts.
    """
    if b'"' in raw or b"\r" in raw.replace(b"\r\n", b""):
        return None  # quoting and lone CRs: leave the tokenising to the reference reader
    pa, _ = _arrow_compute()
    import pyarrow.csv as pacsv

    body = raw[3:] if raw.startswith(b"\xef\xbb\xbf") else raw
    first = body.split(b"\n", 1)[0].rstrip(b"\r")
    try:
        header = [h.strip() for h in first.decode("utf-8").split(",")]
    except UnicodeDecodeError:
        return None
    if not first.strip() or len(set(header)) != len(header):
        return None
    if any(schema.column(h) is None for h in header):
        return None
    if any(c.required and c.name not in header for c in schema.columns):
        return None
    # Every column is read as text and checked against the reference grammar
    # before conversion: Arrow's own parsers also take "0x10" and "nan(1)".
    try:
        reader = pacsv.open_csv(
            pa.BufferReader(body),
            read_options=pacsv.ReadOptions(
                skip_rows=1, column_names=header, block_size=_BLOCK_BYTES
            ),
            parse_options=pacsv.ParseOptions(quote_char=False, newlines_in_values=False),
            convert_options=pacsv.ConvertOptions(
                column_types=dict.fromkeys(header, pa.string()),
                strings_can_be_null=False,
                quoted_strings_can_be_null=False,
            ),
        )
        parts: dict[str, list[np.ndarray]] = {h: [] for h in header}
        for batch in reader:
            for h, arr in zip(header, batch.columns, strict=True):
                a = _convert_arrow(arr, schema.column(h).kind)  # type: ignore[union-attr]
                if a is None:
                    return None
                parts[h].append(a)
    except (pa.ArrowException, ValueError):
        return None
    empty = {"int": np.int64, "float": np.float64, "str": object}
    cols: dict[str, np.ndarray] = {
        h: np.concatenate(v) if v else np.empty(0, dtype=empty[schema.column(h).kind])  # type: ignore[union-attr]
        for h, v in parts.items()
    }
    try:
        _validate(schema, cols, _Where(source, None), header)
    except DataFormatError:
        return None
    order = _order(schema, header)
    return Table(schema, {k: cols[k] for k in order}, source)


def read_csv_text(text: str, schema: TableSchema, source: str = "<text>") -> Table:
    """Validate CSV text line by line: the reference reader behind :func:`read_table`.

    Parameters
    ----------
    text : str
        The whole CSV text, header first.
    schema : TableSchema
    source : str
        Named in error messages (a file name).

    Returns
    -------
    Table

    Raises
    ------
    DataFormatError
        Naming the line (the header is line 1), row and column of the first problem.
    """
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        header = next(reader)
    except StopIteration:
        raise DataFormatError(
            f"{source}: empty file; expected a header line with columns: {schema.expected()}"
        ) from None
    except csv.Error as exc:
        raise DataFormatError(f"{source}: line 1: {exc}") from None
    header = [h.strip() for h in header]
    _header(schema, header, source)
    values: list[list[str]] = [[] for _ in header]
    lines: list[int] = []
    try:
        for fields in reader:
            if not fields or (len(fields) == 1 and fields[0].strip() == ""):
                continue  # a blank line holds no row (a trailing newline, say)
            if len(fields) != len(header):
                raise DataFormatError(
                    f"{source}: line {reader.line_num}: {len(fields)} fields, expected "
                    f"{len(header)} (the header has {len(header)})"
                )
            lines.append(reader.line_num)
            for v, f in zip(values, fields, strict=True):
                v.append(f)
    except csv.Error as exc:
        raise DataFormatError(f"{source}: line {reader.line_num}: {exc}") from None
    where = _Where(source, lines)
    cols: dict[str, np.ndarray] = {}
    for name, vals in zip(header, values, strict=True):
        col = schema.column(name)
        assert col is not None
        cols[name] = _convert_text(vals, col, where)
    _validate(schema, cols, where, header)
    order = _order(schema, header)
    return Table(schema, {k: cols[k] for k in order}, source)


_BLOCK_BYTES = 1 << 24  # Arrow parses in blocks: memory is one block of text plus the arrays
_ARROW_INT = r"^[+-]?[0-9]+$"
_ARROW_FLOAT = r"^[+-]?(?:(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|inf|infinity|nan)$"


def _convert_arrow(arr: Any, kind: Kind) -> np.ndarray | None:
    """One column of one block, text -> numpy, or None where the reference reader must look."""
    pa, pc = _arrow_compute()
    if kind == "str":
        return arr.to_numpy(zero_copy_only=False).astype(object, copy=False)
    s = pc.utf8_trim_whitespace(arr)
    if kind == "int":
        ok = pc.match_substring_regex(s, _ARROW_INT)
        # more than sign + 19 digits may still fit (leading zeros): the reference decides
        if not pc.all(ok).as_py() or (pc.max(pc.utf8_length(s)).as_py() or 0) > 20:
            return None
        try:
            v = pc.cast(pc.replace_substring_regex(s, r"^\+", ""), pa.int64())
        except pa.ArrowInvalid:  # beyond 64 bits
            return None
        return v.to_numpy(zero_copy_only=False).astype(np.int64, copy=False)
    nan = pc.is_in(s, value_set=pa.array(sorted(_NAN_TEXT)))
    ok = pc.or_(nan, pc.match_substring_regex(s, _ARROW_FLOAT, ignore_case=True))
    if not pc.all(ok).as_py():
        return None
    v = pc.cast(pc.if_else(nan, "nan", s), pa.float64())
    return v.to_numpy(zero_copy_only=False).astype(np.float64, copy=False)


def _arrow_compute():
    import pyarrow as pa
    import pyarrow.compute as pc

    return pa, pc


def _first_non_utf8(values: list[bytes]) -> int | None:
    for i, v in enumerate(values):
        try:
            v.decode("utf-8")
        except UnicodeDecodeError:
            return i
    return None


def _read_parquet(p: Path, schema: TableSchema) -> Table:
    pa, _ = _arrow_compute()
    import pyarrow.parquet as pq

    try:
        t = pq.read_table(p)
        header = [str(n) for n in t.column_names]
    except (pa.ArrowException, OSError, UnicodeDecodeError, ValueError) as exc:
        raise DataFormatError(f"{p}: not a readable Parquet file ({_short(str(exc))})") from None
    _header(schema, header, str(p))
    where = _Where(str(p), None)
    cols: dict[str, np.ndarray] = {}
    for name in header:
        col = schema.column(name)
        assert col is not None
        arr = t.column(name)
        typ = arr.type
        nulls = arr.is_null().to_numpy(zero_copy_only=False)
        if col.kind == "int":
            if not pa.types.is_integer(typ):
                raise where.fail(None, name, f"expected an integer column, got type {typ}")
            if nulls.any():
                raise where.fail(int(np.argmax(nulls)), name, "expected an integer, got null")
            a = arr.to_numpy()
            if a.dtype == np.uint64 and a.size and a.max() >= np.uint64(2**63):
                # would wrap to a negative int64 (a count of 2**64 - 1 is not -1)
                i = int(np.argmax(a >= np.uint64(2**63)))
                raise where.fail(i, name, f"integer {a[i]} does not fit in a signed 64-bit integer")
            cols[name] = a.astype(np.int64)
        elif col.kind == "float":
            if not (pa.types.is_floating(typ) or pa.types.is_integer(typ)):
                raise where.fail(None, name, f"expected a numeric column, got type {typ}")
            a = arr.to_numpy(zero_copy_only=False).astype(np.float64)
            a[nulls] = np.nan
            cols[name] = a
        else:
            if not (pa.types.is_string(typ) or pa.types.is_large_string(typ)):
                raise where.fail(None, name, f"expected a string column, got type {typ}")
            arr = arr.fill_null("")
            try:
                arr.validate(full=True)  # a damaged file can hold bytes that are not UTF-8
            except pa.ArrowInvalid:
                i = _first_non_utf8(arr.cast(pa.binary()).to_pylist())
                raise where.fail(i, name, "expected UTF-8 text, got invalid bytes") from None
            cols[name] = arr.to_numpy(zero_copy_only=False).astype(object, copy=False)
    _validate(schema, cols, where, header)
    order = _order(schema, header)
    return Table(schema, {k: cols[k] for k in order}, str(p))


# --------------------------------------------------------------------------- writing


def _format_cell(v: Any, kind: Kind) -> str:
    if kind == "float":
        f = float(v)
        return "nan" if math.isnan(f) else repr(f)  # shortest text that round-trips
    if kind == "int":
        return str(int(v))
    return str(v)


def write_table(path: str | Path, schema: TableSchema, columns: Mapping[str, Any]) -> Path:
    """Validate ``columns`` against ``schema`` and write them atomically.

    The file appears complete or not at all and survives power loss
    (:func:`atomic_write`). CSV or Parquet by suffix.

    Parameters
    ----------
    path : str or Path
    schema : TableSchema
    columns : mapping of column name -> 1-D array-like, all the same length

    Raises
    ------
    DataFormatError
        If the columns do not follow the schema (nothing is written).
    """
    p = Path(path)
    source = f"{p} (writing)"
    names = list(columns)
    _header(schema, names, source)
    lengths = {len(np.asarray(columns[n])) for n in names}
    if len(lengths) > 1:
        raise DataFormatError(f"{source}: columns differ in length {sorted(lengths)}")
    cols: dict[str, np.ndarray] = {}
    for n in names:
        col = schema.column(n)
        assert col is not None
        a = np.asarray(columns[n])
        if col.kind == "int":
            if a.size and not np.issubdtype(a.dtype, np.integer):
                raise DataFormatError(
                    f"{source}: column {n!r}: expected integers, got dtype {a.dtype}"
                )
            a = a.astype(np.int64)
        elif col.kind == "float":
            a = a.astype(np.float64)
        else:
            a = np.array(["" if v is None else str(v) for v in a], dtype=object)
        cols[n] = a
    _validate(schema, cols, _Where(source, None), names)
    order = _order(schema, names)
    kinds = [schema.column(n).kind for n in order]  # type: ignore[union-attr]

    def write(tmp: Path) -> None:
        if _is_parquet(p):
            pa, _ = _arrow_compute()
            import pyarrow.parquet as pq

            arrays = {
                n: pa.array(list(cols[n]), type=pa.string()) if k == "str" else pa.array(cols[n])
                for n, k in zip(order, kinds, strict=True)
            }
            pq.write_table(pa.table(arrays), tmp)
        else:
            with open(tmp, "w", encoding="utf-8", newline="") as fh:
                w = csv.writer(fh, lineterminator="\n")
                w.writerow(order)
                for i in range(len(cols[order[0]]) if order else 0):
                    w.writerow(
                        [_format_cell(cols[n][i], k) for n, k in zip(order, kinds, strict=True)]
                    )

    return atomic_write(p, write)


_TMP_TAG = ".antmet-"  # temporaries are ".<name>.antmet-<random>.tmp" beside the target


def atomic_write(path: str | Path, write: Callable[[Path], None]) -> Path:
    """Write a file so that it appears complete or not at all, and survives power loss.

    ``write(tmp)`` fills a temporary file in the target's folder; it is then
    flushed to disk (``fsync``), renamed over the target and the folder itself
    is synced so that the rename is durable. Temporaries of earlier writes to
    the same target that were interrupted (``kill -9``, power loss) are removed
    first: they have a recognisable name, ``.<name>.antmet-<random>.tmp``. One
    writer per target is assumed.

    Parameters
    ----------
    path : str or Path
        The target; its folder is created if needed.
    write : callable
        Called once with the temporary file's path.

    Returns
    -------
    Path
        ``path``.
    """
    p = Path(path)
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        for stale in p.parent.glob(f".{glob_escape(p.name)}{_TMP_TAG}*.tmp"):
            with contextlib.suppress(OSError):
                stale.unlink()
        fd, name = tempfile.mkstemp(prefix=f".{p.name}{_TMP_TAG}", suffix=".tmp", dir=p.parent)
    except OSError as exc:
        # a folder that is a file, a read-only or missing mount: bad output path, not a crash
        raise InputError(f"{p}: cannot write here ({exc.strerror or exc})") from None
    os.close(fd)
    tmp = Path(name)
    try:
        write(tmp)
        # mkstemp makes the file 0600; a written file gets the usual 0666 less the umask
        os.chmod(tmp, 0o666 & ~_UMASK)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, p)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(exc, OSError):
            raise InputError(f"{p}: cannot write ({exc.strerror or exc})") from None
        raise
    _fsync_dir(p.parent)
    return p


def _read_umask() -> int:
    # os.umask can only be read by setting it: once, at import, not per write (threads)
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_UMASK = _read_umask()


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory descriptors
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover - some file systems refuse it
        pass
    finally:
        os.close(fd)
