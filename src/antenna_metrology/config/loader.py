"""Load and validate a metrology configuration file (TOML)."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from ..errors import ConfigError
from .models import MetrologyConfig

__all__ = [
    "format_location",
    "list_examples",
    "load_config",
    "load_example",
    "parse_config",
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
    try:
        return MetrologyConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError("\n".join(_messages(source, exc))) from None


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
    p = Path(path)
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such configuration file") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read ({exc.strerror})") from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{p}: not UTF-8 text (byte {exc.start})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: TOML syntax error: {exc}") from None
    return parse_config(data, str(p))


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
