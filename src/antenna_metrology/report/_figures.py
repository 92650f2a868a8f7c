"""What every figure module shares: a matplotlib Figure without pyplot state, and saving it."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import InputError

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["new_figure", "save_figure"]


def new_figure(**kw) -> Figure:
    """A matplotlib ``Figure`` (object API: safe in threads and servers, no pyplot).

    Parameters
    ----------
    **kw
        Passed to ``matplotlib.figure.Figure`` (``figsize``, ``layout``...).

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    InputError
        matplotlib is not installed (the ``report`` extra).
    """
    try:
        from matplotlib.figure import Figure
    except ImportError:  # pragma: no cover - depends on the environment
        raise InputError("plots need matplotlib: pip install 'antenna-metrology[report]'") from None
    return Figure(**kw)


def save_figure(fig: Figure, path: str | Path | None, *, dpi: int = 100) -> Figure:
    """Write ``fig`` to ``path`` (its folder created, like the CLI's ``-o``), if given.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path : str or Path or None
        The image file (format from the suffix); None writes nothing.
    dpi : int

    Returns
    -------
    matplotlib.figure.Figure
        ``fig``, so that a plotting function can end with ``return save_figure(fig, path)``.
    """
    if path is not None:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(p, dpi=dpi)
    return fig
