"""Shared pieces of the command line: JSON output, progress bars, error exit."""

from __future__ import annotations

import json
import math
import os
import re
import sys
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TypeVar

import click
import numpy as np

from ..errors import MAX_MAGNITUDE
from ..io.tables import PLAIN_INTEGER_RE, PLAIN_NUMBER_RE
from ..io.tables import TABLE_SUFFIXES as _TABLE_SUFFIXES

T = TypeVar("T")

#: Exit code for bad input (configuration, data file, argument value).
EXIT_BAD_INPUT = 2
#: Exit code for a request that was computed but refused: the answer is "no"
#: (an unreachable hexapod pose, an FK that did not converge, an infeasible
#: design). The result is still printed (and written with -o) so it can be read.
EXIT_REFUSED = 3


class Number(click.ParamType):
    """A finite number on the command line, optionally within a physical range.

    click's ``float`` and ``FloatRange`` take ``nan``, ``inf`` (and ``1e308``, which
    then fails deep in a solver); this type takes plain ASCII decimal or scientific
    notation only, refuses NaN and infinities, and checks the range with the unit
    in the message.

    Parameters
    ----------
    lo, hi : float, optional
        Bounds (inclusive unless ``lo_open`` / ``hi_open``).
    unit : str
        Named in the message ("mm", "deg").
    """

    name = "number"

    def __init__(
        self,
        lo: float | None = None,
        hi: float | None = None,
        *,
        lo_open: bool = False,
        hi_open: bool = False,
        unit: str = "",
    ):
        self.lo, self.hi, self.lo_open, self.hi_open, self.unit = lo, hi, lo_open, hi_open, unit

    def _range(self) -> str:
        u = f" {self.unit}" if self.unit else ""
        parts = []
        if self.lo is not None:
            parts.append(f"{'>' if self.lo_open else '>='} {self.lo:g}{u}")
        if self.hi is not None:
            parts.append(f"{'<' if self.hi_open else '<='} {self.hi:g}{u}")
        return " and ".join(parts)

    def convert(self, value: Any, param: Any, ctx: Any) -> float:
        if isinstance(value, float | int) and not isinstance(value, bool):
            x = float(value)
        else:
            text = str(value).strip()
            if _SPECIAL.fullmatch(text):
                self.fail(
                    f"expected a number, got {value!r} (NaN and infinities are refused)",
                    param,
                    ctx,
                )
            if not _NUMBER.fullmatch(text):
                self.fail(
                    f"expected a number (plain decimal or scientific notation), got {value!r}",
                    param,
                    ctx,
                )
            x = float(text)
        if not math.isfinite(x):
            self.fail(
                f"expected a number, got {value!r} (beyond the float range +-1.8e308)", param, ctx
            )
        low = self.lo is not None and (x <= self.lo if self.lo_open else x < self.lo)
        high = self.hi is not None and (x >= self.hi if self.hi_open else x > self.hi)
        if low or high:
            self.fail(f"expected a number {self._range()}, got {value!r}", param, ctx)
        return x


_NUMBER = PLAIN_NUMBER_RE
_SPECIAL = re.compile(r"[+-]?(?:nan|inf|infinity)", re.IGNORECASE)
_INTEGER = PLAIN_INTEGER_RE
#: digits of an integer option at most (a seed below 10**20; a count far below)
_INT_DIGITS = 20
#: values of a START:STOP:STEP range at most (a sweep of every 0.01 deg of 0..90 is 9001)
MAX_RANGE_VALUES = 10_000


class Integer(click.IntRange):
    """An integer on the command line: plain ASCII digits, optionally within a range.

    click's ``int`` and ``IntRange`` go through Python's ``int()``, which also takes
    ``1_000`` and other scripts' digits (``\u0661``); this type takes an optional
    sign and ASCII digits only (at most 20 of them), then checks the range as
    ``IntRange`` does (the range shows in ``--help``).

    Parameters
    ----------
    min, max : int, optional
        Bounds, inclusive.
    """

    name = "integer"

    def __init__(self, min: int | None = None, max: int | None = None):
        super().__init__(min=min, max=max)

    def _describe_range(self) -> str:
        # IntRange would show "x<=None" in --help for an unbounded integer
        return "" if self.min is None and self.max is None else super()._describe_range()

    def convert(self, value: Any, param: Any, ctx: Any) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            text = str(value).strip()
            if not _INTEGER.fullmatch(text):
                self.fail(f"expected an integer (ASCII digits), got {value!r}", param, ctx)
            if len(text.lstrip("+-")) > _INT_DIGITS:
                self.fail(
                    f"expected an integer of at most {_INT_DIGITS} digits, got "
                    f"{len(text.lstrip('+-'))} digits",
                    param,
                    ctx,
                )
            value = int(text)
        return super().convert(value, param, ctx)


