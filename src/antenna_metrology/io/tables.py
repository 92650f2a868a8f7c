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
import logging
import math
import os
import re
import tempfile
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from glob import escape as glob_escape
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ..errors import MAX_MAGNITUDE, DataFormatError, InputError

__all__ = [
    "Column",
    "Table",
    "TableSchema",
    "TableWriter",
    "atomic_write",
    "iter_table",
    "read_table",
    "write_table",
]

log = logging.getLogger(__name__)

Kind = Literal["int", "float", "str"]
_NAN_TEXT = {"", "nan", "NaN", "NAN"}
# ASCII only: Python's int() and float() also take "1_000" and other scripts' digits.
#: The project's grammar of a number written as text (files, command line, HTTP queries):
#: plain ASCII decimal or scientific notation; an integer is digits only.
PLAIN_NUMBER_RE = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
PLAIN_INTEGER_RE = re.compile(r"[+-]?[0-9]+")
_INT_RE = PLAIN_INTEGER_RE
_FLOAT_RE = re.compile(
    r"[+-]?(?:(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|inf|infinity|nan)",
    re.IGNORECASE,
)
_INT64_DIGITS = 19  # 2**63 - 1 has 19 digits: longer text cannot fit, whatever its value
# a non-zero digit before any exponent: the text is not a zero ("1e-400" reads as 0.0)
NONZERO_MANTISSA_RE = re.compile(r"^[^eE]*[1-9]")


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
    minimum_exclusive : bool
        The minimum itself is refused (a wavelength is > 0).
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
    minimum_exclusive: bool = False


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
                    template.minimum_exclusive,
                )
        return None

    def expected(self) -> str:
        """Human description of the columns, for messages."""
        parts = [c.name + ("" if c.required else " (optional)") for c in self.columns]
        parts += [f"/{p}/ (optional)" for p, _ in self.extra]
        return ", ".join(parts)


@dataclass
class Table:
    """A validated table: columns in file order, plus where it came from.

    Attributes
    ----------
    schema : TableSchema
    columns : dict of str -> ndarray, shape (n,)
    source : str
        File name, named in error messages.
    first_row : int
        0-based index of the first row in its file: 0 for :func:`read_table`, the
        chunk's offset for :func:`iter_table`.
    """

    schema: TableSchema
    columns: dict[str, np.ndarray]
    source: str = "<memory>"
    #: 0-based index of the first row in its file (a chunk of :func:`iter_table`)
    first_row: int = 0

    def __len__(self) -> int:
        return len(next(iter(self.columns.values()))) if self.columns else 0

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def __contains__(self, name: object) -> bool:
        return name in self.columns


# --------------------------------------------------------------------------- helpers


class _Where:
    """Turns a 0-based data-row index into the text of a location."""

    def __init__(self, source: str, lines: Any = None, row0: int = 0):
        self.source = source
        self.lines = lines  # file line of each data row (CSV), None for Parquet
        self.row0 = row0  # rows of the file before this chunk

    def row(self, i: int) -> str:
        if self.lines is not None:
            return f"line {int(self.lines[i])} (row {self.row0 + i + 1})"
        return f"row {self.row0 + i + 1}"

    def fail(self, i: int | None, col: str | None, msg: str) -> DataFormatError:
        loc = []
        if i is not None:
            loc.append(self.row(i))
        if col is not None:
            loc.append(f"column {col!r}")
        prefix = f"{self.source}: {', '.join(loc)}" if loc else self.source
        return DataFormatError(f"{prefix}: {msg}")


def _arrow_message(exc: BaseException, limit: int = 200) -> str:
    """pyarrow's message, first line, whole up to ``limit`` characters (cut at a word,
    and said to be cut), so an error never ends mid-word."""
    text = (str(exc).strip().splitlines() or [type(exc).__name__])[0].strip()
    if len(text) <= limit:
        return text
    return text[:limit].rsplit(" ", 1)[0] + " [...]"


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
        x = float(t)
        if math.isinf(x) and "n" not in t.lower():  # "1e400", not "inf" / "infinity"
            raise where.fail(i, col.name, f"number {_short(t)} is out of range (beyond +-1.8e308)")
        if x == 0.0 and NONZERO_MANTISSA_RE.match(t):  # "1e-400": not silently made 0
            raise where.fail(
                i, col.name, f"number {_short(t)} is out of range (it underflows to 0 below 5e-324)"
            )
        out[i] = x
    return out


def _validate(
    schema: TableSchema,
    cols: dict[str, np.ndarray],
    where: _Where,
    present: list[str],
    encoded: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None,
) -> None:
    """Value rules of each column, then the key, then the cross-column checks.

    ``encoded``: str columns already known as distinct values and indices
    (:func:`_str_encode`'s form, from the Parquet reader).
    """
    known: dict[str, tuple[np.ndarray, np.ndarray]] = dict(encoded or {})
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
            with np.errstate(invalid="ignore"):
                huge = np.abs(a) > MAX_MAGNITUDE
            if col.finite and huge.any():
                # as in the configuration: nothing this field measures is near it, and a
                # square of it overflows (review 5: compare printed overflow warnings)
                i = int(np.argmax(huge))
                raise where.fail(
                    i, name, f"number {a[i]:g} is out of range (at most {MAX_MAGNITUDE:g})"
                )
        if col.kind == "str" and (not col.nullable or col.choices is not None):
            enc = known.get(name)
            if enc is None:
                enc = _str_encode(a)
                if enc is not None:
                    known[name] = enc  # the key's codes below, without encoding again
            if not col.nullable:
                empty = _blank(a) if enc is None else _blank(enc[0])[enc[1]]
                if empty.any():
                    i = int(np.argmax(empty))
                    raise where.fail(i, name, "expected a value, got an empty cell")
            if col.choices is not None:
                choices = np.array(col.choices, dtype=object)
                if enc is None:
                    bad = ~np.isin(a, choices)
                else:
                    bad = ~np.isin(enc[0], choices)[enc[1]]
                if bad.any():
                    i = int(np.argmax(bad))
                    raise where.fail(
                        i, name, f"expected one of {list(col.choices)}, got {_short(a[i])}"
                    )
        if col.minimum is not None and col.kind in ("int", "float"):
            with np.errstate(invalid="ignore"):
                low = a <= col.minimum if col.minimum_exclusive else a < col.minimum
            if low.any():
                i = int(np.argmax(low))
                op = ">" if col.minimum_exclusive else ">="
                raise where.fail(i, name, f"expected a value {op} {col.minimum:g}, got {a[i]}")
    if schema.key:
        dup = _first_duplicate(schema, cols, known)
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


