"""Data formats (docs/formats.md): validating readers and atomic writers."""

from __future__ import annotations

from .formats import (
    ACTUATORS,
    BEAM_CALIBRATION,
    ELEVATIONS,
    ENCODER_LOG,
    FBG_WAVELENGTHS,
    LEG_DISPLACEMENTS,
    POSE_STATUSES,
    POSES,
    SCHEMAS,
    SPOTS,
    STRAINS,
    TEMPERATURES,
)
from .tables import Column, Table, TableSchema, atomic_write, read_table, write_table

__all__ = [
    "ACTUATORS",
    "BEAM_CALIBRATION",
    "ELEVATIONS",
    "ENCODER_LOG",
    "FBG_WAVELENGTHS",
    "LEG_DISPLACEMENTS",
    "POSES",
    "POSE_STATUSES",
    "SCHEMAS",
    "SPOTS",
    "STRAINS",
    "TEMPERATURES",
    "Column",
    "Table",
    "TableSchema",
    "atomic_write",
    "read_table",
    "write_table",
]