class OutputFile(click.Path):
    """An output file whose suffix says what is written (``.csv``, ``.toml``, ``.png``).

    A path with another suffix is refused with the list of the allowed ones
    (``-o out.txt`` used to write CSV silently); the folder is created on writing.

    Parameters
    ----------
    suffixes : sequence of str
        Allowed suffixes, lower case with the dot (case is ignored on the path).
    """

    def __init__(self, suffixes: Iterable[str]):
        super().__init__(dir_okay=False, path_type=Path)
        self.suffixes = tuple(suffixes)

    def convert(self, value: Any, param: Any, ctx: Any) -> Any:
        if "\x00" in str(value):  # os.stat raises ValueError on it
            self.fail("expected a file name, got one with a NUL character", param, ctx)
        path = super().convert(value, param, ctx)
        if Path(path).suffix.lower() not in self.suffixes:
            self.fail(
                f"expected a file name ending in one of {', '.join(self.suffixes)}, got "
                f"{str(value)!r}",
                param,
                ctx,
            )
        return path


def _same_file(a: Any, b: Any) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:  # one does not exist (yet): compare the paths
        return Path(a).resolve() == Path(b).resolve()


def guard_outputs(root: click.Command) -> None:
    """Refuse, before any work, an output file that is one of the command's inputs.

    Walks every command under ``root``; where a command has file inputs
    (``click.Path`` parameters) or several :class:`OutputFile` outputs, its
    callback first checks that no output names an input (``-o spots.csv`` beside
    the input ``spots.csv`` would replace the data by the result) and that no
    two outputs name the same file (``-o x.csv --legs x.csv`` kept only one of
    the tables). Exit 2 with both names.

    Parameters
    ----------
    root : click.Command
        The top-level group (or one command).
    """
    import functools

    stack = [root]
    while stack:
        cmd = stack.pop()
        if isinstance(cmd, click.Group):
            stack.extend(cmd.commands.values())
            continue
        outs = [p for p in cmd.params if isinstance(p.type, OutputFile)]
        ins = [
            p
            for p in cmd.params
            if isinstance(p.type, click.Path)
            and not isinstance(p.type, OutputFile)
            and p.type.file_okay
        ]
        if not outs or (not ins and len(outs) < 2) or cmd.callback is None:
            continue

        def check(kw: dict, outs=outs, ins=ins) -> None:
            given = [(o, kw.get(o.name)) for o in outs if kw.get(o.name)]
            for a in range(len(given)):
                for b in range(a + 1, len(given)):
                    (oa, va), (ob, vb) = given[a], given[b]
                    if _same_file(va, vb):
                        click.echo(
                            f"antmet: error: {(oa.opts or [oa.name])[0]} {va} and "
                            f"{(ob.opts or [ob.name])[0]} {vb} name the same file: one would "
                            "overwrite the other; give each its own file",
                            err=True,
                        )
                        sys.exit(EXIT_BAD_INPUT)
            for o in outs:
                out = kw.get(o.name)
                if not out:
                    continue
                for i in ins:
                    vals = kw.get(i.name)
                    for v in vals if isinstance(vals, tuple | list) else [vals]:
                        if v and _same_file(out, v):
                            name = (o.opts or [o.name])[0]
                            click.echo(
                                f"antmet: error: {name} {out} is also the input {v}: it would "
                                "be overwritten; write the result to another file",
                                err=True,
                            )
                            sys.exit(EXIT_BAD_INPUT)

        def wrap(cb, check=check):
            @functools.wraps(cb)
            def guarded(*args, **kw):
                check(kw)
                return cb(*args, **kw)

            return guarded

        cmd.callback = wrap(cmd.callback)


#: suffixes of the table files (io.read_table / write_table refuse the others)
TABLE_SUFFIXES = _TABLE_SUFFIXES
#: suffixes of the plots (matplotlib's formats that make sense for a figure)
PLOT_SUFFIXES = (".png", ".pdf", ".svg")
TABLE_OUT = OutputFile(TABLE_SUFFIXES)


