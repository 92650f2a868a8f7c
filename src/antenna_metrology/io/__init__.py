"""Data formats (docs/formats.md): validating readers and atomic writers."""

from __future__ import annotations

from .formats import (
    BEAM_CALIBRATION,
    ENCODER_LOG,
    FBG_WAVELENGTHS,
    POSE_STATUSES,
    POSES,
    SCHEMAS,
    SPOTS,
    TEMPERATURES,
)
from .tables import Column, Table, TableSchema, read_table, write_table

__all__ = [
    "BEAM_CALIBRATION",
    "ENCODER_LOG",
    "FBG_WAVELENGTHS",
    "POSES",
    "POSE_STATUSES",
    "SCHEMAS",
    "SPOTS",
    "TEMPERATURES",
    "Column",
    "Table",
    "TableSchema",
    "read_table",
    "write_table",
]
