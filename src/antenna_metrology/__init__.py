"""antenna-metrology: structural metrology of large steerable radio telescopes.

The chains are subpackages, each exporting what a user needs:

- :mod:`antenna_metrology.psd`: laser beams on position-sensitive detectors -> subreflector pose;
- :mod:`antenna_metrology.fbg`: FBG strains and inverse FEM -> leg deformation, platform pose;
- :mod:`antenna_metrology.hexapod`: Stewart-platform kinematics and compensation;
- :mod:`antenna_metrology.encoders`: four encoders -> gear backlash, bearing errors, correction;
- :mod:`antenna_metrology.twin`: what runs across chains (closed loop, validations, demo).

A configuration file (docs/config.md) is read with :func:`load_config`, a bundled
example with :func:`load_example` (:func:`list_examples` names them); each chain
compiles its section with a ``from_config`` constructor::

    import antenna_metrology as am
    cfg = am.load_example("seed-psd-table2")
    layout = am.psd.Layout.from_config(cfg.psd)

The numeric core (:mod:`antenna_metrology.frames` and the chain subpackages)
imports neither the configuration schema (pydantic), the CLI, the service nor
any plotting library; ``tests/test_architecture.py`` enforces it. Importing this
package is cheap: the names below load on first use.
"""

from __future__ import annotations

import importlib
from importlib.metadata import PackageNotFoundError, version
from typing import Any

try:
    __version__ = version("antenna-metrology")
except PackageNotFoundError:  # pragma: no cover - running from a bare source tree
    __version__ = "0+unknown"

_LAZY = {
    "load_config": ("antenna_metrology.config.loader", "load_config"),
    "load_example": ("antenna_metrology.config.loader", "load_example"),
    "list_examples": ("antenna_metrology.config.loader", "list_examples"),
    "InputError": ("antenna_metrology.errors", "InputError"),
    "ShapeError": ("antenna_metrology.errors", "ShapeError"),
    "ConfigError": ("antenna_metrology.errors", "ConfigError"),
    "DataFormatError": ("antenna_metrology.errors", "DataFormatError"),
}
_SUBPACKAGES = {"config", "encoders", "errors", "fbg", "frames", "hexapod", "io", "psd", "report"}
_SUBPACKAGES |= {"testing", "twin", "units"}

__all__ = ["__version__", *sorted(_LAZY), *sorted(_SUBPACKAGES)]


def __getattr__(name: str) -> Any:
    # Lazy so that importing a chain does not load pydantic, pyarrow or matplotlib.
    if name in _LAZY:
        module, attr = _LAZY[name]
        value = getattr(importlib.import_module(module), attr)
    elif name in _SUBPACKAGES:
        value = importlib.import_module(f"{__name__}.{name}")
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