def pitch_option(dest: str = "pitch", what: str = "Pitches", **kw: Any):
    """The ``--pitch-deg`` option of every command that takes the twin's pitches: one
    help text saying what pitch is (docs/conventions.md), parsed later by
    :func:`parse_range`. ``kw`` goes to :func:`click.option` (``default``, ``required``)."""
    if "default" in kw:
        kw.setdefault("show_default", True)
    return click.option(
        "--pitch-deg",
        dest,
        help=f"{what} (deg from the zenith: elevation = 90 - pitch; docs/conventions.md): "
        "A,B,... or START:STOP:STEP.",
        **kw,
    )


TOML_OUT = OutputFile((".toml",))
PLOT_OUT = OutputFile(PLOT_SUFFIXES)


def parse_number(text: str, what: str) -> float:
    """One finite number in plain ASCII decimal or scientific notation, else an InputError.

    Parameters
    ----------
    text : str
    what : str
        Named in the message (the option).

    Returns
    -------
    float
    """
    from ..errors import InputError

    t = text.strip()
    if not _NUMBER.fullmatch(t):
        raise InputError(f"{what}: expected a finite number, got {text!r}")
    x = float(t)
    if not math.isfinite(x) or abs(x) > MAX_MAGNITUDE:
        raise InputError(
            f"{what}: {text!r} is out of range (at most {MAX_MAGNITUDE:g} in magnitude, as in "
            "the files and the configuration)"
        )
    return x


def parse_integers(text: str, what: str, *, lo: int, hi: int) -> tuple[int, ...]:
    """``"3,4,6"`` -> integers (ASCII digits) within ``lo..hi``, else an InputError.

    Parameters
    ----------
    text : str
    what : str
        Named in the message (the option).
    lo, hi : int
        Bounds, inclusive.

    Returns
    -------
    tuple of int
    """
    from ..errors import InputError

    items = [v.strip() for v in text.split(",")]
    if not all(_INTEGER.fullmatch(v) and len(v) <= _INT_DIGITS for v in items):
        raise InputError(f"{what}: expected comma-separated integers, got {text!r}")
    vals = tuple(int(v) for v in items)
    if any(not lo <= v <= hi for v in vals):
        raise InputError(f"{what}: expected integers from {lo} to {hi}, got {text!r}")
    return vals


def parse_range(
    text: str,
    what: str,
    *,
    lo: float | None = None,
    hi: float | None = None,
    unit: str = "",
    max_values: int = MAX_RANGE_VALUES,
) -> np.ndarray:
    """``"30,45,60"`` or ``"START:STOP:STEP"`` (STOP included) -> finite values.

    A range runs from START towards STOP, upwards or downwards: ``0:90:5`` and
    ``90:0:5`` (or ``90:0:-5``) both work. A STEP whose sign points away from
    STOP (``0:90:-5``), a zero STEP and more than ``max_values`` values are
    refused, each saying why.

    Parameters
    ----------
    text : str
    what : str
        Named in the message (``--pitch-deg``).
    lo, hi : float, optional
        Bounds of every value, inclusive.
    unit : str
        Named in the message.
    max_values : int

    Returns
    -------
    ndarray, shape (n,)
        In the order given.
    """
    from ..errors import InputError

    form = "A,B,... or START:STOP:STEP"
    if ":" in text:
        parts = text.split(":")
        if len(parts) != 3:
            raise InputError(f"{what}: expected {form} (three numbers), got {text!r}")
        a, b, s = (parse_number(v, what) for v in parts)
        if s == 0:
            raise InputError(f"{what}: STEP must not be 0, got {text!r}")
        if s < 0 and b > a:  # a positive STEP goes either way; a negative one only down
            raise InputError(
                f"{what}: STEP {s:g} runs from START {a:g} away from STOP {b:g}; give "
                f"{a:g}:{b:g}:{abs(s):g} (the direction follows START -> STOP)"
            )
        steps = abs(b - a) / abs(s)
        if not steps < max_values:
            raise InputError(
                f"{what}: {text!r} gives more than {max_values} values; use a larger STEP"
            )
        n = int(np.floor(steps + 1e-9)) + 1
        out = a + np.sign(b - a) * abs(s) * np.arange(n)
    else:
        items = text.split(",")
        if len(items) > max_values:
            raise InputError(f"{what}: more than {max_values} values")
        out = np.array([parse_number(v, what) for v in items], dtype=float)
    u = f" {unit}" if unit else ""
    bad = np.zeros(out.shape, dtype=bool)
    if lo is not None:
        bad |= out < lo
    if hi is not None:
        bad |= out > hi
    if bad.any():
        rng = " and ".join(
            p
            for p in (
                f">= {lo:g}{u}" if lo is not None else "",
                f"<= {hi:g}{u}" if hi is not None else "",
            )
            if p
        )
        raise InputError(f"{what}: expected values {rng}, got {float(out[bad][0]):g}")
    return out