def _all_str(a: np.ndarray) -> bool:
    """Is every cell of this object array a ``str`` (exactly, no subclass)?"""
    return set(map(type, a.tolist())) <= {str}


def _str_encode(a: np.ndarray, known_str: bool = False) -> tuple[np.ndarray, np.ndarray] | None:
    """A str column as its distinct values (object array) and each cell's index
    into them, when every cell is a ``str`` (else None): the per-value checks
    (:func:`_blank`, the choices) then run on the few distinct values, the same
    verdicts cell by cell (a status column: 10-20x faster)."""
    if a.dtype != object or len(a) == 0 or not (known_str or _all_str(a)):
        return None
    pa, pc = _arrow_compute()
    try:
        enc = pc.dictionary_encode(pa.array(a, type=pa.string()))
    except (pa.ArrowException, UnicodeError):  # e.g. a lone surrogate: cell by cell
        return None
    values = np.empty(len(enc.dictionary), dtype=object)
    values[:] = enc.dictionary.to_pylist()
    return values, enc.indices.to_numpy(zero_copy_only=False).astype(np.intp)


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


def _first_duplicate(
    schema: TableSchema,
    cols: Mapping[str, np.ndarray],
    encoded: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None,
) -> tuple[int, int] | None:
    """The first row (file order) whose key was seen before, and where; None if unique.

    Rows with a NaN in a key column are never duplicates (NaN equals nothing),
    nor rows whose ``key_requires_nonempty`` cell is blank. ``encoded``: str key
    columns already as distinct values and indices (:func:`_str_encode`'s form):
    their codes come from the values (made unique again: a Parquet page's
    dictionary need not be), not from encoding every cell once more.
    """
    n = len(cols[schema.key[0]])
    if n < 2:
        return None
    keep = np.ones(n, dtype=bool)
    if schema.key_requires_nonempty:
        keep &= ~_blank(cols[schema.key_requires_nonempty])
    code = np.zeros(n, dtype=np.int64)
    radix = 1
    for j, k in enumerate(schema.key):
        a = cols[k]
        nan = None
        if a.dtype.kind == "f":
            nan = np.isnan(a)
            keep &= ~nan
            a = np.where(nan, 0.0, a) + 0.0  # -0.0 and 0.0 are one key, as in Python
        enc = encoded.get(k) if encoded else None
        if enc is not None and a.dtype == object:
            uniq, inv = np.unique(enc[0], return_inverse=True)  # Python str order
            c, m = inv.reshape(-1).astype(np.int64)[enc[1]], len(uniq)
        elif j == 0 and nan is not None and not nan.any() and bool((a[1:] >= a[:-1]).all()):
            # a file in time order (the usual case): equal first keys are adjacent, so the
            # runs number them without sorting (np.unique sorted every chunk again)
            c = np.concatenate([[0], np.cumsum(a[1:] != a[:-1])]).astype(np.int64)
            m = int(c[-1]) + 1
        else:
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


#: the suffixes a table file is written with: CSV or Parquet, by suffix
TABLE_SUFFIXES = (".csv", ".parquet", ".pq")


def _check_suffix(path: Path) -> None:
    """A table is written as CSV or Parquet by its suffix; any other suffix is refused
    (``out.txt`` used to be written as CSV without a word)."""
    if path.suffix.lower() not in TABLE_SUFFIXES:
        raise InputError(
            f"{path}: a table file name must end in {', '.join(TABLE_SUFFIXES)} "
            f"(CSV or Parquet), got {path.suffix or 'no suffix'!r}"
        )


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
    _warn_unterminated(p, raw.count(b"\n"), raw.endswith(b"\n") or not raw)
    fast = _read_csv_arrow(raw, schema, str(p))
    if fast is not None:
        return fast
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise DataFormatError(f"{p}: not UTF-8 text (byte {exc.start})") from None
    return read_csv_text(text, schema, str(p))


def _warn_unterminated(p: Path, newlines: int, terminated: bool) -> None:
    """A warning when the last line has no line end and rows come before it.

    Every writer ends its lines; a file cut while being written (a copy of a log
    still open, a full disk) ends mid-line, and its last row's last cell may be a
    prefix of the number that was being written (``62`` of ``6235``). A one-row
    file typed by hand often has no final line end: no warning then.
    """
    if not terminated and newlines >= 2:
        log.warning(
            "%s: the last line (line %d) has no line end: if the file was cut while being "
            "written its last row may be truncated; check that row, or remove it",
            p,
            newlines + 1,
        )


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
    return next(_csv_row_tables(reader, header, schema, source, chunk_rows=None))[0]


