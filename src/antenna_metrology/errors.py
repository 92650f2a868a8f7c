"""Exceptions of antenna-metrology.

Every error caused by what a user handed in (a configuration, a data file, a
command-line value) derives from :class:`InputError`, itself a ``ValueError``, so
that the CLI can turn it into one line on stderr and exit code 2, and a library
user can catch it without catching programming errors.
"""

from __future__ import annotations

__all__ = ["MAX_MAGNITUDE", "ConfigError", "DataFormatError", "InputError", "ShapeError"]

#: Largest magnitude of a number any input takes (configuration, data files, command line):
#: far beyond any physical value in mm, deg, Hz, MPa, kg/m3..., small enough that a product
#: or a square of two stays finite (1e200 components passed a perpendicularity test through
#: overflow; 1e300 poses overflowed in compare's squares).
MAX_MAGNITUDE = 1e100


class InputError(ValueError):
    """Bad input: the message says where (file, row, column, key) and what was expected."""


class ShapeError(InputError):
    """An array argument has the wrong shape; the message gives expected and received."""


class ConfigError(InputError):
    """A configuration file is malformed or inconsistent."""


class DataFormatError(InputError):
    """A data file (CSV or Parquet) does not follow docs/formats.md."""
