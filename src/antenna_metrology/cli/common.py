"""Shared pieces of the command line: JSON output, progress bars, error exit."""

from __future__ import annotations

import json
import math
import re
import sys
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

import click
import numpy as np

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
            if not _NUMBER.fullmatch(text):
                self.fail(f"expected a number, got {value!r}", param, ctx)
            x = float(text)
        if not math.isfinite(x):
            self.fail(f"expected a finite number, got {value!r}", param, ctx)
        low = self.lo is not None and (x <= self.lo if self.lo_open else x < self.lo)
        high = self.hi is not None and (x >= self.hi if self.hi_open else x > self.hi)
        if low or high:
            self.fail(f"expected a number {self._range()}, got {value!r}", param, ctx)
        return x


_NUMBER = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")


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


def progress(enabled: bool):
    """A ``progress(iterable, label)`` wrapper: a bar on an interactive stderr
    when ``enabled``, else the iterable unchanged (never in --json mode)."""

    show = enabled and sys.stderr.isatty()

    def wrap(items: Iterable[T], label: str) -> Iterator[T]:
        if not show:
            yield from items
            return
        seq = list(items)
        with click.progressbar(seq, label=label, file=sys.stderr) as bar:
            yield from bar

    return wrap


def parse_numbers(text: str, n: int, what: str) -> np.ndarray:
    """``"1,2,3"`` -> array of exactly ``n`` finite numbers, else an InputError naming ``what``."""
    from ..errors import InputError

    try:
        vals = np.array([float(v) for v in text.split(",")])
    except ValueError:
        raise InputError(f"{what}: expected {n} comma-separated numbers, got {text!r}") from None
    if vals.size != n or not np.isfinite(vals).all():
        raise InputError(f"{what}: expected {n} finite numbers, got {text!r}")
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

    from ..io import atomic_write

    text = "".join(f"# {line}\n" for line in header.splitlines()) + tomli_w.dumps(_plain(data))
    atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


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