def _csv_row_tables(
    reader: Any,
    header: list[str],
    schema: TableSchema,
    source: str,
    *,
    chunk_rows: int | None,
    line0: int = 0,
    row0: int = 0,
) -> Iterator[tuple[Table, np.ndarray]]:
    """Rows of a ``csv.reader`` (after the header) -> validated Tables of at most
    ``chunk_rows`` rows (None: one Table of everything, also when empty), each with
    the file line of each of its rows.

    ``line0`` is added to the reader's line numbers (a reader started mid-file)
    and ``row0`` to the row numbers.
    """
    while True:
        values: list[list[str]] = [[] for _ in header]
        lines: list[int] = []
        try:
            for fields in reader:
                if not fields or (len(fields) == 1 and fields[0].strip() == ""):
                    continue  # a blank line holds no row (a trailing newline, say)
                if len(fields) != len(header):
                    raise DataFormatError(
                        f"{source}: line {reader.line_num + line0}: {len(fields)} fields, "
                        f"expected {len(header)} (the header has {len(header)})"
                    )
                lines.append(reader.line_num + line0)
                for v, f in zip(values, fields, strict=True):
                    v.append(f)
                if chunk_rows is not None and len(lines) >= chunk_rows:
                    break
        except csv.Error as exc:
            raise DataFormatError(f"{source}: line {reader.line_num + line0}: {exc}") from None
        except UnicodeDecodeError as exc:
            raise DataFormatError(f"{source}: not UTF-8 text ({exc.reason})") from None
        if chunk_rows is not None and not lines and row0 > 0:
            return  # the end, after at least one chunk
        where = _Where(source, lines, row0)
        cols: dict[str, np.ndarray] = {}
        for name, vals in zip(header, values, strict=True):
            col = schema.column(name)
            assert col is not None
            cols[name] = _convert_text(vals, col, where)
        _validate(schema, cols, where, header)
        order = _order(schema, header)
        yield Table(schema, {k: cols[k] for k in order}, source, row0), np.array(lines, np.int64)
        row0 += len(lines)
        if chunk_rows is None or len(lines) < chunk_rows:
            return


_BLOCK_BYTES = 1 << 24  # Arrow parses in blocks: memory is one block of text plus the arrays
_ARROW_INT = r"^[+-]?[0-9]+$"
_ARROW_FLOAT = r"^[+-]?(?:(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|inf|infinity|nan)$"


#: bytes of the plain cells that skip the regular expressions (no sign "+", no
#: exponent, no letters, no space): digits and "-" (int), and "." (float)
_PLAIN_INT = np.zeros(256, dtype=bool)
_PLAIN_INT[list(b"0123456789-")] = True
_PLAIN_FLOAT = _PLAIN_INT.copy()
_PLAIN_FLOAT[ord(".")] = True


def _plain_cells(arr: Any, allowed: np.ndarray, max_len: int) -> bool:
    """Whether every cell of a string array is 1..``max_len`` bytes, all ``allowed``.

    On such cells Arrow's strict parsers and the reference grammar agree (a cell
    Arrow takes is ``-?digits``, or with one ``.``; the ones it refuses go to the
    full check): the regular expressions, the costliest part of a large CSV, are
    skipped. Any null, other offsets type or other byte: False (the full check)."""
    import pyarrow as pa

    if not isinstance(arr, pa.Array) or arr.null_count or len(arr) == 0:
        return False
    if arr.type == pa.string():
        off_t = np.int32
    elif arr.type == pa.large_string():
        off_t = np.int64
    else:
        return False
    bufs = arr.buffers()
    if len(bufs) < 3 or bufs[1] is None or bufs[2] is None:
        return False
    off = np.frombuffer(bufs[1], dtype=off_t)[arr.offset : arr.offset + len(arr) + 1]
    lens = np.diff(off)
    if lens.min() < 1 or lens.max() > max_len:
        return False
    data = np.frombuffer(bufs[2], dtype=np.uint8)[off[0] : off[-1]]
    return bool(allowed[data].all())


def _convert_arrow(arr: Any, kind: Kind) -> np.ndarray | None:
    """One column of one block, text -> numpy, or None where the reference reader must look."""
    pa, pc = _arrow_compute()
    if kind == "str":
        return arr.to_numpy(zero_copy_only=False).astype(object, copy=False)
    if kind == "int" and _plain_cells(arr, _PLAIN_INT, 20):
        try:
            v = pc.cast(arr, pa.int64())
        except pa.ArrowInvalid:
            pass  # e.g. "1-2", beyond 64 bits: the full check below decides
        else:
            return v.to_numpy(zero_copy_only=False).astype(np.int64, copy=False)
    elif kind == "float" and _plain_cells(arr, _PLAIN_FLOAT, 1 << 30):
        try:
            v = pc.cast(arr, pa.float64())
        except pa.ArrowInvalid:
            pass
        else:
            out = v.to_numpy(zero_copy_only=False).astype(np.float64, copy=False)
            # plain digits that overflow ("9" * 400) or underflow: the reference reader names them
            return None if np.isinf(out).any() or _underflows(arr, out) else out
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
    out = v.to_numpy(zero_copy_only=False).astype(np.float64, copy=False)
    inf = np.isinf(out)
    if inf.any():  # "inf" as written, or an overflow ("1e400") the reference reader names
        named = pc.match_substring_regex(s, r"^[+-]?inf(inity)?$", ignore_case=True)
        if (inf & ~named.to_numpy(zero_copy_only=False)).any():
            return None
    return None if _underflows(s, out) else out