#: Exit code of an internal error (a bug): the guard of the ``antmet`` script.
EXIT_INTERNAL = 1


def listen_address(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (``:PORT`` binds 127.0.0.1) for --http and --listen; a click
    parameter error otherwise.

    Parameters
    ----------
    text : str

    Returns
    -------
    (str, int)
    """
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit() or not 0 <= int(port) < 65536:
        raise click.BadParameter(f"expected HOST:PORT (port 0-65535), got {text!r}")
    return host or "127.0.0.1", int(port)


def internal_error(exc: BaseException) -> None:
    """The ``antmet`` script's last resort: one line saying it is a bug, exit 1.

    Bad input never gets here (it is an InputError, exit 2, at its source);
    ``tests/cli/test_cli_fuzz.py`` checks that no fuzzed command line does. The
    traceback is printed only with ``ANTMET_TRACEBACK=1`` in the environment.

    Parameters
    ----------
    exc : BaseException
    """
    import os
    import traceback

    if os.environ.get("ANTMET_TRACEBACK") == "1":
        traceback.print_exception(exc, file=sys.stderr)
    text = str(exc).splitlines()[0][:200] if str(exc) else ""
    click.echo(
        f"antmet: internal error: {type(exc).__name__}: {text}; this is a bug, please report it "
        "with the command line and its input files (ANTMET_TRACEBACK=1 prints the traceback)",
        err=True,
    )
    sys.exit(EXIT_INTERNAL)


def exit_refused(reason: str) -> None:
    """Say why on stderr (``antmet: refused: ...``) and exit with :data:`EXIT_REFUSED`.

    Parameters
    ----------
    reason : str
        One line: what was refused and why.
    """
    click.echo(f"antmet: refused: {reason}", err=True)
    sys.exit(EXIT_REFUSED)


def _plain(obj: Any) -> Any:
    """numpy values -> Python; NaN and inf -> null (JSON has neither)."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, np.generic):
        return _plain(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def emit_json(obj: Any) -> None:
    """Print one JSON document on stdout."""
    click.echo(json.dumps(_plain(obj), indent=2, allow_nan=False))


class _Progress:
    """What :func:`progress` returns: call it on an iterable for a bar, or use
    :meth:`stage` around one long call; both silent unless shown."""

    def __init__(self, show: bool) -> None:
        self.show = show

    def __call__(self, items: Iterable[T], label: str, *, stream: bool = False) -> Iterator[T]:
        if not self.show:
            yield from items
            return
        if stream:  # of unknown length, read as it comes (not listed first): a counter
            import time

            t0 = time.perf_counter()
            n = 0
            for item in items:
                yield item
                n += 1
                click.echo(
                    f"\r{label}: {n} done, {time.perf_counter() - t0:.1f} s",
                    file=sys.stderr,
                    nl=False,
                )
            if n:
                click.echo("", file=sys.stderr)
            return
        seq = list(items)
        with click.progressbar(seq, label=label, file=sys.stderr) as bar:
            yield from bar

    @contextmanager
    def stage(self, label: str):
        """``label ...`` on stderr before a long step, ``done in 2.31 s`` after it."""
        if not self.show:
            yield
            return
        import time

        from ..units import duration_s

        t0 = time.perf_counter()
        click.echo(f"{label} ...", file=sys.stderr, nl=False)
        try:
            yield
        except BaseException:
            click.echo(" stopped", file=sys.stderr)
            raise
        click.echo(f" done in {duration_s(time.perf_counter() - t0)}", file=sys.stderr)


def progress(enabled: bool) -> _Progress:
    """A ``progress(iterable, label)`` wrapper: a bar on an interactive stderr
    when ``enabled``, else the iterable unchanged (never in --json mode).

    ``progress(enabled).stage(label)`` is a context manager for one long step
    without an iterable (``label ... done in 4.62 s`` on the terminal).
    Commands that can run longer than about 2 s use one or the other (issue 15).
    """
    return _Progress(bool(enabled) and sys.stderr.isatty())


class _NoBar:
    """What :func:`progress_steps` yields off a terminal: ``update`` does nothing."""

    def update(self, n_steps: int) -> None:
        """Ignore ``n_steps``."""


@contextmanager
def progress_steps(enabled: bool, total, label: str):
    """A bar advanced by hand, ``bar.update(n)``, for a loop that cannot hand its items to
    :func:`progress` (a streamed file's chunks, whose rows are counted ahead); on an
    interactive stderr when ``enabled`` and the total is > 0, else a no-op (never in
    --json). ``total``: an int, or a function giving it, called only when a bar is shown
    (counting a file's rows costs a read)."""
    if not (enabled and sys.stderr.isatty()):
        yield _NoBar()
        return
    n = int(total() if callable(total) else total)
    if n <= 0:
        yield _NoBar()
        return
    with click.progressbar(length=n, label=label, file=sys.stderr) as bar:
        yield bar


def table_rows(path) -> int:
    """Rows of a CSV (lines after the header, counted in blocks) or Parquet table (from
    its metadata); 0 when they cannot be counted (the bar is then not shown)."""
    p = Path(path)
    try:
        if p.suffix.lower() in (".parquet", ".pq"):
            import pyarrow.parquet as pq

            return int(pq.ParquetFile(p).metadata.num_rows)
        n, last = 0, b"\n"
        with p.open("rb") as f:
            while block := f.read(1 << 22):
                n += block.count(b"\n")
                last = block[-1:]
        return max(n - 1 + (last != b"\n"), 0)
    except (OSError, ValueError, ImportError):
        return 0


def parse_numbers(text: str, n: int, what: str) -> np.ndarray:
    """``"1,2,3"`` -> array of exactly ``n`` finite numbers, else an InputError naming ``what``."""
    from ..errors import InputError

    items = [v.strip() for v in text.split(",")]
    if len(items) != n or not all(_NUMBER.fullmatch(v) for v in items):
        raise InputError(
            f"{what}: expected {n} finite numbers, comma-separated (plain decimal or "
            f"scientific notation), got {text!r}"
        )
    vals = np.array([float(v) for v in items])
    if not np.isfinite(vals).all() or (np.abs(vals) > MAX_MAGNITUDE).any():
        raise InputError(
            f"{what}: expected {n} finite numbers of at most {MAX_MAGNITUDE:g} in magnitude, "
            f"got {text!r} (out of range)"
        )
    return vals


def config_section(path, section: str):
    """Load a configuration file and return one of its sections, or a ConfigError."""
    from ..config import load_config
    from ..errors import ConfigError

    cfg = load_config(path)
    value = getattr(cfg, section)
    if value is None:
        raise ConfigError(f"{path}: no [{section}] section")
    return value


def write_toml(path, data: dict, header: str = "") -> None:
    """Write a TOML document atomically and durably (``io.atomic_write``)."""
    import tomli_w

    from ..errors import InputError
    from ..io import atomic_write

    bad = _non_finite(data, ())
    if bad:
        raise InputError(
            f"{path}: not written: {'.'.join(map(str, bad[0]))} is {bad[1]} (TOML has no "
            "NaN in this project's files; the result is undefined there)"
        )
    text = "".join(f"# {line}\n" for line in header.splitlines()) + tomli_w.dumps(_plain(data))
    atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def _non_finite(obj: Any, loc: tuple) -> tuple[tuple, Any] | None:
    """The first NaN / infinity (or None) in a document to be written as TOML, with its key."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            r = _non_finite(v, (*loc, k))
            if r:
                return r
        return None
    if isinstance(obj, (list, tuple, np.ndarray)):
        for i, v in enumerate(obj):
            r = _non_finite(v, (*loc, i))
            if r:
                return r
        return None
    if obj is None:
        return loc, "undefined (None)"
    if isinstance(obj, float | np.floating) and not math.isfinite(float(obj)):
        return loc, repr(float(obj))
    return None


@contextmanager
def bad_input_exits():
    """Turn an InputError into its message on stderr and exit code 2.

    An OSError (an output folder that is a file, a read-only or missing mount, a
    file that vanished) is a bad path given on the command line: the same, with
    the path and the system's reason, never a traceback.
    """
    from ..errors import InputError

    try:
        yield
    except InputError as exc:
        for line in str(exc).splitlines() or ["bad input"]:
            click.echo(f"antmet: error: {line}", err=True)
        sys.exit(EXIT_BAD_INPUT)
    except OSError as exc:
        where = exc.filename if exc.filename is not None else "file"
        click.echo(f"antmet: error: {where}: {exc.strerror or exc}", err=True)
        sys.exit(EXIT_BAD_INPUT)
