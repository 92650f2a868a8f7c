"""Where readings come from: one interface for the twin, a replay and TCP clients.

A source is started inside the monitor's asyncio loop and drained once per
batch; what it gives is committed to the store, then confirmed to it (a TCP
source acknowledges its clients only then). Every source names its rows'
``source`` column (``twin``, ``replay``, a TCP client's name) and numbers them
(``seq``), so that a restart can tell what was already stored.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

__all__ = ["Arrival", "Source", "concat_columns"]


@dataclass
class Arrival:
    """What a source gave since its last drain.

    Attributes
    ----------
    readings : dict of stream -> dict of column -> ndarray
        Per input stream (``spots``, ``wavelengths``, ``temperatures``, ``encoders``),
        the store's columns: ``source``, ``seq``, ``arrived_s`` and the stream's own
        (docs/formats.md), each of shape (n,).
    token : object
        Handed back to :meth:`Source.confirm` after the commit.
    truth : dict, optional
        The twin's truth over the same span (``t_s`` and the true quantities), for
        comparisons; None for real data.
    """

    readings: dict[str, dict[str, np.ndarray]]
    token: Any = None
    truth: dict[str, dict[str, np.ndarray]] | None = field(default=None)

    def __len__(self) -> int:
        return sum(len(c["seq"]) for c in self.readings.values())


class Source(Protocol):
    """The interface every source implements (twin, replay, TCP)."""

    async def start(self) -> Any:
        """Begin producing (bind a socket, start a clock)."""

    def drain_batch(self) -> Arrival:
        """Everything produced since the last call."""

    def confirm(self, arrival: Arrival, ok: bool, reason: str = "store failed") -> None:
        """The batch holding ``arrival`` committed (``ok``) or could not be stored."""

    async def close(self) -> None:
        """Stop producing; release sockets and files."""


def concat_columns(parts: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Join row batches of one stream: the columns every part has, in the first's order.

    A column some parts lack (an encoder channel missing from some batches) is left out
    rather than padded: nothing is invented.

    Parameters
    ----------
    parts : list of dict of str -> ndarray, shape (n_i,)
        At least one.

    Returns
    -------
    dict of str -> ndarray
    """
    if len(parts) == 1:
        return parts[0]
    names = [n for n in parts[0] if all(n in p for p in parts)]
    return {n: np.concatenate([p[n] for p in parts]) for n in names}