def _underflows(text: Any, values: np.ndarray) -> bool:
    """Whether a cell reads as 0.0 though its text is not a zero (``1e-400``)."""
    zero = values == 0.0
    if not zero.any():
        return False
    pa, pc = _arrow_compute()
    cells = pc.filter(text, pa.array(zero))
    return bool(pc.any(pc.match_substring_regex(cells, NONZERO_MANTISSA_RE.pattern)).as_py())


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
        # the header first: a repeated column name is named as such, not as Arrow's error
        _header(schema, [str(n) for n in pq.read_schema(p).names], str(p))
        t = pq.read_table(p)
        header = [str(n) for n in t.column_names]
    except UnicodeDecodeError:
        raise DataFormatError(
            f"{p}: not a readable Parquet file (column names or metadata are not UTF-8 text)"
        ) from None
    except (pa.ArrowException, OSError, ValueError) as exc:
        if isinstance(exc, DataFormatError):
            raise
        raise DataFormatError(f"{p}: not a readable Parquet file: {_arrow_message(exc)}") from None
    _header(schema, header, str(p))
    where = _Where(str(p), None)
    enc: dict = {}
    cols = _parquet_columns(t, header, schema, where, enc)
    _validate(schema, cols, where, header, enc)
    order = _order(schema, header)
    return Table(schema, {k: cols[k] for k in order}, str(p))


def _parquet_columns(
    t: Any,
    header: list[str],
    schema: TableSchema,
    where: _Where,
    encoded: dict[str, tuple[np.ndarray, np.ndarray]] | None = None,
    as_dict: frozenset[str] = frozenset(),
) -> dict:
    """Columns of an Arrow table or record batch -> numpy, checking each column's type.

    A str column is built from its dictionary encoding (its distinct values once
    as Python strings, then taken by index: equal cells, far fewer objects made);
    ``encoded`` receives those encodings for :func:`_validate`. ``as_dict``: str
    columns whose string cells the reader was asked to return as Arrow's
    dictionary (``read_dictionary``): taken as they are, no decoding and re-encoding.
    """
    pa, pc = _arrow_compute()
    cols: dict[str, np.ndarray] = {}
    for name in header:
        col = schema.column(name)
        assert col is not None
        arr = t.column(name)
        typ = arr.type
        nulls = (
            np.zeros(len(arr), dtype=bool)
            if arr.null_count == 0
            else arr.is_null().to_numpy(zero_copy_only=False)
        )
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
            if pa.types.is_integer(typ) and typ.bit_width > 32:
                # an int64 / uint64 cell beyond 2**53 would silently become another number
                ints = np.asarray(pc.fill_null(arr, 0).to_numpy(zero_copy_only=False))
                big = ints > 2**53
                if ints.dtype.kind == "i":
                    big |= ints < -(2**53)
                if big.any():
                    i = int(np.argmax(big))
                    raise where.fail(
                        i,
                        name,
                        f"integer {arr[i].as_py()} of a {typ} column is not exactly a float "
                        "(beyond 2**53); store the column as floating point",
                    )
            cols[name] = a
        else:
            if pa.types.is_dictionary(typ):
                got = _dictionary_cells(arr) if name in as_dict else None
                if got is not None:
                    cols[name] = got[0][got[1]]
                    if encoded is not None:
                        encoded[name] = got
                    continue
                # decoded, then checked as a plain column: also a column stored
                # dictionary-encoded (pandas' categorical), a standard Parquet encoding
                arr, typ = arr.cast(typ.value_type), typ.value_type
            if not (pa.types.is_string(typ) or pa.types.is_large_string(typ)):
                raise where.fail(None, name, f"expected a string column, got type {typ}")
            if arr.null_count:
                arr = arr.fill_null("")
            try:
                arr.validate(full=True)  # a damaged file can hold bytes that are not UTF-8
            except pa.ArrowInvalid:
                i = _first_non_utf8(arr.cast(pa.binary()).to_pylist())
                raise where.fail(i, name, "expected UTF-8 text, got invalid bytes") from None
            if isinstance(arr, pa.ChunkedArray):
                arr = arr.combine_chunks()
            enc = pc.dictionary_encode(arr)
            values = np.empty(len(enc.dictionary), dtype=object)
            values[:] = enc.dictionary.to_pylist()
            idx = enc.indices.to_numpy(zero_copy_only=False).astype(np.intp)
            cols[name] = values[idx]
            if encoded is not None:
                encoded[name] = (values, idx)
    return cols


def _dictionary_cells(arr: Any) -> tuple[np.ndarray, np.ndarray] | None:
    """A dictionary-encoded string column -> (distinct values, indices), or None
    (nulls, chunks, text that is not UTF-8: the caller decodes and checks as usual)."""
    pa, _ = _arrow_compute()
    if isinstance(arr, pa.ChunkedArray) or arr.null_count:
        return None
    try:
        arr.dictionary.validate(full=True)
    except pa.ArrowInvalid:
        return None
    values = np.empty(len(arr.dictionary), dtype=object)
    values[:] = arr.dictionary.to_pylist()
    return values, arr.indices.to_numpy(zero_copy_only=False).astype(np.intp)


# --------------------------------------------------------------------------- chunked reading


