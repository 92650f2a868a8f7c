"""antenna-metrology: structural metrology of large steerable radio telescopes.

The numeric core (:mod:`antenna_metrology.frames`, the chain subpackages ``psd``,
``fbg``, ``hexapod``, ``encoders``) imports neither the CLI, the service nor any
plotting library; ``tests/test_architecture.py`` enforces it.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("antenna-metrology")
except PackageNotFoundError:  # pragma: no cover - running from a bare source tree
    __version__ = "0+unknown"

__all__ = ["__version__"]
