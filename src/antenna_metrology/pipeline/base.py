"""What the monitor asks of a pipeline: one step per batch, its state, its outputs' formats."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from ..io.tables import TableSchema

__all__ = ["PipelineLike", "Step"]


@dataclass
class Step:
    """The outcome of one batch.

    Attributes
    ----------
    outputs : dict of stream -> dict of column -> ndarray
        Derived rows per output stream (each stream's columns, docs/formats.md); the
        monitor adds ``source`` (the producing chain), ``seq`` and ``arrived_s``.
    events : list of (t_s, kind, source, detail)
        Faults found, statuses changed, commands applied.
    snapshot : dict
        The latest value of everything published (TANGO attributes, the status
        line, the HTTP API): per quantity its value, sigma, status and time.
    """

    outputs: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    events: list[tuple[float, str, str, Any]] = field(default_factory=list)
    snapshot: dict[str, Any] = field(default_factory=dict)


class PipelineLike(Protocol):
    """The interface the monitor drives (:class:`antenna_metrology.pipeline.Pipeline`)."""

    #: every output stream's format, by store table name
    output_streams: dict[str, TableSchema]

    def step(
        self,
        readings: dict[str, dict[str, np.ndarray]],
        *,
        truth: dict[str, Any] | None,
        now_s: float,
    ) -> Step:
        """Process one batch of readings (per input stream, in time order)."""

    def state(self) -> dict[str, Any]:
        """Small, JSON-serialisable state to resume from after a restart."""

    def command(self, name: str, **kwargs: Any) -> dict[str, Any]:
        """Apply an operator command (``reset_reference``, ``apply_corrections``)."""