def iter_table(
    path: str | Path,
    schema: TableSchema,
    *,
    chunk_rows: int = 65536,
    block_bytes: int = _BLOCK_BYTES,
) -> Iterator[Table]:
    """Read and validate a CSV or Parquet file in chunks: memory is one chunk.

    The same rules as :func:`read_table`, with the same messages (the line and
    row numbers are the file's, not the chunk's). Concatenating the chunks gives
    :func:`read_table`'s table exactly (``tests/io/test_tables_chunked.py``).

    Duplicate keys are found across chunks too. To do that in bounded memory,
    a schema with a key needs its rows in non-decreasing order of the key's
    first column (``frame``, ``t_s``: a stream's natural order); a decrease is
    an error naming the row (sort the file, or read it whole with
    :func:`read_table`, which takes any order). Rows with NaN there take no part
    in the order (they are never duplicates either).

    Parameters
    ----------
    path : str or Path
        ``.csv`` or ``.parquet`` / ``.pq``, as :func:`read_table`.
    schema : TableSchema
    chunk_rows : int
        Most rows per chunk (>= 1). A chunk can be shorter than that before the end.
    block_bytes : int
        CSV text parsed at once (memory bound of the CSV parser); a line is never split.

    Yields
    ------
    Table
        In file order, ``first_row`` giving each chunk's offset; always at least
        one (an empty Table, with the file's columns, for a file without rows).

    Raises
    ------
    DataFormatError
        Naming file, line/row and column of the first problem, when the reader
        reaches it: the chunks before it have been yielded.
    """
    if int(chunk_rows) < 1 or int(block_bytes) < 1:
        raise InputError(
            f"chunk_rows and block_bytes must be >= 1, got {chunk_rows}, {block_bytes}"
        )
    p = Path(path)
    if not p.exists():
        raise DataFormatError(f"{p}: no such file")
    keys = _KeyStream(schema, str(p))
    chunks = (
        _iter_parquet(p, schema, int(chunk_rows))
        if _is_parquet(p)
        else _iter_csv(p, schema, int(chunk_rows), int(block_bytes))
    )
    for table, lines in chunks:
        keys.check(table, lines)
        yield table


def _iter_parquet(p: Path, schema: TableSchema, chunk_rows: int) -> Iterator[tuple[Table, Any]]:
    pa, _ = _arrow_compute()
    import pyarrow.parquet as pq

    def unreadable(exc: Exception) -> DataFormatError:
        return DataFormatError(f"{p}: not a readable Parquet file: {_arrow_message(exc)}")

    try:
        # no pre-buffering: Arrow would read a whole row group's columns ahead (1.3 GB
        # for a 24 h encoder log written as one row group; 131 MB without, and faster)
        pf = pq.ParquetFile(p, pre_buffer=False)
        header = [str(n) for n in pf.schema_arrow.names]
    except (pa.ArrowException, OSError, UnicodeDecodeError, ValueError) as exc:
        raise unreadable(exc) from None
    _header(schema, header, str(p))
    # str columns stored as strings come as Arrow dictionaries (the pages' own
    # encoding; a status column: a handful of values), not as a string per cell
    as_dict = frozenset(
        n
        for n in header
        if schema.column(n).kind == "str"  # type: ignore[union-attr]
        and pa.types.is_string(pf.schema_arrow.field(n).type)
    )
    # (Arrow then ends a batch at each row group: only for row groups of a chunk or more)
    md = pf.metadata
    groups = [md.row_group(i).num_rows for i in range(md.num_row_groups - 1)]
    if as_dict and min(groups, default=chunk_rows) >= chunk_rows:
        try:
            pf = pq.ParquetFile(p, pre_buffer=False, read_dictionary=sorted(as_dict))
        except (pa.ArrowException, OSError, UnicodeDecodeError, ValueError) as exc:
            raise unreadable(exc) from None
    order = _order(schema, header)
    row0 = 0
    batches = pf.iter_batches(batch_size=chunk_rows, columns=header)
    while True:
        try:
            batch = next(batches, None)
        except (pa.ArrowException, OSError, UnicodeDecodeError, ValueError) as exc:
            raise unreadable(exc) from None
        if batch is None:
            if row0 == 0:  # no rows: one empty table with the file's columns and types
                t = pf.schema_arrow.empty_table()
                where = _Where(str(p), None)
                cols = _parquet_columns(t, header, schema, where, None, as_dict)
                yield Table(schema, {k: cols[k] for k in order}, str(p)), None
            return
        if batch.num_rows == 0:
            continue
        where = _Where(str(p), None, row0)
        enc: dict = {}
        cols = _parquet_columns(batch, header, schema, where, enc, as_dict)
        _validate(schema, cols, where, header, enc)
        yield Table(schema, {k: cols[k] for k in order}, str(p), row0), None
        row0 += batch.num_rows


def _iter_csv(
    p: Path, schema: TableSchema, chunk_rows: int, block_bytes: int
) -> Iterator[tuple[Table, Any]]:
    """Blocks of whole lines through the fast path; the reference reader from the first
    block the fast path does not take (quotes, lone CRs) to the end of the file."""
    source = str(p)
    try:
        fh = open(p, "rb")
    except OSError as exc:
        raise DataFormatError(f"{p}: cannot read ({exc.strerror})") from None
    with fh:
        first = fh.readline()
        bom = 3 if first.startswith(b"\xef\xbb\xbf") else 0
        line = first[bom:]
        plain = (
            line.strip()
            and b'"' not in line
            and b"\r" not in line.rstrip(b"\r\n")
            and line.endswith(b"\n")  # a header without rows, or a file without a newline
        )
        try:
            header_text = line.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise DataFormatError(f"{p}: not UTF-8 text (byte {bom + exc.start})") from None
        if not plain:
            fh.seek(0)
            yield from _reference_from(fh, schema, source, chunk_rows, header=None)
            return
        header = [h.strip() for h in header_text.rstrip("\r\n").split(",")]
        _header(schema, header, source)
        order = _order(schema, header)
        line_no, row0 = 2, 0  # the next line's number; rows read so far
        while True:
            start = fh.tell()
            try:
                block = fh.read(block_bytes)
                if block and not block.endswith(b"\n"):
                    block += fh.readline()  # never split a line
            except OSError as exc:
                raise DataFormatError(f"{p}: cannot read ({exc.strerror})") from None
            if not block:
                break
            if not block.endswith(b"\n") and fh.peek(1) == b"":
                _warn_unterminated(p, line_no + block.count(b"\n") - 1, False)
            if b'"' in block or b"\r" in block.replace(b"\r\n", b""):
                fh.seek(start)
                yield from _reference_from(
                    fh, schema, source, chunk_rows, header=header, line0=line_no - 1, row0=row0
                )
                return
            n_lines = block.count(b"\n") + (0 if block.endswith(b"\n") else 1)
            blank = block.startswith((b"\n", b"\r\n")) or b"\n\n" in block or b"\n\r\n" in block
            fast = None if blank else _read_csv_arrow(line + block, schema, source)
            if fast is not None and len(fast) == n_lines:
                table = Table(schema, fast.columns, source, row0)
                lines = np.arange(line_no, line_no + n_lines, dtype=np.int64)
            else:
                # the reference reader names the exact line of whatever is wrong
                try:
                    text = block.decode("utf-8")
                except UnicodeDecodeError as exc:
                    raise DataFormatError(
                        f"{p}: not UTF-8 text (byte {start + exc.start})"
                    ) from None
                reader = csv.reader(io.StringIO(text, newline=""))
                table, lines = next(
                    _csv_row_tables(
                        reader,
                        header,
                        schema,
                        source,
                        chunk_rows=None,
                        line0=line_no - 1,
                        row0=row0,
                    )
                )
            yield from _split(table, lines, chunk_rows, order)
            row0 += len(table)
            line_no += n_lines
        if row0 == 0:
            empty = {"int": np.int64, "float": np.float64, "str": object}
            cols = {h: np.empty(0, dtype=empty[schema.column(h).kind]) for h in order}  # type: ignore[union-attr]
            yield Table(schema, cols, source), np.empty(0, dtype=np.int64)


