"""Load and validate a metrology configuration file (TOML)."""

from __future__ import annotations

import copy
import datetime
import json
import math
import re
import tomllib
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from ..errors import MAX_MAGNITUDE, ConfigError
from .models import MetrologyConfig

__all__ = [
    "MAX_CONFIG_BYTES",
    "MAX_CONFIG_NESTING",
    "MAX_MAGNITUDE",
    "format_location",
    "list_examples",
    "load_config",
    "load_example",
    "merge_documents",
    "parse_config",
    "read_document",
]


def format_location(loc: tuple[Any, ...]) -> str:
    """``("psd", "detectors", 0, "size_mm")`` -> ``psd.detectors[0].size_mm``."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out or "(top level)"


def _describe_input(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _messages(source: str, exc: ValidationError) -> list[str]:
    lines = []
    for err in exc.errors(include_url=False):
        # pydantic puts the name of a union/literal branch or a function in the
        # location; keep only the parts that name keys and indices of the file.
        loc = tuple(
            p
            for p in err["loc"]
            if isinstance(p, int) or not (str(p).startswith("function-") or "[" in str(p))
        )
        where = format_location(loc)
        msg = err["msg"]
        if msg.startswith("Value error, "):
            msg = msg[len("Value error, ") :]
        if err["type"] == "extra_forbidden":
            msg = "unknown key (misspelt? see docs/config.md)"
        elif err["type"] == "missing" and loc and isinstance(loc[-1], int):
            where = format_location(loc[:-1])
            msg = f"too few items: expected at least {loc[-1] + 1}, item [{loc[-1]}] is missing"
        elif err["type"] == "missing":
            msg = "required key is missing"
        elif msg.startswith("Input should be "):
            msg = "expected " + msg[len("Input should be ") :]
        if (
            err["type"] not in ("missing",)
            and "input" in err
            and not isinstance(err["input"], dict)
        ):
            msg += f"; got {_describe_input(err['input'])}"
        lines.append(f"{source}: [{where}] {msg}")
    return lines


def parse_config(data: dict[str, Any], source: str = "<config>") -> MetrologyConfig:
    """Validate an already-parsed TOML document.

    Raises
    ------
    ConfigError
        One line per problem, each naming ``source``, the table/key and what was
        expected.
    """
    dates = list(_dates(data, ()))
    if dates:
        raise ConfigError(
            "\n".join(
                f"{source}: [{format_location(loc)}] got the TOML date/time {value}, which no "
                "key of a configuration takes: write the number, or quote the text"
                for loc, value in dates
            )
        )
    huge = list(_huge(data, ()))
    if huge:
        raise ConfigError(
            "\n".join(
                f"{source}: [{format_location(loc)}] expected a number of magnitude at most "
                f"{MAX_MAGNITUDE:g} (no physical quantity here is larger; products of larger "
                f"ones overflow); got {_describe_input(value)}"
                for loc, value in huge
            )
        )
    # Strict validation in JSON mode: TOML arrays may fill tuples and integers floats,
    # but no string becomes a number, no boolean an integer, no float an integer, and
    # NaN / infinity are refused wherever a physical quantity is expected.
    text = json.dumps(data, allow_nan=True)
    try:
        return MetrologyConfig.model_validate_json(text, strict=True)
    except ValidationError as exc:
        raise ConfigError("\n".join(_messages(source, exc))) from None


#: Directions of any length (only the direction matters; the schema's checks normalise first).
_ANY_LENGTH = frozenset({"y_axis", "direction"})


def _huge(value: Any, loc: tuple[Any, ...]):
    """Every number beyond :data:`MAX_MAGNITUDE` (infinities are the schema's: "finite")."""
    if isinstance(value, dict):
        for k, v in value.items():
            if k not in _ANY_LENGTH:
                yield from _huge(v, (*loc, k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from _huge(v, (*loc, i))
    elif isinstance(value, float) and math.isfinite(value) and abs(value) > MAX_MAGNITUDE:
        yield loc, value
    elif isinstance(value, int) and not isinstance(value, bool) and abs(value) > MAX_MAGNITUDE:
        yield loc, value


def _dates(value: Any, loc: tuple[Any, ...]):
    """Every TOML date/time in the document, with its location (none is meaningful here)."""
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _dates(v, (*loc, k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from _dates(v, (*loc, i))
    elif isinstance(value, datetime.date | datetime.time):
        yield loc, value.isoformat()


def load_config(path: str | Path) -> MetrologyConfig:
    """Read and validate a configuration file.

    Parameters
    ----------
    path : str or Path
        A TOML file (docs/config.md).

    Returns
    -------
    MetrologyConfig
        The validated configuration; each chain compiles its section with ``from_config``.

    Raises
    ------
    ConfigError
        The file is missing, is not valid TOML, or fails validation.
    """
    data = read_document(path)
    return parse_config(data, str(Path(path)))


def read_document(path: str | Path) -> dict[str, Any]:
    """A configuration file's TOML document, read with every guard of :func:`load_config`
    (size, UTF-8, nesting, digit runs, emptiness) but not validated against the schema.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    dict
        The parsed document.

    Raises
    ------
    ConfigError
        Naming the file and what is wrong.
    """
    p = Path(path)
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such configuration file") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read ({exc.strerror})") from None
    if len(raw) > MAX_CONFIG_BYTES:
        raise ConfigError(
            f"{p}: {len(raw)} bytes; a configuration is at most {MAX_CONFIG_BYTES} bytes "
            "(is this a data file?)"
        )
    try:
        # a byte-order mark, as some Windows editors write: accepted as in the CSV files
        # (TOML itself forbids it; tomllib's message, "invalid statement at line 1", hid it)
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{p}: not UTF-8 text (byte {exc.start})") from None
    depth, line = _nesting(text)
    if depth > MAX_CONFIG_NESTING:
        raise ConfigError(
            f"{p}: line {line}: arrays or inline tables nested {depth} deep; "
            f"at most {MAX_CONFIG_NESTING} are expected"
        )
    long_int = _LONG_DIGITS.search(text)
    if long_int:
        raise ConfigError(
            f"{p}: line {text.count(chr(10), 0, long_int.start()) + 1}: a run of "
            f"{len(long_int.group())} digits; no number of a configuration has more than "
            f"{_MAX_DIGITS} (and Python refuses to convert more than 4300)"
        )
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: TOML syntax error: {exc}") from None
    except (ValueError, RecursionError) as exc:  # pragma: no cover - the checks above come first
        raise ConfigError(f"{p}: not a readable TOML document ({str(exc)[:80]})") from None
    deep = _deepest(data)
    if deep is not None:
        raise ConfigError(
            f"{p}: [{format_location(deep)}...] tables or keys nested more than "
            f"{MAX_CONFIG_NESTING} deep; the schema needs at most 5 (docs/config.md)"
        )
    if not data:
        raise ConfigError(
            f"{p}: empty configuration (no key or table); expected [telescope] and at least "
            "one of [psd], [fbg], [hexapod], [encoders] (docs/config.md; `antmet twin init` "
            "writes commented examples)"
        )
    return data


def merge_documents(base: dict[str, Any], *fragments: dict[str, Any]) -> dict[str, Any]:
    """Overlay configuration fragments on a document: what ``--propose -o`` and
    ``fit-beams -o`` write merges without editing (``antmet config merge``).

    Tables merge key by key; any other value in a fragment, an array of tables
    (``[[fbg.sensors]]``, ``[[psd.beams]]``) included, replaces the base's whole.

    Parameters
    ----------
    base : dict
        The configuration document (not modified).
    *fragments : dict
        Applied in order.

    Returns
    -------
    dict
        A new document.
    """
    out = copy.deepcopy(base)
    for frag in fragments:
        _merge_into(out, frag)
    return out


def _merge_into(dst: dict[str, Any], src: dict[str, Any]) -> None:
    for k, v in src.items():
        if isinstance(v, dict) and isinstance(dst.get(k), dict):
            _merge_into(dst[k], v)
        else:
            dst[k] = copy.deepcopy(v)


#: Largest configuration file read (a real one is a few kB; a data file given by mistake is not).
MAX_CONFIG_BYTES = 4 * 1024 * 1024
#: Deepest nesting of arrays / inline tables (the schema needs 2: a list of points); a far deeper
#: file would exhaust the TOML parser's recursion before any message could name the problem.
MAX_CONFIG_NESTING = 16


#: digits of a number at most (beyond any value of the schema; a guard before the parser)
_MAX_DIGITS = 400
_LONG_DIGITS = re.compile(rf"[0-9][0-9_]{{{_MAX_DIGITS},}}")


def _deepest(data: dict) -> tuple[Any, ...] | None:
    """The location of a value nested beyond :data:`MAX_CONFIG_NESTING` (dotted keys and
    table headers, ``[a.b.c]``, nest without brackets), or None; iterative, no recursion."""
    stack: list[tuple[Any, tuple[Any, ...]]] = [(data, ())]
    while stack:
        value, loc = stack.pop()
        if len(loc) > MAX_CONFIG_NESTING:
            return loc[:MAX_CONFIG_NESTING]
        if isinstance(value, dict):
            stack.extend((v, (*loc, k)) for k, v in value.items())
        elif isinstance(value, list):
            stack.extend((v, (*loc, i)) for i, v in enumerate(value))
    return None


def _nesting(text: str) -> tuple[int, int]:
    """Deepest nesting of ``[`` / ``{`` in TOML values, and the line where it is reached.

    Brackets in strings and comments do not count; a table header (``[a]``, ``[[a]]``)
    counts as its brackets, which stays far below the limit.
    """
    depth = best = 0
    best_line = line = 1
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if c == "\n":
            line += 1
        elif c == "#":
            j = text.find("\n", i)
            i = n if j < 0 else j
            continue
        elif c in "\"'":
            quote = c * 3 if text.startswith(c * 3, i) else c
            j = i + len(quote)
            while j < n and not text.startswith(quote, j):
                if c == '"' and text[j] == "\\":
                    j += 1  # an escaped character
                j += 1
            line += text.count("\n", i, j)
            i = j + len(quote)
            continue
        elif c in "[{":
            depth += 1
            if depth > best:
                best, best_line = depth, line
        elif c in "]}":
            depth = max(depth - 1, 0)
        i += 1
    return best, best_line


def list_examples() -> dict[str, str]:
    """The bundled example configurations.

    Returns
    -------
    dict of str to str
        Name (for :func:`load_example`) -> one-line description.
    """
    from .examples import EXAMPLES

    return dict(EXAMPLES)


def load_example(name: str) -> MetrologyConfig:
    """One of the bundled example configurations (``antmet twin init`` writes them all).

    Parameters
    ----------
    name : str
        A key of :data:`antenna_metrology.config.EXAMPLES`, e.g. ``"telescope-110m"``.

    Returns
    -------
    MetrologyConfig
        The validated configuration, the same as :func:`load_config` on the written file.

    Raises
    ------
    InputError
        ``name`` is not a bundled example (the message lists them).
    """
    from .examples import example_text

    return parse_config(tomllib.loads(example_text(name)), f"<example {name}>")
