"""Plots and reports (needs the ``report`` extra: matplotlib). Never imported by the core.

One module per chain, each with ``plot_*(result, ..., path=None) -> Figure``
functions (matplotlib's object API, no pyplot state): :mod:`.psd`, :mod:`.fbg`,
:mod:`.hexapod`, :mod:`.encoders`, :mod:`.pointing`; :mod:`.html` builds the
self-contained HTML reports (run metadata, tables, figures, data issues). The modules load on
first use: ``am.report.psd.plot_pose_errors(...)``.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["encoders", "fbg", "hexapod", "html", "pointing", "psd"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