def _reference_from(
    fh: Any,
    schema: TableSchema,
    source: str,
    chunk_rows: int,
    *,
    header: list[str] | None,
    line0: int = 0,
    row0: int = 0,
) -> Iterator[tuple[Table, Any]]:
    """The line-by-line reader from the file's current position to its end."""
    text = io.TextIOWrapper(fh, encoding="utf-8-sig" if header is None else "utf-8", newline="")
    try:
        reader = csv.reader(text)
        if header is None:
            try:
                first = next(reader)
            except StopIteration:
                raise DataFormatError(
                    f"{source}: empty file; expected a header line with columns: "
                    f"{schema.expected()}"
                ) from None
            except csv.Error as exc:
                raise DataFormatError(f"{source}: line 1: {exc}") from None
            except UnicodeDecodeError as exc:
                raise DataFormatError(f"{source}: not UTF-8 text ({exc.reason})") from None
            header = [h.strip() for h in first]
            _header(schema, header, source)
        yield from _csv_row_tables(
            reader, header, schema, source, chunk_rows=chunk_rows, line0=line0, row0=row0
        )
    finally:
        text.detach()  # the caller closes the file


def _split(
    table: Table, lines: np.ndarray, chunk_rows: int, order: list[str]
) -> Iterator[tuple[Table, np.ndarray]]:
    n = len(table)
    if n == 0:
        return
    for a in range(0, n, chunk_rows):
        b = min(a + chunk_rows, n)
        cols = {k: table.columns[k][a:b] for k in order}
        yield Table(table.schema, cols, table.source, table.first_row + a), lines[a:b]


class _KeyStream:
    """Order and uniqueness of the key across chunks, keeping only the last key group."""

    def __init__(self, schema: TableSchema, source: str):
        self.schema = schema
        self.source = source
        self.names = list(schema.key) + (
            [schema.key_requires_nonempty]
            if schema.key_requires_nonempty and schema.key_requires_nonempty not in schema.key
            else []
        )
        self.last: Any = None  # the largest first-key value so far
        self.tail: dict[str, np.ndarray] | None = None  # key rows of that value
        self.tail_rows = np.empty(0, dtype=np.int64)
        self.tail_lines: np.ndarray | None = None

    def _loc(self, row: int, line: Any) -> str:
        return f"line {int(line)} (row {row + 1})" if line is not None else f"row {row + 1}"

    def check(self, table: Table, lines: Any) -> None:
        if not self.schema.key or len(table) == 0:
            return
        k0 = self.schema.key[0]
        a = table.columns[k0]
        use = ~np.isnan(a) if a.dtype.kind == "f" else np.ones(len(a), dtype=bool)
        idx = np.flatnonzero(use)
        if idx.size == 0:
            return
        v = a[idx]
        if self.last is None:
            down = np.flatnonzero(v[1:] < v[:-1]) + 1
        else:
            down = np.flatnonzero(v < np.concatenate([[self.last], v[:-1]]))
        if down.size:
            j = int(idx[down[0]])
            before = self.last if self.last is not None and down[0] == 0 else v[down[0] - 1]
            where = _Where(self.source, lines, table.first_row)
            raise where.fail(
                j,
                k0,
                f"rows out of order ({_item(a[j])!r} after {_item(before)!r}): this command "
                f"reads the file in chunks and needs its rows in non-decreasing {k0!r} order; "
                f"sort the file by {k0!r}",
            )
        # a key can repeat across the boundary only within the group of the last value
        if self.tail is not None:
            head = np.flatnonzero(use & (a == self.last))
            if head.size:
                m = len(self.tail_rows)
                both = {
                    n: np.concatenate([self.tail[n], table.columns[n][head]]) for n in self.names
                }
                dup = _first_duplicate(self.schema, both)
                if dup is not None:
                    i, first = dup
                    row_i = table.first_row + int(head[i - m])
                    line_i = None if lines is None else lines[head[i - m]]
                    if first < m:
                        row_f = int(self.tail_rows[first])
                        line_f = None if self.tail_lines is None else self.tail_lines[first]
                    else:
                        row_f = table.first_row + int(head[first - m])
                        line_f = None if lines is None else lines[head[first - m]]
                    desc = ", ".join(f"{n}={_item(both[n][i])!r}" for n in self.schema.key)
                    raise DataFormatError(
                        f"{self.source}: {self._loc(row_i, line_i)}: duplicate key ({desc}); "
                        f"first seen at {self._loc(row_f, line_f)}"
                    )
        top = v[-1]
        group = np.flatnonzero(use & (a == top))
        rows = table.first_row + group
        glines = None if lines is None else np.asarray(lines)[group]
        gcols = {n: table.columns[n][group] for n in self.names}
        if self.tail is not None and top == self.last:  # the group goes on
            gcols = {n: np.concatenate([self.tail[n], gcols[n]]) for n in self.names}
            rows = np.concatenate([self.tail_rows, rows])
            if glines is not None and self.tail_lines is not None:
                glines = np.concatenate([self.tail_lines, glines])
            else:
                glines = None
        self.last, self.tail, self.tail_rows, self.tail_lines = top, gcols, rows, glines


