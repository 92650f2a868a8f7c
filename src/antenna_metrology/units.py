"""Engineering units on screen: one formatting module for every command and report.

Files keep full precision; what a person reads goes through here (issue 15). A
length is shown in nm, µm, mm or m and an angle in arcsec or deg, chosen by its
magnitude, with 4 significant digits and its unit, so ``3.005e-04 mm`` reads
``0.3005 µm`` and ``2.1e-05 deg`` reads ``0.07560 arcsec``.

Two ways to use it:

- one number: :func:`length_mm`, :func:`angle_deg`, :func:`quantity` (by the unit
  in a column's name: ``x_mm``, ``rx_deg``, ``strain_ue`` ...), each with an
  optional one-sigma (``1.560 mm ± 2.100 µm``);
- a column of numbers that must share a unit (a table, a plot axis):
  :func:`length_scale` / :func:`angle_scale` / :func:`scale_for` give the unit
  and the factor for the largest magnitude, :func:`axis_label` the label.

It imports nothing but the standard library and numpy: the chain packages may
use it for their ``summary_lines``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

__all__ = [
    "DIGITS",
    "POSE_FIELDS",
    "ROUND_OFF_DEG",
    "ROUND_OFF_MM",
    "UnitScale",
    "angle_deg",
    "angle_scale",
    "axis_label",
    "duration_s",
    "length_mm",
    "length_scale",
    "limited",
    "number",
    "pose",
    "quantity",
    "scale_for",
    "strut_name",
    "strut_names",
    "unit_of",
]

#: Significant digits shown on screen (issue 15: "4 significant digits").
DIGITS = 4

#: Below these a length (1 pm) or an angle (1 micro-arcsecond) is round-off in this field:
#: shown as "< 1 pm" / "< 1 µas", not as "7.120e-09 nm".
ROUND_OFF_MM = 1e-9
ROUND_OFF_DEG = 1e-6 / 3600.0

#: The six pose components in the project's order (docs/conventions.md).
POSE_FIELDS = ("x_mm", "y_mm", "z_mm", "rx_deg", "ry_deg", "rz_deg")

_MU = "µ"


def number(value: Any, digits: int = DIGITS) -> str:
    """``value`` with ``digits`` significant digits, fixed-point unless very large or small.

    Parameters
    ----------
    value : float or None
        The number; None and NaN give ``"nan"``, infinities ``"inf"`` / ``"-inf"``.
    digits : int
        Significant digits (trailing zeros kept: ``1.500``, they are significant).

    Returns
    -------
    str
        Fixed-point for 1e-4 <= |value| < 1e6 (``0.0001234``, ``123 400``
        without separators: ``123400``), otherwise ``1.235e+07``; zero is ``0``.
    """
    if value is None:
        return "nan"
    v = float(value)
    if math.isnan(v):
        return "nan"
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    if v == 0.0:
        return "0"
    a = abs(v)
    if not 1e-4 <= a < 1e6:
        return f"{v:.{digits - 1}e}"
    # round first, so 9.99996 with 4 digits becomes 10.00 (not 9.9999... -> "10.000")
    r = float(f"{v:.{digits - 1}e}")
    if r == 0.0:  # pragma: no cover - cannot happen for a >= 1e-4
        return "0"
    exp = math.floor(math.log10(abs(r)))
    decimals = max(digits - 1 - exp, 0)
    return f"{r:.{decimals}f}"


class UnitScale:
    """A display unit for a set of numbers: shown = stored * ``factor``.

    Parameters
    ----------
    unit : str
        The unit shown (``µm``, ``arcsec`` ...).
    factor : float
        Multiplier from the stored unit to ``unit``.
    floor : float
        Below this magnitude (stored unit) a non-zero value is round-off ...
    tiny : str
        ... and is shown as this (``"< 1 pm"``); empty: never.
    """

    __slots__ = ("factor", "floor", "tiny", "unit")

    def __init__(self, unit: str, factor: float, floor: float = 0.0, tiny: str = "") -> None:
        self.unit = unit
        self.factor = float(factor)
        # below ``floor`` (stored unit) a non-zero value is round-off, shown as ``tiny``
        self.floor = float(floor)
        self.tiny = tiny

    def __call__(self, value: Any, digits: int = DIGITS) -> str:
        """``value`` (stored unit) as ``"<number> <unit>"`` (``"< 1 pm"`` for round-off)."""
        if value is None:
            return f"nan {self.unit}"
        v = float(value)
        if self.tiny and 0.0 < abs(v) < self.floor:
            return self.tiny
        return f"{number(v * self.factor, digits)} {self.unit}"

    def values(self, values: Any) -> np.ndarray:
        """``values`` (stored unit) converted to this unit.

        Parameters
        ----------
        values : array_like
            Numbers in the stored unit.

        Returns
        -------
        ndarray
            Float array, same shape, in :attr:`unit`.
        """
        return np.asarray(values, dtype=float) * self.factor

    def __repr__(self) -> str:
        return f"UnitScale({self.unit!r}, {self.factor!r})"


def _largest(values: Any) -> float:
    a = np.abs(np.asarray(values, dtype=float).ravel())
    a = a[np.isfinite(a)]
    return float(a.max()) if a.size else 0.0


def length_scale(values_mm: Any) -> UnitScale:
    """The unit for lengths in mm: nm, µm, mm or m by the largest finite magnitude.

    Parameters
    ----------
    values_mm : float or array_like
        Lengths (mm). NaN and infinities are ignored; all zero or empty gives µm.

    Returns
    -------
    UnitScale
        nm below 0.1 µm, µm below 1 mm, mm below 10 m, m above.
    """
    big = _largest(values_mm)
    f = ROUND_OFF_MM, "< 1 pm"
    if big == 0.0:
        return UnitScale(f"{_MU}m", 1e3, *f)
    if big < 1e-4:  # below 0.1 µm: "0.3005 µm" still reads well, "0.00420 µm" does not
        return UnitScale("nm", 1e6, *f)
    if big < 1.0:
        return UnitScale(f"{_MU}m", 1e3, *f)
    if big < 1e4:
        return UnitScale("mm", 1.0, *f)
    return UnitScale("m", 1e-3, *f)


def angle_scale(values_deg: Any) -> UnitScale:
    """The unit for angles in degrees: arcsec below 0.1 deg (360 arcsec), else deg.

    Parameters
    ----------
    values_deg : float or array_like
        Angles (deg). NaN and infinities are ignored; all zero or empty gives arcsec.

    Returns
    -------
    UnitScale
    """
    big = _largest(values_deg)
    f = ROUND_OFF_DEG, f"< 1 {_MU}as"
    if big < 0.1:
        return UnitScale("arcsec", 3600.0, *f)
    return UnitScale("deg", 1.0, *f)


# unit suffix of a column name -> (kind, factor to the base unit of that kind)
_SUFFIX = {
    "mm": ("length", 1.0),
    "um": ("length", 1e-3),
    "nm": ("length", 1e-6),
    "m": ("length", 1e3),
    "deg": ("angle", 1.0),
    "arcsec": ("angle", 1.0 / 3600.0),
    "mdeg": ("angle", 1e-3),
    "rad": ("angle", 180.0 / math.pi),
    "urad": ("angle", 180.0 / math.pi * 1e-6),
}
# units shown as they are (suffix -> printed unit)
_PLAIN = {
    "s": "s",
    "ms": "ms",
    "hz": "Hz",
    "pct": "%",
    "ue": f"{_MU}ε",
    "microstrain": f"{_MU}ε",
    "pm": "pm",
    "c": "°C",
    "degc": "°C",
    "n": "N",
    "kg": "kg",
}


def unit_of(name: str) -> str:
    """The unit suffix of a name with units in it (``x_mm`` -> ``mm``, ``t_s`` -> ``s``).

    Parameters
    ----------
    name : str
        A column or field name; the unit is the part after the last underscore.

    Returns
    -------
    str
        The suffix in lower case, or ``""`` when the name has no underscore.
    """
    return name.rsplit("_", 1)[1].lower() if "_" in name else ""


def scale_for(unit: str, values: Any) -> UnitScale:
    """The display unit for ``values`` stored in ``unit``.

    Parameters
    ----------
    unit : str
        The stored unit (``mm``, ``um``, ``deg``, ``arcsec``, ``rad``, ``s``, ``ue`` ...).
    values : float or array_like
        The numbers, in ``unit``.

    Returns
    -------
    UnitScale
        Lengths and angles rescaled by magnitude; other units as they are.
    """
    u = unit.lower()
    if u in _SUFFIX:
        kind, f = _SUFFIX[u]
        base = np.asarray(values, dtype=float) * f
        s = length_scale(base) if kind == "length" else angle_scale(base)
        return UnitScale(s.unit, s.factor * f, s.floor / f, s.tiny)
    return UnitScale(_PLAIN.get(u, unit), 1.0)


def length_mm(value_mm: Any, sigma_mm: Any = None, digits: int = DIGITS) -> str:
    """A length in mm as ``"0.3005 µm"``, optionally ``"± <sigma>"`` in its own unit.

    Parameters
    ----------
    value_mm : float
        The length (mm).
    sigma_mm : float, optional
        Its one-sigma (mm), shown in the unit its own magnitude calls for.
    digits : int
        Significant digits.

    Returns
    -------
    str
    """
    return _each_own_unit(length_scale, value_mm, sigma_mm, digits)


def angle_deg(value_deg: Any, sigma_deg: Any = None, digits: int = DIGITS) -> str:
    """An angle in degrees as ``"2.050 arcsec"`` or ``"15.00 deg"``, optionally with a sigma.

    Parameters
    ----------
    value_deg : float
        The angle (deg).
    sigma_deg : float, optional
        Its one-sigma (deg), shown in its own unit.
    digits : int
        Significant digits.

    Returns
    -------
    str
    """
    return _each_own_unit(angle_scale, value_deg, sigma_deg, digits)


def _each_own_unit(scale_of, value: Any, sigma: Any, digits: int) -> str:
    # the value and its sigma each in the unit their own magnitude calls for (the scale
    # says "< 1 pm" / "< 1 µas" for round-off rather than "7.120e-09 nm")
    v = float("nan") if value is None else float(value)
    out = scale_of(v)(v, digits)
    if sigma is not None:
        s = float(sigma)
        out += f" ± {scale_of(s)(s, digits)}"
    return out


def quantity(name: str, value: Any, sigma: Any = None, digits: int = DIGITS) -> str:
    """A value by the unit in its name: ``quantity("x_mm", 3e-4)`` -> ``"0.3000 µm"``.

    Parameters
    ----------
    name : str
        A name ending in its unit (``x_mm``, ``rx_deg``, ``t_s``, ``strain_ue``).
    value : float
        The value in that unit.
    sigma : float, optional
        Its one-sigma in the same unit.
    digits : int
        Significant digits.

    Returns
    -------
    str
        Lengths and angles in engineering units; other units as they are;
        a name without a known unit gives the bare number.
    """
    u = unit_of(name)
    if u in _SUFFIX:
        kind, f = _SUFFIX[u]
        v = None if value is None else float(value) * f
        s = None if sigma is None else float(sigma) * f
        if kind == "length":
            return length_mm(v, s, digits)
        return angle_deg(v, s, digits)
    if u in _PLAIN:
        unit = _PLAIN[u]
        out = f"{number(value, digits)} {unit}"
        if sigma is not None:
            out += f" ± {number(sigma, digits)} {unit}"
        return out
    out = number(value, digits)
    return out if sigma is None else f"{out} ± {number(sigma, digits)}"


def pose(
    values: Sequence[float] | np.ndarray,
    sigma: Sequence[float] | np.ndarray | None = None,
    *,
    fields: Sequence[str] = POSE_FIELDS,
    digits: int = DIGITS,
    sep: str = ", ",
) -> str:
    """A 6-DOF pose (mm, deg) as ``"x 1.560 mm, y -0.3005 µm, ..., rz 2.050 arcsec"``.

    Parameters
    ----------
    values : array_like, shape (6,)
        The pose in the order of ``fields`` (default x, y, z mm, rx, ry, rz deg).
    sigma : array_like, shape (6,), optional
        One-sigma per component, same units.
    fields : sequence of str
        Component names with units (the label is the part before the unit).
    digits : int
        Significant digits.
    sep : str
        Separator between components.

    Returns
    -------
    str
    """
    vals = list(values)
    sig = [None] * len(vals) if sigma is None else list(sigma)
    parts = []
    for f, v, s in zip(fields, vals, sig, strict=True):
        label = f.rsplit("_", 1)[0]
        parts.append(f"{label} {quantity(f, v, s, digits)}")
    return sep.join(parts)


def axis_label(what: str, unit: str) -> str:
    """A plot-axis label with its unit: ``axis_label("x", "µm")`` -> ``"x (µm)"``.

    Parameters
    ----------
    what : str
        The quantity shown.
    unit : str
        Its display unit (e.g. ``UnitScale.unit``).

    Returns
    -------
    str
    """
    return f"{what} ({unit})"


def duration_s(value_s: Any, digits: int = 3) -> str:
    """A duration in seconds as ``"12.5 ms"``, ``"3.20 s"``, ``"4.5 min"`` or ``"2.00 h"``.

    Parameters
    ----------
    value_s : float
        The duration (s).
    digits : int
        Significant digits.

    Returns
    -------
    str
    """
    v = float("nan") if value_s is None else float(value_s)
    a = abs(v)
    if not math.isfinite(v):
        return f"{number(v)} s"
    if a == 0.0:
        return "0 s"
    if a < 1e-3:
        return f"{number(v * 1e6, digits)} {_MU}s"
    if a < 1.0:
        return f"{number(v * 1e3, digits)} ms"
    if a < 120.0:
        return f"{number(v, digits)} s"
    if a < 7200.0:
        return f"{number(v / 60.0, digits)} min"
    return f"{number(v / 3600.0, digits)} h"


def strut_name(index: int) -> str:
    """The name of hexapod strut ``index`` (0-based in arrays): ``L1`` ... ``L6``.

    Parameters
    ----------
    index : int
        0-based strut index.

    Returns
    -------
    str
    """
    return f"L{int(index) + 1}"


def strut_names(n: int = 6) -> list[str]:
    """``["L1", ..., "Ln"]``: the struts' names as printed and in tables.

    Parameters
    ----------
    n : int
        Number of struts.

    Returns
    -------
    list of str
    """
    return [strut_name(i) for i in range(n)]


def limited(
    lines: Iterable[str], limit: int = 10, *, what: str = "more", total: int | None = None
) -> list[str]:
    """At most ``limit`` lines, then ``"... N more"`` saying how many were left out.

    Parameters
    ----------
    lines : iterable of str
        The full list, or (with ``total``) its first entries.
    limit : int
        Lines shown.
    what : str
        The word after the count (``"... 17 more issues"``).
    total : int, optional
        The full list's length when ``lines`` holds only its first ``limit + 1``
        or more (a stream that keeps only what it prints); default ``len(lines)``.

    Returns
    -------
    list of str
        ``limit`` lines plus one, or all of them when there are at most ``limit + 1``
        (a "1 more" line would hide no more than it costs).
    """
    items = list(lines)
    n = len(items) if total is None else max(int(total), len(items))
    if n <= limit + 1:
        return items
    return [*items[:limit], f"... {n - limit} {what}"]
