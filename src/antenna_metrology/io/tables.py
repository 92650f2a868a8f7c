"""Validating readers and atomic writers for the long-format data tables.

A table is read whole into a :class:`Table` of numpy columns, in file order.
Every problem raises :class:`~antenna_metrology.errors.DataFormatError` naming
the file, the line (CSV, 1-based, the header is line 1) or the row (1-based data
row), the column and what was expected; nothing is dropped, filled in or
reordered. The formats themselves are in :mod:`antenna_metrology.io.formats`
and ``docs/formats.md``.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
import tempfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ..errors import DataFormatError

__all__ = ["Column", "Table", "TableSchema", "read_table", "write_table"]

Kind = Literal["int", "float", "str"]
_NAN_TEXT = {"", "nan", "NaN", "NAN"}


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
            if not re.fullmatch(r"[+-]?\d+", t):
                what = "an empty cell" if t == "" else _short(v)
                raise where.fail(i, col.name, f"expected an integer, got {what}")
            n = int(t)
            if not -(2**63) <= n < 2**63:
                raise where.fail(i, col.name, f"integer {t} does not fit in 64 bits")
            out[i] = n
        return out
    out = np.empty(len(values), dtype=np.float64)
    for i, v in enumerate(values):
        t = v.strip()
        if t in _NAN_TEXT:
            out[i] = math.nan
            continue
        try:
            out[i] = float(t)
        except ValueError:
            raise where.fail(i, col.name, f"expected a number, got {_short(v)}") from None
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
                empty = np.array([s.strip() == "" for s in a], dtype=bool)
                if empty.any():
                    i = int(np.argmax(empty))
                    raise where.fail(i, name, "expected a value, got an empty cell")
            if col.choices is not None:
                bad = np.array([s not in col.choices for s in a], dtype=bool)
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
        seen: dict[tuple[Any, ...], int] = {}
        keycols = [cols[k] for k in schema.key]
        skip = cols.get(schema.key_requires_nonempty) if schema.key_requires_nonempty else None
        for i in range(len(keycols[0])):
            if skip is not None and str(skip[i]).strip() == "":
                continue
            k = tuple(c[i].item() if isinstance(c[i], np.generic) else c[i] for c in keycols)
            if k in seen:
                desc = ", ".join(f"{n}={v!r}" for n, v in zip(schema.key, k, strict=True))
                raise where.fail(
                    i, None, f"duplicate key ({desc}); first seen at {where.row(seen[k])}"
                )
            seen[k] = i
    for check in schema.checks:
        res = check(cols)
        if res is not None:
            mask, name, msg = res
            if mask.any():
                raise where.fail(int(np.argmax(mask)), name, msg)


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
        text = p.read_bytes().decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise DataFormatError(f"{p}: not UTF-8 text (byte {exc.start})") from None
    except OSError as exc:
        raise DataFormatError(f"{p}: cannot read ({exc.strerror})") from None
    return read_csv_text(text, schema, str(p))


def read_csv_text(text: str, schema: TableSchema, source: str = "<text>") -> Table:
    """Validate CSV text (the body of :func:`read_table` for CSV files)."""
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


def _pyarrow():
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:  # pragma: no cover - depends on the environment
        raise DataFormatError(
            "Parquet needs pyarrow: pip install 'antenna-metrology[parquet]'"
        ) from None
    return pa, pq


def _read_parquet(p: Path, schema: TableSchema) -> Table:
    pa, pq = _pyarrow()
    try:
        t = pq.read_table(p)
    except (pa.ArrowException, OSError) as exc:
        raise DataFormatError(f"{p}: not a readable Parquet file ({exc})") from None
    header = list(t.column_names)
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
            cols[name] = arr.to_numpy().astype(np.int64)
        elif col.kind == "float":
            if not (pa.types.is_floating(typ) or pa.types.is_integer(typ)):
                raise where.fail(None, name, f"expected a numeric column, got type {typ}")
            a = arr.to_numpy(zero_copy_only=False).astype(np.float64)
            a[nulls] = np.nan
            cols[name] = a
        else:
            if not (pa.types.is_string(typ) or pa.types.is_large_string(typ)):
                raise where.fail(None, name, f"expected a string column, got type {typ}")
            vals = arr.to_pylist()
            cols[name] = np.array(["" if v is None else v for v in vals], dtype=object)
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

    The file appears complete or not at all (written to a temporary file in the
    same folder, then renamed). CSV or Parquet by suffix.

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
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
        if _is_parquet(p):
            os.close(fd)
            pa, pq = _pyarrow()
            arrays = {}
            for n in order:
                kind = schema.column(n).kind  # type: ignore[union-attr]
                a = cols[n]
                arrays[n] = pa.array(list(a), type=pa.string()) if kind == "str" else pa.array(a)
            pq.write_table(pa.table(arrays), tmp)
        else:
            with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
                w = csv.writer(fh, lineterminator="\n")
                w.writerow(order)
                kinds = [schema.column(n).kind for n in order]  # type: ignore[union-attr]
                for i in range(len(cols[order[0]]) if order else 0):
                    w.writerow(
                        [_format_cell(cols[n][i], k) for n, k in zip(order, kinds, strict=True)]
                    )
        os.replace(tmp, p)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return p