# --------------------------------------------------------------------------- writing


def _format_cell(v: Any, kind: Kind) -> str:
    if kind == "float":
        f = float(v)
        return "nan" if math.isnan(f) else repr(f)  # shortest text that round-trips
    if kind == "int":
        return str(int(v))
    return str(v)


def _prepare(
    schema: TableSchema,
    columns: Mapping[str, Any],
    source: str,
    encoded: dict[str, tuple[np.ndarray, np.ndarray]] | None = None,
) -> tuple[list[str], list[Kind], dict[str, np.ndarray]]:
    """Columns to write -> validated numpy columns in output order, with their kinds.

    ``encoded`` receives the str columns' dictionary encodings (:func:`_str_encode`).
    """
    if encoded is None:
        encoded = {}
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
        elif a.dtype == object and _all_str(a):
            pass  # str(v) is v for a str: the same cells (not modified here: no copy)
        else:
            a = np.array(["" if v is None else str(v) for v in a], dtype=object)
        if col.kind == "str":
            enc = _str_encode(a, known_str=True)  # every cell a str, by now
            if enc is not None:
                encoded[n] = enc
        cols[n] = a
    _validate(schema, cols, _Where(source, None), names, encoded)
    order = _order(schema, names)
    kinds: list[Kind] = [schema.column(n).kind for n in order]  # type: ignore[union-attr]
    return order, kinds, cols


def _arrow_table(
    order: list[str],
    kinds: list[Kind],
    cols: Mapping[str, np.ndarray],
    encoded: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None,
) -> Any:
    """The Arrow table of prepared columns (a str column from its encoding, if known)."""
    pa, pc = _arrow_compute()
    arrays = {}
    for n, k in zip(order, kinds, strict=True):
        if k != "str":
            arrays[n] = pa.array(cols[n])
        elif encoded and n in encoded:
            values, idx = encoded[n]
            arrays[n] = pc.take(pa.array(values, type=pa.string()), pa.array(idx))
        else:
            arrays[n] = pa.array(cols[n], type=pa.string())
    return pa.table(arrays)


def _parquet_options(kinds: list[Kind], order: list[str]) -> dict:
    """Dictionary pages for the str columns only: on floats Arrow tries and gives up
    per page (2.6x slower writing of a wide strains chunk, and a larger file)."""
    return {"use_dictionary": [n for n, k in zip(order, kinds, strict=True) if k == "str"]}


def _csv_lines(order: list[str], kinds: list[Kind], cols: Mapping[str, np.ndarray]) -> str:
    """Rows as CSV text, each line ending in a newline.

    Numbers take Arrow's shortest text that reads back to the same float
    (``1``, ``0.00001``, ``1e-7``, ``nan``, ``-0``; tested bit for bit); text is
    quoted only where it holds a comma, a quote or a line break, as the csv module does.
    """
    n = len(cols[order[0]]) if order else 0
    if n == 0:
        return ""
    pa, pc = _arrow_compute()
    parts = []
    for name, kind in zip(order, kinds, strict=True):
        if kind == "str":
            arr = pa.array(list(cols[name]), type=pa.string())
            needs = pc.match_substring_regex(arr, r'[,"\r\n]')
            if pc.any(needs).as_py():
                quoted = pc.binary_join_element_wise(
                    '"', pc.replace_substring(arr, '"', '""'), '"', ""
                )
                arr = pc.if_else(needs, quoted, arr)
            parts.append(arr)
        else:
            parts.append(pc.cast(pa.array(cols[name]), pa.string()))
    if len(order) == 1 and kinds[0] == "str":
        # a row of one empty cell would be a blank line, which holds no row
        parts[0] = pc.if_else(pc.equal(parts[0], ""), '""', parts[0])
    rows = pc.binary_join_element_wise(*parts, ",")
    return "\n".join(rows.to_pylist()) + "\n"


def _csv_header(order: list[str]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(order)
    return buf.getvalue()


def write_table(path: str | Path, schema: TableSchema, columns: Mapping[str, Any]) -> Path:
    """Validate ``columns`` against ``schema`` and write them atomically.

    The file appears complete or not at all and survives power loss
    (:func:`atomic_write`). CSV or Parquet by suffix. For output too large to
    hold at once, write it chunk by chunk with :class:`TableWriter`.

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
    _check_suffix(p)
    enc: dict = {}
    order, kinds, cols = _prepare(schema, columns, f"{p} (writing)", enc)

    def write(tmp: Path) -> None:
        if _is_parquet(p):
            import pyarrow.parquet as pq

            pq.write_table(
                _arrow_table(order, kinds, cols, enc), tmp, **_parquet_options(kinds, order)
            )
        else:
            with open(tmp, "w", encoding="utf-8", newline="") as fh:
                fh.write(_csv_header(order))
                fh.write(_csv_lines(order, kinds, cols))

    return atomic_write(p, write)


class TableWriter:
    """Write a table chunk by chunk, atomically: memory is one chunk.

    Each :meth:`write` validates one chunk against the schema (value rules and
    the key within the chunk; the key across chunks is the caller's: the
    chunks of :func:`iter_table` have it checked on reading) and appends it: a
    Parquet row group, or CSV lines. The file appears, complete, only when the
    ``with`` block ends without an exception (fsync, rename, folder sync, as
    :func:`atomic_write`); on an exception, or a ``kill -9``, the target is
    untouched and the temporary is removed (by the next write to that target).

    Parameters
    ----------
    path : str or Path
        ``.csv`` or ``.parquet`` / ``.pq``; its folder is created if needed.
    schema : TableSchema
    columns : sequence of str, optional
        The columns, for a file written with no chunk at all (its header); by
        default the first chunk's. Every chunk must have the same columns.

    Examples
    --------
    >>> from antenna_metrology.io.formats import ELEVATIONS
    >>> import tempfile, os
    >>> out = os.path.join(tempfile.mkdtemp(), "el.csv")
    >>> with TableWriter(out, ELEVATIONS) as w:
    ...     w.write({"t_s": [0.0, 1.0], "elevation_deg": [10.0, 20.0]})
    ...     w.write({"t_s": [2.0], "elevation_deg": [30.0]})
    >>> len(read_table(out, ELEVATIONS))
    3
    """

    def __init__(self, path: str | Path, schema: TableSchema, columns: Any = None):
        self.path = Path(path)
        self.schema = schema
        self.rows = 0
        self._names: list[str] | None = list(columns) if columns is not None else None
        self._tmp: Path | None = None
        self._fh: Any = None
        self._pq: Any = None
        self._order: list[str] | None = None
        self._kinds: list[Kind] | None = None

    def __enter__(self) -> TableWriter:
        _check_suffix(self.path)
        self._tmp = _make_temp(self.path)
        return self

    def write(self, columns: Mapping[str, Any]) -> None:
        """Append one chunk (a mapping of column name -> 1-D array, same columns every time).

        Parameters
        ----------
        columns : mapping of str -> array_like, shape (n,)

        Raises
        ------
        DataFormatError
            A chunk that breaks the schema, or with other columns than the first.
        """
        if self._tmp is None:
            raise InputError(f"{self.path}: TableWriter.write outside its with block")
        source = f"{self.path} (writing, row {self.rows + 1} on)"
        if self._names is not None and list(columns) != self._names:
            raise DataFormatError(
                f"{source}: columns {list(columns)} differ from the first chunk's {self._names}"
            )
        enc: dict = {}
        order, kinds, cols = _prepare(self.schema, columns, source, enc)
        self._names = list(columns)
        self._order, self._kinds = order, kinds
        n = len(cols[order[0]]) if order else 0
        try:
            if _is_parquet(self.path):
                import pyarrow.parquet as pq

                table = _arrow_table(order, kinds, cols, enc)
                if self._pq is None:
                    self._pq = pq.ParquetWriter(
                        self._tmp, table.schema, **_parquet_options(kinds, order)
                    )
                self._pq.write_table(table)
            else:
                if self._fh is None:
                    self._fh = open(self._tmp, "w", encoding="utf-8", newline="")
                    self._fh.write(_csv_header(order))
                self._fh.write(_csv_lines(order, kinds, cols))
        except OSError as exc:
            raise InputError(f"{self.path}: cannot write ({exc.strerror or exc})") from None
        self.rows += n

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        tmp, self._tmp = self._tmp, None
        assert tmp is not None
        try:
            if exc_type is None:
                self._finish_empty(tmp)
            self._close()
            if exc_type is None:
                _commit(tmp, self.path)
        except BaseException as err:
            self._close()
            with contextlib.suppress(OSError):
                tmp.unlink()
            if isinstance(err, OSError):
                raise InputError(f"{self.path}: cannot write ({err.strerror or err})") from None
            raise
        if exc_type is not None:
            with contextlib.suppress(OSError):
                tmp.unlink()

    def _finish_empty(self, tmp: Path) -> None:
        """A file with no chunk written still gets its header (CSV) or schema (Parquet)."""
        if self._fh is not None or self._pq is not None:
            return
        names = self._names or [c.name for c in self.schema.columns if c.required]
        empty = {"int": np.int64, "float": np.float64, "str": object}
        cols = {n: np.empty(0, dtype=empty[self.schema.column(n).kind]) for n in names}  # type: ignore[union-attr]
        enc: dict = {}
        order, kinds, cols = _prepare(self.schema, cols, f"{self.path} (writing)", enc)
        if _is_parquet(self.path):
            import pyarrow.parquet as pq

            pq.write_table(
                _arrow_table(order, kinds, cols, enc), tmp, **_parquet_options(kinds, order)
            )
        else:
            with open(tmp, "w", encoding="utf-8", newline="") as fh:
                fh.write(_csv_header(order))

    def _close(self) -> None:
        fh, self._fh = self._fh, None
        w, self._pq = self._pq, None
        if fh is not None:
            fh.close()
        if w is not None:
            w.close()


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
    tmp = _make_temp(p)
    try:
        write(tmp)
        _commit(tmp, p)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(exc, OSError):
            raise InputError(f"{p}: cannot write ({exc.strerror or exc})") from None
        raise
    return p


def _make_temp(p: Path) -> Path:
    """An empty temporary beside ``p`` (stale ones of earlier, killed writes removed)."""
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
    return Path(name)


def _commit(tmp: Path, p: Path) -> None:
    """Permissions, fsync, rename over the target, folder sync."""
    # mkstemp makes the file 0600; a written file gets the usual 0666 less the umask
    os.chmod(tmp, 0o666 & ~_UMASK)
    with open(tmp, "rb+") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, p)
    _fsync_dir(p.parent)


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
